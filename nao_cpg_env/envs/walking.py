"""Walking figures from a simulated torso trajectory, and fall detection.

One implementation for every consumer (the environments, the population
evaluator, playback scripts). Inputs are plain arrays sampled every physics
step: the torso (free-joint) position ``(T, 3)`` and orientation quaternion
``(T, 4)`` in MuJoCo's ``(w, x, y, z)`` order, and the summed absolute
mechanical power of the actuators ``(T,)``. The world is z-up and the robot
faces +x at the start; yaw is positive to the left (counter-clockwise seen from
above), so NAO's right turn of the circular gait is a negative yaw.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.paper import GAIT_PERIOD

#: Torso (root body) height below which the robot counts as fallen, metres.
#: Standing, NAO's torso origin is about 0.31-0.33 m above the soles; 0.20 m is
#: a deep crouch or a fall.
MIN_TORSO_HEIGHT: float = 0.20
#: Tilt of the torso's z-axis from the vertical above which the robot counts as fallen, radians (~46 deg).
MAX_TORSO_TILT: float = 0.8
#: Steps per gait cycle (the paper's cycle is two steps).
STEPS_PER_CYCLE: int = 2


def _per_quaternion(rows_kernel, quat: ArrayLike) -> NDArray[np.float64]:
    """``rows_kernel(q (N, 4), out (N,))`` over quaternions ``(..., 4)``, as an array ``(...)``."""
    q = np.ascontiguousarray(quat, dtype=float)
    if q.shape[-1:] != (4,):
        raise ValueError(f"quaternions must have a last axis of 4 (w, x, y, z), got shape {q.shape}")
    out = np.empty(q.shape[:-1])
    rows_kernel(q.reshape(-1, 4), out.reshape(-1))
    return out


def quat_tilt(quat: ArrayLike) -> NDArray[np.float64]:
    """Angle between the body z-axis and the world z-axis, radians, for ``(..., 4)`` ``(w, x, y, z)`` quaternions."""
    return _per_quaternion(_tilt_rows, quat)


@njit(cache=True, fastmath=False)
def _tilt_rows(q, out):
    for i in range(q.shape[0]):
        w, x, y, z = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        norm2 = ((w * w + x * x) + y * y) + z * z
        c = 1.0 - 2.0 * (x * x + y * y) / max(norm2, 1e-300)
        out[i] = math.acos(1.0 if c > 1.0 else -1.0 if c < -1.0 else c)  # NaN stays NaN


def quat_yaw(quat: ArrayLike) -> NDArray[np.float64]:
    """Heading of the body x-axis projected on the ground, radians in (-pi, pi], for ``(..., 4)`` quaternions."""
    return _per_quaternion(_yaw_rows, quat)


@njit(cache=True, fastmath=False)
def yaw_of(w: float, x: float, y: float, z: float) -> float:
    """:func:`quat_yaw` of one quaternion (compiled; for kernels)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@njit(cache=True, fastmath=False)
def _yaw_rows(q, out):
    for i in range(q.shape[0]):
        out[i] = yaw_of(q[i, 0], q[i, 1], q[i, 2], q[i, 3])


def check_fall_thresholds(min_torso_height: float, max_torso_tilt: float) -> tuple[float, float]:
    """The fall thresholds as floats; ``ValueError`` for a NaN or a tilt <= 0 (``-inf`` / ``inf`` switch a check off)."""
    if np.isnan(min_torso_height) or min_torso_height == np.inf:
        raise ValueError(f"min_torso_height must be a height in metres (or -inf: no height check), got {min_torso_height!r}")
    if np.isnan(max_torso_tilt) or not max_torso_tilt > 0:
        raise ValueError(f"max_torso_tilt must be an angle > 0 rad (or inf: no tilt check), got {max_torso_tilt!r}")
    return float(min_torso_height), float(max_torso_tilt)


def fall_index(
    height: ArrayLike,
    tilt: ArrayLike,
    *,
    min_height: float = MIN_TORSO_HEIGHT,
    max_tilt: float = MAX_TORSO_TILT,
) -> int:
    """Index of the first sample with the torso too low, too tilted or non-finite; ``-1`` if none."""
    return int(fall_indices(np.ravel(height)[None], np.ravel(tilt)[None], min_height=min_height, max_tilt=max_tilt)[0])


