"""Speed of the staged GA: the whole straight protocol, the staged-simulation speed-up, the naive loop.

    python scripts/bench/bench_ga.py [--population 200 --generations 500] [--repeats 20] [--out results/bench_ga.json]

1. Wall time of the whole straight protocol (5 stages x population x generations, the
   paper's settings by default; serial backend, no figures) on the default reference.
2. Per stage, the time to score one generation of offspring (0.9 x population) with the
   stage simulator (only the stage's oscillators, hip-pitch outputs precomputed) against
   simulating the whole network each time, the results being equal (checked).
3. The naive loop: one ``net.simulate`` call per individual, timed on a sample and
   extrapolated to the protocol's evaluation count.
Prints the figures and writes them as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np



def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--population", type=int, default=200)
    ap.add_argument("--generations", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=20, help="timed generations per stage for the speed-up")
    ap.add_argument("--naive-sample", type=int, default=200, help="individuals timed one by one for the naive loop")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-protocol", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("results") / "bench_ga.json")
    args = ap.parse_args()

    from nao_cpg_env.networks import paper_network
    from optimizers.fitness import CPGObjective, FitWindow, load_periodic_reference
    from optimizers.ga import GASettings
    from optimizers.protocol import RunConfig, base_genome, run_protocol

    settings = GASettings(population=args.population, generations=args.generations)
    report: dict = {"population": args.population, "generations": args.generations, "cpu_count": os.cpu_count(),
                    "load_average_at_start": os.getloadavg()}
    net = paper_network("straight")
    ref = load_periodic_reference("straight")
    window = FitWindow.build(net, ref)
    genome, _, _ = base_genome(RunConfig(), net)

    # 2. staged vs whole-network scoring of one generation of offspring
    rng = np.random.default_rng(args.seed)
    stages = {}
    for k in range(1, 6):
        genes = np.array(net.stage_genes(k))
        values = net.lower[genes] + rng.random((settings.offspring, genes.size)) * (net.upper[genes] - net.lower[genes])
        staged = CPGObjective(net, window, genes, genome, stage=k)
        whole = CPGObjective(net, window, genes, genome, stage=None, joints=net.stage_joints(k))
        a, b = staged(values), whole(values)  # warm-up (compilation) and equality check
        finite = np.isfinite(a)
        if not np.array_equal(np.isfinite(b), finite) or not np.allclose(a[finite], b[finite], rtol=1e-12):
            raise SystemExit(f"stage {k}: staged and whole-network errors differ")
        times = {}
        for name, obj in (("staged", staged), ("whole_network", whole)):
            t0 = time.perf_counter()
            for _ in range(args.repeats):
                obj(values)
            times[name] = (time.perf_counter() - t0) / args.repeats
        stages[k] = {**{f"{n}_s_per_generation": v for n, v in times.items()},
                     "speedup": times["whole_network"] / times["staged"]}
        print(f"stage {k}: {settings.offspring} offspring scored in {1e3 * times['staged']:.2f} ms staged, "
              f"{1e3 * times['whole_network']:.2f} ms whole network: x{stages[k]['speedup']:.2f}")
    total_staged = sum(s["staged_s_per_generation"] for s in stages.values())
    total_whole = sum(s["whole_network_s_per_generation"] for s in stages.values())
    report["stages"] = stages
    report["staged_speedup_overall"] = total_whole / total_staged
    print(f"all five stages: x{report['staged_speedup_overall']:.2f} from simulating only each stage's oscillators")

    # 3. naive loop: one simulate call per individual
    G = net.lower + rng.random((args.naive_sample, net.n_genes)) * (net.upper - net.lower)
    net.simulate(G[:1], window.duration, return_status=True)
    t0 = time.perf_counter()
    for g in G:
        net.simulate(g, window.duration, return_status=True)
    per_ind = (time.perf_counter() - t0) / args.naive_sample
    report["naive_loop_s_per_individual"] = per_ind
    report["naive_loop_protocol_estimate_s"] = per_ind * 5 * settings.evaluations
    print(f"naive loop (one simulate call per individual, whole network): {1e3 * per_ind:.3f} ms each, "
          f"{per_ind * 5 * settings.evaluations:.0f} s for the protocol's {5 * settings.evaluations} evaluations")

    # 1. the whole protocol
    if not args.skip_protocol:
        with tempfile.TemporaryDirectory() as tmp:
            cfg = RunConfig(gait="straight", seed=args.seed, settings=settings)
            t0 = time.perf_counter()
            result = run_protocol(cfg, tmp, progress=False, figures=False)
            wall = time.perf_counter() - t0
        report["protocol_wall_s"] = wall
        report["protocol_evaluations"] = result["evaluations"]
        report["protocol_stage_seconds"] = [s["seconds"] for s in result["stages"]]
        report["protocol_stage_errors"] = [s["relative_error"] for s in result["stages"]]
        report["load_average_at_end"] = os.getloadavg()
        print(f"whole straight protocol ({result['evaluations']} evaluations, serial): {wall:.1f} s wall "
              f"(stages {', '.join(f'{s:.1f}' for s in report['protocol_stage_seconds'])} s); "
              f"load average {report['load_average_at_start'][0]:.1f} -> {report['load_average_at_end'][0]:.1f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
