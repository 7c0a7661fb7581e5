"""Footstep plan, ZMP reference and swing-foot trajectories of a periodic walk.

Timeline: ``stand_time`` of standing, then steps of ``period / 2`` each, every
step a double-support phase (weight moves onto the foot that just landed)
followed by a single-support phase in which the other foot swings. Step 1
swings the left foot. The walk follows a path: each step advances the path
pose by ``step_length`` along its heading and turns it by ``turn_per_step``
(negative turns right); the swing foot lands ``foot_separation / 2`` beside
the path pose of its step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..nao_facts import foot_outline
from ..kinematics import rot_z

#: Foot outline relative to the ankle/sole frame, metres (Aldebaran's documentation, read from
#: the shipped facts): x from -0.047 to +0.110; inner edge 0.038 m, outer edge 0.050 m from the ankle.
FOOT_BACK: float = -foot_outline()["x_min"]
FOOT_FRONT: float = foot_outline()["x_max"]
FOOT_INNER: float = -foot_outline()["left_y_min"]
FOOT_OUTER: float = foot_outline()["left_y_max"]


#: The blends :func:`smooth_step` knows.
BLEND_PROFILES: tuple[str, ...] = ("cosine", "minjerk", "linear")


def smooth_step(tau: NDArray[np.float64], profile: str) -> NDArray[np.float64]:
    """Monotone 0 -> 1 blend of ``tau`` in [0, 1]: 'cosine' (half cosine), 'minjerk' (quintic) or 'linear'."""
    tau = np.clip(tau, 0.0, 1.0)
    if profile == "cosine":
        return 0.5 - 0.5 * np.cos(np.pi * tau)
    if profile == "minjerk":
        return tau**3 * (10 - 15 * tau + 6 * tau * tau)
    if profile == "linear":
        return tau
    raise ValueError(f"unknown profile {profile!r}; use one of {BLEND_PROFILES}")


@dataclass(frozen=True)
class FootstepPlan:
    """Footholds ``(n_steps + 1, 2, 3)``: x, y, yaw of [left, right] after each step (row 0: the start)."""

    footholds: NDArray[np.float64]
    step_time: float
    double_support_time: float
    stand_time: float

    @property
    def n_steps(self) -> int:
        return self.footholds.shape[0] - 1

    def swing_side(self, step: int) -> int:
        """0 (left) for odd steps, 1 (right) for even steps."""
        return 0 if step % 2 == 1 else 1


def plan_footsteps(
    n_steps: int,
    step_length: float,
    foot_separation: float,
    turn_per_step: float,
    step_time: float,
    double_support_fraction: float,
    stand_time: float,
) -> FootstepPlan:
    """Footholds of ``n_steps`` steps along a straight (turn 0) or circular path."""
    if n_steps < 2:
        raise ValueError(f"n_steps must be >= 2, got {n_steps}")
    if not 0.0 < double_support_fraction < 1.0:
        raise ValueError(f"double_support_fraction must be in (0, 1), got {double_support_fraction}")
    path = np.zeros((n_steps + 1, 3))
    for k in range(1, n_steps + 1):
        x, y, yaw = path[k - 1]
        # advance along the chord of the arc (mid-angle heading), then turn
        mid = yaw + turn_per_step / 2
        path[k] = (x + step_length * np.cos(mid), y + step_length * np.sin(mid), yaw + turn_per_step)
    feet = np.zeros((n_steps + 1, 2, 3))
    half = foot_separation / 2
    for side, sign in ((0, 1.0), (1, -1.0)):
        feet[0, side] = (-sign * half * np.sin(0.0), sign * half, 0.0)
    for k in range(1, n_steps + 1):
        feet[k] = feet[k - 1]
        side = 0 if k % 2 == 1 else 1
        sign = 1.0 if side == 0 else -1.0
        x, y, yaw = path[k]
        feet[k, side] = (x - sign * half * np.sin(yaw), y + sign * half * np.cos(yaw), yaw)
    return FootstepPlan(feet, step_time, double_support_fraction * step_time, stand_time)


def _zmp_point(foot: NDArray[np.float64], side: int, inboard: float, forward: float) -> NDArray[np.float64]:
    sign = 1.0 if side == 0 else -1.0
    x, y, yaw = foot
    return np.array([x + forward * np.cos(yaw) + sign * inboard * np.sin(yaw), y + forward * np.sin(yaw) - sign * inboard * np.cos(yaw)])


@dataclass(frozen=True)
class Trajectories:
    """Sampled plan: ``time (T,)``, ``feet (T, 2, 4)`` [x, y, z, yaw] of the soles, ``zmp_ref (T, 2)``, ``support (T,)``.

    ``support``: 0 left single support, 1 right single support, 2 double support.
    ``step_index (T,)``: the step in progress (0 while standing), ``step_phase (T,)`` in [0, 1).
    """

    time: NDArray[np.float64]
    feet: NDArray[np.float64]
    zmp_ref: NDArray[np.float64]
    support: NDArray[np.int64]
    step_index: NDArray[np.int64]
    step_phase: NDArray[np.float64]


def sample_plan(
    plan: FootstepPlan,
    dt: float,
    step_height: float,
    zmp_inboard: float,
    zmp_forward: float,
    swing_profile: str = "cosine",
    zmp_profile: str = "cosine",
    end_time: float = 1.0,
    zmp_sine_gain: float = 1.0,
) -> Trajectories:
    """Sample feet, ZMP reference and support state at ``dt`` over stand + steps + ``end_time``.

    ``zmp_profile``: 'sine' (see :func:`_sine_zmp`), or the blend ('cosine', 'minjerk',
    'linear') that moves the ZMP between the feet in double support and holds it in single support.
    """
    total = plan.stand_time + plan.n_steps * plan.step_time + end_time
    time = np.arange(int(round(total / dt))) * dt
    feet = np.zeros((time.size, 2, 4))
    zmp = np.zeros((time.size, 2))
    support = np.full(time.size, 2, dtype=np.int64)
    step_index = np.zeros(time.size, dtype=np.int64)
    step_phase = np.zeros(time.size)
    ds, ss = plan.double_support_time, plan.step_time - plan.double_support_time
    f = plan.footholds
    mid0 = f[0, :, :2].mean(axis=0)
    last = plan.n_steps
    mid_end = f[last, :, :2].mean(axis=0)
    for i, t in enumerate(time):
        rel = t - plan.stand_time
        if rel < 0:
            feet[i, :, [0, 1, 3]] = f[0].T
            zmp[i] = mid0
            continue
        k = int(rel // plan.step_time) + 1
        if k > last:
            feet[i, :, [0, 1, 3]] = f[last].T
            zmp[i] = mid_end
            step_index[i] = last + 1
            continue
        tk = rel - (k - 1) * plan.step_time
        step_index[i] = k
        step_phase[i] = tk / plan.step_time
        swing = plan.swing_side(k)
        stance = 1 - swing
        feet[i, :, [0, 1, 3]] = f[k - 1].T
        goal = _zmp_point(f[k - 1, stance], stance, zmp_inboard, zmp_forward)
        if zmp_profile == "sine":
            zmp[i] = _sine_zmp(plan, rel, zmp_inboard, zmp_forward, mid0, mid_end, zmp_sine_gain)
        elif tk < ds:
            # double support: ZMP from the swing-to-be foot (or the middle at the first step) to the stance foot
            start = mid0 if k == 1 else _zmp_point(f[k - 1, swing], swing, zmp_inboard, zmp_forward)
            zmp[i] = start + smooth_step(np.array(tk / ds), zmp_profile) * (goal - start)
        else:
            zmp[i] = goal
        if tk >= ds:
            support[i] = stance
            tau = (tk - ds) / ss
            s = smooth_step(np.array(tau), swing_profile)
            a, b = f[k - 1, swing], f[k, swing]
            feet[i, swing, [0, 1, 3]] = a + s * (b - a)
            feet[i, swing, 2] = step_height * 0.5 * (1 - np.cos(2 * np.pi * tau))
    return Trajectories(time, feet, zmp, support, step_index, step_phase)


def _sine_zmp(plan: FootstepPlan, rel: float, inboard: float, forward: float, mid0, mid_end, gain: float = 1.0) -> NDArray[np.float64]:
    """ZMP whose weight on the nearest single-support foot is ``0.5 + 0.5 clip(gain cos(pi dt / step_time), -1, 1)``.

    ``dt`` is the time from the middle of that single support; at its edges the ZMP lies
    ``(1 - w)`` of the way towards the other foot's foothold (the one it leaves before
    mid-swing, the one it lands on after), in double support it passes the middle.
    ``gain`` 1: a pure sinusoid laterally in straight walking (fewer harmonics than a held
    ZMP); ``gain`` > 1 flattens its peaks so the ZMP stays nearer the stance foot.
    """
    ts, ds = plan.step_time, plan.double_support_time
    first_mid = ds + (ts - ds) / 2
    k = int(np.clip(np.round((rel - first_mid) / ts), 0, plan.n_steps - 1)) + 1
    delta = rel - ((k - 1) * ts + first_mid)
    if abs(delta) > ts / 2:  # before the first or after the last step's reach: both feet equally
        return mid0 if delta < 0 else mid_end
    f = plan.footholds
    swing = plan.swing_side(k)
    stance = 1 - swing
    w = 0.5 + 0.5 * np.clip(gain * np.cos(np.pi * delta / ts), -1.0, 1.0)
    p_s = _zmp_point(f[k - 1, stance], stance, inboard, forward)
    other = f[k - 1, swing] if delta < 0 else f[k, swing]
    p_o = _zmp_point(other, swing, inboard, forward)
    return p_s + (1 - w) * (p_o - p_s)


def foot_polygon(foot: NDArray[np.float64], side: int) -> NDArray[np.float64]:
    """Corners ``(4, 2)`` of a foot's outline on the ground for ``foot`` = (x, y, yaw)."""
    sign = 1.0 if side == 0 else -1.0
    local = np.array([[-FOOT_BACK, -sign * FOOT_INNER], [FOOT_FRONT, -sign * FOOT_INNER], [FOOT_FRONT, sign * FOOT_OUTER], [-FOOT_BACK, sign * FOOT_OUTER]])
    r = rot_z(foot[2])[:2, :2]
    return foot[:2] + local @ r.T
