"""Reproduce the paper's optimization: the staged GA on straight then circular walking, over seeds.

    nao-cpg reproduce --quick --out results/quick           # a few minutes, reduced budget
    nao-cpg reproduce --seeds 0 1 2 3 4 --out results/reproduce  # the paper's budget

For every seed: the straight gait (99 genes, five stages), then the circular gait (inhibition
frozen at that seed's straight result), and the comparison variants on the straight gait.
Writes DIR/reproduction.md and DIR/reproduction.json (the stage table beside the paper's, the
harmonic error floor, the fitted CPGs left running, the best genomes walked in MuJoCo), the
best runs' figures DIR/<gait>_fit.png, _convergence.png, _limit_cycle.png, and every run under
DIR/<variant>/seed_<S>/. See docs/ga.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from optimizers.commands import _args
from optimizers.commands._types import positive_int, seed

NAME = "reproduce"
ORDER = 10
HELP = "reproduce the paper: staged GA on the straight and circular gaits over seeds (--quick: minutes)"


def configure(ap: argparse.ArgumentParser) -> None:
    from optimizers.reproduction import COMPARISONS, QUICK

    ap.add_argument("--quick", action="store_true", help=f"reduced budget: {QUICK}")
    ap.add_argument("--seeds", type=seed, nargs="+", default=None)
    ap.add_argument("--out", type=Path, default=Path("results") / "reproduce")
    ap.add_argument("--population", type=positive_int, default=None)
    ap.add_argument("--generations", type=positive_int, default=None)
    ap.add_argument("--compare", nargs="*", default=["joint", "per-bit"], choices=list(COMPARISONS),
                    help="comparison variants on the straight gait (default: joint per-bit); per-gene: the "
                         "mutation rate read per gene; fixed-phase: no time shift of the reference")
    ap.add_argument("--existing-comparisons", action="store_true",
                    help="with --reuse: take comparison runs only from existing results (seeds without one are left out)")
    ap.add_argument("--no-walk", action="store_true", help="skip the MuJoCo walks of the best genomes")
    ap.add_argument("--ship", action="store_true", help="write the best genomes into the package's genomes/<gait>.json")
    ap.add_argument("--backend", default="serial")
    ap.add_argument("--workers", type=positive_int, default=None)
    ap.add_argument("--progress", action="store_true", help="show the per-stage progress bars")
    ap.add_argument("--reuse", action="store_true",
                    help="reuse DIR/<variant>/seed_<S>/result.json where it was made with the same settings and reference, "
                         "and continue runs stopped midway from their checkpoints")
    ap.add_argument("--overwrite", action="store_true", help="replace the runs already in DIR (default: refuse)")


def resume_hint(args: argparse.Namespace) -> str:
    """Finished runs are kept on disk; ``--reuse`` skips them."""
    command = _args.recorded_command(args)
    return command if " --reuse" in command else f"{command} --reuse"


def run(args: argparse.Namespace) -> int:
    from optimizers.reproduction import reproduce

    for name, value in (("--population", args.population), ("--generations", args.generations)):
        if value is not None and value < 1:
            raise ValueError(f"{name} must be >= 1, got {value}")
    reproduce(args.out, quick=args.quick, seeds=args.seeds, population=args.population, generations=args.generations,
              compare=tuple(args.compare), existing_comparisons=args.existing_comparisons, walk=not args.no_walk,
              ship=args.ship, backend=args.backend, workers=args.workers, progress=args.progress, reuse=args.reuse,
              command=_args.recorded_command(args), overwrite=args.overwrite)
    return 0
