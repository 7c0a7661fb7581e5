"""A per-stage portfolio: every stage is searched by several registered optimizers in turn, and
the best genome any of them found is the stage's.

Why (docs/fit.md, "Which optimizer each stage needs"): on the settled orbit neither the GA nor
CMA-ES is best in every stage. CMA-ES reaches 1.5-2.4 % in stage 2 where the GA stops at 5.4-5.9 %,
while on one seed the GA keeps the left hip roll at 4.1 % where CMA-ES falls into a dead basin at
58.6 %. The staging makes a per-stage choice valid: stages 2-5 hang on the hip pitches alone.

Each member runs exactly as it does alone: its own registered settings for its share of the
stage's budget (``share="split"``: the members divide the budget, so the portfolio spends what
one optimizer would; ``"each"``: every member gets the whole budget), the objective's seed genome,
and the run's one generator in turn, so a resumed portfolio is bit-identical to an uninterrupted
one. The checkpointed state holds the member in progress and the results of those finished.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import registry
from .base import AskTellOptimizer, spent
from .checkpoint import checkpoint_state

#: How the members share a stage's budget.
SHARES: tuple[str, ...] = ("split", "each")


@dataclass(frozen=True)
class PortfolioSettings:
    """``members``: registered optimizer names, comma-separated, run one after the other on every
    stage; ``evaluations``: the stage's budget; ``share``: ``"split"`` (the members divide it
    equally, the last taking the remainder) or ``"each"`` (each member spends it whole)."""

    members: str = "ga,cmaes"
    evaluations: int = 20_000
    share: str = "split"

    def __post_init__(self) -> None:
        names = self.member_names
        if len(names) < 2:
            raise ValueError(f"a portfolio needs at least two members, got members={self.members!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"members={self.members!r} names an optimizer twice")
        for name in names:
            if registry.get(name).settings_type is type(self):  # get: a ValueError listing the known names
                raise ValueError("a portfolio cannot be its own member")
        if self.share not in SHARES:
            raise ValueError(f"share must be one of {SHARES}, got {self.share!r}")
        if self.evaluations < len(names):
            raise ValueError(f"evaluations must be >= one per member ({len(names)}), got {self.evaluations}")

    @property
    def member_names(self) -> tuple[str, ...]:
        return tuple(n.strip() for n in self.members.split(",") if n.strip())

    def member_budgets(self) -> tuple[int, ...]:
        """Evaluations per member on one stage."""
        n = len(self.member_names)
        if self.share == "each":
            return (int(self.evaluations),) * n
        part = int(self.evaluations) // n
        return (part,) * (n - 1) + (int(self.evaluations) - part * (n - 1),)

    def member_settings(self) -> tuple[Any, ...]:
        """Each member's registered settings for its budget (as ``--evaluations`` would make them)."""
        return tuple(registry.settings_from(name, evaluations_per_stage=budget)
                     for name, budget in zip(self.member_names, self.member_budgets()))

    @property
    def total_evaluations(self) -> int:
        return int(sum(self.member_budgets()))

    def to_dict(self) -> dict:
        return asdict(self)


@checkpoint_state
@dataclass
class PortfolioState:
    """The member in progress (``index``, its ``member_state``) and those finished (``finished``:
    per member its name, evaluations, best objective and best gene values)."""

    index: int = 0
    member_state: Any = None
    started: bool = False
    finished: list[dict] = field(default_factory=list)
    evaluations: int = 0
    history: list[float] = field(default_factory=list)

    def to_data(self) -> dict:
        return {"index": self.index, "member_state": self.member_state, "started": self.started,
                "finished": self.finished, "evaluations": self.evaluations,
                "history": np.asarray(self.history, dtype=float)}

    @classmethod
    def from_data(cls, d: dict) -> "PortfolioState":
        finished = [{"name": str(f["name"]), "evaluations": int(f["evaluations"]),
                     "best_objective": float(f["best_objective"]), "best_values": np.asarray(f["best_values"], dtype=float)}
                    for f in d["finished"]]
        return cls(int(d["index"]), d["member_state"], bool(d["started"]), finished, int(d["evaluations"]),
                   [float(v) for v in d["history"]])


