"""Budget-matched optimizer runs as jobs: one run per (optimizer, seed), spread over workers.

Every run goes through :func:`optimizers.protocol.run_protocol` (same reference, fitness,
staging, phase handling and result schema); only the registered optimizer differs. A run's
total budget is split equally over the stages of its plan (five for ``staged``, one for
``joint``), so staged and joint runs spend the same number of evaluations. An optimizer name
is a registered one, with ``-joint`` for the unstaged plan (:func:`optimizers.registry.split_plan`).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from nao_cpg_env.fit import CYCLE_OBJECTIVE_VERSION

from . import registry
from .backends import make_pool
from .staging import N_STAGES
from .tracing import TracedStageOptimizer, TracingBackend, stage_curves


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


#: A finished job's record, beside its result.json; ``compare --resume`` reuses it.
RECORD_NAME = "record.json"
#: Job keys that do not change a run's result.
_JOB_CONTROL_KEYS = ("resume", "overwrite", "figures", "out")


def objective_keys(objective: str = "window", period_fit: str = "term") -> dict[str, str]:
    """The job keys of a fit objective (:class:`optimizers.protocol.RunConfig`'s ``objective`` and
    ``period_fit``), left out at their defaults so that jobs made before them keep their identity;
    ``ValueError`` for a pair the protocol refuses."""
    from .protocol import RunConfig

    RunConfig(objective=objective, period_fit=period_fit)  # validates
    keys = {"objective": objective, "cycle_objective_version": CYCLE_OBJECTIVE_VERSION} if objective != "window" else {}
    if period_fit != "term":
        keys["period_fit"] = period_fit
    return keys


def job_identity(job: dict[str, Any]) -> dict[str, Any]:
    """What determines a job's record (JSON-normalised, for comparing with a saved one)."""
    return json.loads(json.dumps({k: v for k, v in job.items() if k not in _JOB_CONTROL_KEYS}, default=str))


def finished_record(job: dict[str, Any]) -> dict[str, Any] | None:
    """The saved record of ``job`` when its folder holds one made by the same job, else None."""
    path = Path(job["out"]) / RECORD_NAME
    if not path.is_file():
        return None
    try:
        saved = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return saved.get("record") if isinstance(saved, dict) and saved.get("job") == job_identity(job) else None


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """One run: ``job`` has ``optimizer``, ``seed``, ``gait``, ``evaluations`` (total), ``out``
    and optionally ``fitness``, ``phase``, ``reference``, ``period``, ``objective``, ``period_fit``, ``overrides`` (settings),
    ``label`` (a name for sweeps), ``resume`` / ``overwrite`` (see :func:`run_protocol`).
    Returns the run's figures and stage curves, also saved as ``out/record.json``. Every
    evaluation an optimizer counts is one simulation (no duplicate cache), as for the others.

    With ``resume``: a job whose folder holds its record is not run again; one with a
    checkpoint continues from it (the convergence trace travels inside the checkpoint, so the
    record equals an uninterrupted run's); one with neither starts afresh."""
    from .checkpoint import CHECKPOINT_NAME
    from .protocol import RunConfig, network_for, run_protocol
    from .results import write_json

    out = Path(job["out"])
    resume = bool(job.get("resume", False))
    if resume:
        done = finished_record(job)
        if done is not None:
            return done
    base, plan, settings = job_settings(job["optimizer"], int(job["evaluations"]), job.get("overrides"))
    cfg = RunConfig(gait=job["gait"], reference=job.get("reference"), period=job.get("period"), seed=int(job["seed"]),
                    plan=plan, phase=job.get("phase", "free"), fitness=job.get("fitness", "fit"), settings=settings,
                    allow_out_of_range=bool(job.get("allow_out_of_range", False)),
                    objective=job.get("objective", "window"), period_fit=job.get("period_fit", "term"))
    tracers: list[TracingBackend] = []

    def optimizer(backend):
        tracer = TracingBackend(backend)
        tracers.append(tracer)
        optimizer = registry.create(base, settings, tracer, progress=False)
        optimizer.dedup = False
        return TracedStageOptimizer(optimizer, tracer)

    continuing = resume and (out / CHECKPOINT_NAME).is_file()
    figures = bool(job.get("figures", False))
    t0 = time.perf_counter()
    result = run_protocol(cfg, out, resume=continuing, overwrite=bool(job.get("overwrite", False)) or resume,
                          backend="serial", progress=False, figures=figures, optimizer=optimizer)
    if continuing and not (tracers and tracers[-1].segments):
        # the checkpoint was the finished run's (no stage left to carry the trace): run it again
        tracers.clear()
        result = run_protocol(cfg, out, overwrite=True, backend="serial", progress=False, figures=figures,
                              optimizer=optimizer)
    seconds = time.perf_counter() - t0
    net = network_for(job["gait"])
    stage_joints = [tuple(int(j) for j in net.stage_joints(k)) for k in range(1, N_STAGES + 1)]
    per_joint = result["relative_error_full_network"]
    names = list(net.joint_names)
    stage_errors = [float(np.mean([per_joint[names[j]] for j in joints])) for joints in stage_joints]
    record = {
        "optimizer": job["optimizer"], "label": job.get("label", job["optimizer"]), "seed": int(job["seed"]),
        "plan": plan, "settings": settings.to_dict(), "evaluations": int(result["evaluations"]),
        "budget": int(job["evaluations"]), "seconds": seconds, "final_error": float(result["relative_error_mean"]),
        "stage_errors": stage_errors, "curves": stage_curves(tracers[-1].trace() if tracers else [], stage_joints),
        "out": str(job["out"]),
        # both objectives of the final genome (docs/fit.md): window error, orbit error, period, settled
        "fit": {k: result["fit"].get(k) for k in ("window_error", "orbit_error", "period", "settled")},
        "objective": result["objective"], "period_fit": cfg.period_fit,
    }
    if "point" in job:
        record["point"] = job["point"]
    write_json(out / RECORD_NAME, {"job": job_identity(job), "record": record})
    return json.loads(json.dumps(record))  # as a resumed job returns it (JSON types)


