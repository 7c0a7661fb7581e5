"""Closed-form forward and inverse kinematics of NAO's legs, in the torso frame.

Dimensions of NAO H25 V5 (Aldebaran's documentation; the same figures are in the
``nao_description`` URDF), read from the shipped facts (:mod:`nao_cpg_env.nao_facts`):
hip 0.050 m lateral and 0.085 m below the torso origin, thigh 0.100 m, tibia 0.1029 m,
sole 0.04511 m below the ankle-roll axis.

Chain of each leg (NAOqi joint order): HipYawPitch about the axis
``(0, 1/sqrt2, -1/sqrt2)`` (left) or ``(0, 1/sqrt2, 1/sqrt2)`` (right) -- a yaw
tilted 45 degrees, one motor for both legs on the real robot -- then HipRoll (x),
HipPitch (y), KneePitch (y), AnklePitch (y), AnkleRoll (x). Frames are x forward,
y left, z up; angles in radians, positions in metres. All functions broadcast over
leading axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, vectorize
from numpy.typing import ArrayLike, NDArray

from .nao_facts import foot_outline, joint_fact

# The dimensions, from the shipped facts table (the model's source too).
HIP_OFFSET_Y: float = joint_fact("LHipYawPitch")["xyz"][1]
HIP_OFFSET_Z: float = -joint_fact("LHipYawPitch")["xyz"][2]
THIGH_LENGTH: float = -joint_fact("LKneePitch")["xyz"][2]
TIBIA_LENGTH: float = -joint_fact("LAnklePitch")["xyz"][2]
FOOT_HEIGHT: float = foot_outline()["sole_below_ankle"]

#: Order of the six angles of one leg in the arrays below.
LEG_ANGLE_ORDER: tuple[str, ...] = ("HipYawPitch", "HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll")

_SIDES = ("left", "right")
_INV_SQRT2 = 1.0 / math.sqrt(2.0)


def rot_x(a: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices about x, shape ``(..., 3, 3)``."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(a: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices about y, shape ``(..., 3, 3)``."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(a: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices about z, shape ``(..., 3, 3)``."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _check_side(side: str) -> float:
    if side not in _SIDES:
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return 1.0 if side == "left" else -1.0


def hip_yaw_pitch_rotation(angle: ArrayLike, side: str) -> NDArray[np.float64]:
    """Rotation of the HipYawPitch joint: ``Rx(s*pi/4) Rz(-s*q) Rx(-s*pi/4)``, s = +1 left, -1 right."""
    s = _check_side(side)
    q = np.asarray(angle, dtype=float)
    return rot_x(s * np.pi / 4) @ rot_z(-s * q) @ rot_x(-s * np.pi / 4)


def hip_position(side: str) -> NDArray[np.float64]:
    """The hip joint centre in the torso frame."""
    return np.array([0.0, _check_side(side) * HIP_OFFSET_Y, -HIP_OFFSET_Z])


@dataclass(frozen=True)
class FootPose:
    """Sole pose in the torso frame: ``position (..., 3)`` and ``rotation (..., 3, 3)``."""

    position: NDArray[np.float64]
    rotation: NDArray[np.float64]


def _check_angles(angles: ArrayLike) -> NDArray[np.float64]:
    angles = np.asarray(angles, dtype=float)
    if angles.shape[-1:] != (6,):
        raise ValueError(f"leg angles must have last axis 6 {LEG_ANGLE_ORDER}, got shape {angles.shape}")
    return angles


def leg_fk(angles: ArrayLike, side: str) -> FootPose:
    """Sole pose of one leg for its six angles (``LEG_ANGLE_ORDER``)."""
    a = _check_angles(angles)
    q, hr, hp, kn, ap, ar = np.moveaxis(a, -1, 0)
    r_hip = hip_yaw_pitch_rotation(q, side) @ rot_x(hr) @ rot_y(hp)
    knee = hip_position(side) + r_hip @ np.array([0.0, 0.0, -THIGH_LENGTH])
    r_tibia = r_hip @ rot_y(kn)
    ankle = knee + r_tibia @ np.array([0.0, 0.0, -TIBIA_LENGTH])
    r_foot = r_tibia @ rot_y(ap) @ rot_x(ar)
    sole = ankle + r_foot @ np.array([0.0, 0.0, -FOOT_HEIGHT])
    return FootPose(sole, r_foot)


def leg_ik(position: ArrayLike, rotation: ArrayLike, side: str) -> NDArray[np.float64]:
    """Six leg angles (``LEG_ANGLE_ORDER``) that put the sole at ``position`` with ``rotation`` (torso frame).

    Closed form: the ankle-to-hip vector in the foot frame gives knee (law of cosines),
    ankle roll and ankle pitch; the remaining hip rotation is split into HipYawPitch,
    HipRoll and HipPitch by a z-x-y Euler decomposition in the 45-degree-tilted frame.
    Raises ``ValueError`` if a pose is out of reach of the leg or not finite.
    """
    s = _check_side(side)
    p = np.asarray(position, dtype=float)
    r_foot = np.asarray(rotation, dtype=float)
    if p.shape[-1:] != (3,) or r_foot.shape[-2:] != (3, 3) or r_foot.shape[:-2] != p.shape[:-1]:
        raise ValueError(f"position must be (..., 3) and rotation (..., 3, 3) alike, got {p.shape} and {r_foot.shape}")
    if not (np.isfinite(p).all() and np.isfinite(r_foot).all()):
        raise ValueError(f"{side} foot pose has NaN or infinite values")
    ankle = p + r_foot @ np.array([0.0, 0.0, FOOT_HEIGHT])
    v = np.einsum("...ji,...j->...i", r_foot, hip_position(side) - ankle)  # hip seen from the foot frame
    d2 = np.sum(v * v, axis=-1)
    cos_knee = (d2 - THIGH_LENGTH**2 - TIBIA_LENGTH**2) / (2 * THIGH_LENGTH * TIBIA_LENGTH)
    if np.any(cos_knee > 1 + 1e-12) or np.any(cos_knee < -1):
        worst = float(np.sqrt(np.max(d2)))
        raise ValueError(
            f"{side} foot pose out of reach: hip-ankle distance up to {worst:.4f} m, "
            f"leg length {THIGH_LENGTH + TIBIA_LENGTH:.4f} m"
        )
    knee = np.arccos(np.clip(cos_knee, -1.0, 1.0))
    ankle_roll = np.arctan2(v[..., 1], v[..., 2])
    ankle_pitch = np.arctan2(-THIGH_LENGTH * np.sin(knee), THIGH_LENGTH * np.cos(knee) + TIBIA_LENGTH) - np.arctan2(
        v[..., 0], np.hypot(v[..., 1], v[..., 2])
    )
    r_hip = r_foot @ rot_x(-ankle_roll) @ rot_y(-(ankle_pitch + knee))
    n = rot_x(-s * np.pi / 4) @ r_hip  # = Rz(-s q) Rx(hr - s pi/4) Ry(hp)
    yaw = np.arctan2(-n[..., 0, 1], n[..., 1, 1])
    tilt = np.arcsin(np.clip(n[..., 2, 1], -1.0, 1.0))
    hip_pitch = np.arctan2(-n[..., 2, 0], n[..., 2, 2])
    return np.stack([-s * yaw, tilt + s * np.pi / 4, hip_pitch, knee, ankle_pitch, ankle_roll], axis=-1)


def sole_level_ankle_roll(hip_yaw_pitch: ArrayLike, hip_roll: ArrayLike, pitch_sum: ArrayLike, side: str) -> NDArray[np.float64]:
    """Ankle roll that keeps the sole's lateral (y) axis horizontal in the torso frame.

    ``pitch_sum`` = HipPitch + KneePitch + AnklePitch. With HipYawPitch = 0 and a level
    foot (pitch_sum = 0) this is exactly ``-hip_roll``.

    Closed form of ``atan2(-R[2, 1], R[2, 2])`` for ``R = hip_yaw_pitch_rotation(q) Rx(hip_roll)
    Ry(pitch_sum)``: the bottom row of the HipYawPitch rotation is
    ``h = (-sin q / sqrt2, s (cos q - 1) / 2, (cos q + 1) / 2)`` (s = +1 left, -1 right), so
    ``R[2, 1] = h1 cos hr + h2 sin hr`` and ``R[2, 2] = h0 sin p + (h2 cos hr - h1 sin hr) cos p``.
    """
    s = _check_side(side)
    return sole_level_roll_closed_form(np.asarray(hip_yaw_pitch, dtype=float), np.asarray(hip_roll, dtype=float),
                                       np.asarray(pitch_sum, dtype=float), s)


def _sole_level_roll(q: float, hr: float, p: float, s: float) -> float:
    """The arithmetic of :func:`sole_level_ankle_roll` for one sample; ``s`` = +1 left, -1 right."""
    cos_q = math.cos(q)
    h0 = -math.sin(q) * _INV_SQRT2
    h1 = (0.5 * s) * (cos_q - 1.0)
    h2 = 0.5 * (cos_q + 1.0)
    cos_r, sin_r = math.cos(hr), math.sin(hr)
    r21 = h1 * cos_r + h2 * sin_r
    r22 = h0 * math.sin(p) + (h2 * cos_r - h1 * sin_r) * math.cos(p)
    return math.atan2(-r21, r22)


#: One sample compiled (for kernels such as the target rule's) ...
sole_level_roll_scalar = njit(cache=True)(_sole_level_roll)
#: ... and the same code as a ufunc: arrays and scalars broadcast, without input checks, each element
#: bit for bit what :data:`sole_level_roll_scalar` gives for it (one compiled scalar code for both).
sole_level_roll_closed_form = vectorize(["float64(float64, float64, float64, float64)"], cache=True)(_sole_level_roll)
