"""Time the robustness benchmark's whole default condition set for one controller (target: <= 60 s
on 2 cores), with a plain ``mj_step`` loop measured in the same run as the load baseline.

    python scripts/bench/bench_robustness.py [--controller assets/genomes/straight.json] [--out results/robustness] [--batch-sizes]
    python scripts/bench/bench_robustness.py --controller assets/genomes/circular.json --baseline-src OLD  # OLD: git archive <commit> | tar -x -C OLD
    python scripts/bench/bench_robustness.py --controller assets/genomes/circular.json --sub-batches 16,128

Prints the numbers and writes ``results/bench_robustness.json``; the benchmark's own report goes
to ``OUT/<gait>/`` (robustness.json, .md, .png).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from nao_cpg_env.bench import cpu_steal_seconds, steal_report


def mj_step_loop_rate(gait: str, genome, steps: int = 5000, repeats: int = 3) -> float:
    """Best steps/s of a plain single-thread ``mj_step`` loop on the controller's own ctrl."""
    import mujoco

    from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator

    ev = GenomeWalkEvaluator(gait, n_cycles=2)
    ctrl = ev.control_sequences(genome[None])[0][:steps]
    best = 0.0
    for _ in range(repeats):
        data = mujoco.MjData(ev.model)
        mujoco.mj_resetDataKeyframe(ev.model, data, ev.keyframe)
        t0 = time.perf_counter()
        for c in ctrl:
            data.ctrl[:] = c
            mujoco.mj_step(ev.model, data)
        best = max(best, ctrl.shape[0] / (time.perf_counter() - t0))
    return best


def batch_throughput(gait: str, genome, sizes=(8, 16, 32, 64, 128), steps: int = 3000, chunk: int = 250,
                     repeats: int = 2, workers: int = 2) -> dict[str, float]:
    """Best physics steps/s of ``mujoco.batch`` walking ``n`` copies of the controller's open-loop walk in
    ``chunk``-step rollouts (the benchmark's records), per batch size ``n`` and for 16 on one thread,
    interleaved: how the batch size sets the throughput (the benchmark's ``SUB_BATCH``)."""
    from mujoco.batch import Batch

    from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator

    ev = GenomeWalkEvaluator(gait, n_cycles=2)
    ctrl = ev.control_sequences(genome[None])[0][:steps]
    record = ("qpos", "actuator_force", "actuator_velocity", "sensordata")
    cases = {f"{n} simulations, {workers} threads": (n, workers) for n in sizes}
    cases["16 simulations, 1 thread"] = (16, 1)
    best = dict.fromkeys(cases, 0.0)
    for _ in range(repeats):
        for name, (n, threads) in cases.items():
            batch = Batch(ev.model, nsim=n, nthread=min(threads, n))
            batch.reset(keyframe=ev.keyframe)
            t0 = time.perf_counter()
            for a in range(0, ctrl.shape[0], chunk):
                part = ctrl[a : a + chunk]
                batch.rollout(part.shape[0], np.ascontiguousarray(np.broadcast_to(part, (n,) + part.shape)), record=record)
            best[name] = max(best[name], n * ctrl.shape[0] / (time.perf_counter() - t0))
    return best


_AB_WORKER = """
import json, sys, time
from pathlib import Path
from nao_cpg_env import robustness as rb
from nao_cpg_env.controller_file import read_controller
spec = read_controller(Path(sys.argv[1]))  # a genome file: the open loop; a controller file: closed loop
t0 = time.perf_counter()
payload = rb.run_controller(spec, seeds=int(sys.argv[2]), workers=int(sys.argv[3]))
print(json.dumps({"wall_time_s": time.perf_counter() - t0, "overall": payload["overall"],
                  "conditions": payload["conditions"]}, default=str))
"""


