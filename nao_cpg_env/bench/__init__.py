"""Benchmarks of the CPG, the model and the environments (run them from ``scripts/bench/``)."""

from __future__ import annotations

import os


def cpu_steal_seconds() -> float | None:
    """CPU time the hypervisor gave to other guests so far, summed over CPUs, s (Linux ``/proc/stat``;
    ``None`` elsewhere). Its rise over a timing says how much of the machine the timing did not get."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK") if fields[0] == "cpu" and len(fields) > 8 else None
    except (OSError, ValueError, IndexError):
        return None


def steal_report(before: float | None, wall_s: float) -> dict[str, float | None]:
    """``{"cpu_steal_s", "cpu_steal_fraction"}`` since ``before`` (:func:`cpu_steal_seconds`) over ``wall_s`` on all CPUs."""
    now = cpu_steal_seconds()
    if before is None or now is None or wall_s <= 0:
        return {"cpu_steal_s": None, "cpu_steal_fraction": None}
    return {"cpu_steal_s": now - before, "cpu_steal_fraction": (now - before) / (wall_s * (os.cpu_count() or 1))}
