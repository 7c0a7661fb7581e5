"""CMA-ES (pycma's ask/tell) on CPG genomes, with optional IPOP / BIPOP restarts.

The search runs in the normalised genome space ``u in [0, 1]^n``, gene ``i`` being
``lower_i + (upper_i - lower_i) * u_i``; pycma's ``bounds=[0, 1]`` with its default
``BoundTransform`` keeps every candidate it hands out inside the box, so every evaluated
genome lies within the genome bounds. ``sigma0`` is in these normalised units (0.25, a
quarter of every gene's range, is pycma's rule of thumb for the initial step size).

All randomness comes from the run's one ``np.random.Generator``: it draws each (re)start's
mean and the seed of the generator that pycma samples with (passed as pycma's ``randn``
option), so a :class:`CMAESState` restored from a checkpoint (which rebuilds the
``CMAEvolutionStrategy`` from its start and the fitness values told to it) resumes a run bit for bit. Non-finite objectives (a diverged CPG) are told to pycma as
:data:`DIVERGED_PENALTY`.

Restarts: ``ipop`` restarts with the population multiplied by ``popsize_factor`` (Auger &
Hansen 2005); ``bipop`` alternates those large-population runs with small-population runs
of random smaller step size, whichever regime has used fewer evaluations going next, the
first restart being a large one (after Hansen 2009, "Benchmarking a BI-population CMA-ES on the
BBOB-2009 function testbed"; no separate budget cap for the small runs). pycma's own
termination criteria end each run; the budget ends the whole search.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .backends import SerialBackend
from .base import AskTellOptimizer, FunctionObjective
from .checkpoint import checkpoint_state

#: Restart strategies after pycma stops on its own termination criteria.
RESTART_STRATEGIES: tuple[str, ...] = ("none", "ipop", "bipop")
#: Initial means: uniformly random in the box (each restart anew), its centre, or ``"base"``: the genes the
#: objective's current genome has (``objective.base_genome[objective.genes]``, e.g. the kept genome of a
#: stage being refined), every restart there too.
X0_MODES: tuple[str, ...] = ("random", "center", "base")
#: What pycma is told for a non-finite objective (errors of working genomes are O(1)).
DIVERGED_PENALTY: float = 1e10

#: Evaluates gene values ``(P, n_genes)`` to objectives ``(P,)`` (lower is better).
Evaluate = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def default_population(n_genes: int) -> int:
    """pycma's default population size ``4 + floor(3 ln n)``."""
    if n_genes < 1:
        raise ValueError(f"need at least one gene, got {n_genes}")
    return 4 + int(3 * math.log(n_genes))


@dataclass(frozen=True)
class CMAESSettings:
    """CMA-ES settings. ``evaluations`` is the budget of one optimization (one stage)."""

    evaluations: int = 10_000
    #: Population size lambda; None: pycma's default ``4 + floor(3 ln n)``.
    population: int | None = None
    #: Initial step size in the normalised [0, 1] genome space.
    sigma0: float = 0.25
    restarts: str = "none"
    #: Most restarts after the first run (pycma's ``restarts`` option in ``cma.fmin``).
    max_restarts: int = 9
    #: IPOP / BIPOP population growth per large restart (pycma's ``incpopsize``).
    popsize_factor: float = 2.0
    x0: str = "random"

    def __post_init__(self) -> None:
        if self.evaluations < 0:
            raise ValueError(f"evaluations must be >= 0, got {self.evaluations}")
        if self.population is not None and self.population < 2:
            raise ValueError(f"population must be >= 2 (or None for pycma's default), got {self.population}")
        if not (math.isfinite(self.sigma0) and 0.0 < self.sigma0 <= 1.0):
            raise ValueError(f"sigma0 must be in (0, 1] (normalised genome units), got {self.sigma0}")
        if self.restarts not in RESTART_STRATEGIES:
            raise ValueError(f"restarts must be one of {RESTART_STRATEGIES}, got {self.restarts!r}")
        if self.max_restarts < 0:
            raise ValueError(f"max_restarts must be >= 0, got {self.max_restarts}")
        if not self.popsize_factor >= 1.0:
            raise ValueError(f"popsize_factor must be >= 1, got {self.popsize_factor}")
        if self.x0 not in X0_MODES:
            raise ValueError(f"x0 must be one of {X0_MODES}, got {self.x0!r}")

    def to_dict(self) -> dict:
        return asdict(self)


