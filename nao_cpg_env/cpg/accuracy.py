"""How close the default integration is to the Matsuoka ODE: relative output error against a
converged Heun integration (``reference_substeps`` per output step), per genome.

The error of a genome is the largest over joints of ``||y - y_ref|| / ||y_ref||`` over a late
window (10-60 s by default), both sampled at the same times (no phase alignment: a period
error shows up as a growing phase error, as it does on the robot).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.cpg.network import DEFAULT_DT, CPGNetwork

#: Heun substeps per 10 ms output step of the converged reference (step 1e-4 s).
REFERENCE_SUBSTEPS: int = 100
#: Simulated time and scored window of the study, seconds.
DURATION: float = 60.0
WINDOW: tuple[float, float] = (10.0, 60.0)


def output_error(y: NDArray[np.float64], y_ref: NDArray[np.float64], times: NDArray[np.float64],
                 window: tuple[float, float] = WINDOW) -> NDArray[np.float64]:
    """Largest per-joint relative error ``(P,)`` of ``y`` against ``y_ref`` (both ``(P, T, J)``) over ``window``."""
    m = (times >= window[0] - 1e-9) & (times <= window[1] + 1e-9)
    a, b = y[:, m], y_ref[:, m]
    num = np.sqrt(np.sum((a - b) ** 2, axis=1))
    den = np.maximum(np.sqrt(np.sum(b**2, axis=1)), 1e-12)
    err = np.max(num / den, axis=1)
    return np.where(np.isfinite(err), err, np.inf)


def sample_genomes(net: CPGNetwork, n: int, seed: int = 0, duration: float = DURATION,
                   dt: float = DEFAULT_DT, batch: int = 512, max_draws: int = 200_000) -> NDArray[np.float64]:
    """``n`` genomes drawn uniformly inside the gene bounds (``numpy.random.default_rng(seed)``),
    keeping, in draw order, those that do not diverge over ``duration`` at the reference integration."""
    rng = np.random.default_rng(seed)
    kept: list[NDArray[np.float64]] = []
    drawn = 0
    while sum(k.shape[0] for k in kept) < n:
        if drawn >= max_draws:
            raise RuntimeError(f"only {sum(k.shape[0] for k in kept)} of {drawn} drawn genomes do not diverge")
        g = net.lower + rng.random((batch, net.n_genes)) * (net.upper - net.lower)
        drawn += batch
        _, div = net.simulate(g, duration, dt=dt, substeps=REFERENCE_SUBSTEPS, return_status=True)
        kept.append(g[~div])
    return np.concatenate(kept)[:n]


def tau1_family(net: CPGNetwork, tau1: float, n: int, seed: int = 0) -> NDArray[np.float64]:
    """Uniform in-bounds genomes with every ``tau1`` gene set to ``tau1`` and every weight ``W >= 0``
    (inhibition only: such networks rarely diverge)."""
    rng = np.random.default_rng(seed)
    g = net.lower + rng.random((n, net.n_genes)) * (net.upper - net.lower)
    for j, gene in enumerate(net.genes):
        if gene.kind == "inhibition":
            g[:, j] = np.abs(g[:, j])
        elif gene.kind == "internal" and gene.param == "tau1":
            g[:, j] = tau1
    return g


def integration_errors(net: CPGNetwork, genomes: ArrayLike, substeps: Sequence = ("auto", 1),
                       duration: float = DURATION, window: tuple[float, float] = WINDOW,
                       dt: float = DEFAULT_DT, reference_substeps: int = REFERENCE_SUBSTEPS) -> dict:
    """Per-genome errors of each ``substeps`` setting against ``reference_substeps``, plus the
    reference's own convergence (against twice its substeps) and each genome's auto substeps."""
    g = np.atleast_2d(np.asarray(genomes, dtype=float))
    times = net.times(duration, dt)
    y_ref, div_ref = net.simulate(g, duration, dt=dt, substeps=reference_substeps, return_status=True)
    out: dict = {"n": int(g.shape[0]), "diverged_reference": int(div_ref.sum()),
                 "auto_substeps": net.substeps(g, dt).tolist(), "errors": {}}
    for s in substeps:
        y, _ = net.simulate(g, duration, dt=dt, substeps=s, return_status=True)
        out["errors"][str(s)] = output_error(y, y_ref, times, window).tolist()
    half = max(reference_substeps // 2, 1)
    y_half, _ = net.simulate(g, duration, dt=dt, substeps=half, return_status=True)
    out["reference_vs_half_step"] = output_error(y_half, y_ref, times, window).tolist()
    return out


def summarise(errors: Sequence[float]) -> dict:
    """Median, 95th percentile, max and the share at or below 1 % of a list of errors."""
    e = np.asarray(errors, dtype=float)
    if e.size == 0:
        return {"n": 0}
    return {"n": int(e.size), "median": float(np.median(e)), "p95": float(np.percentile(e, 95)),
            "max": float(np.max(e)), "share_le_1pct": float(np.mean(e <= 0.01))}
