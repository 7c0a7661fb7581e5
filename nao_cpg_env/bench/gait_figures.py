"""Cost of the gait-quality figures in the batched population path: ``evaluate`` of one population
on the probed model (the default, figures included) against the same evaluator on the plain model
(no probe sensors, no foot channels, no figures), interleaved, best of repeats.

    python scripts/bench/bench_gait_figures.py [--genomes 16] [--cycles 4] [--workers 2]

Prints the numbers and writes ``results/bench_gait_figures.json``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--genomes", type=int, default=16)
    ap.add_argument("--cycles", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    from nao_cpg_env import robot
    from nao_cpg_env.networks import paper_genome, paper_network
    from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
    from nao_cpg_env.jsonio import write_json

    net = paper_network("straight")
    rng = np.random.default_rng(0)
    base = np.clip(paper_genome("straight"), net.lower, net.upper)
    genomes = np.clip(base + 0.02 * (net.upper - net.lower) * rng.standard_normal((args.genomes, base.size)),
                      net.lower, net.upper)
    # falls off, so that both sides simulate every step
    kw = dict(n_cycles=args.cycles, min_torso_height=-np.inf, max_torso_tilt=np.inf)
    evaluators = {"probed": GenomeWalkEvaluator("straight", **kw),
                  "plain": GenomeWalkEvaluator("straight", model=robot.load_model(), **kw)}
    best = {k: np.inf for k in evaluators}
    for _ in range(args.repeats):
        for name, ev in evaluators.items():
            t0 = time.perf_counter()
            ev.evaluate(genomes, workers=args.workers)
            best[name] = min(best[name], time.perf_counter() - t0)
    report = {"genomes": args.genomes, "cycles": args.cycles, "workers": args.workers, "best_s": best,
              "overhead": best["probed"] / best["plain"] - 1.0, "load": os.getloadavg()}
    print(f"{args.genomes} genomes x {args.cycles} cycles, {args.workers} threads: probed {best['probed']:.2f} s, "
          f"plain {best['plain']:.2f} s, overhead {100 * report['overhead']:+.1f} % (load {report['load'][0]:.1f})")
    write_json(Path("results/bench_gait_figures.json"), report)

    return 0