def fall_indices(height: ArrayLike, tilt: ArrayLike, *, min_height: float = MIN_TORSO_HEIGHT,
                 max_tilt: float = MAX_TORSO_TILT) -> NDArray[np.intp]:
    """:func:`fall_index` of each row of ``height``, ``tilt`` ``(n, T)``, ``(n,)``."""
    h = np.asarray(height, dtype=float)
    t = np.asarray(tilt, dtype=float)
    with np.errstate(invalid="ignore"):
        bad = ~(np.isfinite(h) & np.isfinite(t)) | (h < min_height) | (t > max_tilt)
    if bad.shape[-1] == 0:
        return np.full(bad.shape[:-1], -1, dtype=np.intp)
    return np.where(bad.any(axis=-1), np.argmax(bad, axis=-1), -1).astype(np.intp)


@dataclass(frozen=True)
class WalkingMetrics:
    """Figures of one walk, measured over its walking window (see :func:`walking_metrics`)."""

    #: Displacement along the initial heading, metres.
    forward_distance: float
    #: Displacement perpendicular to the initial heading (left positive), metres.
    lateral_drift: float
    #: Distance travelled along the torso's own heading (arc length of a turning walk), metres.
    path_distance: float
    #: Heading change, unwrapped, radians (left positive).
    yaw: float
    #: ``yaw`` divided by the steps walked (``duration / (GAIT_PERIOD / 2)``), radians per step.
    yaw_per_step: float
    #: Integral of the summed absolute actuator power, joules.
    energy: float
    #: Mean torso height, metres.
    mean_torso_height: float
    #: Mean torso tilt from the vertical, radians.
    mean_tilt: float
    #: Length of the window measured, seconds.
    duration: float

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def walking_metrics(
    position: ArrayLike,
    quat: ArrayLike,
    power: ArrayLike,
    dt: float,
    *,
    gait_period: float = GAIT_PERIOD,
) -> WalkingMetrics:
    """Walking figures of a torso trajectory sampled every ``dt`` seconds.

    ``position`` ``(T, 3)``, ``quat`` ``(T, 4)``, ``power`` ``(T,)``. Distances are
    measured from the first to the last sample, in the frame of the first sample's
    heading; the window's duration is ``(T - 1) * dt``. An empty or one-sample
    window gives zeros.
    """
    p = np.asarray(position, dtype=float)
    q = np.asarray(quat, dtype=float)
    w = np.asarray(power, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"position must be (T, 3), got shape {p.shape}")
    if q.shape != (p.shape[0], 4):
        raise ValueError(f"quat must be ({p.shape[0]}, 4) like position, got shape {q.shape}")
    if w.shape != (p.shape[0],):
        raise ValueError(f"power must be ({p.shape[0]},) like position, got shape {w.shape}")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    n = p.shape[0]
    if n < 2:
        h = float(p[0, 2]) if n else 0.0
        tilt = float(quat_tilt(q[0])) if n else 0.0
        return WalkingMetrics(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, h, tilt, 0.0)
    heading = np.unwrap(quat_yaw(q))
    c0, s0 = np.cos(heading[0]), np.sin(heading[0])
    disp = p[-1, :2] - p[0, :2]
    forward = c0 * disp[0] + s0 * disp[1]
    lateral = -s0 * disp[0] + c0 * disp[1]
    steps = np.diff(p[:, :2], axis=0)
    mid_heading = 0.5 * (heading[1:] + heading[:-1])
    path = float(np.sum(steps[:, 0] * np.cos(mid_heading) + steps[:, 1] * np.sin(mid_heading)))
    yaw = float(heading[-1] - heading[0])
    duration = (n - 1) * dt
    n_steps = duration / (gait_period / STEPS_PER_CYCLE)
    return WalkingMetrics(
        forward_distance=float(forward),
        lateral_drift=float(lateral),
        path_distance=path,
        yaw=yaw,
        yaw_per_step=yaw / n_steps,
        energy=float(np.sum(w[1:]) * dt),
        mean_torso_height=float(np.mean(p[:, 2])),
        mean_tilt=float(np.mean(quat_tilt(q))),
        duration=float(duration),
    )


# ---------------------------------------------------------------- gait quality
#: Floor force above which a foot counts as loaded (in stance), N. Below it, the foot is in swing.
LOAD_THRESHOLD: float = 10.0
#: An actuator force of at least this fraction of its limit counts as saturated (the servo clamps exactly).
SATURATION_FRACTION: float = 1.0 - 1e-6
#: Foot order of the per-foot figures.
FEET: tuple[str, str] = ("left", "right")


