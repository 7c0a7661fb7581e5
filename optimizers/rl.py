"""Stable-Baselines3 tooling: vectorised envs, YAML hyperparameters, training, loading a policy back.

Needs the ``rl`` extra (torch, stable-baselines3); nothing in ``nao_cpg_env`` imports this.

- :func:`load_hyperparams`: one block per env id from an RL-Zoo-style YAML file
  (``configs/ppo.yaml``, ``configs/sac.yaml``), with ``key=value`` overrides
  (dotted keys reach into ``policy_kwargs`` / ``env_kwargs`` / ``normalize``).
- :func:`make_vec_env`: ``n_envs`` monitored copies of an env (``SubprocVecEnv`` when
  ``n_envs > 1``), seeded ``seed, seed + 1, ...``.
- :func:`train`: SB3 with ``VecNormalize`` (saved with the model), TensorBoard logs,
  periodic evaluation and checkpoints; writes ``model.zip``, ``vecnormalize.pkl`` and
  ``config.json`` (hyperparameters, env keywords, the genome, timing) into ``out_dir``.
- :func:`load_policy`: a trained model back as a deterministic ``obs -> action`` callable
  (:class:`LoadedPolicy`), normalisation included, for :mod:`optimizers.walking_table`.
"""

from __future__ import annotations

import functools
import inspect
import json
import pickle
import re
import time
from copy import deepcopy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import gymnasium
import numpy as np
import torch
import yaml
from numpy.typing import ArrayLike, NDArray
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.logger import configure as configure_logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

import nao_cpg_env  # noqa: F401  (registers the env ids, also in a fresh worker process)
from nao_cpg_env.cpg import paper_network
from nao_cpg_env.genomes import resolve_genome

#: Algorithms by command-line name.
ALGOS: tuple[str, ...] = ("ppo", "sac")
RESIDUAL_ENV: str = "NaoCPGResidual-v0"
GENOME_ENV: str = "NaoCPG-v0"
#: Keys of a hyperparameter block that are not keywords of the SB3 algorithm.
RUN_KEYS: tuple[str, ...] = ("policy", "n_timesteps", "n_envs", "normalize", "env_kwargs", "eval_freq",
                             "n_eval_episodes", "checkpoint_freq")
#: ``policy_kwargs.activation_fn`` names.
ACTIVATIONS: tuple[str, ...] = ("tanh", "relu", "elu", "leaky_relu")
MODEL_FILE = "model.zip"
VECNORMALIZE_FILE = "vecnormalize.pkl"
CONFIG_FILE = "config.json"


# ------------------------------------------------------------------ hyperparameters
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


# ------------------------------------------------------------------------- envs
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


# ------------------------------------------------------------------------ training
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
            save_norm = _SaveVecNormalize(out / "best" / VECNORMALIZE_FILE) if norm_kwargs is not None else None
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
            "eval_freq": eval_freq, "checkpoint_freq": checkpoint_freq, "versions": _versions(),
            "code_digest": digest, "anchor_genome": anchor,
            **dict(extra_config or {}),
        }
        if env_id == RESIDUAL_ENV:
            config["gene_names"] = list(paper_network(env_kwargs.get("gait", "straight")).gene_names)
            config["genome"] = env_kwargs["genome"]
        (out / CONFIG_FILE).write_text(json.dumps(config, indent=2) + "\n")
        return TrainResult(out, model_path, int(model.num_timesteps), seconds, config["steps_per_second"], config)
    finally:
        venv.close()
        if eval_env is not None:
            eval_env.close()


class _SaveVecNormalize(BaseCallback):
    """On a new best evaluation, save the training env's normalisation next to the best model."""

    def __init__(self, path: Path):
        super().__init__()
        self.path = Path(path)

    def _on_step(self) -> bool:
        norm = self.model.get_vec_normalize_env()
        if norm is not None:
            norm.save(str(self.path))
        return True


