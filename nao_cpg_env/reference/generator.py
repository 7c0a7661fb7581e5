"""Reference gait generator: footstep plan -> ZMP reference -> CoM by preview control -> leg IK.

The torso stays upright (optionally pitched by ``torso_pitch``); its height and
horizontal position are iterated until the whole-body CoM (``com_fn``) follows the
preview-control CoM at ``com_height`` above the soles. Its yaw is solved so that
both legs need the same HipYawPitch angle (one motor on NAO).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from ..cpg.network import DEFAULT_DT
from ..joints import LEG_JOINTS
from ..paper import FORWARD_PER_CYCLE, GAIT_PERIOD, YAW_PER_STEP
from .footsteps import BLEND_PROFILES, Trajectories, plan_footsteps, sample_plan
from ..kinematics import leg_ik, rot_y, rot_z
from .preview import preview_com

#: ``com_fn(torso_position (T, 3), torso_rotation (T, 3, 3), leg_angles (T, 12)) -> CoM (T, 3)``, world frame.
ComFunction = Callable[[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class GaitParams:
    """Walk parameters (NAOqi-like defaults; lengths in m, angles in rad, times in s)."""

    period: float = GAIT_PERIOD
    forward_per_cycle: float = FORWARD_PER_CYCLE
    turn_per_step: float = 0.0
    foot_separation: float = 0.10
    com_height: float = 0.26
    step_height: float = 0.02
    double_support_fraction: float = 1.0 / 3.0
    zmp_inboard: float = 0.005
    zmp_forward: float = 0.03
    swing_profile: str = "cosine"
    zmp_profile: str = "sine"
    zmp_sine_gain: float = 1.0
    torso_pitch: float = 0.0
    dt: float = DEFAULT_DT
    n_cycles: int = 8
    stand_time: float = 1.0

    def __post_init__(self) -> None:
        for name in ("period", "foot_separation", "com_height", "dt"):
            if not getattr(self, name) > 0:
                raise ValueError(f"GaitParams.{name} must be > 0, got {getattr(self, name)}")
        if self.step_height < 0:
            raise ValueError(f"GaitParams.step_height must be >= 0, got {self.step_height}")
        steps = self.period / self.dt
        if abs(steps - round(steps)) > 1e-9 or round(steps) % 2:
            raise ValueError(f"GaitParams.period {self.period} must be an even number of dt {self.dt} steps")
        if self.swing_profile not in BLEND_PROFILES:
            raise ValueError(f"GaitParams.swing_profile must be one of {BLEND_PROFILES}, got {self.swing_profile!r}")
        if self.zmp_profile not in BLEND_PROFILES + ("sine",):
            raise ValueError(f"GaitParams.zmp_profile must be 'sine' or one of {BLEND_PROFILES}, got {self.zmp_profile!r}")
        if int(self.n_cycles) != self.n_cycles or self.n_cycles < 3:
            raise ValueError(f"GaitParams.n_cycles must be an integer >= 3, got {self.n_cycles}")

    @property
    def samples_per_cycle(self) -> int:
        return int(round(self.period / self.dt))

    def to_dict(self) -> dict:
        return asdict(self)


STRAIGHT = GaitParams()
#: Circular: feet 0.115 m apart (at 0.10 the toed-in feet overlap in plan view); ZMP 0.02 m inboard
#: and 0.02 m ahead of the ankle, its sinusoidal weight flattened (gain 1.5) so that at this width
#: it stays inside the stance foot.
CIRCULAR = GaitParams(turn_per_step=-YAW_PER_STEP, foot_separation=0.115, zmp_inboard=0.02, zmp_forward=0.02, zmp_sine_gain=1.5)
GAIT_PARAMS: dict[str, GaitParams] = {"straight": STRAIGHT, "circular": CIRCULAR}


def torso_origin_com(torso_position: NDArray[np.float64], torso_rotation: NDArray[np.float64], leg_angles: NDArray[np.float64]) -> NDArray[np.float64]:
    """Crude CoM model without the physics model: the CoM at the torso origin.

    The shipped references use the model's whole-body CoM
    (:func:`nao_cpg_env.reference.model_com.model_com_function`).
    """
    return torso_position


@dataclass(frozen=True)
class Walk:
    """A generated walk: ``time (T,)``, ``angles (T, 12)`` (LEG_JOINTS order), ``phase (T,)`` (NaN while standing).

    ``com``/``zmp``/``zmp_ref`` ``(T, 3|2)`` world frame; ``torso_position (T, 3)``, ``torso_yaw (T,)``.
    """

    params: GaitParams
    time: NDArray[np.float64]
    angles: NDArray[np.float64]
    phase: NDArray[np.float64]
    com: NDArray[np.float64]
    zmp: NDArray[np.float64]
    zmp_ref: NDArray[np.float64]
    torso_position: NDArray[np.float64]
    torso_yaw: NDArray[np.float64]
    plan: Trajectories = field(repr=False)
    joint_names: tuple[str, ...] = LEG_JOINTS

    def cycle(self, index: int) -> NDArray[np.float64]:
        """Joint angles ``(samples_per_cycle, 12)`` of gait cycle ``index`` (0 = the first)."""
        n = self.params.samples_per_cycle
        start = int(round(self.params.stand_time / self.params.dt)) + index * n
        if index < 0 or start + n > self.time.size:
            raise ValueError(f"cycle {index} outside the walk's {self.params.n_cycles} cycles")
        return self.angles[start : start + n]


def _solve_legs(torso_pos, torso_yaw, pitch, feet) -> tuple[NDArray, NDArray]:
    """IK of both legs for a torso pose; returns (angles (T, 12), HipYawPitch mismatch L - R (T,))."""
    r_torso = rot_z(torso_yaw) @ rot_y(np.full_like(torso_yaw, pitch))
    out = []
    for side, name in ((0, "left"), (1, "right")):
        p_world = feet[:, side, :3]
        p_local = np.einsum("tji,tj->ti", r_torso, p_world - torso_pos)
        r_local = np.swapaxes(r_torso, -1, -2) @ rot_z(feet[:, side, 3])
        out.append(leg_ik(p_local, r_local, name))
    return np.concatenate(out, axis=-1), out[0][:, 0] - out[1][:, 0]


def _coupled_legs(torso_pos, yaw0, pitch, feet, iterations: int = 8) -> tuple[NDArray, NDArray]:
    """Torso yaw at which both legs need the same HipYawPitch (Newton on the mismatch), and the angles."""
    yaw = yaw0.copy()
    eps = 1e-6
    for _ in range(iterations):
        _, g = _solve_legs(torso_pos, yaw, pitch, feet)
        if np.max(np.abs(g)) < 1e-12:
            break
        _, g2 = _solve_legs(torso_pos, yaw + eps, pitch, feet)
        slope = (g2 - g) / eps
        yaw = yaw - g / np.where(np.abs(slope) > 1e-9, slope, 1.0)
    angles, g = _solve_legs(torso_pos, yaw, pitch, feet)
    if np.max(np.abs(g)) > 1e-9:
        raise ValueError(f"could not couple the HipYawPitch joints (mismatch {np.max(np.abs(g)):.2e} rad)")
    angles[:, 6] = angles[:, 0]
    return angles, yaw


def generate_walk(params: GaitParams = STRAIGHT, com_fn: ComFunction = torso_origin_com, com_iterations: int = 6) -> Walk:
    """Generate a walk: ``stand_time`` standing, ``2 n_cycles + 2`` steps, 1 s standing at the end.

    Cycle 0 holds the start-up; cycles 2 .. n_cycles - 1 repeat to ~1e-14 rad (cycle 1 to ~1e-8).
    """
    steps = 2 * params.n_cycles + 2
    plan = plan_footsteps(
        steps,
        params.forward_per_cycle / 2,
        params.foot_separation,
        params.turn_per_step,
        params.period / 2,
        params.double_support_fraction,
        params.stand_time,
    )
    traj = sample_plan(
        plan, params.dt, params.step_height, params.zmp_inboard, params.zmp_forward, params.swing_profile, params.zmp_profile,
        zmp_sine_gain=params.zmp_sine_gain,
    )
    com_xy, zmp = preview_com(traj.zmp_ref, params.dt, params.com_height)
    com_ref = np.column_stack([com_xy, np.full(len(com_xy), params.com_height)])
    yaw0 = np.unwrap(traj.feet[:, :, 3].mean(axis=1))
    torso_pos = com_ref + np.array([0.0, 0.0, 0.05])
    yaw = yaw0
    for _ in range(com_iterations):
        angles, yaw = _coupled_legs(torso_pos, yaw, params.torso_pitch, traj.feet)
        r_torso = rot_z(yaw) @ rot_y(np.full_like(yaw, params.torso_pitch))
        com = com_fn(torso_pos, r_torso, angles)
        torso_pos = torso_pos + (com_ref - com)
    angles, yaw = _coupled_legs(torso_pos, yaw, params.torso_pitch, traj.feet)
    rel = traj.time - params.stand_time
    phase = np.where(rel >= 0, np.mod(rel / params.period, 1.0), np.nan)
    phase[rel >= params.n_cycles * params.period + params.period] = np.nan
    return Walk(params, traj.time, angles, phase, com_ref, zmp, traj.zmp_ref, torso_pos, yaw, traj)
