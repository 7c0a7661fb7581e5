"""The rule for the four leg joints the paper's CPG does not drive, defined once.

The paper's network drives eight joints (:data:`~nao_cpg_env.joints.CPG_JOINTS`).
Our completion of its method fills in the other four (:data:`NON_CPG_LEG_JOINTS`)
from the CPG's own outputs and its own clock, so the CPG stays the only
pattern generator:

- **HipYawPitch** (one motor for both legs) = a periodic profile looked up by
  the gait phase: zero for straight walking, the reference's own profile for
  circular walking (NAO cannot turn with it held at 0: the feet stay parallel
  to the torso).
- **AnkleRoll** of each leg = the angle that keeps that sole's lateral axis
  horizontal given the leg's HipYawPitch, HipRoll and pitch sum
  (:func:`~nao_cpg_env.kinematics.sole_level_ankle_roll`; with
  HipYawPitch = 0 and a level foot this is exactly ``-HipRoll``), plus a
  periodic offset looked up by the gait phase: the reference's servo
  feed-forward for that joint (:mod:`nao_cpg_env.reference.feedforward`; the
  CPG's own hip-roll output carries the hip's feed-forward, which the
  sole-level term would otherwise mirror into the ankle).

The phase comes from the CPG's left hip-pitch output by :func:`estimate_phase`
(upward crossings of its running mean), so no second clock is needed. The
reference gaits are generated under this same rule: their HipYawPitch and
AnkleRoll columns are what this rule returns for their eight CPG columns.

**Rate limit.** When the estimator resets at a crossing, the phase jumps, and so do
the phase-looked-up HipYawPitch and AnkleRoll offsets. No target the robot is given
may step by more than the joint's published velocity limit times the control period
(:func:`velocity_limits`, :func:`limit_target_steps`); the environments and the
controller seam apply this after the rule.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from .paths import asset_path
from .joints import CPG_JOINTS, LEG_JOINTS
from .nao_facts import joint_velocity_limit
from .paper import GAIT_PERIOD, GAITS
from .kinematics import sole_level_roll_scalar

_CPG_INDEX = {name: i for i, name in enumerate(CPG_JOINTS)}
#: Per leg: (offset column, side sign, CPG indices of HipRoll/HipPitch/KneePitch/AnklePitch,
#: LEG_JOINTS indices of HipYawPitch/HipRoll/AnkleRoll/HipPitch/KneePitch/AnklePitch).
_LEG_LAYOUT = tuple(
    (k, sign, tuple(_CPG_INDEX[leg + j] for j in ("HipRoll", "HipPitch", "KneePitch", "AnklePitch")),
     tuple(LEG_JOINTS.index(leg + j) for j in ("HipYawPitch", "HipRoll", "AnkleRoll", "HipPitch", "KneePitch", "AnklePitch")))
    for k, (leg, sign) in enumerate((("L", 1.0), ("R", -1.0)))
)
#: :data:`_LEG_LAYOUT` for the compiled rule: per leg (left, right) the side sign, the CPG columns of
#: HipRoll/HipPitch/KneePitch/AnklePitch and the LEG_JOINTS columns of HipYawPitch/HipRoll/AnkleRoll/
#: HipPitch/KneePitch/AnklePitch.
_SIGNS = np.array([leg[1] for leg in _LEG_LAYOUT])
_CPG_COLUMNS = np.array([leg[2] for leg in _LEG_LAYOUT], dtype=np.intp)
_LEG_COLUMNS = np.array([leg[3] for leg in _LEG_LAYOUT], dtype=np.intp)


@njit(cache=True)
def _lookup(profile, phase):
    """Linear interpolation of ``profile`` (samples at phase k/N) at one ``phase``, wrapping at 1."""
    n = profile.shape[0]
    x = (phase % 1.0) * n
    floor_x = math.floor(x)
    i0 = int(floor_x) % n
    frac = x - floor_x
    return profile[i0] * (1 - frac) + profile[(i0 + 1) % n] * frac


@njit(cache=True)
def _lookup_rows(profile, phase, out):
    for i in range(phase.shape[0]):
        out[i] = _lookup(profile, phase[i])


def _periodic_lookup(profile: NDArray[np.float64], phase: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear interpolation of ``profile`` (samples at phase k/N) at ``phase`` (any shape), wrapping at 1."""
    ph = np.ascontiguousarray(phase, dtype=float)
    out = np.empty(ph.size)
    _lookup_rows(np.ascontiguousarray(profile, dtype=float), ph.reshape(-1), out)
    return out.reshape(ph.shape)


