"""The sixth stage: tune the feedback gains of a fixed genome with any registered optimizer.

    nao-cpg tune-feedback --gait straight --optimizer cmaes --out runs/fb --evaluations 96
    nao-cpg tune-feedback --gait straight --optimizer ga --kinds phase_reset --out runs/fb_reset --set population=8
    nao-cpg tune-feedback ... --resume                  # continue DIR/checkpoint.npz

Scores every candidate on the seeded training subset of the robustness conditions (walked
closed loop, all candidates of a batch in one batched run), checkpoints after every batch, and
writes DIR/controller.json (for nao-cpg robustness --controller) and DIR/result.json. See
docs/feedback.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nao_cpg_env.paper import GAITS
from optimizers.commands._types import positive_int, seed

NAME = "tune-feedback"
ORDER = 58
HELP = "sixth stage: tune the feedback gains (attitude, phase reset, load, balance, foot placement) of a fixed genome (docs/feedback.md)"


def configure(ap: argparse.ArgumentParser) -> None:
    from nao_cpg_env.controllers import FEEDBACK_KIND_NAMES
    from optimizers import registry

    every = ",".join(FEEDBACK_KIND_NAMES)
    ap.add_argument("--gait", choices=GAITS, required=True)
    ap.add_argument("--optimizer", choices=registry.names(), default="cmaes")
    ap.add_argument("--out", type=Path, required=True, metavar="DIR")
    ap.add_argument("--genome", type=Path, default=None, metavar="FILE",
                    help="genome file the gains are tuned for (default: the shipped assets/genomes/<gait>.json)")
    ap.add_argument("--kinds", default=every, metavar="A,B,...",
                    help=f"feedback kinds to tune together (default: all: {every})")
    ap.add_argument("--evaluations", type=positive_int, default=None,
                    help="candidates to evaluate (default: the optimizer's own budget; keep it small, each "
                         "candidate walks the whole training subset)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="an optimizer setting, e.g. --set population=8 (repeatable)")
    ap.add_argument("--seed", type=seed, default=0)
    ap.add_argument("--conditions", default=None, metavar="A,B,...",
                    help="training conditions (default: the documented training subset; must include nominal)")
    ap.add_argument("--seeds", type=positive_int, default=None, help="training seeds per condition (default 2)")
    ap.add_argument("--base-seed", type=seed, default=None, help="first training seed (default 16000; not the benchmark's)")
    ap.add_argument("--cycles", type=positive_int, default=None, help="gait cycles per training run (default 12)")
    ap.add_argument("--progress-weight", type=float, default=None,
                    help="cost per unit of progress ratio outside +-25 %% of the open loop's (default 4)")
    ap.add_argument("--effort-weight", type=float, default=None,
                    help="cost per unit of cost-of-transport ratio beyond 1.25 x the open loop's (default 1; 0 repeats "
                         "tuning version 2)")
    ap.add_argument("--quality-weight", type=float, default=None,
                    help="cost per unit of the nominal walk's distance outside the walker targets (the benchmark's "
                         "gait_quality_cost: drift, clearance, slip, saturation, ...; default 0: tuning version 3's "
                         "objective)")
    ap.add_argument("--sensors", choices=("ideal", "nao-like"), default="ideal")
    ap.add_argument("--workers", type=positive_int, default=1, help="physics threads (default 1)")
    ap.add_argument("--resume", action="store_true", help="continue the checkpoint in --out")
    ap.add_argument("--overwrite", action="store_true", help="replace the run already in --out (default: refuse)")
    ap.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    from optimizers import feedback_tuning as ft
    from optimizers.commands import _args
    from optimizers.outdir import RunLock, check_fresh

    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    defaults = ft.TrainingSet()
    training = ft.TrainingSet(
        conditions=defaults.conditions if args.conditions is None else tuple(c.strip() for c in args.conditions.split(",") if c.strip()),
        seeds=args.seeds or defaults.seeds, base_seed=defaults.base_seed if args.base_seed is None else args.base_seed,
        n_cycles=args.cycles or defaults.n_cycles, sensors=args.sensors,
        progress_weight=defaults.progress_weight if args.progress_weight is None else args.progress_weight,
        effort_weight=defaults.effort_weight if args.effort_weight is None else args.effort_weight,
        quality_weight=defaults.quality_weight if args.quality_weight is None else args.quality_weight)
    if args.genome is None:
        from nao_cpg_env.paths import asset_path

        genome = asset_path("genomes", f"{args.gait}.json")
    else:
        genome = args.genome
    overrides = dict(_args.parse_key_values(args.overrides, "--set"))
    check_fresh(args.out, resume=args.resume, overwrite=args.overwrite, names=("result.json", ft.TUNING_CHECKPOINT))
    command = _args.recorded_command(args)
    with RunLock(args.out):
        result = ft.tune_feedback(args.out, genome, args.gait, args.optimizer, kinds=kinds, evaluations=args.evaluations,
                                  overrides=overrides, seed=args.seed, training=training, workers=args.workers,
                                  resume=args.resume, progress=not args.no_progress, command=command,
                                  log=lambda m: print(m, flush=True))
    b, o = result["best"], result["open_loop"]
    print(f"open loop: objective {o['objective']:.3f} ({o['walked']}/{o['walked'] + o['fell'] + o['diverged']} walked)")
    print(f"best of {result['evaluations']} ({result['optimizer_label']}): objective {b['objective']:.3f} "
          f"({b['walked']}/{b['walked'] + b['fell'] + b['diverged']} walked, progress x{b['progress_ratio']:.2f}); "
          + ", ".join(f"{k} {v:.3g}" for k, v in result["gains"].items()))
    print(f"wrote {args.out / 'controller.json'} and result.json ({result['wall_time_s']:.0f} s)")
    return 0
