"""Reference gaits: IK, ZMP, periodicity, the target rule, the loader and a short playback."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nao_cpg_env.joints import CPG_JOINTS, LEG_JOINTS
from nao_cpg_env.paper import FIT_WINDOW, GAIT_PERIOD
from nao_cpg_env.reference import load_reference
from nao_cpg_env.reference.footsteps import foot_polygon
from nao_cpg_env.reference.generator import GAIT_PARAMS, generate_walk
from nao_cpg_env.reference.harmonics import harmonic_reproduction, upward_mean_crossing_phase
from nao_cpg_env.kinematics import (
    FOOT_HEIGHT, HIP_OFFSET_Y, HIP_OFFSET_Z, THIGH_LENGTH, TIBIA_LENGTH,
    leg_fk, leg_ik, rot_y, rot_z, sole_level_ankle_roll,
)
from nao_cpg_env.targets import LegTargetRule, estimate_phase, rule_for_gait

CPG_COLS = [LEG_JOINTS.index(j) for j in CPG_JOINTS]


@pytest.fixture(scope="module")
def walks():
    from nao_cpg_env.reference.model_com import model_com_function

    com_fn = model_com_function()
    return {g: generate_walk(p, com_fn=com_fn) for g, p in GAIT_PARAMS.items()}


# --- kinematics -------------------------------------------------------------------------------

@pytest.mark.parametrize("side, sign", [("left", 1.0), ("right", -1.0)])
def test_fk_matches_analytic_poses(side, sign):
    zero = leg_fk(np.zeros(6), side)
    np.testing.assert_allclose(zero.position, [0, sign * HIP_OFFSET_Y, -(HIP_OFFSET_Z + THIGH_LENGTH + TIBIA_LENGTH + FOOT_HEIGHT)], atol=1e-12)
    th = 0.4  # symmetric crouch: thigh and shin at +-th, foot level, hip straight above the ankle
    crouch = leg_fk([0, 0, -th, 2 * th, -th, 0], side)
    np.testing.assert_allclose(crouch.rotation, np.eye(3), atol=1e-12)
    expected_x = THIGH_LENGTH * np.sin(th) - TIBIA_LENGTH * np.sin(th)
    expected_z = -(HIP_OFFSET_Z + (THIGH_LENGTH + TIBIA_LENGTH) * np.cos(th) + FOOT_HEIGHT)
    np.testing.assert_allclose(crouch.position, [expected_x, sign * HIP_OFFSET_Y, expected_z], atol=1e-12)


def _gait_foot_poses(walks, side_index):
    """Sole poses of the generated gaits in the torso frame, plus random perturbations of them."""
    rng = np.random.default_rng(0)
    pos, rot = [], []
    for w in walks.values():
        r_t = rot_z(w.torso_yaw)
        p = np.einsum("tji,tj->ti", r_t, w.plan.feet[:, side_index, :3] - w.torso_position)
        r = np.swapaxes(r_t, -1, -2) @ rot_z(w.plan.feet[:, side_index, 3])
        # perturb around the gait's poses, the sole raised 0-10 mm (the gait reaches near full leg extension)
        pos.append(p + rng.uniform([-0.005, -0.005, 0.0], [0.005, 0.005, 0.01], p.shape))
        rot.append(r @ rot_z(rng.uniform(-0.05, 0.05, len(p))) @ rot_y(rng.uniform(-0.05, 0.05, len(p))))
    return np.concatenate(pos), np.concatenate(rot)


@pytest.mark.parametrize("side, index", [("left", 0), ("right", 1)])
def test_ik_round_trip_over_gait_workspace(walks, side, index):
    pos, rot = _gait_foot_poses(walks, index)
    fk = leg_fk(leg_ik(pos, rot, side), side)
    assert np.max(np.abs(fk.position - pos)) < 1e-6
    assert np.max(np.abs(fk.rotation - rot)) < 1e-6


def test_ik_rejects_unreachable_pose():
    with pytest.raises(ValueError, match="out of reach"):
        leg_ik(np.array([0.0, 0.05, -0.40]), np.eye(3), "left")
    with pytest.raises(ValueError, match="side"):
        leg_fk(np.zeros(6), "middle")
    with pytest.raises(ValueError, match="left foot pose has NaN"):
        leg_ik(np.array([0.0, np.nan, -0.30]), np.eye(3), "left")


def test_sole_level_ankle_roll_keeps_sole_level():
    rng = np.random.default_rng(1)
    q, hr, hp, kn = rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.7, -0.2, 50), rng.uniform(0.5, 1.4, 50)
    ap = -(hp + kn) + rng.uniform(-0.2, 0.2, 50)
    for side in ("left", "right"):
        ar = sole_level_ankle_roll(q, hr, hp + kn + ap, side)
        r = leg_fk(np.column_stack([q, hr, hp, kn, ap, ar]), side).rotation
        np.testing.assert_allclose(r[:, 2, 1], 0.0, atol=1e-12)  # the sole's y axis is horizontal
    np.testing.assert_allclose(sole_level_ankle_roll(0.0, hr, 0.0, "left"), -hr, atol=1e-12)


# --- generator ---------------------------------------------------------------------------------

def _inside_margin(point, polygon):
    """Signed distance from a point to the edges of a convex polygon (positive inside)."""
    area = np.sum(polygon[:, 0] * np.roll(polygon[:, 1], -1) - np.roll(polygon[:, 0], -1) * polygon[:, 1])
    orient = 1.0 if area > 0 else -1.0
    d = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
        e = b - a
        n = orient * np.array([-e[1], e[0]]) / np.linalg.norm(e)
        d.append((point - a) @ n)
    return min(d)


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _hull(points):
    pts = sorted(map(tuple, points))

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and _cross(np.subtract(out[-1], out[-2]), np.subtract(p, out[-2])) <= 0:
                out.pop()
            out.append(p)
        return out

    return np.array(half(pts)[:-1] + half(pts[::-1])[:-1])


@pytest.mark.parametrize("gait", ["straight", "circular"])
def test_zmp_inside_support_polygon(walks, gait):
    """The preview-control ZMP stays at least 8 mm inside the support polygon in steady walking."""
    w = walks[gait]
    margin = np.inf
    start = w.params.stand_time + w.params.period  # steady walking: the cycles the references are cut from
    steady = np.nonzero((w.time >= start) & (w.time < start + (w.params.n_cycles - 1) * w.params.period))[0]
    for i in steady[::3]:
        support = w.plan.support[i]
        feet = [s for s in (0, 1) if support in (s, 2)]
        poly = _hull(np.vstack([foot_polygon(w.plan.feet[i, s, [0, 1, 3]], s) for s in feet]))
        margin = min(margin, _inside_margin(w.zmp[i], poly))
    assert margin > 0.008


@pytest.mark.parametrize("gait", ["straight", "circular"])
def test_feet_never_overlap(walks, gait):
    w = walks[gait]
    for i in range(0, w.time.size, 5):
        p, q = (foot_polygon(w.plan.feet[i, s, [0, 1, 3]], s) for s in (0, 1))
        assert all(_inside_margin(c, q) < 0 for c in p) and all(_inside_margin(c, p) < 0 for c in q)


@pytest.mark.parametrize("gait", ["straight", "circular"])
def test_generated_gait_is_periodic_and_coupled(walks, gait):
    w = walks[gait]
    np.testing.assert_allclose(w.cycle(3), w.cycle(4), atol=1e-9)
    np.testing.assert_array_equal(w.angles[:, 0], w.angles[:, 6])  # one HipYawPitch motor
    if gait == "straight":
        assert np.max(np.abs(w.angles[:, 0])) < 1e-12


# --- shipped references and the rule ----------------------------------------------------------

@pytest.mark.parametrize("name", ["straight", "circular", "straight_measured", "circular_measured"])
def test_shipped_reference_is_periodic_and_long_enough(name):
    ref = load_reference(name)
    assert ref.joint_names == LEG_JOINTS
    assert ref.period == GAIT_PERIOD
    assert ref.time[-1] >= FIT_WINDOW[1]
    n = int(round(ref.period / ref.dt))
    np.testing.assert_array_equal(ref.angles[n:], ref.angles[:-n])


@pytest.mark.parametrize("name, gait", [("straight", "straight"), ("circular", "circular"), ("straight_measured", "straight"), ("circular_measured", "circular")])
def test_shipped_reference_obeys_the_rule(name, gait):
    ref = load_reference(name)
    rule = rule_for_gait(gait)
    np.testing.assert_allclose(rule(ref.select(CPG_JOINTS), ref.phase), ref.angles, atol=2e-6)


def test_rule_straight_is_mirror_ankle_and_zero_yaw():
    y = np.random.default_rng(2).uniform(-0.3, 0.3, (5, 7, 8))
    y[..., CPG_JOINTS.index("LAnklePitch")] = -(y[..., CPG_JOINTS.index("LHipPitch")] + y[..., CPG_JOINTS.index("LKneePitch")])
    out = LegTargetRule()(y, np.zeros((5, 7)))
    assert out.shape == (5, 7, 12)
    np.testing.assert_allclose(out[..., LEG_JOINTS.index("LAnkleRoll")], -y[..., CPG_JOINTS.index("LHipRoll")], atol=1e-12)
    assert np.all(out[..., LEG_JOINTS.index("LHipYawPitch")] == 0)
    with pytest.raises(ValueError, match="phase"):
        LegTargetRule()(y, np.zeros(7))


def test_phase_estimator_recovers_phase_of_a_sinusoid():
    dt, phi0 = 0.01, 0.3
    t = np.arange(0, 15, dt)
    phase = np.mod(t / GAIT_PERIOD + 0.1, 1.0)
    hip = -0.4 + 0.2 * np.sin(2 * np.pi * (phase - phi0))  # rises through its mean at phase phi0
    est = estimate_phase(np.stack([hip, hip]), dt, crossing_phase=phi0)
    err = np.angle(np.exp(2j * np.pi * (est[:, t > 6] - phase[t > 6]))) / (2 * np.pi)
    assert np.max(np.abs(err)) < 0.01


def test_phase_estimator_on_the_reference():
    ref = load_reference("circular", dt=0.01)
    rule = rule_for_gait("circular")
    est = estimate_phase(ref.select(["LHipPitch"])[:, 0], 0.01, crossing_phase=rule.hip_crossing_phase)
    err = np.angle(np.exp(2j * np.pi * (est - ref.phase)))[ref.time > 6] / (2 * np.pi)
    assert np.max(np.abs(err)) < 0.01


def test_harmonics():
    n = 300
    ph = np.arange(n) / n
    x = np.column_stack([0.3 + np.sin(2 * np.pi * ph) + 0.2 * np.cos(6 * np.pi * ph), np.sin(2 * np.pi * (ph - 0.25))])
    np.testing.assert_allclose(harmonic_reproduction(x, 3), x, atol=1e-12)
    np.testing.assert_allclose(harmonic_reproduction(x, 2)[:, 0], 0.3 + np.sin(2 * np.pi * ph), atol=1e-12)
    assert upward_mean_crossing_phase(x[:, 1]) == pytest.approx(0.25, abs=1e-3)


# --- loader ------------------------------------------------------------------------------------

def _write(path: Path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def _good_rows(n=50, dt=0.02):
    t = np.arange(n) * dt
    return [[f"{ti:.3f}", *np.round(0.1 * np.sin(ti + np.arange(12)), 6)] for ti in t]


def test_loader_resamples_and_selects(tmp_path):
    path = _write(tmp_path / "log.csv", ["time", *LEG_JOINTS], _good_rows())
    ref = load_reference(path, dt=0.01, period=1.0)
    assert ref.dt == pytest.approx(0.01)
    assert ref.period == 1.0
    np.testing.assert_allclose(ref.select(["LHipRoll"])[::2, 0], 0.1 * np.sin(np.arange(50) * 0.02 + 1), atol=1e-6)
    with pytest.raises(ValueError, match="RShoulderPitch"):
        ref.select(["RShoulderPitch"])


def test_loader_reads_almemory_keys(tmp_path):
    header = ["time"] + [f"Device/SubDeviceList/{j}/Position/Sensor/Value" for j in LEG_JOINTS] + ["Device/SubDeviceList/LHipPitch/Position/Actuator/Value"]
    rows = [r + ["9.9"] for r in _good_rows()]
    ref = load_reference(_write(tmp_path / "almemory.csv", header, rows), period=2.0)
    assert ref.joint_names == LEG_JOINTS
    assert np.max(np.abs(ref.select(["LHipPitch"]))) <= 0.1  # the sensor column wins over the actuator one


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda h, r: (h[:3] + h[4:], [x[:3] + x[4:] for x in r]), "missing joint column.*LHipPitch"),
        (lambda h, r: (h, r[:10] + [r[12]] + r[11:12] + r[13:]), "time not strictly increasing at row 13"),
        (lambda h, r: (h, r[:5] + [r[5][:4] + ["nan"] + r[5][5:]] + r[6:]), "row 7, column 'LKneePitch': NaN"),
        (lambda h, r: (h, r[:3] + [r[3][:9] + ["35.0"] + r[3][10:]] + r[4:]), "row 5, column 'RHipPitch'.*degrees"),
        (lambda h, r: (["tick", *h[1:]], r), "no time column"),
    ],
)
def test_loader_errors_name_the_fault(tmp_path, mutate, message):
    header, rows = mutate(["time", *LEG_JOINTS], _good_rows())
    with pytest.raises(ValueError, match=message):
        load_reference(_write(tmp_path / "bad.csv", header, rows), period=1.0)


def test_loader_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_reference(tmp_path / "nope.csv")
    with pytest.raises(FileNotFoundError, match="unknown reference 'no_such_gait'.*straight"):
        load_reference("no_such_gait")


def test_loader_rejects_bad_dt_and_period(tmp_path):
    path = _write(tmp_path / "ok.csv", ["time", *LEG_JOINTS], _good_rows())
    span = load_reference(path, period=1.0).time[-1]
    for dt in (0.0, -0.01, float("nan"), float("inf"), 2 * span):
        with pytest.raises(ValueError, match="dt must be > 0"):
            load_reference(path, dt=dt, period=1.0)
    (tmp_path / "ok_params.json").write_text('{"period": "three"}')
    with pytest.raises(ValueError, match="ok.csv: period must be a positive number"):
        load_reference(path)


def test_ik_dimensions_are_the_published_ones():
    # NAO H25 V5 leg (Aldebaran documentation, as quoted in the issue): hip offset 0.05 / 0.085 m,
    # thigh 0.100, tibia 0.1029, foot height 0.04511; sole outline x -0.047..+0.110, 0.088 m wide
    from nao_cpg_env import kinematics
    from nao_cpg_env.reference import footsteps

    assert (kinematics.HIP_OFFSET_Y, kinematics.HIP_OFFSET_Z) == (0.05, 0.085)
    assert (kinematics.THIGH_LENGTH, kinematics.TIBIA_LENGTH, kinematics.FOOT_HEIGHT) == (0.100, 0.1029, 0.04511)
    assert (footsteps.FOOT_BACK, footsteps.FOOT_FRONT) == (0.047, 0.110)
    assert footsteps.FOOT_INNER + footsteps.FOOT_OUTER == pytest.approx(0.088)


# --- physics -----------------------------------------------------------------------------------

@pytest.mark.parametrize("gait", ["straight", "circular"])
def test_short_playback_does_not_fall(gait):
    from nao_cpg_env.reference.playback import play

    ref = load_reference(gait)
    n = int(round(ref.period / ref.dt))
    result = play(ref.angles[:n], ref.dt, 2)
    assert not result.fell
    assert result.forward_per_cycle > 0 if gait == "straight" else result.yaw_total < 0


def test_reference_cycle_chord_is_the_circular_reference_walks():
    """The circular path target's centre is what the circular reference makes good per cycle in physics, averaged
    over where its cycles start; cut at the reference's own cycle starts the chord is larger (0.061 m)."""
    from nao_cpg_env.envs.walking import cycle_chord_per_cycle
    from nao_cpg_env.reference.playback import play
    from nao_cpg_env.robustness import REFERENCE_CYCLE_CHORD

    ref = load_reference("circular")
    n = int(round(ref.period / ref.dt))
    result = play(ref.angles[:n], ref.dt, 6)
    assert not result.fell
    assert cycle_chord_per_cycle(result.torso_xy, result.timestep, n * ref.dt) == pytest.approx(REFERENCE_CYCLE_CHORD, rel=0.02)
    assert result.distance_per_cycle > 1.4 * REFERENCE_CYCLE_CHORD


