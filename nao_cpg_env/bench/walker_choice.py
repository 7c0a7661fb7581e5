"""Compare a shipped walker with candidates on the whole default robustness set and every walker target.

    python scripts/bench/walker_targets.py --gait straight --candidate results/search/straight/result.json

All controllers walk in one batched run (:func:`nao_cpg_env.robustness.run_population`, the
default conditions and seeds, 30 cycles). Prints, per walker target (issue 15; the nominal
condition's medians and the success over the set), each controller's value and whether it is
met, and whether a candidate is *better on the targets* (:func:`better_on_targets`); writes
``OUT/<gait>.json`` (every payload) and ``OUT/<gait>.md`` (the table).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def _outside(t: dict[str, Any]) -> float:
    """How far a target check's value lies outside its band (0 when met; inf when not finite)."""
    v, lo, hi = float(t["value"]), float(t["low"]), float(t["high"])
    if v != v or v in (float("inf"), float("-inf")):
        return float("inf")
    return max(lo - v, v - hi, 0.0)


def better_on_targets(old: dict[str, Any], new: dict[str, Any]) -> bool:
    """Whether walker-target checks ``new`` beat ``old``: on no target farther outside its band
    (a met target stays met), on at least one nearer, and no lower success over the set. A
    candidate that trades one target for another is not better: it is another compromise."""
    if new["success"] < old["success"]:
        return False
    keys = [k for k in old["targets"] if k != "success"]
    a = {k: _outside(old["targets"][k]) for k in keys}
    b = {k: _outside(new["targets"][k]) for k in keys}
    if any(b[k] > a[k] for k in keys):
        return False
    return any(b[k] < a[k] for k in keys) or new["success"] > old["success"]


def target_record(payload: dict[str, Any]) -> dict[str, Any]:
    """The walker-target checks of one payload, its nominal gait-quality cost and its success."""
    nominal = next(c for c in payload["conditions"] if c["condition"] == "nominal")
    return {"targets": payload["walker_targets"], "nominal_cost": nominal["gait_quality_cost"],
            "success": payload["overall"]["success"], "success_low": payload["overall"]["success_low"],
            "success_high": payload["overall"]["success_high"]}


def targets_markdown(gait: str, names: list[str], records: list[dict[str, Any]]) -> str:
    head = ["target", "band"] + names
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k, t in records[0]["targets"].items():
        band = f"[{t['low']:.3g}, {t['high']:.3g}]"
        cells = []
        for r in records:
            v = r["targets"][k]
            cells.append(f"{v['value']:.3g} {'yes' if v['met'] else 'no'}")
        lines.append("| " + " | ".join([k, band] + cells) + " |")
    lines.append("| success over the set [95 % CI] | >= 0.8 | " + " | ".join(
        f"{r['success']:.2f} [{r['success_low']:.2f}, {r['success_high']:.2f}]" for r in records) + " |")
    lines.append("| nominal gait-quality cost | 0 | " + " | ".join(f"{r['nominal_cost']:.2f}" for r in records) + " |")
    return f"Walker targets, {gait} gait (nominal medians, success over the default set)\n\n" + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gait", choices=("straight", "circular"), required=True)
    ap.add_argument("--shipped", type=Path, default=None, help="the shipped genome (default: assets/genomes/<gait>.json)")
    ap.add_argument("--candidate", type=Path, action="append", required=True, help="candidate genome file (repeatable)")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("results/walker_targets"))
    args = ap.parse_args(argv)
    import time

    import numpy as np

    from nao_cpg_env import robustness as rb
    from nao_cpg_env.jsonio import write_json
    from nao_cpg_env.paths import asset_path

    shipped = args.shipped or asset_path("genomes", f"{args.gait}.json")
    paths = [Path(shipped)] + list(args.candidate)
    genomes = np.stack([rb.load_controller(p, args.gait)[1] for p in paths])
    t0 = time.perf_counter()
    payloads = rb.run_population(genomes, args.gait, seeds=rb.DEFAULT_SEEDS if args.seeds is None else args.seeds,
                                 workers=args.workers, progress=lambda m: print(m, flush=True))
    wall = time.perf_counter() - t0
    records = [target_record(p) for p in payloads]
    names = ["shipped"] + [f"candidate {i + 1}" for i in range(len(args.candidate))]
    verdicts = {names[i]: better_on_targets(records[0], records[i]) for i in range(1, len(names))}
    md = targets_markdown(args.gait, names, records)
    md += "\n" + "\n".join(f"{n} ({paths[i + 1]}): {'better' if verdicts[n] else 'not better'} on the targets than the shipped walker"
                           for i, n in enumerate(names[1:])) + "\n"
    for n, p in zip(names, payloads):
        md += f"\n{n}:\n\n" + rb.table_markdown(p)
    report = {"gait": args.gait, "controllers": dict(zip(names, map(str, paths))), "records": dict(zip(names, records)),
              "better_on_targets": verdicts, "wall_time_s": wall, "payloads": dict(zip(names, payloads))}
    write_json(args.out / f"{args.gait}.json", report)
    (args.out / f"{args.gait}.md").write_text(md)
    print(md)
    print(json.dumps({"better_on_targets": verdicts, "wall_time_s": wall}))
    print(f"wrote {args.out / (args.gait + '.json')} and .md")
    return 0