def _has_tensorboard() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def _plain(obj: Any) -> Any:
    """JSON-safe copy (numpy arrays to lists)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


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


def _versions() -> dict[str, str | None]:
    from importlib import metadata

    out: dict[str, str | None] = {}
    for name in ("stable_baselines3", "torch", "gymnasium", "mujoco", "numpy"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


# ------------------------------------------------------------------------- loading
@dataclass
class LoadedPolicy:
    """A trained SB3 model as a deterministic ``obs -> action`` function, its observation
    normalisation applied; ``config`` is the run's ``config.json``."""

    model: Any
    config: dict[str, Any]
    normalizer: Any | None = None
    path: Path | None = None

    def __call__(self, obs: NDArray) -> NDArray[np.float32]:
        o = np.asarray(obs, dtype=np.float64)
        if self.normalizer is not None:
            o = self.normalizer.normalize_obs(o)
        action, _ = self.model.predict(o, deterministic=True)
        return np.asarray(action, dtype=np.float32)

    @property
    def genome(self) -> NDArray[np.float64] | None:
        """The CPG genome the residual policy was trained on (``None`` for other envs)."""
        g = self.config.get("genome")
        return None if g is None else np.asarray(g, dtype=float)

    def env_kwargs_for_walks(self) -> dict[str, Any]:
        """The training env's keywords a walk must share (residual bound, timing, thresholds), without the
        ones a walking test sets itself (genome, gait, pushes, reset noise, rendering)."""
        own = {"genome", "gait", "push_magnitude", "push_interval", "push_duration", "reset_noise_scale",
               "render_mode", "width", "height"}
        return {k: v for k, v in (self.config.get("env_kwargs") or {}).items() if k not in own}


def find_config(model_path: Path) -> Path:
    """``config.json`` beside the model, or one folder up (``best/``, ``checkpoints/``)."""
    for folder in (model_path.parent, model_path.parent.parent):
        if (folder / CONFIG_FILE).is_file():
            return folder / CONFIG_FILE
    raise FileNotFoundError(f"no {CONFIG_FILE} beside {model_path} or one folder up (the run's record is needed)")


def find_vecnormalize(model_path: Path) -> Path | None:
    """The normalisation statistics saved with ``model_path``: ``vecnormalize.pkl`` beside it, or a
    checkpoint's ``<prefix>_vecnormalize_<n>_steps.pkl``; ``None`` if there is none."""
    beside = model_path.parent / VECNORMALIZE_FILE
    if beside.is_file():
        return beside
    m = re.fullmatch(r"(.+)_(\d+)_steps", model_path.stem)
    if m:
        ck = model_path.parent / f"{m.group(1)}_vecnormalize_{m.group(2)}_steps.pkl"
        if ck.is_file():
            return ck
    return None


def load_policy(model_path: str | Path, vecnormalize: str | Path | None = None) -> LoadedPolicy:
    """Load ``model.zip`` (or a best / checkpoint model) of :func:`train` with its normalisation."""
    torch.set_num_threads(1)
    path = Path(model_path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file at {path}")
    config = json.loads(find_config(path).read_text())
    if config.get("algo") not in ALGOS:
        raise ValueError(f"{find_config(path)}: 'algo' must be one of {ALGOS}, got {config.get('algo')!r}")
    model = algorithm_class(config["algo"]).load(str(path), device="cpu")
    normalizer = None
    if config.get("normalize") is not None and config["normalize"].get("norm_obs", True):
        norm_path = Path(vecnormalize) if vecnormalize is not None else find_vecnormalize(path)
        if norm_path is None or not norm_path.is_file():
            raise FileNotFoundError(f"{path} was trained with observation normalisation but no statistics were found "
                                    f"(looked for {norm_path or path.parent / VECNORMALIZE_FILE})")
        with open(norm_path, "rb") as fh:
            normalizer = pickle.load(fh)
        normalizer.training = False
    return LoadedPolicy(model=model, config=config, normalizer=normalizer, path=path)


# ---------------------------------------------------------------- RL over the genome
class BestGenome(BaseCallback):
    """Keeps the best genome any ``NaoCPG-v0`` step evaluated (envs made with ``record_genome=True``),
    and every ``every`` evaluations a history row ``(evaluations, best reward so far, mean reward of the last ones)``."""

    def __init__(self, every: int = 50):
        super().__init__()
        if int(every) != every or every < 1:
            raise ValueError(f"every must be a positive integer, got {every!r}")
        self.every = int(every)
        self.best_reward = -np.inf
        self.best_genome: NDArray[np.float64] | None = None
        self.best_info: dict[str, Any] = {}
        self.evaluations = 0
        self.history: list[tuple[int, float, float]] = []
        self._batch: list[float] = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            ep = info.get("episode")
            if ep is None or "genome" not in info:
                continue
            r = float(ep["r"])  # the Monitor's raw reward, whatever normalisation is on
            self.evaluations += 1
            self._batch.append(r)
            if r > self.best_reward:
                self.best_reward, self.best_genome = r, np.asarray(info["genome"], dtype=float).copy()
                self.best_info = {k: v for k, v in info.items()
                                  if k not in ("genome", "episode", "terminal_observation", "TimeLimit.truncated")}
            if self.evaluations % self.every == 0:
                self.history.append((self.evaluations, float(self.best_reward), float(np.mean(self._batch))))
                self._batch = []
        return True