def compare_with_baseline(src: Path, controller: Path, seeds: int, workers: int, repeats: int) -> dict:
    """The whole default set for ``controller``, timed with the code in ``src`` (a folder holding an older
    ``nao_cpg_env/``) and with this tree, interleaved, each round in a fresh process; wall times, the CPU
    time the host stole during each, and whether the two codes' per-condition results are equal."""
    import subprocess
    import sys

    here = Path(__file__).resolve().parents[2]
    versions = {"baseline": Path(src).resolve(), "current": here}
    rounds: dict[str, list[dict]] = {name: [] for name in versions}
    for _ in range(repeats):
        for name, root in versions.items():
            steal0 = cpu_steal_seconds()
            done = subprocess.run([sys.executable, "-c", _AB_WORKER, str(controller.resolve()), str(seeds), str(workers)],
                                  capture_output=True, text=True, cwd=root, env={**os.environ, "PYTHONPATH": str(root)})
            if done.returncode != 0:
                raise RuntimeError(f"the robustness run with {root} failed:\n{done.stderr}")
            run = json.loads(done.stdout.strip().splitlines()[-1])
            run.update(steal_report(steal0, run["wall_time_s"]))
            rounds[name].append(run)
            print(f"  {name:8s} {run['wall_time_s']:6.1f} s  (host steal {100 * (run['cpu_steal_fraction'] or 0):.0f} %)", flush=True)
    a, b = rounds["baseline"][0], rounds["current"][0]
    return {"baseline_src": str(versions["baseline"]), "controller": str(controller),
            "wall_time_s": {name: [r["wall_time_s"] for r in rs] for name, rs in rounds.items()},
            "cpu_steal_fraction": {name: [r["cpu_steal_fraction"] for r in rs] for name, rs in rounds.items()},
            "overall_identical": a["overall"] == b["overall"], **_largest_difference(a["conditions"], b["conditions"])}


def _largest_difference(a, b, path: str = "") -> dict:
    """``{"results_identical", "max_relative_difference", "where"}`` of two JSON trees (numbers compared
    relative to the larger magnitude; a differing non-number or shape counts as infinitely different)."""
    best = {"results_identical": True, "max_relative_difference": 0.0, "where": None}

    def walk(x, y, where):
        if isinstance(x, dict) and isinstance(y, dict) and x.keys() == y.keys():
            for k in x:
                walk(x[k], y[k], f"{where}/{k}")
        elif isinstance(x, list) and isinstance(y, list) and len(x) == len(y):
            for i, (u, v) in enumerate(zip(x, y)):
                walk(u, v, f"{where}[{i}]")
        elif isinstance(x, (int, float)) and isinstance(y, (int, float)) and not isinstance(x, bool):
            if x != y and not (x != x and y != y):  # NaN equals NaN here
                best["results_identical"] = False
                rel = abs(x - y) / max(abs(x), abs(y))
                if rel > best["max_relative_difference"]:
                    best["max_relative_difference"], best["where"] = rel, where
        elif x != y:
            best.update(results_identical=False, max_relative_difference=float("inf"), where=where)

    walk(a, b, path)
    return best


def compare_sub_batches(controller: Path, sizes: list[int], seeds: int, workers: int, repeats: int) -> dict:
    """The whole default set for ``controller`` in this process with each ``SUB_BATCH`` of ``sizes``,
    interleaved ``repeats`` times: wall times, the CPU time the host stole, and whether the results agree."""
    from nao_cpg_env import robustness as rb

    from nao_cpg_env.controller_file import read_controller

    spec = read_controller(controller)  # a genome file: the open loop; a controller file: closed loop
    knob = "CLOSED_LOOP_SUB_BATCH" if spec.closed_loop else "SUB_BATCH"  # the size this path cuts its runs by
    default, runs = getattr(rb, knob), {n: [] for n in sizes}
    try:
        for _ in range(repeats):
            for n in sizes:
                setattr(rb, knob, n)
                steal0, t0 = cpu_steal_seconds(), time.perf_counter()
                payload = rb.run_controller(spec, seeds=seeds, workers=workers)
                wall = time.perf_counter() - t0
                runs[n].append({"wall_time_s": wall, **steal_report(steal0, wall), "conditions": payload["conditions"]})
                print(f"  {knob} {n:4d}: {wall:6.1f} s  (host steal {100 * (runs[n][-1]['cpu_steal_fraction'] or 0):.0f} %)", flush=True)
    finally:
        setattr(rb, knob, default)
    first = runs[sizes[0]][0]["conditions"]
    worst = max((_largest_difference(first, r["conditions"]) for rs in runs.values() for r in rs),
                key=lambda d: d["max_relative_difference"])
    return {"controller": str(controller), "sub_batch_setting": knob,
            "wall_time_s": {str(n): [r["wall_time_s"] for r in rs] for n, rs in runs.items()},
            "cpu_steal_fraction": {str(n): [r["cpu_steal_fraction"] for r in rs] for n, rs in runs.items()},
            **worst}


def _report(payload: dict, path: Path) -> int:
    """Print an A/B payload, write it as JSON to ``path``."""
    from nao_cpg_env.jsonio import write_json

    print(json.dumps(payload, indent=1))
    write_json(path, payload)
    print(f"wrote {path}")
    return 0


