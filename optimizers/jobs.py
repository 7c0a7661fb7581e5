"""Budget-matched optimizer runs as jobs: one run per (optimizer, seed), spread over workers.

Every run goes through :func:`optimizers.protocol.run_protocol` (same reference, fitness,
staging, phase handling and result schema); only the registered optimizer differs. A run's
total budget is split equally over the stages of its plan (five for ``staged``, one for
``joint``), so staged and joint runs spend the same number of evaluations. An optimizer name
is a registered one, with ``-joint`` for the unstaged plan (:func:`optimizers.registry.split_plan`).
"""

from __future__ import annotations

import os
import time
from typing import Any, Callable, Sequence

import numpy as np

from . import registry
from .backends import make_pool
from .staging import N_STAGES
from .tracing import TracingBackend, stage_curves


def optimizer_names() -> tuple[str, ...]:
    """The names a comparison takes: every registered optimizer, staged and ``-joint``."""
    base = registry.names()
    return base + tuple(f"{b}-joint" for b in base)


def stage_budget(evaluations: int, plan: str) -> int:
    """Evaluations of each stage when a run of ``plan`` has ``evaluations`` in total."""
    if evaluations < 1:
        raise ValueError(f"evaluations must be >= 1, got {evaluations}")
    if plan not in ("staged", "joint"):
        raise ValueError(f"plan must be 'staged' or 'joint', got {plan!r}")
    return evaluations // (N_STAGES if plan == "staged" else 1)


def job_settings(optimizer: str, evaluations: int, overrides: dict[str, Any] | None = None):
    """(base optimizer, plan, settings) of a job's ``optimizer`` name (``"cmaes-joint"``) with a total budget."""
    base, plan = registry.split_plan(optimizer)
    return base, plan, registry.settings_from(base, stage_budget(int(evaluations), plan), overrides)


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """One run: ``job`` has ``optimizer``, ``seed``, ``gait``, ``evaluations`` (total), ``out``
    and optionally ``fitness``, ``phase``, ``reference``, ``period``, ``overrides`` (settings),
    ``label`` (a name for sweeps). Returns the run's figures and stage curves. Every evaluation
    an optimizer counts is one simulation (no duplicate cache), as for the others."""
    from .protocol import RunConfig, network_for, run_protocol

    base, plan, settings = job_settings(job["optimizer"], int(job["evaluations"]), job.get("overrides"))
    cfg = RunConfig(gait=job["gait"], reference=job.get("reference"), period=job.get("period"), seed=int(job["seed"]),
                    plan=plan, phase=job.get("phase", "free"), fitness=job.get("fitness", "fit"), settings=settings)
    tracers: list[TracingBackend] = []

    def optimiser(backend):
        tracer = TracingBackend(backend)
        tracers.append(tracer)
        optimizer = registry.create(base, settings, tracer, progress=False)
        optimizer.dedup = False
        return optimizer

    t0 = time.perf_counter()
    result = run_protocol(cfg, job["out"], backend="serial", progress=False, figures=bool(job.get("figures", False)),
                          optimiser=optimiser)
    seconds = time.perf_counter() - t0
    net = network_for(job["gait"])
    stage_joints = [tuple(int(j) for j in net.stage_joints(k)) for k in range(1, N_STAGES + 1)]
    per_joint = result["relative_error_full_network"]
    names = list(net.joint_names)
    stage_errors = [float(np.mean([per_joint[names[j]] for j in joints])) for joints in stage_joints]
    return {
        "optimizer": job["optimizer"], "label": job.get("label", job["optimizer"]), "seed": int(job["seed"]),
        "plan": plan, "settings": settings.to_dict(), "evaluations": int(result["evaluations"]),
        "budget": int(job["evaluations"]), "seconds": seconds, "final_error": float(result["relative_error_mean"]),
        "stage_errors": stage_errors, "curves": stage_curves(tracers[0].trace() if tracers else [], stage_joints),
        "out": str(job["out"]),
    }


def run_jobs(jobs: Sequence[dict[str, Any]], backend: str = "process", workers: int | None = None,
             address: str | None = None, on_done: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run ``jobs`` (see :func:`run_job`) one per worker (``serial``, ``process`` or ``ray``, the
    pools of :func:`optimizers.backends.make_pool`); returns their records in the order of ``jobs``."""
    records: list[dict[str, Any] | None] = [None] * len(jobs)
    indexed = list(enumerate(jobs))
    if backend == "serial" or len(jobs) <= 1:
        make_pool(backend, workers, address, check_only=True)
        for i, job in indexed:
            records[i] = run_job(job)
            if on_done:
                on_done(records[i])
        return records  # type: ignore[return-value]
    pool, _ = make_pool(backend, min(workers or os.cpu_count() or 1, len(jobs)), address, one_thread=True)
    try:
        for i, record in pool.imap_unordered(_indexed_job, indexed):
            records[i] = record
            if on_done:
                on_done(record)
    finally:
        pool.close()
        pool.join()
    return records  # type: ignore[return-value]


def _indexed_job(item: tuple[int, dict[str, Any]]) -> tuple[int, dict[str, Any]]:
    i, job = item
    return i, run_job(job)
