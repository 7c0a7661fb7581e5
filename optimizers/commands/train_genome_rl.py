"""RL over the CPG genome: PPO or SAC on ``NaoCPG-v0`` (one-step episodes, the genome as the action).

    nao-cpg train-genome-rl --algo ppo --timesteps 2000 --seed 0 --n-envs 2 --out runs/genome_rl/ppo_s0

Every env step walks one genome in MuJoCo, so ``--timesteps`` is the number of genome
evaluations: the budget to set equal to the GA's and CMA-ES's in the optimizer
comparison. The observation is the constant gait context, so the policy is in effect a
Gaussian search distribution over genomes that the algorithm moves towards high reward.
Hyperparameters: ``configs/<algo>.yaml`` block ``NaoCPG-v0``, ``--hyperparams`` overrides.

Writes ``DIR/model.zip``, ``DIR/config.json`` and ``DIR/result.json``: the best genome
evaluated (``gene_names``, ``genome``; the format of ``assets/genomes``, readable by
``optimizers.walking_table.genome_entry``), its reward and figures, the policy's final
mean genome and its reward, ``evaluations`` (training steps + 1 for the final mean), the
best-so-far history and the time taken. Prints the summary.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from optimizers.commands import _args
from optimizers.commands._types import positive_int, seed
from nao_cpg_env.paper import GAITS


NAME = "train-genome-rl"
ORDER = 62
HELP = "RL over the CPG genome: PPO or SAC on NaoCPG-v0 with the genome as the action"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    p.add_argument("--timesteps", type=positive_int, default=None, help="genome evaluations (default: the YAML's n_timesteps)")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--n-envs", type=positive_int, default=None, help="parallel envs (SubprocVecEnv when > 1)")
    p.add_argument("--out", type=Path, required=True, help="run folder")
    p.add_argument("--gait", choices=GAITS, default="straight")
    p.add_argument("--config", type=Path, default=None, help="hyperparameter YAML (default: configs/<algo>.yaml)")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE", help="overrides of the YAML")
    p.add_argument("--history-every", type=positive_int, default=50, help="evaluations between history rows")
    p.add_argument("--anchor", default=None, metavar="GENOME",
                   help="search around this genome (a genome JSON, or 'shipped' for assets/genomes/<gait>.json): "
                        "actions are offsets from its action; default: absolute genomes around the middle of the bounds")
    p.add_argument("--no-tensorboard", action="store_true")


def main(argv=None) -> dict:
    """``nao-cpg train-genome-rl`` called from Python; returns its summary."""
    return execute(_args.parse(configure, argv, "nao-cpg train-genome-rl"))


def run(args: argparse.Namespace) -> int:
    execute(args)
    return 0


def execute(args: argparse.Namespace) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import numpy as np

    from nao_cpg_env import evaluate_population
    from nao_cpg_env.networks import paper_network
    from nao_cpg_env.envs.nao_cpg import action_to_genome, genome_to_action
    from optimizers import rl
    from nao_cpg_env.genomes import genome_record
    from optimizers.results import write_json

    config = args.config or _args.config_file(f"{args.algo}.yaml")
    hp = rl.load_hyperparams(config, rl.GENOME_ENV, args.hyperparams)
    env_kwargs = {**(hp.get("env_kwargs") or {}), "gait": args.gait}
    hp["env_kwargs"] = env_kwargs
    best = rl.BestGenome(every=args.history_every)
    command = _args.recorded_command(args)
    anchor = None
    if args.anchor is not None:
        from nao_cpg_env.genomes import resolve_genome

        anchor = resolve_genome(None if args.anchor == "shipped" else args.anchor, args.gait)
    result = rl.train(args.algo, rl.GENOME_ENV, hp, args.out, timesteps=args.timesteps, seed=args.seed,
                      n_envs=args.n_envs, tensorboard=not args.no_tensorboard, callbacks=[best], record_genome=True,
                      extra_config={"hyperparams_file": str(args.config or f"configs/{args.algo}.yaml"), "command": command, "anchor": args.anchor},
                      anchor_genome=anchor)
    if best.best_genome is None:
        raise RuntimeError("training evaluated no genome (timesteps too small?)")

    # the policy's own answer: its deterministic (mean) genome, walked once more
    policy = rl.load_policy(result.model_path)
    net = paper_network(args.gait)
    obs = net_context(args.gait)
    mean_action = np.clip(policy(obs), -1.0, 1.0)
    if anchor is not None:  # the policy's action is an offset from the anchor's (as rl.AnchoredGenomeAction)
        anchor_action = genome_to_action(anchor, np.asarray(net.lower), np.asarray(net.upper))
        mean_action = np.clip(anchor_action + mean_action, -1.0, 1.0)
    mean_genome = np.clip(action_to_genome(mean_action, np.asarray(net.lower), np.asarray(net.upper)), net.lower, net.upper)
    env_only = {k: v for k, v in env_kwargs.items() if k != "gait"}
    mean_result = evaluate_population(mean_genome[None, :], gait=args.gait, **env_only)[0]
    final = "mean" if mean_result["reward"] > best.best_reward else "best_sampled"
    genome = mean_genome if final == "mean" else best.best_genome
    figures = mean_result if final == "mean" else best.best_info
    keep = ("reward", "fit_error", "forward_distance", "lateral_drift", "path_distance", "yaw_per_step", "energy",
            "mean_tilt", "fell", "time_to_fall", "failed")
    out = genome_record(
        net, genome,
        optimizer=f"rl-{args.algo}", gait=args.gait, seed=args.seed, chosen=final,
        reward=float(mean_result["reward"] if final == "mean" else best.best_reward),
        figures={k: figures.get(k) for k in keep if k in figures},
        best_sampled_reward=float(best.best_reward), mean_genome_reward=float(mean_result["reward"]),
        mean_genome=[float(v) for v in mean_genome],
        evaluations=int(best.evaluations + 1), training_timesteps=int(result.timesteps),
        history=[{"evaluations": e, "best_reward": b, "mean_reward": m} for e, b, m in best.history],
        seconds=float(result.seconds), evaluations_per_second=float(result.steps_per_second),
        n_envs=int(result.config["n_envs"]), env_kwargs=env_only, cpu_count=os.cpu_count(), command=command,
        anchor=args.anchor,
    )
    write_json(Path(args.out) / "result.json", out)
    summary = {k: out[k] for k in ("optimizer", "seed", "chosen", "reward", "best_sampled_reward", "mean_genome_reward",
                                   "evaluations", "seconds", "evaluations_per_second")}
    summary["figures"] = out["figures"]
    summary["result"] = str(Path(args.out) / "result.json")
    print(json.dumps(summary, indent=2))
    return out


def net_context(gait: str):
    """``NaoCPG-v0``'s (constant) observation for ``gait``."""
    from nao_cpg_env.envs.gaits import gait_spec

    return gait_spec(gait).context()

