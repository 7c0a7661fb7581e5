"""The controller seam and the NAO deployment, against the fake NAOqi session (no ``qi`` needed)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from nao_cpg_env import robot
from nao_cpg_env.controllers import OpenLoopCPG, PhaseTracker, StartBlend
from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
from nao_cpg_env.envs.gaits import cpg_phase
from nao_cpg_env.genomes import read_genome
from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.nao_facts import joint_fact
from nao_cpg_env.naoqi import keys
from nao_cpg_env.controller_file import read_controller
from nao_cpg_env.controllers import FEEDBACK_KIND_NAMES, gain_layout
from nao_cpg_env.naoqi.deploy import (
    CommandStream, DeployConfig, check_controller, command_stream, deploy, sim_first, sim_first_closed_loop,
)
from nao_cpg_env.naoqi.fake import FakeSession, Faults
from nao_cpg_env.naoqi.safety import CommandFilter, joint_limits, velocity_limits
from nao_cpg_env.reference import load_reference
from nao_cpg_env.targets import estimate_phase

ROOT = Path(__file__).resolve().parents[1]
ONE_CYCLE = DeployConfig(n_cycles=1)


def genome(gait: str = "straight") -> np.ndarray:
    return read_genome(ROOT / "assets" / "genomes" / f"{gait}.json", gait)


def saturating_genome() -> np.ndarray:
    """The straight walker shipped first (straight_v1.json): it holds its hip rolls at their torque
    limit for part of every cycle, so a zero saturation bound refuses it."""
    return read_genome(ROOT / "assets" / "genomes" / "straight_v1.json", "straight")


@pytest.fixture(scope="module")
def one_cycle_verdict():
    return sim_first(command_stream(genome(), ONE_CYCLE), ONE_CYCLE)


# ------------------------------------------------------------------ controller seam
@pytest.mark.parametrize("gait", ["straight", "circular"])
def test_online_controller_gives_the_simulators_leg_targets_bit_for_bit(gait):
    ev = GenomeWalkEvaluator(gait, n_cycles=1)
    g = genome(gait)
    outputs = ev.net.simulate(g[None], ev.cpg_duration, ev.cpg_dt)
    sim_targets = ev.rule(outputs, cpg_phase(ev.rule, outputs, ev.cpg_dt))[0]  # what the evaluator converts to ctrl
    ctrl = OpenLoopCPG(g, gait, control_period=0.01)
    n = 350
    online = np.stack([ctrl.step(None)[0] for _ in range(n)])
    first = int(round(ev.cpg_warmup / ev.cpg_dt)) - 1  # sample k (time k dt) is column k - 1
    np.testing.assert_array_equal(online, sim_targets[first:first + n])


def test_online_controller_with_blend_gives_the_rollouts_ctrl():
    """Blend + targets through ``leg_targets_to_ctrl`` = the ctrl MuJoCo gets, at the physics steps on the tick grid."""
    ev = GenomeWalkEvaluator("straight", n_cycles=1)
    g = genome()
    ctrl_seq = ev.control_sequences(g[None])[0]
    blend = StartBlend(OpenLoopCPG(g, "straight"), robot.stand_pose_vector(ev.model), ev.transition_time)
    n = int(round((ev.transition_time + 1.0) / 0.01))
    online = robot.leg_targets_to_ctrl(np.stack([blend.step(None)[0] for _ in range(n)]))
    steps = ev.walk_start_step + 5 * np.arange(n)  # 10 ms ticks on the 2 ms physics grid
    np.testing.assert_allclose(online, ctrl_seq[steps], rtol=0, atol=1e-9)


def test_controller_between_cpg_samples_interpolates_like_the_simulator():
    """V6's 12 ms ticks fall between 10 ms CPG samples: linear interpolation of the two samples' targets."""
    g = genome()
    fine = OpenLoopCPG(g, control_period=0.01)
    ref = np.stack([fine.step(None)[0] for _ in range(130)])  # CPG times 10.00 .. 11.29
    v6 = OpenLoopCPG(g, control_period=0.012)
    got = np.stack([v6.step(None)[0] for _ in range(100)])
    t = 0.012 * np.arange(100)
    expected = np.column_stack([np.interp(t, 0.01 * np.arange(130), ref[:, j]) for j in range(12)])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_controller_is_population_shaped_and_resets():
    g = genome()
    rng = np.random.default_rng(0)
    net = OpenLoopCPG(g).net
    pop = np.clip(g * (1 + 0.02 * rng.standard_normal((3, g.size))), net.lower, net.upper)
    many = OpenLoopCPG(pop, cpg_warmup=0.5)
    a = np.stack([many.step(None) for _ in range(20)], axis=1)
    assert a.shape == (3, 20, 12)
    for p in range(3):
        one = OpenLoopCPG(pop[p], cpg_warmup=0.5)
        np.testing.assert_array_equal(np.stack([one.step(None)[0] for _ in range(20)]), a[p])
    many.reset()
    np.testing.assert_array_equal(many.step(None), a[:, 0])


def test_phase_tracker_is_estimate_phase_online_bit_for_bit():
    rng = np.random.default_rng(3)
    y = load_reference("circular").select(["LHipPitch"])[:900, 0]
    rows = np.stack([y, y + 0.01 * rng.standard_normal(y.size), np.roll(y, 77)])
    tracker = PhaseTracker(3, 0.01, crossing_phase=0.3)
    online = np.stack([tracker.update(rows[:, t]) for t in range(rows.shape[1])], axis=1)
    np.testing.assert_array_equal(online, estimate_phase(rows, 0.01, crossing_phase=0.3))


# ------------------------------------------------------------------------ safety
def test_filter_holds_ranges_with_margin_and_velocity_limits():
    margin, fraction, period = 0.2, 0.05, 0.01
    stream = command_stream(genome(), DeployConfig(n_cycles=1, range_margin=margin, velocity_fraction=fraction))
    lo, hi = joint_limits(margin)
    facts_lo = np.array([joint_fact(j)["lower"] for j in LEG_JOINTS])
    np.testing.assert_allclose(lo, facts_lo + margin)
    assert np.all(stream.commands >= lo - 1e-12) and np.all(stream.commands <= hi + 1e-12)
    steps = np.abs(np.diff(np.vstack([robot.stand_pose_vector(), stream.commands]), axis=0))
    assert np.all(steps <= velocity_limits(fraction) * period + 1e-12)
    assert stream.clipped > 0 and stream.rate_limited > 0


def test_filter_clips_far_targets_and_holds_on_nan():
    f = CommandFilter(0.01)
    stand = robot.stand_pose_vector()
    f.reset(stand)
    far = stand.copy()
    far[LEG_JOINTS.index("LKneePitch")] = 10.0
    out = f(far)
    assert out[LEG_JOINTS.index("LKneePitch")] == pytest.approx(stand[LEG_JOINTS.index("LKneePitch")] + f.max_step[3])
    held = f(np.full(12, np.nan))
    np.testing.assert_array_equal(held, out)


def test_sim_first_accepts_the_shipped_walker_and_refuses_a_fall_and_saturation(one_cycle_verdict):
    assert one_cycle_verdict.accepted and not one_cycle_verdict.fell
    stand = robot.stand_pose_vector()
    throw = np.tile(stand, (300, 1))
    throw[50:, LEG_JOINTS.index("LHipPitch")] = throw[50:, LEG_JOINTS.index("RHipPitch")] = -1.4
    fall = sim_first(CommandStream(0.01 * np.arange(300), throw, throw), ONE_CYCLE)
    assert not fall.accepted and fall.fell and "falls" in fall.reasons[0]
    strict = DeployConfig(n_cycles=1, max_saturated_fraction=0.0)
    sat = sim_first(command_stream(saturating_genome(), strict), strict)
    assert not sat.accepted and not sat.fell and any("saturated" in r for r in sat.reasons)


# ----------------------------------------------------------------- sign conventions
def test_model_axes_are_naoqis():
    """The shipped facts use NAOqi's axes; no inverted roll or right-side pitch axis."""
    for j in LEG_JOINTS:
        np.testing.assert_allclose(joint_fact(j)["axis"], keys.NAOQI_LEG_AXES[j][0], atol=1e-5, err_msg=j)
    for side, outward in (("L", +1), ("R", -1)):  # roll ranges: the larger side is outward (NAOqi's ranges)
        for joint in ("HipRoll", "AnkleRoll"):
            f = joint_fact(side + joint)
            assert np.sign(f["upper"] + f["lower"]) == outward, side + joint


