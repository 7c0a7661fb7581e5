"""Phase resetting at heel strike, load feedback and their composition with the attitude feedback
(nao_cpg_env.controllers.FeedbackCPG): against the open loop, an independently integrated CPG, analytic
input terms and the network's one-way hip-pitch coupling."""

from __future__ import annotations

import numpy as np
import pytest

from nao_cpg_env.controllers import (
    BALANCE_MEAN_PERIODS, FEEDBACK_KIND_NAMES, HEEL_STRIKE_FORCE, LIFT_GAIN_NAMES, STEER_GAIN_NAMES, STEP_GAIN_NAMES,
    AttitudeFeedbackCPG,
    BalanceReflexCPG,
    FeedbackCPG, LoadFeedbackCPG, OpenLoopCPG, PhaseResetCPG, Sensors, gain_layout,
)
from nao_cpg_env.envs.closed_loop import SensorModel, evaluate_controllers
from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
from nao_cpg_env.envs.gaits import gait_spec
from nao_cpg_env.genomes import default_genome
from nao_cpg_env.joints import CPG_JOINTS, LEG_JOINTS

HIP_PITCH = [LEG_JOINTS.index(j) for j in ("LHipPitch", "RHipPitch")]
OTHERS = [i for i, j in enumerate(LEG_JOINTS) if "HipPitch" not in j and "HipYawPitch" not in j]


def _sensors(n, fsr=None, angles=None, gyro=None):
    z = lambda w: np.zeros((n, w))
    return Sensors(z(12), z(8) if fsr is None else np.asarray(fsr, float), z(3) if gyro is None else np.asarray(gyro, float),
                   z(2) if angles is None else np.asarray(angles, float))


def _feet(left, right):
    """FSR readings with ``left`` / ``right`` N on each foot, spread over its four sensors."""
    return np.concatenate([np.full(4, left / 4), np.full(4, right / 4)])[None]


def test_all_feedback_with_zero_gains_is_the_open_loop_walk_bit_for_bit():
    ev = GenomeWalkEvaluator("straight", n_cycles=1)
    g = default_genome("straight")[None]
    kw = dict(control_period=ev.cpg_dt, cpg_dt=ev.cpg_dt, cpg_warmup=ev.cpg_warmup)
    names, _ = gain_layout(FEEDBACK_KIND_NAMES)
    ref, ref_states = ev.evaluate_with_states(g)
    made = []

    def zero(rows):
        made.append(FeedbackCPG(rows, np.zeros(len(names)), **kw))
        return made[-1]

    got, states = evaluate_controllers(ev, g, zero, sensors=SensorModel(fsr_noise=0.5, angle_noise=0.01))
    assert got == ref and np.array_equal(ref_states, states)
    assert made[0].heel_strikes.sum() > 0  # the detector ran (and found the steps) but did nothing


def _open_loop_hip_states(net, genome, n_steps, dt):
    """Hip-pitch neuron states (x then v) and outputs of the open-loop CPG, integrated here step by step."""
    params, state = net.decode(genome), net.initial_state(1)
    hip = [net.neuron_names.index(f"{o}_{t}") for o in ("lhp", "rhp") for t in "ef"]
    xs, ys = [], []
    for _ in range(n_steps):
        state, y = net.step(state, params, dt)
        xs.append(np.concatenate([state.x[0, hip], state.v[0, hip]]))
        ys.append(y[0])
    return np.array(xs), np.array(ys)


