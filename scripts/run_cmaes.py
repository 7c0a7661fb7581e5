"""Fit a CPG network to a reference gait with CMA-ES (pycma), staged like the paper's GA.

    python scripts/run_cmaes.py --gait straight --seed 0 --evaluations 50000 --out runs/cmaes_s0
    python scripts/run_cmaes.py --gait straight --seed 0 --plan joint --restarts bipop --out runs/cmaes_joint
    python scripts/run_cmaes.py --gait straight --seed 0 --out runs/cmaes_s0 --resume

``--evaluations`` is the budget of the whole run, split equally over its stages (five staged,
one joint); the default is the paper's GA budget, 5 x (200 + 500 x 180). The search runs in
the genome normalised onto its bounds ([0, 1] per gene, pycma's ``bounds`` with its
BoundTransform), ``--sigma0`` in those units; ``--population`` defaults to pycma's
4 + floor(3 ln n). Same reference, fitness, staging, phase handling and outputs as
``run_ga.py``: DIR/result.json, table.md/.csv, inhibition.csv, fit.png, convergence.png, and
DIR/checkpoint.pkl after every generation and on SIGINT/SIGTERM (``--resume`` continues it
bit-identically).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT))


def build_parser() -> argparse.ArgumentParser:
    from optimizers.cli import add_run_arguments
    from optimizers.cmaes import RESTART_STRATEGIES, X0_MODES
    from optimizers.ga import GASettings
    from optimizers.staging import N_STAGES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(ap, ROOT / "results" / "cmaes")
    ap.add_argument("--evaluations", type=int, default=N_STAGES * GASettings().evaluations,
                    help="budget of the whole run, split equally over its stages (default: the paper's GA budget)")
    ap.add_argument("--population", type=int, default=None, help="lambda (default: pycma's 4 + floor(3 ln n))")
    ap.add_argument("--sigma0", type=float, default=0.25, help="initial step size in normalised [0, 1] genome units")
    ap.add_argument("--restarts", choices=RESTART_STRATEGIES, default="none")
    ap.add_argument("--max-restarts", type=int, default=9)
    ap.add_argument("--popsize-factor", type=float, default=2.0, help="IPOP/BIPOP population growth per large restart")
    ap.add_argument("--x0", choices=X0_MODES, default="random", help="initial mean: uniformly random (per restart) or the box centre")
    return ap


def config_from_args(args):
    from optimizers.cmaes import CMAESSettings
    from optimizers.comparison import stage_budget
    from optimizers.cli import run_config

    settings = CMAESSettings(evaluations=stage_budget(args.evaluations, args.plan), population=args.population,
                             sigma0=args.sigma0, restarts=args.restarts, max_restarts=args.max_restarts,
                             popsize_factor=args.popsize_factor, x0=args.x0)
    return run_config(args, settings)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from optimizers.cli import command_line, print_stage_table, run_protocol_cli
    from optimizers.cmaes import CMAESStageOptimiser

    try:
        cfg = config_from_args(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    result = run_protocol_cli(cfg, args, command_line("run_cmaes.py", argv),
                              optimiser=lambda pool: CMAESStageOptimiser(cfg.settings, pool, progress=not args.no_progress))
    if isinstance(result, int):
        return result
    print_stage_table(result, f"{args.gait} gait, {args.plan} CMA-ES, seed {args.seed}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
