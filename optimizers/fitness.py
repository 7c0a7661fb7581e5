"""Fitness of CPG genomes: the relative error of oscillator outputs against a reference gait.

Shared by every optimiser (GA, CMA-ES). The reference is folded onto its period (the
mean cycle of the recording's full cycles) and sampled on the CPG's time grid over the
fit window; an optional time shift of the reference makes the fit phase-invariant (the
best shift is searched once, in stage 1, and then kept).
"""

from __future__ import annotations

import hashlib
import pickle
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env import paper
from nao_cpg_env.cpg import DEFAULT_DT
from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.metrics import overall, relative_error, relative_error_shifted

#: Objective given to genomes whose CPG diverged or produced non-finite outputs.
DIVERGED_ERROR: float = np.inf


def detect_period(time: ArrayLike, angles: ArrayLike, min_period: float = 0.5) -> float:
    """Period of a multi-joint recording from the summed, mean-removed autocorrelation: the
    earliest peak (after the autocorrelation first turns negative, and longer than
    ``min_period`` s) within 10 % of the highest one, refined by a parabola. Recordings must
    hold at least two periods."""
    t = np.asarray(time, dtype=float)
    y = np.asarray(angles, dtype=float)
    if t.ndim != 1 or y.ndim != 2 or y.shape[0] != t.size or t.size < 8:
        raise ValueError(f"need time (T,) and angles (T, joints) with T >= 8, got {t.shape} and {y.shape}")
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1], dt)
    y = np.stack([np.interp(grid, t, col) for col in y.T], axis=1)
    y = y - y.mean(axis=0)
    n = grid.size
    spec = np.fft.rfft(y, n=2 * n, axis=0)
    ac = np.fft.irfft(np.abs(spec) ** 2, n=2 * n, axis=0)[:n].sum(axis=1)
    ac = ac / np.maximum(n - np.arange(n), 1)  # unbiased
    if not ac[0] > 0:
        raise ValueError("recording is constant: no period to detect")
    hi = n // 2
    negative = np.flatnonzero(ac[:hi] < 0)
    lo = max(int(np.ceil(min_period / dt)), int(negative[0]) if negative.size else hi)
    peaks = [k for k in range(lo, hi - 1) if ac[k] >= ac[k - 1] and ac[k] > ac[k + 1]]
    if not peaks:
        raise ValueError(f"recording of {t[-1] - t[0]:.2f} s shows no period above {min_period} s (needs two cycles)")
    top = max(ac[k] for k in peaks)
    if top <= 0.1 * ac[0]:
        raise ValueError("recording is not periodic: its autocorrelation has no clear peak")
    k = next(k for k in peaks if ac[k] >= 0.9 * top)
    return _refine_period(grid, y, k * dt, dt)


def _refine_period(t: NDArray[np.float64], y: NDArray[np.float64], guess: float, dt: float) -> float:
    """The period within one sample of ``guess`` that best matches the recording with itself
    delayed by one period (sub-sample, by interpolation); a period error would otherwise grow
    into a phase error wherever the folded cycle is extrapolated."""
    from scipy.optimize import minimize_scalar

    late = t >= t[0] + guess + dt

    def mismatch(period: float) -> float:
        delayed = np.stack([np.interp(t[late] - period, t, col) for col in y.T], axis=1)
        return float(np.mean((y[late] - delayed) ** 2))

    res = minimize_scalar(mismatch, bounds=(guess - dt, guess + dt), method="bounded", options={"xatol": 1e-7})
    steps = res.x / dt
    # a period within 1e-4 samples of a whole number of samples is that number (solver tolerance)
    return float(round(steps) * dt) if abs(steps - round(steps)) < 1e-4 else float(res.x)


