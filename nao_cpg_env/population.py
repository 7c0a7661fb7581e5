"""Fast evaluation of a population of CPG genomes: the optimizers' hot path.

``evaluate_population(genomes, gait, workers, **env_kwargs)`` returns, per genome,
the reward and ``info`` that ``NaoCPG-v0.step`` gives for it (the same code path,
:class:`nao_cpg_env.envs.evaluation.GenomeWalkEvaluator`), but for the whole
population at once: one batched CPG simulation, then the MuJoCo rollouts of all
genomes on a thread pool (:mod:`mujoco.batch`), stopping each at its fall.
Results do not depend on ``workers``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from nao_cpg_env._checks import real_array
from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator, make_evaluator

_CACHE: dict[tuple, GenomeWalkEvaluator] = {}
_CACHE_SIZE = 4


def evaluator_for(gait: str = "straight", **env_kwargs: Any) -> GenomeWalkEvaluator:
    """The (cached) evaluator of ``NaoCPG-v0`` made with these keywords."""
    key = (gait, tuple(sorted(env_kwargs.items())))
    if key not in _CACHE:
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = make_evaluator(gait, **env_kwargs)
    return _CACHE[key]


def evaluate_population(genomes: ArrayLike, gait: str = "straight", workers: int = 1, *, controller: Any = None,
                        sensors: Any = None, **env_kwargs: Any) -> list[dict[str, Any]]:
    """Walk every genome ``(P, n_genes)`` (genome units, not actions) and score it.

    ``env_kwargs`` are ``NaoCPG-v0``'s keywords (``n_cycles``, reward weights, fall
    thresholds, ...; not ``render_mode``). Returns a list of ``P`` dicts, each
    ``{"reward": float, **info}`` exactly as ``NaoCPG-v0.step`` of that genome
    (``info["action_clipped"]`` aside). Genes must lie within the network's bounds;
    a NaN, an out-of-bounds gene or a wrong shape raises ``ValueError`` naming it.
    ``workers``: threads for the physics (the caller's included).

    ``controller``: a factory ``genomes (n, n_genes) -> Controller`` (e.g. ``lambda g:
    AttitudeFeedbackCPG(g, gains, gait)``) stepped every control period inside the physics,
    with ``sensors`` a :class:`~nao_cpg_env.envs.closed_loop.SensorModel` (default ideal);
    see ``docs/feedback.md``.
    """
    for bad in ("render_mode", "width", "height"):
        if bad in env_kwargs:
            raise ValueError(f"evaluate_population does not render; drop the {bad!r} keyword")
    g = real_array(genomes, "genomes")
    if g.ndim != 2:
        raise ValueError(f"genomes must be a (P, n_genes) array, got shape {g.shape}")
    ev = evaluator_for(gait, **env_kwargs)
    if controller is None:
        return ev.evaluate(g, workers=workers)
    from nao_cpg_env.envs.closed_loop import evaluate_controllers  # imports the controllers

    return evaluate_controllers(ev, g, controller, workers=workers, sensors=sensors)[0]


def rewards_of(results: list[dict[str, Any]]) -> np.ndarray:
    """The ``reward`` of each result of :func:`evaluate_population`, as a ``(P,)`` array."""
    return np.array([r["reward"] for r in results], dtype=float)
