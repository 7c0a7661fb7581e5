"""Training: SB3 with ``VecNormalize`` (saved with the model), TensorBoard logs, periodic evaluation
and checkpoints, and the run's ``config.json`` (hyperparameters, env keywords, genome, timing)."""

from __future__ import annotations

import json
import time
from copy import deepcopy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.logger import configure as configure_logger
from stable_baselines3.common.vec_env import VecNormalize

import nao_cpg_env
from nao_cpg_env.jsonio import jsonable, write_json
from nao_cpg_env.networks import paper_network

from ..results import package_versions
from .callbacks import SaveVecNormalize
from .envs import RESIDUAL_ENV, make_vec_env, resolve_env_kwargs
from .hyperparams import algorithm_class, algorithm_kwargs

MODEL_FILE = "model.zip"
VECNORMALIZE_FILE = "vecnormalize.pkl"
CONFIG_FILE = "config.json"
#: Packages whose versions a training record names.
RL_PACKAGES: tuple[str, ...] = ("stable_baselines3", "torch", "gymnasium", "mujoco", "numpy")


@dataclass
class TrainResult:
    """What :func:`train` wrote and measured."""

    out_dir: Path
    model_path: Path
    timesteps: int
    seconds: float
    steps_per_second: float
    config: dict[str, Any] = field(default_factory=dict)


