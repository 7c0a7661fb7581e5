"""Per-stage orbit errors and the rhythm targets of `nao-cpg rhythm` runs, beside the paper's figures.

    python scripts/bench/rhythm_table.py results/rhythm_window/*/rhythm_window.json \
        results/rhythm_paper/ga/rhythm_cycle.json --out results/rhythm_table.json

For every run (and its retimed genome where the run was made with ``--retime``): the stage
errors the run's optimizer reached (its objective), the per-stage errors of the settled orbit
(:func:`nao_cpg_env.fit.fit_record`'s ``orbit_per_joint``, averaged over each stage's joints,
at the orbit's own best phase), the whole network's window and orbit errors, the period over
100-120 s, whether the fit holds there (late error <= 1.2 x the fit error), and the left hip
pitch's mean posture and swing over the orbit window against the reference's. Prints a
markdown table and writes the rows as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from nao_cpg_env import fit, paper
from nao_cpg_env.networks import paper_network
from optimizers.rhythm import run_label

DT = 0.01


def posture(net, genome, reference, joint: str = "LHipPitch") -> dict:
    """Mean and swing (max - min) of ``joint`` over the orbit window (20-32 s), and the reference's."""
    window = fit.window_for("cycle", net, reference, DT)
    y, _ = net.simulate(np.asarray(genome, dtype=float)[None], float(window.times[-1]) + DT, dt=DT, return_status=True,
                        check_bounds=False)
    k = list(net.joint_names).index(joint)
    out = y[0][window.rows][:, k]
    ref = reference.cycle[:, list(reference.joint_names).index(joint)]
    return {"joint": joint, "mean": float(out.mean()), "swing": float(np.ptp(out)),
            "reference_mean": float(ref.mean()), "reference_swing": float(np.ptp(ref))}


def stage_orbit_errors(net, genome, reference) -> tuple[list[float], dict]:
    record = fit.fit_record(net, np.asarray(genome, dtype=float), reference)
    per_joint = record["orbit_per_joint"]
    names = list(net.joint_names)
    return [float(np.mean([per_joint[names[j]] for j in net.stage_joints(k)])) for k in range(1, 6)], record


def rows_of(path: Path) -> list[dict]:
    summary = json.loads(path.read_text())
    period_fit = summary.get("period_fit", "term")
    label = run_label(summary["objective"], period_fit, summary.get("neuron_peak"), summary.get("circular_inhibition", "straight"))
    objective = summary["objective"] if period_fit == "term" else f"{summary['objective']} ({period_fit})"
    rows = []
    for run in summary["runs"]:
        net = paper_network(run["gait"])
        reference = fit.load_periodic_reference(run["gait"])
        genome = run.get("genome")
        if genome is None:  # older summaries: the genome is in the run's result.json
            result = path.parent / label / f"{run['gait']}_{run['optimizer']}_s{run['seed']}" / "result.json"
            genome = json.loads(result.read_text())["genome"]
        variants = [("as fitted", genome, run["left_running"])]
        head = {"file": str(path), "gait": run["gait"], "optimizer": run["optimizer"], "seed": run["seed"],
                "objective": objective}
        fitted = [s["error"] for s in run["stages"]]
        if "retimed" in run and "error" not in run["retimed"]:
            variants.append((f"retimed x{run['retimed']['retime']['factor']:.4f}", run["retimed"]["genome"],
                             run["retimed"]["left_running"]))
        elif "retimed" in run:
            rows.append({**head, "variant": "retimed", "error": f"not retimed: {run['retimed']['error']}"})
        for name, g, lr in variants:
            if lr.get("diverged"):  # the whole network, integrated at its default substeps, blows up
                rows.append({**head, "variant": name, "stage_errors_fitted": fitted, "run_seconds": run.get("seconds"),
                             "error": "the whole network's CPG diverges at its default substeps"})
                continue
            stages, record = stage_orbit_errors(net, g, reference)
            rows.append({**head, "variant": name, "stage_errors_fitted": fitted, "stage_orbit_errors": stages,
                         "window_error": record["window_error"], "orbit_error": record["orbit_error"],
                         "orbit_shape_error": record["orbit_shape_error"], "settled": record["settled"],
                         "period_drift_relative": None if record.get("period_drift") is None
                         else record["period_drift"] / reference.period,
                         "period_late": lr.get("period"), "period_error_late": lr.get("period_error"),
                         "hold_ratio": lr.get("hold_ratio"), "fit_holds": lr.get("fit_holds"),
                         "amplitude_holds": lr.get("amplitude_holds"), "run_seconds": run.get("seconds"),
                         "hip_pitch_posture": posture(net, g, reference)})
    return rows


def markdown(rows: list[dict]) -> str:
    paper_row = " / ".join(f"{100 * e:.1f}" for e in paper.STAGE_ERRORS)
    lines = [f"paper (window, 5 stages): {paper_row} %", "",
             "| gait | optimizer | objective | seed | genome | stage errors, fitted (%) | stage errors, settled orbit (%) "
             "| window % | orbit % | drift, orbit window | period 100-120 s | late/fit | holds |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            fitted = " / ".join(f"{100 * e:.1f}" for e in r.get("stage_errors_fitted", []))
            lines.append(f"| {r['gait']} | {r['optimizer']} | {r['objective']} | {r['seed']} | {r['variant']} | "
                         f"{fitted} | {r['error']} | | | | | | no |")
            continue
        fitted = " / ".join(f"{100 * e:.1f}" for e in r["stage_errors_fitted"])
        orbit = " / ".join(f"{100 * e:.1f}" for e in r["stage_orbit_errors"])
        period = "-" if r["period_late"] is None else f"{r['period_late']:.4f} s ({100 * r['period_error_late']:+.2f} %)"
        hold = "-" if r["hold_ratio"] is None else f"{r['hold_ratio']:.2f}"
        drift = "-" if r.get("period_drift_relative") is None else f"{100 * r['period_drift_relative']:+.2f} %"
        lines.append(f"| {r['gait']} | {r['optimizer']} | {r['objective']} | {r['seed']} | {r['variant']} | {fitted} | "
                     f"{orbit} | {100 * r['window_error']:.1f} | {100 * r['orbit_error']:.1f} | {drift} | {period} | {hold} | "
                     f"{'yes' if r['fit_holds'] and r['amplitude_holds'] else 'no'} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("summaries", nargs="+", type=Path, help="rhythm_<objective>.json files")
    p.add_argument("--out", type=Path, default=Path("results/rhythm_table.json"))
    args = p.parse_args(argv)
    rows = [r for path in args.summaries for r in rows_of(path)]
    md = markdown(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"paper_stage_errors": list(paper.STAGE_ERRORS), "rows": rows}, indent=1))
    args.out.with_suffix(".md").write_text(md)
    print(md)
    print(f"wrote {args.out} and {args.out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
