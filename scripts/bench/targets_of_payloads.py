"""Every walker target checked on robustness payloads already written (nao-cpg robustness, bench_feedback.py).

    python scripts/bench/targets_of_payloads.py results/feedback_v5/compare_all_s10_b/*/robustness.json \\
        --out results/targets_of_payloads.json

Prints, per payload, each target of its gait (nao_cpg_env.robustness.WALKER_TARGETS, on the nominal
condition's medians, and the success over its conditions) with the value and whether it is met, and
writes them as JSON. No walk is run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from nao_cpg_env import robustness as rb
from nao_cpg_env.jsonio import write_json


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("payloads", nargs="+", type=Path, metavar="robustness.json")
    ap.add_argument("--out", type=Path, default=Path("results/targets_of_payloads.json"))
    args = ap.parse_args(argv)
    report = {}
    for path in args.payloads:
        payload = json.loads(path.read_text())
        checked = rb.check_walker_targets(payload)
        report[str(path)] = checked
        met = sum(v["met"] for v in checked.values())
        cells = ", ".join(f"{k} {v['value']:.4g}{'' if v['met'] else ' (miss)'}" for k, v in checked.items())
        print(f"{path}: {met}/{len(checked)} met: {cells}")
    write_json(args.out, report)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
