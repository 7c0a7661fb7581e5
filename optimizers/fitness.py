"""Fitness of CPG genomes: the relative error of oscillator outputs against a reference gait.

Shared by every optimizer (GA, CMA-ES, random search). The reference, windows, phase search
and both objectives (``"window"``, ``"cycle"``) are :mod:`nao_cpg_env.fit`'s, the envs' own;
this module adds the stage-wise simulation. An optional time shift of the reference makes the
fit phase-invariant (the best shift is searched once, in stage 1, and then kept).
"""

from __future__ import annotations

import hashlib
import pickle
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.cpg import accuracy
from nao_cpg_env.genomes import INTEGRATION_TOLERANCE
from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.metrics import overall

from nao_cpg_env.fit import (  # noqa: F401  (the one fit pipeline; re-exported for the optimizers)
    DIVERGED_ERROR, OBJECTIVES, PERIOD_FITS, FitWindow, PeriodicReference, ShiftSearch, check_objective, detect_period,
    load_periodic_reference, measure_period, measure_rhythm, period_drift_term, period_term, rhythm_level,
    window_errors, window_for,
)
from nao_cpg_env.fit import (RETIME_ITERATIONS, RETIME_SEARCH_RANGE, RHYTHM_JOINT, TIME_CONSTANT_GENES,
                             amplitude_term, check_period_fit, time_factor_bounds, time_stretched)


_SIMULATORS: dict[str, Any] = {}
#: Stage simulators at a fixed (finer) substep count, per objective key and count: the integration check.
_FINE_SIMULATORS: dict[tuple[str, int], Any] = {}
#: The integration check's bound on the largest per-joint relative difference between a genome's default
#: integration and the converged one, over the scored window: the genome records' own tolerance.
INTEGRATION_CHECK_TOLERANCE: float = INTEGRATION_TOLERANCE
#: The converged integration the check compares with: Heun substeps per dt (at least twice the genome's).
INTEGRATION_CHECK_SUBSTEPS: int = accuracy.REFERENCE_SUBSTEPS