@pytest.mark.parametrize("strength", [1.0, 0.4])
def test_a_heel_strike_moves_the_hip_state_onto_the_nominal_cycle_state_of_the_target_phase(strength):
    g = default_genome("straight")
    c = PhaseResetCPG(g, [strength, 0.0, 0.5])
    cycle = c.nominal
    j = 57  # a sample of the recorded cycle: its phase is the target
    phase = float(cycle.phases[0, j])
    c = PhaseResetCPG(g, [strength, phase, 0.5])
    # the target is a state the open-loop CPG passes through (integrated independently from its start)
    n = c.warmup_steps + int(round(3 * 3.0 / c.cpg_dt))
    open_states, open_y = _open_loop_hip_states(c.net, g, n, c.cpg_dt)
    k_star = int(np.argmin(np.abs(open_states - cycle.states[0, j]).sum(axis=1)))
    assert np.array_equal(open_states[k_star], cycle.states[0, j])
    for _ in range(3):
        c.step(_sensors(1, _feet(0.0, 0.0)))  # feet unloaded: the detector arms
    before = np.concatenate([c._state.x[0, c.hip_neurons], c._state.v[0, c.hip_neurons]])
    c.feedback_reset(_sensors(1, _feet(2 * HEEL_STRIKE_FORCE, 0.0)))  # the left heel strikes
    after = np.concatenate([c._state.x[0, c.hip_neurons], c._state.v[0, c.hip_neurons]])
    assert c.heel_strikes[0].tolist() == [1, 0] and c.resets[0] == 1
    np.testing.assert_allclose(after, before + strength * (open_states[k_star] - before), rtol=0, atol=1e-14)
    if strength == 1.0:
        # onto the orbit: the hip-pitch oscillators (driven by nothing else) go on as the open loop did from there
        hip_osc = [CPG_JOINTS.index("LHipPitch"), CPG_JOINTS.index("RHipPitch")]
        for i in range(1, 40):
            state, y = c.net.step(c._state, c.params, c.cpg_dt)
            c._state = state
            np.testing.assert_allclose(y[0, hip_osc], open_y[k_star + i, hip_osc], rtol=0, atol=1e-12)


def test_heel_strikes_are_rising_edges_with_hysteresis_and_the_window_gates_the_reset():
    g = np.tile(default_genome("straight"), (2, 1))
    c = PhaseResetCPG(g, [[1.0, 0.3, 0.5], [1.0, 0.3, 0.0]])  # row 1: a zero window, never resets
    F = HEEL_STRIKE_FORCE
    for left in (0.0, 1.2 * F, 2 * F, 0.8 * F, 1.5 * F, 0.2 * F, 1.1 * F):  # strikes at 1.2 F and 1.1 F only
        c.step(_sensors(2, np.repeat(_feet(left, 0.0), 2, axis=0)))
    assert c.heel_strikes[:, 0].tolist() == [2, 2] and c.heel_strikes[:, 1].tolist() == [0, 0]
    assert c.resets.tolist() == [2, 0]


def test_a_constant_load_gives_the_analytic_input_on_the_hip_pitch_extensors():
    g = default_genome("straight")
    k = 0.13
    c = LoadFeedbackCPG(np.tile(g, (2, 1)), [k])
    fsr = np.vstack([_feet(40.0, 20.0), _feet(3.0, 4.0)])  # row 1: under the loaded-foot force, no term
    extra = c.feedback_input(_sensors(2, fsr))
    names = c.net.neuron_names
    expect = np.zeros((2, len(names)))
    expect[0, names.index("lhp_e")], expect[0, names.index("rhp_e")] = k * 40 / 60, k * 20 / 60
    np.testing.assert_allclose(extra, expect, rtol=1e-15, atol=0)


def test_combined_feedback_is_the_sum_of_its_kinds_and_gains_are_laid_out_by_kind():
    g = default_genome("straight")
    names, bounds = gain_layout(FEEDBACK_KIND_NAMES)
    assert names == ("k_roll", "k_roll_rate", "k_pitch", "k_pitch_rate", "reset_strength", "reset_phase",
                     "reset_window", "k_load", "k_hip_roll", "k_hip_roll_rate", "k_ankle_roll",
                     "k_ankle_roll_rate", "k_ankle_pitch", "k_ankle_pitch_rate", "k_step_roll", "k_step_roll_rate",
                     "k_step_pitch", "k_step_pitch_rate", "k_lift", "lift_time", "lift_gate", "k_heading",
                     "k_heading_rate", "lateral_trim", "step_width")
    att, load = [1.0, 0.2, -0.9, 0.15], [0.07]
    both = FeedbackCPG(g, att + load, kinds=("load", "attitude"))  # any order given: canonical layout
    s = _sensors(1, _feet(30.0, 10.0), angles=[[0.05, -0.1]], gyro=[[0.3, -0.2, 1.0]])
    total = both.feedback_input(s)
    parts = AttitudeFeedbackCPG(g, att).feedback_input(s) + LoadFeedbackCPG(g, load).feedback_input(s)
    np.testing.assert_allclose(total, parts, rtol=1e-15, atol=0)


