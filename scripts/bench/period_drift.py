"""The cycle objective's period drift of fitted genomes, and how their period goes on to settle.

    python scripts/bench/period_drift.py results/rhythm_retime_*/cycle_retime/*/result.json \
        --out results/period_drift.json

For every ``result.json`` (or genome file): the genome's fit under the current cycle objective
(:func:`nao_cpg_env.fit.fit_record` at the run's recorded substeps) against the orbit error the file
recorded, the period drift over the orbit window (last hip-pitch crossing interval minus the first)
and its term, and the same rhythm measurement over orbit-length windows starting every reference
period up to ``--until`` s, which shows whether and where the period settles. Prints one line per file and writes
the rows as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from nao_cpg_env import fit
from nao_cpg_env.genomes import read_genome
from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.networks import paper_network

DT = 0.01


def later_windows(net, genome, reference, substeps, start: float, until: float) -> list[dict]:
    """The cycle objective's rhythm measurement (:func:`nao_cpg_env.fit.measure_rhythm` on the left
    hip pitch) over orbit-length windows starting at ``start`` and every reference period after,
    up to ``until``: each window's mean period and period drift."""
    y, _ = net.simulate(np.asarray(genome, dtype=float)[None], until, dt=DT, return_status=True, check_bounds=False,
                        substeps=substeps)
    t = net.times(until, DT)
    hip = y[0][:, CPG_JOINTS.index(fit.RHYTHM_JOINT)]
    level = fit.rhythm_level(reference)
    n = int(round(reference.period / DT))
    first = int(np.searchsorted(t, start - 1e-9))
    out = []
    for k in range(first, hip.size - fit.ORBIT_CYCLES * n + 1, n):
        period, _, drift = fit.measure_rhythm(hip[None, k : k + fit.ORBIT_CYCLES * n], DT, level, float(t[k]))
        out.append({"start": round(float(t[k]), 6), "period": float(period[0]), "period_drift": float(drift[0])})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("files", nargs="+", type=Path)
    p.add_argument("--until", type=float, default=62.0, help="CPG time (s) up to which later windows are measured")
    p.add_argument("--out", type=Path, default=Path("results/period_drift.json"))
    args = p.parse_args(argv)
    rows = []
    for path in args.files:
        record = json.loads(path.read_text())
        gait = record.get("gait")
        if gait is None:
            raise SystemExit(f"{path}: no 'gait' in the file")
        net = paper_network(gait)
        reference = fit.load_periodic_reference(gait)
        genome = read_genome(path, net)
        substeps = (record.get("integration") or {}).get("substeps", "auto")
        try:
            now = fit.fit_record(net, genome, reference, DT, substeps)
        except ValueError as err:  # e.g. the whole network diverges
            rows.append({"file": str(path), "error": str(err)})
            print(f"{path}: {err}")
            continue
        recorded = (record.get("fit") or {}).get("orbit_error")
        windows = later_windows(net, genome, reference, substeps, fit.ORBIT_SETTLE, args.until)
        row = {"file": str(path), "gait": gait, "substeps": substeps, "recorded_orbit_error": recorded,
               "orbit_error": now["orbit_error"], "period": now["period"], "period_drift": now["period_drift"],
               "period_drift_relative": None if now["period_drift"] is None else now["period_drift"] / reference.period,
               "period_drift_term": now["period_drift_term"], "settled": now["settled"],
               "later_windows": windows}
        rows.append(row)
        drift = "-" if now["period_drift"] is None else f"{100 * row['period_drift_relative']:+.3f} %"
        rec = "-" if recorded is None else f"{100 * recorded:.2f} %"
        orbit = "-" if now["orbit_error"] is None else f"{100 * now['orbit_error']:.2f} %"
        print(f"{path}: drift {drift}, term {100 * (now['period_drift_term'] or 0):.2f} %, orbit {rec} -> {orbit}, "
              f"settled {now['settled']}; window periods / drifts from {fit.ORBIT_SETTLE:.0f} s: "
              + " ".join(f"{w['period']:.4f}/{w['period_drift']:+.4f}" for w in windows[::3]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"period_drift_tolerance": fit.PERIOD_DRIFT_TOLERANCE,
                                    "cycle_objective_version": fit.CYCLE_OBJECTIVE_VERSION, "rows": rows}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