class GeneratorRandn:
    """``randn(*shape)`` from its own seeded ``np.random.Generator`` (pycma's ``randn``
    option); it pickles with its state, so a pickled strategy continues identically."""

    def __init__(self, seed: int):
        self.generator = np.random.Generator(np.random.PCG64(seed))

    def __call__(self, *shape: int) -> NDArray[np.float64]:
        return self.generator.standard_normal(shape)


@checkpoint_state
@dataclass
class CMAESState:
    """One stage's CMA-ES run so far (checkpointed with the run's generator state).

    In a checkpoint the pycma strategy is stored as data: what it was built from (``runs[-1]``'s
    ``x0``, ``seed``, ``population``, ``sigma0``) and every fitness vector told to it (``told``);
    :meth:`from_data` rebuilds it by replaying those ask/tell pairs, which its seeded sampler makes
    exact."""

    es: Any  # cma.CMAEvolutionStrategy of the current (re)start; None once finished
    evaluations: int = 0
    best_unit: NDArray[np.float64] | None = None
    best_objective: float = math.inf
    history: list[float] = field(default_factory=list)
    history_evaluations: list[int] = field(default_factory=list)
    #: One entry per (re)start: regime ("first" / "large" / "small"), population, sigma0, evaluations,
    #: and the start it was built from (normalised ``x0``, sampler ``seed``).
    runs: list[dict[str, Any]] = field(default_factory=list)
    done: bool = False
    #: The fitness vectors told to the current strategy, one per generation (for the checkpoint).
    told: list[NDArray[np.float64]] = field(default_factory=list)

    def to_data(self) -> dict[str, Any]:
        return {"evaluations": self.evaluations, "best_unit": self.best_unit, "best_objective": self.best_objective,
                "history": np.asarray(self.history, dtype=float),
                "history_evaluations": np.asarray(self.history_evaluations, dtype=np.int64),
                "runs": self.runs, "done": self.done, "has_strategy": self.es is not None,
                "told": np.concatenate(self.told) if self.told else np.zeros(0),
                "told_sizes": np.array([t.size for t in self.told], dtype=np.int64)}

    @classmethod
    def from_data(cls, d: dict[str, Any]) -> "CMAESState":
        told = np.split(np.asarray(d["told"], dtype=float), np.cumsum(d["told_sizes"])[:-1]) if len(d["told_sizes"]) else []
        state = cls(None, int(d["evaluations"]), d["best_unit"], float(d["best_objective"]),
                    [float(v) for v in d["history"]], [int(v) for v in d["history_evaluations"]],
                    list(d["runs"]), bool(d["done"]), [np.asarray(t, dtype=float) for t in told])
        if d["has_strategy"]:
            run = state.runs[-1]
            with _single_threaded_blas():
                es = _strategy(np.asarray(run["x0"], dtype=float), run["sigma0"], run["population"], run["seed"])
                for values in state.told:
                    unit = np.asarray(es.ask(), dtype=float)
                    if unit.shape[0] != values.size:
                        raise ValueError("CMA-ES checkpoint: a told generation does not match the strategy's population")
                    es.tell(list(unit), values.tolist())
                    es.stop()
            state.es = es
        return state


def to_genes(unit: ArrayLike, lower: NDArray, upper: NDArray) -> NDArray[np.float64]:
    """Normalised ``[0, 1]`` coordinates to gene values (clipped to the box)."""
    return lower + (upper - lower) * np.clip(np.asarray(unit, dtype=float), 0.0, 1.0)