def test_rule_from_cycle_reproduces_its_cycle_and_json_round_trip(tmp_path):
    import json

    from nao_cpg_env.reference.build import apply_rule, rule_from_cycle
    from nao_cpg_env.targets import rule_from_json

    rng = np.random.default_rng(4)
    n = 60
    ph = np.arange(n) / n
    cycle = np.column_stack([0.2 * np.sin(2 * np.pi * (ph + j / 12)) for j in range(12)]) + rng.normal(0, 0.01, (n, 12))
    cycle[:, LEG_JOINTS.index("RHipYawPitch")] = cycle[:, LEG_JOINTS.index("LHipYawPitch")]
    rule = rule_from_cycle(cycle, "circular", turning=True)
    assert rule.needs_phase
    np.testing.assert_allclose(apply_rule(rule, cycle), cycle, atol=1e-12)
    path = tmp_path / "x_params.json"
    path.write_text(json.dumps({"target_rule": rule.to_json_dict()}))
    again = rule_from_json(path)
    np.testing.assert_allclose(apply_rule(again, cycle), cycle, atol=1e-8)
    # halfway between samples the lookup interpolates linearly and wraps at phase 1
    mid = again.hip_yaw_pitch(np.array([(n - 0.5) / n]))
    assert mid[0] == pytest.approx(0.5 * (cycle[-1, 0] + cycle[0, 0]), abs=1e-8)