@pytest.mark.parametrize("joint,point,axis,sign", [
    ("LHipRoll", "l_sole", 1, +1), ("RHipRoll", "r_sole", 1, +1),  # positive roll: foot to the robot's left
    ("LHipPitch", "l_sole", 0, -1), ("RHipPitch", "r_sole", 0, -1),  # positive pitch: leg backward
    ("LKneePitch", "l_sole", 0, -1), ("RKneePitch", "r_sole", 0, -1),  # knee bends: foot backward
])
def test_positive_angles_move_the_foot_as_naoqi_says(joint, point, axis, sign):
    model = robot.load_model(fixed_base=True)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    before = data.site(point).xpos.copy()
    data.qpos[model.joint(joint).qposadr[0]] = 0.2
    mujoco.mj_kinematics(model, data)
    assert np.sign(data.site(point).xpos[axis] - before[axis]) == sign


@pytest.mark.parametrize("joint,site,sign", [("LAnklePitch", "l_sole", -1), ("RAnklePitch", "r_sole", -1)])
def test_positive_ankle_pitch_is_toes_down(joint, site, sign):
    model = robot.load_model(fixed_base=True)
    data = mujoco.MjData(model)
    data.qpos[model.joint(joint).qposadr[0]] = 0.2
    mujoco.mj_kinematics(model, data)
    forward = data.site(site).xmat.reshape(3, 3)[:, 0]  # the sole's forward axis in the world
    assert np.sign(forward[2]) == sign


