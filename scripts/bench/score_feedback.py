"""Score controller files on the sixth stage's objective (optimizers/feedback_tuning.py) and its training subset.

    python scripts/bench/score_feedback.py --controller assets/genomes/straight_steer.json \\
        --controller results/tune/controller.json --quality-weight 0.2 --out results/score_feedback.json

Each controller's gains are scored as ``nao-cpg tune-feedback`` scores a candidate (the same training
conditions, seeds, cycles and weights; its genome fixed), beside the open loop of the same genome, so a
hand-made controller and a tuned one can be compared on the objective the tuning minimised. Prints and
writes the objective and its parts per controller.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

import numpy as np

from nao_cpg_env.controller_file import read_controller
from nao_cpg_env.jsonio import write_json
from optimizers import feedback_tuning as ft


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", action="append", required=True, metavar="FILE", help="controller file (repeatable)")
    ap.add_argument("--quality-weight", type=float, default=ft.QUALITY_WEIGHT)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("results/score_feedback.json"))
    args = ap.parse_args(argv)
    specs = [read_controller(p) for p in args.controller]
    for p, s in zip(args.controller, specs):
        if not s.closed_loop:
            raise SystemExit(f"{p}: a genome file (the open loop), not a controller file with feedback gains")
        if s.gait != specs[0].gait or not np.array_equal(s.genome, specs[0].genome) or s.kinds != specs[0].kinds:
            raise SystemExit(f"{p}: another gait, genome or feedback kinds than {args.controller[0]}; score them apart")
    training = ft.TrainingSet(quality_weight=args.quality_weight)
    objective = ft.FeedbackObjective(specs[0].genome, specs[0].gait, specs[0].kinds, training, workers=args.workers)
    objective(np.array([s.gains for s in specs]))
    rows = {"open loop": objective.open_loop, **{p: e for p, e in zip(args.controller, objective.log)}}
    for name, r in rows.items():
        print(f"{name}: objective {r['objective']:.4f} (falls {r['fall_score']:.4f}, {r['walked']} walked / "
              f"{r['fell']} fell; progress x{r['progress_ratio']:.3f}, effort x{r['effort_ratio']:.3f}, "
              f"gait quality cost {r.get('gait_quality_cost', float('nan')):.3f})")
    write_json(args.out, {"training": asdict(training), "controllers": rows})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
