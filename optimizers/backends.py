"""Where objective evaluations run: in this process, a multiprocessing pool, or Ray.

A backend maps a picklable objective over row chunks of a population and concatenates
the results, so every backend returns exactly what the serial one does provided the
objective treats rows independently (the CPG simulators do).
"""

from __future__ import annotations

import os
import signal
from typing import Callable, Protocol

import numpy as np
from numpy.typing import NDArray

BACKENDS: tuple[str, ...] = ("serial", "process", "ray")


class Backend(Protocol):
    workers: int

    def map_rows(self, objective: Callable[[NDArray], NDArray], rows: NDArray) -> NDArray: ...

    def close(self) -> None: ...


class SerialBackend:
    """Evaluates in the calling process."""

    workers = 1

    def map_rows(self, objective, rows):
        return np.asarray(objective(rows))

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _apply(objective, rows):
    return np.asarray(objective(rows))


class PoolBackend:
    """Splits the rows into ``workers`` chunks and evaluates them on a ``Pool``-like object."""

    def __init__(self, pool, workers: int):
        self.pool, self.workers = pool, workers

    def map_rows(self, objective, rows):
        if rows.shape[0] == 0:
            return np.asarray(objective(rows))
        chunks = np.array_split(rows, min(self.workers, rows.shape[0]))
        parts = self.pool.starmap(_apply, [(objective, c) for c in chunks])
        return np.concatenate(parts, axis=0)

    def close(self) -> None:
        self.pool.close()
        self.pool.join()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is None:
            self.close()
        else:  # an error or a second Ctrl-C: do not wait for the workers' chunks
            self.pool.terminate()
            self.pool.join()


def worker_init(one_thread: bool = False) -> None:
    """Workers ignore SIGINT (the parent stops them); ``one_thread``: one numba thread per worker
    (a worker per core runs a whole job, no threads on top)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if one_thread:
        try:
            import numba

            numba.set_num_threads(1)
        except Exception:  # pragma: no cover - numba is a dependency
            pass


def make_pool(name: str, workers: int | None = None, address: str | None = None, *, one_thread: bool = False,
              check_only: bool = False):
    """The one worker-pool factory: ``(pool, n_workers)`` for ``process`` (multiprocessing) or ``ray``
    (``ray.util.multiprocessing.Pool``, a local Ray instance or the cluster at ``address``); workers
    ignore SIGINT. With ``check_only`` it only validates ``name`` and ``workers`` (returns None)."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if check_only or name == "serial":
        return None
    if name == "process":
        import multiprocessing as mp

        n = workers or os.cpu_count() or 1
        # "spawn", not "fork": forking a process whose numba thread pool is running can deadlock the
        # children; spawned workers import the package afresh (slower to start, never stuck)
        ctx = mp.get_context("spawn")
        return ctx.Pool(n, initializer=worker_init, initargs=(one_thread,)), n
    try:
        import ray
        from ray.util.multiprocessing import Pool as RayPool
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ValueError("backend 'ray' needs Ray: pip install 'nao-cpg[ray]'") from exc
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False,
                 num_cpus=workers if address is None else None, ignore_reinit_error=True)
    n = workers or int(ray.cluster_resources().get("CPU", 1))
    return RayPool(processes=n, initializer=worker_init, initargs=(one_thread,)), n


def make_backend(name: str = "serial", workers: int | None = None, address: str | None = None):
    """``serial`` (this process), or a :class:`PoolBackend` on :func:`make_pool`'s ``process`` or ``ray`` pool."""
    pool = make_pool(name, workers, address)
    if pool is None:
        return SerialBackend()
    return PoolBackend(*pool)