def _json_out(out: Path, default: str) -> Path:
    """``--out`` where it names a ``.json`` file, else ``default`` (``--out``'s default is the walks' folder)."""
    return out if out.suffix == ".json" else Path(default)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", type=Path, action="append",
                    help="genome JSON or controller file (a feedback controller: closed loop; repeatable; default both "
                         "shipped genomes)")
    ap.add_argument("--out", type=Path, default=Path("results/robustness"),
                    help="the walks' folder; with --baseline-src or --sub-batches a .json path for the report")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--batch-sizes", action="store_true",
                    help="also time mujoco.batch per batch size (the benchmark's SUB_BATCH choice)")
    ap.add_argument("--baseline-src", type=Path, default=None,
                    help="instead: time the first controller with an older tree's nao_cpg_env/ and this one, interleaved")
    ap.add_argument("--repeats", type=int, default=2, help="rounds per code with --baseline-src or --sub-batches")
    ap.add_argument("--sub-batches", default=None,
                    help="instead: time the first controller with each of these SUB_BATCH values, interleaved (e.g. 16,128)")
    args = ap.parse_args(argv)
    from nao_cpg_env import robustness as rb
    from nao_cpg_env.controller_file import read_controller
    from nao_cpg_env.jsonio import write_json

    controllers = args.controller or [Path("assets/genomes/straight.json"), Path("assets/genomes/circular.json")]
    seeds = rb.DEFAULT_SEEDS if args.seeds is None else args.seeds
    if args.sub_batches is not None:
        sizes = [int(v) for v in args.sub_batches.split(",")]
        if not sizes or min(sizes) < 1:
            raise ValueError(f"--sub-batches must be positive integers, got {args.sub_batches!r}")
        return _report(compare_sub_batches(controllers[0], sizes, seeds, args.workers, args.repeats),
                       _json_out(args.out, "results/bench_robustness_sub_batches.json"))
    if args.baseline_src is not None:
        if not (args.baseline_src / "nao_cpg_env").is_dir():
            raise FileNotFoundError(f"--baseline-src {args.baseline_src} has no nao_cpg_env/ folder")
        return _report(compare_with_baseline(args.baseline_src, controllers[0], seeds, args.workers, args.repeats),
                       _json_out(args.out, "results/bench_robustness_ab.json"))
    report = {"version": rb.ROBUSTNESS_VERSION, "seeds": seeds, "workers": args.workers, "load_before": os.getloadavg(),
              "seeds_to_separate_80_from_95": rb.seeds_to_separate(), "controllers": {}}
    for path in controllers:
        spec = read_controller(path)  # a genome file: the open loop; a controller file: closed loop
        gait, genome = spec.gait, spec.genome
        base_before = mj_step_loop_rate(gait, genome)
        steal0, t0 = cpu_steal_seconds(), time.perf_counter()
        payload = rb.run_controller(spec, seeds=seeds, workers=args.workers)
        wall = time.perf_counter() - t0
        steal = steal_report(steal0, wall)
        base_after = mj_step_loop_rate(gait, genome)
        steps = sum(int(round((0.5 + 1.0 + rb.N_CYCLES * 3.0) / (c["timestep"] or 0.002))) * seeds
                    for c in payload["settings"]["conditions"])
        payload["controller"], payload["wall_time_s"] = str(path), wall
        out = args.out / gait
        write_json(out / "robustness.json", payload)
        (out / "robustness.md").write_text(rb.table_markdown(payload))
        rb.plot_success(payload, out / "robustness.png")
        baseline = 0.5 * (base_before + base_after)
        entry = {"gait": gait, "closed_loop": spec.closed_loop, "wall_time_s": wall, "physics_steps_upper_bound": steps,
                 "steps_per_s": steps / wall, "mj_step_loop_steps_per_s": baseline,
                 "ratio_to_one_mj_step_loop": steps / wall / baseline, **steal,
                 "overall": payload["overall"]}
        report["controllers"][str(path)] = entry
        print(rb.table_markdown(payload))
        print(json.dumps(entry, indent=1))
    if args.batch_sizes:
        gait, genome = rb.load_controller(controllers[0])  # the physics alone: the open loop's genome
        report["batch_throughput_steps_per_s"] = sizes = batch_throughput(gait, genome)
        print("mujoco.batch, physics steps/s by batch size:")
        for name, rate in sizes.items():
            print(f"  {name:28s} {rate:9.0f}")
    report["sub_batch"] = rb.SUB_BATCH
    report["load_after"] = os.getloadavg()
    write_json(Path("results/bench_robustness.json"), report)
    print("wrote results/bench_robustness.json")

    return 0
