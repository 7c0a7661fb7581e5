"""Refine single stages of a finished straight run: rerun each alone (everything else fixed) and keep
the better of the run's genes and the rerun's; the refined run is a ``result.json`` like any other.

    nao-cpg refine --result results/rhythm/cycle_retime/straight_portfolio_s0/result.json --stage 4 \\
        --out results/refined_s0

``--stage above-paper`` takes the stages 2-5 whose error is above the paper's figure (none: the
run is rewritten as it is, its figures measured again). Stages 2-5 only: they hang on the hip pitches alone (one-way coupling), so one stage's genes move
no other stage's outputs; stage 1 would need every later stage rerun. The default variant is
CMA-ES with IPOP restarts at the paper's evaluations per stage; ``--variant`` takes any
``stage-spread`` variant (e.g. ``"cmaes,restarts=ipop,x0=base,sigma0=0.05"``, a search about the
stage's own genes). Each rerun checkpoints in ``OUT/stage_K/``; the same command resumes it.
The result carries the whole-network figures and the left-running check (period and late error
at 100-120 s) of the refined genome, and ``refine`` records each stage's error before and after.
See docs/fit.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from optimizers.commands import _args
from optimizers.commands._types import seed

NAME = "refine"
ORDER = 91
HELP = "rerun stages 2-5 of a finished straight run alone and keep the better genes (a refined result.json)"


def configure(ap: argparse.ArgumentParser) -> None:
    from optimizers.stage_spread import REFINE_VARIANT

    ap.add_argument("--result", type=Path, required=True, help="result.json of a finished staged straight run")
    ap.add_argument("--stage", type=_stage, nargs="+", required=True, metavar="{2,3,4,5,above-paper}",
                    help="stages to rerun, or above-paper: those above the paper's figure")
    ap.add_argument("--out", type=Path, required=True, help="folder for the refined result.json and the checkpoints")
    ap.add_argument("--variant", default=REFINE_VARIANT, help=f"a stage-spread variant (default {REFINE_VARIANT!r})")
    ap.add_argument("--seed", type=seed, default=0)


def _stage(text: str) -> int | str:
    from optimizers.stage_spread import ABOVE_PAPER

    if text == ABOVE_PAPER:
        return text
    if text in ("2", "3", "4", "5"):
        return int(text)
    raise argparse.ArgumentTypeError(f"{text!r}: a stage 2-5 or {ABOVE_PAPER} (stage 1 cannot be refined alone)")


def main(argv: list[str] | None = None) -> dict:
    """``nao-cpg refine`` called from Python; returns the refined result."""
    return execute(_args.parse(configure, argv, "nao-cpg refine"))


def execute(args: argparse.Namespace) -> dict:
    from optimizers.stage_spread import ABOVE_PAPER, refine

    stages = args.stage
    if ABOVE_PAPER in stages:
        if len(stages) > 1:
            raise ValueError(f"--stage {ABOVE_PAPER}: give it alone, not with stage numbers")
        stages = ABOVE_PAPER
    return refine(args.result, stages, args.out, args.variant, args.seed,
                  command=getattr(args, "command_line", None))


def run(args: argparse.Namespace) -> int:
    execute(args)
    return 0
