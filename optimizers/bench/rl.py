"""Training throughput of the SB3 baselines: env steps per second of PPO and SAC on ``NaoCPGResidual-v0``
and genome evaluations per second of PPO on ``NaoCPG-v0``, next to the bare env's steps per second.

    python scripts/bench/bench_rl.py [--timesteps 4096] [--n-envs 1 2] [--out results/bench_rl.json]

Each figure is one short training run (the shipped hyperparameters, evaluation and
checkpoints off, no TensorBoard) timed inside ``model.learn``; the bare env is stepped with
zero actions in the same process. Figures depend on the machine and its load: the JSON
records the CPU count.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from optimizers.config_files import config_file



def bare_env_steps_per_second(steps: int) -> float:
    """``NaoCPGResidual-v0`` steps per second with zero actions (resets included)."""
    import gymnasium
    import numpy as np

    import nao_cpg_env  # noqa: F401

    env = gymnasium.make("NaoCPGResidual-v0")
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(zero)
        if terminated or truncated:
            env.reset()
    seconds = time.perf_counter() - t0
    env.close()
    return steps / seconds


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--timesteps", type=int, default=4096, help="env steps per residual training run")
    p.add_argument("--genome-timesteps", type=int, default=256, help="genome evaluations of the NaoCPG-v0 run")
    p.add_argument("--n-envs", type=int, nargs="+", default=[1, 2])
    p.add_argument("--algos", nargs="+", choices=("ppo", "sac"), default=["ppo", "sac"])
    p.add_argument("--out", type=Path, default=Path("results") / "bench_rl.json")
    args = p.parse_args(argv)
    from optimizers import rl

    off = dict(eval_freq=0, checkpoint_freq=0, tensorboard=False)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for algo in args.algos:
            hp = rl.load_hyperparams(config_file(f"{algo}.yaml"), rl.RESIDUAL_ENV)
            if algo == "sac":
                hp["learning_starts"] = min(int(hp.get("learning_starts", 0)), args.timesteps // 4)
            for n in args.n_envs:
                r = rl.train(algo, rl.RESIDUAL_ENV, hp, Path(tmp) / f"{algo}_{n}", timesteps=args.timesteps, n_envs=n, **off)
                rows.append({"env": rl.RESIDUAL_ENV, "algo": algo, "n_envs": n, "timesteps": r.timesteps,
                             "seconds": r.seconds, "steps_per_second": r.steps_per_second})
                print(f"{rl.RESIDUAL_ENV} {algo} n_envs={n}: {r.steps_per_second:.0f} steps/s", flush=True)
        hp = rl.load_hyperparams(config_file("ppo.yaml"), rl.GENOME_ENV)
        r = rl.train("ppo", rl.GENOME_ENV, hp, Path(tmp) / "genome", timesteps=args.genome_timesteps,
                     n_envs=max(args.n_envs), **off)
        rows.append({"env": rl.GENOME_ENV, "algo": "ppo", "n_envs": max(args.n_envs), "timesteps": r.timesteps,
                     "seconds": r.seconds, "steps_per_second": r.steps_per_second})
        print(f"{rl.GENOME_ENV} ppo n_envs={max(args.n_envs)}: {r.steps_per_second:.1f} genome evaluations/s", flush=True)
    bare = bare_env_steps_per_second(args.timesteps)
    print(f"{rl.RESIDUAL_ENV} bare env (zero actions): {bare:.0f} steps/s")
    out = {"training": rows, "bare_env_steps_per_second": bare, "cpu_count": os.cpu_count(),
           "load_average": list(os.getloadavg()), "python": platform.python_version(),
           "command": " ".join(["scripts/bench/bench_rl.py"] + (argv if argv is not None else sys.argv[1:]))}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")
    return out


if __name__ == "__main__":
    main()
