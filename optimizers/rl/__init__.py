"""Stable-Baselines3 tooling, one concept per module; needs the ``rl`` extra (torch,
stable-baselines3); nothing in ``nao_cpg_env`` imports this.

- :mod:`.hyperparams`: :func:`load_hyperparams`, one block per env id from an RL-Zoo-style YAML
  file (``configs/ppo.yaml``, ``configs/sac.yaml``), with ``key=value`` overrides (dotted keys
  reach into ``policy_kwargs`` / ``env_kwargs`` / ``normalize``), and the SB3 keywords of a block.
- :mod:`.envs`: :func:`make_vec_env`, ``n_envs`` monitored copies of an env (``SubprocVecEnv``
  when ``n_envs > 1``), seeded ``seed, seed + 1, ...``; the genome env's wrappers.
- :mod:`.training`: :func:`train`, SB3 with ``VecNormalize`` (saved with the model), TensorBoard
  logs, periodic evaluation and checkpoints; writes ``model.zip``, ``vecnormalize.pkl`` and
  ``config.json`` into ``out_dir``.
- :mod:`.policies`: :func:`load_policy`, a trained model back as a deterministic ``obs -> action``
  callable (:class:`LoadedPolicy`), for :mod:`optimizers.walking_table`; :func:`residual_spec`, a
  residual policy as a controller for the robustness benchmark; :func:`shipped_residual_model`.
- :mod:`.callbacks`: the callbacks :func:`train` and RL over the genome use.
"""

from .callbacks import BestGenome, SaveVecNormalize
from .envs import GENOME_ENV, RESIDUAL_ENV, AnchoredGenomeAction, GenomeInInfo, make_vec_env, resolve_env_kwargs
from .hyperparams import ACTIVATIONS, ALGOS, RUN_KEYS, algorithm_class, algorithm_kwargs, load_hyperparams, parse_override
from .policies import SHIPPED_RESIDUAL_DIR, LoadedPolicy, find_config, find_vecnormalize, load_policy, residual_spec, shipped_residual_model
from .training import CONFIG_FILE, MODEL_FILE, VECNORMALIZE_FILE, TrainResult, code_digest, train

__all__ = [
    "ACTIVATIONS", "ALGOS", "CONFIG_FILE", "GENOME_ENV", "MODEL_FILE", "RESIDUAL_ENV", "RUN_KEYS", "VECNORMALIZE_FILE",
    "AnchoredGenomeAction", "BestGenome", "GenomeInInfo", "LoadedPolicy", "SaveVecNormalize", "TrainResult",
    "algorithm_class", "algorithm_kwargs", "code_digest", "find_config", "find_vecnormalize", "load_hyperparams",
    "load_policy", "make_vec_env", "parse_override", "residual_spec", "resolve_env_kwargs", "SHIPPED_RESIDUAL_DIR",
    "shipped_residual_model", "train",
]
