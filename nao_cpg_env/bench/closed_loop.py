"""Benchmark the controller seam inside the batched physics against the open-loop population path.

In one run, interleaved (a load change hits all alike), on the same population:
(a) ``GenomeWalkEvaluator.evaluate`` (today's open-loop path: the CPG simulated whole,
    then ``mujoco.batch`` rollouts in 250-step chunks);
(b) the same genomes through the seam: :class:`~nao_cpg_env.controllers.OpenLoopCPG`
    stepped every control period inside the physics (:mod:`nao_cpg_env.envs.closed_loop`),
    reading the CPG outputs the evaluator integrates for the fit error (``share_open_loop``);
    its results must equal (a)'s bit for bit (checked, reported);
(b1) as (b), the controller integrating its own CPG (``share_open_loop=False``: the CPG twice);
(c0) closed loop with zero gains (its warm-up read from the evaluator's, as in (b)): :class:`~nao_cpg_env.controllers.AttitudeFeedbackCPG` reads
    the sensors and steps every control period, but its walks are (a)'s, so the physics costs
    the same and the difference is the closed-loop machinery alone;
(c) closed loop: :class:`~nao_cpg_env.controllers.AttitudeFeedbackCPG` (reads the torso
    angles and gyrometer every period), ideal sensors;
(d) as (c) with NAO-like sensors (noise and a one-cycle delay).
(e) closed loop: the shipped steering controller's kinds and gains (``assets/genomes/<gait>_steer.json``:
    the joint-space reflexes, on this population's genomes), ideal sensors.

Falls are switched off for the timing (every simulation runs every step, so all paths
simulate the same number of steps; a rollout that fails, e.g. a diverging CPG, still stops
early, and each path's count of failed rollouts is reported). The walks of (c) and (d) differ
from (a)'s, and a walk that has fallen (lying on the floor, more contacts) costs more physics
per step, so their ratios mix the controller's cost with the physics'. Throughput = physics
steps of the population per second; each path's best round and the median over rounds of
the same round's (a) time over its own are reported.
Prints the figures and writes ``results/bench_closed_loop.json``.

    python scripts/bench/bench_closed_loop.py                     # default: 16 genomes, 2 threads, 3 rounds
    python scripts/bench/bench_closed_loop.py --population 8 --repeats 1   # quick look
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import mujoco
import numpy as np

from nao_cpg_env.bench import cpu_steal_seconds, steal_report
from nao_cpg_env.controller_file import read_controller
from nao_cpg_env.controllers import AttitudeFeedbackCPG, FeedbackCPG, OpenLoopCPG
from nao_cpg_env.envs.closed_loop import NAO_LIKE_SENSORS, evaluate_controllers
from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
from nao_cpg_env.genomes import resolve_genome
from nao_cpg_env.jsonio import write_json
from nao_cpg_env.paper import GAITS
from nao_cpg_env.paths import asset_path

NO_FALLS = dict(min_torso_height=-np.inf, max_torso_tilt=np.inf)
#: Gains of the closed-loop controller timed in (c) and (d) (any non-zero values: only the cost is measured).
BENCH_GAINS = (0.2, 0.02, 0.2, 0.02)
#: The shipped steering controller of each gait, whose kinds and gains (e) runs on the population.
STEER_CONTROLLERS = {gait: ("genomes", f"{gait}_steer.json") for gait in GAITS}


def population(genome: np.ndarray, lower: np.ndarray, upper: np.ndarray, n: int, scale: float, seed: int) -> np.ndarray:
    """``genome`` and ``n - 1`` perturbations of it (``scale`` x gene range, inside the bounds)."""
    rng = np.random.default_rng(seed)
    noise = scale * (upper - lower) * rng.standard_normal((n - 1, genome.size))
    return np.vstack([genome, np.clip(genome + noise, lower, upper)])


def same_results(a: list[dict], b: list[dict]) -> tuple[bool, list[str]]:
    """Whether two result lists are equal entry by entry (NaN equal to NaN); the differing keys."""
    diff = set()
    for x, y in zip(a, b):
        for k in x:
            u, v = x[k], y.get(k)
            if isinstance(u, float) and isinstance(v, float) and np.isnan(u) and np.isnan(v):
                continue
            if u != v:
                diff.add(k)
    return not diff and len(a) == len(b), sorted(diff)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--genome", default=None, help="genome file (default: the shipped straight walker)")
    ap.add_argument("--gait", default="straight")
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--n-cycles", type=int, default=2)
    ap.add_argument("--scale", type=float, default=0.01, help="perturbation of the population, x gene range")
    ap.add_argument("--out", default="results/bench_closed_loop.json")
    args = ap.parse_args(argv)

    gait = args.gait
    genome = resolve_genome(args.genome, gait)
    path = args.genome or f"shipped {gait} genome"
    timing = GenomeWalkEvaluator(gait, n_cycles=args.n_cycles, **NO_FALLS)
    falls = GenomeWalkEvaluator(gait, n_cycles=args.n_cycles)
    pop = population(genome, timing.net.lower, timing.net.upper, args.population, args.scale, seed=0)
    kw = dict(control_period=timing.cpg_dt, cpg_dt=timing.cpg_dt, cpg_warmup=timing.cpg_warmup)
    open_loop = lambda rows: OpenLoopCPG(rows, gait, **kw)
    attitude = lambda rows: AttitudeFeedbackCPG(rows, BENCH_GAINS, gait, **kw)
    zero = lambda rows: AttitudeFeedbackCPG(rows, np.zeros(len(BENCH_GAINS)), gait, **kw)
    steer = read_controller(asset_path(*STEER_CONTROLLERS[gait]))
    reflexes = lambda rows: FeedbackCPG(rows, steer.gains, gait, kinds=steer.kinds, **kw)

    # bit-identity, with the default fall thresholds and without
    checks = {}
    for name, ev in (("default_falls", falls), ("no_falls", timing)):
        ra, sa = ev.evaluate_with_states(pop, workers=args.workers)
        for share in (True, False):
            rb, sb = evaluate_controllers(ev, pop, open_loop, workers=args.workers, share_open_loop=share)
            same, keys = same_results(ra, rb)
            checks[name if share else f"{name}, own CPG"] = {
                "results_identical": same, "differing_keys": keys,
                "final_states_identical": bool(np.array_equal(sa, sb)),
                "max_state_difference": float(np.nanmax(np.abs(sa - sb))),
                "falls": int(sum(r["fell"] for r in ra))}

    paths = {
        "evaluate (open loop, today)": lambda: timing.evaluate(pop, workers=args.workers),
        "seam, OpenLoopCPG": lambda: evaluate_controllers(timing, pop, open_loop, workers=args.workers),
        "seam, OpenLoopCPG, its own CPG": lambda: evaluate_controllers(timing, pop, open_loop, workers=args.workers,
                                                                       share_open_loop=False),
        "seam, AttitudeFeedbackCPG, zero gains": lambda: evaluate_controllers(timing, pop, zero, workers=args.workers),
        "seam, AttitudeFeedbackCPG, ideal sensors": lambda: evaluate_controllers(timing, pop, attitude, workers=args.workers),
        "seam, AttitudeFeedbackCPG, NAO-like sensors": lambda: evaluate_controllers(timing, pop, attitude, workers=args.workers, sensors=NAO_LIKE_SENSORS),
        f"seam, {'+'.join(steer.kinds)} (shipped gains), ideal sensors": lambda: evaluate_controllers(timing, pop, reflexes, workers=args.workers),
    }
    for fn in paths.values():  # compile and warm caches once
        fn()
    steal0, t_start = cpu_steal_seconds(), time.perf_counter()
    best = dict.fromkeys(paths, np.inf)
    rounds = {name: [] for name in paths}
    failed = {}
    for _ in range(args.repeats):
        for name, fn in paths.items():
            t0 = time.perf_counter()
            out = fn()
            rounds[name].append(time.perf_counter() - t0)
            best[name] = min(best[name], rounds[name][-1])
            results = out[0] if isinstance(out, tuple) else out
            failed[name] = int(sum(r["failed"] for r in results))  # a failed rollout stops early: fewer steps
    steal = steal_report(steal0, time.perf_counter() - t_start)
    steps = args.population * timing.n_steps
    base = best["evaluate (open loop, today)"]
    # the same round's (a) over each path's time: a load change within the run hits both alike
    per_round = {name: np.array(rounds["evaluate (open loop, today)"]) / np.array(t) for name, t in rounds.items()}
    ratio = {name: float(np.median(r)) for name, r in per_round.items()}
    spread = {name: [float(np.min(r)), float(np.percentile(r, 25)), float(np.percentile(r, 75)), float(np.max(r))]
              for name, r in per_round.items()}
    rows = {name: {"seconds": t, "physics_steps_per_second": steps / t, "throughput_vs_evaluate": base / t,
                   "median_round_ratio": ratio[name], "round_ratio_min_q1_q3_max": spread[name],
                   "round_seconds": rounds[name], "failed_rollouts": failed[name]} for name, t in best.items()}

    print(f"{args.population} genomes x {timing.n_steps} physics steps ({args.n_cycles} cycles), {args.workers} threads, "
          f"best of {args.repeats} (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
          + ("" if steal["cpu_steal_fraction"] is None else f"; {100 * steal['cpu_steal_fraction']:.1f} % of the CPU time stolen by the host")
          + ")")
    for name, r in rows.items():
        print(f"  {name:45s} {r['seconds']:7.2f} s  {r['physics_steps_per_second']:9.0f} steps/s  x{r['throughput_vs_evaluate']:.3f}"
              f"  (rounds: median x{r['median_round_ratio']:.3f}, quartiles {r['round_ratio_min_q1_q3_max'][1]:.3f}-"
              f"{r['round_ratio_min_q1_q3_max'][2]:.3f}, all {r['round_ratio_min_q1_q3_max'][0]:.3f}-"
              f"{r['round_ratio_min_q1_q3_max'][3]:.3f}; {r['failed_rollouts']} failed rollouts)")
    for name, c in checks.items():
        print(f"  seam open loop == evaluate ({name}, {c['falls']} falls): results {c['results_identical']}, "
              f"final states {c['final_states_identical']}")
    payload = {
        "population": args.population, "workers": args.workers, "repeats": args.repeats, "n_cycles": args.n_cycles,
        "physics_steps_per_rollout": timing.n_steps, "control_period": timing.cpg_dt, "gait": gait, "genome": path,
        "bench_gains": list(BENCH_GAINS), "timings": rows, "bit_identity": checks,
        "load_average": os.getloadavg()[0], "cpus": os.cpu_count(), **steal,
        "versions": {"python": platform.python_version(), "mujoco": mujoco.__version__, "numpy": np.__version__},
    }
    write_json(args.out, payload)
    print(f"wrote {args.out}")
    ok = all(c["results_identical"] and c["final_states_identical"] for c in checks.values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