class CPGObjective:
    """Objective of some genes of a CPG genome: the mean relative error of the driven joints.

    ``genes`` are the free gene indices (into the full genome); the others keep ``base_genome``.
    With ``stage`` k the network simulates only stage k's oscillators (``net.stage_simulator``,
    hip-pitch outputs precomputed once); with ``stage=None`` it simulates the whole network.
    ``joints`` are the scored joint indices (into CPG_JOINTS): those of stage k by default, all 8
    otherwise. ``shift`` delays the reference (seconds); ``search_shift=True`` scores each genome
    at its own best shift instead (the phase-invariant stage 1). ``objective="cycle"`` scores
    ``window`` (then :func:`nao_cpg_env.fit.window_for`'s orbit window) and adds the period term
    of the left hip pitch where it is simulated (stage 1 and whole-network runs; later stages
    are entrained by it) and the amplitude term of the scored joints (every stage). ``substeps``: the CPG integration (``CPGNetwork.simulate``).
    ``period_fit="retime"`` (cycle objective, where the hip pitch is simulated): each genome is
    scored as its time-scaled copy (every simulated time constant times ``P / T``, clipped to
    :data:`nao_cpg_env.fit.RETIME_SEARCH_RANGE` and the bounds), read off its own outputs by
    :func:`nao_cpg_env.fit.time_stretched`; :meth:`retime_values` makes a found genome's period exact.
    ``check_integration`` (default on): the integration check. In every batch scored, the best
    candidate is integrated again at the converged step (:data:`INTEGRATION_CHECK_SUBSTEPS` Heun
    steps per dt, at least twice its own); where the two integrations differ by more than
    :data:`INTEGRATION_CHECK_TOLERANCE` (largest per-joint relative difference over the scored
    window), or only one of them diverges, the candidate scores :data:`DIVERGED_ERROR` and the next
    best is checked, until one passes. An optimizer's best-so-far is the best of the batch it was
    scored in, so no genome it returns is a rhythm of the integration error (docs/fit.md); a batch
    costs one or two more single-genome integrations.
    Picklable: workers rebuild the simulator once per objective.
    """

    def __init__(self, net, window: FitWindow, genes: ArrayLike, base_genome: ArrayLike, *,
                 stage: int | None = None, joints: ArrayLike | None = None,
                 shift: float = 0.0, search_shift: bool = False, objective: str = "window", substeps="auto",
                 period_fit: str = "term", check_integration: bool = True):
        self.net, self.window, self.stage = net, window, stage
        self.check_integration = bool(check_integration)
        self.objective = check_objective(objective)
        self.period_fit = check_period_fit(period_fit)
        if period_fit == "retime" and self.objective != "cycle":
            raise ValueError("period_fit='retime' retimes the settled orbit: it needs objective='cycle'")
        self.substeps = substeps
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
        rhythm = CPG_JOINTS.index(RHYTHM_JOINT)
        self._rhythm_column = None
        if self.objective == "cycle":
            cycles = (window.times[-1] - window.times[0]) / window.reference.period
            if cycles < 2 - 1e-9:
                raise ValueError(f"the cycle objective needs a window of >= 2 reference periods, got {cycles:.2f}")
            if rhythm in self._sim_joints:
                self._rhythm_column = int(np.flatnonzero(self._sim_joints == rhythm)[0])
                self._level = rhythm_level(window.reference)
        #: Columns of ``values`` holding the simulated oscillators' time constants, where retiming applies.
        self._tau_columns: NDArray[np.intp] | None = None
        self._duration = window.duration
        if self.period_fit == "retime" and self._rhythm_column is not None:
            simulated = np.asarray(net.stage_genes(stage) if stage is not None else range(net.n_genes), dtype=np.intp)
            taus = [int(g) for g in simulated if net.gene_names[g].endswith(TIME_CONSTANT_GENES)]
            fixed = [net.gene_names[g] for g in taus if g not in set(self.genes.tolist())]
            if fixed:
                raise ValueError(f"period_fit='retime' scales every simulated time constant, but {fixed} are not free")
            self._tau_columns = np.array([int(np.flatnonzero(self.genes == g)[0]) for g in taus], dtype=np.intp)
            n = int(np.ceil(window.duration / RETIME_SEARCH_RANGE[0] / window.dt - 1e-9)) + 1
            self._duration = n * window.dt
        self.shift, self.search_shift = float(shift), bool(search_shift)
        self._target = window.target(self.shift, self.joints)
        if self.search_shift:
            self._search = ShiftSearch(window, self.joints)
            self.shifts = self._search.shifts
        self.key = hashlib.sha1(pickle.dumps((repr(net), tuple(net.gene_names), stage, self.base_genome.tobytes(),
                                              self._duration, window.dt, str(substeps)))).hexdigest()

    @property
    def retimes(self) -> bool:
        """Whether genomes are scored retimed (``period_fit="retime"`` where the hip pitch is simulated)."""
        return self._tau_columns is not None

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

    def _simulated(self, vals: NDArray[np.float64], substeps: int | None = None) -> NDArray[np.float64] | None:
        """Simulated-joint outputs from t = dt ``(P, N, n_simulated)``; NaN rows where the CPG diverged.
        ``substeps``: every row at that many Heun steps per dt instead of the objective's integration
        (the integration check; ``None`` is returned where the hip pitches feeding the stage diverge
        at it)."""
        count = self.substeps if substeps is None else int(substeps)
        if self.stage is None:
            y, _ = self.net.simulate(self.full_genomes(vals), self._duration, dt=self.window.dt,
                                     return_status=True, substeps=count)
            return np.asarray(y, dtype=float)
        if substeps is None:  # the objective's own simulator: one kept, a diverging feed is an error
            sim = _SIMULATORS.get(self.key)
            if sim is None:
                _SIMULATORS.clear()
                sim = _SIMULATORS[self.key] = self.net.stage_simulator(self.stage, self.base_genome, self._duration,
                                                                       dt=self.window.dt, substeps=count)
        else:
            key = (self.key, count)
            if key not in _FINE_SIMULATORS:
                if len(_FINE_SIMULATORS) >= 8:
                    _FINE_SIMULATORS.clear()
                try:
                    _FINE_SIMULATORS[key] = self.net.stage_simulator(self.stage, self.base_genome, self._duration,
                                                                     dt=self.window.dt, substeps=count)
                except ValueError:  # the hip pitches feeding the stage diverge at this integration
                    _FINE_SIMULATORS[key] = None
            sim = _FINE_SIMULATORS[key]
            if sim is None:
                return None
        stage_vals = np.tile(self.base_genome[self._stage_genes], (vals.shape[0], 1))
        stage_vals[:, self._free_in_stage] = vals
        y, _ = sim(stage_vals, return_status=True)
        return np.asarray(y, dtype=float)

    def integration_difference(self, values: ArrayLike, simulated: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Largest per-joint relative difference ``(P,)`` of the simulated joints over the scored window
        between each genome's integration and the converged one (:data:`INTEGRATION_CHECK_SUBSTEPS`
        substeps, at least twice its own); ``inf`` where only one of the two diverges, ``nan`` where both
        do (the check's measure). ``simulated``: the genomes' own outputs (``_simulated``'s), if already
        integrated."""
        vals = np.atleast_2d(np.asarray(values, dtype=float))
        full = self.full_genomes(vals)
        counts = self.net.substeps(full, self.window.dt, self.substeps, check_bounds=False)
        y = (self._simulated(vals) if simulated is None else simulated)[:, self.window.rows]
        out = np.empty(vals.shape[0])
        for count in np.unique(counts):
            rows = np.flatnonzero(counts == count)
            fine = self._simulated(vals[rows], max(INTEGRATION_CHECK_SUBSTEPS, 2 * int(count)))
            a = y[rows]
            b = np.full_like(a, np.nan) if fine is None else fine[:, self.window.rows]
            bad_a, bad_b = ~np.all(np.isfinite(a), axis=(1, 2)), ~np.all(np.isfinite(b), axis=(1, 2))
            t = self.window.times
            with np.errstate(invalid="ignore", over="ignore"):
                diff = accuracy.output_error(a, b, t, (float(t[0]), float(t[-1])))  # the genome records' measure
            out[rows] = np.where(bad_a & bad_b, np.nan, np.where(bad_a | bad_b, np.inf, diff))
        return out

    def _checked(self, vals: NDArray[np.float64], err: NDArray[np.float64],
                 simulated: NDArray[np.float64]) -> NDArray[np.float64]:
        """``err`` with the integration check applied (see the class docstring); ``simulated``: the
        genomes' own outputs, which the check compares with the converged ones."""
        if not self.check_integration:
            return err
        err = np.array(err, dtype=float)
        for i in np.argsort(err, kind="stable"):
            if not np.isfinite(err[i]):
                break
            if self.integration_difference(vals[i : i + 1], simulated[i : i + 1])[0] <= INTEGRATION_CHECK_TOLERANCE:
                break
            err[i] = DIVERGED_ERROR
        return err

    def _own_periods(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """The hip pitch's period ``(P,)`` over the window of unretimed outputs ``y (P, N, n_simulated)``."""
        return measure_period(y[:, self.window.rows, self._rhythm_column], self.window.dt, self._level,
                              float(self.window.times[0]))[0]

    def time_factors(self, values: ArrayLike, periods: ArrayLike) -> NDArray[np.float64]:
        """The retiming factor ``(P,)`` for genomes ``values`` of hip-pitch ``periods``: ``P_ref / T``
        clipped to the search range and to the time constants' bounds (1 where there is no rhythm)."""
        vals = np.atleast_2d(np.asarray(values, dtype=float))
        lo, hi = time_factor_bounds(self.lower[self._tau_columns], self.upper[self._tau_columns],
                                    vals[:, self._tau_columns])
        with np.errstate(divide="ignore", invalid="ignore"):
            k = self.window.reference.period / np.asarray(periods, dtype=float)
        k = np.where(np.isfinite(k), k, 1.0)
        k = np.clip(k, RETIME_SEARCH_RANGE[0], RETIME_SEARCH_RANGE[1])
        return np.clip(k, np.minimum(lo, 1.0), np.maximum(hi, 1.0))

    def _window_outputs(self, values: ArrayLike) -> NDArray[np.float64]:
        """Simulated-joint outputs over the window ``(P, T_window, n_simulated)`` (retimed where
        :attr:`retimes`); NaN rows where the CPG diverged."""
        return self._simulated_and_window(values)[1]

    def _simulated_and_window(self, values: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(:meth:`_simulated`'s outputs, :meth:`_window_outputs`' from them)."""
        vals = np.atleast_2d(np.asarray(values, dtype=float))
        y = self._simulated(vals)
        if not self.retimes:
            return y, y[:, self.window.rows]
        k = self.time_factors(vals, self._own_periods(y))
        return y, time_stretched(y, self.window.dt, k, self.window.times)

    def retime_values(self, values: ArrayLike, iterations: int = RETIME_ITERATIONS) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(values with their time constants scaled, factor (P,))``: :func:`nao_cpg_env.fit.retime`
        for the simulated oscillators, each step measured on a fresh integration, each factor
        clipped as in :meth:`time_factors`. Only where :attr:`retimes`."""
        if not self.retimes:
            raise ValueError("retime_values needs period_fit='retime' and a stage that simulates the hip pitch")
        vals = np.array(np.atleast_2d(values), dtype=float)
        original = vals[:, self._tau_columns].copy()
        factor = np.ones(vals.shape[0])
        for _ in range(int(iterations)):
            k = self.time_factors(vals, self._own_periods(self._simulated(vals)))
            factor = factor * k
            vals[:, self._tau_columns] = np.clip(original * factor[:, None], self.lower[self._tau_columns],
                                                 self.upper[self._tau_columns])
        return vals, factor

    def outputs(self, values: ArrayLike) -> NDArray[np.float64]:
        """Scored-joint outputs ``(P, T_window, J)``; NaN rows where the CPG diverged."""
        return self._window_outputs(values)[:, :, self._columns]

    def period_terms(self, y_simulated: NDArray[np.float64]) -> NDArray[np.float64]:
        """The cycle objective's period term plus its period-drift term ``(P,)`` (0 for the window
        objective or where the hip pitch is not simulated), from window outputs of the simulated joints."""
        if self._rhythm_column is None:
            return np.zeros(y_simulated.shape[0])
        period, _, drift = measure_rhythm(y_simulated[:, :, self._rhythm_column], self.window.dt, self._level,
                                          float(self.window.times[0]))
        return period_term(period, self.window.reference.period) + period_drift_term(drift, self.window.reference.period)

    def amplitude_terms(self, y_simulated: NDArray[np.float64]) -> NDArray[np.float64]:
        """The cycle objective's amplitude term ``(P,)`` of the scored joints (0 for the window objective)."""
        if self.objective != "cycle":
            return np.zeros(y_simulated.shape[0])
        term = amplitude_term(y_simulated[:, :, self._columns], self.window.dt, self.window.reference.period)
        return np.nan_to_num(term, nan=0.0)  # a diverged row already scores DIVERGED_ERROR

    def periods(self, values: ArrayLike) -> NDArray[np.float64]:
        """The left hip pitch's period ``(P,)`` over the window (NaN: no rhythm or not simulated)."""
        if CPG_JOINTS.index(RHYTHM_JOINT) not in self._sim_joints:
            return np.full(np.atleast_2d(values).shape[0], np.nan)
        col = int(np.flatnonzero(self._sim_joints == CPG_JOINTS.index(RHYTHM_JOINT))[0])
        y = self._window_outputs(values)[:, :, col]  # retimed where ``retimes``: the period that is scored
        return measure_period(y, self.window.dt, rhythm_level(self.window.reference), float(self.window.times[0]))[0]

    def per_joint(self, values: ArrayLike, shift: float | None = None) -> NDArray[np.float64]:
        """Relative error per scored joint ``(P, J)`` at ``shift`` (default: the objective's), no period term."""
        target = self._target if shift is None else self.window.target(shift, self.joints)
        return window_errors(self.outputs(values), target)

    def best_shifts(self, values: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(best shift ``(P,)``, its objective ``(P,)``) over the candidate shifts."""
        if not self.search_shift:
            raise ValueError("this objective was built without search_shift=True")
        vals = np.atleast_2d(np.asarray(values, dtype=float))
        y, ys = self._simulated_and_window(vals)
        best, per_joint = self._search.best(ys[:, :, self._columns])
        return self.shifts[best], self._checked(vals, overall(per_joint) + self.period_terms(ys) + self.amplitude_terms(ys), y)

    def __call__(self, values: ArrayLike) -> NDArray[np.float64]:
        if self.search_shift:
            return self.best_shifts(values)[1]
        vals = np.atleast_2d(np.asarray(values, dtype=float))
        y, ys = self._simulated_and_window(vals)
        err = overall(window_errors(ys[:, :, self._columns], self._target)) + self.period_terms(ys) + self.amplitude_terms(ys)
        return self._checked(vals, np.asarray(err, dtype=float).reshape(-1), y)
