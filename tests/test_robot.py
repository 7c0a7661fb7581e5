"""Behaviour of the open NAO MuJoCo model against the published facts and physics."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from nao_cpg_env.paths import asset_path
from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.robot import (
    ACTUATOR_NAMES, FSR_NAMES, L_SOLE_SITE, R_SOLE_SITE, SENSOR_NAMES, STAND_KEYFRAME, TORSO_BODY,
    UNREAD_SENSORS, fsr_forces, leg_qpos, leg_targets_to_ctrl, load_model, model_path, reset_to_stand,
    simulation_spec, stand_pose, stand_pose_vector,
)

REPO = Path(__file__).resolve().parent.parent
G = 9.81
NAO_MASS = 5.305  # kg, published total of NAO H25 V5


def _module(name: str):
    return importlib.import_module(name)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return load_model()


@pytest.fixture(scope="module")
def facts() -> dict:
    return json.loads(asset_path("nao", "nao_h25_v50.json").read_text())


@pytest.fixture(scope="module")
def stand_run(model):
    """Hold the stand keyframe for 10 s; record torso height, uprightness, HipYawPitch pair, contact force."""
    data = mujoco.MjData(model)
    reset_to_stand(model, data)
    torso = model.body(TORSO_BODY).id
    z0 = data.xpos[torso][2]
    hyp_l, hyp_r = model.joint("LHipYawPitch").qposadr[0], model.joint("RHipYawPitch").qposadr[0]
    max_dz = max_hyp_gap = 0.0
    min_up = 1.0
    for _ in range(int(10.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        max_dz = max(max_dz, abs(data.xpos[torso][2] - z0))
        min_up = min(min_up, data.xmat[torso][8])  # z axis of the torso . world z
        max_hyp_gap = max(max_hyp_gap, abs(data.qpos[hyp_l] - data.qpos[hyp_r]))
    force = np.zeros(6)
    vertical = 0.0
    for i in range(data.ncon):
        mujoco.mj_contactForce(model, data, i, force)
        vertical += (data.contact[i].frame.reshape(3, 3).T @ force[:3])[2]
    return {"max_dz": max_dz, "min_up": min_up, "hyp_gap": max_hyp_gap, "vertical": vertical,
            "warnings": [int(w.number) for w in data.warning], "data": data}


def test_model_path_and_names(model):
    assert model_path().name == "nao.xml"
    assert model.nq == 7 + 12 and model.nv == 6 + 12
    assert tuple(model.joint(i).name for i in range(1, model.njnt)) == LEG_JOINTS
    assert tuple(model.actuator(i).name for i in range(model.nu)) == ACTUATOR_NAMES
    assert tuple(model.sensor(i).name for i in range(model.nsensor)) == SENSOR_NAMES
    for name in (L_SOLE_SITE, R_SOLE_SITE, *FSR_NAMES):
        model.site(name)
    assert model.body(TORSO_BODY).jntnum[0] == 1 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE


def test_total_mass_is_nao(model):
    assert model.body_subtreemass[model.body(TORSO_BODY).id] == pytest.approx(NAO_MASS, rel=0.01)


def test_every_link_inertial_is_the_table_value(model, facts):
    for body_id in range(1, model.nbody):
        link = facts["links"][model.body(body_id).name]
        assert model.body_mass[body_id] == pytest.approx(link["mass"], rel=1e-9)
        ixx, iyy, izz, ixy, ixz, iyz = link["inertia_about_com"]
        tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        # MuJoCo stores principal moments; they are the tensor's eigenvalues (a rotation invariant).
        np.testing.assert_allclose(np.sort(model.body_inertia[body_id]), np.linalg.eigvalsh(tensor), rtol=1e-6,
                                   atol=1e-12)


def test_zero_pose_forward_kinematics(model):
    data = mujoco.MjData(model)
    data.qpos[:] = 0.0
    data.qpos[3] = 1.0
    mujoco.mj_kinematics(model, data)
    torso = data.xpos[model.body(TORSO_BODY).id]
    left = data.site_xpos[model.site(L_SOLE_SITE).id] - torso
    right = data.site_xpos[model.site(R_SOLE_SITE).id] - torso
    np.testing.assert_allclose(left, [0.0, 0.05, -0.333], atol=1e-3)
    np.testing.assert_allclose(right, [0.0, -0.05, -0.333], atol=1e-3)


def test_joint_ranges_axes_and_limits_equal_the_table(model, facts):
    table = {j["name"]: j for j in facts["joints"]}
    for name in LEG_JOINTS:
        j = model.joint(name)
        assert j.limited[0]
        np.testing.assert_allclose(j.range, [table[name]["lower"], table[name]["upper"]], rtol=0, atol=1e-12)
        axis = np.asarray(table[name]["axis"]) / np.linalg.norm(table[name]["axis"])
        np.testing.assert_allclose(model.jnt_axis[j.id], axis, atol=1e-6)
    for name in ACTUATOR_NAMES:
        a = model.actuator(name)
        np.testing.assert_allclose(a.forcerange, [-table[name]["effort"], table[name]["effort"]])


def test_armature_dominates_link_inertia(model):
    # Reflected rotor inertia of the knee (J N^2) exceeds the shank's own inertia many times over.
    knee_dof = model.joint("LKneePitch").dofadr[0]
    assert model.dof_armature[knee_dof] > 10 * model.body_inertia[model.body("LTibia").id].max()


def test_stand_keyframe_is_feet_flat_and_ctrl_is_pose(model):
    key = model.key(STAND_KEYFRAME)
    pose = stand_pose(model)
    assert list(pose) == list(LEG_JOINTS)
    np.testing.assert_allclose(key.ctrl, leg_targets_to_ctrl(stand_pose_vector(model)))
    # Feet flat <=> hip + knee + ankle pitch = 0 (parallel pitch axes); knees bent.
    for side in "LR":
        assert pose[f"{side}HipPitch"] + pose[f"{side}KneePitch"] + pose[f"{side}AnklePitch"] == pytest.approx(0)
        assert 0.2 < pose[f"{side}KneePitch"] < 1.2
    data = mujoco.MjData(model)
    reset_to_stand(model, data)
    for site in (L_SOLE_SITE, R_SOLE_SITE):
        assert abs(data.site_xpos[model.site(site).id][2]) < 2e-3
        assert data.site_xmat[model.site(site).id][8] > np.cos(np.radians(1.0))


def test_standing_ten_seconds_holds(stand_run):
    assert stand_run["max_dz"] < 0.01
    assert stand_run["min_up"] > np.cos(np.radians(5.0))
    assert stand_run["hyp_gap"] < 1e-3
    assert stand_run["warnings"] == [0] * len(stand_run["warnings"])


def test_standing_contact_force_equals_weight(model, stand_run):
    weight = model.body_subtreemass[model.body(TORSO_BODY).id] * G
    assert stand_run["vertical"] == pytest.approx(weight, rel=0.02)
    fsr = fsr_forces(model, stand_run["data"])
    assert sum(fsr.values()) == pytest.approx(weight, rel=0.02)
    left = sum(v for k, v in fsr.items() if k.startswith("L"))
    right = sum(v for k, v in fsr.items() if k.startswith("R"))
    assert left == pytest.approx(right, rel=0.05)  # the model is left-right symmetric


def test_accelerometer_reads_gravity_and_joint_sensors_read_state(model, stand_run):
    data = stand_run["data"]
    np.testing.assert_allclose(data.sensor("accelerometer").data, [0.0, 0.0, G], atol=0.1)
    np.testing.assert_allclose(data.sensor("gyrometer").data, 0.0, atol=1e-2)
    np.testing.assert_allclose([data.sensor(f"{j}_pos").data[0] for j in LEG_JOINTS], leg_qpos(model, data), atol=1e-6)


def test_simulation_model_is_the_same_physics_without_unread_sensors(model):
    sim = simulation_spec().compile()
    names = [sim.sensor(i).name for i in range(sim.nsensor)]
    assert names == [n for n in SENSOR_NAMES if n not in UNREAD_SENSORS]
    full, lean = mujoco.MjData(model), mujoco.MjData(sim)
    reset_to_stand(model, full)
    reset_to_stand(sim, lean)
    pose = leg_targets_to_ctrl(stand_pose_vector(model))
    rng = np.random.default_rng(3)
    for k in range(1500):  # 3 s of random joint targets: contacts made and broken, the robot may fall
        if k % 10 == 0:
            full.ctrl[:] = lean.ctrl[:] = pose + rng.normal(0.0, 0.15, model.nu)
        mujoco.mj_step(model, full)
        mujoco.mj_step(sim, lean)
    assert np.array_equal(full.qpos, lean.qpos) and np.array_equal(full.qvel, lean.qvel)
    assert np.array_equal(full.actuator_force, lean.actuator_force)
    for name in names:  # the sensors it keeps read what the full model's read
        assert np.array_equal(full.sensor(name).data, lean.sensor(name).data), name


def test_hip_yaw_pitch_follows_left_target():
    fixed = load_model(fixed_base=True)
    data = mujoco.MjData(fixed)
    reset_to_stand(fixed, data)
    targets = stand_pose_vector(fixed)
    targets[LEG_JOINTS.index("LHipYawPitch")] = -0.3
    targets[LEG_JOINTS.index("RHipYawPitch")] = +0.5  # ignored: the coupled joint has no motor
    data.ctrl[:] = leg_targets_to_ctrl(targets)
    for _ in range(500):
        mujoco.mj_step(fixed, data)
    q = dict(zip(LEG_JOINTS, leg_qpos(fixed, data)))
    assert q["LHipYawPitch"] == pytest.approx(-0.3, abs=0.02)
    assert q["RHipYawPitch"] == pytest.approx(q["LHipYawPitch"], abs=1e-3)


def test_leg_targets_to_ctrl_columns_and_errors():
    targets = np.arange(12.0)
    ctrl = leg_targets_to_ctrl(targets)
    assert ctrl.tolist() == [float(LEG_JOINTS.index(a)) for a in ACTUATOR_NAMES]
    assert leg_targets_to_ctrl(np.zeros((5, 12))).shape == (5, 11)
    with pytest.raises(ValueError, match="12 leg joints"):
        leg_targets_to_ctrl(np.zeros(11))
    bad = np.zeros(12)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="LKneePitch"):
        leg_targets_to_ctrl(bad)


@pytest.mark.parametrize("joint,sign", [("LHipPitch", -1.0), ("LKneePitch", 1.0), ("LAnklePitch", 1.0)])
def test_step_response_settles_on_target(joint, sign):
    step_response = _module("nao_cpg_env.devtools.step_response")
    t, q, q0, target = step_response.step_trace(joint, sign * 0.2, 0.6)
    m = step_response.step_metrics(t, q, q0, target)
    print(f"{joint}: delay {m['delay_10pct_s'] * 1e3:.0f} ms, rise {m['rise_time_10_90_s'] * 1e3:.0f} ms, "
          f"overshoot {m['overshoot_pct']:.1f} %")
    assert abs(m["final_error_rad"]) < 0.1 * 0.2  # within 10 % of the step (gravity sag under finite kp)
    assert 0 < m["delay_10pct_s"] < m["delay_10pct_s"] + m["rise_time_10_90_s"] < 0.2
    assert m["overshoot_pct"] < 50


def test_regenerating_gives_the_committed_file():
    build_model = _module("nao_cpg_env.model_builder")
    assert build_model.build() == model_path().read_text()


def test_generator_names_missing_facts(tmp_path):
    build_model = _module("nao_cpg_env.model_builder")
    with pytest.raises(FileNotFoundError, match="nope.json"):
        build_model.load_facts(tmp_path / "nope.json")
    facts = json.loads(asset_path("nao", "nao_h25_v50.json").read_text())
    facts["joints"] = [j for j in facts["joints"] if j["name"] != "LKneePitch"]
    broken = tmp_path / "facts.json"
    broken.write_text(json.dumps(facts))
    with pytest.raises(ValueError, match="LKneePitch"):
        build_model.load_facts(broken)


def test_feet_collide_with_each_other():
    # Both legs rolled inward far enough that the foot boxes would overlap by ~3 cm without contact.
    fixed = load_model(fixed_base=True)
    data = mujoco.MjData(fixed)
    reset_to_stand(fixed, data)
    targets = stand_pose_vector(fixed)
    targets[LEG_JOINTS.index("LHipRoll")] = -0.25
    targets[LEG_JOINTS.index("RHipRoll")] = +0.25
    data.ctrl[:] = leg_targets_to_ctrl(targets)
    for _ in range(500):
        mujoco.mj_step(fixed, data)
    frame = np.zeros(6)
    gap = mujoco.mj_geomDistance(fixed, data, fixed.geom("l_foot").id, fixed.geom("r_foot").id, 0.5, frame)
    assert gap > -0.005
    assert data.qpos[fixed.joint("LHipRoll").qposadr[0]] > -0.2  # blocked by the other foot


@pytest.mark.parametrize("cone", [mujoco.mjtCone.mjCONE_PYRAMIDAL, mujoco.mjtCone.mjCONE_ELLIPTIC])
def test_standing_is_insensitive_to_the_friction_cone(cone):
    model = load_model()
    model.opt.cone = cone
    data = mujoco.MjData(model)
    reset_to_stand(model, data)
    z0 = data.qpos[2]
    for _ in range(1000):
        mujoco.mj_step(model, data)
    weight = model.body_subtreemass[1] * G
    assert sum(fsr_forces(model, data).values()) == pytest.approx(weight, rel=0.02)
    assert abs(data.qpos[2] - z0) < 1e-3 and np.hypot(*data.qpos[:2]) < 1e-3
