"""Figures of budget-matched runs: convergence bands per stage, and a sweep's final errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from nao_cpg_env import paper

from .results import save_figure
from .staging import N_STAGES


def band(runs: Sequence[dict[str, Any]], k: int, grid: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """(q25, median, q75) over runs of stage ``k``'s (0-based) best error on ``grid`` (a step
    function: the value after the last batch at or before each grid point; NaN before any)."""
    rows = []
    for r in runs:
        c = r["curves"][k]
        e, v = np.asarray(c["evaluations"], dtype=float), np.asarray(c["error"], dtype=float)
        row = np.full(grid.size, np.nan)
        if e.size:
            idx = np.searchsorted(e, grid, side="right") - 1
            ok = idx >= 0
            row[ok] = v[idx[ok]]
        rows.append(row)
    a = np.asarray(rows)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            q = np.nanpercentile(np.where(np.isfinite(a), a, np.nan), [25, 50, 75], axis=0) if a.size else np.full((3, grid.size), np.nan)
    return q[0], q[1], q[2]


def plot_convergence_bands(path: Path, records: Sequence[dict[str, Any]], title: str,
                     thresholds: Sequence[float] = paper.STAGE_ERRORS) -> None:
    """Five panels (one per stage) of the best error against evaluations, median line and
    interquartile band per optimizer, the paper's error dashed; a sixth with the final errors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    groups: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault(r["label"], []).append(r)
    budget = max(r["budget"] for r in records)
    grid = np.linspace(0, budget, 400)
    fig, axes = plt.subplots(2, 3, figsize=(14, 8))
    for k in range(N_STAGES):
        ax = axes.flat[k]
        for c, (label, runs) in enumerate(groups.items()):
            lo, med, hi = band(runs, k, grid)
            ok = np.isfinite(med)
            ax.plot(grid[ok], 100 * med[ok], color=f"C{c}", lw=1.5, label=label,
                    ls="--" if runs[0]["plan"] == "joint" else "-")
            ax.fill_between(grid[ok], 100 * lo[ok], 100 * hi[ok], color=f"C{c}", alpha=0.18, lw=0)
        ax.axhline(100 * thresholds[k], color="k", ls=":", lw=1, label="paper")
        ax.set_yscale("log")
        ax.set_title(f"stage {k + 1}: {paper.STAGE_NAMES[k]}", fontsize=10)
        ax.set_xlabel("evaluations (whole run)")
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_thousands))
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(5))
        ax.set_ylabel("best relative error (%)")
        ax.grid(alpha=0.3, which="both")
    axes.flat[0].legend(fontsize=7)
    ax = axes.flat[5]
    labels = list(groups)
    ax.boxplot([[100 * r["final_error"] for r in groups[l]] for l in labels])
    ax.set_xticks(range(1, len(labels) + 1), labels)
    ax.set_yscale("log")
    ax.set_ylabel("final error, mean of 8 joints (%)")
    ax.set_title("final whole-network error", fontsize=10)
    ax.tick_params(axis="x", labelrotation=30, labelsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _thousands(x: float, _pos=None) -> str:
    return f"{x / 1000:g}k" if abs(x) >= 1000 else f"{x:g}"


def plot_sweep(path: Path, records: Sequence[dict[str, Any]], title: str) -> None:
    """Final error per settings point: every seed as a dot, the median as a bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[float]] = {}
    for r in records:
        groups.setdefault(r["label"], []).append(100 * r["final_error"])
    labels = list(groups)
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(labels) + 1.6))
    for i, label in enumerate(labels):
        v = np.asarray(groups[label])
        ax.barh(i, np.median(v), color="C0", alpha=0.35)
        ax.plot(v, np.full(v.size, i), "o", color="C0", ms=4)
    ax.set_yticks(range(len(labels)), labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("final error, mean of 8 joints (%)  [bar: median over seeds, dots: seeds]")
    ax.grid(alpha=0.3, which="both", axis="x")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
