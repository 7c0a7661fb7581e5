"""The one ask/tell base of every optimizer (a new optimizer is one small subclass).

:class:`AskTellOptimizer` is a :class:`optimizers.staging.StageOptimizer`: called with a stage's
objective, the run's generator, a checkpointed state (or None) and ``on_step``, it

- reads the objective's bounds, gene names and seed genome (``seed_values``: a known genome
  to start around, or None), checked once here;
- evaluates every batch the subclass asks for through the backend (the one backend adapter:
  ``backend.map_rows(objective, values)``, its shape checked);
- spends the budget (``budget - state.evaluations`` is passed to :meth:`ask`);
- draws a progress bar, and calls ``on_step(state)`` (the checkpoint, which may raise to stop)
  once at least ``checkpoint_every`` evaluations have passed since the last one.

A subclass implements :meth:`initial_state`, :meth:`ask` (the next batch of gene values, or
None when done), :meth:`tell` (the state after that batch's objectives) and :meth:`best`. Its
state must have ``evaluations`` and ``history`` (best objective after every batch; the state
before the first batch may be None) and be
registered with :func:`optimizers.checkpoint.checkpoint_state`. See ``docs/optimizers.md``.
"""

from __future__ import annotations

import contextlib
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray


def spent(state: Any) -> int:
    """Evaluations of ``state`` (0 before the first batch)."""
    return 0 if state is None else int(state.evaluations)


