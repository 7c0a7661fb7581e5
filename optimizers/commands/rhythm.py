"""Fit the rhythm: staged runs by objective (default the cycle objective), and whether their fit holds.

    nao-cpg rhythm --out runs/rhythm                                   # paper budget, GA + CMA-ES, seeds 0-4
    nao-cpg rhythm --out runs/rhythm --seeds 0 --gaits straight --generations 60
    nao-cpg rhythm --out runs/rhythm --period-fit retime               # the search sees the orbit's shape
    nao-cpg rhythm --out runs/rhythm --speed 20                        # window vs cycle protocol time

Writes OUT/rhythm_<objective>.json (per run: stage errors, both objectives, the integration, the
CPG left running to 120 s: period, error over 100-120 s at the kept phase against the run's fit
error, the integration error) after every run; interrupted runs resume from their checkpoints.
``--speed N`` times the staged GA protocol at N generations per stage: window at one substep,
window and cycle at the default integration, each with its CPG kernel time
(OUT/protocol_speed.json). See docs/fit.md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from nao_cpg_env.paper import GAITS

from . import _args
from ._types import key_value

NAME = "rhythm"
ORDER = 85
HELP = "staged runs with the cycle objective and whether their fit holds when left running (docs/fit.md)"


def configure(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--out", type=Path, required=True)
    _args.add_objective_arguments(ap, default="cycle")
    _args.add_neuron_peak_argument(ap)
    _args.add_circular_inhibition_argument(ap)
    ap.add_argument("--gaits", nargs="+", default=list(GAITS), choices=GAITS)
    ap.add_argument("--optimizers", nargs="+", default=["ga", "cmaes"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    ap.add_argument("--generations", type=int, default=None,
                    help="GA generations per stage (default: the paper's 500); every optimizer gets the same evaluations per stage")
    ap.add_argument("--set", dest="overrides", type=key_value, action="append", default=[], metavar="OPT.KEY=VALUE",
                    help="change one setting of an optimizer, e.g. cmaes.restarts=ipop (repeatable)")
    ap.add_argument("--retime", action="store_true",
                    help="also report each run's genome with its time constants scaled to the reference period "
                         "(the orbit's shape kept, its period exact; docs/fit.md)")
    ap.add_argument("--speed", type=int, default=None, metavar="GENERATIONS", help="time the protocols instead")


def run(args: argparse.Namespace) -> int:
    from optimizers import registry, rhythm

    if args.speed is not None:
        print(json.dumps(rhythm.protocol_speed(args.out, args.speed), indent=1))
        return 0
    unknown = [o for o in args.optimizers if o not in registry.names()]
    if unknown:
        raise ValueError(f"unknown optimizer(s) {unknown}; choose from {list(registry.names())}")
    overrides: dict[str, dict] = {}
    for key, value in args.overrides:
        name, dot, field = key.partition(".")
        if not dot or name not in args.optimizers:
            raise ValueError(f"--set {key}: expected OPT.KEY=VALUE with OPT one of {args.optimizers}")
        overrides.setdefault(name, {})[field] = value
    for name, fields in overrides.items():
        rhythm.settings_for(name, args.generations, fields)  # a bad setting fails now, not after the first runs
    summary = rhythm.rhythm_experiment(args.out, args.gaits, args.optimizers, args.seeds, args.objective,
                                       args.generations, overrides=overrides, retime=args.retime,
                                       period_fit=args.period_fit, neuron_peak=args.neuron_peak,
                                       circular_inhibition=args.circular_inhibition)
    for row in summary["runs"]:
        lr = row["left_running"]
        stages = " ".join(f"{100 * s['error']:.1f}" for s in row["stages"])
        period = "-" if lr.get("period") is None else f"{lr['period']:.4f}"
        hold = "-" if lr.get("hold_ratio") is None else f"{lr['hold_ratio']:.2f}"
        ratios = list((lr.get("amplitude_ratio_per_joint") or {}).values())
        amp = "-" if not ratios else f"{min(ratios):.2f}-{max(ratios):.2f}"
        print(f"{row['gait']:>8} {row['optimizer']:>5} s{row['seed']}: stages {stages} %  period {period} s  "
              f"late/fit {hold}  late/fit amplitude {amp}  orbit {100 * (row['fit']['orbit_error'] or float('nan')):.1f} %  "
              f"window {100 * (row['fit']['window_error'] or float('nan')):.1f} %")
        if "retimed" in row:
            rt = row["retimed"]
            if "error" in rt:
                print(f"{'':>17} retimed: {rt['error']}")
            else:
                rl, after = rt["left_running"], rt["retime"]["after"]
                print(f"{'':>17} retimed x{rt['retime']['factor']:.4f}: period {rl.get('period') or float('nan'):.4f} s  "
                      f"late/fit {rl.get('hold_ratio') or float('nan'):.2f}  orbit {100 * after['orbit_error']:.1f} %  "
                      f"window {100 * after['window_error']:.1f} %")
    print(json.dumps(summary["targets"], indent=1))
    return 0
