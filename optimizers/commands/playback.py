"""Play a reference gait open-loop in MuJoCo and report whether and how NAO walks.

    nao-cpg playback --gait straight --cycles 10 --json results/playback_straight.json [--video straight.mp4]

Plays one steady cycle of the reference (``--kind commanded`` = ``<gait>.csv``, the
default the optimizers fit, or ``measured`` = ``<gait>_measured.csv``, or
``--csv FILE``) through the position servos from the ``stand`` keyframe, with a
smooth transition into the gait. Prints and writes ``fell``, ``cycles``,
``forward_per_cycle`` (m), ``distance_per_cycle`` (m, between the torso's positions at the starts of the
reference's cycles), ``cycle_chord_per_cycle`` (m, the same averaged over every start: the walking metrics'
figure), ``lateral_drift`` (m), ``yaw_per_step`` (rad, magnitude), ``yaw_total`` (rad, counter-clockwise
positive), ``torso_height_mean`` (m).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from optimizers.commands import _args
from optimizers.commands._types import positive_int

NAME = "playback"
ORDER = 55
HELP = "play a reference gait open-loop in MuJoCo and report whether and how NAO walks (JSON, --video)"


def configure(ap: argparse.ArgumentParser) -> None:
    from nao_cpg_env.paper import GAITS

    ap.add_argument("--gait", choices=GAITS, default="straight")
    ap.add_argument("--kind", choices=["commanded", "measured"], default="commanded")
    ap.add_argument("--csv", type=Path, default=None, help="play this reference CSV instead (all 12 leg joints)")
    ap.add_argument("--cycles", type=positive_int, default=10)
    ap.add_argument("--json", type=Path, default=None, help="default results/playback_<gait>_<kind>.json")
    ap.add_argument("--video", type=Path, default=None, help="write an MP4 (needs MUJOCO_GL=egl or another GL backend)")


def main(argv: list[str] | None = None) -> dict:
    """``nao-cpg playback`` called from Python; returns the walk's figures."""
    return execute(_args.parse(configure, argv, "nao-cpg playback"))


def run(args: argparse.Namespace) -> int:
    execute(args)
    return 0


def execute(args: argparse.Namespace) -> dict:
    import numpy as np

    from nao_cpg_env.cpg import DEFAULT_DT
    from nao_cpg_env.envs.walking import cycle_chord_per_cycle
    from nao_cpg_env.joints import LEG_JOINTS
    from nao_cpg_env.reference import load_reference
    from nao_cpg_env.reference.playback import play

    if args.cycles < 1:
        raise ValueError(f"--cycles must be >= 1, got {args.cycles}")
    source = args.csv if args.csv is not None else (args.gait if args.kind == "commanded" else f"{args.gait}_measured")
    ref = load_reference(source, dt=DEFAULT_DT, required=LEG_JOINTS)
    cycle = ref.select(LEG_JOINTS)[: int(round(ref.period / DEFAULT_DT))]
    frames: list[np.ndarray] = []
    callback = None
    if args.video is not None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        from nao_cpg_env.rendering import FrameGrabber

        callback = FrameGrabber(frames)

    result = play(cycle, DEFAULT_DT, args.cycles, frame_callback=callback)
    out = {"gait": args.gait, "kind": args.kind if args.csv is None else str(args.csv), **result.to_json_dict(),
           "cycle_chord_per_cycle": cycle_chord_per_cycle(result.torso_xy, result.timestep, len(cycle) * DEFAULT_DT)}
    path = args.json or Path("results") / f"playback_{args.gait}_{args.kind}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: v for k, v in out.items() if k != "cycle_poses_xy_yaw"}))
    print(f"wrote {path}")
    if args.video is not None and frames:
        import imageio.v2 as imageio

        imageio.mimwrite(args.video, frames, fps=30)
        print(f"wrote {args.video} ({len(frames)} frames)")
    return out
