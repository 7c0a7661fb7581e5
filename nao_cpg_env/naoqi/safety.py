"""What every command passes before it reaches the robot: joint ranges with a margin, joint velocity
limits, and the conditions that stop a run (fall, lost connection, missed deadline, Ctrl-C).

Ranges and velocity limits are the shipped NAO facts (:func:`nao_cpg_env.nao_facts.joint_fact`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.nao_facts import joint_fact

#: Default margin kept from each end of a joint's range, rad.
RANGE_MARGIN: float = 0.05
#: Default fraction of each joint's velocity limit the commands may use.
VELOCITY_FRACTION: float = 0.5
#: Default torso tilt (|AngleX| or |AngleY|) that counts as a fall, rad.
MAX_TORSO_ANGLE: float = 0.5
#: Default lateness of a command past its control period that stops the run, in periods.
MAX_LATE_PERIODS: float = 2.0


class StopRun(Exception):
    """Raised inside the control loop: the run must stop (``reason`` names the stop path)."""

    def __init__(self, reason: str, detail: str = ""):
        self.reason, self.detail = reason, detail
        super().__init__(f"{reason}: {detail}" if detail else reason)


def joint_limits(margin: float = RANGE_MARGIN) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(lower, upper)`` of the 12 leg joints (LEG_JOINTS order), each end moved in by ``margin`` rad."""
    if not (np.isfinite(margin) and margin >= 0):
        raise ValueError(f"range margin must be a finite number >= 0 rad, got {margin!r}")
    lo = np.array([joint_fact(j)["lower"] for j in LEG_JOINTS], dtype=float) + margin
    hi = np.array([joint_fact(j)["upper"] for j in LEG_JOINTS], dtype=float) - margin
    if np.any(lo >= hi):
        bad = [LEG_JOINTS[i] for i in np.flatnonzero(lo >= hi)]
        raise ValueError(f"range margin {margin} rad leaves no range for {bad}")
    return lo, hi


def velocity_limits(fraction: float = VELOCITY_FRACTION) -> NDArray[np.float64]:
    """``fraction`` of each leg joint's velocity limit, rad/s (LEG_JOINTS order)."""
    if not (np.isfinite(fraction) and 0 < fraction <= 1):
        raise ValueError(f"velocity fraction must be in (0, 1], got {fraction!r}")
    return fraction * np.array([joint_fact(j)["velocity"] for j in LEG_JOINTS], dtype=float)


@dataclass
class FilterCounts:
    """How many joint commands a :class:`CommandFilter` changed."""

    clipped: int = 0
    rate_limited: int = 0


class CommandFilter:
    """Clips leg targets to the joint ranges less a margin and limits their change per control period
    to a fraction of the joint velocity limits; starts from the measured pose given to :meth:`reset`."""

    def __init__(self, control_period: float, *, margin: float = RANGE_MARGIN, velocity_fraction: float = VELOCITY_FRACTION):
        if not (np.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control_period must be > 0 s, got {control_period!r}")
        self.lower, self.upper = joint_limits(margin)
        self.max_step = velocity_limits(velocity_fraction) * float(control_period)
        self.counts = FilterCounts()
        self._last: NDArray[np.float64] | None = None

    def reset(self, pose: ArrayLike) -> None:
        p = np.asarray(pose, dtype=float).reshape(len(LEG_JOINTS))
        if not np.all(np.isfinite(p)):
            raise ValueError("the start pose for the command filter has non-finite joint angles")
        self._last = p.copy()
        self.counts = FilterCounts()

    def __call__(self, target: ArrayLike) -> NDArray[np.float64]:
        """The command to send for ``target (12,)`` (a non-finite target holds the last command)."""
        if self._last is None:
            raise RuntimeError("CommandFilter.reset(pose) must be called before filtering")
        t = np.asarray(target, dtype=float).reshape(len(LEG_JOINTS))
        t = np.where(np.isfinite(t), t, self._last)
        clipped = np.clip(t, self.lower, self.upper)
        step = np.clip(clipped - self._last, -self.max_step, self.max_step)
        out = np.clip(self._last + step, self.lower, self.upper)
        self.counts.clipped += int(np.count_nonzero(clipped != t))
        self.counts.rate_limited += int(np.count_nonzero(np.abs(clipped - self._last) > self.max_step))
        self._last = out
        return out.copy()


def torso_fall(torso_angles: ArrayLike, max_angle: float = MAX_TORSO_ANGLE) -> bool:
    """Whether the torso's AngleX or AngleY (rad) is beyond ``max_angle`` (or not finite)."""
    a = np.asarray(torso_angles, dtype=float)
    return bool(not np.all(np.isfinite(a)) or np.any(np.abs(a) > max_angle))
