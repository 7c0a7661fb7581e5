"""The sixth stage: the feedback gains tuned with the genome fixed, by any registered optimizer.

The five fit stages give the genome (the CPG's rhythm and shape); this stage leaves it as it is
and searches the gains of the feedback kinds (:data:`nao_cpg_env.controllers.FEEDBACK_KINDS`)
with any optimizer of :mod:`optimizers.registry`, through the ask/tell base
(:class:`optimizers.base.AskTellOptimizer`). A candidate is scored on a seeded training subset of
the robustness conditions (:data:`TRAINING_CONDITIONS`, seeds from :data:`TRAINING_BASE_SEED`,
which the benchmark's seeds never reach), every candidate of a batch and every training run
walked closed loop in one batched run (:func:`nao_cpg_env.robustness.run_population` with
:class:`~nao_cpg_env.robustness.ControllerControls`). The objective (lower is better)::

    mean over the training runs of  0 (walked) | 0.5 + 0.5 (1 - t_fall / t_run) (fell) | 1 (diverged)
    + progress_weight * max(0, |progress / open-loop progress - 1| - PROGRESS_TOLERANCE)  (nominal runs' median)
    + effort_weight * max(0, CoT / open-loop CoT - 1 - EFFORT_TOLERANCE)                  (nominal runs' median)
    + quality_weight * gait_quality_cost(nominal medians)   (how far outside the walker targets; 0 by default)

progress being the gait's :data:`PROGRESS_FIGURE` (forward m/cycle straight, rad/step circular),
so that the gains may not buy robustness by walking slower than the issue's +-25 % band, nor by
working the joints harder (CoT: the walking metrics' cost of transport). ``quality_weight`` > 0 also
scores the nominal walk against the walker targets (drift, clearance, slip, saturation, ...: the
robustness benchmark's ``gait_quality_cost``), so that gains are chosen on the gait, not only on
staying up. The run
checkpoints after every batch (``DIR/checkpoint.npz``) and resumes exactly; it writes
``DIR/controller.json`` (:mod:`nao_cpg_env.controller_file`) and ``DIR/result.json``. See
``docs/feedback.md``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from nao_cpg_env import robustness as rb
from nao_cpg_env.controller_file import ControllerSpec, write_controller
from nao_cpg_env.controllers import FEEDBACK_KIND_NAMES, FEEDBACK_KINDS, check_kinds, gain_layout
from nao_cpg_env.envs.closed_loop import SENSOR_SETTINGS
from nao_cpg_env.jsonio import write_json

from .checkpoint import StopOnSignal, as_data, load_checkpoint, save_checkpoint

#: The training subset (version 1): the nominal walk and three conditions the open-loop walkers fall in.
TRAINING_CONDITIONS: tuple[str, ...] = ("nominal", "push_15N_sagittal", "push_25N_lateral", "slope_-3deg")
#: Training seeds per condition, the first of them, and the gait cycles per training run (shorter than the
#: benchmark's 30: four pushes in twelve cycles, at two fifths of the cost).
TRAINING_SEEDS: int = 2
TRAINING_BASE_SEED: int = 16_000
TRAINING_CYCLES: int = 12
#: Progress may differ from the open loop's by this share before it costs anything, and what each unit of
#: progress ratio beyond that costs (a run that falls costs 0.5 to 1 over the number of runs).
PROGRESS_TOLERANCE: float = 0.25
PROGRESS_WEIGHT: float = 4.0
PROGRESS_FIGURE: dict[str, str] = {"straight": "forward_per_cycle", "circular": "yaw_per_step"}
#: The cost of transport may exceed the open loop's by this share before it costs anything, and what each unit
#: of CoT ratio beyond that costs.
EFFORT_TOLERANCE: float = 0.25
EFFORT_WEIGHT: float = 1.0
#: What each unit of the nominal walk's gait-quality cost (its distance outside the walker targets) costs:
#: 0 by default (version 3's objective); ``--quality-weight`` sets it.
QUALITY_WEIGHT: float = 0.0
#: Version 2: 12 training cycles (was 6) and a progress weight of 4 (was 1): version 1's best walkers kept
#: their feet on the benchmark by hardly walking. Version 3: the effort term (weight 1, was none): version 2's
#: best balance gains walked as often as a one-gain reflex at twice its cost of transport (docs/feedback.md).
#: Version 4: the gait-quality term (``quality_weight``, 0 by default: version 3's objective, the same scores).
TUNING_VERSION: str = "4"
#: What a nominal walk that cannot be scored against the walker targets (none of its runs walked or fell)
#: costs per target: the benchmark's cap of one target's distance.
QUALITY_COST_UNSCORED: float = rb.TARGET_COST_CAP
TUNING_CHECKPOINT: str = "checkpoint.npz"


def neutral_gains(kinds) -> NDArray[np.float64]:
    """The search's start: each kind's ``neutral`` gains (no feedback: every gain and strength 0, the
    phase reset's target phase and window at their bounds' middle)."""
    return np.concatenate([FEEDBACK_KINDS[k].neutral for k in check_kinds(kinds)]).astype(float)


@dataclass(frozen=True)
class TrainingSet:
    """Which runs score a candidate (defaults: the training subset above)."""

    conditions: tuple[str, ...] = TRAINING_CONDITIONS
    seeds: int = TRAINING_SEEDS
    base_seed: int = TRAINING_BASE_SEED
    n_cycles: int = TRAINING_CYCLES
    sensors: str = "ideal"
    progress_weight: float = PROGRESS_WEIGHT
    effort_weight: float = EFFORT_WEIGHT
    quality_weight: float = QUALITY_WEIGHT

    def __post_init__(self) -> None:
        rb.select_conditions(list(self.conditions))
        if "nominal" not in self.conditions:
            raise ValueError("the training conditions must include 'nominal' (the progress term is measured there)")
        if self.sensors not in SENSOR_SETTINGS:
            raise ValueError(f"unknown sensor setting {self.sensors!r}; known: {', '.join(SENSOR_SETTINGS)}")
        for name in ("progress_weight", "effort_weight", "quality_weight"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if rb.BASE_SEED <= self.base_seed < rb.BASE_SEED + 1000:
            raise ValueError(f"training seeds from {self.base_seed} overlap the benchmark's ({rb.BASE_SEED} on)")


def run_score(run: dict[str, Any], run_time: float) -> float:
    """One training run's failure score: 0 walked, 0.5..1 fell (earlier: more), 1 diverged."""
    if run["outcome"] == "walked":
        return 0.0
    if run["outcome"] == "fell":
        return 0.5 + 0.5 * (1.0 - min(float(run["time_to_fall"]) / run_time, 1.0))
    return 1.0


