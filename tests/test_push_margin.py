"""The push-margin experiment's variants: the lean against the controller it wraps, the capture step's pose
against MuJoCo's forward kinematics, its settings' errors, and the impulse against the model's mass."""

import math

import mujoco
import numpy as np
import pytest

from nao_cpg_env import robot
from nao_cpg_env.bench.push_margin import CaptureStep, PushVariantCPG, crossover_reach, impulse_bound
from nao_cpg_env.controller_file import read_controller
from nao_cpg_env.controllers import FeedbackCPG, Sensors
from nao_cpg_env.envs.closed_loop import torso_angles
from nao_cpg_env.envs.rollout import FOOT_GEOMS
from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.paths import asset_path

SPEC = read_controller(asset_path("genomes", "straight_steer.json"))
COL = {name: i for i, name in enumerate(LEG_JOINTS)}


def _sensors(joints, left_force, right_force, pitch=0.0, pitch_rate=0.0):
    fsr = np.r_[np.full(4, left_force / 4), np.full(4, right_force / 4)]
    return Sensors(np.asarray(joints, float)[None], fsr[None], np.array([[0.0, pitch_rate, 0.0]]), np.array([[0.0, pitch]]))


def _make(cls, **kw):
    return cls(SPEC.genome, SPEC.gains, SPEC.gait, kinds=SPEC.kinds, control_period=SPEC.control_period, **kw)


def test_a_lean_adds_to_both_ankle_pitches_only_and_no_lean_is_the_controller():
    base, zero, lean = _make(FeedbackCPG), _make(PushVariantCPG), _make(PushVariantCPG, lean=0.05)
    rng = np.random.default_rng(0)
    ankles = [COL["LAnklePitch"], COL["RAnklePitch"]]
    for tick in range(30):
        s = _sensors(rng.normal(0, 0.1, 12), 20.0 * (tick % 7 > 2), 25.0, pitch=0.01 * math.sin(tick), pitch_rate=0.1)
        want, got0, got = base.step(s), zero.step(s), lean.step(s)
        assert np.array_equal(want, got0)
        assert np.allclose(got[:, ankles] - want[:, ankles], 0.05, atol=1e-12)
        others = [i for i in range(12) if i not in ankles]
        assert np.array_equal(got[:, others], want[:, others])


def _sole_tilt(pitch: float, leg_pose: dict[str, float]) -> float:
    """Angle (rad) between the left foot box's z axis and the world's, the torso pitched by ``pitch``."""
    model = robot.load_model()
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    data.qpos[3:7] = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
    assert math.isclose(torso_angles(data.qpos[3:7])[1], pitch, abs_tol=1e-12)  # NAOqi's AngleY of it
    for name in LEG_JOINTS:  # a straight leg but for the pose's pitches
        data.qpos[model.joint(name).qposadr[0]] = leg_pose.get(name, 0.0)
    mujoco.mj_forward(model, data)
    z_axis = data.geom_xmat[model.geom(FOOT_GEOMS[0]).id].reshape(3, 3)[:, 2]
    return math.acos(min(1.0, z_axis[2]))


def test_the_capture_step_puts_the_unloaded_foot_beyond_the_other_toward_the_fall_with_its_sole_level():
    c = CaptureStep(catch_threshold=0.2, catch_lead=0.17, catch_reach=0.3, catch_time=0.3, catch_lift=0.3)
    ctrl, base = _make(PushVariantCPG, capture=c), _make(FeedbackCPG)
    joints = np.zeros(12)
    joints[[COL["RHipPitch"], COL["RKneePitch"], COL["RAnklePitch"]]] = (-0.4, 0.9, -0.5)
    for _ in range(20):  # walking upright: no capture step
        ctrl.step(_sensors(joints, 0.0, 40.0)), base.step(_sensors(joints, 0.0, 40.0))
    assert ctrl.catches.sum() == 0
    pitch, rate = -0.12, -1.5  # falling backward: lean -0.12 + 0.17 * -1.5 beyond the threshold
    n_full = int(round(0.5 * c.catch_time / ctrl.control_period))  # the blend is complete at half the step time
    for k in range(n_full):
        out, base_out = ctrl.step(_sensors(joints, 0.0, 40.0, pitch, rate)), base.step(_sensors(joints, 0.0, 40.0, pitch, rate))
    assert ctrl.catches.tolist() == [1]
    u = n_full * ctrl.control_period / c.catch_time
    hip, knee, ankle = out[0, COL["LHipPitch"]], out[0, COL["LKneePitch"]], out[0, COL["LAnklePitch"]]
    assert math.isclose(hip, -0.4 + 0.3, abs_tol=1e-12)  # 0.3 rad further back than the standing leg
    assert math.isclose(knee, 0.9 + 0.3 * math.sin(math.pi * u), abs_tol=1e-12)
    assert _sole_tilt(pitch, {"LHipPitch": hip, "LKneePitch": knee, "LAnklePitch": ankle}) < 1e-6
    assert _sole_tilt(pitch, {"LHipPitch": hip, "LKneePitch": knee, "LAnklePitch": ankle + 0.1}) > 0.09
    others = [i for i in range(12) if i not in (COL["LHipPitch"], COL["LKneePitch"], COL["LAnklePitch"])]
    assert np.array_equal(out[:, others], base_out[:, others])  # the rest is the controller's


def test_capture_step_settings_errors_name_the_setting():
    with pytest.raises(ValueError, match="catch_reach"):
        CaptureStep(catch_reach=-0.1)
    with pytest.raises(ValueError, match="expected NAME=VALUE"):
        CaptureStep.parse("reach=0.3")
    with pytest.raises(ValueError, match="catch_time = 'x'"):
        CaptureStep.parse("catch_time=x")
    assert CaptureStep.parse("catch_reach=0.5").catch_reach == 0.5


def test_the_impulse_bound_uses_the_models_whole_mass():
    b = impulse_bound("push_25N_sagittal")
    model = robot.load_model()
    assert math.isclose(b["mass_kg"], mujoco.mj_getTotalmass(model), rel_tol=1e-12)
    assert math.isclose(b["velocity_change_m_s"] * b["mass_kg"], 25.0 * 0.1, rel_tol=1e-12)  # F * duration
    assert math.isclose(b["capture_point_shift_m"], b["velocity_change_m_s"] * math.sqrt(b["com_height_m"] / 9.81), rel_tol=1e-3)


def test_the_crossover_reach_turns_the_right_leg_inward():
    model = robot.load_model()
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    mujoco.mj_forward(model, data)
    g = model.geom(FOOT_GEOMS[1])
    standing_edge = data.geom_xpos[g.id][1] + g.size[1]  # the right sole's left edge, standing (axis-aligned)
    reach = crossover_reach()
    assert reach["swing_sole_farthest_edge_m"] > standing_edge + 0.05  # the inward limit moves it toward the left foot
    assert math.isclose(reach["short_by_m"], reach["loaded_sole_outer_edge_m"] - reach["swing_sole_farthest_edge_m"])