@dataclass(frozen=True)
class PeriodicReference:
    """One mean cycle of a reference gait for the CPG joints, evaluable at any time."""

    period: float
    phase_time: NDArray[np.float64]  # (N,) times in [t_end - period, t_end)
    cycle: NDArray[np.float64]  # (N, 8) angles, CPG_JOINTS order
    joint_names: tuple[str, ...] = CPG_JOINTS

    @classmethod
    def from_recording(cls, time: ArrayLike, angles: ArrayLike, joint_names, period: float | None = None) -> "PeriodicReference":
        """Fold a recording ``(T,)``, ``(T, J)`` onto ``period`` (detected if None): the mean of its
        full cycles counted back from its end (the first dropped as a transient when there are >= 3)."""
        t = np.asarray(time, dtype=float)
        y = np.asarray(angles, dtype=float)
        names = tuple(joint_names)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("reference time must be a 1-D, strictly increasing array")
        if y.shape != (t.size, len(names)):
            raise ValueError(f"reference angles have shape {y.shape}, expected ({t.size}, {len(names)}) for its {len(names)} joint names")
        missing = [j for j in CPG_JOINTS if j not in names]
        if missing:
            raise ValueError(f"reference lacks the CPG joint(s) {missing}; it has {list(names)}")
        y = y[:, [names.index(j) for j in CPG_JOINTS]]
        if not np.isfinite(y).all():
            row = int(np.flatnonzero(~np.isfinite(y).all(axis=1))[0])
            raise ValueError(f"reference has a non-finite angle at row {row} (t = {t[row]:.3f} s)")
        if period is None:
            period = detect_period(t, y)
        period = float(period)
        n_cycles = int(np.floor((t[-1] - t[0]) / period + 1e-9))
        if not np.isfinite(period) or period <= 0 or n_cycles < 1:
            raise ValueError(f"reference of {t[-1] - t[0]:.3f} s does not hold one full period of {period} s")
        dt = float(np.median(np.diff(t)))
        n = max(int(round(period / dt)), 8)
        start = t[-1] - period
        phase_time = start + np.arange(n) * (period / n)
        use = n_cycles - 1 if n_cycles >= 3 else n_cycles
        total = np.zeros((n, y.shape[1]))
        for c in range(use):  # a running sum: memory of one cycle, whatever the recording's length
            total += np.stack([np.interp(phase_time - c * period, t, col) for col in y.T], axis=1)
        return cls(period, phase_time, total / use)

    def at(self, times: ArrayLike) -> NDArray[np.float64]:
        """Angles ``(T, 8)`` at ``times`` (periodic extension of the mean cycle)."""
        t = np.asarray(times, dtype=float)
        phase = np.mod(t - self.phase_time[0], self.period)
        grid = np.append(self.phase_time - self.phase_time[0], self.period)
        cyc = np.vstack([self.cycle, self.cycle[:1]])
        return np.stack([np.interp(phase, grid, cyc[:, j]) for j in range(cyc.shape[1])], axis=1)


def load_periodic_reference(reference: str, period: float | None = None, *,
                            allow_out_of_range: bool = False) -> PeriodicReference:
    """A reference through :func:`nao_cpg_env.reference.load_reference` (a shipped gait name or
    a CSV such as a NAO log; its plausibility checks apply), folded onto ``period``: given, else
    the shipped gait's own (its parameter file), else detected from the recording
    (:func:`detect_period`, checked against the plausible range too)."""
    from pathlib import Path

    from nao_cpg_env.reference import load_reference
    from nao_cpg_env.paper import GAITS
    from nao_cpg_env.reference import check_period

    text = str(reference)
    shipped = text.split("_")[0] in GAITS and "/" not in text and not text.endswith(".csv") \
        and not Path(text).exists()
    ref = load_reference(reference, period=period, allow_out_of_range=allow_out_of_range)
    if period is None and not shipped:
        names = list(ref.joint_names)
        cols = [names.index(j) for j in CPG_JOINTS]
        period = check_period(detect_period(ref.time, ref.angles[:, cols]), f"{text} (detected)")
    elif period is None:
        period = ref.period
    return PeriodicReference.from_recording(ref.time, ref.angles, ref.joint_names, period)


@dataclass(frozen=True)
class FitWindow:
    """The samples of the CPG time grid inside the fit window, and the reference there."""

    dt: float
    duration: float
    mask: NDArray[np.bool_]  # over the simulated time grid
    times: NDArray[np.float64]
    reference: PeriodicReference

    @cached_property
    def rows(self) -> slice:
        """The window's samples as a slice of the time grid (the mask is one contiguous run)."""
        idx = np.flatnonzero(self.mask)
        return slice(int(idx[0]), int(idx[-1]) + 1)

    @classmethod
    def build(cls, net, reference: PeriodicReference, window: tuple[float, float] = paper.FIT_WINDOW, dt: float = DEFAULT_DT) -> "FitWindow":
        t0, t1 = map(float, window)
        if not 0.0 <= t0 < t1:
            raise ValueError(f"fit window must satisfy 0 <= start < end, got {window}")
        grid = np.asarray(net.times(t1, dt), dtype=float)
        mask = (grid >= t0 - 1e-9) & (grid <= t1 + 1e-9)
        if mask.sum() < 2:
            raise ValueError(f"fit window {window} holds fewer than 2 samples at dt = {dt}")
        return cls(float(dt), t1, mask, grid[mask], reference)

    def target(self, shift: float = 0.0, joints: ArrayLike | None = None) -> NDArray[np.float64]:
        """Reference ``(T, J)`` delayed by ``shift`` seconds, columns ``joints`` (indices into CPG_JOINTS)."""
        ref = self.reference.at(self.times - shift)
        return ref if joints is None else ref[:, np.asarray(joints)]

    def shift_candidates(self) -> NDArray[np.float64]:
        """Candidate delays for the phase-invariant fit: one per time step over one period."""
        n = max(int(round(self.reference.period / self.dt)), 1)
        return np.arange(n) * (self.reference.period / n)


