"""One optimization run of the paper's protocol, end to end: reference -> stages -> outputs.

:func:`run_protocol` is what ``nao-cpg fit`` and ``nao-cpg reproduce`` call. The optimizer is
the registered one whose settings ``RunConfig.settings`` holds (:mod:`optimizers.registry`), so
every optimizer shares the reference handling, staging, checkpointing and result files.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from nao_cpg_env import paper
from nao_cpg_env import asset_path
from nao_cpg_env.cpg import DEFAULT_DT
from nao_cpg_env.fit import CYCLE_OBJECTIVE_VERSION, fit_record
from nao_cpg_env.genomes import integration_record, read_genome
from nao_cpg_env.metrics import overall

from . import results as out
from .backends import make_backend
from . import registry
from .checkpoint import CHECKPOINT_NAME, StopOnSignal, as_data, load_checkpoint, save_checkpoint
from .fitness import PeriodicReference, check_objective, check_period_fit, load_periodic_reference, window_for
from .ga import GASettings
from .outdir import RunLock, check_fresh
from .staging import StagedRun, stage_plans

GAITS = paper.GAITS
PHASES: tuple[str, ...] = ("fixed", "free")
FITNESSES: tuple[str, ...] = ("fit", "walk", "fit+walk")
#: What the physics stage walks: "nominal", the evaluator's nominal walk of WALK_CYCLES cycles
#: (:class:`WalkObjective`); "robust", the robustness benchmark's seeded search subset
#: (:class:`RobustWalkObjective`, nao_cpg_env.robustness.SEARCH_CONDITIONS); "improve", the same subset
#: with no target allowed worse than a reference walker's (:class:`ImprovingWalkObjective`).
WALK_OBJECTIVES: tuple[str, ...] = ("nominal", "robust", "improve")
#: The straight genome whose inhibition genes a circular fit freezes by default (``--straight-genome``):
#: the straight fit shipped as the walker until the improving walker search replaced it, kept so
#: that every documented circular fit stays reproducible (docs/robustness.md).
CIRCULAR_INHIBITION_GENOME: str = "straight_v1.json"
#: Where a circular fit's inhibition genes come from (``--circular-inhibition``): "straight" (the
#: paper's: "inhibition kept from straight walking", frozen from a straight genome) or "fit" (fitted
#: with the circular gait, each stage its own connections; docs/fit.md).
CIRCULAR_INHIBITIONS: tuple[str, ...] = ("straight", "fit")


@dataclass
class RunConfig:
    """What determines a run's result (the backend and worker count do not)."""

    gait: str = "straight"
    #: A gait name the reference loader knows, or a file; default: the gait's own reference.
    reference: str | None = None
    period: float | None = None
    seed: int = 0
    plan: str = "staged"
    #: "fixed": the reference as recorded (the paper); "free": best global time shift, chosen in stage 1.
    phase: str = "free"
    fitness: str = "fit"
    window: tuple[float, float] = paper.FIT_WINDOW
    dt: float = DEFAULT_DT
    #: "window": the paper's fit window; "cycle": the settled orbit (nao_cpg_env.fit, docs/fit.md).
    objective: str = "window"
    #: CPG Heun substeps per dt: "auto" (the accurate default, nao_cpg_env.cpg.substeps_for) or an int.
    substeps: str | int = "auto"
    #: Circular gait: the genome whose inhibition genes stay frozen (default: CIRCULAR_INHIBITION_GENOME).
    straight_genome: str | None = None
    #: Circular gait: one of CIRCULAR_INHIBITIONS ("straight": frozen from ``straight_genome``, the paper's).
    circular_inhibition: str = "straight"
    #: The optimizer's settings (any registered optimizer's settings type; default the paper's GA).
    settings: Any = field(default_factory=GASettings)
    #: Accept reference angles outside the NAO joint ranges (``--allow-out-of-range``).
    allow_out_of_range: bool = False
    #: What the physics stage (fitness walk / fit+walk) walks: one of WALK_OBJECTIVES.
    walk_objective: str = "nominal"
    #: After the fit stages, scale every time constant so that the settled period is the reference's
    #: (:func:`nao_cpg_env.fit.retime`: the orbit's shape kept, its period exact; docs/fit.md).
    retime: bool = False
    #: The cycle objective's period: "term" (the orbit as it runs, its period error in the period term)
    #: or "retime" (each stage that runs the hip pitch searches on orbits retimed to the reference
    #: period and retimes its best genome: nao_cpg_env.fit.PERIOD_FITS, docs/fit.md).
    period_fit: str = "term"
    #: The integration check (optimizers.fitness.CPGObjective): each batch's best candidate must integrate
    #: the same at twice its substeps, or it scores as diverged (``--no-integration-check``: off).
    integration_check: bool = True
    #: After stage 1, output-scale the hip pitches' neurons to this peak output on the settled orbit
    #: (``--neuron-peak``; :attr:`optimizers.staging.StagedRun.neuron_peak`, docs/fit.md); None: as found.
    neuron_peak: float | None = None

    def __post_init__(self) -> None:
        if self.gait not in GAITS:
            raise ValueError(f"gait must be one of {GAITS}, got {self.gait!r}")
        if self.phase not in PHASES:
            raise ValueError(f"phase must be one of {PHASES}, got {self.phase!r}")
        if self.fitness not in FITNESSES:
            raise ValueError(f"fitness must be one of {FITNESSES}, got {self.fitness!r}")
        if self.walk_objective not in WALK_OBJECTIVES:
            raise ValueError(f"walk objective must be one of {WALK_OBJECTIVES}, got {self.walk_objective!r}")
        if self.plan not in ("staged", "joint"):
            raise ValueError(f"plan must be 'staged' or 'joint', got {self.plan!r}")
        if self.period is not None and not self.period > 0:
            raise ValueError(f"period must be > 0 s, got {self.period}")
        self.window = tuple(float(w) for w in self.window)
        check_objective(self.objective)
        check_period_fit(self.period_fit)
        if self.period_fit == "retime" and self.objective != "cycle":
            raise ValueError("period_fit 'retime' (--period-fit retime) needs the cycle objective (--objective cycle)")
        if not (self.substeps == "auto" or (isinstance(self.substeps, int) and self.substeps >= 1)):
            raise ValueError(f"substeps must be 'auto' or an int >= 1, got {self.substeps!r}")
        if self.neuron_peak is not None:
            if not (isinstance(self.neuron_peak, (int, float)) and np.isfinite(self.neuron_peak) and self.neuron_peak > 0):
                raise ValueError(f"neuron_peak (--neuron-peak) must be a positive number, got {self.neuron_peak!r}")
            if self.plan != "staged":
                raise ValueError("neuron_peak (--neuron-peak) scales stage 1's neurons: it needs the staged plan")
            self.neuron_peak = float(self.neuron_peak)
        if self.circular_inhibition not in CIRCULAR_INHIBITIONS:
            raise ValueError(f"circular_inhibition (--circular-inhibition) must be one of {CIRCULAR_INHIBITIONS}, "
                             f"got {self.circular_inhibition!r}")
        if self.circular_inhibition != "straight" and self.gait != "circular":
            raise ValueError("circular_inhibition (--circular-inhibition) applies to the circular gait only")
        if self.circular_inhibition == "fit" and self.straight_genome is not None:
            raise ValueError("--straight-genome names the inhibition a circular fit freezes; "
                             "with --circular-inhibition fit none is frozen")
        if len(self.window) != 2 or not 0.0 <= self.window[0] < self.window[1]:
            raise ValueError(f"fit window must be (start, end) seconds with 0 <= start < end, got {self.window}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["window"] = list(self.window)
        return d


def network_for(gait: str):
    from nao_cpg_env.networks import paper_network

    return paper_network(gait)


def base_genome(cfg: RunConfig, net) -> tuple[NDArray[np.float64], NDArray[np.intp], str | None]:
    """(starting genome, indices of frozen genes, where the frozen genes came from).

    Straight: the paper's genome (its values only matter for genes not yet optimized, which
    a stage never simulates). Circular: the paper's circular genome with every inhibition gene
    taken from the straight genome and frozen (``circular_inhibition="fit"``: none frozen)."""
    from nao_cpg_env.networks import paper_genome, paper_network

    genome = np.clip(paper_genome(cfg.gait), net.lower, net.upper)
    if cfg.gait == "straight" or cfg.circular_inhibition == "fit":
        return genome, np.zeros(0, dtype=np.intp), None
    source = cfg.straight_genome
    if source is None:
        try:
            source = str(asset_path("genomes", CIRCULAR_INHIBITION_GENOME))
        except FileNotFoundError:
            source = None
    straight_net = paper_network("straight")
    straight = read_genome(Path(source), straight_net) if source else paper_genome("straight")
    frozen = np.array([i for i, k in enumerate(net.gene_kinds) if k == "inhibition"], dtype=np.intp)
    by_name = dict(zip(straight_net.gene_names, straight))
    missing = [net.gene_names[i] for i in frozen if net.gene_names[i] not in by_name]
    if missing:
        raise ValueError(f"straight genome lacks the inhibition gene(s) {missing[:5]}")
    for i in frozen:
        genome[i] = by_name[net.gene_names[i]]
    return genome, frozen, source or "paper_genome('straight')"


def load_reference_for(cfg: RunConfig, reference: PeriodicReference | None = None) -> PeriodicReference:
    if reference is not None:
        return reference
    name = cfg.reference or cfg.gait
    return load_periodic_reference(name, period=cfg.period, allow_out_of_range=cfg.allow_out_of_range,
                                   require_periodic=cfg.objective == "cycle")


def run_protocol(cfg: RunConfig, out_dir: str | Path, *, resume: bool = False, backend: str = "serial",
                 workers: int | None = None, address: str | None = None, progress: bool = True,
                 reference: PeriodicReference | None = None, figures: bool = True,
                 command: str | None = None, optimizer: Callable[[Any], Any] | None = None,
                 overwrite: bool = False) -> dict[str, Any]:
    """Run ``cfg`` and write ``result.json``, ``table.md/.csv``, ``fit.png``, ``convergence.png``
    (and the checkpoint) into ``out_dir``; returns the result dictionary. The stage optimizer is
    the registered one of ``cfg.settings`` (:func:`optimizers.registry.name_of`); ``optimizer(backend)``
    may build another (e.g. one evaluating through a tracing backend).

    The run holds ``out_dir``'s lock (:class:`optimizers.outdir.RunLock`) throughout, and
    refuses a folder that already holds a result or checkpoint unless ``resume`` or
    ``overwrite``; every file is written atomically."""
    if cfg.fitness != "fit":
        physics_available()
    out_dir = Path(out_dir)
    with RunLock(out_dir):
        check_fresh(out_dir, resume=resume, overwrite=overwrite, names=(
            "result.json", CHECKPOINT_NAME, WALK_CHECKPOINT_NAME, "checkpoint.pkl", "walk_checkpoint.pkl"))
        return _run_protocol(cfg, out_dir, resume=resume, backend=backend, workers=workers, address=address,
                             progress=progress, reference=reference, figures=figures, command=command,
                             optimizer=optimizer)


def _run_protocol(cfg: RunConfig, out_dir: Path, *, resume: bool, backend: str, workers: int | None,
                  address: str | None, progress: bool, reference: PeriodicReference | None, figures: bool,
                  command: str | None, optimizer: Callable[[Any], Any] | None) -> dict[str, Any]:
    net = network_for(cfg.gait)
    ref = load_reference_for(cfg, reference)
    window = window_for(cfg.objective, net, ref, cfg.dt, cfg.window)
    genome0, frozen, frozen_source = base_genome(cfg, net)
    plans = stage_plans(net, frozen, cfg.plan)
    # the fitness option only adds a stage after the fit stages: a finished fit resumes into it
    identity = {**{k: v for k, v in cfg.to_dict().items() if k not in ("fitness", "walk_objective", "allow_out_of_range", "retime")}, "reference_period": ref.period, "reference_cycle_sha": array_digest(ref.cycle),
                "base_genome_sha": array_digest(genome0)}
    if cfg.period_fit == "term":  # the default: checkpoints made before the option resume
        identity.pop("period_fit")
    if cfg.neuron_peak is None:  # likewise
        identity.pop("neuron_peak")
    if cfg.circular_inhibition == "straight":  # likewise
        identity.pop("circular_inhibition")
    if cfg.objective == "cycle":  # a cycle run checkpointed under another definition does not resume
        identity["cycle_objective_version"] = CYCLE_OBJECTIVE_VERSION
    t0 = time.perf_counter()
    with make_backend(backend, workers, address) as pool:
        if optimizer is not None:
            stage_optimizer = optimizer(pool)
        else:
            stage_optimizer = registry.create(registry.name_of(cfg.settings), cfg.settings, pool, progress=progress)
        run = StagedRun(net, window, genome0, plans, stage_optimizer, cfg.seed, out_dir / CHECKPOINT_NAME,
                        phase_search=cfg.phase == "free", config=identity, fit_objective=cfg.objective,
                        substeps=cfg.substeps, period_fit=cfg.period_fit, integration_check=cfg.integration_check,
                        neuron_peak=cfg.neuron_peak)
        genome, stage_results = run.run(resume=resume)
    retime_record = None
    shift = stage_results[0].shift if stage_results else 0.0
    if cfg.retime:  # deterministic, after the fit stages: a finished fit resumes into it
        from nao_cpg_env.fit import retime

        try:
            genome, retime_record = retime(net, genome, ref, cfg.dt, cfg.substeps)
            shift = retime_record["after"]["window_shift" if cfg.objective == "window" else "orbit_shift"]
        except ValueError as err:
            retime_record = {"error": str(err)}
            if progress:
                print(f"retime: {err}; the genome is kept as fitted", flush=True)
    walk_stage = None
    if cfg.fitness != "fit":
        genome, walk_stage = optimize_walk(cfg, net, genome, frozen, backend, workers, address, progress,
                                           checkpoint_path=out_dir / WALK_CHECKPOINT_NAME, resume=resume,
                                           objective=cfg.walk_objective)
    seconds = time.perf_counter() - t0
    result = {
        "gait": cfg.gait, "plan": cfg.plan, "seed": cfg.seed, "optimizer": getattr(stage_optimizer, "label", type(stage_optimizer).__name__),
        "stages": [r.to_dict() for r in stage_results],
        **network_figures(net, window, genome, shift, ref, cfg.dt, cfg.substeps, cfg.window),
        "paper_stage_errors": list(paper.STAGE_ERRORS),
        "objective": cfg.objective,
        "reference": {"source": cfg.reference or cfg.gait, "period": ref.period, "shift": shift,
                      "cycle_sha1": identity["reference_cycle_sha"]},
        "walk_stage": walk_stage,
        "retime": retime_record,
        "frozen_genes_from": frozen_source, "n_frozen_genes": int(frozen.size),
        "gene_names": list(net.gene_names), "genome": [float(v) for v in genome],
        "settings": cfg.to_dict(), "evaluations": int(sum(r.evaluations for r in stage_results)),
        "seconds": seconds, "backend": backend, "workers": workers, "command": command,
        "versions": out.package_versions(),
    }
    out.write_json(out_dir / "result.json", result)
    title = f"{cfg.gait} gait, {cfg.plan} {result['optimizer']}, seed {cfg.seed}"
    out.write_tables(out_dir, net, genome, title, fit=result["fit"])
    if figures:
        out.plot_fit(out_dir / "fit.png", net, window, genome, shift, title + " (reference dashed, CPG solid)")
        out.plot_limit_cycle(out_dir / "limit_cycle.png", net, window, genome, shift,
                             title + ", left running (fit window shaded)")
        labels = [("joint" if r.stage is None else f"stage {r.stage}", r.history) for r in stage_results]
        out.plot_stage_histories(out_dir / "convergence.png", labels, title)
    return result


def network_figures(net, window, genome: NDArray[np.float64], shift: float, ref: PeriodicReference, dt: float,
                    substeps: Any, fit_window: tuple[float, float]) -> dict[str, Any]:
    """The whole-network figures a ``result.json`` carries for ``genome`` at reference ``shift`` on the
    run's objective ``window`` (``fit_window``: the paper's window the ``fit`` record scores)."""
    from nao_cpg_env.metrics import range_normalised_rmse, relative_error

    _, y, target = out.full_fit(net, window, genome, shift)
    per_joint_full = relative_error(y, target)
    rmse_range = range_normalised_rmse(y, target)
    return {
        "relative_error_full_network": {n: float(e) for n, e in zip(net.joint_names, per_joint_full)},
        "relative_error_mean": float(overall(per_joint_full)),
        # the stricter figure (RMSE / reference range): a flat output the relative error calls ~10 % shows here
        "range_normalised_rmse_full_network": {n: float(e) for n, e in zip(net.joint_names, rmse_range)},
        # the fit window holds under two cycles: what the fitted CPG does when left running
        "limit_cycle": out.limit_cycle(net, window, genome, shift),
        # both objectives, one definition each (nao_cpg_env.fit; each at the genome's own best shift)
        "fit": fit_record(net, genome, ref, dt, substeps, fit_window),
        "integration": integration_record(net, genome, dt, substeps),
    }


def physics_available() -> None:
    """Raise ``ValueError`` unless the envs' ``evaluate_population`` (the physics fitness) exists."""
    try:
        from nao_cpg_env import evaluate_population  # noqa: F401
    except ImportError as exc:
        raise ValueError("--fitness walk / fit+walk need nao_cpg_env.evaluate_population (the MuJoCo "
                         "population evaluator), which this install does not provide yet") from exc


def array_digest(a: NDArray) -> str:
    import hashlib

    return hashlib.sha1(np.ascontiguousarray(a, dtype=float).tobytes()).hexdigest()


def walk_genome(gait: str, genome, out_dir: str | Path | None = None, cycles: int = 10, video: bool = False) -> dict[str, Any]:
    """Walk ``genome`` in MuJoCo for ``cycles`` gait cycles (``nao_cpg_env.evaluate_population``,
    the envs' own rollout); returns (and writes ``walk.json``) ``fell``, ``forward_per_cycle``,
    ``yaw_per_step`` beside the paper's figures, plus every figure the evaluator reports."""
    physics_available()
    from nao_cpg_env import evaluate_population

    info = evaluate_population(np.asarray(genome, dtype=float)[None, :], gait=gait, n_cycles=int(cycles))[0]
    walked_cycles = info.get("walk_duration", 0.0) / paper.GAIT_PERIOD
    record = {
        "gait": gait, "cycles": int(cycles), "fell": bool(info["fell"]), "failed": bool(info.get("failed", False)),
        "time_to_fall": info.get("time_to_fall"),
        "forward_per_cycle": float(info["forward_distance"]) / cycles,
        "yaw_per_step": float(info["yaw_per_step"]),
        "paper": {"forward_per_cycle": paper.FORWARD_PER_CYCLE if gait == "straight" else None,
                  "yaw_per_step": paper.YAW_PER_STEP if gait == "circular" else 0.0},
        "walked_cycles_incl_transition": walked_cycles,
        "evaluator": {k: v for k, v in info.items() if isinstance(v, (bool, int, float, str, dict))},
    }
    if video:
        if out_dir is None:
            raise ValueError("walk_genome(video=True) needs out_dir, where walk.mp4 is written")
        record["video"] = str(write_walk_video(gait, genome, Path(out_dir) / "walk.mp4", cycles=int(cycles)))
    if out_dir is not None:
        out.write_json(Path(out_dir) / "walk.json", record)
    return record


def write_walk_video(gait: str, genome, path: str | Path, cycles: int = 10, fps: int = 30) -> Path:
    """Render the rollout that :func:`walk_genome` scores (the same evaluator, replayed step by
    step) from the tracking camera into an MP4 at ``fps`` frames per simulated second. Needs an
    offscreen GL backend (``MUJOCO_GL=egl`` on a headless machine)."""
    import imageio.v2 as imageio

    from nao_cpg_env.rendering import TrackingView
    from nao_cpg_env import evaluator_for

    evaluator = evaluator_for(gait, n_cycles=int(cycles))
    every = max(1, int(round(1.0 / (fps * evaluator.dt))))
    view = TrackingView(evaluator.model)
    frames = [view.frame(data) for _, data in evaluator.replay(np.asarray(genome, dtype=float), every=every)]
    view.close()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimwrite(path, frames, fps=fps)
    return path


#: Defaults of the optional physics stage (``--fitness walk | fit+walk``): it is ~1e4 times
#: dearer per evaluation than the fit, hence a small population seeded at the fit optimum.
WALK_POPULATION: int = 16
WALK_GENERATIONS: int = 8
WALK_CYCLES: int = 4
#: Weight of :func:`nao_cpg_env.robustness.gait_quality_cost` in the physics stage's cost.
WALK_QUALITY_WEIGHT: float = 0.1


class WalkObjective:
    """Cost ``-reward`` of ``NaoCPG-v0`` for genomes whose free ``genes`` are the values, through
    ``nao_cpg_env.evaluate_population`` (MuJoCo rollouts of ``n_cycles`` cycles). ``fit_weight``
    0 gives the pure walking cost (``--fitness walk``), 1 the environment's default reward, which
    includes the trajectory-fit error (``fit+walk``). Plus ``quality_weight`` times the gait-quality
    cost (how far clearance, slip, drift, saturation, ... lie outside the walker targets)."""

    stage = "walk"

    def __init__(self, net, gait: str, genes, base_genome, fit_weight: float, n_cycles: int = WALK_CYCLES,
                 workers: int = 1, quality_weight: float = WALK_QUALITY_WEIGHT):
        self.net, self.gait, self.fit_weight, self.n_cycles, self.workers = net, gait, fit_weight, n_cycles, workers
        self.quality_weight = float(quality_weight)
        self.genes = np.asarray(genes, dtype=np.intp)
        self.base_genome = np.asarray(base_genome, dtype=float)
        self.seed_values = self.base_genome[self.genes]

    lower = property(lambda self: np.asarray(self.net.lower, dtype=float)[self.genes])
    upper = property(lambda self: np.asarray(self.net.upper, dtype=float)[self.genes])
    gene_names = property(lambda self: tuple(self.net.gene_names[i] for i in self.genes))

    def __call__(self, values) -> NDArray[np.float64]:
        from nao_cpg_env import evaluate_population

        genomes = np.tile(self.base_genome, (np.shape(values)[0], 1))
        genomes[:, self.genes] = values
        results = evaluate_population(genomes, gait=self.gait, workers=self.workers, n_cycles=self.n_cycles,
                                      fit_cost_weight=self.fit_weight)
        from nao_cpg_env.robustness import gait_quality_cost

        # the gait figures against the walker targets (clearance, slip, drift, saturation, ...), not only distance
        quality = [self.quality_weight * gait_quality_cost(r, self.gait, self.n_cycles) if not r["failed"] else 0.0
                   for r in results]
        return -np.array([r["reward"] for r in results], dtype=float) + np.array(quality)


class RobustWalkObjective:
    """The physics stage on the robustness benchmark's seeded search subset: cost
    :func:`nao_cpg_env.robustness.search_cost` (per run the gait-quality cost against the walker
    targets, plus the fall cost) of each genome walked under
    :data:`~nao_cpg_env.robustness.SEARCH_CONDITIONS` with :data:`~nao_cpg_env.robustness.SEARCH_SEEDS`
    seeds from :data:`~nao_cpg_env.robustness.SEARCH_BASE_SEED`, for ``n_cycles`` cycles, the whole
    population in one batched run (:func:`nao_cpg_env.robustness.run_population`). ``fit_weight``
    adds that times the capped trajectory-fit error (``fit+walk``), as ``NaoCPG-v0``'s reward does.
    ``feedback``: a controller file's spec (:class:`~nao_cpg_env.controller_file.ControllerSpec`) whose
    feedback kinds and gains every candidate genome walks under, closed loop (default: open loop)."""

    stage = "walk"

    def __init__(self, net, gait: str, genes, base_genome, fit_weight: float, n_cycles: int | None = None,
                 workers: int = 1, conditions=None, seeds: int | None = None, base_seed: int | None = None,
                 feedback=None):
        from nao_cpg_env import robustness as rb

        if feedback is not None and feedback.gait != gait:
            raise ValueError(f"the feedback controller is for the {feedback.gait} gait, the search for {gait}")
        self.feedback = feedback if feedback is not None and feedback.kinds else None
        self.net, self.gait, self.fit_weight, self.workers = net, gait, float(fit_weight), int(workers)
        self.n_cycles = int(rb.SEARCH_CYCLES if n_cycles is None else n_cycles)
        self.conditions = tuple(rb.SEARCH_CONDITIONS if conditions is None else conditions)
        self.seeds = int(rb.SEARCH_SEEDS if seeds is None else seeds)
        self.base_seed = int(rb.SEARCH_BASE_SEED if base_seed is None else base_seed)
        rb.select_conditions(self.conditions)  # unknown names fail here
        self.genes = np.asarray(genes, dtype=np.intp)
        self.base_genome = np.asarray(base_genome, dtype=float)
        self.seed_values = self.base_genome[self.genes]
        self._scorer = None

    lower = property(lambda self: np.asarray(self.net.lower, dtype=float)[self.genes])
    upper = property(lambda self: np.asarray(self.net.upper, dtype=float)[self.genes])
    gene_names = property(lambda self: tuple(self.net.gene_names[i] for i in self.genes))

    def payloads(self, values) -> list[dict[str, Any]]:
        """The search subset's payload of each genome (:func:`nao_cpg_env.robustness.run_population`)."""
        genomes = np.tile(self.base_genome, (np.shape(values)[0], 1))
        genomes[:, self.genes] = values
        return self.walk(genomes)

    def walk(self, genomes) -> list[dict[str, Any]]:
        """The search subset's payload of each whole genome (under :attr:`feedback` where one is given)."""
        from nao_cpg_env.robustness import ControllerControls, run_population

        genomes = np.asarray(genomes, dtype=float)
        source = genomes if self.feedback is None else ControllerControls(self.feedback, genomes=genomes)
        return run_population(source, self.gait, conditions=self.conditions, seeds=self.seeds,
                              base_seed=self.base_seed, n_cycles=self.n_cycles, workers=self.workers, min_seeds=1,
                              members=None if self.feedback is None else genomes.shape[0])

    def fit_errors(self, values) -> NDArray[np.float64]:
        """The capped window fit error of each genome (``NaoCPG-v0``'s ``fit_error``)."""
        genomes = np.tile(self.base_genome, (np.shape(values)[0], 1))
        genomes[:, self.genes] = values
        return self.genome_fit_errors(genomes)

    def genome_fit_errors(self, genomes) -> NDArray[np.float64]:
        """:meth:`fit_errors` of whole genomes."""
        from nao_cpg_env.envs.evaluation import CPG_DT, FIT_ERROR_CAP
        from nao_cpg_env.fit import FitScorer, load_periodic_reference

        if self._scorer is None:
            self._scorer = FitScorer(self.net, load_periodic_reference(self.gait), CPG_DT, paper.FIT_WINDOW)
        y, _ = self.net.simulate(np.asarray(genomes, dtype=float), self._scorer.duration, dt=CPG_DT, return_status=True)
        err = np.asarray(self._scorer.scores(y).error("window"), dtype=float)
        return np.minimum(np.where(np.isfinite(err), err, np.inf), FIT_ERROR_CAP)

    def __call__(self, values) -> NDArray[np.float64]:
        from nao_cpg_env.robustness import search_cost

        cost = np.array([search_cost(p) for p in self.payloads(values)], dtype=float)
        if self.fit_weight:
            cost = cost + self.fit_weight * self.fit_errors(values)
        return cost


class ImprovingWalkObjective(RobustWalkObjective):
    """The search subset of :class:`RobustWalkObjective`, where a candidate may not be behind a
    ``reference`` walker (a whole genome; default the start genome) by more than ``tolerance`` on
    any constrained term: each walker target on the subset's
    :data:`~nao_cpg_env.robustness.TARGET_CONDITION` runs (where the targets are checked), falls and
    progress over all its runs (:data:`~nao_cpg_env.robustness.WALK_TERM`), and with ``fit_weight``
    the weighted fit error (:func:`nao_cpg_env.robustness.search_terms`). Within that, the cost is
    :class:`RobustWalkObjective`'s; behind on any term, the most that cost can be plus the excess
    (:func:`nao_cpg_env.robustness.improving_cost`). A plain sum of the targets lets a search trade
    one target for another (a lower drift paid for with the swing clearance); this one can only
    improve on all of them at once."""

    FIT_TERM = "fit"

    def __init__(self, net, gait: str, genes, base_genome, fit_weight: float, reference=None, tolerance: float = 0.0,
                 **kwargs):
        from nao_cpg_env.robustness import TARGET_CONDITION

        super().__init__(net, gait, genes, base_genome, fit_weight, **kwargs)
        if TARGET_CONDITION not in self.conditions:
            raise ValueError(f"the improving search checks the walker targets on {TARGET_CONDITION!r}: "
                             f"add it to the conditions {list(self.conditions)}")
        if not (np.isfinite(tolerance) and tolerance >= 0):
            raise ValueError(f"the improving search's tolerance must be a finite number >= 0, got {tolerance}")
        self.tolerance = float(tolerance)
        self.reference = self.base_genome.copy() if reference is None else np.asarray(reference, dtype=float)
        if self.reference.shape != self.base_genome.shape:
            raise ValueError(f"the reference walker has {self.reference.size} genes, the {gait} network "
                             f"{self.base_genome.size}")
        self._reference: tuple[dict[str, float], float] | None = None

    def scored(self, genomes) -> list[tuple[dict[str, float], float]]:
        """``(constrained terms, cost)`` of each whole genome."""
        from nao_cpg_env.robustness import TARGET_CONDITION, WALK_TERM, search_terms

        genomes = np.asarray(genomes, dtype=float)
        out = []
        for p in self.walk(genomes):
            every_run = search_terms(p)  # its sum is the search cost
            terms = {k: v for k, v in search_terms(p, conditions=(TARGET_CONDITION,)).items() if k != WALK_TERM}
            terms[WALK_TERM] = every_run[WALK_TERM]
            out.append((terms, float(sum(every_run.values()))))
        if self.fit_weight:
            fit = self.fit_weight * self.genome_fit_errors(genomes)
            out = [({**t, self.FIT_TERM: float(f)}, c + float(f)) for (t, c), f in zip(out, fit)]
        return out

    def terms(self, genomes) -> list[dict[str, float]]:
        """The constrained terms of each whole genome."""
        return [t for t, _ in self.scored(genomes)]

    @property
    def reference_terms(self) -> dict[str, float]:
        """The reference walker's constrained terms (walked once)."""
        if self._reference is None:
            self._reference = self.scored(self.reference[None, :])[0]
        return self._reference[0]

    @property
    def ceiling(self) -> float:
        """The most a candidate within the tolerance can cost (every run diverged; the fit error capped)."""
        from nao_cpg_env.envs.evaluation import FIT_ERROR_CAP
        from nao_cpg_env.robustness import worst_search_cost

        return worst_search_cost(self.gait) + self.fit_weight * FIT_ERROR_CAP

    def __call__(self, values) -> NDArray[np.float64]:
        from nao_cpg_env.robustness import improving_cost

        genomes = np.tile(self.base_genome, (np.shape(values)[0], 1))
        genomes[:, self.genes] = values
        ref = self.reference_terms
        return np.array([improving_cost(t, ref, self.tolerance, cost=c, ceiling=self.ceiling)
                         for t, c in self.scored(genomes)], dtype=float)


def improvement_record(objective: ImprovingWalkObjective, genome) -> dict[str, Any]:
    """Where ``genome`` stands against the walker the search had to improve on: both walkers' terms
    and the terms on which it is behind the reference at all (the tolerance not counted)."""
    best = objective.terms(np.asarray(genome, dtype=float)[None, :])[0]
    ref = objective.reference_terms
    return {"reference_terms": ref, "best_terms": best, "tolerance": objective.tolerance,
            "behind_reference_on": sorted(k for k in best if best[k] > ref[k])}


def walk_objective(objective: str, net, gait: str, genes, base_genome, fit_weight: float, workers: int = 1,
                   reference=None, tolerance: float = 0.0, feedback=None, subset_seeds: int | None = None,
                   subset_cycles: int | None = None, subset_conditions=None):
    """The physics stage's objective named ``objective`` (one of :data:`WALK_OBJECTIVES`); ``reference``
    and ``tolerance``: the walker the ``improve`` objective may not fall behind (default the start
    genome) and by how much a term may (:class:`ImprovingWalkObjective`); ``feedback``: a controller
    spec every candidate (and the reference) walks under; ``subset_seeds`` / ``subset_cycles`` /
    ``subset_conditions``: seeds per condition, cycles per run and the conditions of the search subset
    instead of :data:`~nao_cpg_env.robustness.SEARCH_SEEDS` / :data:`~nao_cpg_env.robustness.SEARCH_CYCLES`
    / :data:`~nao_cpg_env.robustness.SEARCH_CONDITIONS` (``robust`` and ``improve`` only)."""
    if (reference is not None or tolerance) and objective != "improve":
        raise ValueError(f"a reference walker and its tolerance are for the 'improve' walk objective, not {objective!r}")
    if feedback is not None and objective == "nominal":
        raise ValueError("a feedback controller under the candidates is for the 'robust' and 'improve' walk "
                         "objectives (the benchmark's closed-loop path), not 'nominal'")
    if (subset_seeds is not None or subset_cycles is not None or subset_conditions is not None) and objective == "nominal":
        raise ValueError("the search subset's seeds, cycles and conditions are for the 'robust' and 'improve' walk "
                         "objectives")
    for name, value in (("subset_seeds", subset_seeds), ("subset_cycles", subset_cycles)):
        if value is not None and (int(value) != value or value < 1):
            raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
    subset = dict(feedback=feedback, seeds=subset_seeds, n_cycles=subset_cycles, conditions=subset_conditions)
    if objective == "nominal":
        return WalkObjective(net, gait, genes, base_genome, fit_weight=fit_weight, workers=workers)
    if objective == "robust":
        return RobustWalkObjective(net, gait, genes, base_genome, fit_weight=fit_weight, workers=workers, **subset)
    if objective == "improve":
        return ImprovingWalkObjective(net, gait, genes, base_genome, fit_weight=fit_weight, workers=workers,
                                      reference=reference, tolerance=tolerance, **subset)
    raise ValueError(f"walk objective must be one of {WALK_OBJECTIVES}, got {objective!r}")


WALK_CHECKPOINT_NAME: str = "walk_checkpoint.npz"
#: The walking stage's optimizer (any registered name) and its budget (that of a GA of WALK_POPULATION x WALK_GENERATIONS
#: for the GA); settings it shares with the fit's optimizer (e.g. the GA's gene coding) carry over.
WALK_OPTIMIZER: str = "ga"
WALK_EVALUATIONS: int = GASettings(population=WALK_POPULATION, generations=WALK_GENERATIONS).evaluations
WALK_OVERRIDES: dict[str, Any] = {"population": WALK_POPULATION}
WALK_INHERITED: tuple[str, ...] = ("bits_per_gene", "mutation_rate", "mutation_mode")


def walk_settings(cfg: RunConfig, optimizer: str = WALK_OPTIMIZER):
    """The walking stage's settings: ``optimizer`` with :data:`WALK_EVALUATIONS` and :data:`WALK_OVERRIDES`,
    plus the :data:`WALK_INHERITED` fields of the fit's settings where both settings types have them."""
    import dataclasses

    fields = {f.name for f in dataclasses.fields(registry.get(optimizer).settings_type)}
    fit_fields = {f.name for f in dataclasses.fields(cfg.settings)}
    inherited = {k: getattr(cfg.settings, k) for k in WALK_INHERITED if k in fields and k in fit_fields}
    overrides = {k: v for k, v in WALK_OVERRIDES.items() if k in fields}
    return registry.settings_from(optimizer, WALK_EVALUATIONS, {**overrides, **inherited})


def optimize_walk(cfg: RunConfig, net, genome, frozen, backend: str, workers, address, progress: bool,
                  checkpoint_path: Path | None = None, resume: bool = False, optimizer: str = WALK_OPTIMIZER,
                  objective: str = "nominal", settings=None, reference=None, tolerance: float = 0.0, feedback=None,
                  subset_seeds: int | None = None, subset_cycles: int | None = None, subset_conditions=None):
    """The optional physics stage after the five fit stages: a small search by the registered
    ``optimizer`` (default the GA, :func:`walk_settings`) over every free gene, started around the
    fit optimum, minimising the ``objective`` (:func:`walk_objective`: :class:`WalkObjective` or
    :class:`RobustWalkObjective`); ``settings``: the optimizer's, instead of :func:`walk_settings`. Checkpointed after every
    generation to ``checkpoint_path`` (with the fit genome it started from); ``resume`` continues
    from there to the result an uninterrupted run gives. ``feedback``: a controller spec whose feedback every
    candidate walks under (:class:`RobustWalkObjective`)."""
    physics_available()
    genes = np.array([g for g in range(net.n_genes) if g not in set(frozen.tolist())], dtype=np.intp)
    objective_name = objective
    objective = walk_objective(objective_name, net, cfg.gait, genes, genome,
                               fit_weight=1.0 if cfg.fitness == "fit+walk" else 0.0, workers=workers or 1,
                               reference=reference, tolerance=tolerance, feedback=feedback,
                               subset_seeds=subset_seeds, subset_cycles=subset_cycles,
                               subset_conditions=subset_conditions)
    settings = walk_settings(cfg, optimizer) if settings is None else settings
    rng = np.random.Generator(np.random.PCG64([cfg.seed, 6]))
    from nao_cpg_env.robustness import ROBUSTNESS_VERSION

    # the benchmark's version fixes the walking figures every objective scores (a resume across it would mix them)
    identity = {"fit_genome_sha": array_digest(genome), "optimizer": optimizer, "settings": settings.to_dict(),
                "fitness": cfg.fitness, "n_cycles": objective.n_cycles, "gait": cfg.gait,
                "benchmark_version": ROBUSTNESS_VERSION}
    if objective_name != "nominal":
        identity.update(objective=objective_name, conditions=list(objective.conditions), seeds=objective.seeds,
                        base_seed=objective.base_seed)
    if objective_name == "improve":
        identity.update(reference_genome_sha=array_digest(objective.reference), tolerance=objective.tolerance)
    if getattr(objective, "feedback", None) is not None:
        from nao_cpg_env.controller_file import feedback_block

        identity.update(feedback=feedback_block(objective.feedback), control_period=objective.feedback.control_period)
    identity = as_data(identity)
    state, spent = None, 0.0
    if resume and checkpoint_path is not None and Path(checkpoint_path).is_file():
        ck = load_checkpoint(checkpoint_path)
        if ck.get("config") != identity:
            raise ValueError(f"walk checkpoint {checkpoint_path} was made for another fit genome, settings or "
                             "benchmark version; start afresh without --resume")
        rng.bit_generator.state = ck["rng"]
        state, spent = ck["state"], float(ck["seconds"])
    start_cost = float(objective(genome[genes][None, :])[0])
    t0 = time.perf_counter()

    def on_step(ga_state) -> None:
        if checkpoint_path is not None:
            save_checkpoint(checkpoint_path, {"config": identity, "rng": rng.bit_generator.state, "state": ga_state,
                                              "seconds": spent + time.perf_counter() - t0})
        stop.check()

    optimizer_name = optimizer
    optimizer = registry.create(optimizer_name, settings, make_backend("serial"), progress=progress)
    with StopOnSignal() as stop:
        values, evaluations, history = optimizer(objective, rng, state, on_step)
    new = genome.copy()
    new[genes] = values
    terms = {}
    if objective_name == "improve":  # where the result stands against the walker it had to improve on
        terms = improvement_record(objective, new)
    if getattr(objective, "feedback", None) is not None:
        from nao_cpg_env.controller_file import feedback_block

        terms["feedback"] = feedback_block(objective.feedback)
    return new, {"fitness": cfg.fitness, "objective": objective_name, "optimizer": optimizer_name, **terms,
                 "settings": settings.to_dict(),
                 "population": getattr(settings, "population", None), "generations": getattr(settings, "generations", None),
                 "n_cycles": objective.n_cycles, "cost_of_fit_optimum": start_cost, "best_cost": float(min(history)),
                 "history": history, "evaluations": evaluations, "seconds": spent + time.perf_counter() - t0}
