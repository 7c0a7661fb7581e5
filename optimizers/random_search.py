"""Uniform random search within the genome bounds: the baseline that shows what an optimizer adds.

Genomes are drawn uniformly in ``[lower, upper]`` from the run's one generator, in batches
evaluated through a backend like any optimizer's population; the best one found is kept.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .backends import SerialBackend
from .base import AskTellOptimizer, FunctionObjective
from .checkpoint import checkpoint_state

Evaluate = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class RandomSearchSettings:
    """``evaluations``: the budget of one optimization (one stage); ``batch``: genomes per step."""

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


@checkpoint_state
@dataclass
class RandomSearchState:
    evaluations: int = 0
    best_values: NDArray[np.float64] | None = None
    best_objective: float = math.inf
    history: list[float] = field(default_factory=list)
    history_evaluations: list[int] = field(default_factory=list)

    def to_data(self) -> dict:
        return {"evaluations": self.evaluations, "best_values": self.best_values, "best_objective": self.best_objective,
                "history": np.asarray(self.history, dtype=float),
                "history_evaluations": np.asarray(self.history_evaluations, dtype=np.int64)}

    @classmethod
    def from_data(cls, d: dict) -> "RandomSearchState":
        return cls(int(d["evaluations"]), d["best_values"], float(d["best_objective"]),
                   [float(v) for v in d["history"]], [int(v) for v in d["history_evaluations"]])


class RandomSearchStageOptimizer(AskTellOptimizer):
    """Random search as an ask/tell optimizer: batches of ``settings.batch`` genomes (the last one
    shortened to spend exactly the budget), uniform in the box, or with a seed genome Gaussian
    around it with sd ``settings.spread`` of each gene's range, clipped to the box."""

    label = "random search"

    def __init__(self, settings: RandomSearchSettings, backend, progress: bool = False, checkpoint_every: int = 1):
        super().__init__(settings, backend, progress=progress, checkpoint_every=checkpoint_every)

    def initial_state(self, rng):
        return RandomSearchState()

    def ask(self, state, rng, remaining):
        n = min(self.settings.batch, remaining)
        if n <= 0:
            return None
        lower, upper = self.lower, self.upper
        if self.seed_values is None:
            return lower + (upper - lower) * rng.random((n, lower.size))
        return np.clip(self.seed_values + self.settings.spread * (upper - lower) * rng.standard_normal((n, lower.size)),
                       lower, upper)

    def tell(self, state, values, objectives, rng):
        key = np.where(np.isnan(objectives), np.inf, objectives)
        best = int(np.argmin(key))
        if state.best_values is None or key[best] < state.best_objective:
            state.best_objective, state.best_values = float(key[best]), values[best].copy()
        state.evaluations += values.shape[0]
        state.history.append(state.best_objective)
        state.history_evaluations.append(state.evaluations)
        return state

    def best(self, state):
        return state.best_values if state.best_values is not None else (self.lower + self.upper) / 2


def run_random_search(evaluate: Evaluate, lower, upper, settings: RandomSearchSettings, rng: np.random.Generator, *,
                      state: RandomSearchState | None = None,
                      on_batch: Callable[[RandomSearchState], None] | None = None,
                      start: ArrayLike | None = None) -> RandomSearchState:
    """Evaluate exactly ``settings.evaluations`` genomes (see :class:`RandomSearchStageOptimizer`)
    of ``evaluate`` within ``[lower, upper]``; continues from ``state`` if given; ``on_batch`` is
    called after every batch."""
    optimizer = RandomSearchStageOptimizer(settings, SerialBackend(), checkpoint_every=1)
    optimizer.bind(FunctionObjective(evaluate, lower, upper, None, start))
    return optimizer.run(rng, state, on_batch)

from . import registry  # noqa: E402

registry.register("random", RandomSearchSettings, RandomSearchStageOptimizer, label="random search")
