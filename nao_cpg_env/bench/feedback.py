"""Open loop against each feedback kind and all together, on the robustness benchmark's conditions and seeds.

    python scripts/bench/bench_feedback.py --controller open=assets/genomes/straight.json \\
        --controller all=results/feedback/straight_all/controller.json ... [--residual ppo=shipped] \\
        [--conditions A,B] [--out results/feedback]

Each controller (a genome file: open loop, fast path; a controller file: closed loop) walks the
chosen conditions of the versioned default set (default: all of them) with the benchmark's seeds
and cycles. Per controller: success over the conditions with its Wilson 95 % interval, success
per condition, its run-by-run difference from the first controller's (the same
seeds: :func:`~nao_cpg_env.robustness.paired_difference`), the nominal walk's medians of forward distance per cycle, lateral drift per metre
and cost of transport, the benchmark's wall time, and the compute its tuning took (evaluations,
wall time, from the ``result.json`` next to a tuned controller file; a residual policy's training
steps and wall time from its ``config.json``). Writes
``OUT/feedback_comparison.json`` (after every controller, so a cut run keeps what it finished),
``OUT/<name>/robustness.json`` and a markdown table ``OUT/feedback_comparison.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

NOMINAL_FIGURES: tuple[str, ...] = ("forward_per_cycle", "lateral_drift_per_metre", "cost_of_transport")


def summary(payload: dict[str, Any]) -> dict[str, Any]:
    """What the comparison reports of one controller's robustness payload."""
    by = {c["condition"]: c for c in payload["conditions"]}
    out = {"overall": payload["overall"],
           "conditions": {n: {k: c[k] for k in ("walked", "fell", "diverged", "success", "success_low", "success_high")}
                          for n, c in by.items()}}
    if "nominal" in by:
        out["nominal"] = {k: by["nominal"]["figures"][k] for k in NOMINAL_FIGURES}
    return out


def tuning_compute(controller: Path) -> dict[str, Any] | None:
    """Evaluations and wall time of the tuning that made ``controller`` (its folder's result.json), or None."""
    result = controller.parent / "result.json"
    if controller.name != "controller.json" or not result.is_file():
        return None
    r = json.loads(result.read_text())
    return {"evaluations": r.get("evaluations"), "wall_time_s": r.get("wall_time_s"), "optimizer": r.get("optimizer"),
            "training_runs_per_evaluation": r.get("training_runs_per_evaluation"), "best_training": r.get("best"),
            "open_loop_training": r.get("open_loop")}