class AskTellOptimizer:
    """Base of the stage optimizers; see the module docstring."""

    #: Display name (result.json's ``optimizer``, figure titles, progress bars).
    label: str = "optimizer"
    #: Progress bar unit: "eval" (evaluations) or "gen" (see :meth:`progress_position`).
    progress_unit: str = "eval"
    #: Whether identical candidates are simulated once (the GA's duplicate cache); a comparison
    #: turns it off so that every evaluation an optimizer counts is one simulation.
    dedup: bool = False

    def __init__(self, settings: Any, backend: Any, progress: bool = False, checkpoint_every: int = 1):
        if checkpoint_every < 1:
            raise ValueError(f"checkpoint_every must be >= 1 evaluation, got {checkpoint_every}")
        self.settings, self.backend, self.progress = settings, backend, progress
        self.checkpoint_every = int(checkpoint_every)
        self.objective: Any = None
        self.lower = self.upper = np.zeros(0)
        self.gene_names: tuple[str, ...] = ()
        self.seed_values: NDArray[np.float64] | None = None
        #: :meth:`report` of the last stage run (the staged run records it in the stage's result).
        self.last_report: dict | None = None

    # ------------------------------------------------------------------ what a subclass implements
    def initial_state(self, rng: np.random.Generator) -> Any:
        """The state before the first batch (``self.lower``, ``self.upper``, ``self.seed_values`` are set)."""
        raise NotImplementedError

    def ask(self, state: Any, rng: np.random.Generator, remaining: int) -> NDArray[np.float64] | None:
        """The next batch of gene values ``(P, n)`` within the bounds, or None when the search is over
        (``remaining``: evaluations left of :attr:`budget`)."""
        raise NotImplementedError

    def tell(self, state: Any, values: NDArray[np.float64], objectives: NDArray[np.float64],
             rng: np.random.Generator) -> Any:
        """The state after the batch ``values`` scored ``objectives`` (lower is better; NaN/inf: diverged)."""
        raise NotImplementedError

    def best(self, state: Any) -> NDArray[np.float64]:
        """The best gene values found."""
        raise NotImplementedError

    # ------------------------------------------------------------------ hooks with defaults
    @property
    def budget(self) -> int:
        """Evaluations of one stage (default: ``settings.evaluations``)."""
        return int(self.settings.evaluations)

    def context(self):
        """A context manager the whole stage runs in (e.g. thread limits)."""
        return contextlib.nullcontext()

    def progress_total(self) -> int:
        return self.budget

    def progress_position(self, state: Any) -> int:
        return spent(state)

    def progress_postfix(self, state: Any) -> dict[str, str]:
        history = getattr(state, "history", None) or getattr(state, "best_history", None)
        return {"best": f"{history[-1]:.4f}"} if history else {}

    def report(self, state: Any) -> dict | None:
        """What the stage's result should record beyond its best genome (None: nothing)."""
        return None

    def evaluate(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """Objectives of ``values`` through the backend (the one backend adapter)."""
        objectives = np.asarray(self.backend.map_rows(self.objective, values), dtype=float).reshape(-1)
        if objectives.shape != (values.shape[0],):
            raise ValueError(f"objective returned {objectives.size} values for {values.shape[0]} genomes")
        return objectives

    # ------------------------------------------------------------------ the loop
    def bind(self, objective: Any) -> None:
        """Take the objective's bounds, gene names and seed genome (checked)."""
        lower = np.asarray(objective.lower, dtype=float).reshape(-1)
        upper = np.asarray(objective.upper, dtype=float).reshape(-1)
        names = tuple(getattr(objective, "gene_names", None) or (f"gene {i}" for i in range(lower.size)))
        if lower.shape != upper.shape or lower.size == 0:
            raise ValueError(f"lower has {lower.size} genes but upper has {upper.size}")
        bad = np.flatnonzero(~(np.isfinite(lower) & np.isfinite(upper) & (upper >= lower)))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{names[i]}: bounds [{lower[i]}, {upper[i]}] are not finite with upper >= lower")
        seed = getattr(objective, "seed_values", None)
        if seed is not None:
            seed = np.asarray(seed, dtype=float).reshape(-1)
            if seed.shape != lower.shape or not np.all(np.isfinite(seed)):
                raise ValueError(f"start must be {lower.size} finite gene values, got shape {seed.shape}")
        self.objective, self.lower, self.upper, self.gene_names, self.seed_values = objective, lower, upper, names, seed

    def run(self, rng: np.random.Generator, state: Any = None,
            on_step: Callable[[Any], None] | None = None) -> Any:
        """Ask, evaluate, tell until :meth:`ask` says done; returns the final state (the objective
        must be bound with :meth:`bind`)."""
        bar = None
        if self.progress:
            from tqdm.auto import tqdm

            stage = getattr(self.objective, "stage", None)
            where = "joint" if stage is None else (f"stage {stage}" if isinstance(stage, int) else str(stage))
            bar = tqdm(total=self.progress_total(), desc=f"{self.label} {where}", unit=self.progress_unit, leave=True,
                       initial=0 if state is None else self.progress_position(state))
        try:
            with self.context():
                if state is None:
                    state = self.initial_state(rng)
                last = spent(state)
                while True:
                    values = self.ask(state, rng, self.budget - spent(state))
                    if values is None:
                        break
                    state = self.tell(state, values, self.evaluate(values), rng)
                    if bar is not None:
                        bar.update(self.progress_position(state) - bar.n)
                        bar.set_postfix(self.progress_postfix(state), refresh=False)
                    if on_step is not None and spent(state) - last >= self.checkpoint_every:
                        last = spent(state)
                        on_step(state)
        finally:
            if bar is not None:
                bar.close()
        return state

    def __call__(self, objective: Any, rng: np.random.Generator, state: Any,
                 on_step: Callable[[Any], None]) -> tuple[NDArray[np.float64], int, list[float]]:
        """The :class:`~optimizers.staging.StageOptimizer` call: (best values, evaluations, history)."""
        self.bind(objective)
        final = self.run(rng, state, on_step)
        self.last_report = self.report(final)
        return np.asarray(self.best(final), dtype=float), int(final.evaluations), [float(h) for h in final.history]


class FunctionObjective:
    """A plain function ``(P, n) -> (P,)`` on a box, as an objective an optimizer can be bound to."""

    stage = None

    def __init__(self, evaluate: Callable[[NDArray], NDArray], lower, upper, names=None, seed_values=None):
        self.evaluate = evaluate
        self.lower, self.upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self.gene_names = tuple(names) if names is not None else None
        self.seed_values = seed_values

    def __call__(self, values):
        return self.evaluate(values)