class ActuatorTally:
    """Actuator figures of ``n`` simulations, added up chunk by chunk over each one's walking window.

    ``force_limit`` / ``velocity_limit``: per actuator, N*m and rad/s. Per simulation:
    samples counted, saturated samples per actuator, peak speed per actuator and the
    positive mechanical work ``sum_t sum_j max(f_j v_j, 0) dt``, J.
    """

    def __init__(self, n: int, n_actuators: int, force_limit: ArrayLike, velocity_limit: ArrayLike, dt: float):
        self.force_limit = np.asarray(force_limit, dtype=float)
        self.velocity_limit = np.asarray(velocity_limit, dtype=float)
        if self.force_limit.shape != (n_actuators,) or self.velocity_limit.shape != (n_actuators,):
            raise ValueError(f"force_limit and velocity_limit must have {n_actuators} entries")
        self.dt = float(dt)
        self.samples = np.zeros(n)
        self.saturated = np.zeros((n, n_actuators))
        self.peak_speed = np.zeros((n, n_actuators))
        self.positive_work = np.zeros(n)

    def add(self, ids: ArrayLike, force: ArrayLike, velocity: ArrayLike, valid: ArrayLike) -> None:
        """Add samples ``(len(ids), t, n_actuators)`` of simulations ``ids``; ``valid (len(ids), t)`` selects the counted ones."""
        f = np.ascontiguousarray(force, dtype=float)
        v = np.ascontiguousarray(velocity, dtype=float)
        ok = np.ascontiguousarray(valid, dtype=np.bool_)
        rows = np.ascontiguousarray(ids, dtype=np.intp).reshape(-1)
        n_act = self.force_limit.size
        if f.shape != (rows.size, ok.shape[-1], n_act) or v.shape != f.shape or ok.shape != f.shape[:2]:
            raise ValueError(f"force, velocity (len(ids), t, {n_act}) and valid (len(ids), t) do not match: "
                             f"{f.shape}, {v.shape}, {ok.shape}")
        _tally_rows(rows, f, v, ok, SATURATION_FRACTION * self.force_limit, self.dt,
                    self.samples, self.saturated, self.peak_speed, self.positive_work)

    def figures(self, i: int) -> dict[str, Any]:
        """Simulation ``i``: ``positive_work`` (J), ``torque_saturation`` and ``peak_speed_ratio`` (per actuator)."""
        n = max(self.samples[i], 1.0)
        return {
            "positive_work": float(self.positive_work[i]),
            "torque_saturation": self.saturated[i] / n,
            "peak_speed_ratio": self.peak_speed[i] / self.velocity_limit,
        }


@njit(cache=True, fastmath=False)
def _tally_rows(rows, f, v, ok, saturation, dt, samples, saturated, peak_speed, positive_work):
    """:meth:`ActuatorTally.add` in place (the work summed in time order, actuator by actuator)."""
    for r in range(rows.shape[0]):
        i = rows[r]
        work = 0.0
        for t in range(f.shape[1]):
            if not ok[r, t]:
                continue
            samples[i] += 1.0
            for j in range(f.shape[2]):
                if abs(f[r, t, j]) >= saturation[j]:
                    saturated[i, j] += 1.0
                speed = abs(v[r, t, j])
                if speed > peak_speed[i, j]:
                    peak_speed[i, j] = speed
                p = f[r, t, j] * v[r, t, j]
                if p > 0.0:
                    work += p
        positive_work[i] += work * dt


def actuator_figures(force: ArrayLike, velocity: ArrayLike, force_limit: ArrayLike, velocity_limit: ArrayLike,
                     dt: float) -> dict[str, Any]:
    """:class:`ActuatorTally` figures of one trajectory: ``force``, ``velocity`` ``(T, n_actuators)``, all samples counted."""
    f = np.asarray(force, dtype=float)
    if f.ndim != 2 or np.shape(velocity) != f.shape:
        raise ValueError(f"force and velocity must both be (T, n_actuators), got {f.shape} and {np.shape(velocity)}")
    tally = ActuatorTally(1, f.shape[1], force_limit, velocity_limit, dt)
    tally.add([0], f[None], np.asarray(velocity, dtype=float)[None], np.ones((1, f.shape[0]), dtype=bool))
    return tally.figures(0)


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """``(start, stop)`` of each run of True in ``mask`` that neither starts at the first sample nor reaches the last."""
    m = np.concatenate([[False], mask.astype(bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2]) if a > 0 and b < mask.size]


