"""Build the shipped references: one steady cycle of a generated walk, put under the target rule.

Commanded reference: the generator's steady-state cycle plus the servo feed-forward
(:mod:`~nao_cpg_env.reference.feedforward`), its four non-CPG joints expressed by a
:class:`~nao_cpg_env.targets.LegTargetRule` made from that same cycle (HipYawPitch
profile = its own, zero for straight walking; AnkleRoll = sole level + its own
feed-forward offset), so the rule reproduces it exactly. Measured reference: the
joint sensors during open-loop playback of the commanded one, phase-averaged over
the last cycles, its four non-CPG joints again given by the commanded rule.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..joints import CPG_JOINTS, LEG_JOINTS
from ..targets import LegTargetRule
from .harmonics import upward_mean_crossing_phase
from ..kinematics import sole_level_ankle_roll

_CPG_COLUMNS = [LEG_JOINTS.index(j) for j in CPG_JOINTS]


def phase_grid(n: int) -> NDArray[np.float64]:
    """Phases k/n of the samples of one cycle."""
    return np.arange(n) / n


def rule_from_cycle(cycle: NDArray[np.float64], gait: str, turning: bool) -> LegTargetRule:
    """The rule that reproduces ``cycle (N, 12)`` exactly: its HipYawPitch (zeros unless ``turning``), its ankle-roll offsets."""
    c = np.asarray(cycle, dtype=float)
    hyp = c[:, LEG_JOINTS.index("LHipYawPitch")].copy() if turning else np.zeros(c.shape[0])
    offsets = np.empty((c.shape[0], 2))
    for k, leg, side in ((0, "L", "left"), (1, "R", "right")):
        pitch_sum = sum(c[:, LEG_JOINTS.index(f"{leg}{j}")] for j in ("HipPitch", "KneePitch", "AnklePitch"))
        level = sole_level_ankle_roll(hyp, c[:, LEG_JOINTS.index(f"{leg}HipRoll")], pitch_sum, side)
        offsets[:, k] = c[:, LEG_JOINTS.index(f"{leg}AnkleRoll")] - level
    crossing = upward_mean_crossing_phase(c[:, LEG_JOINTS.index("LHipPitch")])
    return LegTargetRule(hyp, crossing, gait, offsets)


def apply_rule(rule: LegTargetRule, cycle: NDArray[np.float64]) -> NDArray[np.float64]:
    """``cycle (N, 12)`` with its four non-CPG joints replaced by ``rule``'s output."""
    return rule(np.asarray(cycle)[:, _CPG_COLUMNS], phase_grid(cycle.shape[0]))


def periodic_smooth(cycle: NDArray[np.float64], width: int) -> NDArray[np.float64]:
    """Circular moving average of ``width`` samples along axis 0 (``width <= 1``: unchanged)."""
    if width <= 1:
        return np.asarray(cycle, dtype=float).copy()
    kernel = np.ones(width) / width
    n = cycle.shape[0]
    padded = np.concatenate([cycle[-width:], cycle, cycle[:width]])
    out = np.column_stack([np.convolve(padded[:, j], kernel, mode="same") for j in range(cycle.shape[1])])
    return out[width : width + n]


def phase_average(samples: NDArray[np.float64], n_per_cycle: int, last_cycles: int) -> NDArray[np.float64]:
    """Mean over the last ``last_cycles`` whole cycles of ``samples (T, J)``, phase by phase -> ``(n, J)``."""
    full = samples.shape[0] // n_per_cycle
    if full < last_cycles:
        raise ValueError(f"need {last_cycles} whole cycles, have {full}")
    block = samples[(full - last_cycles) * n_per_cycle : full * n_per_cycle]
    return block.reshape(last_cycles, n_per_cycle, -1).mean(axis=0)


def tile(cycle: NDArray[np.float64], dt: float, cycles: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(time, angles)`` of ``cycles`` repetitions of ``cycle``."""
    angles = np.tile(cycle, (cycles, 1))
    return np.arange(angles.shape[0]) * dt, angles
