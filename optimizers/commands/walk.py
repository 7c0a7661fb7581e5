"""Walk a CPG genome in MuJoCo (the envs' own rollout) and report the paper's walking figures.

    nao-cpg walk --gait straight --out results/walk_straight                  # the shipped genome
    nao-cpg walk --genome runs/straight_s0/result.json --cycles 10 --out runs/straight_s0 --video

The genome is a genome file (``gene_names`` and ``genome``: a fit's result.json, an RL run's
result.json or a shipped genome); default: the gait's shipped genome. Writes DIR/walk.json
(``fell``, ``forward_per_cycle``, ``yaw_per_step`` beside the paper's 0.04 m per cycle and
0.349 rad per step, and every figure of the evaluator) and, with ``--video``, DIR/walk.mp4
from the tracking camera (needs an offscreen GL backend: ``MUJOCO_GL=egl``).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from optimizers.commands import UserError
from optimizers.commands._types import positive_int

NAME = "walk"
ORDER = 50
HELP = "walk a genome in MuJoCo and report the paper's walking figures (JSON, --video)"


def configure(ap: argparse.ArgumentParser) -> None:
    from nao_cpg_env.paper import GAITS

    ap.add_argument("--gait", choices=GAITS, default="straight")
    ap.add_argument("--genome", type=Path, default=None, help="genome file (default: the gait's shipped genome)")
    ap.add_argument("--cycles", type=positive_int, default=10, help="gait cycles walked after the transition")
    ap.add_argument("--out", type=Path, default=None, help="folder of walk.json (default: results/walk_<gait>)")
    ap.add_argument("--video", action="store_true", help="also record DIR/walk.mp4")


def run(args: argparse.Namespace) -> int:
    if args.cycles < 1:
        raise UserError(f"--cycles must be >= 1, got {args.cycles}")
    if args.video:
        os.environ.setdefault("MUJOCO_GL", "egl")
    from nao_cpg_env.genomes import resolve_genome
    from optimizers.protocol import walk_genome

    genome = resolve_genome(args.genome, args.gait)
    out = args.out or Path("results") / f"walk_{args.gait}"
    record = walk_genome(args.gait, genome, out, cycles=args.cycles, video=args.video)
    print(json.dumps({k: record[k] for k in ("gait", "cycles", "fell", "forward_per_cycle", "yaw_per_step", "paper")}))
    print(f"wrote {out / 'walk.json'}" + (f" and {record['video']}" if "video" in record else ""))
    return 0
