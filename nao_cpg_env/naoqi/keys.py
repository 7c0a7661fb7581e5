"""NAOqi's names: ALMemory keys, services, postures, events, and its leg-joint sign conventions.

The names follow Aldebaran's NAOqi 2.x documentation (ALMemory "Device/SubDeviceList"
keys, ALMotion / ALRobotPosture / DCM methods). The joint order is
:data:`nao_cpg_env.joints.LEG_JOINTS` everywhere.
"""

from __future__ import annotations

import math

from nao_cpg_env.controllers import GYRO_NAMES, TORSO_ANGLE_NAMES
from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.robot import ACTUATOR_NAMES, FSR_NAMES

#: Standard gravity, m/s^2: NAOqi reports FSR loads in kilograms, the controllers take newtons.
GRAVITY: float = 9.80665
#: NAOqi's default port.
DEFAULT_PORT: int = 9559
#: ALMemory event NAOqi's fall manager raises when it detects a fall.
FALL_EVENT: str = "robotHasFallen"
#: Postures of ALRobotPosture used here.
STAND_POSTURE: str = "StandInit"
CROUCH_POSTURE: str = "Crouch"
#: The joints commands are sent to: the leg motors (RHipYawPitch has no motor of its own on NAO).
COMMAND_JOINTS: tuple[str, ...] = ACTUATOR_NAMES

_FSR_PLACES = {"FL": "FrontLeft", "FR": "FrontRight", "RL": "RearLeft", "RR": "RearRight"}


def joint_sensor_key(joint: str) -> str:
    """ALMemory key of a joint's measured angle (rad)."""
    return f"Device/SubDeviceList/{joint}/Position/Sensor/Value"


def joint_actuator_key(joint: str) -> str:
    """ALMemory / DCM key of a joint's commanded angle (rad)."""
    return f"Device/SubDeviceList/{joint}/Position/Actuator/Value"


def fsr_key(name: str) -> str:
    """ALMemory key of a foot sensor (kg) from its :data:`nao_cpg_env.robot.FSR_NAMES` name (``LFsrFL`` ...)."""
    foot = {"L": "LFoot", "R": "RFoot"}[name[0]]
    return f"Device/SubDeviceList/{foot}/FSR/{_FSR_PLACES[name[-2:]]}/Sensor/Value"


def inertial_key(name: str) -> str:
    """ALMemory key of an inertial-unit value (``AngleX``, ``GyroscopeZ`` ...)."""
    return f"Device/SubDeviceList/InertialSensor/{name}/Sensor/Value"


JOINT_SENSOR_KEYS: tuple[str, ...] = tuple(joint_sensor_key(j) for j in LEG_JOINTS)
FSR_KEYS: tuple[str, ...] = tuple(fsr_key(n) for n in FSR_NAMES)
GYRO_KEYS: tuple[str, ...] = tuple(inertial_key(n) for n in GYRO_NAMES)
TORSO_ANGLE_KEYS: tuple[str, ...] = tuple(inertial_key(n) for n in TORSO_ANGLE_NAMES)
#: Every key one control cycle reads, in :class:`~nao_cpg_env.controllers.Sensors` order.
SENSOR_KEYS: tuple[str, ...] = JOINT_SENSOR_KEYS + FSR_KEYS + GYRO_KEYS + TORSO_ANGLE_KEYS

_R = 1.0 / math.sqrt(2.0)
#: NAOqi's leg-joint conventions (torso frame: x forward, y left, z up; right-hand rule):
#: rotation axis and what a positive angle does. Aldebaran's "NAO joints" page.
NAOQI_LEG_AXES: dict[str, tuple[tuple[float, float, float], str]] = {
    "LHipYawPitch": ((0.0, _R, -_R), "thigh rotates about the axis 45 deg between +y and -z"),
    "LHipRoll": ((1.0, 0.0, 0.0), "leg swings to the robot's left (outward)"),
    "LHipPitch": ((0.0, 1.0, 0.0), "leg swings backward"),
    "LKneePitch": ((0.0, 1.0, 0.0), "knee bends (shank backward)"),
    "LAnklePitch": ((0.0, 1.0, 0.0), "toes down"),
    "LAnkleRoll": ((1.0, 0.0, 0.0), "sole's left edge up"),
    "RHipYawPitch": ((0.0, _R, _R), "thigh rotates about the axis 45 deg between +y and +z"),
    "RHipRoll": ((1.0, 0.0, 0.0), "leg swings to the robot's left (inward)"),
    "RHipPitch": ((0.0, 1.0, 0.0), "leg swings backward"),
    "RKneePitch": ((0.0, 1.0, 0.0), "knee bends (shank backward)"),
    "RAnklePitch": ((0.0, 1.0, 0.0), "toes down"),
    "RAnkleRoll": ((1.0, 0.0, 0.0), "sole's left edge up"),
}
