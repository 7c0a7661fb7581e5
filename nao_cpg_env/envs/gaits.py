"""The two gaits of the paper as the environments see them: targets, context vector, and the
adapter to the project's target rule (the gait phase). The reference cycle is :mod:`nao_cpg_env.fit`'s."""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np
from numpy.typing import NDArray

from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.paper import FORWARD_PER_CYCLE, GAIT_PERIOD, GAITS, YAW_PER_STEP
from nao_cpg_env.targets import LegTargetRule, estimate_phase

__all__ = ["GAITS", "GaitSpec", "gait_spec"]


@dataclass(frozen=True)
class GaitSpec:
    """What a gait asks of the robot (the paper's Sec. IV figures)."""

    name: str
    #: Index in :data:`GAITS` (observation entry 0).
    index: int
    #: Forward progress along the path per gait cycle, metres.
    forward_per_cycle: float
    #: Heading change per step, radians (left positive: the circular gait turns right, so it is negative).
    yaw_per_step: float
    #: Gait cycle, seconds.
    period: float = GAIT_PERIOD

    def context(self) -> NDArray[np.float32]:
        """``NaoCPG-v0``'s observation: ``[gait index, forward m/cycle, yaw rad/step, period s]``."""
        return np.array([self.index, self.forward_per_cycle, self.yaw_per_step, self.period], dtype=np.float32)


def gait_spec(gait: str) -> GaitSpec:
    """The :class:`GaitSpec` of ``'straight'`` or ``'circular'``; ``ValueError`` otherwise."""
    if gait not in GAITS:
        raise ValueError(f"gait must be one of {GAITS}, got {gait!r}")
    yaw = 0.0 if gait == "straight" else -YAW_PER_STEP
    return GaitSpec(gait, GAITS.index(gait), FORWARD_PER_CYCLE, yaw)


def cpg_phase(rule: LegTargetRule, outputs: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """Gait phase ``(P, T)`` of CPG outputs ``(P, T, 8)`` sampled every ``dt``, as the project's rule
    needs it: estimated from the left hip-pitch output (:func:`nao_cpg_env.targets.estimate_phase`,
    whose online form is :class:`~nao_cpg_env.controllers.PhaseTracker`)."""
    return estimate_phase(outputs[..., CPG_JOINTS.index("LHipPitch")], dt, crossing_phase=rule.hip_crossing_phase)
