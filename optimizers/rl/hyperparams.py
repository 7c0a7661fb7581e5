"""RL-Zoo-style hyperparameters: YAML blocks per env id, ``key=value`` overrides, SB3 keywords."""

from __future__ import annotations

import inspect
import re
from copy import deepcopy
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
import yaml
from stable_baselines3 import PPO, SAC

#: Algorithms by command-line name.
ALGOS: tuple[str, ...] = ("ppo", "sac")
#: Keys of a hyperparameter block that are not keywords of the SB3 algorithm.
RUN_KEYS: tuple[str, ...] = ("policy", "n_timesteps", "n_envs", "normalize", "env_kwargs", "eval_freq",
                             "n_eval_episodes", "checkpoint_freq")
#: ``policy_kwargs.activation_fn`` names.
ACTIVATIONS: tuple[str, ...] = ("tanh", "relu", "elu", "leaky_relu")


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b=value"`` -> ``(["a", "b"], value)``, the value read as YAML (``3e-4``, ``[64, 64]``, ``true``)."""
    if "=" not in text:
        raise ValueError(f"hyperparameter override {text!r} must look like key=value")
    key, value = text.split("=", 1)
    keys = [k.strip() for k in key.split(".")]
    if not all(keys):
        raise ValueError(f"hyperparameter override {text!r} has an empty key")
    parsed = yaml.safe_load(value) if value.strip() else None
    if isinstance(parsed, str) and re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+", parsed):
        parsed = float(parsed)  # YAML 1.1 reads 3e-4 as a string
    return keys, parsed


def load_hyperparams(path: str | Path, env_id: str, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """The block of ``env_id`` in the YAML file at ``path``, overrides applied (see :func:`parse_override`)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no hyperparameter file at {path}")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict) or env_id not in data:
        have = sorted(data) if isinstance(data, dict) else []
        raise ValueError(f"{path} has no block for {env_id!r} (it has {have})")
    hp = deepcopy(data[env_id]) or {}
    for text in overrides:
        keys, value = parse_override(text)
        node = hp
        for k in keys[:-1]:
            if not isinstance(node.get(k, {}), dict):
                raise ValueError(f"override {text!r}: {k!r} is not a mapping")
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    return hp


def _schedule(value: Any, name: str):
    """A float, or ``"lin_X"`` (RL Zoo): linear decay from X to 0 over training."""
    if isinstance(value, str):
        m = re.fullmatch(r"lin_(.+)", value)
        if not m:
            raise ValueError(f"{name} must be a number or 'lin_<number>', got {value!r}")
        start = float(m.group(1))
        return lambda progress_remaining: progress_remaining * start
    return float(value)


def algorithm_kwargs(algo: str, hp: Mapping[str, Any]) -> dict[str, Any]:
    """The SB3 constructor keywords of a hyperparameter block; ``ValueError`` naming an unknown key."""
    cls = algorithm_class(algo)
    allowed = set(inspect.signature(cls.__init__).parameters) - {"self", "policy", "env", "seed", "tensorboard_log",
                                                                  "verbose", "device", "_init_setup_model"}
    kwargs: dict[str, Any] = {}
    for key, value in hp.items():
        if key in RUN_KEYS:
            continue
        if key not in allowed:
            raise ValueError(f"unknown {algo.upper()} hyperparameter {key!r} (known: {sorted(allowed) + list(RUN_KEYS)})")
        kwargs[key] = value
    for key in ("learning_rate", "clip_range"):
        if key in kwargs:
            kwargs[key] = _schedule(kwargs[key], key)
    if "policy_kwargs" in kwargs:
        pk = dict(kwargs["policy_kwargs"] or {})
        if "activation_fn" in pk:
            name = pk["activation_fn"]
            if name not in ACTIVATIONS:
                raise ValueError(f"policy_kwargs.activation_fn must be one of {ACTIVATIONS}, got {name!r}")
            pk["activation_fn"] = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU,
                                   "leaky_relu": torch.nn.LeakyReLU}[name]
        kwargs["policy_kwargs"] = pk
    if "train_freq" in kwargs and isinstance(kwargs["train_freq"], list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    return kwargs


def algorithm_class(algo: str):
    """The SB3 class of ``"ppo"`` / ``"sac"``."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return {"ppo": PPO, "sac": SAC}[algo]