def to_unit(values: ArrayLike, lower: NDArray, upper: NDArray) -> NDArray[np.float64]:
    """Gene values to normalised ``[0, 1]`` coordinates (0 for a gene with ``lower == upper``)."""
    span = np.where(upper > lower, upper - lower, 1.0)
    return np.clip((np.asarray(values, dtype=float) - lower) / span, 0.0, 1.0)


def _strategy(x0: NDArray[np.float64], sigma0: float, popsize: int, seed: int):
    import cma

    opts = {"bounds": [0.0, 1.0], "popsize": int(popsize), "randn": GeneratorRandn(int(seed)), "seed": np.nan,
            "verbose": -9, "verb_disp": 0, "verb_log": 0, "maxfevals": np.inf, "maxiter": np.inf}
    return cma.CMAEvolutionStrategy(np.asarray(x0, dtype=float), float(sigma0), opts)


def _new_run(state: CMAESState, regime: str, n: int, settings: CMAESSettings, rng: np.random.Generator, popsize: int,
             sigma0: float, start: NDArray[np.float64] | None = None):
    """A new (re)start: its mean (``start``, or drawn as ``settings.x0`` says) and sampler seed from
    ``rng``, recorded in ``state.runs``; returns its strategy."""
    if start is not None:  # a given start (normalised), e.g. a known genome to refine
        x0 = np.asarray(start, dtype=float)
    else:
        x0 = rng.random(n) if settings.x0 == "random" else np.full(n, 0.5)
    seed = int(rng.integers(0, 2**63 - 1))
    state.runs.append({"regime": regime, "population": int(popsize), "sigma0": float(sigma0), "evaluations": 0,
                       "x0": [float(v) for v in x0], "seed": seed})
    state.told = []
    return _strategy(x0, sigma0, popsize, seed)


def _next_restart(state: CMAESState, settings: CMAESSettings, n: int, rng: np.random.Generator, start=None):
    """The strategy of the next restart (or None when restarts are off or used up)."""
    if settings.restarts == "none" or len(state.runs) > settings.max_restarts:
        return None
    lam0 = settings.population or default_population(n)
    large = [r for r in state.runs if r["regime"] in ("first", "large")]
    lam_large = int(round(lam0 * settings.popsize_factor ** (len(large) - 1)))
    if settings.restarts == "ipop":
        regime, popsize, sigma0 = "large", int(round(lam_large * settings.popsize_factor)), settings.sigma0
    else:
        used_large = sum(r["evaluations"] for r in large)
        used_small = sum(r["evaluations"] for r in state.runs if r["regime"] == "small")
        if len(large) > 1 and used_small < used_large:
            u1, u2 = rng.random(), rng.random()
            regime = "small"
            popsize = max(2, int(math.floor(lam0 * (0.5 * lam_large / lam0) ** (u1**2))))
            sigma0 = settings.sigma0 * 10.0 ** (-2.0 * u2)
        else:
            regime, popsize, sigma0 = "large", int(round(lam_large * settings.popsize_factor)), settings.sigma0
    return _new_run(state, regime, n, settings, rng, popsize, sigma0, start)


