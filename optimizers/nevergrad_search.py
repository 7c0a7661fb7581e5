"""Any Nevergrad optimizer (``NGOpt``, ``TwoPointsDE``, ``PSO``, ...) as an ask/tell optimizer.

Optional: needs ``pip install 'nao-cpg[nevergrad]'``; the registry lists ``nevergrad`` only when
the package imports. The search runs on the box ``[lower, upper]`` (a bounded ``ng.p.Array``),
``batch`` candidates per step (Nevergrad's ``num_workers``), its random state seeded from the
run's generator. In a checkpoint the Nevergrad optimizer is stored as data: its seed and every
loss told to it; resuming rebuilds it by replaying those ask/tell pairs.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import nevergrad as ng
import numpy as np
from numpy.typing import NDArray

from . import registry
from .base import AskTellOptimizer
from .checkpoint import checkpoint_state

#: What Nevergrad is told for a non-finite objective (errors of working genomes are O(1)).
DIVERGED_PENALTY: float = 1e10


@dataclass(frozen=True)
class NevergradSettings:
    """``method``: a name of ``ng.optimizers.registry``; ``evaluations``: the budget of one stage."""

    evaluations: int = 10_000
    method: str = "NGOpt"
    batch: int = 20

    def __post_init__(self) -> None:
        if self.evaluations < 0:
            raise ValueError(f"evaluations must be >= 0, got {self.evaluations}")
        if self.batch < 1:
            raise ValueError(f"batch must be >= 1, got {self.batch}")
        if self.method not in ng.optimizers.registry:
            raise ValueError(f"method must be a Nevergrad optimizer (e.g. NGOpt, TwoPointsDE, PSO), got {self.method!r}")

    def to_dict(self) -> dict:
        return asdict(self)


@checkpoint_state
@dataclass
class NevergradState:
    seed: int
    evaluations: int = 0
    best_values: NDArray[np.float64] | None = None
    best_objective: float = math.inf
    history: list[float] = field(default_factory=list)
    #: Every loss told, in order (for rebuilding the Nevergrad optimizer).
    told: list[float] = field(default_factory=list)
    optimizer: object = None  # the live ng optimizer (rebuilt, not stored)

    def to_data(self) -> dict:
        return {"seed": self.seed, "evaluations": self.evaluations, "best_values": self.best_values,
                "best_objective": self.best_objective, "history": np.asarray(self.history, dtype=float),
                "told": np.asarray(self.told, dtype=float)}

    @classmethod
    def from_data(cls, d: dict) -> "NevergradState":
        return cls(int(d["seed"]), int(d["evaluations"]), d["best_values"], float(d["best_objective"]),
                   [float(v) for v in d["history"]], [float(v) for v in d["told"]])


class NevergradOptimizer(AskTellOptimizer):
    """A Nevergrad optimizer on the objective's box, ``batch`` asks per step."""

    label = "Nevergrad"

    def _new(self, seed: int):
        lower, upper = self.lower, np.where(self.upper > self.lower, self.upper, self.lower + 1e-12)
        param = ng.p.Array(init=(lower + upper) / 2 if self.seed_values is None else self.seed_values,
                           lower=lower, upper=upper)
        param.random_state = np.random.RandomState(seed)
        return ng.optimizers.registry[self.settings.method](parametrization=param, budget=self.settings.evaluations,
                                                            num_workers=self.settings.batch)

    def _ready(self, state: NevergradState):
        if state.optimizer is None:  # fresh, or restored from a checkpoint: replay what it was told
            state.optimizer = self._new(state.seed)
            for i in range(0, len(state.told), self.settings.batch):
                losses = state.told[i:i + self.settings.batch]
                candidates = [state.optimizer.ask() for _ in losses]
                for c, loss in zip(candidates, losses):
                    state.optimizer.tell(c, loss)
        return state.optimizer

    def initial_state(self, rng):
        return NevergradState(seed=int(rng.integers(0, 2**32 - 1)))

    def ask(self, state, rng, remaining):
        n = min(self.settings.batch, remaining)
        if n <= 0:
            return None
        opt = self._ready(state)
        self._asked = [opt.ask() for _ in range(n)]
        return np.array([np.clip(c.value, self.lower, self.upper) for c in self._asked], dtype=float)

    def tell(self, state, values, objectives, rng):
        losses = np.where(np.isfinite(objectives), objectives, DIVERGED_PENALTY)
        for c, loss in zip(self._asked, losses):
            state.optimizer.tell(c, float(loss))
        state.told.extend(float(v) for v in losses)
        key = np.where(np.isnan(objectives), np.inf, objectives)
        i = int(np.argmin(key))
        if state.best_values is None or key[i] < state.best_objective:
            state.best_objective, state.best_values = float(key[i]), values[i].copy()
        state.evaluations += values.shape[0]
        state.history.append(state.best_objective)
        return state

    def best(self, state):
        return state.best_values if state.best_values is not None else (self.lower + self.upper) / 2


registry.register("nevergrad", NevergradSettings, NevergradOptimizer, label="Nevergrad")
