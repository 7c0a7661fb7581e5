"""When pushed walks fall: the time from the last push's start to the fall, and the pushes survived before it.

    python scripts/bench/push_fall_times.py results/feedback_v5/compare_all_s10_b/*/robustness.json \\
        --out results/push_fall_times.json

For every fallen run of a push condition in the robustness payloads given (nao-cpg robustness,
bench_feedback.py), recomputes the run's push schedule from its condition and seed
(nao_cpg_env.robustness.push_start_times) and prints, per payload and condition, the falls' delay
after the push (min / median / max, s) and how many pushes the fallen walks survived first; beside
it the gait's step time (half its period), the time a stepping strategy needs to put a foot down.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from nao_cpg_env import robustness as rb
from nao_cpg_env.jsonio import write_json
from nao_cpg_env.paper import GAIT_PERIOD


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("payloads", nargs="+", type=Path, metavar="robustness.json")
    ap.add_argument("--out", type=Path, default=Path("results/push_fall_times.json"))
    args = ap.parse_args(argv)
    report = {"step_time_s": GAIT_PERIOD / 2, "payloads": {}}
    for path in args.payloads:
        payload = json.loads(path.read_text())
        gait, n_cycles = payload["settings"]["gait"], payload["settings"]["n_cycles"]
        per_condition: dict[str, dict] = {}
        for run in payload["runs"]:
            cond = next(c for c in payload["settings"]["conditions"] if c["name"] == run["condition"])
            if run["outcome"] != "fell" or cond["push_force"] <= 0:
                continue
            starts = rb.push_start_times(run["condition"], run["seed"], gait, n_cycles)
            before = starts[starts < run["time_to_fall"]]
            entry = per_condition.setdefault(run["condition"], {"delay_s": [], "pushes_survived": []})
            # a fall before the first push has no delay and survived no push: None for both
            entry["delay_s"].append(float(run["time_to_fall"] - before[-1]) if before.size else None)
            entry["pushes_survived"].append(int(before.size - 1) if before.size else None)
        for name, e in per_condition.items():
            d = np.array([x for x in e["delay_s"] if x is not None])
            if d.size == 0:
                print(f"{path}: {name}: {len(e['delay_s'])} falls, all before the first push")
                continue
            e.update(falls=len(e["delay_s"]), delay_min_s=float(d.min()), delay_median_s=float(np.median(d)),
                     delay_max_s=float(d.max()), fell_at_first_push=int(sum(p == 0 for p in e["pushes_survived"])))
            print(f"{path}: {name}: {e['falls']} falls, {e['delay_min_s']:.2f} / {e['delay_median_s']:.2f} / "
                  f"{e['delay_max_s']:.2f} s after the push (min / median / max), {e['fell_at_first_push']} at the "
                  f"first push; step time {GAIT_PERIOD / 2:.2f} s")
        report["payloads"][str(path)] = per_condition
    write_json(args.out, report)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