def test_attitude_feedback_leaves_the_hip_pitch_oscillators_alone_load_feedback_moves_them():
    # one-way coupling: the hip pitches listen to no other oscillator, so a term on the others cannot reach them
    g = default_genome("straight")
    ol = OpenLoopCPG(g)
    att = AttitudeFeedbackCPG(g, [1.0, 0.2, 1.0, 0.2])
    load = LoadFeedbackCPG(g, [0.2])
    s = _sensors(1, _feet(30.0, 15.0), angles=[[0.1, 0.1]], gyro=[[0.5, 0.5, 0.0]])
    a, b, c = (np.array([x.step(s) for _ in range(150)]) for x in (ol, att, load))
    assert np.array_equal(a[:, 0, HIP_PITCH], b[:, 0, HIP_PITCH])
    assert not np.allclose(a[:, 0, OTHERS], b[:, 0, OTHERS])
    assert not np.allclose(a[:, 0, HIP_PITCH], c[:, 0, HIP_PITCH])


def test_fsr_dropout_runs_the_contact_feedback_open_loop_until_the_sensor_returns():
    g = np.tile(default_genome("straight"), (2, 1))
    gains = [0.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0.5, 0.2] + [0.0] * 10 + [0.2, 0.5, 0.0] + [0.3, 0.0, 0.01, 0.02]  # lift, steer
    fb, ol = FeedbackCPG(g, gains), OpenLoopCPG(g)
    F = HEEL_STRIKE_FORCE
    seq = [(0.0, 0.0), (2 * F, F)] * 20
    for left, right in seq:
        fsr = np.vstack([np.full((1, 8), np.nan), _feet(left, right)])  # row 0: no FSR frames
        a, b = fb.step(_sensors(2, fsr)), ol.step(None)
    assert np.array_equal(a[0], b[0]) and not np.array_equal(a[1], b[1])
    assert fb.heel_strikes[0].sum() == 0 and fb.dropouts["load"] == fb.dropouts["phase_reset"] == fb.dropouts["lift"] == fb.dropouts["steer"] == 40
    # the sensor returns loaded: no strike until the foot has been seen unloaded
    fb.step(_sensors(2, np.repeat(_feet(2 * F, 0.0), 2, axis=0)))
    assert fb.heel_strikes[0, 0] == 0
    fb.step(_sensors(2, np.repeat(_feet(0.0, 0.0), 2, axis=0)))
    fb.step(_sensors(2, np.repeat(_feet(2 * F, 0.0), 2, axis=0)))
    assert fb.heel_strikes[0, 0] == 1


