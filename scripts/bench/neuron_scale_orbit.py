"""Did a ``--neuron-peak`` run keep its hip pitches' orbit? (the check ``fit.rescale_neurons`` now makes)

    python scripts/bench/neuron_scale_orbit.py results/pf_peak_s2/cycle_retime_peak0.05/straight_portfolio_s2/result.json \
        --out results/neuron_scale_orbit.json

For each finished straight run made with ``--neuron-peak`` (its ``result.json``): the stage-1 genes are
scaled back by the recorded factor (:func:`nao_cpg_env.fit.output_scaled`) and the hip pitches' orbit of
the run's genome is compared with the unscaled one's (:func:`nao_cpg_env.fit.orbit_difference`, both from
the network's fixed start), against :data:`nao_cpg_env.fit.ORBIT_KEPT_TOLERANCE`. Prints a line per run
and writes them as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from nao_cpg_env import fit
from nao_cpg_env.jsonio import write_json
from nao_cpg_env.networks import paper_network


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", type=Path, nargs="+", help="result.json files of straight --neuron-peak runs")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    net = paper_network("straight")
    ref = fit.load_periodic_reference("straight", require_periodic=True)
    genes, hips = net.stage_genes(1), net.stage_joints(1)
    rows = []
    for path in args.results:
        run = json.loads(path.read_text())
        record = (run.get("stages") or [{}])[0].get("neuron_scale")
        if run.get("gait") != "straight" or not record:
            raise ValueError(f"{path}: not a straight run made with --neuron-peak (no stages[0].neuron_scale)")
        genome = np.asarray(run["genome"], dtype=float)
        unscaled = fit.output_scaled(net, genome, 1.0 / record["factor"], genes)
        difference = fit.orbit_difference(net, unscaled, genome, hips, ref)
        rows.append({"result": str(path), "factor": record["factor"], "orbit_difference": difference,
                     "orbit_kept": bool(difference <= fit.ORBIT_KEPT_TOLERANCE)})
        print(f"{path}: factor {record['factor']:.4g}, orbit difference {100 * difference:.3f} % "
              f"({'kept' if rows[-1]['orbit_kept'] else 'LEFT'})", flush=True)
    write_json(args.out, {"tolerance": fit.ORBIT_KEPT_TOLERANCE, "runs": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