def _best_objective(state: Any) -> float:
    history = getattr(state, "history", None)
    return float(history[-1]) if history else math.inf


class PortfolioStageOptimizer(AskTellOptimizer):
    """Runs the members of :class:`PortfolioSettings` one after the other on a stage and keeps the
    best; ``report(state)`` says what each member reached (``result.json``'s per-stage ``report``)."""

    label = "portfolio"
    #: Passed on to the members at bind: the GA simulates a repeated chromosome once, as it does alone
    #: (a comparison turns it off so that every evaluation counted is one simulation).
    dedup = True

    def __init__(self, settings: PortfolioSettings, backend, progress: bool = False, checkpoint_every: int = 200):
        super().__init__(settings, backend, progress=progress, checkpoint_every=checkpoint_every)
        names = settings.member_names
        self.label = " + ".join(registry.label(n) for n in names)
        self.members = [registry.create(n, s, backend, progress=False)
                        for n, s in zip(names, settings.member_settings())]
        self.budgets = settings.member_budgets()

    def bind(self, objective) -> None:
        super().bind(objective)
        for member in self.members:
            member.dedup = self.dedup
            member.bind(objective)

    def context(self):
        stack = contextlib.ExitStack()
        for member in self.members:
            stack.enter_context(member.context())
        return stack

    @property
    def budget(self) -> int:
        return self.settings.total_evaluations

    def initial_state(self, rng):
        return PortfolioState()

    def ask(self, state, rng, remaining):
        while state.index < len(self.members):
            member = self.members[state.index]
            if not state.started:
                state.member_state, state.started = member.initial_state(rng), True
            values = member.ask(state.member_state, rng, self.budgets[state.index] - spent(state.member_state))
            if values is not None:
                self._asking = state.index
                return values
            self._finish(state)
        return None

    def _finish(self, state: PortfolioState) -> None:
        member = self.members[state.index]
        best = _best_objective(state.member_state)
        values = member.best(state.member_state) if state.member_state is not None else (self.lower + self.upper) / 2
        state.finished.append({"name": self.settings.member_names[state.index], "evaluations": spent(state.member_state),
                               "best_objective": best, "best_values": np.asarray(values, dtype=float).copy()})
        state.index, state.member_state, state.started = state.index + 1, None, False

    def evaluate(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.members[self._asking].evaluate(values)  # the asking member's own evaluation (the GA's dedup)

    def tell(self, state, values, objectives, rng):
        member = self.members[state.index]
        state.member_state = member.tell(state.member_state, values, objectives, rng)
        state.evaluations += values.shape[0]
        done = [f["best_objective"] for f in state.finished]
        state.history.append(float(min(done + [_best_objective(state.member_state)])))
        return state

    def _winner(self, state: PortfolioState) -> dict | None:
        if not state.finished:
            return None
        key = [f["best_objective"] if np.isfinite(f["best_objective"]) else math.inf for f in state.finished]
        return state.finished[int(np.argmin(key))]

    def best(self, state):
        winner = self._winner(state)
        return winner["best_values"] if winner is not None else (self.lower + self.upper) / 2

    def report(self, state) -> dict | None:
        winner = self._winner(state)
        members = [{"name": f["name"], "evaluations": f["evaluations"],
                    "best_objective": f["best_objective"] if np.isfinite(f["best_objective"]) else None}
                   for f in state.finished]
        return {"members": members,
                "chosen": None if winner is None else winner["name"]}


def budgeted_settings(evaluations_per_stage: int, **overrides) -> PortfolioSettings:
    """A portfolio spending ``evaluations_per_stage`` as its ``share`` says."""
    return PortfolioSettings(**{"evaluations": evaluations_per_stage, **overrides})


registry.register("portfolio", PortfolioSettings, PortfolioStageOptimizer, label="portfolio", budgeted=budgeted_settings)