@dataclass(frozen=True)
class GaitFigures:
    """Foot figures of one walk (per foot: ``(left, right)``); see :func:`gait_figures`."""

    #: Swings: unloaded runs that start and end inside the window (a broken swing counts each piece).
    swing_count: tuple[int, int]
    #: Fraction of the window the foot is unloaded.
    airborne_fraction: tuple[float, float]
    #: Per gait cycle, the highest point the foot box's lowest corner reaches while unloaded;
    #: min / median over the cycles, mm (0 for a cycle in which the foot never unloads).
    clearance_min_mm: tuple[float, float]
    clearance_median_mm: tuple[float, float]
    #: Horizontal path of the sole site while loaded, mm per gait cycle.
    slip_mm_per_cycle: tuple[float, float]
    #: Per gait cycle, the absolute net heading change of the foot while loaded (its stance pivot);
    #: mean over the cycles, rad.
    stance_pivot: tuple[float, float]
    #: Per gait cycle, how far the foot lands ahead of the other foot (along their mean heading) at
    #: the end of its longest swing; median over the cycles, m.
    step_length: tuple[float, float]
    #: ``|L_left - L_right| / mean(|L_left|, |L_right|)`` of the step lengths (0 if both are 0).
    step_length_asymmetry: float
    #: Fractions of the window with both feet loaded / exactly one.
    double_support_fraction: float
    single_support_fraction: float
    #: Time the two foot boxes touch, s.
    foot_contact_time: float

    def as_dict(self) -> dict[str, float]:
        """Flat ``{name: value}``; per-foot figures as ``<name>_left`` and ``<name>_right``."""
        out: dict[str, float] = {}
        for k, v in asdict(self).items():
            if isinstance(v, (tuple, list)):
                out.update({f"{k}_{foot}": float(x) for foot, x in zip(FEET, v)})
            else:
                out[k] = float(v)
        return out


def gait_cycles(n: int, dt: float, gait_period: float = GAIT_PERIOD) -> list[tuple[int, int]]:
    """``(start, stop)`` sample ranges of the complete gait cycles of an ``n``-sample window (the whole
    window as one if it holds none)."""
    per = max(int(round(gait_period / dt)), 1)
    k = n // per
    return [(i * per, (i + 1) * per) for i in range(k)] if k else [(0, n)]


