"""The two gaits of the paper as the environments see them: targets, context vector, and the
adapters to the project's target rule (the gait phase) and to the reference cycle."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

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
    the batch form of the online :class:`~nao_cpg_env.targets.HipPhaseEstimator`)."""
    return estimate_phase(outputs[..., CPG_JOINTS.index("LHipPitch")], dt, crossing_phase=rule.hip_crossing_phase)


@lru_cache(maxsize=8)
def reference_cycle(gait: str, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One mean cycle of the shipped reference of ``gait`` for the CPG joints: ``(phase_time (N,), angles (N, 8))``.

    The reference (:func:`nao_cpg_env.reference.load_reference`, resampled to ``dt``) is
    cut into whole periods from its first sample; with three or more, the first and the
    last are dropped (start-up and stopping) and the rest averaged. ``phase_time`` starts
    at the reference's phase zero, so ``phase_time[k] = k * period / N``.
    """
    from nao_cpg_env.reference import load_reference

    ref = load_reference(gait)
    n = max(int(round(ref.period / dt)), 2)
    n_cycles = int(np.floor((ref.time[-1] - ref.time[0]) / ref.period + 1e-9))
    if n_cycles < 1:
        raise ValueError(f"reference {ref.name!r} ({ref.time[-1] - ref.time[0]:.2f} s) is shorter than its period {ref.period} s")
    use = range(1, n_cycles - 1) if n_cycles >= 3 else range(n_cycles)
    angles = ref.select(CPG_JOINTS)
    phase_time = np.arange(n) * (ref.period / n)
    start0 = ref.phase_zero_time + np.ceil((ref.time[0] - ref.phase_zero_time) / ref.period - 1e-9) * ref.period
    cycles = []
    for c in use:
        t = start0 + c * ref.period + phase_time
        if t[-1] > ref.time[-1] + 1e-9:
            continue
        cycles.append(np.column_stack([np.interp(t, ref.time, angles[:, j]) for j in range(angles.shape[1])]))
    if not cycles:
        raise ValueError(f"reference {ref.name!r} holds no whole cycle after its phase zero")
    mean = np.mean(cycles, axis=0)
    mean.setflags(write=False)
    phase_time.setflags(write=False)
    return phase_time, mean