def test_bad_feedback_gains_and_kinds_are_named():
    g = default_genome("straight")
    with pytest.raises(ValueError, match="3 entries.*reset_strength, reset_phase, reset_window"):
        PhaseResetCPG(g, [1.0, 0.5])
    with pytest.raises(ValueError, match="reset_strength"):
        PhaseResetCPG(g, [1.5, 0.5, 0.1])
    with pytest.raises(ValueError, match="k_load"):
        LoadFeedbackCPG(g, [np.nan])
    with pytest.raises(ValueError, match=f"{len(gain_layout(FEEDBACK_KIND_NAMES)[0])} entries"):
        FeedbackCPG(g, np.zeros(8))
    with pytest.raises(ValueError, match=r"lift_time = 2\.0 .*not in \[0\.0, 1\.5\]"):
        FeedbackCPG(g, [0.2, 2.0, 0.0], kinds=("lift",))
    with pytest.raises(ValueError, match="6 entries.*k_hip_roll, k_hip_roll_rate"):
        BalanceReflexCPG(g, np.zeros(5))
    with pytest.raises(ValueError, match="k_ankle_roll_rate"):
        BalanceReflexCPG(g, [0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    with pytest.raises(ValueError, match="unknown feedback kind 'reflex'"):
        FeedbackCPG(g, [0.0], kinds=("reflex",))
    with pytest.raises(ValueError, match="twice"):
        FeedbackCPG(g, [0.0, 0.0], kinds=("load", "load"))


ROLLS = {side: [LEG_JOINTS.index(side + j) for j in ("HipRoll", "AnkleRoll")] for side in "LR"}
ANKLE_PITCHES = [LEG_JOINTS.index(j) for j in ("LAnklePitch", "RAnklePitch")]


def test_the_balance_reflex_adds_the_analytic_offsets_to_the_roll_and_ankle_targets_only():
    g = np.tile(default_genome("straight"), (2, 1))
    gains = np.array([0.3, 0.05, -0.4, 0.12, 0.2, -0.07])
    ol, fb = OpenLoopCPG(g), BalanceReflexCPG(g, gains)
    angles = np.array([[0.02, -0.03], [0.0, 0.0]])  # constant: no deviation from the running mean
    gyro = np.array([[0.8, -0.5, 2.0], [-0.3, 0.1, 0.0]])
    for _ in range(40):
        a, b = ol.step(None), fb.step(_sensors(2, angles=angles, gyro=gyro))
    d = b - a
    expect = np.zeros_like(d)
    wx, wy = gyro[:, 0], gyro[:, 1]
    for side in "LR":
        hip, ankle = ROLLS[side]
        expect[:, hip], expect[:, ankle] = gains[1] * wx, gains[3] * wx
    expect[:, ANKLE_PITCHES] = (gains[5] * wy)[:, None]
    np.testing.assert_allclose(d, expect, rtol=0, atol=1e-15)


def test_the_balance_reflex_sees_an_attitude_step_decay_as_its_running_mean_catches_up():
    g = default_genome("straight")
    k = 0.5
    ol, fb = OpenLoopCPG(g), BalanceReflexCPG(g, [0.0, 0.0, k, 0.0, 0.0, 0.0])
    alpha = fb.control_period / (BALANCE_MEAN_PERIODS * 3.0)
    step = 0.04
    for _ in range(5):
        ol.step(None), fb.step(_sensors(1, angles=[[0.0, 0.0]]))
    ankle = ROLLS["L"][1]
    for m in range(1, 60):  # the torso rolls by `step` and stays there: the deviation is step * (1 - alpha)^m
        d = fb.step(_sensors(1, angles=[[step, 0.0]])) - ol.step(None)
        assert d[0, ankle] == pytest.approx(k * step * (1 - alpha) ** m, rel=1e-12, abs=0)


def test_balance_reflex_dropout_leaves_that_row_open_loop_for_the_tick():
    g = np.tile(default_genome("straight"), (2, 1))
    ol, fb = OpenLoopCPG(g), BalanceReflexCPG(g, [0.2, 0.1, 0.2, 0.1, 0.2, 0.1])
    gyro = np.array([[np.nan, np.nan, np.nan], [0.5, 0.5, 0.0]])  # row 0: a dropped IMU frame
    a, b = ol.step(None), fb.step(_sensors(2, angles=[[0.01, 0.01], [0.01, 0.01]], gyro=gyro))
    assert np.array_equal(a[0], b[0]) and not np.array_equal(a[1], b[1])
    assert fb.dropouts["balance"] == 1
    assert np.array_equal(fb.step(None), ol.step(None)) and fb.dropouts["balance"] == 3


def test_foot_placement_moves_only_the_swing_hip_and_keeps_that_sole_parallel():
    # row 0: left foot in the air, right loaded; row 1: both loaded (double support: no step term)
    g = np.tile(default_genome("straight"), (2, 1))
    k = dict(zip(STEP_GAIN_NAMES, [0.0, 0.1, 0.0, -0.05]))
    ol, fb = OpenLoopCPG(g), FeedbackCPG(g, list(k.values()), kinds=("step",))
    fsr = np.vstack([_feet(0.0, 40.0), _feet(20.0, 20.0)])
    gyro = np.array([[0.6, 0.4, 0.0], [0.6, 0.4, 0.0]])
    a, b = ol.step(None), fb.step(_sensors(2, fsr, angles=np.zeros((2, 2)), gyro=gyro))
    d = b - a
    col = {j: LEG_JOINTS.index(j) for j in LEG_JOINTS}
    roll, pitch = k["k_step_roll_rate"] * 0.6, k["k_step_pitch_rate"] * 0.4
    expect = np.zeros_like(d)
    expect[0, col["LHipRoll"]], expect[0, col["LAnkleRoll"]] = roll, -roll
    expect[0, col["LHipPitch"]], expect[0, col["LAnklePitch"]] = pitch, -pitch
    np.testing.assert_allclose(d, expect, rtol=0, atol=1e-15)
    # the swing sole's roll and pitch (hip + ankle, the knee untouched) are the open loop's
    for j in ("Roll", "Pitch"):
        assert (b[0, col[f"LHip{j}"]] + b[0, col[f"LAnkle{j}"]]) == pytest.approx(a[0, col[f"LHip{j}"]] + a[0, col[f"LAnkle{j}"]], abs=1e-15)
    fsr[0] = np.nan  # an FSR dropout: no swing leg is known, no term, counted
    a, b = ol.step(None), fb.step(_sensors(2, fsr, angles=np.zeros((2, 2)), gyro=gyro))
    assert np.array_equal(a, b) and fb.dropouts["step"] == 1


def test_swing_lift_is_a_half_sine_from_lift_off_on_the_swing_leg_only_with_the_sole_parallel():
    # row 0: left foot in the air, right loaded, for 40 ticks; row 1: both loaded (no swing leg, no lift)
    g = np.tile(default_genome("straight"), (2, 1))
    k_lift, lift_time = 0.3, 0.25
    ol, fb = OpenLoopCPG(g), FeedbackCPG(g, [k_lift, lift_time, 0.0], kinds=("lift",))
    assert LIFT_GAIN_NAMES == ("k_lift", "lift_time", "lift_gate")
    fsr = np.vstack([_feet(0.0, 40.0), _feet(20.0, 20.0)])
    col = {j: LEG_JOINTS.index(j) for j in LEG_JOINTS}
    knee = []
    for tick in range(40):
        a, b = ol.step(None), fb.step(_sensors(2, fsr))
        d = b - a
        knee.append(d[0, col["LKneePitch"]])
        assert np.array_equal(a[1], b[1])  # double support: nothing
        moved = {col["LKneePitch"], col["LHipPitch"], col["LAnklePitch"]}
        assert np.all(d[0, [i for i in range(len(LEG_JOINTS)) if i not in moved]] == 0.0)
        for j in ("LHipPitch", "LAnklePitch"):
            assert d[0, col[j]] == pytest.approx(-0.5 * knee[-1], abs=1e-14)
        # the sole's pitch against the torso (hip + knee + ankle) is the open loop's
        pitch = lambda t: t[0, col["LHipPitch"]] + t[0, col["LKneePitch"]] + t[0, col["LAnklePitch"]]
        assert pitch(b) == pytest.approx(pitch(a), abs=1e-14)
    t = fb.control_period * np.arange(40)  # lift-off at the first tick
    expect = np.where(t < lift_time, k_lift * np.sin(np.pi * np.clip(t / lift_time, 0, 1)), 0.0)
    np.testing.assert_allclose(knee, expect, rtol=0, atol=1e-14)
    # the foot touches down and lifts again: the half sine starts over; an FSR dropout stops it, counted
    fb.step(_sensors(2, np.vstack([_feet(20.0, 20.0), _feet(20.0, 20.0)])))
    ol.step(None)
    a, b = ol.step(None), fb.step(_sensors(2, fsr))
    assert b[0, col["LKneePitch"]] == a[0, col["LKneePitch"]]  # t = 0 again: sin(0)
    a, b = ol.step(None), fb.step(_sensors(2, fsr))
    assert b[0, col["LKneePitch"]] - a[0, col["LKneePitch"]] == pytest.approx(k_lift * np.sin(np.pi * fb.control_period / lift_time))
    dropped = fsr.copy()
    dropped[0, 2] = np.nan
    a, b = ol.step(None), fb.step(_sensors(2, dropped))
    assert np.array_equal(a, b) and fb.dropouts["lift"] == 1


def test_the_lift_gate_scales_the_lift_down_linearly_with_the_torso_roll_rate():
    g = default_genome("straight")[None]
    k_lift, lift_time, gate = 0.3, 0.25, 0.8
    fsr = _feet(0.0, 40.0)
    knee = LEG_JOINTS.index("LKneePitch")
    lifts = {}
    for w in (0.0, 0.2, 0.8, -1.5):
        ol, fb = OpenLoopCPG(g), FeedbackCPG(g, [k_lift, lift_time, gate], kinds=("lift",))
        for _ in range(6):
            a, b = ol.step(None), fb.step(_sensors(1, fsr, gyro=[[w, 0.0, 0.0]]))
        lifts[w] = b[0, knee] - a[0, knee]
    full = k_lift * np.sin(np.pi * 5 * 0.01 / lift_time)  # tick 5 after lift-off
    assert lifts[0.0] == pytest.approx(full, abs=1e-14)
    assert lifts[0.2] == pytest.approx(full * (1 - 0.2 / gate), abs=1e-14)
    assert lifts[0.8] == 0.0 and lifts[-1.5] == 0.0  # at and past the gate, either way: no lift


def test_steering_turns_the_stance_hip_by_the_integrated_heading_error_and_places_the_swing_foot():
    # row 0: only the right foot loaded (left swing), row 1: only the left loaded, row 2: double support
    g = np.tile(default_genome("straight"), (3, 1))
    assert STEER_GAIN_NAMES == ("k_heading", "k_heading_rate", "lateral_trim", "step_width")
    k_h, k_r, trim, width = -0.5, 0.1, 0.02, 0.03
    ol, fb = OpenLoopCPG(g), FeedbackCPG(g, [k_h, k_r, trim, width], kinds=("steer",))
    assert fb.target_yaw_rate == 0.0  # straight walking holds its heading
    fsr = np.vstack([_feet(0.0, 40.0), _feet(40.0, 0.0), _feet(20.0, 20.0)])
    col = {j: LEG_JOINTS.index(j) for j in LEG_JOINTS}
    hyp = [col["LHipYawPitch"], col["RHipYawPitch"]]
    wz = np.array([0.3, -0.2, 0.5])  # rad/s, constant
    for tick in range(1, 26):
        a, b = ol.step(None), fb.step(_sensors(3, fsr, gyro=np.c_[np.zeros(3), np.zeros(3), wz]))
        d = b - a
        e = wz * tick * fb.control_period  # the heading error, integrated analytically
        np.testing.assert_allclose(fb.heading_error, e, rtol=1e-12)
        sigma = np.array([-1.0, 1.0, 0.0])  # right stance, left stance, neither alone
        turn = sigma * (k_h * e + k_r * wz)
        np.testing.assert_allclose(d[:, hyp], np.c_[turn, turn], rtol=1e-12, atol=1e-15)  # one motor: both the same
        expect = np.zeros_like(d)
        expect[:, hyp] = d[:, hyp]
        # the swing foot lands trim to the left and width outward; its sole stays level
        expect[0, col["LHipRoll"]], expect[0, col["LAnkleRoll"]] = trim + width, -(trim + width)
        expect[1, col["RHipRoll"]], expect[1, col["RAnkleRoll"]] = trim - width, -(trim - width)
        np.testing.assert_allclose(d, expect, rtol=0, atol=1e-15)
    # a gyro or FSR dropout: no term and no integration that tick, counted
    gyro = np.c_[np.zeros(3), np.zeros(3), wz]
    gyro[0, 2] = np.nan
    dropped = fsr.copy()
    dropped[1, 0] = np.nan
    before = fb.heading_error.copy()
    a, b = ol.step(None), fb.step(_sensors(3, dropped, gyro=gyro))
    assert np.array_equal(a[:2], b[:2]) and fb.dropouts["steer"] == 2
    assert np.array_equal(fb.heading_error[:2], before[:2]) and fb.heading_error[2] > before[2]
    fb.reset()
    assert np.all(fb.heading_error == 0.0)


def test_steering_on_the_circular_gait_holds_the_gaits_own_turn_rate():
    spec = gait_spec("circular")
    g = default_genome("circular")[None]
    fb = FeedbackCPG(g, [1.0, 0.0, 0.0, 0.0], gait="circular", kinds=("steer",))
    assert fb.target_yaw_rate == pytest.approx(2.0 * spec.yaw_per_step / spec.period) and fb.target_yaw_rate < 0
    ol = OpenLoopCPG(g, gait="circular")
    for _ in range(10):  # turning exactly at the gait's rate: no heading error, no term
        a, b = ol.step(None), fb.step(_sensors(1, _feet(40.0, 0.0), gyro=[[0.0, 0.0, fb.target_yaw_rate]]))
    assert fb.heading_error[0] == pytest.approx(0.0, abs=1e-15) and np.allclose(a, b, rtol=0, atol=1e-15)
