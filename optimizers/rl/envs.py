"""Env factories and wrappers for SB3: monitored vectorised copies, the genome env's anchored actions."""

from __future__ import annotations

import functools
from typing import Any, Mapping, Sequence

import gymnasium
import numpy as np
from numpy.typing import ArrayLike
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import nao_cpg_env  # noqa: F401  (registers the env ids, also in a fresh worker process)
from nao_cpg_env.genomes import resolve_genome

RESIDUAL_ENV: str = "NaoCPGResidual-v0"
GENOME_ENV: str = "NaoCPG-v0"


class AnchoredGenomeAction(gymnasium.ActionWrapper):
    """For ``NaoCPG-v0``: the policy's action is an offset from an anchor genome's action,
    ``clip(anchor + action, -1, 1)``, so a fresh policy (mean action ~0) searches around a known
    genome (e.g. the GA's fit optimum) instead of around the middle of the bounds."""

    def __init__(self, env: gymnasium.Env, anchor_genome: ArrayLike):
        super().__init__(env)
        net_env = env.unwrapped
        genome = np.asarray(anchor_genome, dtype=float).reshape(-1)
        if genome.shape != net_env.action_space.shape:
            raise ValueError(f"anchor genome has {genome.size} genes, the env's genome {net_env.action_space.shape[0]}")
        self.anchor = np.asarray(net_env.genome_to_action(genome), dtype=np.float64)

    def action(self, action):
        return np.clip(self.anchor + np.asarray(action, dtype=np.float64), -1.0, 1.0).astype(np.float32)


class GenomeInInfo(gymnasium.Wrapper):
    """For ``NaoCPG-v0``: ``info["genome"]`` is the genome the step evaluated."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if isinstance(self.env, AnchoredGenomeAction):
            action = self.env.action(action)
        info["genome"] = self.env.unwrapped.action_to_genome(np.clip(np.asarray(action, dtype=float), -1.0, 1.0))
        return obs, reward, terminated, truncated, info


def _make_env(env_id: str, env_kwargs: Mapping[str, Any], record_genome: bool = False,
              anchor_genome: Sequence[float] | None = None) -> gymnasium.Env:
    env = gymnasium.make(env_id, **dict(env_kwargs))
    if anchor_genome is not None:
        if env_id != GENOME_ENV:
            raise ValueError(f"an anchor genome applies to {GENOME_ENV} only, not {env_id}")
        env = AnchoredGenomeAction(env, anchor_genome)
    if record_genome:
        env = GenomeInInfo(env)
    return Monitor(env)


def make_vec_env(env_id: str, n_envs: int = 1, seed: int = 0, env_kwargs: Mapping[str, Any] | None = None,
                 *, env_overrides: Sequence[Mapping[str, Any]] | None = None, record_genome: bool = False,
                 subprocess: bool | None = None, anchor_genome: Sequence[float] | None = None):
    """``n_envs`` monitored copies of ``env_id``; ``SubprocVecEnv`` when ``n_envs > 1`` (unless
    ``subprocess=False``), else ``DummyVecEnv``. Copy ``i`` is seeded ``seed + i`` on its first reset and
    made with ``{**env_kwargs, **env_overrides[i % len(env_overrides)]}`` (e.g. pushes in some copies only)."""
    if int(n_envs) != n_envs or n_envs < 1:
        raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
    overrides = list(env_overrides or [{}])
    fns = [functools.partial(_make_env, env_id, {**dict(env_kwargs or {}), **dict(overrides[i % len(overrides)])},
                             record_genome, anchor_genome) for i in range(int(n_envs))]
    use_sub = n_envs > 1 if subprocess is None else subprocess
    venv = SubprocVecEnv(fns) if use_sub else DummyVecEnv(fns)
    venv.seed(int(seed))
    return venv


def resolve_env_kwargs(env_id: str, env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` with the residual env's genome made explicit (the shipped default if none given),
    so the trained policy and its record name the CPG it was trained on."""
    kw = dict(env_kwargs)
    if env_id == RESIDUAL_ENV:
        kw["genome"] = [float(v) for v in resolve_genome(kw.get("genome"), kw.get("gait", "straight"))]
    return kw