@njit(cache=True)
def _rule_rows(y, phase, hyp_profile, offsets, out):
    """The rule of samples ``y (N, 8)`` at ``phase (N,)`` into ``out (N, 12)``; an empty profile is 0."""
    for i in range(y.shape[0]):
        hyp = _lookup(hyp_profile, phase[i]) if hyp_profile.shape[0] else 0.0
        for k in range(2):
            roll, hip = y[i, _CPG_COLUMNS[k, 0]], y[i, _CPG_COLUMNS[k, 1]]
            knee, ankle = y[i, _CPG_COLUMNS[k, 2]], y[i, _CPG_COLUMNS[k, 3]]
            ankle_roll = sole_level_roll_scalar(hyp, roll, 0.0 + hip + knee + ankle, _SIGNS[k])
            if offsets.shape[0]:
                ankle_roll = ankle_roll + _lookup(offsets[:, k], phase[i])
            c = _LEG_COLUMNS[k]
            out[i, c[0]], out[i, c[1]], out[i, c[2]] = hyp, roll, ankle_roll
            out[i, c[3]], out[i, c[4]], out[i, c[5]] = hip, knee, ankle


@dataclass(frozen=True)
class LegTargetRule:
    """Maps the 8 CPG joint angles and a gait phase to the 12 leg joint targets.

    ``hip_yaw_pitch_profile``: HipYawPitch over one cycle, sampled at phases k/N
    (``None`` = held at 0 without needing a phase). ``ankle_roll_offset_profile``:
    ``(N, 2)`` offsets added to the [left, right] sole-level ankle rolls (``None`` = 0).
    ``hip_crossing_phase``: the gait phase at which the left hip pitch rises through
    its cycle mean (used by :func:`estimate_phase`).
    """

    hip_yaw_pitch_profile: NDArray[np.float64] | None = None
    hip_crossing_phase: float = 0.0
    name: str = "straight"
    ankle_roll_offset_profile: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        # the profiles as the compiled rule takes them: contiguous, an empty one for None
        hyp, off = self.hip_yaw_pitch_profile, self.ankle_roll_offset_profile
        object.__setattr__(self, "_profiles", (np.zeros(0) if hyp is None else np.ascontiguousarray(hyp, dtype=float),
                                               np.zeros((0, 2)) if off is None else np.ascontiguousarray(off, dtype=float)))

    @property
    def needs_phase(self) -> bool:
        """Whether the rule's output depends on the gait phase."""
        return self.hip_yaw_pitch_profile is not None or self.ankle_roll_offset_profile is not None

    def hip_yaw_pitch(self, phase: ArrayLike) -> NDArray[np.float64]:
        """HipYawPitch at ``phase`` (any shape)."""
        phase = np.asarray(phase, dtype=float)
        if self.hip_yaw_pitch_profile is None:
            return np.zeros_like(phase)
        return _periodic_lookup(np.asarray(self.hip_yaw_pitch_profile, dtype=float), phase)

    def __call__(self, cpg_angles: ArrayLike, phase: ArrayLike) -> NDArray[np.float64]:
        """Leg targets ``(..., T, 12)`` (LEG_JOINTS order) from ``cpg_angles (..., T, 8)`` and ``phase (..., T)``."""
        y = np.asarray(cpg_angles, dtype=float)
        ph = np.asarray(phase, dtype=float)
        if y.shape[-1:] != (len(CPG_JOINTS),):
            raise ValueError(f"cpg_angles must have a last axis of {len(CPG_JOINTS)} joints {CPG_JOINTS}, got shape {y.shape}")
        if ph.shape != y.shape[:-1]:
            raise ValueError(f"phase must have shape {y.shape[:-1]} (cpg_angles less its joint axis), got {ph.shape}")
        flat_phase = np.ascontiguousarray(ph.reshape(-1))
        if not np.all(np.isfinite(flat_phase)):
            raise ValueError("phase contains NaN or infinite values")
        out = np.empty(ph.shape + (len(LEG_JOINTS),))
        _rule_rows(np.ascontiguousarray(y.reshape(-1, len(CPG_JOINTS))), flat_phase, *self._profiles,
                   out.reshape(-1, len(LEG_JOINTS)))
        return out


    def to_json_dict(self) -> dict:
        return {
            "name": self.name,
            "hip_crossing_phase": self.hip_crossing_phase,
            "hip_yaw_pitch_profile": None if self.hip_yaw_pitch_profile is None else [round(float(v), 9) for v in self.hip_yaw_pitch_profile],
            "ankle_roll_offset_profile": None
            if self.ankle_roll_offset_profile is None
            else [[round(float(v), 9) for v in row] for row in self.ankle_roll_offset_profile],
        }