def test_docs_sign_table_is_the_code_table():
    text = (ROOT / "docs" / "deploy.md").read_text()
    for j, (axis, meaning) in keys.NAOQI_LEG_AXES.items():
        row = next((line for line in text.splitlines() if line.startswith(f"| `{j}`")), None)
        assert row is not None, j
        assert meaning in row, j


# --------------------------------------------------------------------- fake NAOqi
def test_fake_run_sends_the_command_stream_and_ends_crouched(tmp_path, one_cycle_verdict):
    fake = FakeSession()
    report = deploy(fake, genome(), ONE_CYCLE, log_path=tmp_path / "log.csv", verdict=one_cycle_verdict)
    assert report.stop_reason == "completed" and report.ticks_sent == ONE_CYCLE.n_ticks
    sent = np.array([c.args[1] for c in fake.calls_to("setAngles")])[1:-1]  # first and last: the holds before and after
    expected = command_stream(genome(), ONE_CYCLE, start_pose=report.start_pose).commands
    np.testing.assert_array_equal(sent, robot.leg_targets_to_ctrl(expected))
    log = load_reference(tmp_path / "log.csv")  # its joint columns are the ALMemory sensor keys
    assert log.angles.shape == (ONE_CYCLE.n_ticks, 12)
    _assert_crouched_and_limp(fake)
    assert not fake.fallen and fake.data.qpos[0] > 0.5 * one_cycle_verdict.forward_distance > 0  # it walked


def _assert_crouched_and_limp(fake: FakeSession) -> None:
    crouch = [c for c in fake.calls if c.method == "goToPosture" and c.args[0] == keys.CROUCH_POSTURE]
    assert crouch, "no Crouch"
    lowered = [c for c in fake.calls if c.method == "stiffnessInterpolation" and c.time >= crouch[-1].time]
    assert lowered and lowered[-1].args[1] == 0.0
    assert np.all(fake.stiffness == 0.0)
    assert not [c for c in fake.calls if c.method == "setAngles" and c.time > crouch[-1].time]


