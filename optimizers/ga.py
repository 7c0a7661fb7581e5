"""The paper's genetic algorithm (Sheffield GA toolbox style) built on DEAP.

One generation, as the toolbox's ``sga`` loop: linear ranking -> stochastic universal
sampling of ``round(gap * N)`` parents -> single-point crossover -> bit-flip mutation ->
evaluation -> the offspring replace the worst of the population. The operators are
registered on a DEAP ``base.Toolbox`` and work on whole populations as numpy bit arrays,
all driven by the run's one ``np.random.Generator`` (so a run resumed from its checkpoint
is bit-identical to an uninterrupted one). ``creator`` types live at module level so that
individuals pickle across processes and Ray workers.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
from deap import base, creator
from numpy.typing import NDArray

from nao_cpg_env import paper

from .base import AskTellOptimizer
from .checkpoint import checkpoint_state
from .encoding import CODINGS, BinaryCodec
from .operators import (
    MUTATION_MODES,
    bit_flip_mutation,
    bit_flip_probability,
    linear_ranking,
    reinsert_over_worst,
    single_point_crossover,
    stochastic_universal_sampling,
)

if not hasattr(creator, "CPGFitnessMin"):
    creator.create("CPGFitnessMin", base.Fitness, weights=(-1.0,))
if not hasattr(creator, "CPGIndividual"):
    creator.create("CPGIndividual", list, fitness=creator.CPGFitnessMin)

#: Evaluates gene values ``(P, n_genes)`` to objectives ``(P,)`` (lower is better).
Evaluate = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class GASettings:
    """GA settings; the defaults are the paper's (Sec. III)."""

    population: int = paper.GA_POPULATION
    generations: int = paper.GA_GENERATIONS
    bits_per_gene: int = paper.GA_BITS_PER_GENE
    generation_gap: float = paper.GA_GENERATION_GAP
    crossover_rate: float = paper.GA_CROSSOVER_RATE
    mutation_rate: float = paper.GA_MUTATION_RATE
    #: How the mutation rate is read, see :func:`optimizers.operators.bit_flip_probability`:
    #: "per-gene" (0.5 expected bit flips per 10-bit gene), "per-chromosome" (0.5 flips per
    #: chromosome) or "per-bit"; docs/ga.md compares them.
    mutation_mode: str = "per-gene"
    #: Gene code: "binary" (plain, as the paper's "binary digits") or "gray" (the Sheffield toolbox's other code).
    coding: str = "binary"
    selective_pressure: float = 2.0
    #: Stop a stage early after this many generations without improvement (None: never, as the paper).
    stall_generations: int | None = None

    def __post_init__(self) -> None:
        if self.population < 2:
            raise ValueError(f"population must be >= 2, got {self.population}")
        if self.generations < 0:
            raise ValueError(f"generations must be >= 0, got {self.generations}")
        if not 0.0 < self.generation_gap <= 1.0:
            raise ValueError(f"generation gap must be in (0, 1], got {self.generation_gap}")
        # (NaN fails these comparisons too)
        if not 0.0 <= self.crossover_rate <= 1.0:
            raise ValueError(f"crossover rate must be in [0, 1], got {self.crossover_rate}")
        if not (0.0 <= self.mutation_rate < float("inf")):
            raise ValueError(f"mutation rate must be a finite number >= 0, got {self.mutation_rate}")
        if not 1.0 <= self.selective_pressure <= 2.0:
            raise ValueError(f"selective pressure must be in [1, 2] (linear ranking), got {self.selective_pressure}")
        if self.mutation_mode not in MUTATION_MODES:
            raise ValueError(f"mutation mode must be one of {MUTATION_MODES}, got {self.mutation_mode!r}")
        if self.coding not in CODINGS:
            raise ValueError(f"coding must be one of {CODINGS}, got {self.coding!r}")
        if self.stall_generations is not None and self.stall_generations < 1:
            raise ValueError(f"stall generations must be >= 1, got {self.stall_generations}")

    @property
    def offspring(self) -> int:
        """Offspring per generation, Sheffield ``select``'s ``max(floor(N * gap + 0.5), 2)``."""
        return max(int(np.floor(self.population * self.generation_gap + 0.5)), 2)

    @property
    def evaluations(self) -> int:
        """Objective evaluations of a full run: the initial population plus every generation's offspring."""
        return self.population + self.generations * self.offspring

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def with_evaluations(cls, evaluations: int, **kwargs) -> "GASettings":
        """Settings whose full run uses at most ``evaluations`` evaluations (for a budget-matched comparison)."""
        probe = cls(**kwargs)
        generations = max((evaluations - probe.population) // probe.offspring, 0)
        return cls(**{**kwargs, "generations": int(generations)})


@checkpoint_state
@dataclass
class GAState:
    """Everything a generation needs to continue (goes into the checkpoint with the generator state)."""

    generation: int
    population: NDArray[np.uint8]
    objectives: NDArray[np.float64]
    evaluations: int
    best_history: list[float] = field(default_factory=list)

    @property
    def best_index(self) -> int:
        key = np.where(np.isfinite(self.objectives), self.objectives, np.inf)
        return int(np.argmin(key))

    @property
    def best_objective(self) -> float:
        return float(self.objectives[self.best_index])

    @property
    def history(self) -> list[float]:
        """The best objective after every generation (the ask/tell optimizers' common name)."""
        return self.best_history

    def to_data(self) -> dict:
        # bits packed 8 to a byte: the checkpoint written every generation stays small and fast
        return {"generation": self.generation, "population": np.packbits(self.population, axis=1),
                "n_bits": int(self.population.shape[1]), "objectives": self.objectives,
                "evaluations": self.evaluations, "best_history": np.asarray(self.best_history, dtype=float)}

    @classmethod
    def from_data(cls, d: dict) -> "GAState":
        population = np.unpackbits(np.asarray(d["population"], dtype=np.uint8), axis=1, count=int(d["n_bits"]))
        return cls(int(d["generation"]), population, np.asarray(d["objectives"], dtype=float), int(d["evaluations"]),
                   [float(v) for v in d["best_history"]])

    def stalled(self, generations: int | None) -> bool:
        """True when the best has not improved over the last ``generations`` generations."""
        if generations is None or len(self.best_history) <= generations:
            return False
        return not self.best_history[-1] < self.best_history[-1 - generations]


def _random_bits(n: int, rng: np.random.Generator, n_bits: int) -> NDArray[np.uint8]:
    return rng.integers(0, 2, size=(n, n_bits), dtype=np.uint8)


def make_toolbox(settings: GASettings, codec: BinaryCodec, evaluate: Evaluate, dedup: bool = True) -> base.Toolbox:
    """A DEAP toolbox with the paper's operators registered, working on population bit arrays.
    ``toolbox.evaluate`` takes chromosomes; with ``dedup`` identical ones are simulated once."""
    toolbox = base.Toolbox()
    p_bit = bit_flip_probability(settings.mutation_rate, settings.mutation_mode, codec.n_bits, codec.bits)
    toolbox.register("init", _random_bits, n_bits=codec.n_bits)
    toolbox.register("decode", codec.decode)
    evaluate_chromosomes = _DecodeEvaluate(evaluate, codec)
    toolbox.register("evaluate", DedupEvaluate(evaluate_chromosomes) if dedup else evaluate_chromosomes)
    toolbox.register("rank", linear_ranking, pressure=settings.selective_pressure)
    toolbox.register("select", stochastic_universal_sampling)
    toolbox.register("mate", single_point_crossover, rate=settings.crossover_rate)
    toolbox.register("mutate", bit_flip_mutation, p_bit=p_bit)
    toolbox.register("reinsert", reinsert_over_worst)
    return toolbox


def ask_generation(toolbox: base.Toolbox, settings: GASettings, state: GAState | None, rng: np.random.Generator,
                   initial_population: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
    """The chromosomes to evaluate next: generation 0 (uniformly random, or ``initial_population``)
    when ``state`` is None, else the offspring of ranking, SUS, crossover and mutation."""
    if state is None:
        if initial_population is None:
            return toolbox.init(settings.population, rng)
        population = np.asarray(initial_population, dtype=np.uint8)
        if population.shape[0] != settings.population:
            raise ValueError(f"initial population has {population.shape[0]} rows, settings say {settings.population}")
        return population
    fitness = toolbox.rank(state.objectives)
    chosen = toolbox.select(fitness, settings.offspring, rng)
    return toolbox.mutate(toolbox.mate(state.population[chosen], rng=rng), rng=rng)


def tell_generation(toolbox: base.Toolbox, state: GAState | None, chromosomes: NDArray[np.uint8],
                    objectives: NDArray[np.float64]) -> GAState:
    """The next state: generation 0 from its evaluated chromosomes, or the offspring reinserted over the worst."""
    if state is None:
        new = GAState(0, chromosomes, objectives, chromosomes.shape[0])
    else:
        population, objectives = toolbox.reinsert(state.population, state.objectives, chromosomes, objectives)
        new = GAState(state.generation + 1, population, objectives, state.evaluations + chromosomes.shape[0],
                      list(state.best_history))
    new.best_history.append(new.best_objective)
    return new


def finished(settings: GASettings, state: GAState | None) -> bool:
    """True when ``state`` is the last generation (or has stalled)."""
    return state is not None and (state.generation >= settings.generations or state.stalled(settings.stall_generations))


def initial_state(toolbox: base.Toolbox, settings: GASettings, rng: np.random.Generator,
                  initial_population: NDArray[np.uint8] | None = None) -> GAState:
    """Generation 0: a uniformly random population (or ``initial_population``), evaluated."""
    population = ask_generation(toolbox, settings, None, rng, initial_population)
    return tell_generation(toolbox, None, population, toolbox.evaluate(population))


def next_generation(toolbox: base.Toolbox, settings: GASettings, state: GAState, rng: np.random.Generator) -> GAState:
    """One Sheffield-style generation (ranking, SUS, crossover, mutation, reinsertion over the worst)."""
    offspring = ask_generation(toolbox, settings, state, rng)
    return tell_generation(toolbox, state, offspring, toolbox.evaluate(offspring))


def run_ga(
    evaluate: Evaluate,
    codec: BinaryCodec,
    settings: GASettings,
    rng: np.random.Generator,
    *,
    state: GAState | None = None,
    on_generation: Callable[[GAState], None] | None = None,
    dedup: bool = True,
    initial_population: NDArray[np.uint8] | None = None,
) -> GAState:
    """Minimise ``evaluate`` over ``codec``'s genes; continues from ``state`` if given.

    ``on_generation`` is called after every generation (and after generation 0), e.g. to
    checkpoint or to report progress; it may raise to stop the run.
    """
    toolbox = make_toolbox(settings, codec, evaluate, dedup)
    if state is None:
        state = initial_state(toolbox, settings, rng, initial_population)
        if on_generation is not None:
            on_generation(state)
    while not finished(settings, state):
        state = next_generation(toolbox, settings, state, rng)
        if on_generation is not None:
            on_generation(state)
    return state


def best_individual(state: GAState) -> "creator.CPGIndividual":
    """The best chromosome of ``state`` as a DEAP individual with its fitness set."""
    ind = creator.CPGIndividual(int(b) for b in state.population[state.best_index])
    ind.fitness.values = (state.best_objective,)
    return ind


class _DecodeEvaluate:
    """Chromosomes -> decoded values -> objectives (a picklable function object)."""

    def __init__(self, evaluate: Evaluate, codec: BinaryCodec):
        self.evaluate, self.codec = evaluate, codec

    def __call__(self, chromosomes: NDArray[np.uint8]) -> NDArray[np.float64]:
        return np.asarray(self.evaluate(self.codec.decode(chromosomes)), dtype=float).reshape(-1)


class DedupEvaluate:
    """Wraps an evaluation of chromosomes so that identical chromosomes (copies of parents
    that crossover and mutation left unchanged) are simulated once; results are unchanged because the objective is
    deterministic. ``simulations`` counts the rows actually evaluated."""

    def __init__(self, evaluate_chromosomes: Callable[[NDArray[np.uint8]], NDArray[np.float64]], max_size: int = 1_000_000):
        self.evaluate_chromosomes, self.max_size = evaluate_chromosomes, max_size
        self.cache: dict[bytes, float] = {}
        self.simulations = 0

    def __call__(self, chromosomes: NDArray[np.uint8]) -> NDArray[np.float64]:
        packed = np.packbits(chromosomes, axis=1)
        keys = [row.tobytes() for row in packed]
        todo: dict[bytes, int] = {}
        for i, k in enumerate(keys):
            if k not in self.cache and k not in todo:
                todo[k] = i
        if todo:
            rows = np.fromiter(todo.values(), dtype=np.intp, count=len(todo))
            values = np.asarray(self.evaluate_chromosomes(chromosomes[rows]), dtype=float).reshape(-1)
            self.simulations += rows.size
            if len(self.cache) + rows.size > self.max_size:
                self.cache.clear()
            self.cache.update(zip(todo.keys(), values.tolist()))
        return np.array([self.cache[k] for k in keys], dtype=float)


class GAStageOptimizer(AskTellOptimizer):
    """The GA as an ask/tell optimizer: binary genes on the objective's bounds, one generation per
    batch; with a seed genome, generation 0 is it plus copies with about 2 bits in 100 flipped.
    With ``dedup`` identical chromosomes of a batch or of earlier batches are simulated once."""

    label = "GA"
    progress_unit = "gen"

    def __init__(self, settings: GASettings, backend, progress: bool = True, dedup: bool = True,
                 checkpoint_every: int = 1):
        super().__init__(settings, backend, progress=progress, checkpoint_every=checkpoint_every)
        self.dedup = dedup

    def bind(self, objective) -> None:
        super().bind(objective)
        self.codec = BinaryCodec(self.lower, self.upper, self.settings.bits_per_gene, self.gene_names,
                                 coding=self.settings.coding)
        self.toolbox = make_toolbox(self.settings, self.codec, super().evaluate, self.dedup)
        self._asked: NDArray[np.uint8] | None = None

    def initial_state(self, rng):
        return None  # generation 0 is the first batch

    def ask(self, state, rng, remaining):
        if finished(self.settings, state):
            return None
        initial = None
        if state is None and self.seed_values is not None:
            initial = np.tile(self.codec.encode(self.seed_values), (self.settings.population, 1))
            initial[1:] = bit_flip_mutation(initial[1:], 0.02, rng)
        self._asked = ask_generation(self.toolbox, self.settings, state, rng, initial)
        return self.codec.decode(self._asked)

    def evaluate(self, values):
        return self.toolbox.evaluate(self._asked)  # the chromosomes behind ``values`` (deduplicated)

    def tell(self, state, values, objectives, rng):
        return tell_generation(self.toolbox, state, self._asked, objectives)

    def best(self, state):
        return self.codec.decode(state.population[state.best_index])

    @property
    def budget(self) -> int:
        return self.settings.evaluations

    def progress_total(self) -> int:
        return self.settings.generations

    def progress_position(self, state) -> int:
        return 0 if state is None else state.generation


def budgeted_settings(evaluations_per_stage: int, **overrides) -> GASettings:
    """The paper's settings with as many generations as ``evaluations_per_stage`` allows
    (:meth:`GASettings.with_evaluations`); the generations follow from the budget."""
    if "generations" in overrides:
        raise ValueError("the GA's generations follow from the evaluation budget; set the budget instead")
    settings = GASettings.with_evaluations(evaluations_per_stage, **overrides)
    if settings.population > evaluations_per_stage:
        raise ValueError(f"a budget of {evaluations_per_stage} evaluations per stage is below the GA's population of "
                         f"{settings.population}: raise the budget or lower the GA population")
    return settings


from . import registry  # noqa: E402  (registered once the class exists)

registry.register("ga", GASettings, GAStageOptimizer, label="GA", budgeted=budgeted_settings)