def test_reference_periodic_extension_and_cycles():
    ref = load_reference("straight")
    short = ref.window(0.0, ref.period)
    long = short.periodic(4 * ref.period)
    assert long.time.size == 4 * short.time.size
    np.testing.assert_allclose(long.angles, ref.window(0.0, 4 * ref.period).angles, atol=1e-12)
    np.testing.assert_array_equal(ref.cycle(2), ref.cycle(0))
    with pytest.raises(ValueError, match="window"):
        ref.window(100.0, 101.0)


def test_commanded_references_stay_inside_the_joint_ranges():
    from nao_cpg_env.robot import load_model

    model = load_model()
    for gait in ("straight", "circular"):
        ref = load_reference(gait)
        for j, name in enumerate(ref.joint_names):
            lo, hi = model.joint(name).range
            assert lo <= ref.angles[:, j].min() and ref.angles[:, j].max() <= hi, (gait, name)


def test_feedforward_makes_the_sensors_follow_the_plan(walks):
    from nao_cpg_env.reference.build import phase_average
    from nao_cpg_env.reference.feedforward import feedforward_offsets
    from nao_cpg_env.reference.playback import play
    from nao_cpg_env.robot import load_model

    w = walks["straight"]
    n = w.params.samples_per_cycle
    start = int(round(w.params.stand_time / w.params.dt)) + 3 * n
    planned = w.cycle(3)
    offsets = feedforward_offsets(load_model(), w)[start : start + n]
    rms = {}
    for label, command in (("plain", planned), ("feedforward", planned + offsets)):
        result = play(command, w.params.dt, 3)
        assert not result.fell
        rms[label] = np.sqrt(np.mean((phase_average(result.measured, n, 1) - planned)[:, CPG_COLS] ** 2))
    assert rms["feedforward"] < 0.005 < 0.01 < rms["plain"]


def test_harmonic_reference_csv_holds_only_k_harmonics_and_fits_through_the_loader(tmp_path):
    from nao_cpg_env.devtools import harmonic_reference as module
    from nao_cpg_env.reference import load_reference

    out = module.main(["--gait", "straight", "--k", "2", "--out", str(tmp_path / "k2.csv")])
    ref = load_reference(out, period=3.0)
    n = int(round(3.0 / ref.dt))
    x = ref.angles[:n]
    spec_x = np.fft.rfft(x, axis=0)
    # nothing above the 2nd harmonic, and every cycle the same
    assert np.abs(spec_x[3:]).max() < 1e-3 * np.abs(spec_x[1:3]).max()
    np.testing.assert_allclose(ref.angles[n:2 * n], x, atol=1e-6)
    with pytest.raises(SystemExit, match="--k must be >= 1"):
        module.main(["--gait", "straight", "--k", "0", "--out", str(tmp_path / "k0.csv")])
