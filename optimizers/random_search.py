"""Uniform random search within the genome bounds: the baseline that shows what an optimiser adds.

Genomes are drawn uniformly in ``[lower, upper]`` from the run's one generator, in batches
evaluated through a backend like any optimiser's population; the best one found is kept.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

Evaluate = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class RandomSearchSettings:
    """``evaluations``: the budget of one optimisation (one stage); ``batch``: genomes per step."""

    evaluations: int = 10_000
    batch: int = 100
    #: With a start genome: Gaussian samples around it with this sd (normalised [0, 1] units), clipped to the box.
    spread: float = 0.05

    def __post_init__(self) -> None:
        if self.evaluations < 0:
            raise ValueError(f"evaluations must be >= 0, got {self.evaluations}")
        if self.batch < 1:
            raise ValueError(f"batch must be >= 1, got {self.batch}")
        if not 0.0 < self.spread <= 1.0:
            raise ValueError(f"spread must be in (0, 1] (normalised genome units), got {self.spread}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class RandomSearchState:
    evaluations: int = 0
    best_values: NDArray[np.float64] | None = None
    best_objective: float = math.inf
    history: list[float] = field(default_factory=list)
    history_evaluations: list[int] = field(default_factory=list)


def run_random_search(evaluate: Evaluate, lower, upper, settings: RandomSearchSettings, rng: np.random.Generator, *,
                      state: RandomSearchState | None = None,
                      on_batch: Callable[[RandomSearchState], None] | None = None,
                      start: ArrayLike | None = None) -> RandomSearchState:
    """Evaluate exactly ``settings.evaluations`` genomes (the last batch shortened): uniform in the
    box, or with ``start`` (gene values) Gaussian around it with sd ``settings.spread`` of each
    gene's range, clipped to the box. Continues from ``state`` if given; ``on_batch`` is called
    after every batch."""
    lower = np.asarray(lower, dtype=float).reshape(-1)
    upper = np.asarray(upper, dtype=float).reshape(-1)
    if lower.shape != upper.shape or not np.all(np.isfinite(lower) & np.isfinite(upper) & (upper >= lower)):
        bad = np.flatnonzero(~(np.isfinite(lower) & np.isfinite(upper) & (upper >= lower))) if lower.shape == upper.shape else [0]
        raise ValueError(f"gene {int(bad[0])}: bounds must be finite with upper >= lower (and as many lower as upper)")
    if start is not None:
        start = np.asarray(start, dtype=float).reshape(-1)
        if start.shape != lower.shape or not np.all(np.isfinite(start)):
            raise ValueError(f"start must be {lower.size} finite gene values, got shape {start.shape}")
    state = RandomSearchState() if state is None else state
    while state.evaluations < settings.evaluations:
        n = min(settings.batch, settings.evaluations - state.evaluations)
        if start is None:
            values = lower + (upper - lower) * rng.random((n, lower.size))
        else:
            values = np.clip(start + settings.spread * (upper - lower) * rng.standard_normal((n, lower.size)), lower, upper)
        objectives = np.asarray(evaluate(values), dtype=float).reshape(-1)
        if objectives.shape != (n,):
            raise ValueError(f"objective returned {objectives.size} values for {n} genomes")
        key = np.where(np.isnan(objectives), np.inf, objectives)
        best = int(np.argmin(key))
        if state.best_values is None or key[best] < state.best_objective:
            state.best_objective, state.best_values = float(key[best]), values[best].copy()
        state.evaluations += n
        state.history.append(state.best_objective)
        state.history_evaluations.append(state.evaluations)
        if on_batch is not None:
            on_batch(state)
    return state


class RandomSearchStageOptimiser:
    """Random search as a :class:`optimizers.staging.StageOptimiser`, evaluated through ``backend``."""

    label = "random search"

    def __init__(self, settings: RandomSearchSettings, backend, progress: bool = False):
        self.settings, self.backend, self.progress = settings, backend, progress

    def __call__(self, objective, rng, state, on_step):
        lower, upper = np.asarray(objective.lower, dtype=float), np.asarray(objective.upper, dtype=float)

        def evaluate(values):
            return self.backend.map_rows(objective, values)

        final = run_random_search(evaluate, lower, upper, self.settings, rng, state=state, on_batch=on_step,
                                  start=getattr(objective, "seed_values", None))
        best = final.best_values if final.best_values is not None else (lower + upper) / 2
        return best, final.evaluations, list(final.history)


from . import registry  # noqa: E402

registry.register("random", RandomSearchSettings, RandomSearchStageOptimiser, label="random search")
