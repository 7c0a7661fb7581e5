"""Train a residual policy (PPO or SAC) on ``NaoCPGResidual-v0``: the fixed CPG walks, the policy corrects.

    nao-cpg train-residual --algo ppo --timesteps 200000 --seed 0 --n-envs 2 --out runs/residual/ppo_s0 [--push]

Hyperparameters: ``configs/<algo>.yaml`` (block ``NaoCPGResidual-v0``), overridden by
``--hyperparams key=value ...`` (dotted keys: ``policy_kwargs.net_arch=[128,128]``,
``env_kwargs.residual_scale=0.1``). ``--push`` trains under random pushes of the walking
test's size (:data:`optimizers.walking_table.TABLE_PUSH_MAGNITUDE`) in ``--push-fraction`` of the
parallel envs (default half; at least one), the others walking undisturbed, so the policy
learns both conditions it is tested in. ``--genome FILE`` walks
that genome instead of the shipped one; ``--controller FILE`` a controller file's genome with
its feedback (the policy corrects the feedback CPG).

Writes ``DIR/model.zip``, ``DIR/vecnormalize.pkl``, ``DIR/config.json`` (everything the
run used, its timing and steps per second), TensorBoard logs in ``DIR/tb``, evaluations in
``DIR/eval`` and ``DIR/best``, checkpoints in ``DIR/checkpoints``; prints the summary and
writes it as ``DIR/train.json``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from optimizers.commands import _args
from optimizers.commands._types import finite_float, non_negative_int, positive_int, probability, seed
from nao_cpg_env.paper import GAITS



NAME = "train-residual"
ORDER = 60
HELP = "train a residual policy (PPO or SAC) on NaoCPGResidual-v0: the CPG walks, the policy corrects"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    p.add_argument("--timesteps", type=positive_int, default=None, help="total env steps (default: the YAML's n_timesteps)")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--n-envs", type=positive_int, default=None, help="parallel envs (SubprocVecEnv when > 1; default: the YAML's)")
    p.add_argument("--out", type=Path, required=True, help="run folder")
    p.add_argument("--push", action="store_true", help="train under random pushes on the torso")
    p.add_argument("--push-magnitude", type=finite_float(0.0), default=None, help="push force, N (default: the walking test's)")
    p.add_argument("--push-fraction", type=probability, default=0.5,
                   help="with --push: fraction of the parallel envs that push (the others walk undisturbed)")
    p.add_argument("--genome", type=Path, default=None, help="genome JSON (gene_names, genome); default: the shipped one")
    p.add_argument("--controller", type=Path, default=None,
                   help="controller file (a genome with feedback gains): the policy corrects that feedback CPG")
    p.add_argument("--gait", choices=GAITS, default="straight")
    p.add_argument("--config", type=Path, default=None, help="hyperparameter YAML (default: configs/<algo>.yaml)")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE", help="overrides of the YAML")
    p.add_argument("--eval-freq", type=non_negative_int, default=None, help="env steps between evaluations (0: none)")
    p.add_argument("--eval-episodes", type=positive_int, default=None)
    p.add_argument("--checkpoint-freq", type=non_negative_int, default=None, help="env steps between checkpoints (0: none)")
    p.add_argument("--no-tensorboard", action="store_true")
    p.add_argument("--progress", action="store_true", help="show a progress bar")


def main(argv=None) -> dict:
    """``nao-cpg train-residual`` called from Python; returns its summary."""
    return execute(_args.parse(configure, argv, "nao-cpg train-residual"))


def run(args: argparse.Namespace) -> int:
    execute(args)
    return 0


def execute(args: argparse.Namespace) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from optimizers import rl
    from optimizers.walking_table import PUSH_DURATION, PUSH_INTERVAL, TABLE_PUSH_MAGNITUDE

    config = args.config or _args.config_file(f"{args.algo}.yaml")
    hp = rl.load_hyperparams(config, rl.RESIDUAL_ENV, args.hyperparams)
    env_kwargs = dict(hp.get("env_kwargs") or {})
    env_kwargs["gait"] = args.gait
    if args.genome is not None and args.controller is not None:
        raise ValueError("give --genome or --controller, not both (a controller file names its genome)")
    if args.genome is not None:
        env_kwargs["genome"] = str(args.genome)
    if args.controller is not None:
        from nao_cpg_env.controller_file import feedback_block, read_controller

        spec = read_controller(args.controller, args.gait)
        env_kwargs["genome"] = [float(v) for v in spec.genome]
        if spec.kinds:
            env_kwargs["feedback"] = feedback_block(spec)
    hp["env_kwargs"] = env_kwargs
    n_envs = int(args.n_envs if args.n_envs is not None else hp.get("n_envs", 1))
    overrides = [{}]
    if args.push:
        if not 0 < args.push_fraction <= 1:
            raise ValueError(f"--push-fraction must be in (0, 1], got {args.push_fraction}")
        push = dict(push_magnitude=args.push_magnitude if args.push_magnitude is not None else TABLE_PUSH_MAGNITUDE,
                    push_interval=env_kwargs.get("push_interval", PUSH_INTERVAL),
                    push_duration=env_kwargs.get("push_duration", PUSH_DURATION))
        n_push = min(max(int(round(args.push_fraction * n_envs)), 1), n_envs)
        overrides = [push] * n_push + [{}] * (n_envs - n_push)
    result = rl.train(args.algo, rl.RESIDUAL_ENV, hp, args.out, timesteps=args.timesteps, seed=args.seed,
                      n_envs=n_envs, env_overrides=overrides, eval_freq=args.eval_freq, n_eval_episodes=args.eval_episodes,
                      checkpoint_freq=args.checkpoint_freq, tensorboard=not args.no_tensorboard,
                      progress_bar=args.progress,
                      extra_config={"push": bool(args.push), "push_fraction": args.push_fraction if args.push else 0.0,
                                    "hyperparams_file": str(args.config or f"configs/{args.algo}.yaml"),
                                    "genome_source": str(args.genome or args.controller or "shipped default"),
                                    "command": _args.recorded_command(args)})
    summary = {
        "algo": args.algo, "seed": args.seed, "push": bool(args.push), "push_envs": sum(bool(o) for o in overrides),
        "timesteps": result.timesteps,
        "n_envs": result.config["n_envs"], "seconds": result.seconds, "minutes": result.seconds / 60.0,
        "steps_per_second": result.steps_per_second, "cpu_count": os.cpu_count(), "model": str(result.model_path),
    }
    (Path(args.out) / "train.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return summary