def _single_threaded_blas():
    """pycma's eigendecompositions are small (n <= 99): a multi-threaded BLAS only contends for the
    cores; one thread also keeps a checkpoint's replay on the arithmetic of the run it replays."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


class CMAESStageOptimizer(AskTellOptimizer):
    """CMA-ES as an ask/tell optimizer: the objective's genes normalised onto their bounds, one
    ``ask()`` per batch, restarts as ``settings.restarts`` says; a generation that would overrun
    the budget is not started. The checkpoint (``on_step``) runs once at least ``checkpoint_every``
    evaluations have passed since the last one (generations are small; resuming from any
    generation is exact). A seed genome is the first mean of every (re)start."""

    label = "CMA-ES"

    def __init__(self, settings: CMAESSettings, backend, progress: bool = True, checkpoint_every: int = 200):
        super().__init__(settings, backend, progress=progress, checkpoint_every=checkpoint_every)

    def bind(self, objective) -> None:
        super().bind(objective)
        start = self.seed_values
        if start is None and self.settings.x0 == "base":
            base, genes = getattr(objective, "base_genome", None), getattr(objective, "genes", None)
            if base is None or genes is None:
                raise ValueError("x0='base' needs an objective with a base genome and free genes (a fit stage's)")
            start = np.clip(np.asarray(base, dtype=float)[np.asarray(genes)], self.lower, self.upper)
        self.start_unit = None if start is None else to_unit(start, self.lower, self.upper)

    def context(self):
        return _single_threaded_blas()

    def initial_state(self, rng):
        n = self.lower.size
        popsize = self.settings.population or default_population(n)
        if self.settings.evaluations < popsize:
            raise ValueError(f"a budget of {self.settings.evaluations} evaluations is below one CMA-ES generation of "
                             f"{popsize} ({n} genes): raise the budget or lower the population")
        state = CMAESState(es=None)
        state.es = _new_run(state, "first", n, self.settings, rng, popsize, self.settings.sigma0, self.start_unit)
        return state

    def ask(self, state, rng, remaining):
        if state.done or state.es is None or remaining < state.es.popsize:
            state.done, state.es = True, None
            return None
        self._unit = np.asarray(state.es.ask(), dtype=float)
        return to_genes(self._unit, self.lower, self.upper)

    def tell(self, state, values, objectives, rng):
        unit = self._unit
        told = np.where(np.isfinite(objectives), objectives, DIVERGED_PENALTY)
        state.es.tell(list(unit), told.tolist())
        state.told.append(np.asarray(told, dtype=float))
        state.evaluations += unit.shape[0]
        state.runs[-1]["evaluations"] += unit.shape[0]
        key = np.where(np.isnan(objectives), np.inf, objectives)
        best = int(np.argmin(key))
        if state.best_unit is None or key[best] < state.best_objective:
            state.best_objective, state.best_unit = float(key[best]), np.clip(unit[best], 0.0, 1.0).copy()
        state.history.append(state.best_objective)
        state.history_evaluations.append(state.evaluations)
        if state.es.stop():
            state.es = _next_restart(state, self.settings, self.lower.size, rng, self.start_unit)
        return state

    def best(self, state):
        best = state.best_unit if state.best_unit is not None else to_unit((self.lower + self.upper) / 2, self.lower, self.upper)
        return to_genes(best, self.lower, self.upper)

    def progress_postfix(self, state):
        return {**super().progress_postfix(state), "restarts": str(len(state.runs) - 1)}


def run_cmaes(evaluate: Evaluate, lower: ArrayLike, upper: ArrayLike, settings: CMAESSettings,
              rng: np.random.Generator, *, state: CMAESState | None = None,
              on_generation: Callable[[CMAESState], None] | None = None,
              names: tuple[str, ...] | None = None, start: ArrayLike | None = None) -> CMAESState:
    """Minimise ``evaluate`` (gene values ``(P, n)`` -> ``(P,)``) within ``[lower, upper]`` for at
    most ``settings.evaluations`` evaluations; continues from ``state`` if given.

    Each generation is one ``ask()`` evaluated as one batch; a generation that would overrun the
    budget is not started. ``on_generation`` is called after every generation (it may raise to stop).
    ``start``: gene values of the first mean (default: ``settings.x0``); restarts begin there too.
    """
    optimizer = CMAESStageOptimizer(settings, SerialBackend(), progress=False, checkpoint_every=1)
    optimizer.bind(FunctionObjective(evaluate, lower, upper, names, start))
    return optimizer.run(rng, state, on_generation)

def budgeted_settings(evaluations_per_stage: int, **overrides) -> CMAESSettings:
    """pycma's defaults with IPOP restarts (so the whole budget is spent) and ``evaluations_per_stage``."""
    return CMAESSettings(**{"evaluations": evaluations_per_stage, "restarts": "ipop", **overrides})


from . import registry  # noqa: E402

registry.register("cmaes", CMAESSettings, CMAESStageOptimizer, label="CMA-ES", budgeted=budgeted_settings)