@pytest.mark.parametrize("faults,config,reason", [
    (Faults(push_at=5.5), ONE_CYCLE, "fall"),  # the torso angle beyond the threshold
    (Faults(push_at=5.5), DeployConfig(n_cycles=1, max_torso_angle=3.0), "fall"),  # NAOqi's fall event
    (Faults(drop_at=5.5), ONE_CYCLE, "lost connection"),
    (Faults(late_at=5.5, late_by=0.05), ONE_CYCLE, "missed deadline"),
    (Faults(interrupt_at=5.5), ONE_CYCLE, "interrupted"),
], ids=["imu-angle", "fall-event", "dropped", "late", "ctrl-c"])
def test_every_stop_path_ends_in_crouch_with_stiffness_lowered(faults, config, reason, one_cycle_verdict):
    fake = FakeSession(faults)
    report = deploy(fake, genome(), config, reconnect=fake.reconnect, verdict=one_cycle_verdict)
    assert report.stop_reason == reason, report.detail
    assert 0 < report.ticks_sent < config.n_ticks
    if reason == "fall":
        assert ("robotHasFallen" in report.detail) == (config.max_torso_angle == 3.0)
    if reason == "lost connection":
        assert "reconnected" in report.stop_actions
    _assert_crouched_and_limp(fake)


def test_lost_connection_without_reconnect_reports_what_failed(one_cycle_verdict):
    fake = FakeSession(Faults(drop_at=5.5, reconnectable=False))
    report = deploy(fake, genome(), ONE_CYCLE, reconnect=fake.reconnect, verdict=one_cycle_verdict)
    assert report.stop_reason == "lost connection"
    assert "Crouch" not in report.stop_actions and any(a.startswith("failed") for a in report.stop_actions)


def test_stream_from_the_measured_pose_is_simulated_again_before_it_is_sent(one_cycle_verdict):
    """The first check passed (given); the exact stream from where the fake stands fails a strict bound."""
    fake = FakeSession()
    strict = DeployConfig(n_cycles=1, max_saturated_fraction=0.0)
    report = deploy(fake, saturating_genome(), strict, verdict=one_cycle_verdict)
    assert report.stop_reason == "sim first" and report.ticks_sent == 0
    assert not fake.calls_to("setAngles")
    _assert_crouched_and_limp(fake)


def test_fake_run_is_checked_on_its_own_stream(one_cycle_verdict):
    fake = FakeSession()
    report = deploy(fake, genome(), ONE_CYCLE, verdict=one_cycle_verdict)
    exact = sim_first(command_stream(genome(), ONE_CYCLE, start_pose=report.start_pose), ONE_CYCLE)
    assert report.verdict == exact.as_dict() and report.verdict != one_cycle_verdict.as_dict()


def test_refused_stream_sends_nothing():
    fake = FakeSession()
    strict = DeployConfig(n_cycles=1, max_saturated_fraction=0.0)
    with pytest.raises(ValueError, match="refused"):
        deploy(fake, saturating_genome(), strict)
    assert fake.calls == []


def test_dcm_sender_walks_the_fake_with_timed_commands(one_cycle_verdict):
    fake = FakeSession()
    config = DeployConfig(n_cycles=1, sender="dcm")
    report = deploy(fake, genome(), config, verdict=one_cycle_verdict)
    assert report.stop_reason == "completed"
    timed = fake.calls_to("setAlias")
    assert len(timed) == config.n_ticks + 2 and timed[-1].args[0][1] == "ClearAll"  # + the holds before and after
    assert all(c.args[0][4][0] > round(1000 * c.time) for c in timed[:-1])  # scheduled ahead of the DCM clock
    assert not fake.fallen


def test_record_writes_a_reference_the_loader_accepts_with_the_fakes_trajectory(tmp_path):
    from nao_cpg_env.naoqi.record import record

    fake = FakeSession()
    rec = record(fake, 7.0, tmp_path / "walk.csv", "straight")
    ref = load_reference(tmp_path / "walk.csv")  # the period comes from walk_params.json
    assert ref.joint_names == LEG_JOINTS and rec.samples == 700
    assert ref.period == pytest.approx(3.0, rel=0.05)
    played = load_reference("straight")
    for j in ("LHipPitch", "LKneePitch", "RHipRoll"):
        rec_j, ref_j = ref.select([j])[:, 0], played.resample(0.01).select([j])[:, 0]
        best = max(np.corrcoef(rec_j[:600], ref_j[s:s + 600])[0, 1] for s in range(0, 300, 2))
        assert best > 0.9, j
    assert fake.calls_to("moveToward")[0].args[3][0] == ["MaxStepX", 0.04]
    assert fake.calls_to("stopMove")


