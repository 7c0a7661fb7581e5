"""Time the three hot spots of the environments, optionally against a baseline copy of the package.

Measured (best of ``--repeats`` rounds; baseline and current rounds interleaved, each in
a fresh subprocess, because timings on a busy machine are noisy):

- ``estimate_phase``: ``--population`` noisy copies of the circular reference's left hip
  pitch, ``--cycles`` gait cycles at dt = 0.01;
- ``LegTargetRule`` (circular rule) on a ``(population, T, 8)`` batch, and on one sample
  ``(1, 8)`` as the residual environment calls it;
- ``CPGNetwork.step`` of one genome (online form, as the residual environment calls it);
- one closed-loop tick for 16 rows (:func:`tick_timings`): ``AttitudeFeedbackCPG.step``, and in it the
  CPG's one-step integration (``CPGNetwork.step``, and the controllers' ``online_step``), the rule on one
  sample per row, the phase tracker's update; the joint-space reflexes of the steering controller's kinds;
- ``evaluate_population`` of ``--eval-genomes`` perturbed circular paper genomes (1 thread);
- ``NaoCPGResidual-v0`` env steps per second (circular gait, zero action).

With a baseline it also compares what the hot spots feed, baseline vs current:
``evaluate_population`` results (12 perturbed paper genomes per gait) and a 400-step
``NaoCPGResidual-v0`` trajectory under random actions (max absolute / relative difference).

Prints a table and writes ``results/bench_hotspots.json``.

    python scripts/bench/bench_hotspots.py                                   # current tree only
    python scripts/bench/bench_hotspots.py --baseline-src OLD --repeats 5    # OLD: a folder holding the
        # previous nao_cpg_env/ and assets/, e.g. ``git archive <commit> nao_cpg_env assets | tar -x -C OLD``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from nao_cpg_env.paper import GAITS

ROOT = Path(__file__).resolve().parents[2]  # the folder holding this nao_cpg_env/


def _best_time(fn, number: int) -> float:
    """Seconds per call of ``fn`` (mean over ``number`` calls, after one warm-up call)."""
    fn()
    t0 = time.perf_counter()
    for _ in range(number):
        fn()
    return (time.perf_counter() - t0) / number


def measure(population: int, cycles: int, env_steps: int, eval_genomes: int) -> dict:
    """One round of every timing with whichever ``nao_cpg_env`` is first on ``sys.path``."""
    import gymnasium
    import numpy as np

    import nao_cpg_env  # noqa: F401  (registers the environments)
    try:
        from nao_cpg_env.networks import paper_genome, paper_network
    except ImportError:  # a baseline tree from before nao_cpg_env.networks
        from nao_cpg_env.cpg import paper_genome, paper_network
    from nao_cpg_env.paper import GAIT_PERIOD
    from nao_cpg_env.reference.loader import load_reference
    from nao_cpg_env.targets import estimate_phase, rule_for_gait

    dt = 0.01
    n_t = int(round(cycles * GAIT_PERIOD / dt))
    ref = load_reference("circular")
    hip = np.resize(ref.select(["LHipPitch"])[:, 0], n_t)
    rng = np.random.default_rng(0)
    hips = hip[None, :] + 0.01 * rng.standard_normal((population, n_t))
    rule = rule_for_gait("circular")
    angles = np.resize(ref.select(list(nao_cpg_env.joints.CPG_JOINTS)), (n_t, 8))
    batch = angles[None] + 0.01 * rng.standard_normal((population, n_t, 8))
    phase = estimate_phase(hips, dt)
    one, one_phase = batch[:1, 0], phase[:1, 0]
    net = paper_network("circular")
    params = net.decode(paper_genome("circular"), check_bounds=False)
    state = net.initial_state(1)

    out = {
        "estimate_phase_s": _best_time(lambda: estimate_phase(hips, dt), 3),
        "rule_batch_s": _best_time(lambda: rule(batch, phase), 3),
        "rule_single_us": 1e6 * _best_time(lambda: rule(one, one_phase), 2000),
        "cpg_step_us": 1e6 * _best_time(lambda: net.step(state, params, dt, return_status=True), 2000),
    }
    out.update(tick_timings(16))
    from nao_cpg_env import evaluate_population

    base = np.clip(paper_genome("circular"), net.lower, net.upper)
    genomes = np.clip(base + 0.02 * (net.upper - net.lower) * rng.standard_normal((eval_genomes, net.n_genes)), net.lower, net.upper)
    out["evaluate_population_s"] = _best_time(lambda: evaluate_population(genomes, "circular"), 1)
    env = gymnasium.make("NaoCPGResidual-v0", gait="circular").unwrapped
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, np.float32)
    t0 = time.perf_counter()
    for _ in range(env_steps):
        _, _, terminated, truncated, _ = env.step(zero)
        if terminated or truncated:
            env.reset()
    out["residual_env_steps_per_s"] = env_steps / (time.perf_counter() - t0)
    env.close()
    return out


def tick_timings(rows: int) -> dict:
    """One closed-loop control tick's pieces for ``rows`` perturbed copies of the shipped straight genome,
    microseconds per call: the attitude-feedback controller's step on fixed sensors, and inside it the
    CPG's one-step integration, the target rule on one sample per row, the phase tracker's update."""
    import numpy as np

    from nao_cpg_env.controllers import AttitudeFeedbackCPG, PhaseTracker, Sensors
    from nao_cpg_env.genomes import resolve_genome
    from nao_cpg_env.targets import rule_for_gait

    genome = resolve_genome(None, "straight")
    ctrl = AttitudeFeedbackCPG(np.tile(genome, (rows, 1)), (0.2, 0.02, 0.2, 0.02), "straight")
    ctrl.warm_up()
    net, params, state = ctrl.net, ctrl.params, ctrl._state
    extra = np.zeros((rows, len(net.neuron_names)))
    rng = np.random.default_rng(0)
    y, phase = rng.normal(0.0, 0.3, (rows, 1, 8)), rng.random((rows, 1))
    rule = rule_for_gait("straight")
    tracker = PhaseTracker(rows, 0.01)
    sensors = Sensors(np.zeros((rows, 12)), np.full((rows, 8), 5.0), np.zeros((rows, 3)), np.zeros((rows, 2)))
    ctrl.reset()
    out = {
        f"tick_controller_step_{rows}_us": 1e6 * _best_time(lambda: ctrl.step(sensors), 500),
        f"tick_cpg_step_{rows}_us": 1e6 * _best_time(lambda: net.step(state, params, 0.01, extra_input=extra, return_status=True), 1000),
        f"tick_rule_{rows}_us": 1e6 * _best_time(lambda: rule(y, phase), 1000),
        f"tick_phase_update_{rows}_us": 1e6 * _best_time(lambda: tracker.update(y[:, 0, 0]), 1000),
    }
    if hasattr(net, "online_step"):  # the controllers' one-step call (not in older trees)
        one = net.online_step(params, 0.01)
        out[f"tick_cpg_online_step_{rows}_us"] = 1e6 * _best_time(lambda: one(state, extra), 1000)
    # the joint-space reflexes (balance, lift, steer: the shipped steering controller's kinds) on the targets
    kinds = ("balance", "lift", "steer")
    try:
        from nao_cpg_env.controllers import FeedbackCPG, gain_layout

        names, bounds = gain_layout(kinds)
        reflex = FeedbackCPG(np.tile(genome, (rows, 1)), [0.5 * (lo + hi) for lo, hi in bounds], "straight", kinds=kinds)
    except (ImportError, ValueError):  # an older tree without these kinds
        return out
    targets = np.zeros((rows, 12))
    out[f"tick_reflexes_{rows}_us"] = 1e6 * _best_time(lambda: reflex.feedback_targets(targets, sensors), 1000)
    return out


def outcomes(n_genomes: int, env_steps: int) -> dict:
    """What the hot spots feed: ``evaluate_population`` results of perturbed paper genomes and a
    ``NaoCPGResidual-v0`` trajectory under random actions, per gait (for the baseline comparison)."""
    import gymnasium
    import numpy as np

    import nao_cpg_env  # noqa: F401  (registers the environments)
    from nao_cpg_env import evaluate_population
    try:
        from nao_cpg_env.networks import paper_genome, paper_network
    except ImportError:  # a baseline tree from before nao_cpg_env.networks
        from nao_cpg_env.cpg import paper_genome, paper_network

    out = {}
    for gait in GAITS:
        net = paper_network(gait)
        base = np.clip(paper_genome(gait), net.lower, net.upper)
        rng = np.random.default_rng(0)
        noise = 0.05 * (net.upper - net.lower) * rng.standard_normal((n_genomes - 1, net.n_genes))
        results = evaluate_population(np.vstack([base, np.clip(base + noise, net.lower, net.upper)]), gait)
        out[f"{gait}_evaluate_population"] = [
            [float(v) for k, v in sorted(r.items()) if isinstance(v, (int, float, np.number)) and not isinstance(v, bool)]
            for r in results
        ]
        env = gymnasium.make("NaoCPGResidual-v0", gait=gait).unwrapped
        obs, _ = env.reset(seed=0)
        rng = np.random.default_rng(1)
        trajectory = [obs.tolist()]
        for _ in range(env_steps):
            obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            trajectory.append(obs.tolist() + [float(reward)])
            if terminated or truncated:
                obs, _ = env.reset()
                trajectory.append(obs.tolist())
        env.close()
        out[f"{gait}_residual_trajectory"] = trajectory
    return out


def compare_outcomes(baseline: dict, current: dict) -> dict:
    """Per quantity: bit-identical?, max absolute and max relative difference."""
    import numpy as np

    report = {}
    for key in baseline:
        a, b = baseline[key], current[key]
        if len(a) != len(b) or any(len(x) != len(y) for x, y in zip(a, b)):
            report[key] = {"identical": False, "note": "different lengths (an episode ended at another step)"}
            continue
        a, b = np.concatenate([np.asarray(x, float) for x in a]), np.concatenate([np.asarray(x, float) for x in b])
        diff = np.abs(a - b)
        report[key] = {"identical": bool(np.array_equal(a, b, equal_nan=True)), "max_abs_diff": float(np.nanmax(diff)),
                       "max_rel_diff": float(np.nanmax(diff / np.maximum(np.abs(a), 1e-12)))}
    return report


def _run_worker(src: Path, args: argparse.Namespace, what: str = "--worker") -> dict:
    cmd = [sys.executable, __file__, what, "--src", str(src), "--population", str(args.population),
           "--cycles", str(args.cycles), "--env-steps", str(args.env_steps), "--eval-genomes", str(args.eval_genomes)]
    env = {**os.environ, "PYTHONPATH": str(src)}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"benchmark worker for {src} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline-src", type=Path, default=None,
                        help="folder holding a previous nao_cpg_env/ (and assets/) to compare against")
    parser.add_argument("--repeats", type=int, default=3, help="rounds per version; the best is kept")
    parser.add_argument("--population", type=int, default=200)
    parser.add_argument("--cycles", type=int, default=4)
    parser.add_argument("--env-steps", type=int, default=300)
    parser.add_argument("--eval-genomes", type=int, default=50, help="population of the evaluate_population timing")
    parser.add_argument("--out", type=Path, default=Path("results") / "bench_hotspots.json")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--worker-outcomes", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--src", type=Path, default=ROOT, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:  # nao_cpg_env comes from --src, first on the worker's PYTHONPATH
        print(json.dumps(measure(args.population, args.cycles, args.env_steps, args.eval_genomes)))
        return
    if args.worker_outcomes:
        print(json.dumps(outcomes(12, 400)))
        return
    if args.baseline_src is not None and not (args.baseline_src / "nao_cpg_env").is_dir():
        raise FileNotFoundError(f"--baseline-src {args.baseline_src} has no nao_cpg_env/ folder")
    versions = {"current": ROOT} | ({"baseline": args.baseline_src.resolve()} if args.baseline_src else {})
    rounds: dict[str, list[dict]] = {name: [] for name in versions}
    for _ in range(args.repeats):
        for name, src in reversed(versions.items()):
            rounds[name].append(_run_worker(src, args))
    best = {name: {k: (max if k.endswith("per_s") else min)(r[k] for r in rs) for k in rs[0]} for name, rs in rounds.items()}
    print(f"{'quantity':28s}" + "".join(f"{n:>14s}" for n in reversed(best)) + ("       speed-up" if len(best) > 1 else ""))
    for key in best["current"]:
        row = f"{key:28s}" + "".join(f"{best[n][key]:14.5g}" if key in best[n] else f"{'-':>14s}" for n in reversed(best))
        if "baseline" in best and key in best["baseline"]:
            ratio = best["baseline"][key] / best["current"][key]
            row += f"{(1 / ratio if key.endswith('per_s') else ratio):14.1f}x"
        print(row)
    report = {"settings": {k: v for k, v in vars(args).items() if k in ("repeats", "population", "cycles", "env_steps", "eval_genomes")},
              "best": best, "rounds": rounds, "cpu_count": os.cpu_count()}
    if "baseline" in versions:
        report["outcomes_vs_baseline"] = compare_outcomes(_run_worker(versions["baseline"], args, "--worker-outcomes"),
                                                          _run_worker(ROOT, args, "--worker-outcomes"))
        print("results against the baseline (12 genomes per gait through evaluate_population; 400 residual-env steps):")
        for key, r in report["outcomes_vs_baseline"].items():
            extra = r.get("note") or f"max abs diff {r['max_abs_diff']:.3g}, max rel diff {r['max_rel_diff']:.3g}"
            print(f"  {key:36s} identical={r['identical']}  {extra}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