def train(algo: str, env_id: str, hyperparams: Mapping[str, Any], out_dir: str | Path, *, timesteps: int | None = None,
          seed: int = 0, n_envs: int | None = None, eval_freq: int | None = None, n_eval_episodes: int | None = None,
          checkpoint_freq: int | None = None, tensorboard: bool = True, callbacks: Sequence[Any] = (),
          record_genome: bool = False, progress_bar: bool = False, verbose: int = 0,
          env_overrides: Sequence[Mapping[str, Any]] | None = None,
          extra_config: Mapping[str, Any] | None = None,
          anchor_genome: Sequence[float] | None = None) -> TrainResult:
    """Train ``algo`` on ``env_id`` and save ``model.zip``, ``vecnormalize.pkl`` (if normalising) and
    ``config.json`` into ``out_dir``; TensorBoard logs and ``progress.csv`` in ``out_dir/tb``, evaluations in ``out_dir/eval``
    (best model in ``out_dir/best``), checkpoints in ``out_dir/checkpoints``.

    Arguments left ``None`` come from the hyperparameter block (``n_timesteps``, ``n_envs``,
    ``eval_freq``, ``n_eval_episodes``, ``checkpoint_freq``); frequencies count total env steps,
    0 switches evaluation / checkpoints off. ``env_overrides``: per-copy env keywords (see
    :func:`make_vec_env`); the evaluation env takes the first. ``anchor_genome``: for ``NaoCPG-v0``,
    actions are offsets from this genome (:class:`AnchoredGenomeAction`; recorded in ``config.json``).
    """
    torch.set_num_threads(1)
    cls = algorithm_class(algo)
    hp = deepcopy(dict(hyperparams))
    timesteps = int(timesteps if timesteps is not None else hp.get("n_timesteps", 0))
    n_envs = int(n_envs if n_envs is not None else hp.get("n_envs", 1))
    eval_freq = int(eval_freq if eval_freq is not None else hp.get("eval_freq", 0))
    n_eval_episodes = int(n_eval_episodes if n_eval_episodes is not None else hp.get("n_eval_episodes", 5))
    checkpoint_freq = int(checkpoint_freq if checkpoint_freq is not None else hp.get("checkpoint_freq", 0))
    if timesteps < 1:
        raise ValueError(f"timesteps must be >= 1, got {timesteps}")
    for name, value in (("eval_freq", eval_freq), ("checkpoint_freq", checkpoint_freq), ("n_eval_episodes", n_eval_episodes)):
        if value < 0:
            raise ValueError(f"{name} must be >= 0, got {value}")
    kwargs = algorithm_kwargs(algo, hp)
    env_kwargs = resolve_env_kwargs(env_id, hp.get("env_kwargs") or {})
    normalize = hp.get("normalize", False)
    norm_kwargs = dict(normalize) if isinstance(normalize, dict) else ({} if normalize else None)
    if norm_kwargs is not None and "gamma" in kwargs:
        norm_kwargs.setdefault("gamma", kwargs["gamma"])

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    digest = code_digest()  # of the code the env workers load now
    overrides = [dict(o) for o in (env_overrides or [{}])]
    anchor = None if anchor_genome is None else [float(v) for v in anchor_genome]
    venv = make_vec_env(env_id, n_envs, seed, env_kwargs, env_overrides=overrides, record_genome=record_genome,
                        anchor_genome=anchor)
    eval_env = None
    try:
        if norm_kwargs is not None:
            venv = VecNormalize(venv, **norm_kwargs)
        cbs = list(callbacks)
        if eval_freq > 0:
            eval_env = make_vec_env(env_id, 1, seed + 10_000, env_kwargs, env_overrides=overrides[:1], subprocess=False,
                                    anchor_genome=anchor)
            if norm_kwargs is not None:  # statistics are synced from the training env at each evaluation
                eval_env = VecNormalize(eval_env, training=False, **{**norm_kwargs, "norm_reward": False})
            (out / "best").mkdir(exist_ok=True)
            save_norm = SaveVecNormalize(out / "best" / VECNORMALIZE_FILE) if norm_kwargs is not None else None
            cbs.append(EvalCallback(eval_env, callback_on_new_best=save_norm, n_eval_episodes=n_eval_episodes,
                                    eval_freq=max(eval_freq // n_envs, 1), log_path=str(out / "eval"),
                                    best_model_save_path=str(out / "best"), deterministic=True, verbose=0))
        if checkpoint_freq > 0:
            cbs.append(CheckpointCallback(save_freq=max(checkpoint_freq // n_envs, 1), save_path=str(out / "checkpoints"),
                                          save_vecnormalize=norm_kwargs is not None))
        tb = tensorboard and _has_tensorboard()
        model = cls(hp.get("policy", "MlpPolicy"), venv, seed=int(seed), verbose=verbose, device="cpu", **kwargs)
        # training curves: progress.csv always, TensorBoard events in out/tb when available
        formats = ["csv"] + (["tensorboard"] if tb else []) + (["stdout"] if verbose else [])
        model.set_logger(configure_logger(str(out / "tb" if tb else out), formats))
        t0 = time.perf_counter()
        model.learn(total_timesteps=timesteps, callback=CallbackList(cbs) if cbs else None, progress_bar=progress_bar)
        seconds = time.perf_counter() - t0
        model_path = out / MODEL_FILE
        model.save(model_path)
        if norm_kwargs is not None:
            venv.save(str(out / VECNORMALIZE_FILE))
        config = {
            "algo": algo, "env_id": env_id, "seed": int(seed), "timesteps": int(model.num_timesteps),
            "timesteps_requested": timesteps, "n_envs": n_envs, "normalize": norm_kwargs,
            "hyperparams": _plain(hp), "env_kwargs": _plain(env_kwargs), "env_overrides": _plain(overrides),
            "seconds": seconds, "steps_per_second": model.num_timesteps / seconds if seconds > 0 else float("nan"),
            "torch_threads": torch.get_num_threads(), "tensorboard": bool(tb),
            "eval_freq": eval_freq, "checkpoint_freq": checkpoint_freq, "versions": package_versions(RL_PACKAGES),
            "code_digest": digest, "anchor_genome": anchor,
            # SB3's model.zip and VecNormalize are pickles: load_policy checks these digests before loading
            "files_sha256": {p.name: file_sha256(p) for p in (model_path, out / VECNORMALIZE_FILE) if p.is_file()},
            **dict(extra_config or {}),
        }
        if env_id == RESIDUAL_ENV:
            config["gene_names"] = list(paper_network(env_kwargs.get("gait", "straight")).gene_names)
            config["genome"] = env_kwargs["genome"]
        write_json(out / CONFIG_FILE, config)
        return TrainResult(out, model_path, int(model.num_timesteps), seconds, config["steps_per_second"], config)
    finally:
        venv.close()
        if eval_env is not None:
            eval_env.close()


def _has_tensorboard() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def code_digest() -> str:
    """SHA-1 over the package's source files and its assets (robot model, reference gaits, genomes),
    to tell whether a policy is evaluated on the code and data it was trained on."""
    import hashlib

    from nao_cpg_env import asset_path

    pkg = Path(nao_cpg_env.__file__).resolve().parent
    files = sorted(pkg.rglob("*.py"))
    for folder in ("nao", "reference", "genomes"):
        try:
            files += sorted(f for f in Path(asset_path(folder)).rglob("*") if f.is_file())
        except FileNotFoundError:
            pass
    h = hashlib.sha1()
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _plain(obj: Any) -> Any:
    """A JSON-safe copy (numpy arrays as lists, tuples as lists, keys as strings)."""
    return json.loads(json.dumps(obj, default=jsonable))
