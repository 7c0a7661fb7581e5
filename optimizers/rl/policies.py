"""Loading a trained policy back: a deterministic ``obs -> action`` callable, normalisation included."""

from __future__ import annotations

import json
import pickle
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from .hyperparams import ALGOS, algorithm_class
from .training import CONFIG_FILE, MODEL_FILE, VECNORMALIZE_FILE, file_sha256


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


def check_recorded_digest(path: Path, config_path: Path, config: dict[str, Any]) -> None:
    """``ValueError`` naming ``path`` when ``config.json`` recorded a SHA-256 for it (a file
    :func:`~optimizers.rl.training.train` wrote beside it) and the file no longer has it. Model and
    normalisation files are pickles: load only files you made (best / checkpoint models carry no
    recorded digest)."""
    recorded = (config.get("files_sha256") or {}).get(path.name)
    if recorded is None or path.resolve().parent != config_path.resolve().parent:
        return
    if file_sha256(path) != recorded:
        raise ValueError(f"{path} does not match the SHA-256 recorded in {config_path} when it was written "
                         "(changed or damaged); it is a pickle, so it is not loaded")


def load_policy(model_path: str | Path, vecnormalize: str | Path | None = None) -> LoadedPolicy:
    """Load ``model.zip`` (or a best / checkpoint model) of :func:`train` with its normalisation."""
    torch.set_num_threads(1)
    path = Path(model_path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file at {path}")
    config_path = find_config(path)
    config = json.loads(config_path.read_text())
    if config.get("algo") not in ALGOS:
        raise ValueError(f"{config_path}: 'algo' must be one of {ALGOS}, got {config.get('algo')!r}")
    check_recorded_digest(path, config_path, config)
    model = algorithm_class(config["algo"]).load(str(path), device="cpu")
    normalizer = None
    if config.get("normalize") is not None and config["normalize"].get("norm_obs", True):
        norm_path = Path(vecnormalize) if vecnormalize is not None else find_vecnormalize(path)
        if norm_path is None or not norm_path.is_file():
            raise FileNotFoundError(f"{path} was trained with observation normalisation but no statistics were found "
                                    f"(looked for {norm_path or path.parent / VECNORMALIZE_FILE})")
        check_recorded_digest(norm_path, config_path, config)
        with open(norm_path, "rb") as fh:
            normalizer = pickle.load(fh)
        normalizer.training = False
    return LoadedPolicy(model=model, config=config, normalizer=normalizer, path=path)


#: Where the shipped residual policy of a gait lies under the package's assets (its training command
#: is in its ``config.json``; docs/feedback.md).
SHIPPED_RESIDUAL_DIR: dict[str, tuple[str, ...]] = {"straight": ("policies", "straight_residual_ppo")}
#: Residual-env keywords a policy's training must share with the benchmark's walk for the seam to be its
#: loop (each the ``nao_cpg_env.envs.evaluation`` constant of its name in capitals).
_SEAM_TIMING = ("cpg_dt", "cpg_warmup", "settle_time", "transition_time")


def shipped_residual_model(gait: str = "straight") -> Path:
    """``model.zip`` of the residual policy shipped for ``gait`` (``FileNotFoundError`` naming what is missing)."""
    from nao_cpg_env.paths import asset_path

    if gait not in SHIPPED_RESIDUAL_DIR:
        raise FileNotFoundError(f"no residual policy is shipped for the {gait!r} gait (shipped: {', '.join(SHIPPED_RESIDUAL_DIR)})")
    return asset_path(*SHIPPED_RESIDUAL_DIR[gait], MODEL_FILE)


def residual_spec(policy: LoadedPolicy):
    """The policy as a controller for the robustness benchmark (:class:`~nao_cpg_env.residual_controller.ResidualSpec`):
    its genome, gait, residual bound and control period from its ``config.json``. A policy trained with
    another CPG step, warm-up or start than the benchmark's walk is refused (the seam would not be its loop)."""
    from nao_cpg_env.envs import evaluation
    from nao_cpg_env.controller_file import read_feedback
    from nao_cpg_env.residual_controller import CONTROL_DT, RESIDUAL_SCALE, ResidualSpec

    if policy.genome is None:
        raise ValueError(f"{policy.path} was not trained on the residual env (its config.json has no genome)")
    kw = policy.config.get("env_kwargs") or {}
    for key in _SEAM_TIMING:
        walked = getattr(evaluation, key.upper())
        if key in kw and abs(float(kw[key]) - walked) > 1e-12:
            raise ValueError(f"{policy.path} was trained with {key} = {kw[key]}, the benchmark walks with {walked}")
    provenance = {"model": str(policy.path), "model_sha256": file_sha256(policy.path) if policy.path else None,
                  "algo": policy.config.get("algo"), "timesteps": policy.config.get("timesteps")}
    kinds, gains = read_feedback(kw["feedback"], str(policy.path)) if kw.get("feedback") is not None else ((), np.zeros(0))
    return ResidualSpec(kw.get("gait", "straight"), policy.genome, policy,
                        residual_scale=float(kw.get("residual_scale", RESIDUAL_SCALE)),
                        control_period=float(kw.get("control_dt", CONTROL_DT)), provenance=provenance,
                        kinds=kinds, gains=gains)
