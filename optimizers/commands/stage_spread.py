"""How much of a stage's spread over seeds is that stage's own search? Rerun stages of a
finished straight run, each alone with everything before it fixed, over seeds and variants.

    nao-cpg stage-spread --result results/reproduce/straight/seed_0/result.json --stage 4 \\
        --seeds 0 1 2 3 4 5 --variant binary --variant gray --variant pressure=1.5 --json results/stage_spread_s4.json

A variant is ``binary`` (the default GA), ``gray``, a mutation reading (``per-chromosome``)
or ``KEY=VALUE`` over the GA settings (``pressure`` means ``selective_pressure``), several
joined with ``,``; or ``cmaes`` / ``cmaes-ipop`` at the default GA's evaluations per stage.
See docs/ga.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from optimizers.commands import _args
from optimizers.commands._types import seed

NAME = "stage-spread"
ORDER = 90
HELP = "rerun single stages of a finished straight run over seeds and optimizer variants"


def configure(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--result", type=Path, required=True, help="result.json of a finished straight run")
    ap.add_argument("--stage", type=int, nargs="+", choices=range(1, 6), required=True)
    ap.add_argument("--seeds", type=seed, nargs="+", default=list(range(6)))
    ap.add_argument("--variant", action="append", default=None,
                    help="GA variant or cmaes / cmaes-ipop (repeatable); default: binary")
    ap.add_argument("--json", type=Path, default=None)


def main(argv: list[str] | None = None) -> dict:
    """``nao-cpg stage-spread`` called from Python; returns the report."""
    return execute(_args.parse(configure, argv, "nao-cpg stage-spread"))


def execute(args: argparse.Namespace) -> dict:
    from optimizers.stage_spread import stage_spread

    return stage_spread(args.result, args.stage, args.seeds, args.variant, args.json)


def run(args: argparse.Namespace) -> int:
    execute(args)
    return 0
