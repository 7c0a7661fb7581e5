"""Walk the pure CPG and the CPG + residual policy, same seeds, and compare their walking figures.

    nao-cpg evaluate-residual --model runs/residual/ppo_s0/model.zip --episodes 10 [--push] \
        --json results/residual/ppo_s0.json [--video results/residual/ppo_s0.mp4]

Both controllers walk the CPG genome the policy was trained on, in ``NaoCPGResidual-v0``,
for ``--n-cycles`` gait cycles (default 10) after stand + transition; episode ``i`` is
reset with seed ``--seed + i`` for both, so with ``--push`` both meet the same pushes
(:data:`optimizers.walking_table.TABLE_PUSH_MAGNITUDE` N unless ``--push-magnitude``). Writes
``{"cpg": {...}, "residual": {...}, "settings": {...}}``; each of ``cpg`` / ``residual``
holds ``forward_distance``, ``falls``, ``survival_time``, ``energy``, ``lateral_drift``
as ``{"mean", "sd"}`` over the episodes, plus the episodes themselves. ``--video``
renders the residual policy's first episode.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from optimizers.commands import _args
from optimizers.commands._types import finite_float, positive_float, positive_int, seed



NAME = "evaluate-residual"
ORDER = 61
HELP = "walk the pure CPG and the CPG + residual policy on the same seeds and compare"


def configure(p: argparse.ArgumentParser) -> None:
    from optimizers.walking_table import DEFAULT_SEED, TABLE_PUSH_MAGNITUDE, TABLE_CYCLES

    p.add_argument("--model", type=Path, default=None,
                   help="model.zip of nao-cpg train-residual (default: the shipped straight policy, assets/policies/)")
    p.add_argument("--vecnormalize", type=Path, default=None, help="normalisation statistics (default: found beside the model)")
    p.add_argument("--episodes", type=positive_int, default=10)
    p.add_argument("--push", action="store_true", help="random pushes on the torso")
    p.add_argument("--push-magnitude", type=finite_float(0.0), default=TABLE_PUSH_MAGNITUDE, help="push force, N")
    p.add_argument("--n-cycles", type=positive_int, default=TABLE_CYCLES, help="gait cycles walked after the transition")
    p.add_argument("--seed", type=seed, default=DEFAULT_SEED, help="seed of the first episode")
    p.add_argument("--json", type=Path, default=Path("results/evaluate_residual.json"))
    p.add_argument("--video", type=Path, default=None, help="mp4 of the residual policy's first episode")
    p.add_argument("--video-fps", type=positive_float, default=10.0,
                   help="frames per second of simulated time (offscreen rendering can take ~0.3 s a frame on a CPU)")


def evaluate(args: argparse.Namespace) -> dict:
    from optimizers.rl import load_policy
    from optimizers.walking_table import WalkSettings, walk

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.model is None:
        from optimizers.rl import shipped_residual_model

        args.model = shipped_residual_model("straight")
    policy = load_policy(args.model, args.vecnormalize)
    if policy.genome is None:
        raise ValueError(f"{args.model} was not trained on the residual env (its config.json has no genome)")
    gait = policy.config.get("env_kwargs", {}).get("gait", "straight")
    settings = WalkSettings(gait=gait, n_cycles=args.n_cycles, push=args.push, push_magnitude=args.push_magnitude)
    env_kwargs = policy.env_kwargs_for_walks()
    out = {
        "cpg": walk(policy.genome, None, episodes=args.episodes, seed=args.seed, settings=settings, **env_kwargs),
        "residual": walk(policy.genome, policy, episodes=args.episodes, seed=args.seed, settings=settings, **env_kwargs),
        "settings": {**settings.to_dict(), "episodes": args.episodes, "seed": args.seed, "model": str(args.model),
                     "trained_timesteps": policy.config.get("timesteps"), "trained_with_push": policy.config.get("push"),
                     "algo": policy.config.get("algo"), "training_seed": policy.config.get("seed"),
                     "env_kwargs": env_kwargs},
    }
    from optimizers.rl import code_digest

    now = code_digest()
    out["settings"]["code_digest"] = now
    out["settings"]["same_code_as_training"] = policy.config.get("code_digest") == now
    if args.video is not None:
        out["video"] = str(write_video(args.video, policy, settings, args.seed, env_kwargs, args.video_fps))
    return out


def write_video(path: Path, policy, settings, seed: int, env_kwargs: dict, fps: float = 10.0) -> Path:
    """Render the policy's episode with ``seed`` into an mp4 playing in real time at ``fps``."""
    import imageio.v2 as imageio

    from optimizers.walking_table import make_walk_env, walk_episode

    if not fps > 0:
        raise ValueError(f"--video-fps must be > 0, got {fps}")
    env = make_walk_env(policy.genome, settings, render_mode="rgb_array", **env_kwargs)
    frames: list = []
    try:
        every = max(int(round(1.0 / (fps * env.unwrapped.control_dt))), 1)
        walk_episode(env, policy, seed, frames=frames, frame_every=every)
    finally:
        env.close()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimwrite(path, frames, fps=1.0 / (every * env.unwrapped.control_dt), macro_block_size=8)
    return path


def main(argv=None) -> dict:
    """``nao-cpg evaluate-residual`` called from Python; returns its summary."""
    return execute(_args.parse(configure, argv, "nao-cpg evaluate-residual"))


def run(args: argparse.Namespace) -> int:
    execute(args)
    return 0


def execute(args: argparse.Namespace) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    result = evaluate(args)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    brief = {k: {m: result[k][m] for m in ("forward_distance", "falls", "survival_time", "energy", "lateral_drift")}
             for k in ("cpg", "residual")}
    print(json.dumps({"push": args.push, **brief}, indent=2))
    print(f"wrote {args.json}")
    return result