def gait_figures(
    low_z: ArrayLike,
    sole_xy: ArrayLike,
    foot_yaw: ArrayLike,
    foot_force: ArrayLike,
    feet_touch: ArrayLike,
    dt: float,
    *,
    gait_period: float = GAIT_PERIOD,
    load_threshold: float = LOAD_THRESHOLD,
) -> GaitFigures:
    """Foot figures of a walking window sampled every ``dt``: per foot ``[left, right]``, the lowest
    foot-box corner height ``(T, 2)`` m, the sole site's ground position ``(T, 2, 2)``, the foot's
    heading ``(T, 2)``, the floor force ``(T, 2)`` N, and whether the feet touch ``(T,)``.

    A foot is loaded while its force exceeds ``load_threshold``. The per-cycle figures use the
    window's complete gait cycles counted from its first sample (:func:`gait_cycles`).
    """
    z = np.asarray(low_z, dtype=float)
    xy = np.asarray(sole_xy, dtype=float)
    yaw = np.asarray(foot_yaw, dtype=float)
    force = np.asarray(foot_force, dtype=float)
    touch = np.asarray(feet_touch, dtype=float)
    n = z.shape[0]
    if z.shape != (n, 2) or xy.shape != (n, 2, 2) or yaw.shape != (n, 2) or force.shape != (n, 2) or touch.shape != (n,):
        raise ValueError(f"foot channels must be (T, 2), (T, 2, 2), (T, 2), (T, 2), (T,); got {z.shape}, {xy.shape}, "
                         f"{yaw.shape}, {force.shape}, {touch.shape}")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    if n < 2:
        zero2 = (0.0, 0.0)
        return GaitFigures((0, 0), zero2, zero2, zero2, zero2, zero2, zero2, 0.0, 0.0, 0.0, 0.0)
    loaded = force > load_threshold
    cycles = gait_cycles(n, dt, gait_period)
    n_cycles = (n - 1) * dt / gait_period
    heading = np.unwrap(yaw, axis=0)
    mean_heading = 0.5 * (heading[:, 0] + heading[:, 1])
    swings, air, c_min, c_med, slip, pivot, length = [], [], [], [], [], [], []
    for k in range(2):
        unloaded = ~loaded[:, k]
        swings.append(len(_runs(unloaded)))
        air.append(float(np.mean(unloaded)))
        peaks = [float(np.max(z[a:b, k][unloaded[a:b]])) if unloaded[a:b].any() else 0.0 for a, b in cycles]
        c_min.append(1e3 * min(peaks))
        c_med.append(1e3 * float(np.median(peaks)))
        both = loaded[1:, k] & loaded[:-1, k]
        slip.append(1e3 * float(np.sum(np.linalg.norm(np.diff(xy[:, k], axis=0), axis=-1)[both])) / n_cycles)
        turn = np.where(both, np.diff(heading[:, k]), 0.0)
        pivot.append(float(np.mean([abs(np.sum(turn[a : max(b - 1, a)])) for a, b in cycles])))
        steps = []
        all_runs = _runs(unloaded)
        ends = [s1 for _, s1 in all_runs]  # increasing
        for a, b in cycles:
            runs = all_runs[bisect.bisect_right(ends, a) : bisect.bisect_right(ends, b)]  # swings that land in this cycle
            if runs:
                land = max(runs, key=lambda r: r[1] - r[0])[1]
                c, s = np.cos(mean_heading[land]), np.sin(mean_heading[land])
                d = xy[land, k] - xy[land, 1 - k]
                steps.append(float(c * d[0] + s * d[1]))
        length.append(float(np.median(steps)) if steps else 0.0)
    mean_length = 0.5 * (abs(length[0]) + abs(length[1]))
    n_loaded = loaded.sum(axis=1)
    return GaitFigures(
        swing_count=(swings[0], swings[1]),
        airborne_fraction=(air[0], air[1]),
        clearance_min_mm=(c_min[0], c_min[1]),
        clearance_median_mm=(c_med[0], c_med[1]),
        slip_mm_per_cycle=(slip[0], slip[1]),
        stance_pivot=(pivot[0], pivot[1]),
        step_length=(length[0], length[1]),
        step_length_asymmetry=abs(length[0] - length[1]) / mean_length if mean_length > 0 else 0.0,
        double_support_fraction=float(np.mean(n_loaded == 2)),
        single_support_fraction=float(np.mean(n_loaded == 1)),
        foot_contact_time=float(np.sum(touch[1:] > 0) * dt),
    )


def lateral_drift_per_metre(lateral_drift: float, path_distance: float) -> float:
    """Sideways drift per metre walked along the path (``inf`` when the path is under 1 mm)."""
    return float(lateral_drift / path_distance) if abs(path_distance) >= 1e-3 else float("inf")


def heading_error_per_cycle(yaw: float, duration: float, target_yaw_per_step: float, gait_period: float = GAIT_PERIOD) -> float:
    """Heading change per gait cycle minus the gait's target (two steps of ``target_yaw_per_step``), rad."""
    if not duration > 0:
        return 0.0
    return float(yaw / (duration / gait_period) - STEPS_PER_CYCLE * target_yaw_per_step)


def cost_of_transport(positive_work: float, mass: float, gravity: float, distance: float) -> float:
    """Positive actuator work / (m g |distance|), dimensionless (``inf`` under 1 mm of distance)."""
    d = abs(distance)
    return float(positive_work / (mass * gravity * d)) if d >= 1e-3 else float("inf")


def cycle_chord_per_cycle(position: ArrayLike, dt: float, gait_period: float = GAIT_PERIOD) -> float:
    """The horizontal distance the torso makes good in one gait period, ``|p(t + T) - p(t)|``, averaged
    over the starts ``t`` of a window ``(T, 3)`` (whole periods of them where the window holds one; 0 with
    less than one period). For a turning gait this is the path made good per cycle, which the arc length
    along the torso's heading (``path_distance``) misses when it turns on the spot with sideways steps;
    averaged over the starts it does not depend on the gait phase at which the window opens, where the
    chord between cycle starts cut at one phase does (the torso sways toward and away from the centre of
    its circle within each cycle; docs/robustness.md, "The path figure")."""
    p = np.asarray(position, dtype=float)
    per = max(int(round(gait_period / dt)), 1)
    starts = p.shape[0] - per
    if starts <= 0:
        return 0.0
    if starts >= per:
        starts -= starts % per
    return float(np.mean(np.linalg.norm(p[per:per + starts, :2] - p[:starts, :2], axis=-1)))