class JobsInterrupted(Exception):
    """:func:`run_jobs` stopped before every job finished (a signal, or a worker that died):
    ``records`` holds the finished jobs' records (None for the others), in the order of the
    jobs; ``signum`` the signal (None when a worker died). Every run in flight checkpointed
    its last completed step, so rerunning the same jobs with ``resume`` continues them."""

    def __init__(self, records: list, signum: int | None, reason: str = ""):
        import signal as _signal

        done = sum(r is not None for r in records)
        why = reason or (f"stopped by signal {_signal.Signals(signum).name}" if signum else "stopped")
        super().__init__(f"{why}; {done} of {len(records)} runs finished")
        self.records, self.signum, self.reason = records, signum, reason

    def __reduce__(self):
        return (type(self), (self.records, self.signum, self.reason))


def _stop_requested(event) -> int | None:
    import signal

    return signal.SIGINT if event.is_set() else None


def _job_worker_init(stop_event) -> None:
    """A job worker: one numba thread, SIGINT ignored (the terminal's Ctrl-C reaches every
    process of the group: the parent alone decides) and the parent's ``stop_event`` checked
    after every step of a run (:attr:`optimizers.checkpoint.StopOnSignal.external`)."""
    import functools
    import signal

    from .backends import worker_init
    from .checkpoint import StopOnSignal

    worker_init(one_thread=True)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    StopOnSignal.external = functools.partial(_stop_requested, stop_event)


class _ParentSignals:
    """SIGINT / SIGTERM in the coordinating process: the first calls ``on_first`` (ask the
    workers to stop after their current step), the second ``on_second`` and raises
    ``KeyboardInterrupt`` (quit at once)."""

    def __init__(self, on_first: Callable[[int], None], on_second: Callable[[], None]):
        import signal

        self.on_first, self.on_second = on_first, on_second
        self.signals = (signal.SIGINT, signal.SIGTERM)
        self.requested: int | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum, frame) -> None:
        import sys

        if self.requested is None:
            self.requested = signum
            print("\nstopping: every running run saves its last step and stops (Ctrl-C again to quit at once)",
                  file=sys.stderr, flush=True)
            self.on_first(signum)
            return
        self.on_second()
        raise KeyboardInterrupt

    def __enter__(self) -> "_ParentSignals":
        import signal

        for s in self.signals:
            try:
                self._previous[s] = signal.signal(s, self._handle)
            except ValueError:  # not the main thread
                pass
        return self

    def __exit__(self, *exc) -> None:
        import signal

        for s, prev in self._previous.items():
            signal.signal(s, prev)
        self._previous.clear()