_SIMULATORS: dict[str, Any] = {}


class CPGObjective:
    """Objective of some genes of a CPG genome: the mean relative error of the driven joints.

    ``genes`` are the free gene indices (into the full genome); the others keep ``base_genome``.
    With ``stage`` k the network simulates only stage k's oscillators (``net.stage_simulator``,
    hip-pitch outputs precomputed once); with ``stage=None`` it simulates the whole network.
    ``joints`` are the scored joint indices (into CPG_JOINTS): those of stage k by default, all 8
    otherwise. ``shift`` delays the reference (seconds); ``search_shift=True`` scores each genome
    at its own best shift instead (the phase-invariant stage 1). Picklable: workers rebuild the
    simulator once per objective.
    """

    def __init__(self, net, window: FitWindow, genes: ArrayLike, base_genome: ArrayLike, *,
                 stage: int | None = None, joints: ArrayLike | None = None,
                 shift: float = 0.0, search_shift: bool = False):
        self.net, self.window, self.stage = net, window, stage
        self.genes = np.asarray(genes, dtype=np.intp)
        self.base_genome = np.asarray(base_genome, dtype=float).copy()
        if self.base_genome.shape != (net.n_genes,):
            raise ValueError(f"base genome has {self.base_genome.size} genes, the network {net.n_genes}")
        if stage is not None:
            stage_genes = np.asarray(net.stage_genes(stage), dtype=np.intp)
            extra = np.setdiff1d(self.genes, stage_genes)
            if extra.size:
                raise ValueError(f"genes {[net.gene_names[i] for i in extra]} are not in stage {stage}")
            self._stage_genes = stage_genes
            self._free_in_stage = np.searchsorted(stage_genes, self.genes) if np.all(np.diff(stage_genes) > 0) else \
                np.array([int(np.flatnonzero(stage_genes == g)[0]) for g in self.genes])
            self._sim_joints = np.asarray(net.stage_joints(stage), dtype=np.intp)
        else:
            self._sim_joints = np.arange(len(net.joint_names))
        self.joints = self._sim_joints if joints is None else np.asarray(joints, dtype=np.intp)
        self._columns = np.array([int(np.flatnonzero(self._sim_joints == j)[0]) for j in self.joints])
        self.shift, self.search_shift = float(shift), bool(search_shift)
        self._target = window.target(self.shift, self.joints)
        if self.search_shift:
            self.shifts = window.shift_candidates()
            steps = self.shifts[1] / window.dt if self.shifts.size > 1 else 1.0
            if abs(steps - 1.0) < 1e-9:  # period a whole number of steps: circular correlation
                n = self.shifts.size
                cycle = window.reference.at(window.times[0] + window.dt * np.arange(n))[:, self.joints]
                self._cycle_fft = np.conj(np.fft.rfft(cycle.T, axis=-1))  # (J, n//2+1)
                counts = np.bincount(np.arange(window.times.size) % n, minlength=n).astype(float)
                ref_sq = np.fft.irfft(np.fft.rfft(counts)[None, :] * np.conj(np.fft.rfft(cycle.T**2, axis=-1)), n=n, axis=-1)
                self._ref_sq = ref_sq  # (J, n): ||reference delayed by m dt||^2 over the window
                self._inv_ref_norm = 1.0 / np.sqrt(np.maximum(ref_sq, 1e-24))
                self._targets = None
            else:
                self._targets = np.stack([window.target(s, self.joints) for s in self.shifts])
        self.key = hashlib.sha1(pickle.dumps((repr(net), tuple(net.gene_names), stage, self.base_genome.tobytes(),
                                              window.duration, window.dt))).hexdigest()

    def __getstate__(self):
        return dict(self.__dict__)

    @property
    def lower(self) -> NDArray[np.float64]:
        return np.asarray(self.net.lower, dtype=float)[self.genes]

    @property
    def upper(self) -> NDArray[np.float64]:
        return np.asarray(self.net.upper, dtype=float)[self.genes]

    @property
    def gene_names(self) -> tuple[str, ...]:
        return tuple(self.net.gene_names[i] for i in self.genes)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.net.joint_names[j] for j in self.joints)

    def full_genomes(self, values: ArrayLike) -> NDArray[np.float64]:
        """Full genomes ``(P, n_genes)`` with ``values`` ``(P, len(genes))`` in the free genes."""
        vals = np.atleast_2d(np.asarray(values, dtype=float))
        if vals.shape[1] != self.genes.size:
            raise ValueError(f"values have {vals.shape[1]} columns, expected {self.genes.size} genes")
        out = np.tile(self.base_genome, (vals.shape[0], 1))
        out[:, self.genes] = vals
        return out

    def outputs(self, values: ArrayLike) -> NDArray[np.float64]:
        """Scored-joint outputs ``(P, T_window, J)``; NaN rows where the CPG diverged."""
        vals = np.atleast_2d(np.asarray(values, dtype=float))
        if self.stage is None:
            y, _ = self.net.simulate(self.full_genomes(vals), self.window.duration, dt=self.window.dt, return_status=True)
        else:
            sim = _SIMULATORS.get(self.key)
            if sim is None:
                _SIMULATORS.clear()
                sim = _SIMULATORS[self.key] = self.net.stage_simulator(self.stage, self.base_genome, self.window.duration, dt=self.window.dt)
            stage_vals = np.tile(self.base_genome[self._stage_genes], (vals.shape[0], 1))
            stage_vals[:, self._free_in_stage] = vals
            y, _ = sim(stage_vals, return_status=True)
        return np.asarray(y, dtype=float)[:, self.window.rows, self._columns]

    def per_joint(self, values: ArrayLike, shift: float | None = None) -> NDArray[np.float64]:
        """Relative error per scored joint ``(P, J)`` at ``shift`` (default: the objective's)."""
        y = self.outputs(values)
        target = self._target if shift is None else self.window.target(shift, self.joints)
        err = relative_error(y, target)
        return np.where(np.isfinite(err), err, DIVERGED_ERROR)

    def best_shifts(self, values: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(best shift ``(P,)``, its mean error ``(P,)``) over the candidate shifts."""
        if not self.search_shift:
            raise ValueError("this objective was built without search_shift=True")
        y = self.outputs(values)
        if self._targets is None:
            err = overall(self._periodic_shift_errors(y))
        else:
            err = overall(relative_error_shifted(y, self._targets))  # (P, S)
        err = np.where(np.isfinite(err), err, DIVERGED_ERROR)
        best = np.argmin(err, axis=1)
        return self.shifts[best], err[np.arange(err.shape[0]), best]

    def _periodic_shift_errors(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """:func:`relative_error_shifted` for delays ``m dt`` of a reference with period ``n dt``:
        the cross term is a circular correlation of the outputs folded modulo ``n`` with one cycle."""
        n = self.shifts.size
        p, t, j = y.shape
        out = np.full((p, n, j), np.inf)
        ok = np.isfinite(y).all(axis=(1, 2))
        yt = np.ascontiguousarray(y[ok].transpose(0, 2, 1))  # (P, J, T)
        folded = np.zeros(yt.shape[:2] + (n,))
        for start in range(0, t, n):
            chunk = yt[:, :, start : start + n]
            folded[:, :, : chunk.shape[2]] += chunk
        cross = np.fft.irfft(np.fft.rfft(folded, axis=-1) * self._cycle_fft, n=n, axis=-1)  # (P, J, n)
        y2 = np.einsum("pjt,pjt->pj", yt, yt)[:, :, None]
        sq = np.maximum(y2 - 2.0 * cross + self._ref_sq, 0.0)
        out[ok] = (np.sqrt(sq) * self._inv_ref_norm).transpose(0, 2, 1)
        return out

    def __call__(self, values: ArrayLike) -> NDArray[np.float64]:
        if self.search_shift:
            return self.best_shifts(values)[1]
        return np.asarray(overall(self.per_joint(values)), dtype=float).reshape(-1)