class FeedbackObjective:
    """Gains ``(P, n_gains)`` -> objective ``(P,)`` (see the module docstring), the genome fixed.

    Every call is logged in :attr:`log` (gains, objective, walked/fell/diverged per candidate)."""

    stage = "feedback"

    def __init__(self, genome: NDArray[np.float64], gait: str, kinds, training: TrainingSet = TrainingSet(),
                 workers: int = 1):
        from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator

        self.genome, self.gait, self.kinds = np.asarray(genome, dtype=float), gait, check_kinds(kinds)
        self.training, self.workers = training, int(workers)
        self.gene_names, bounds = gain_layout(self.kinds)
        self.lower = np.array([b[0] for b in bounds])
        self.upper = np.array([b[1] for b in bounds])
        self.seed_values = neutral_gains(self.kinds)
        ev = GenomeWalkEvaluator(gait, n_cycles=training.n_cycles)
        self.run_time = float(ev.n_steps * ev.dt)
        self.progress_figure = PROGRESS_FIGURE[gait]
        self.spec = ControllerSpec(gait, self.genome, self.kinds, self.seed_values)
        open_loop = self._payloads(None)[0]
        self.open_loop_progress = self._nominal_median(open_loop, self.progress_figure)  # set before any score_payload
        self.open_loop_cot = self._nominal_median(open_loop, "cost_of_transport")
        if not np.isfinite(self.open_loop_progress) or self.open_loop_progress == 0.0:
            raise ValueError(f"the open-loop genome has no {self.progress_figure} on the nominal training runs "
                             "(it does not walk there): nothing to keep the progress of")
        self.open_loop = self.score_payload(open_loop)
        self.log: list[dict[str, Any]] = []

    def _payloads(self, gains: NDArray[np.float64] | None) -> list[dict[str, Any]]:
        t = self.training
        kw = dict(conditions=list(t.conditions), seeds=t.seeds, base_seed=t.base_seed, n_cycles=t.n_cycles,
                  workers=self.workers, min_seeds=1)
        if gains is None:
            return rb.run_population(self.genome[None], self.gait, **kw)
        source = rb.ControllerControls(self.spec, genomes=np.tile(self.genome, (gains.shape[0], 1)), gains=gains,
                                       sensors=SENSOR_SETTINGS[t.sensors])
        return rb.run_population(source, self.gait, members=gains.shape[0], **kw)

    def _nominal_median(self, payload: dict[str, Any], figure: str) -> float:
        """Median of ``figure`` over the nominal runs that walked (NaN: none did)."""
        values = [r["figures"][figure] for r in payload["runs"]
                  if r["condition"] == "nominal" and r["outcome"] == "walked"]
        return float(np.median(values)) if values else float("nan")

    def score_payload(self, payload: dict[str, Any]) -> dict[str, Any]:
        """The objective and its parts of one candidate's training payload."""
        runs = payload["runs"]
        falls = float(np.mean([run_score(r, self.run_time) for r in runs]))
        progress = self._nominal_median(payload, self.progress_figure)
        ratio = progress / self.open_loop_progress
        w = self.training.progress_weight
        penalty = w if not np.isfinite(ratio) else w * max(0.0, abs(ratio - 1.0) - PROGRESS_TOLERANCE)
        cot = self._nominal_median(payload, "cost_of_transport")
        effort = cot / self.open_loop_cot if self.open_loop_cot > 0 else float("nan")
        e = self.training.effort_weight
        effort_penalty = 0.0 if e == 0 else (e if not np.isfinite(effort) else e * max(0.0, effort - 1.0 - EFFORT_TOLERANCE))
        q, quality = self.training.quality_weight, float("nan")
        if q:
            quality = next(c["gait_quality_cost"] for c in payload["conditions"] if c["condition"] == "nominal")
            if not np.isfinite(quality):
                quality = QUALITY_COST_UNSCORED * len(rb.WALKER_TARGETS[self.gait])
        quality_penalty = q * quality if q else 0.0
        return {"objective": falls + penalty + effort_penalty + quality_penalty, "fall_score": falls, "progress": progress,
                "progress_ratio": ratio, "cost_of_transport": cot, "effort_ratio": effort, "effort_penalty": effort_penalty,
                "gait_quality_cost": float(quality), "quality_penalty": quality_penalty,
                "walked": sum(r["outcome"] == "walked" for r in runs), "fell": sum(r["outcome"] == "fell" for r in runs),
                "diverged": sum(r["outcome"] == "diverged" for r in runs)}

    def __call__(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        values = np.atleast_2d(np.asarray(values, dtype=float))
        if values.shape[0] == 0:
            return np.zeros(0)
        scores = [self.score_payload(p) for p in self._payloads(values)]
        for v, s in zip(values, scores):
            self.log.append({"gains": dict(zip(self.gene_names, map(float, v))), **s})
        return np.array([s["objective"] for s in scores])


@dataclass
class TuneConfig:
    """Everything that defines a tuning run (a resumed run must have the same)."""

    gait: str
    genome_file: str
    genome_sha256: str
    kinds: tuple[str, ...]
    optimizer: str
    settings: dict[str, Any]
    seed: int
    training: dict[str, Any] = field(default_factory=dict)
    version: str = TUNING_VERSION


def tune_feedback(out_dir: str | Path, genome_file: str | Path, gait: str, optimizer: str, *,
                  kinds=FEEDBACK_KIND_NAMES, evaluations: int | None = None, overrides: dict[str, Any] | None = None,
                  seed: int = 0, training: TrainingSet = TrainingSet(), workers: int = 1, resume: bool = False,
                  progress: bool = False, command: str | None = None,
                  log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Tune the gains of ``kinds`` for the genome in ``genome_file`` with ``optimizer`` (any registered one,
    ``evaluations`` candidates, settings ``overrides``); writes ``out_dir/controller.json``, ``result.json``
    and the checkpoint; returns the result. ``resume``: continue ``out_dir``'s checkpoint (same config)."""
    from nao_cpg_env.controller_file import file_sha256, read_controller
    from optimizers import registry
    from optimizers.backends import SerialBackend

    out = Path(out_dir)
    genome_file = Path(genome_file)
    spec0 = read_controller(genome_file, gait)
    if spec0.closed_loop:
        raise ValueError(f"{genome_file}: give the genome file the gains are tuned for, not a controller file")
    kinds = check_kinds(kinds)
    settings = registry.settings_from(optimizer, evaluations_per_stage=evaluations, overrides=overrides)
    config = TuneConfig(gait, str(genome_file), file_sha256(genome_file), kinds, optimizer, asdict(settings), int(seed),
                        asdict(training))
    from nao_cpg_env.robustness import ROBUSTNESS_VERSION

    # the benchmark's version fixes the walking figures the objective scores (a resume across it would mix them)
    cfg = as_data({**asdict(config), "benchmark_version": ROBUSTNESS_VERSION})
    ck_path = out / TUNING_CHECKPOINT
    rng = np.random.Generator(np.random.PCG64(int(seed)))
    start = time.perf_counter()
    objective = FeedbackObjective(spec0.genome, gait, kinds, training, workers)
    baseline_seconds = time.perf_counter() - start
    state, spent_before = None, 0.0
    if resume:
        ck = load_checkpoint(ck_path)
        if ck["config"] != cfg:
            diff = sorted(k for k in set(ck["config"]) | set(cfg) if ck["config"].get(k) != cfg.get(k))
            raise ValueError(f"checkpoint {ck_path} was made with other settings ({', '.join(diff)}); start afresh "
                             "without --resume")
        rng.bit_generator.state = ck["rng"]
        state, spent_before, objective.log = ck["state"], float(ck["seconds"]), list(ck["log"])
    opt = registry.create(optimizer, settings, SerialBackend(), progress=progress, checkpoint_every=1)
    opt.bind(objective)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with StopOnSignal() as stop:
        def on_step(opt_state):
            save_checkpoint(ck_path, {"config": cfg, "rng": rng.bit_generator.state, "state": opt_state,
                                      "seconds": spent_before + time.perf_counter() - t0, "log": objective.log})
            if log is not None:
                best = min(e["objective"] for e in objective.log)
                log(f"{len(objective.log)} evaluations, best objective {best:.4f}")
            stop.check()

        final = opt.run(rng, state, on_step)
    seconds = spent_before + time.perf_counter() - t0
    best_entry = min(objective.log, key=lambda e: e["objective"])  # the best candidate evaluated
    best = np.array([best_entry["gains"][n] for n in objective.gene_names])
    spec = ControllerSpec(gait, spec0.genome, kinds, best, genome_file=str(genome_file),
                          provenance={"made_by": command or "nao_cpg tune-feedback", "optimizer": optimizer,
                                      "seed": int(seed), "evaluations": int(final.evaluations),
                                      "training": asdict(training), "tuning_version": TUNING_VERSION})
    write_controller(out / "controller.json", spec, genome_file=genome_file)
    result = {
        "stage": "feedback", "version": TUNING_VERSION, "gait": gait, "kinds": list(kinds),
        "genome_file": str(genome_file), "genome_sha256": config.genome_sha256,
        "optimizer": optimizer, "optimizer_label": registry.label(optimizer), "settings": asdict(settings),
        "seed": int(seed), "training": asdict(training), "objective_definition": "see optimizers/feedback_tuning.py",
        "gain_names": list(objective.gene_names), "gains": dict(zip(objective.gene_names, map(float, best))),
        "best": best_entry, "open_loop": objective.open_loop, "open_loop_progress": objective.open_loop_progress,
        "open_loop_cost_of_transport": objective.open_loop_cot,
        "evaluations": int(final.evaluations), "training_runs_per_evaluation":
            len(training.conditions) * training.seeds, "wall_time_s": seconds, "baseline_wall_time_s": baseline_seconds,
        "history": [float(h) for h in final.history], "log": objective.log, "command": command,
    }
    write_json(out / "result.json", result)
    return result
