"""Does the scale of the hip pitches' neurons decide whether a later stage can be fitted?

    python scripts/bench/neuron_scale.py --result results/pf/cycle_retime/straight_portfolio_s1/result.json \
        --stage 4 --peaks found 1.0 0.1 0.05 --out results/neuron_scale_s4.json

Stage 1 fits only the hip pitches' joint outputs ``c1 y_e - c2 y_f``; the neurons' own scale is free
(the output-scale symmetry, :func:`nao_cpg_env.fit.output_scaled`), and it is what every later stage
is driven by. For each peak (``found``: the run's genome as it is) the run's stage-1 genes are
output-scaled so that the hip-pitch neurons' largest output on the settled orbit is that peak
(:func:`nao_cpg_env.fit.rescale_neurons`; the hip pitches' settled shape is unchanged, their kept phase
searched again), and ``--stage`` is rerun alone on it with ``--variant`` (default the paper's GA),
once per ``--seeds``, on the run's objective and period fit. Prints one line per peak and seed and
writes them as JSON.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from nao_cpg_env import fit
from nao_cpg_env.jsonio import write_json


def main(argv=None) -> int:
    from optimizers.backends import make_backend
    from optimizers.stage_spread import finished_run, rerun, stage_optimizer
    from optimizers.staging import stage_plans

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--result", type=Path, required=True, help="result.json of a finished staged straight run")
    p.add_argument("--stage", type=int, choices=range(2, 6), default=None,
                   help="the stage to rerun; without it only the run's hip-pitch neuron peak and output gains are printed")
    p.add_argument("--peaks", nargs="+", default=["found", "1.0", "0.1", "0.05"],
                   help="hip-pitch neuron peaks to scale stage 1 to ('found': as the run left it)")
    p.add_argument("--variant", default="binary", help="a stage-spread variant (default: the paper's GA)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--out", type=Path, default=Path("results/neuron_scale.json"))
    args = p.parse_args(argv)
    peaks = []
    for text in args.peaks:
        try:
            peaks.append(None if text == "found" else float(text))
        except ValueError:
            raise SystemExit(f"--peaks: {text!r} is neither 'found' nor a number") from None
        if peaks[-1] is not None and not (np.isfinite(peaks[-1]) and peaks[-1] > 0):
            raise SystemExit(f"--peaks: {text} is not a positive number")
    run, net, genome, window = finished_run(args.result, [] if args.stage is None else [args.stage])
    hips = net.stage_joints(1)
    if args.stage is None:
        tonic, gains = fit.output_scale_genes(net, net.stage_genes(1))
        found = {"result": str(args.result), "neuron_peak": fit.neuron_peak(net, genome, hips, window.reference, window.dt),
                 "genes": {net.gene_names[i]: float(genome[i]) for i in tonic + gains}}
        print(f"{args.result}: hip-pitch neuron peak {found['neuron_peak']:.4g}, "
              + ", ".join(f"{n} {v:.4g}" for n, v in found["genes"].items()))
        write_json(args.out, found)
        return 0
    plans = stage_plans(net)
    report = {"result": str(args.result), "stage": args.stage, "variant": args.variant, "seeds": args.seeds,
              "run_stage_error": float(run["stages"][args.stage - 1]["relative_error"]), "rows": []}
    with make_backend("serial") as pool:
        for peak in peaks:
            g, record = genome.copy(), None
            if peak is not None:
                g, record = fit.rescale_neurons(net, genome, net.stage_genes(1), net.stage_joints(1), peak,
                                                window.reference, window.dt)
            search = rerun(run, net, window, g, plans[0], None, 0).objective(plans[0], g, 0.0, True, "term")
            values = g[plans[0].genes][None]
            shifts, _ = search.best_shifts(values)
            shift = float(shifts[0])
            stage1 = float(np.mean(search.per_joint(values, shift)))
            found = record["peak_after"] if record else fit.neuron_peak(net, g, hips, window.reference, window.dt)
            for seed in args.seeds:
                optimizer, _ = stage_optimizer(args.variant, pool)
                t0 = time.perf_counter()
                _, (res,) = rerun({**run, "stages": [{**run["stages"][0], "shift": shift}]}, net, window, g,
                                  plans[args.stage - 1], optimizer, seed).run()
                row = {"peak": peak, "seed": seed, "neuron_peak": found, "scale": record,
                       "stage1_shape_error": stage1, "shift": shift, "stage_error": float(res.relative_error),
                       "stage_error_per_joint": res.relative_error_per_joint, "evaluations": int(res.evaluations),
                       "seconds": time.perf_counter() - t0}
                report["rows"].append(row)
                print(f"peak {'found' if peak is None else f'{peak:g}':>6} (neurons {row['neuron_peak']:.4g}), seed {seed}: "
                      f"stage 1 {100 * stage1:.2f} %, stage {args.stage} {100 * res.relative_error:.2f} % "
                      f"({res.evaluations} evaluations, {row['seconds']:.0f} s)", flush=True)
                write_json(args.out, report)
    for peak in peaks:
        errors = [r["stage_error"] for r in report["rows"] if r["peak"] == peak]
        print(f"peak {'found' if peak is None else f'{peak:g}':>6}: stage {args.stage} median "
              f"{100 * float(np.median(errors)):.2f} %, range {100 * min(errors):.2f}-{100 * max(errors):.2f} % ({len(errors)} seeds)")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