def table(report: dict[str, Any]) -> str:
    rows = report["controllers"]
    names = list(rows)
    conds = list(next(iter(rows.values()))["conditions"]) if rows else []
    head = ["controller", "success [95 % CI]", "walked/fell/div.", f"paired vs {names[0] if names else '-'} [95 % CI], McNemar p"] \
        + conds + ["fwd m/cycle", "drift/m", "CoT", "tuning evals", "tuning s", "bench s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for n in names:
        r = rows[n]
        o, nom, tc = r["overall"], r.get("nominal", {}), r.get("tuning") or {}
        cells = [n, f"{o['success']:.2f} [{o['success_low']:.2f}, {o['success_high']:.2f}]",
                 f"{o['walked']}/{o['fell']}/{o['diverged']}"]
        d = r.get("against_first", {}).get("paired")
        cells.append(f"{d['difference']:+.3f} [{d['difference_low']:+.3f}, {d['difference_high']:+.3f}], {d['mcnemar_p']:.2g}"
                     if d else "-")
        cells += [f"{r['conditions'][c]['walked']}/{r['conditions'][c]['walked'] + r['conditions'][c]['fell']}" for c in conds]
        cells += [f"{nom.get(k, float('nan')):.3f}" for k in NOMINAL_FIGURES]
        cells += [str(tc.get("evaluations", "-")), f"{tc['wall_time_s']:.0f}" if tc.get("wall_time_s") else "-",
                  f"{r['wall_time_s']:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def training_compute(spec) -> dict[str, Any] | None:
    """Environment steps and wall time of a residual policy's training (its ``config.json``), or None."""
    model = (getattr(spec, "provenance", None) or {}).get("model")
    config = Path(model).parent / "config.json" if model else None
    if config is None or not config.is_file():
        return None
    c = json.loads(config.read_text())
    return {"evaluations": c.get("timesteps"), "unit": "env steps", "wall_time_s": c.get("seconds"), "algo": c.get("algo")}


def main(argv=None, residual_loader=None) -> int:
    """``residual_loader(ref) -> spec``: how ``--residual`` entries load (the script passes
    ``optimizers.rl``'s; this package does not import it)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", action="append", required=True, metavar="NAME=FILE",
                    help="a controller to compare (genome or controller file); repeatable, in order")
    ap.add_argument("--residual", action="append", default=[], metavar="NAME=MODEL.zip|shipped",
                    help="a residual policy over the genome it was trained on, stepped closed loop (repeatable)")
    ap.add_argument("--conditions", default=None, metavar="A,B,...", help="default: the whole versioned set")
    ap.add_argument("--sensors", action="append", default=[], metavar="NAME",
                    help="walk controller NAME with NAO-like sensors as well (as NAME+nao-like)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per condition (default: the benchmark's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cycles", type=int, default=None, help="gait cycles per run (default: the benchmark's; fewer only to try the script)")
    ap.add_argument("--out", type=Path, default=Path("results/feedback"))
    args = ap.parse_args(argv)
    from nao_cpg_env import robustness as rb
    from nao_cpg_env.controller_file import read_controller
    from nao_cpg_env.envs.closed_loop import SENSOR_SETTINGS
    from nao_cpg_env.jsonio import write_json

    names = None if args.conditions is None else [c.strip() for c in args.conditions.split(",") if c.strip()]
    rb.select_conditions(names)
    jobs = []
    for item in args.controller:
        name, eq, path = item.partition("=")
        if not eq:
            raise SystemExit(f"--controller {item!r}: expected NAME=FILE")
        jobs.append((name, Path(path), "ideal", False))
        if name in args.sensors:
            jobs.append((f"{name}+nao-like", Path(path), "nao-like", False))
    for item in args.residual:
        name, eq, ref = item.partition("=")
        if not eq or residual_loader is None:
            raise SystemExit(f"--residual {item!r}: expected NAME=MODEL.zip (and the rl extra)")
        jobs.append((name, ref, "ideal", True))
        if name in args.sensors:
            jobs.append((f"{name}+nao-like", ref, "nao-like", True))
    seeds = args.seeds or rb.DEFAULT_SEEDS
    report: dict[str, Any] = {"version": rb.ROBUSTNESS_VERSION, "seeds": seeds, "base_seed": rb.BASE_SEED,
                              "n_cycles": args.cycles or rb.N_CYCLES, "conditions": names or list(rb.CONDITION_NAMES),
                              "workers": args.workers, "load_before": os.getloadavg(), "controllers": {}}
    first_runs = None
    for name, path, sensors, residual in jobs:
        spec = residual_loader(path) if residual else read_controller(path)
        t0 = time.perf_counter()
        payload = rb.run_controller(spec, conditions=names, seeds=seeds, workers=args.workers, sensors=SENSOR_SETTINGS[sensors],
                                    n_cycles=args.cycles or rb.N_CYCLES,
                                    progress=lambda m, _n=name: print(f"[{_n}] {m}", flush=True))
        wall = time.perf_counter() - t0
        write_json(args.out / name / "robustness.json", payload)
        row = summary(payload)
        row.update({"file": str(path), "kinds": list(spec.kinds), "sensors": sensors if spec.closed_loop else None,
                    "gains": dict(zip(spec.gain_names, map(float, spec.gains))), "wall_time_s": wall,
                    "load_after": os.getloadavg(),
                    "tuning": training_compute(spec) if residual else tuning_compute(path)})
        first = next(iter(report["controllers"].values()), row)["overall"]
        o = row["overall"]
        row["against_first"] = {"falls": o["fell"] + o["diverged"], "first_falls": first["fell"] + first["diverged"],
                                "intervals_disjoint": bool(o["success_low"] > first["success_high"]
                                                           or o["success_high"] < first["success_low"])}
        if first_runs is None:
            first_runs = payload["runs"]
        else:  # the same conditions and seeds: each run against its pair
            row["against_first"]["paired"] = rb.paired_difference(first_runs, payload["runs"])
        report["controllers"][name] = row
        write_json(args.out / "feedback_comparison.json", report)
        (args.out / "feedback_comparison.md").write_text(table(report))
        o = row["overall"]
        print(f"{name}: {o['walked']}/{o['walked'] + o['fell']} walked ({o['success']:.2f} [{o['success_low']:.2f}, "
              f"{o['success_high']:.2f}]), {o['diverged']} diverged, {wall:.0f} s", flush=True)
        if "paired" in row["against_first"]:
            d = row["against_first"]["paired"]
            print(f"  against {next(iter(report['controllers']))}, run by run: {d['second_only']} walked only here, "
                  f"{d['first_only']} only there; difference {d['difference']:+.3f} [{d['difference_low']:+.3f}, "
                  f"{d['difference_high']:+.3f}], McNemar p = {d['mcnemar_p']:.3g}", flush=True)
    print(table(report))
    return 0
