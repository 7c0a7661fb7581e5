"""Scan reflex gains (the balance, foot-placement and swing-lift kinds) on a few robustness conditions: survival, pace, clearance.

    python scripts/bench/balance_scan.py --conditions push_15N_lateral --seeds 16 \\
        --candidate k_ankle_roll_rate=0.05 --candidate k_ankle_roll_rate=0.1,k_hip_roll=0.3 \\
        --out results/balance_scan.json

Every candidate (gains not named are their kind's neutral ones, 0 but for timing gains; the open loop, all
neutral, is always the first row) walks
the chosen conditions closed loop, all candidates in one batched run of the robustness benchmark, on
the feedback tuning's training seeds (from 16000, so a scan never chooses on the benchmark's own
seeds, 15000 on). Prints and writes, per candidate and condition, walked of runs with the Wilson 95 %
interval and the medians of forward distance per cycle, yaw per step, lateral drift per metre, the path made
good per cycle (`cycle_chord_per_cycle`), the feet's contact time, each stance foot's pivot, each foot's lowest swing clearance and its slip per cycle.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from nao_cpg_env import robustness as rb
from nao_cpg_env.controller_file import ControllerSpec
from nao_cpg_env.controllers import check_gains, check_kinds, gain_layout
from nao_cpg_env.genomes import resolve_genome
from nao_cpg_env.jsonio import write_json
from optimizers.feedback_tuning import TRAINING_BASE_SEED, neutral_gains


def _fmt(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def parse_candidate(text: str, names: tuple[str, ...]) -> dict[str, float]:
    out = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        name, eq, value = item.partition("=")
        if not eq or name not in names:
            raise SystemExit(f"--candidate {text!r}: expected NAME=VALUE,... with NAME one of {', '.join(names)}")
        out[name] = float(value)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gait", default="straight", choices=("straight", "circular"))
    ap.add_argument("--genome", default=None, help="genome file (default: the shipped one of the gait)")
    ap.add_argument("--kinds", default="balance", metavar="A,B", help="feedback kinds whose gains the candidates set")
    ap.add_argument("--candidate", action="append", default=[], metavar="NAME=VALUE,...")
    ap.add_argument("--conditions", required=True, metavar="A,B,...")
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--base-seed", type=int, default=TRAINING_BASE_SEED)
    ap.add_argument("--cycles", type=int, default=rb.N_CYCLES)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("results/balance_scan.json"))
    args = ap.parse_args(argv)
    kinds = check_kinds([k.strip() for k in args.kinds.split(",") if k.strip()])
    names, bounds = gain_layout(kinds)
    cands = [{}] + [parse_candidate(c, names) for c in args.candidate]
    conds = [c.strip() for c in args.conditions.split(",") if c.strip()]
    rb.select_conditions(conds)
    genome = resolve_genome(args.genome, args.gait)
    gains = np.tile(neutral_gains(kinds), (len(cands), 1))  # gains not named: each kind's neutral (open loop)
    for i, c in enumerate(cands):
        for k, v in c.items():
            gains[i, names.index(k)] = v
    gains = check_gains(gains, len(cands), names, bounds)  # a gain out of bounds is named before any walk
    spec = ControllerSpec(args.gait, genome, kinds, gains[0])
    source = rb.ControllerControls(spec, genomes=np.tile(genome, (len(cands), 1)), gains=gains)
    t0 = time.perf_counter()
    payloads = rb.run_population(source, args.gait, members=len(cands), conditions=conds, seeds=args.seeds,
                                 base_seed=args.base_seed, n_cycles=args.cycles, workers=args.workers, min_seeds=1)
    wall = time.perf_counter() - t0
    rows = []
    for c, p in zip(cands, payloads):
        per = {cd["condition"]: {"walked": cd["walked"], "runs": cd["runs"], "success_low": cd["success_low"],
                                 "success_high": cd["success_high"],
                                 "forward_per_cycle": cd["figures"].get("forward_per_cycle"),
                                 "yaw_per_step": cd["figures"].get("yaw_per_step"),
                                 "foot_contact_time": cd["figures"].get("foot_contact_time"),
                                 "lateral_drift_per_metre": cd["figures"].get("lateral_drift_per_metre"),
                                 "cycle_chord_per_cycle": cd["figures"].get("cycle_chord_per_cycle"),
                                 **{f"{k}_{side}": cd["figures"].get(f"{k}_{side}")
                                    for k in ("clearance_min_mm", "slip_mm_per_cycle", "stance_pivot") for side in ("left", "right")}}
               for cd in p["conditions"]}
        rows.append({"gains": c, "conditions": per})
        print(json.dumps(c) if c else "open loop", "  ".join(
            f"{n} {v['walked']}/{v['runs']} [{v['success_low']:.2f}, {v['success_high']:.2f}] "
            f"fwd {v['forward_per_cycle']:.4f} m/cycle, yaw {v['yaw_per_step']:.3f} rad/step, "
            f"drift {_fmt(v['lateral_drift_per_metre'], 3)}/m, path {_fmt(v['cycle_chord_per_cycle'], 4)} m/cycle, "
            f"pivot L/R {_fmt(v['stance_pivot_left'], 3)}/{_fmt(v['stance_pivot_right'], 3)} rad, "
            f"feet touching {v['foot_contact_time']:.2f} s, clearance L/R {_fmt(v['clearance_min_mm_left'])}/"
            f"{_fmt(v['clearance_min_mm_right'])} mm, slip L/R {_fmt(v['slip_mm_per_cycle_left'])}/"
            f"{_fmt(v['slip_mm_per_cycle_right'])} mm/cycle"
            for n, v in per.items()), flush=True)
    write_json(args.out, {"gait": args.gait, "kinds": list(kinds), "conditions": conds, "seeds": args.seeds, "base_seed": args.base_seed,
                          "n_cycles": args.cycles, "wall_time_s": wall, "candidates": rows})
    print(f"wrote {args.out} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
