"""The trajectory fit, defined once: reference cycle, fit windows, phase search and the two objectives.

Used by the environments (``fit_error`` of ``NaoCPG-v0``) and by every optimizer
(``optimizers.fitness.CPGObjective``), so that one genome gets one error. docs/fit.md defines
the objectives:

- ``"window"`` (the paper's): the mean over joints of the relative error
  ``||y - r|| / ||r||`` over :data:`nao_cpg_env.paper.FIT_WINDOW` (10-15 s of CPG time),
  ``r`` the reference delayed by a time shift;
- ``"cycle"`` (the limit cycle's): the same error over :data:`ORBIT_CYCLES` reference periods
  from :data:`ORBIT_SETTLE` s on, plus the period term ``x / (1 + x)``,
  ``x = 2 pi (PERIOD_HORIZON / P) |T / P - 1|`` (``T`` the CPG's period measured on its left hip
  pitch, ``P`` the reference's; 1 where the hip pitch shows no rhythm), plus the amplitude term
  ``mean_j a_j / (1 + a_j)``, ``a_j = (PERIOD_HORIZON / P) |ln(A_last / A_first)| / (K - 1)``
  (``A`` joint ``j``'s oscillation, RMS about its mean, over the first and the last of the
  window's ``K`` periods): the log amplitude change a decaying or growing orbit accumulates
  over the horizon, so that a slowly dying oscillation cannot pass for a limit cycle, plus the
  period-drift term: the period term's form applied to how far the hip pitch's last crossing
  interval in the window differs from its first beyond :data:`PERIOD_DRIFT_TOLERANCE`, so that
  an orbit whose period is still settling cannot pass for one that has.

The reference (:class:`PeriodicReference`) is the mean of the recording's full cycles counted
back from its end, evaluable at any time; shifts are searched on the CPG's time grid over one
reference period.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env import paper
from nao_cpg_env.cpg import DEFAULT_DT
from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.metrics import relative_error, relative_error_shifted

#: The objectives a fit can use (docs/fit.md).
OBJECTIVES: tuple[str, ...] = ("window", "cycle")
#: CPG time (s) at which the orbit objective starts scoring: the start-up transient left out.
ORBIT_SETTLE: float = 20.0
#: Reference periods the orbit objective scores, one contiguous window (a one-cycle slip or a
#: period error cannot be hidden inside it).
ORBIT_CYCLES: int = 4
#: Time (s) over which the period term counts the phase a period error accumulates: its ``x`` is
#: the linearised error of a sinusoid delayed by ``PERIOD_HORIZON * |T/P - 1|``.
PERIOD_HORIZON: float = 120.0
#: The period term's limit (``x / (1 + x)`` saturates smoothly, so that a large period error
#: still has a slope), also its value where the hip pitch shows no rhythm.
PERIOD_TERM_CAP: float = 1.0
#: Hip-pitch crossings use a hysteresis of this fraction of the reference hip pitch's half range;
#: an output that does not swing through it has no rhythm (it decayed to a fixed point).
RHYTHM_HYSTERESIS: float = 0.25
#: An orbit counts as settled when its last scored cycle differs from the one before by at most
#: this relative error and its amplitude changes by at most this much per period (every scored joint).
SETTLED_TOLERANCE: float = 0.02
#: The amplitude term's limit per joint (an oscillation that dies within the window scores it).
AMPLITUDE_TERM_CAP: float = 1.0
#: How much (relative to the reference period) the hip pitch's last crossing interval in the orbit
#: window may differ from its first before the period-drift term counts: the issue's period band
#: (±0.5 %). Beyond it an orbit's period is still moving by more than the band it must hold.
PERIOD_DRIFT_TOLERANCE: float = 0.005
#: Version of the cycle objective's definition (recorded in a cycle run's identity, so that a run
#: checkpointed under another definition does not resume into this one): 2 added the period-drift term.
CYCLE_OBJECTIVE_VERSION: int = 2
#: The joint whose crossings give the CPG's period (stage 1's, the rhythm of the whole network).
RHYTHM_JOINT: str = "LHipPitch"

#: Error given to genomes whose CPG diverged or produced non-finite outputs.
DIVERGED_ERROR: float = np.inf


# ---------------------------------------------------------------------------- reference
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
    source: str = ""

    @classmethod
    def from_recording(cls, time: ArrayLike, angles: ArrayLike, joint_names, period: float | None = None,
                       source: str = "") -> "PeriodicReference":
        """Fold a recording ``(T,)``, ``(T, J)`` onto ``period`` (detected if None): the mean of its
        full cycles counted back from its end (the first dropped as a transient when there are >= 3).
        ``source`` names the recording in error messages."""
        where = f"reference {source}: " if source else "reference "
        t = np.asarray(time, dtype=float)
        y = np.asarray(angles, dtype=float)
        names = tuple(joint_names)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError(f"{where}time must be a 1-D, strictly increasing array")
        if y.shape != (t.size, len(names)):
            raise ValueError(f"{where}angles have shape {y.shape}, expected ({t.size}, {len(names)}) for its {len(names)} joint names")
        missing = [j for j in CPG_JOINTS if j not in names]
        if missing:
            raise ValueError(f"{where}lacks the CPG joint(s) {missing}; it has {list(names)}")
        y = y[:, [names.index(j) for j in CPG_JOINTS]]
        if not np.isfinite(y).all():
            row = int(np.flatnonzero(~np.isfinite(y).all(axis=1))[0])
            raise ValueError(f"{where}has a non-finite angle at row {row} (t = {t[row]:.3f} s)")
        if period is None:
            try:
                period = detect_period(t, y)
            except ValueError as exc:
                raise ValueError(f"{where}has no detectable period ({exc}); give its period") from None
        period = float(period)
        n_cycles = int(np.floor((t[-1] - t[0]) / period + 1e-9))
        if not np.isfinite(period) or period <= 0 or n_cycles < 1:
            raise ValueError(f"{where}of {t[-1] - t[0]:.3f} s does not hold one full period of {period} s")
        dt = float(np.median(np.diff(t)))
        n = max(int(round(period / dt)), 8)
        start = t[-1] - period
        phase_time = start + np.arange(n) * (period / n)
        use = n_cycles - 1 if n_cycles >= 3 else n_cycles
        total = np.zeros((n, y.shape[1]))
        for c in range(use):  # a running sum: memory of one cycle, whatever the recording's length
            total += np.stack([np.interp(phase_time - c * period, t, col) for col in y.T], axis=1)
        return cls(period, phase_time, total / use, source=source)

    def at(self, times: ArrayLike) -> NDArray[np.float64]:
        """Angles ``(T, 8)`` at ``times`` (periodic extension of the mean cycle)."""
        t = np.asarray(times, dtype=float)
        phase = np.mod(t - self.phase_time[0], self.period)
        grid = np.append(self.phase_time - self.phase_time[0], self.period)
        cyc = np.vstack([self.cycle, self.cycle[:1]])
        return np.stack([np.interp(phase, grid, cyc[:, j]) for j in range(cyc.shape[1])], axis=1)


def load_periodic_reference(reference: str, period: float | None = None, require_periodic: bool = False, *,
                            allow_out_of_range: bool = False) -> PeriodicReference:
    """A reference through :func:`nao_cpg_env.reference.load_reference` (a shipped gait name or
    a CSV such as a NAO log; its plausibility checks apply), folded onto ``period``: given, else
    the shipped gait's own (its parameter file), else detected from the recording
    (:func:`detect_period`, checked against the plausible range too; a recording whose period
    cannot be detected is a ``ValueError`` naming it). ``require_periodic`` (the cycle
    objective) also checks that the recording repeats at that period (:func:`check_periodic`)."""
    from pathlib import Path

    from nao_cpg_env.paper import GAITS
    from nao_cpg_env.reference import check_period, load_reference

    text = str(reference)
    shipped = text.split("_")[0] in GAITS and "/" not in text and not text.endswith(".csv") \
        and not Path(text).exists()
    ref = load_reference(reference, period=period, allow_out_of_range=allow_out_of_range)
    if period is None and not shipped:
        names = list(ref.joint_names)
        cols = [names.index(j) for j in CPG_JOINTS]
        try:
            period = detect_period(ref.time, ref.angles[:, cols])
        except ValueError as exc:
            raise ValueError(f"reference {text}: no period could be detected ({exc}); give it with --period") from None
        period = check_period(period, f"{text} (detected)")
    elif period is None:
        period = ref.period
    if require_periodic:
        names = list(ref.joint_names)
        check_periodic(ref.time, ref.angles[:, [names.index(j) for j in CPG_JOINTS if j in names]], float(period), text)
    return PeriodicReference.from_recording(ref.time, ref.angles, ref.joint_names, period, source=text)


def check_periodic(time: ArrayLike, angles: ArrayLike, period: float, source: str, tolerance: float = 0.5) -> None:
    """``ValueError`` naming ``source`` unless the recording repeats at ``period``: its second half
    against itself one period earlier must have a relative error of at most ``tolerance``
    (over all joints together). The orbit objective needs a rhythm to compare with."""
    t = np.asarray(time, dtype=float)
    y = np.asarray(angles, dtype=float)
    late = t >= t[0] + max(period, 0.5 * (t[-1] - t[0]))
    if late.sum() < 8:
        raise ValueError(f"reference {source}: too short ({t[-1] - t[0]:.2f} s) to show a period of {period} s twice")
    delayed = np.stack([np.interp(t[late] - period, t, col) for col in y.T], axis=1)
    dev = y[late] - y[late].mean(axis=0)
    err = float(np.linalg.norm(y[late] - delayed) / max(np.linalg.norm(dev), 1e-12))
    if not err <= tolerance:
        raise ValueError(f"reference {source} is not periodic at {period:g} s (it differs from itself one period "
                         f"later by {100 * err:.0f} %): the cycle objective needs a periodic reference")


# ---------------------------------------------------------------------------- windows
@dataclass(frozen=True)
class FitWindow:
    """The samples of the CPG time grid inside a fit window, and the reference there."""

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
    def build(cls, net, reference: PeriodicReference, window: tuple[float, float] = paper.FIT_WINDOW,
              dt: float = DEFAULT_DT) -> "FitWindow":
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


def orbit_window_span(reference: PeriodicReference, dt: float, settle: float = ORBIT_SETTLE,
                      cycles: int = ORBIT_CYCLES) -> tuple[float, float]:
    """``(start, end)`` of the orbit objective's window: ``cycles`` reference periods from ``settle``
    (rounded to the ``dt`` grid)."""
    if not (np.isfinite(settle) and settle >= 0) or int(cycles) != cycles or cycles < 2:
        raise ValueError(f"orbit window needs settle >= 0 s and cycles >= 2, got {settle!r}, {cycles!r}")
    start = round(settle / dt) * dt
    return float(start), float(start + round(cycles * reference.period / dt) * dt)


def window_for(objective: str, net, reference: PeriodicReference, dt: float,
               window: tuple[float, float] = paper.FIT_WINDOW) -> FitWindow:
    """The :class:`FitWindow` an objective scores: ``window`` for ``"window"``, the orbit window for ``"cycle"``."""
    check_objective(objective)
    span = tuple(window) if objective == "window" else orbit_window_span(reference, dt)
    return FitWindow.build(net, reference, span, dt)


def check_objective(objective: str) -> str:
    if objective not in OBJECTIVES:
        raise ValueError(f"fit objective must be one of {OBJECTIVES}, got {objective!r}")
    return objective


# ---------------------------------------------------------------------------- errors
def window_errors(y: NDArray[np.float64], target: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-joint relative error ``(P, J)`` of outputs ``(P, T, J)`` against one target ``(T, J)``;
    ``DIVERGED_ERROR`` for rows that are not finite."""
    err = relative_error(y, target)
    return np.where(np.isfinite(err), err, DIVERGED_ERROR)


