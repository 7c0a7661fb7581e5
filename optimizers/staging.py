"""The paper's five-stage protocol, independent of the optimizer (GA here, CMA-ES later).

Stage k optimizes ``net.stage_genes(k)`` (minus any frozen genes) with everything found
earlier fixed, simulating only stage k's oscillators. ``plan="joint"`` is the unstaged
alternative: every free gene at once against all eight joints. The runner checkpoints
after every optimizer step (with the run's one random generator) and resumes from it.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.metrics import overall

from .checkpoint import StopOnSignal, as_data, load_checkpoint, save_checkpoint
from .fitness import CPGObjective, FitWindow

N_STAGES = 5


@dataclass(frozen=True)
class StagePlan:
    """One optimization stage: ``stage`` (1..5, or None for the joint run), free ``genes``, scored ``joints``."""

    stage: int | None
    genes: NDArray[np.intp]
    joints: NDArray[np.intp]


def stage_plans(net, frozen: ArrayLike = (), plan: str = "staged") -> list[StagePlan]:
    """The stages of ``plan`` ("staged": the paper's five; "joint": one stage over all genes)."""
    frozen_set = {int(i) for i in np.asarray(frozen, dtype=np.intp).reshape(-1)}
    if plan == "staged":
        plans = []
        for k in range(1, N_STAGES + 1):
            genes = np.array([g for g in np.asarray(net.stage_genes(k), dtype=np.intp) if int(g) not in frozen_set], dtype=np.intp)
            plans.append(StagePlan(k, genes, np.asarray(net.stage_joints(k), dtype=np.intp)))
        return plans
    if plan == "joint":
        genes = np.array([g for g in range(net.n_genes) if g not in frozen_set], dtype=np.intp)
        return [StagePlan(None, genes, np.arange(len(net.joint_names), dtype=np.intp))]
    raise ValueError(f"plan must be 'staged' or 'joint', got {plan!r}")


@dataclass
class StageResult:
    """What one stage found (its ``relative_error`` is the mean over its joints)."""

    stage: int | None
    genes: list[str]
    relative_error: float
    relative_error_per_joint: dict[str, float]
    evaluations: int
    seconds: float
    shift: float
    history: list[float] = field(default_factory=list)
    #: The objective the stage minimised, its value (``relative_error`` + ``period_term``: the cycle
    #: objective's period, period-drift and amplitude terms together) and the
    #: left hip pitch's period over the window (None where the stage does not simulate it).
    objective: str = "window"
    period_term: float = 0.0
    period: float | None = None
    #: ``period_fit="retime"``: the factor the stage's best genome's time constants were scaled by
    #: (``nao_cpg_env.fit.retime``; None where the stage was not retimed).
    retime_factor: float | None = None
    #: What the stage optimizer reported beyond its best genome (a portfolio: each member's best
    #: objective and which was chosen); None for most optimizers.
    report: dict | None = None
    #: ``neuron_peak``: how stage 1's neurons were output-scaled (:func:`nao_cpg_env.fit.rescale_neurons`'s
    #: record: factor, peak before and after); None where they were not.
    neuron_scale: dict | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class StageOptimizer(Protocol):
    """Minimises one stage's objective (:class:`optimizers.base.AskTellOptimizer` is the usual one). ``state`` is a previous checkpointed state (or None);
    ``on_step(state)`` must be called after every step (it checkpoints, and may raise to stop).
    Returns (best gene values, evaluations used, best objective per step)."""

    def __call__(self, objective: CPGObjective, rng: np.random.Generator, state: Any,
                 on_step: Callable[[Any], None]) -> tuple[NDArray[np.float64], int, list[float]]: ...



@dataclass
class StagedRun:
    """Runs ``plans`` in order on ``net`` from ``base_genome``; see :meth:`run`."""

    net: Any
    window: FitWindow
    base_genome: NDArray[np.float64]
    plans: list[StagePlan]
    optimizer: StageOptimizer
    seed: int
    checkpoint_path: Path | None = None
    phase_search: bool = False
    #: Shift of the reference (s); searched in the first stage when ``phase_search``.
    shift: float = 0.0
    config: dict[str, Any] = field(default_factory=dict)
    on_stage_start: Callable[[StagePlan, CPGObjective], None] | None = None
    #: "window" (the paper's) or "cycle" (the settled orbit; ``window`` is then the orbit window).
    fit_objective: str = "window"
    #: CPG integration substeps ("auto": per genome, see ``CPGNetwork.simulate``).
    substeps: Any = "auto"
    #: The cycle objective's period: "term" (scored as it runs) or "retime" (the search scores each
    #: genome retimed to the reference period, and the stage's best is retimed; docs/fit.md).
    period_fit: str = "term"
    #: The integration check of every stage's objective (:class:`optimizers.fitness.CPGObjective`).
    integration_check: bool = True
    #: After stage 1 (the hip pitches, which listen to no other oscillator), output-scale its neurons so
    #: that their largest output on the settled orbit is this (:func:`nao_cpg_env.fit.rescale_neurons`):
    #: the hip pitches' shape is unchanged, and the drive the later stages get is on that scale.
    #: None: as found (the paper's).
    neuron_peak: float | None = None

    def objective(self, plan: StagePlan, genome: NDArray[np.float64], shift: float, search: bool,
                  period_fit: str | None = None) -> CPGObjective:
        return CPGObjective(self.net, self.window, plan.genes, genome, stage=plan.stage, joints=plan.joints,
                            shift=shift, search_shift=search, objective=self.fit_objective, substeps=self.substeps,
                            period_fit=self.period_fit if period_fit is None else period_fit,
                            check_integration=self.integration_check)

    def _rescaled(self, objective: CPGObjective, values: NDArray[np.float64]) -> tuple[NDArray[np.float64], dict]:
        """Stage 1's best ``values`` with its neurons output-scaled to :attr:`neuron_peak`, and the record."""
        from nao_cpg_env.fit import output_scale_genes, rescale_neurons

        tonic, gains = output_scale_genes(self.net, self.net.stage_genes(1))
        scaled = tonic + gains
        free = set(objective.genes.tolist())
        frozen = [self.net.gene_names[i] for i in scaled if i not in free]
        if frozen:
            raise ValueError(f"neuron_peak scales stage 1's tonic inputs and output gains, but {frozen} are frozen")
        full = objective.full_genomes(values[None, :])[0]
        genome, record = rescale_neurons(self.net, full, scaled, self.net.stage_joints(1), self.neuron_peak,
                                         self.window.reference, self.window.dt)
        return genome[objective.genes], record

    def run(self, resume: bool = False) -> tuple[NDArray[np.float64], list[StageResult]]:
        """Optimize every stage; returns (final genome, stage results). With ``resume`` it
        continues from the checkpoint (which must come from the same configuration)."""
        rng = np.random.Generator(np.random.PCG64(self.seed))
        genome = np.asarray(self.base_genome, dtype=float).copy()
        results: list[StageResult] = []
        shift = self.shift
        pending: dict[str, Any] | None = None
        if resume:
            ck = load_checkpoint(self.checkpoint_path)
            config = as_data(self.config)
            if ck["config"] != config:
                diff = sorted(k for k in set(ck["config"]) | set(config) if ck["config"].get(k) != config.get(k))
                raise ValueError(f"checkpoint {self.checkpoint_path} was made with other settings ({', '.join(diff)}); start afresh without --resume")
            rng.bit_generator.state = ck["rng"]
            genome, shift = np.asarray(ck["genome"]), float(ck["shift"])
            results = [StageResult(**r) for r in ck["results"]]
            pending = ck["current"]
        with StopOnSignal() as stop:
            for index in range(len(results), len(self.plans)):
                plan = self.plans[index]
                search = self.phase_search and index == 0
                objective = self.objective(plan, genome, shift, search)
                if self.on_stage_start is not None:
                    self.on_stage_start(plan, objective)
                state = pending["state"] if pending else None
                spent = pending["seconds"] if pending else 0.0
                pending = None
                start = time.perf_counter()
                finished = [r.to_dict() for r in results]  # fixed during the stage: serialised once

                def on_step(opt_state, _index=index, _start=start, _spent=spent, _finished=finished):
                    if self.checkpoint_path is not None:
                        save_checkpoint(self.checkpoint_path, {
                            "config": self.config, "rng": rng.bit_generator.state, "genome": genome,
                            "shift": shift, "results": _finished,
                            "current": {"index": _index, "state": opt_state, "seconds": _spent + time.perf_counter() - _start},
                        })
                    stop.check()

                values, evaluations, history = self.optimizer(objective, rng, state, on_step)
                factor = None
                if objective.retimes:  # deterministic: the rng and a resumed run are untouched
                    retimed, k = objective.retime_values(values[None, :])
                    values, factor = retimed[0], float(k[0])
                scale = None
                if self.neuron_peak is not None and plan.stage == 1:  # deterministic, like the retime
                    values, scale = self._rescaled(objective, values)
                if search:  # the stage's figures are the objective proper's, not the retimed search's
                    shifts, _ = self.objective(plan, genome, shift, True, "term").best_shifts(values[None, :])
                    shift = float(shifts[0])
                genome = objective.full_genomes(values[None, :])[0]
                scored = self.objective(plan, genome, shift, False, "term")
                per_joint = scored.per_joint(values[None, :])[0]
                if not np.all(np.isfinite(per_joint)):
                    label = "the joint run" if plan.stage is None else f"stage {plan.stage}"
                    raise ValueError(f"{label}: the best of the {evaluations} genomes evaluated makes the CPG diverge, "
                                     "so nothing can build on it; give it a larger budget (population, generations or evaluations)")
                period = float(scored.periods(values[None, :])[0])
                term = float(scored(values[None, :])[0] - overall(per_joint)) if self.fit_objective == "cycle" else 0.0
                results.append(StageResult(
                    plan.stage, list(objective.gene_names), float(overall(per_joint)),
                    {name: float(e) for name, e in zip(scored.joint_names, per_joint)},
                    int(evaluations), float(spent + time.perf_counter() - start), shift, [float(h) for h in history],
                    self.fit_objective, term, period if np.isfinite(period) else None, factor,
                    getattr(self.optimizer, "last_report", None), scale))
            if self.checkpoint_path is not None:
                save_checkpoint(self.checkpoint_path, {
                    "config": self.config, "rng": rng.bit_generator.state, "genome": genome, "shift": shift,
                    "results": [r.to_dict() for r in results], "current": None})
        return genome, results
