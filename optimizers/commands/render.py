"""Render the NAO model headless: the stand pose (PNG) and a short joint sweep (MP4).

The stand picture shows the free-floating model settled on the floor; the sweep bolts the
torso in the air and moves the hip pitch, knee, ankle pitch, hip roll and ankle roll of both
legs one after another.

    MUJOCO_GL=egl nao-cpg render --out results/render [--no-video]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from optimizers.commands._types import positive_int

NAME = "render"
ORDER = 56
HELP = "render the NAO model headless: the stand pose (PNG) and a joint sweep (MP4)"


def configure(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--out", type=Path, default=Path("results/render"), help="output folder")
    ap.add_argument("--width", type=positive_int, default=640)
    ap.add_argument("--height", type=positive_int, default=480)
    ap.add_argument("--no-video", action="store_true", help="only the stand picture")


def run(args: argparse.Namespace) -> int:
    if args.width < 1 or args.height < 1:
        raise ValueError(f"--width and --height must be >= 1, got {args.width} x {args.height}")
    os.environ.setdefault("MUJOCO_GL", "egl")
    from nao_cpg_env.rendering import render_stand, render_sweep

    args.out.mkdir(parents=True, exist_ok=True)
    render_stand(args.out / "nao_stand.png", args.width, args.height)
    print(f"wrote {args.out / 'nao_stand.png'}")
    if not args.no_video:
        render_sweep(args.out / "nao_sweep.mp4", args.width, args.height)
        print(f"wrote {args.out / 'nao_sweep.mp4'}")
    return 0