def run_jobs(jobs: Sequence[dict[str, Any]], backend: str = "process", workers: int | None = None,
             address: str | None = None, on_done: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run ``jobs`` (see :func:`run_job`) one per worker (``serial``, ``process`` or ``ray``);
    returns their records in the order of ``jobs``.

    Interrupts: the first SIGINT / SIGTERM stops every running job after its current step
    (each saves its checkpoint), starts no new one and raises :class:`JobsInterrupted` with the
    finished records; a second one quits at once (workers killed). A worker process that dies
    (killed, out of memory) raises :class:`JobsInterrupted` too, instead of waiting forever."""
    make_pool(backend, workers, address, check_only=True)
    records: list[dict[str, Any] | None] = [None] * len(jobs)
    indexed = list(enumerate(jobs))

    def finish(i: int, record: dict[str, Any]) -> None:
        records[i] = record
        if on_done:
            on_done(record)

    if backend == "serial" or len(jobs) <= 1:
        from .checkpoint import Interrupted

        for i, job in indexed:
            try:  # the run's own StopOnSignal stops it after its current step
                finish(i, run_job(job))
            except Interrupted as exc:
                raise JobsInterrupted(records, exc.signum) from None
        return records  # type: ignore[return-value]
    n = min(workers or os.cpu_count() or 1, len(jobs))
    if backend == "process":
        _run_process_jobs(indexed, n, finish, records)
    else:
        _run_ray_jobs(indexed, n, address, finish, records)
    return records  # type: ignore[return-value]


def _run_process_jobs(indexed, n: int, finish, records) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")  # as make_pool: forking a running numba thread pool can deadlock
    stop_event = ctx.Event()
    # not a multiprocessing.Pool: its result thread waits for ever when a worker dies or a
    # result cannot be unpickled; an executor reports a dead worker (BrokenProcessPool)
    pool = ProcessPoolExecutor(n, mp_context=ctx, initializer=_job_worker_init, initargs=(stop_event,))

    def kill_workers() -> None:
        for p in list((getattr(pool, "_processes", None) or {}).values()):
            try:
                p.kill()
            except Exception:  # already gone
                pass

    clean = False
    try:
        with _ParentSignals(lambda signum: stop_event.set(), kill_workers) as parent:
            futures = {pool.submit(_indexed_job, item): item[0] for item in indexed}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                for future in done:
                    try:
                        i, record = future.result()
                    except BrokenProcessPool:
                        stop_event.set()
                        raise JobsInterrupted(records, None, "a worker process died (killed, or out of memory?) "
                                              "while running a job") from None
                    if record is not None:
                        finish(i, record)
            clean = True  # every job answered (finished, or stopped after its step)
            if parent.requested is not None:
                raise JobsInterrupted(records, parent.requested)
    finally:
        if clean:
            pool.shutdown(wait=True)
        else:  # a second signal, or a dead worker: do not wait for anything
            stop_event.set()
            kill_workers()
            pool.shutdown(wait=False, cancel_futures=True)


def _run_ray_jobs(indexed, n: int, address, finish, records) -> None:
    pool, _ = make_pool("ray", n, address, one_thread=True)
    try:
        # Ray workers cannot be asked to stop after a step: the first signal terminates them
        # (each keeps the checkpoint of its last completed step)
        with _ParentSignals(_raise_interrupt, lambda: None) as parent:
            try:
                for i, record in pool.imap_unordered(_indexed_job, indexed):
                    if record is not None:
                        finish(i, record)
            except KeyboardInterrupt:
                pool.terminate()
                raise JobsInterrupted(records, parent.requested or 2) from None
    finally:
        pool.close()
        pool.join()


def _raise_interrupt(signum: int) -> None:
    raise KeyboardInterrupt


def _indexed_job(item: tuple[int, dict[str, Any]]) -> tuple[int, dict[str, Any] | None]:
    """(index, record), or (index, None) when the run stopped on the parent's request."""
    from .checkpoint import Interrupted, StopOnSignal

    i, job = item
    if StopOnSignal.external is not None and StopOnSignal.external() is not None:
        return i, None  # asked to stop before it started
    try:
        return i, run_job(job)
    except Interrupted:
        return i, None