def test_naoqi_modules_do_not_need_qi():
    import nao_cpg_env.naoqi.deploy  # noqa: F401
    import nao_cpg_env.naoqi.record  # noqa: F401

    assert "qi" not in sys.modules


def test_cli_dry_run_prints_the_verdict_and_writes_the_stream(tmp_path, capsys):
    from optimizers.commands import main

    rc = main(["deploy", "--dry-run", "--genome", str(ROOT / "assets/genomes/straight.json"), "--cycles", "1",
               "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and re.search(r"sim first: ACCEPTED", out)
    stream = load_reference(tmp_path / "straight_commands.csv")
    assert stream.angles.shape == (ONE_CYCLE.n_ticks, 12)
    assert (tmp_path / "straight_sim_first.json").is_file()


def test_cli_bad_input_is_one_line(tmp_path, capsys):
    from optimizers.commands import main

    g = str(ROOT / "assets/genomes/straight.json")
    assert main(["deploy", "--genome", g, "--out", str(tmp_path)]) == 2
    assert "--ip" in capsys.readouterr().err
    assert main(["deploy", "--dry-run", "--controller", str(ROOT / "assets/genomes/straight_steer.json"),
                 "--gait", "circular"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "straight_steer.json is a 'straight' controller" in err[0]
    assert main(["deploy", "--dry-run", "--genome", str(tmp_path / "none.json")]) == 2


def test_deploy_over_a_real_qi_connection_to_the_served_fake(one_cycle_verdict):
    """LibQi's transport end to end (marshalling, the fall-event signal, futures); skipped without ``qi``."""
    pytest.importorskip("qi")
    from nao_cpg_env.naoqi.serve import serve
    from nao_cpg_env.naoqi.session import connect

    server, fake, url = serve()
    try:
        host, port = url[len("tcp://"):].rsplit(":", 1)
        session = connect(host, int(port))
        config = DeployConfig(n_cycles=1, max_late_periods=1e9)  # real time on a shared machine: no deadline stop
        report = deploy(session, genome(), config, verdict=one_cycle_verdict)
        assert report.stop_reason == "completed" and report.ticks_sent == config.n_ticks
        _assert_crouched_and_limp(fake)
    finally:
        fake.stop()
        server.close()


def test_record_without_a_walk_starts_nothing_and_still_writes_a_reference(tmp_path):
    from nao_cpg_env.naoqi.record import record

    fake = FakeSession()
    record(fake, 1.0, tmp_path / "still.csv", "none")
    assert not fake.calls_to("moveToward") and not fake.calls_to("stopMove")
    ref = load_reference(tmp_path / "still.csv", period=3.0)
    np.testing.assert_allclose(ref.angles[0], robot.stand_pose_vector(), atol=0.05)  # it stood still
    with pytest.raises(ValueError, match="csv"):
        record(fake, 1.0, tmp_path / "x.txt", "none")


def test_the_deployed_controller_is_warmed_up_before_the_first_control_cycle(monkeypatch):
    blend = ONE_CYCLE.controller(genome(), robot.stand_pose_vector())
    assert blend.controller.warmed_up
    net_type = type(blend.controller.net)

    def no_integration(*args, **kwargs):
        raise AssertionError("the first control cycle integrated the CPG's warm-up")

    # the first tick reads the warm-up's last sample: nothing left to integrate
    monkeypatch.setattr(net_type, "steps", no_integration)
    blend.step(None)
    cold = OpenLoopCPG(genome())
    assert not cold.warmed_up
    with pytest.raises(AssertionError, match="warm-up"):
        cold.step(None)


# --------------------------------------------------------------- feedback controllers
def _feedback_config(spec_file: str, **kw) -> tuple[np.ndarray, DeployConfig]:
    spec = read_controller(ROOT / "assets" / "genomes" / spec_file)
    return spec.genome, DeployConfig(gait=spec.gait, feedback_kinds=spec.kinds, feedback_gains=tuple(spec.gains), **kw)


def test_a_zero_gain_feedback_controller_checked_closed_loop_sends_the_open_loop_commands():
    names, _ = gain_layout(FEEDBACK_KIND_NAMES)
    zero = DeployConfig(n_cycles=1, feedback_kinds=FEEDBACK_KIND_NAMES, feedback_gains=(0.0,) * len(names))
    stream, verdict = sim_first_closed_loop(genome(), zero)
    # every detector ran on the model's sensors and did nothing: the open loop's stream, bit for bit
    np.testing.assert_array_equal(stream.commands, command_stream(genome(), ONE_CYCLE).commands)
    assert verdict.accepted and not verdict.fell
    with pytest.raises(ValueError, match="depend on the robot's sensors"):
        command_stream(genome(), zero)


def test_the_closed_loop_check_answers_the_sensors_and_refuses_a_walk_that_falls():
    g, steer = _feedback_config("straight_steer.json", n_cycles=1)
    stream, verdict = check_controller(g, steer)
    assert verdict.accepted and stream.commands.shape == (steer.n_ticks, 12)
    hyp = LEG_JOINTS.index("LHipYawPitch")
    open_loop = command_stream(g, ONE_CYCLE).commands
    assert np.abs(stream.commands[:, hyp] - open_loop[:, hyp]).max() > 1e-3  # the heading hold turned the stance hip
    # the same controller with its heading hold reversed turns the robot over (docs/feedback.md)
    gains = dict(zip(gain_layout(steer.feedback_kinds)[0], steer.feedback_gains), k_heading=1.0, k_heading_rate=0.2)
    wrong = DeployConfig(n_cycles=3, feedback_kinds=steer.feedback_kinds, feedback_gains=tuple(gains.values()))
    _, refused = check_controller(g, wrong)
    assert not refused.accepted and refused.fell and "falls" in refused.reasons[0]


def test_a_feedback_controller_walks_the_fake_robot_on_its_sensors(tmp_path):
    g, steer = _feedback_config("straight_steer.json", n_cycles=1)
    fake = FakeSession()
    report = deploy(fake, g, steer, log_path=tmp_path / "log.csv")
    assert report.stop_reason == "completed" and report.ticks_sent == steer.n_ticks
    assert report.verdict["accepted"]  # checked again from the measured pose, closed loop
    sent = np.array([c.args[1] for c in fake.calls_to("setAngles")])[1:-1]
    open_loop = robot.leg_targets_to_ctrl(command_stream(g, ONE_CYCLE, start_pose=report.start_pose).commands)
    assert sent.shape == open_loop.shape and not np.allclose(sent, open_loop)  # it answered the fake's sensors
    _assert_crouched_and_limp(fake)
    assert not fake.fallen and fake.data.qpos[0] > 0.01


def test_bad_feedback_settings_in_a_deploy_config_are_named():
    with pytest.raises(ValueError, match="unknown feedback kind 'tilt'"):
        DeployConfig(feedback_kinds=("tilt",), feedback_gains=(0.1,))
    with pytest.raises(ValueError, match="k_lift"):
        DeployConfig(feedback_kinds=("lift",), feedback_gains=(0.1,))  # three gains expected
    with pytest.raises(ValueError, match="lateral_trim"):
        DeployConfig(feedback_kinds=("steer",), feedback_gains=(0.0, 0.0, 0.5, 0.0))  # out of bounds


def test_cli_dry_run_of_a_controller_file_checks_it_closed_loop(tmp_path, capsys):
    from optimizers.commands import main

    rc = main(["deploy", "--dry-run", "--controller", str(ROOT / "assets/genomes/straight_steer.json"), "--cycles", "1",
               "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "sim first: ACCEPTED" in out and "closed loop on the model's sensors (balance, lift, steer)" in out
    assert load_reference(tmp_path / "straight_steer_commands.csv").angles.shape == (ONE_CYCLE.n_ticks, 12)