class ShiftSearch:
    """The best reference delay of each genome over a window: the mean over ``joints`` of the
    relative error at each candidate shift (:meth:`FitWindow.shift_candidates`), computed as a
    circular correlation where the period is a whole number of steps (the usual case)."""

    def __init__(self, window: FitWindow, joints: ArrayLike):
        self.window = window
        self.joints = np.asarray(joints, dtype=np.intp)
        self.shifts = window.shift_candidates()
        steps = self.shifts[1] / window.dt if self.shifts.size > 1 else 1.0
        self.periodic = abs(steps - 1.0) < 1e-9
        if self.periodic:
            n = self.shifts.size
            cycle = window.reference.at(window.times[0] + window.dt * np.arange(n))[:, self.joints]
            self._cycle = cycle  # (n, J): target at shift m is cycle[(k - m) mod n] at window sample k
            self._cycle_fft = np.conj(np.fft.rfft(cycle.T, axis=-1))  # (J, n//2+1)
            counts = np.bincount(np.arange(window.times.size) % n, minlength=n).astype(float)
            ref_sq = np.fft.irfft(np.fft.rfft(counts)[None, :] * np.conj(np.fft.rfft(cycle.T**2, axis=-1)), n=n, axis=-1)
            self._ref_sq = ref_sq  # (J, n): ||reference delayed by m dt||^2 over the window
            self._inv_ref_norm = 1.0 / np.sqrt(np.maximum(ref_sq, 1e-24))
        else:
            self._targets = np.stack([window.target(s, self.joints) for s in self.shifts])

    def target(self, index: int) -> NDArray[np.float64]:
        """The reference ``(T, J)`` at candidate shift ``index``."""
        if self.periodic:
            k = np.arange(self.window.times.size)
            return self._cycle[(k - int(index)) % self.shifts.size]
        return self._targets[int(index)]

    def mean_errors(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Mean relative error over joints at every shift, ``(P, S)`` (inf for non-finite rows)."""
        from nao_cpg_env.metrics import overall, relative_error_shifted

        if not self.periodic:
            err = overall(relative_error_shifted(y, self._targets))
            return np.where(np.isfinite(err), err, DIVERGED_ERROR)
        n = self.shifts.size
        p, t, j = y.shape
        out = np.full((p, n), DIVERGED_ERROR)
        ok = np.isfinite(y).all(axis=(1, 2))
        yt = np.ascontiguousarray(y[ok].transpose(0, 2, 1))  # (P, J, T)
        folded = np.zeros(yt.shape[:2] + (n,))
        for start in range(0, t, n):
            chunk = yt[:, :, start : start + n]
            folded[:, :, : chunk.shape[2]] += chunk
        cross = np.fft.irfft(np.fft.rfft(folded, axis=-1) * self._cycle_fft, n=n, axis=-1)  # (P, J, n)
        y2 = np.einsum("pjt,pjt->pj", yt, yt)[:, :, None]
        sq = np.maximum(y2 - 2.0 * cross + self._ref_sq, 0.0)
        out[ok] = np.mean(np.sqrt(sq) * self._inv_ref_norm, axis=1)
        return out

    def best(self, y: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        """``(best shift index (P,), per-joint error there (P, J))``; the error is recomputed directly
        at the chosen shift, so it is the same function of one genome as :func:`window_errors`."""
        best = np.argmin(self.mean_errors(y), axis=1)
        per_joint = np.full((y.shape[0], self.joints.size), DIVERGED_ERROR)
        for s in np.unique(best):
            rows = np.flatnonzero(best == s)
            per_joint[rows] = window_errors(y[rows], self.target(int(s)))
        return best, per_joint


# ---------------------------------------------------------------------------- the rhythm
@njit(cache=True)
def _rhythm_rows(y, dt, t0, level, out_period, out_cycles, out_drift):
    """Per row: mean interval between upward crossings of ``mean + level`` after being below
    ``mean - level`` (hysteresis), linearly interpolated, NaN with fewer than two crossings; and the
    last interval minus the first, NaN with fewer than three."""
    for p in range(y.shape[0]):
        m = 0.0
        for k in range(y.shape[1]):
            m += y[p, k]
        m /= y.shape[1]
        hi = m + level
        lo = m - level
        armed = False
        first = np.nan
        second = np.nan
        before_last = np.nan
        last = np.nan
        count = 0
        for k in range(1, y.shape[1]):
            if y[p, k] < lo:
                armed = True
            elif armed and y[p, k - 1] < hi <= y[p, k]:
                frac = (hi - y[p, k - 1]) / (y[p, k] - y[p, k - 1])
                tc = t0 + (k - 1 + frac) * dt
                if count == 0:
                    first = tc
                elif count == 1:
                    second = tc
                before_last = last
                last = tc
                count += 1
                armed = False
        out_cycles[p] = max(count - 1, 0)
        out_period[p] = (last - first) / (count - 1) if count >= 2 else np.nan
        out_drift[p] = (last - before_last) - (second - first) if count >= 3 else np.nan


def measure_rhythm(y: NDArray[np.float64], dt: float, level: float,
                   t0: float = 0.0) -> tuple[NDArray, NDArray, NDArray]:
    """``(period (P,), whole cycles seen (P,), period drift (P,))`` of signals ``(P, T)`` sampled every
    ``dt`` from hysteresis crossings of ``mean +- level``: the mean crossing interval (NaN with fewer
    than two crossings: no rhythm) and the last interval minus the first (s; NaN with fewer than three)."""
    y = np.ascontiguousarray(np.atleast_2d(y), dtype=float)
    period = np.full(y.shape[0], np.nan)
    drift = np.full(y.shape[0], np.nan)
    cycles = np.zeros(y.shape[0], dtype=np.intp)
    finite = np.isfinite(y).all(axis=1)
    if finite.any():
        n = int(finite.sum())
        sub_p, sub_c, sub_d = np.empty(n), np.zeros(n, dtype=np.intp), np.empty(n)
        _rhythm_rows(y[finite], float(dt), float(t0), float(level), sub_p, sub_c, sub_d)
        period[finite], cycles[finite], drift[finite] = sub_p, sub_c, sub_d
    return period, cycles, drift


def measure_period(y: NDArray[np.float64], dt: float, level: float, t0: float = 0.0) -> tuple[NDArray, NDArray]:
    """``(period (P,), whole cycles seen (P,))`` of :func:`measure_rhythm`."""
    period, cycles, _ = measure_rhythm(y, dt, level, t0)
    return period, cycles


def period_term(period: NDArray[np.float64], reference_period: float) -> NDArray[np.float64]:
    """``PERIOD_TERM_CAP * x / (1 + x)`` with ``x = 2 pi (PERIOD_HORIZON / P) |T / P - 1|``; the cap where ``T`` is NaN."""
    p = float(reference_period)
    x = 2.0 * np.pi * (PERIOD_HORIZON / p) * np.abs(np.asarray(period, dtype=float) / p - 1.0)
    return np.where(np.isfinite(x), PERIOD_TERM_CAP * x / (1.0 + x), PERIOD_TERM_CAP)


def period_drift_term(drift: NDArray[np.float64], reference_period: float) -> NDArray[np.float64]:
    """The cycle objective's period-drift term ``(P,)``: ``PERIOD_TERM_CAP * x / (1 + x)`` with
    ``x = 2 pi (PERIOD_HORIZON / P) max(0, |drift| / P - PERIOD_DRIFT_TOLERANCE)``, ``drift`` the last
    crossing interval minus the first (:func:`measure_rhythm`); 0 where it is NaN (fewer than three
    crossings: the period term already scores a missing rhythm)."""
    p = float(reference_period)
    excess = np.maximum(np.abs(np.asarray(drift, dtype=float)) / p - PERIOD_DRIFT_TOLERANCE, 0.0)
    x = 2.0 * np.pi * (PERIOD_HORIZON / p) * excess
    return np.where(np.isfinite(x), PERIOD_TERM_CAP * x / (1.0 + x), 0.0)


def amplitude_drift(y: NDArray[np.float64], dt: float, reference_period: float) -> NDArray[np.float64]:
    """Per-period log amplitude change ``(P, J)`` of window outputs ``y (P, T, J)``:
    ``|ln(A_last / A_first)| / (K - 1)``, ``A`` the RMS about its mean of the first and of the last
    whole reference period of the window (``K`` of them); 0 for a joint at rest throughout, inf for
    one whose oscillation appears from or dies to rest, NaN for non-finite rows."""
    y = np.ascontiguousarray(y, dtype=float)  # one memory layout: one summation order, one result bit for bit
    n = int(round(float(reference_period) / dt))
    k = y.shape[1] // n if n >= 1 else 0
    if k < 2:
        raise ValueError(f"the amplitude term needs >= 2 reference periods of outputs, got {y.shape[1]} samples "
                         f"of {dt} s for a {reference_period} s period")
    first, last = y[:, :n], y[:, (k - 1) * n : k * n]
    a_first = np.sqrt(np.mean((first - first.mean(axis=1, keepdims=True)) ** 2, axis=1))
    a_last = np.sqrt(np.mean((last - last.mean(axis=1, keepdims=True)) ** 2, axis=1))
    tiny = 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.abs(np.log(np.maximum(a_last, tiny) / np.maximum(a_first, tiny))) / (k - 1)
    rest_first, rest_last = a_first <= tiny, a_last <= tiny
    rate = np.where(rest_first ^ rest_last, np.inf, rate)  # appears from or dies to rest
    rate = np.where(rest_first & rest_last, 0.0, rate)  # at rest throughout: the shape error says so
    return np.where(np.isfinite(a_first) & np.isfinite(a_last), rate, np.nan)


def amplitude_term(y: NDArray[np.float64], dt: float, reference_period: float) -> NDArray[np.float64]:
    """The cycle objective's amplitude term ``(P,)``: the mean over joints of
    ``AMPLITUDE_TERM_CAP * a / (1 + a)``, ``a = (PERIOD_HORIZON / P)`` times :func:`amplitude_drift`
    (the log amplitude change over the horizon); 0 for a settled orbit, NaN for non-finite rows."""
    return drift_term(amplitude_drift(y, dt, reference_period), reference_period)


def drift_term(drift: NDArray[np.float64], reference_period: float) -> NDArray[np.float64]:
    """:func:`amplitude_term` from :func:`amplitude_drift`'s ``(P, J)``."""
    a = (PERIOD_HORIZON / float(reference_period)) * np.asarray(drift, dtype=float)
    with np.errstate(invalid="ignore"):
        per_joint = np.where(np.isinf(a), AMPLITUDE_TERM_CAP, AMPLITUDE_TERM_CAP * a / (1.0 + a))
    return np.mean(per_joint, axis=1)


def rhythm_level(reference: PeriodicReference) -> float:
    """The hysteresis of the period measurement: :data:`RHYTHM_HYSTERESIS` of the reference hip pitch's half range."""
    col = reference.cycle[:, CPG_JOINTS.index(RHYTHM_JOINT)]
    return RHYTHM_HYSTERESIS * 0.5 * float(np.ptp(col))


def settled_change(y: NDArray[np.float64], dt: float, period: ArrayLike) -> NDArray[np.float64]:
    """Largest per-joint relative change ``(P,)`` between the last ``period`` (per row, s) of
    ``y (P, T, J)`` and the one before; inf where the period is unknown or too long for ``y``."""
    steps = np.round(np.broadcast_to(np.asarray(period, dtype=float), (y.shape[0],)) / dt)
    out = np.full(y.shape[0], np.inf)
    for n in np.unique(steps[np.isfinite(steps)]):
        n = int(n)
        rows = np.flatnonzero(steps == n)
        if n < 1 or 2 * n > y.shape[1]:
            continue
        last, before = y[rows, -n:], y[rows, -2 * n : -n]
        num = np.sqrt(np.sum((last - before) ** 2, axis=1))
        den = np.maximum(np.sqrt(np.sum(last**2, axis=1)), 1e-12)
        err = np.max(num / den, axis=1)
        out[rows] = np.where(np.isfinite(err), err, np.inf)
    return out


# ---------------------------------------------------------------------------- both objectives
@dataclass(frozen=True)
class FitScores:
    """Both objectives of a population of whole-network outputs, phase-invariant (each genome at
    its own best shift over each window). Arrays are ``(P,)`` or ``(P, 8)``."""

    window_error: NDArray[np.float64]
    window_per_joint: NDArray[np.float64]
    window_shift: NDArray[np.float64]
    orbit_error: NDArray[np.float64]
    orbit_shape_error: NDArray[np.float64]
    orbit_per_joint: NDArray[np.float64]
    orbit_shift: NDArray[np.float64]
    period: NDArray[np.float64]
    period_term: NDArray[np.float64]
    period_drift: NDArray[np.float64]
    period_drift_term: NDArray[np.float64]
    amplitude_term: NDArray[np.float64]
    settled: NDArray[np.bool_]

    def error(self, objective: str) -> NDArray[np.float64]:
        return self.window_error if check_objective(objective) == "window" else self.orbit_error

    def record(self, p: int = 0) -> dict:
        """Row ``p`` as JSON-ready figures (what result.json, genome files and the env's info carry)."""
        def num(v):
            v = float(v)
            return v if np.isfinite(v) else None

        return {"window_error": num(self.window_error[p]), "orbit_error": num(self.orbit_error[p]),
                "orbit_shape_error": num(self.orbit_shape_error[p]), "period": num(self.period[p]),
                "period_term": num(self.period_term[p]), "period_drift": num(self.period_drift[p]),
                "period_drift_term": num(self.period_drift_term[p]), "amplitude_term": num(self.amplitude_term[p]),
                "settled": bool(self.settled[p]),
                "window_per_joint": dict(zip(CPG_JOINTS, map(num, self.window_per_joint[p]))),
                "orbit_per_joint": dict(zip(CPG_JOINTS, map(num, self.orbit_per_joint[p]))),
                "window_shift": num(self.window_shift[p]), "orbit_shift": num(self.orbit_shift[p])}


class FitScorer:
    """Scores whole-network outputs ``(P, T, 8)`` on the grid ``net.times(duration, dt)`` by both
    objectives (``duration`` covers both windows). One instance per reference and ``dt``."""

    def __init__(self, net, reference: PeriodicReference, dt: float, window: tuple[float, float] = paper.FIT_WINDOW):
        self.reference, self.dt = reference, float(dt)
        self.window = window_for("window", net, reference, dt, window)
        self.orbit = window_for("cycle", net, reference, dt)
        self.duration = max(self.window.duration, self.orbit.duration)
        joints = np.arange(len(CPG_JOINTS))
        self._window_search = ShiftSearch(self.window, joints)
        self._orbit_search = ShiftSearch(self.orbit, joints)
        self._level = rhythm_level(reference)
        self._rhythm = CPG_JOINTS.index(RHYTHM_JOINT)

    def scores(self, outputs: NDArray[np.float64]) -> FitScores:
        y = np.asarray(outputs, dtype=float)
        yw = y[:, self.window.rows]
        yo = y[:, self.orbit.rows]
        wb, wj = self._window_search.best(yw)
        ob, oj = self._orbit_search.best(yo)
        period, _, pdrift = measure_rhythm(yo[:, :, self._rhythm], self.dt, self._level, float(self.orbit.times[0]))
        pterm = period_term(period, self.reference.period)
        dterm = period_drift_term(pdrift, self.reference.period)
        shape = np.mean(oj, axis=1)
        drift = amplitude_drift(yo, self.dt, self.reference.period)
        aterm = drift_term(drift, self.reference.period)
        change = settled_change(yo, self.dt, period)
        return FitScores(
            window_error=np.mean(wj, axis=1), window_per_joint=wj, window_shift=self._window_search.shifts[wb],
            orbit_error=shape + pterm + dterm + np.nan_to_num(aterm, nan=0.0), orbit_shape_error=shape,
            orbit_per_joint=oj, orbit_shift=self._orbit_search.shifts[ob], period=period, period_term=pterm,
            period_drift=pdrift, period_drift_term=dterm, amplitude_term=aterm,
            settled=(change <= SETTLED_TOLERANCE) & np.isfinite(period) & (dterm == 0.0)
            & np.all(np.nan_to_num(drift, nan=np.inf) <= SETTLED_TOLERANCE, axis=1),
        )


def fit_record(net, genome: ArrayLike, reference: PeriodicReference, dt: float = DEFAULT_DT, substeps="auto",
               window: tuple[float, float] = paper.FIT_WINDOW) -> dict:
    """Both objectives of one genome (:class:`FitScorer`, each at its own best shift) as JSON-ready
    figures: window error, orbit error, period, settled, ...; None figures where the CPG diverged."""
    scorer = FitScorer(net, reference, dt, tuple(window))
    y, _ = net.simulate(np.asarray(genome, dtype=float)[None, :], scorer.duration, dt=dt, return_status=True,
                        check_bounds=False, substeps=substeps)
    record = scorer.scores(y).record(0)
    record["orbit_window"] = [float(scorer.orbit.times[0]), float(scorer.orbit.times[-1])]
    record["reference_period"] = float(reference.period)
    return record


# ---------------------------------------------------------------------------- retiming
#: Gene-name endings of the time constants: the Matsuoka equations' only genes with a time unit.
TIME_CONSTANT_GENES: tuple[str, ...] = (".tau1", ".tau2")
#: Retime iterations (the period is measured on the integrated orbit, so a step is not exact when
#: the integration's substeps change with the time constants).
RETIME_ITERATIONS: int = 4
#: How the cycle objective treats the period (docs/fit.md): ``"term"`` scores the orbit as it runs,
#: its period error through the period term; ``"retime"`` scores the orbit retimed to the
#: reference period (within :data:`RETIME_SEARCH_RANGE` and the time constants' bounds), so that
#: the search sees the orbit's shape, and the stage's best genome is then retimed exactly.
PERIOD_FITS: tuple[str, ...] = ("term", "retime")
#: The time factors ``period_fit="retime"`` applies inside a search; a period further off keeps
#: the rest of its error in the period term. Its lower end sets how much longer stage 1 simulates
#: (the retimed window ends at ``end / factor`` of the genome's own time).
RETIME_SEARCH_RANGE: tuple[float, float] = (0.8, 1.25)


def check_period_fit(period_fit: str) -> str:
    if period_fit not in PERIOD_FITS:
        raise ValueError(f"period fit must be one of {PERIOD_FITS}, got {period_fit!r}")
    return period_fit


def time_factor_bounds(lower: ArrayLike, upper: ArrayLike, taus: ArrayLike) -> tuple[NDArray, NDArray]:
    """``(lowest, highest)`` time factor ``(P,)`` that keeps every time constant ``taus (P, K)`` within
    ``lower``..``upper`` ``(K,)`` (:func:`time_scaled`'s bound check, for a population)."""
    t = np.atleast_2d(np.asarray(taus, dtype=float))
    return np.max(np.asarray(lower, dtype=float) / t, axis=1), np.min(np.asarray(upper, dtype=float) / t, axis=1)


def time_stretched(y: NDArray[np.float64], dt: float, factor: ArrayLike, times: ArrayLike) -> NDArray[np.float64]:
    """Outputs at ``times`` of the network time-scaled by ``factor`` (per row, :func:`time_scaled`):
    ``y'(t) = y(t / factor)``, linearly interpolated from ``y (P, N, J)`` sampled at ``dt * (1..N)``.
    ``ValueError`` where ``times / factor`` leaves the sampled span."""
    y = np.asarray(y, dtype=float)
    k = np.broadcast_to(np.asarray(factor, dtype=float), (y.shape[0],))
    u = np.asarray(times, dtype=float)[None, :] / (k[:, None] * dt) - 1.0  # (P, T) fractional sample index
    u = np.where(np.abs(u - np.round(u)) < 1e-9, np.round(u), u)  # a factor of 1 reads the samples themselves
    i0 = np.floor(u).astype(np.intp)
    inside = (i0 >= 0) & ((i0 + 1 < y.shape[1]) | ((i0 == y.shape[1] - 1) & (u == i0)))
    if not inside.all():
        raise ValueError(f"time-stretched times span {np.min(u + 1) * dt:.3f}..{np.max(u + 1) * dt:.3f} s of the "
                         f"genome's own time; the outputs cover {dt:.3f}..{y.shape[1] * dt:.3f} s")
    i1 = np.minimum(i0 + 1, y.shape[1] - 1)
    w = (u - i0)[:, :, None]
    rows = np.arange(y.shape[0])[:, None]
    return (1.0 - w) * y[rows, i0] + w * y[rows, i1]


def time_constant_genes(net) -> NDArray[np.intp]:
    """Indices of ``net``'s time-constant genes (:data:`TIME_CONSTANT_GENES`)."""
    return np.array([i for i, n in enumerate(net.gene_names) if n.endswith(TIME_CONSTANT_GENES)], dtype=np.intp)


def time_scaled(net, genome: ArrayLike, factor: float, check_bounds: bool = True) -> NDArray[np.float64]:
    """``genome`` with every time constant multiplied by ``factor``: the Matsuoka network's
    ``tau1 dx/dt = ...``, ``tau2 dv/dt = ...`` then runs ``factor`` times slower, the same orbit
    (``y'(factor t) = y(t)`` from the same initial state). ``ValueError`` naming the genes a factor
    would take outside their bounds (unless ``check_bounds`` is False)."""
    if not (np.isfinite(factor) and factor > 0):
        raise ValueError(f"the time factor must be a positive number, got {factor!r}")
    g = np.array(genome, dtype=float)
    taus = time_constant_genes(net)
    g[taus] = g[taus] * float(factor)
    out = [f"{net.gene_names[i]} = {g[i]:.4g} (bounds {net.lower[i]}..{net.upper[i]})" for i in taus
           if not (net.lower[i] <= g[i] <= net.upper[i])]
    if out and check_bounds:
        raise ValueError(f"a time factor of {factor:.6g} takes {len(out)} time constant(s) out of bounds: {'; '.join(out)}")
    return g


def retime(net, genome: ArrayLike, reference: PeriodicReference, dt: float = DEFAULT_DT, substeps="auto",
           iterations: int = RETIME_ITERATIONS, check_bounds: bool = True) -> tuple[NDArray[np.float64], dict]:
    """``genome`` time-scaled (:func:`time_scaled`) so that its settled period (the cycle objective's,
    :func:`fit_record`) is the reference's: the period is then exact and the orbit's shape unchanged.
    Returns the genome and a record (factor, period before and after, figures of both objectives
    before and after). ``ValueError`` where the genome has no rhythm or the factor needs a time
    constant beyond its bounds (naming it; ``check_bounds=False`` scales past them, for a report)."""
    g = np.array(genome, dtype=float)
    before = fit_record(net, g, reference, dt, substeps)
    if before["period"] is None or not np.isfinite(before["period"]):
        raise ValueError("the genome's CPG shows no rhythm on its settled orbit: there is no period to retime")
    factor, record = 1.0, before
    for _ in range(int(iterations)):
        factor *= float(reference.period) / float(record["period"])
        g = time_scaled(net, genome, factor, check_bounds)
        record = fit_record(net, g, reference, dt, substeps)
        if record["period"] is None or not np.isfinite(record["period"]):
            raise ValueError(f"the genome time-scaled by {factor:.6g} shows no rhythm")
    keys = ("window_error", "orbit_error", "orbit_shape_error", "period", "period_term", "amplitude_term", "settled",
            "window_shift", "orbit_shift")
    return g, {"factor": factor, "reference_period": float(reference.period),
               "before": {k: before.get(k) for k in keys}, "after": {k: record.get(k) for k in keys}}


# ---------------------------------------------------------------------------- the neurons' scale
#: The output-scale symmetry's genes: the Matsuoka equations are positively homogeneous, so scaling
#: the tonic input ``r`` of a group of oscillators that listens to no other one by ``s`` scales
#: every neuron state of the group by ``s`` (from a start scaled alike), and dividing the output
#: gains ``c1``, ``c2`` by ``s`` gives the same joint outputs. The joints' shape does not see the
#: neurons' scale; the oscillators they drive (through ``W`` in fixed bounds) do.
TONIC_GENES: tuple[str, ...] = (".r",)
OUTPUT_GAIN_GENES: tuple[str, ...] = (".c1", ".c2")


def neuron_outputs(net, genome: ArrayLike, duration: float, dt: float = DEFAULT_DT) -> NDArray[np.float64]:
    """Every neuron's output ``max(x, 0)`` of one genome after each output step to ``duration``,
    ``(T, n_neurons)`` at :meth:`~nao_cpg_env.cpg.CPGNetwork.times` (the drive one oscillator gets
    from another; the joints' outputs are ``c1 y_e - c2 y_f``). Stepped by the online form."""
    params = net.decode(np.asarray(genome, dtype=float)[None, :], check_bounds=False)
    step = net.online_step(params, dt)
    state = net.initial_state(1)
    n = len(net.times(duration, dt))
    out = np.empty((n, len(net.neuron_names)))
    for k in range(n):
        state, _, diverged = step(state)
        if diverged[0]:
            raise ValueError(f"the genome's CPG diverges at t = {(k + 1) * dt:.2f} s")
        out[k] = np.maximum(state.x[0], 0.0)
    return out


def output_scale_genes(net, genes: ArrayLike) -> tuple[list[int], list[int]]:
    """(tonic-input genes, output-gain genes) among ``genes``: what the output-scale symmetry scales."""
    genes = np.asarray(genes, dtype=np.intp)
    return ([int(i) for i in genes if net.gene_names[i].endswith(TONIC_GENES)],
            [int(i) for i in genes if net.gene_names[i].endswith(OUTPUT_GAIN_GENES)])


def neuron_peak(net, genome: ArrayLike, oscillators: ArrayLike, reference: PeriodicReference,
                dt: float = DEFAULT_DT) -> float:
    """The largest output of the ``oscillators``' neurons (:func:`neuron_outputs`) over the orbit window."""
    oscillators = np.asarray(oscillators, dtype=np.intp)
    neurons = np.sort(np.concatenate([2 * oscillators, 2 * oscillators + 1]))
    start, end = orbit_window_span(reference, dt)
    rows = net.times(end, dt) >= start - 1e-9
    return float(neuron_outputs(net, genome, end, dt)[rows][:, neurons].max())


def output_scaled(net, genome: ArrayLike, factor: float, genes: ArrayLike) -> NDArray[np.float64]:
    """``genome`` with the tonic inputs among ``genes`` multiplied by ``factor`` and the output gains among
    them divided by it (:data:`TONIC_GENES`, :data:`OUTPUT_GAIN_GENES`); ``ValueError`` naming a gene the
    factor would take outside its bounds."""
    if not (np.isfinite(factor) and factor > 0):
        raise ValueError(f"the output-scale factor must be a positive number, got {factor!r}")
    g = np.array(genome, dtype=float)
    tonic, gains = output_scale_genes(net, genes)
    if not tonic or not gains:
        raise ValueError("the output-scale symmetry needs the tonic input (r) and output gains (c1, c2) of the "
                         f"oscillators scaled among the genes, got {[net.gene_names[i] for i in np.asarray(genes)]}")
    g[tonic] *= float(factor)
    g[gains] /= float(factor)
    out = [f"{net.gene_names[i]} = {g[i]:.4g} (bounds {net.lower[i]}..{net.upper[i]})" for i in tonic + gains
           if not (net.lower[i] <= g[i] <= net.upper[i])]
    if out:
        raise ValueError(f"output scale x{factor:.4g} takes {'; '.join(out)}")
    return g


#: How far (largest per-joint relative error at the best phase on the output grid, over the orbit
#: window) an output-scaled genome's joints may be from the unscaled genome's settled orbit. The
#: symmetry is exact only from a start scaled alike; from the network's fixed start a scaled genome
#: of a multistable network can settle on another orbit, or none.
ORBIT_KEPT_TOLERANCE: float = 0.01
#: Factors :func:`rescale_neurons` tries, from the wanted one geometrically back towards 1, before it
#: keeps the genome unscaled.
RESCALE_TRIES: int = 8


def orbit_difference(net, genome: ArrayLike, other: ArrayLike, oscillators: ArrayLike, reference: PeriodicReference,
                     dt: float = DEFAULT_DT) -> float:
    """Largest per-oscillator relative error (:func:`nao_cpg_env.metrics.relative_error`) of ``other``'s
    outputs against ``genome``'s over the orbit window, at the delay of ``other`` (on the ``dt`` grid,
    within one reference period) that makes it least; ``inf`` where either genome's CPG diverges. Both
    start from the network's own initial state: the figure says whether they settle on one orbit."""
    oscillators = np.asarray(oscillators, dtype=np.intp)
    start, end = orbit_window_span(reference, dt)
    first, n = int(round(start / dt)) - 1, int(round((end - start) / dt))  # times are dt, 2 dt, ...
    lag = int(round(reference.period / dt))
    y, diverged = net.simulate(np.stack([np.asarray(genome, dtype=float), np.asarray(other, dtype=float)]),
                               (first + n + lag + 1) * dt, dt, return_status=True, check_bounds=False)
    if np.any(diverged):
        return float("inf")
    ys = y[:, :, oscillators]
    delayed = np.lib.stride_tricks.sliding_window_view(ys[1, first:first + n + lag - 1], n, axis=0)  # (lag, J, n)
    errors = relative_error_shifted(ys[0, first:first + n], np.moveaxis(delayed, -1, 1))  # (lag, J)
    return float(np.min(np.max(errors, axis=1)))


def rescale_neurons(net, genome: ArrayLike, genes: ArrayLike, oscillators: ArrayLike, peak: float,
                    reference: PeriodicReference, dt: float = DEFAULT_DT) -> tuple[NDArray[np.float64], dict]:
    """``genome`` output-scaled (:func:`output_scaled` on ``genes``) so that the largest output of the
    ``oscillators``' neurons over the orbit window is ``peak``, the factor clipped to what the genes'
    bounds allow. The group must listen to no other oscillator (stage 1's hip pitches in the paper's
    network); its joints' settled orbit keeps its shape (its phase may move: the start is not scaled),
    which is checked: where the scaled genome settles elsewhere (:func:`orbit_difference` above
    :data:`ORBIT_KEPT_TOLERANCE`), factors from the wanted one back towards 1 are tried
    (:data:`RESCALE_TRIES`), and if none keeps the orbit the genome is returned unscaled.
    Returns the genome and a record (factor, peak before and after, whether the bounds clipped it,
    the orbit difference, whether the orbit was kept, the factors tried)."""
    if not (np.isfinite(peak) and peak > 0):
        raise ValueError(f"the neurons' peak output must be a positive number, got {peak!r}")
    g = np.array(genome, dtype=float)
    before = neuron_peak(net, g, oscillators, reference, dt)
    if not before > 0:
        raise ValueError("the oscillators' neurons are silent on the settled orbit: there is no scale to set")
    wanted = peak / before
    tonic, gains = output_scale_genes(net, genes)  # the factors the bounds allow: r up to its bound, c down to theirs
    high = min([net.upper[i] / g[i] for i in tonic if g[i] > 0], default=np.inf)
    low = max([g[i] / net.upper[i] for i in gains if g[i] > 0], default=0.0)
    bounded = float(np.clip(wanted, low, high))
    tried: list[dict[str, float | None]] = []
    for i in range(RESCALE_TRIES):
        factor = bounded if i == 0 else float(bounded ** (1.0 - i / RESCALE_TRIES))
        scaled = output_scaled(net, g, factor, genes)
        difference = orbit_difference(net, g, scaled, oscillators, reference, dt)
        tried.append({"factor": factor, "orbit_difference": difference if np.isfinite(difference) else None})
        if difference <= ORBIT_KEPT_TOLERANCE:
            kept = True
            break
    else:
        kept, factor, scaled, difference = False, 1.0, g, 0.0
    return scaled, {"target_peak": float(peak), "factor": factor, "peak_before": before,
                    "peak_after": neuron_peak(net, scaled, oscillators, reference, dt),
                    "clipped": bool(bounded != wanted), "orbit_difference": difference if np.isfinite(difference) else None,
                    "orbit_kept": kept, "tried": tried}