def rule_from_json(path: str | Path) -> LegTargetRule:
    """Read a rule from a reference params JSON (its ``"target_rule"`` entry)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"rule file {path} not found")
    data = json.loads(path.read_text())
    if "target_rule" not in data:
        raise ValueError(f"{path} has no 'target_rule' entry")
    rule = data["target_rule"]
    profile = rule.get("hip_yaw_pitch_profile")
    ankle = rule.get("ankle_roll_offset_profile")
    if ankle is not None and np.asarray(ankle).shape[-1:] != (2,):
        raise ValueError(f"{path}: target_rule.ankle_roll_offset_profile must be rows of [left, right]")
    return LegTargetRule(
        None if profile is None else np.asarray(profile, dtype=float),
        float(rule.get("hip_crossing_phase", 0.0)),
        str(rule.get("name", path.stem)),
        None if ankle is None else np.asarray(ankle, dtype=float),
    )


def rule_for_gait(gait: str) -> LegTargetRule:
    """The rule the shipped reference ``gait`` ('straight' or 'circular') was generated under."""
    if gait not in GAITS:
        raise ValueError(f"gait must be 'straight' or 'circular', got {gait!r}")
    return rule_from_json(asset_path("reference", f"{gait}_params.json"))


def leg_targets(cpg_angles: ArrayLike, phase: ArrayLike, gait: str | LegTargetRule = "straight") -> NDArray[np.float64]:
    """Shortcut: ``rule_for_gait(gait)(cpg_angles, phase)``."""
    rule = gait if isinstance(gait, LegTargetRule) else rule_for_gait(gait)
    return rule(cpg_angles, phase)


def estimate_phase(left_hip_pitch: ArrayLike, dt: float, crossing_phase: float = 0.0, nominal_period: float = GAIT_PERIOD, initial_phase: float = 0.0) -> NDArray[np.float64]:
    """Gait phase in [0, 1) of left hip-pitch signals ``(..., T)`` (CPG output or sensor), per sample.

    The signal's mean over the last ``nominal_period`` is tracked; at each upward crossing of that
    mean (time found by linear interpolation) the phase is reset to ``crossing_phase`` and the
    period estimate becomes the time since the previous crossing (clamped to 0.5-2 x nominal).
    Between crossings the phase advances at ``1 / period``. Crossings are looked for once a full
    nominal period of samples is in; before the first one the phase runs at the nominal rate from
    ``initial_phase``. Crossings closer than half a period to the last are ignored. Causal: sample
    ``t`` depends on samples up to ``t`` only (its online form, sample by sample for a whole
    population, is :class:`nao_cpg_env.controllers.PhaseTracker`)."""
    y = np.asarray(left_hip_pitch, dtype=float)
    if y.ndim == 0 or y.shape[-1] < 2:
        raise ValueError(f"left_hip_pitch must have a time axis of at least 2 samples, got shape {y.shape}")
    if not dt > 0 or not nominal_period > 0:
        raise ValueError(f"dt and nominal_period must be > 0, got {dt}, {nominal_period}")
    flat = y.reshape(-1, y.shape[-1])
    window = max(int(round(nominal_period / dt)), 2)
    out = np.empty_like(flat)
    _phase_rows(np.ascontiguousarray(flat), float(dt), window, float(crossing_phase), float(nominal_period),
                float(initial_phase % 1.0), out)
    return out.reshape(y.shape)


@njit(cache=True, fastmath=False)
def _phase_rows(signal, dt, window, crossing_phase, nominal_period, phase0, out):
    """:func:`estimate_phase` of ``signal (B, T)`` into ``out``, one row at a time."""
    b, n_t = signal.shape
    lo_period, hi_period = 0.5 * nominal_period, 2 * nominal_period
    csum = np.empty(n_t + 1)
    value = np.empty(n_t)
    for row in range(b):
        csum[0] = 0.0
        for t in range(n_t):  # running sum, then the mean over the last `window` samples removed
            csum[t + 1] = csum[t] + signal[row, t]
        for t in range(n_t):
            lo = max(t + 1 - window, 0)
            value[t] = signal[row, t] - (csum[t + 1] - csum[lo]) / (t + 1 - lo)
        phase = phase0
        period = nominal_period
        last = np.nan
        for t in range(n_t):
            if t > 0:
                phase = (phase + dt / period) % 1.0
                if t + 1 >= window:
                    prev, cur = value[t - 1], value[t]
                    if prev < 0 and cur >= 0:
                        t_cross = t * dt - dt * (cur / (cur - prev) if cur != prev else 0.0)
                        if np.isnan(last) or t_cross - last > 0.5 * period:
                            if not np.isnan(last):
                                period = min(max(t_cross - last, lo_period), hi_period)
                            last = t_cross
                            phase = (crossing_phase + (t * dt - t_cross) / period) % 1.0
            out[row, t] = phase


# ------------------------------------------------------------------ rate limit
def velocity_limits(joints: tuple[str, ...] | list[str] = LEG_JOINTS) -> NDArray[np.float64]:
    """The published velocity limit of each joint in ``joints``, rad/s (from :mod:`nao_cpg_env.nao_facts`)."""
    return np.array([joint_velocity_limit(j) for j in joints])


def limit_target_steps(targets: ArrayLike, previous: ArrayLike, max_step: ArrayLike) -> NDArray[np.float64]:
    """Target sequences ``(..., T, J)`` with every step from the one before clipped to ``±max_step (J,)``.

    ``previous`` ``(..., J)`` is the target in force before the first sample. The result
    follows ``targets`` exactly wherever they move slower than the limit, and catches up
    at the limit after a jump. A non-finite target passes through as NaN (the physics
    then flags the rollout as failed).
    """
    x = np.asarray(targets, dtype=float)
    prev = np.asarray(previous, dtype=float)
    step = np.asarray(max_step, dtype=float)
    if x.ndim < 2 or prev.shape != x.shape[:-2] + x.shape[-1:]:
        raise ValueError(f"targets (..., T, J) and previous (..., J) do not match: {x.shape} vs {prev.shape}")
    if step.shape != x.shape[-1:] or not np.all(step > 0):
        raise ValueError(f"max_step must be {x.shape[-1:]} positive steps, got {step!r}")
    flat = np.ascontiguousarray(x.reshape(-1, x.shape[-2], x.shape[-1]))
    out = np.empty_like(flat)
    _limit_rows(flat, np.ascontiguousarray(prev.reshape(-1, x.shape[-1])), step, out)
    return out.reshape(x.shape)


@njit(cache=True, fastmath=False)
def _limit_rows(x, prev, step, out):
    b, n_t, n_j = x.shape
    for r in range(b):
        for j in range(n_j):
            last = prev[r, j]
            s = step[j]
            for t in range(n_t):
                v = x[r, t, j]
                if not np.isfinite(last):
                    last = v
                elif v > last + s:
                    last = last + s
                elif v < last - s:
                    last = last - s
                else:
                    last = v
                out[r, t, j] = last
