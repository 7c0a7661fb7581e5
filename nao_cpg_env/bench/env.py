"""Benchmark the environments against raw MuJoCo on the same model and controls.

(a) ``NaoCPG-v0.step`` (CPG + targets + rollout + metrics) vs a Python ``mj_step`` loop
    applying the same controls (target: overhead <= 15 %);
(b) ``evaluate_population`` of a population at 1 and 2 threads vs ``mujoco.rollout``
    of the same controls on as many threads (target: >= 90 % of its throughput);
(c) ``NaoCPGResidual-v0`` env steps per second (bare and through ``gymnasium.make``).

Falls are switched off in (a) and (b) (thresholds at -inf / +inf) so that both sides
simulate every step; (b) also reports the population with the default fall thresholds,
where fallen genomes stop early. Prints the figures and writes ``results/bench_env.json``.

    python scripts/bench/bench_env.py                      # full (about 2-3 minutes on 2 cores)
    python scripts/bench/bench_env.py --population 20 --repeats 2   # quick look
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import gymnasium
import mujoco
import mujoco.rollout
import numpy as np


import nao_cpg_env  # noqa: F401  (registers the environments)
from nao_cpg_env import evaluate_population, robot
from nao_cpg_env.networks import paper_genome, paper_network
from nao_cpg_env.population import evaluator_for
from nao_cpg_env.paper import GAITS

NO_FALLS = dict(min_torso_height=-np.inf, max_torso_tilt=np.inf)


def population(gait: str, n: int, scale: float, seed: int) -> np.ndarray:
    """The paper genome and ``n - 1`` perturbations of it (``scale`` x gene range, inside the bounds)."""
    net = paper_network(gait)
    base = np.clip(paper_genome(gait), net.lower, net.upper)
    rng = np.random.default_rng(seed)
    noise = scale * (net.upper - net.lower) * rng.standard_normal((n - 1, net.n_genes))
    return np.vstack([base, np.clip(base + noise, net.lower, net.upper)])


def best_of(fns, repeats: int) -> list[float]:
    """Best wall time of each function over ``repeats`` rounds, run interleaved (a load change hits all alike)."""
    best = [np.inf] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


def bench_step(gait: str, n_cycles: int, repeats: int) -> dict:
    env = gymnasium.make("NaoCPG-v0", gait=gait, n_cycles=n_cycles, **NO_FALLS).unwrapped
    genome = population(gait, 1, 0.0, 0)[0]
    action = env.genome_to_action(genome)
    env.reset(seed=0)
    env.step(action)  # warm-up (JIT, caches)
    ev = env.evaluator
    ctrl = ev.control_sequences(np.clip(env.action_to_genome(action), env.genome_lower, env.genome_upper))[0]
    model, data = ev.model, mujoco.MjData(ev.model)

    def raw():
        mujoco.mj_resetDataKeyframe(model, data, ev.keyframe)
        for k in range(ev.n_steps):
            data.ctrl[:] = ctrl[k]
            mujoco.mj_step(model, data)

    t_env, t_raw = best_of([lambda: env.step(action), raw], repeats)
    return {"gait": gait, "n_cycles": n_cycles, "physics_steps": ev.n_steps, "env_step_s": t_env, "raw_mj_step_loop_s": t_raw,
            "overhead": t_env / t_raw - 1.0, "target_overhead_max": 0.15}


def bench_population(gait: str, n: int, n_cycles: int, repeats: int, threads: list[int]) -> dict:
    genomes = population(gait, n, 0.02, 1)
    ev = evaluator_for(gait, n_cycles=n_cycles, **NO_FALLS)
    ctrl = ev.control_sequences(genomes)
    ok = np.all(np.isfinite(ctrl), axis=(1, 2))
    genomes, ctrl = genomes[ok], np.ascontiguousarray(ctrl[ok])
    model = ev.model
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, ev.keyframe)
    state0 = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    out: dict = {"gait": gait, "population": int(ok.sum()), "cpg_diverged_left_out": int((~ok).sum()),
                 "n_cycles": n_cycles, "physics_steps": ev.n_steps, "threads": {}}
    evaluate_population(genomes[:2], gait=gait, n_cycles=n_cycles, **NO_FALLS)  # warm-up
    for nt in threads:
        datas = [mujoco.MjData(model) for _ in range(nt)]
        t_pop, t_raw, t_falls = best_of([
            lambda: evaluate_population(genomes, gait=gait, workers=nt, n_cycles=n_cycles, **NO_FALLS),
            lambda: mujoco.rollout.rollout(model, datas, state0[None], ctrl, persistent_pool=True),
            lambda: evaluate_population(genomes, gait=gait, workers=nt, n_cycles=n_cycles),
        ], repeats)
        mujoco.rollout.shutdown_persistent_pool()
        out["threads"][str(nt)] = {
            "evaluate_population_s": t_pop, "raw_rollout_s": t_raw,
            "genomes_per_s": len(genomes) / t_pop, "raw_genomes_per_s": len(genomes) / t_raw,
            "throughput_vs_raw": t_raw / t_pop, "target_min": 0.90,
            "with_falls_s": t_falls, "with_falls_genomes_per_s": len(genomes) / t_falls,
        }
    results = evaluate_population(genomes, gait=gait, n_cycles=n_cycles)
    out["fell_with_default_thresholds"] = int(sum(r["fell"] for r in results))
    return out


def bench_residual(gait: str, n_steps: int) -> dict:
    out = {"gait": gait, "steps": n_steps}
    for label, env in (("bare", gymnasium.make("NaoCPGResidual-v0", gait=gait).unwrapped),
                       ("gymnasium_make", gymnasium.make("NaoCPGResidual-v0", gait=gait))):
        env.reset(seed=0)
        zero = np.zeros(8, np.float32)
        resets = 0
        t0 = time.perf_counter()
        for _ in range(n_steps):
            _, _, terminated, truncated, _ = env.step(zero)
            if terminated or truncated:
                env.reset()
                resets += 1
        dt = time.perf_counter() - t0
        out[label] = {"steps_per_s": n_steps / dt, "resets": resets}
        env.close()
    model = robot.load_model()
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    frame_skip = 10
    t0 = time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(model, data, frame_skip)
    out["raw_mj_step_x10_per_s"] = n_steps / (time.perf_counter() - t0)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--gait", default="straight", choices=GAITS)
    parser.add_argument("--population", type=int, default=200)
    parser.add_argument("--n-cycles", type=int, default=4)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs per timing")
    parser.add_argument("--residual-steps", type=int, default=2000)
    parser.add_argument("--out", type=Path, default=Path("results"))
    args = parser.parse_args()
    if args.population < 2:
        parser.error("--population must be >= 2")

    report = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "mujoco": mujoco.__version__,
                    "load_average_at_start": os.getloadavg()},
        "a_step_overhead": bench_step(args.gait, args.n_cycles, max(args.repeats, 5)),
    }
    a = report["a_step_overhead"]
    print(f"(a) NaoCPG-v0.step {a['env_step_s'] * 1e3:.1f} ms vs raw mj_step loop {a['raw_mj_step_loop_s'] * 1e3:.1f} ms "
          f"({a['physics_steps']} steps): overhead {100 * a['overhead']:+.1f} % (target <= +15 %)")
    report["b_population"] = bench_population(args.gait, args.population, args.n_cycles, args.repeats, args.threads)
    b = report["b_population"]
    for nt, r in b["threads"].items():
        print(f"(b) {b['population']} genomes, {nt} thread(s): evaluate_population {r['evaluate_population_s']:.2f} s "
              f"({r['genomes_per_s']:.1f} genomes/s) vs raw mujoco.rollout {r['raw_rollout_s']:.2f} s "
              f"({r['raw_genomes_per_s']:.1f}/s): {100 * r['throughput_vs_raw']:.1f} % of raw (target >= 90 %); "
              f"with falls stopping early: {r['with_falls_s']:.2f} s ({r['with_falls_genomes_per_s']:.1f}/s)")
    print(f"    {b['fell_with_default_thresholds']} of {b['population']} genomes fall with the default thresholds")
    report["c_residual"] = bench_residual(args.gait, args.residual_steps)
    c = report["c_residual"]
    print(f"(c) NaoCPGResidual-v0: {c['bare']['steps_per_s']:.0f} steps/s bare, {c['gymnasium_make']['steps_per_s']:.0f} "
          f"through gymnasium.make; raw 10 x mj_step: {c['raw_mj_step_x10_per_s']:.0f}/s")
    report["load_average_at_end"] = os.getloadavg()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "bench_env.json"
    path.write_text(json.dumps(report, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
