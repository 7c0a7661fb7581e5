"""The controller seam stepped inside the batched physics (nao_cpg_env.envs.closed_loop) and the
attitude-feedback controller: against the open-loop evaluator, the sensors' definitions and analytic terms."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from nao_cpg_env import robot
from nao_cpg_env.cpg.network import OnlineStep
from nao_cpg_env.controllers import (
    ATTITUDE_GAIN_BOUNDS, ATTITUDE_GAIN_NAMES, AttitudeFeedbackCPG, OpenLoopCPG, Sensors,
)
from nao_cpg_env.envs import closed_loop, rollout
from nao_cpg_env.envs.closed_loop import NAO_LIKE_SENSORS, SensorModel, evaluate_controllers, evaluator_stepper, read_sensors, torso_angles
from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
from nao_cpg_env.genomes import default_genome
from nao_cpg_env.joints import LEG_JOINTS


@pytest.fixture(scope="module")
def evaluator():
    return GenomeWalkEvaluator("straight", n_cycles=1)


@pytest.fixture(scope="module")
def population(evaluator):
    net = evaluator.net
    g = default_genome("straight")
    rng = np.random.default_rng(3)
    noise = 0.02 * (net.upper - net.lower) * rng.standard_normal((2, g.size))
    return np.vstack([g, np.clip(g + noise, net.lower, net.upper)])


def _kw(ev):
    return dict(control_period=ev.cpg_dt, cpg_dt=ev.cpg_dt, cpg_warmup=ev.cpg_warmup)


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for k in x:
            assert x[k] == y[k] or (isinstance(x[k], float) and np.isnan(x[k]) and np.isnan(y[k])), k


@pytest.mark.parametrize("share", [False, True])
def test_open_loop_cpg_through_the_seam_is_the_evaluator_bit_for_bit(evaluator, population, share):
    # share=False: the controller integrates its CPG online; True: it reads the evaluator's fit outputs
    ref, ref_states = evaluator.evaluate_with_states(population, workers=2)
    got, states = evaluate_controllers(evaluator, population, lambda g: OpenLoopCPG(g, **_kw(evaluator)), workers=2,
                                       share_open_loop=share)
    _same(ref, got)
    assert np.array_equal(ref_states, states)


@pytest.mark.parametrize("lookahead", [1, 73, 1000])
@pytest.mark.parametrize("share", [False, True])
def test_open_loop_stepped_ahead_in_blocks_is_the_same_walk(evaluator, population, monkeypatch, lookahead, share):
    # one chunk at a time; 73 ticks (a chunk is 50): blocks that end inside chunks; the whole run at once
    monkeypatch.setattr(closed_loop, "OPEN_LOOP_LOOKAHEAD_TICKS", lookahead)
    ref, ref_states = evaluator.evaluate_with_states(population, workers=1)
    got, states = evaluate_controllers(evaluator, population, lambda g: OpenLoopCPG(g, **_kw(evaluator)), workers=1,
                                       share_open_loop=share)
    _same(ref, got)
    assert np.array_equal(ref_states, states)


def test_adopted_outputs_are_read_not_integrated_and_bad_ones_are_named(evaluator, population, monkeypatch):
    kw = _kw(evaluator)
    n = OpenLoopCPG(population, **kw).warmup_steps + 40
    outputs = evaluator.net.simulate(population, duration=n * evaluator.cpg_dt, dt=evaluator.cpg_dt)
    expected = OpenLoopCPG(population, **kw).steps_ahead(40)
    adopted = OpenLoopCPG(population, **kw)
    adopted.adopt_outputs(outputs)

    def no_integration(*args, **kwargs):
        raise AssertionError("an adopting controller integrated its CPG")

    with monkeypatch.context() as m:
        m.setattr(type(adopted.net), "steps", no_integration)
        assert np.array_equal(adopted.steps_ahead(40), expected)
    moved = OpenLoopCPG(population, **kw)
    moved.adopt_outputs(outputs + 0.1)  # read, not integrated: other outputs give other targets
    assert not np.array_equal(moved.steps_ahead(40), OpenLoopCPG(population, **kw).steps_ahead(40))
    adopted.steps_ahead(1)  # tick 40 reads sample n, the last adopted one
    with pytest.raises(ValueError, match="past the adopted outputs"):
        adopted.steps_ahead(1)
    fresh = OpenLoopCPG(population, **kw)
    with pytest.raises(ValueError, match=r"outputs must have shape \(3, T > "):
        fresh.adopt_outputs(outputs[:1])
    with pytest.raises(ValueError, match="finite"):
        fresh.adopt_outputs(np.where(outputs > 0, np.nan, outputs))
    with pytest.raises(ValueError, match="reads its sensors"):
        AttitudeFeedbackCPG(population, np.zeros(len(ATTITUDE_GAIN_NAMES)), **kw).adopt_outputs(outputs)
    fresh.step(None)
    with pytest.raises(ValueError, match="before the controller is stepped"):
        fresh.adopt_outputs(outputs)


def test_a_reset_controller_is_not_warmed_up_again_and_a_stepped_one_is_restored(evaluator, population):
    c = OpenLoopCPG(population, **_kw(evaluator))
    first = c.step(None)
    c.reset()
    c.reset()  # nothing stepped in between: a no-op
    assert c.tick == 0 and np.array_equal(c.step(None), first)


@pytest.mark.parametrize("share", [False, True])
def test_zero_gain_feedback_stepped_every_period_is_the_open_loop_bit_for_bit(evaluator, population, share):
    # a sensor-reading controller: one rollout call per control period, sensors read every time
    ref, ref_states = evaluator.evaluate_with_states(population, workers=1)
    zero = lambda g: AttitudeFeedbackCPG(g, np.zeros(len(ATTITUDE_GAIN_NAMES)), **_kw(evaluator))
    got, states = evaluate_controllers(evaluator, population, zero, workers=2, sensors=SensorModel(delay_ticks=1),
                                       share_open_loop=share)
    _same(ref, got)
    assert np.array_equal(ref_states, states)


def test_a_feedback_controller_adopting_the_warm_up_integrates_only_its_ticks(evaluator, population, monkeypatch):
    kw, gains = _kw(evaluator), np.full(len(ATTITUDE_GAIN_NAMES), 0.1)
    outputs, diverged, warm = evaluator.open_loop_with_warm_state(population)
    assert np.array_equal(outputs, evaluator.net.simulate(population, duration=evaluator.cpg_duration, dt=evaluator.cpg_dt))
    sensors = read_sensors(evaluator.model, mujoco.MjData(evaluator.model))
    sensors = type(sensors)(*(np.repeat(getattr(sensors, f), 3, axis=0) for f in ("joint_angles", "fsr", "gyro", "torso_angles")),
                            time=0.0)
    own = AttitudeFeedbackCPG(population, gains, **kw)
    expected = [own.step(sensors) for _ in range(5)]
    blocks = []
    steps, one_step = type(own.net).steps, OnlineStep.__call__

    def counted(self, state, params, n_steps, *args, **kwargs):
        blocks.append(n_steps)
        return steps(self, state, params, n_steps, *args, **kwargs)

    def counted_one(self, *args, **kwargs):
        blocks.append(1)
        return one_step(self, *args, **kwargs)

    adopted = AttitudeFeedbackCPG(population, gains, **kw)
    adopted.adopt_outputs(outputs, warm)
    with monkeypatch.context() as m:
        m.setattr(type(own.net), "steps", counted)
        m.setattr(OnlineStep, "__call__", counted_one)
        got = [adopted.step(sensors) for _ in range(5)]
    assert all(np.array_equal(a, b) for a, b in zip(got, expected))
    assert blocks == [1, 1, 1, 1]  # ticks 1-4 (tick 0 is the warm-up's last sample): no warm-up integrated
    with pytest.raises(ValueError, match="warm_state must be finite"):
        AttitudeFeedbackCPG(population, gains, **kw).adopt_outputs(outputs, type(warm)(warm.x[:1], warm.v[:1]))


def test_feedback_changes_the_walk(evaluator, population):
    ref = evaluator.evaluate(population[:1])
    gains = [1.0, 0.2, 1.0, 0.2]
    got = evaluate_controllers(evaluator, population[:1], lambda g: AttitudeFeedbackCPG(g, gains, **_kw(evaluator)))[0]
    assert got[0]["forward_distance"] != ref[0]["forward_distance"]


class _Recorder:
    """A controller that holds the stand pose and keeps every reading it is given."""

    reads_sensors = True

    def __init__(self, n, control_period):
        self.n_population, self.control_period = n, control_period
        self.pose = robot.stand_pose_vector()
        self.readings = []

    def reset(self):
        self.readings = []

    def step(self, sensors):
        self.readings.append(sensors)
        return np.tile(self.pose, (self.n_population, 1))


def _record(ev, sensors=None):
    made = []

    def factory(g):
        made.append(_Recorder(g.shape[0], ev.cpg_dt))
        return made[-1]

    evaluate_controllers(ev, np.tile(default_genome("straight"), (2, 1)), factory, sensors=sensors)
    return made[0].readings


def test_one_cycle_delay_gives_the_previous_reading_and_noise_has_the_stated_size(evaluator):
    ideal = _record(evaluator)
    late = _record(evaluator, SensorModel(delay_ticks=1))
    assert len(ideal) == len(late) > 100
    for now, before in zip(late[1:], ideal[:-1]):
        assert np.array_equal(now.fsr, before.fsr) and np.array_equal(now.torso_angles, before.torso_angles)
    noisy = _record(evaluator, SensorModel(angle_noise=0.01, seed=1))
    d = np.concatenate([n.torso_angles - i.torso_angles for n, i in zip(noisy, ideal)]).ravel()
    assert abs(d.std() - 0.01) < 0.001 and abs(d.mean()) < 0.001
    # standing on both feet: the FSRs carry the robot's weight
    weight = float(np.sum(evaluator.model.body_mass) * -evaluator.model.opt.gravity[2])
    assert ideal[-1].fsr.sum(axis=1) == pytest.approx(weight, rel=0.1)


def test_sensors_are_the_named_mujoco_sensors_and_naoqi_angles():
    model = robot.load_model()
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    roll, pitch = 0.1, -0.2  # Z-Y-X: pitch then roll about the rotated axes
    q_pitch = np.array([np.cos(pitch / 2), 0, np.sin(pitch / 2), 0])
    q_roll = np.array([np.cos(roll / 2), np.sin(roll / 2), 0, 0])
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, q_pitch, q_roll)
    data.qpos[3:7] = quat
    mujoco.mj_forward(model, data)
    s = read_sensors(model, data)
    assert np.allclose(s.torso_angles[0], [roll, pitch])
    assert np.array_equal(s.fsr[0], [data.sensor(n).data[0] for n in robot.FSR_NAMES])
    assert np.array_equal(s.joint_angles[0], [data.sensor(f"{j}_pos").data[0] for j in LEG_JOINTS])
    assert np.array_equal(s.gyro[0], data.sensor("gyrometer").data)
    # forward lean (nose down) is positive AngleY, as NAOqi's inertial unit reports it
    lean = np.array([np.cos(0.05), 0, np.sin(0.05), 0])
    assert torso_angles(lean)[1] == pytest.approx(0.1)


def _sensors(n, angles, gyro):
    return Sensors(np.zeros((n, 12)), np.zeros((n, 8)), np.asarray(gyro, float), np.asarray(angles, float))


def test_attitude_term_is_minus_k_s_on_the_extensors_of_the_hip_roll_and_ankle_oscillators():
    g = default_genome("straight")
    gains = [0.9, -0.15, -0.6, 0.2]
    c = AttitudeFeedbackCPG(np.tile(g, (2, 1)), gains)
    angles, gyro = [[0.1, -0.2], [0.0, 0.3]], [[0.5, 1.0, 9.0], [-1.0, 0.0, 9.0]]
    extra = c.feedback_input(_sensors(2, angles, gyro))
    names = c.net.neuron_names
    for p in range(2):
        u = gains[0] * angles[p][0] + gains[1] * gyro[p][0]
        v = gains[2] * angles[p][1] + gains[3] * gyro[p][1]
        expect = {f"{o}_{t}": (-1 if t == "e" else 1) * val for o, val in (("lhr", u), ("rhr", u), ("lap", v), ("rap", v))
                  for t in "ef"}
        for j, name in enumerate(names):
            assert extra[p, j] == pytest.approx(expect.get(name, 0.0), abs=1e-15), name


def test_nan_sensors_fall_back_to_open_loop_for_that_row_only():
    g = default_genome("straight")
    pop = np.tile(g, (2, 1))
    fb = AttitudeFeedbackCPG(pop, [1.0, 0.2, 1.0, 0.2])
    ol = OpenLoopCPG(pop)
    angles = np.array([[np.nan, 0.1], [0.2, 0.1]])  # row 0: an IMU dropout
    for _ in range(50):
        a, b = fb.step(_sensors(2, angles, np.zeros((2, 3)))), ol.step(None)
    assert np.array_equal(a[0], b[0])
    assert not np.array_equal(a[1], b[1])
    assert fb.dropouts["attitude"] == 50


def test_bad_gains_are_named():
    g = default_genome("straight")
    with pytest.raises(ValueError, match="4 entries"):
        AttitudeFeedbackCPG(g, [1.0, 2.0])
    lo, hi = ATTITUDE_GAIN_BOUNDS[2]
    with pytest.raises(ValueError, match="k_pitch "):
        AttitudeFeedbackCPG(g, [0.0, 0.0, hi + 1, 0.0])
    with pytest.raises(ValueError, match="k_roll_rate"):
        AttitudeFeedbackCPG(g, [0.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="rows"):
        AttitudeFeedbackCPG(np.tile(g, (3, 1)), np.zeros((2, 4)))


def test_bad_sensor_model_and_control_period_are_named(evaluator):
    with pytest.raises(ValueError, match="delay_ticks"):
        SensorModel(delay_ticks=0.5)
    with pytest.raises(ValueError, match="gyro_noise"):
        SensorModel(gyro_noise=-1.0)
    odd = OpenLoopCPG(default_genome("straight"), control_period=0.0105, cpg_warmup=evaluator.cpg_warmup)
    with pytest.raises(ValueError, match="whole number of physics steps"):
        evaluator_stepper(evaluator, odd)
    other_warmup = OpenLoopCPG(default_genome("straight"), cpg_warmup=evaluator.cpg_warmup + 0.5)
    with pytest.raises(ValueError, match="cpg_warmup"):
        evaluator_stepper(evaluator, other_warmup)


def test_pushes_reach_the_simulations_a_stepper_drives(evaluator, population):
    ev, g = evaluator, population[:2]
    force = np.zeros((2, ev.n_steps, 3))
    force[:, ev.walk_start_step + 600 : ev.walk_start_step + 650, 1] = 15.0
    pushes = lambda ids, a, b: force[ids, a:b]
    outputs = ev.net.simulate(g, duration=ev.cpg_duration, dt=ev.cpg_dt)
    run = lambda controls, p: rollout.simulate(ev.model, ev.keyframe, controls, 2, ev.n_steps, workers=2, pushes=p,
                                               window_start=ev.walk_start_step, stop_on_fall=False)
    ref = run(ev._controls(outputs), pushes)
    got = run(evaluator_stepper(ev, OpenLoopCPG(g, **_kw(ev))), pushes)
    calm = run(evaluator_stepper(ev, OpenLoopCPG(g, **_kw(ev))), None)
    assert np.array_equal(ref.position, got.position)
    assert not np.array_equal(calm.position, got.position)


def test_naocpg_env_steps_a_controller_inside_its_physics():
    from nao_cpg_env.envs.nao_cpg import NaoCPGEnv

    plain = NaoCPGEnv("straight", n_cycles=1)
    action = plain.genome_to_action(default_genome("straight"))
    _, ref_reward, *_, ref_info = plain.step(action)
    kw = dict(cpg_dt=plain.evaluator.cpg_dt, cpg_warmup=plain.evaluator.cpg_warmup)
    same = NaoCPGEnv("straight", n_cycles=1, controller=lambda g: OpenLoopCPG(g, "straight", **kw))
    _, reward, *_, info = same.step(action)
    assert reward == ref_reward and info == ref_info  # the open loop through the seam, bit for bit
    lean = NaoCPGEnv("straight", n_cycles=1, sensors=SensorModel(delay_ticks=1),
                     controller=lambda g: AttitudeFeedbackCPG(g, [0.5, 0.05, 0.5, 0.05], "straight", **kw))
    _, moved, *_ = lean.step(action)
    assert moved != ref_reward
    with pytest.raises(ValueError, match="controller must be a callable"):
        NaoCPGEnv("straight", controller="attitude")


def test_keyed_sensor_noise_is_standard_normal_and_a_simulations_own():
    from nao_cpg_env.envs.closed_loop import keyed_normals

    z = keyed_normals(3, np.arange(400), 17, 0, 250)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    assert abs(np.corrcoef(z[:, 0], z[:, 1])[0, 1]) < 0.05 and abs(np.corrcoef(z[:-1, 0], z[1:, 0])[0, 1]) < 0.15
    # the draws of key 5 do not depend on the keys beside it, and change with the tick, channel and seed
    alone = keyed_normals(3, [5], 17, 12, 8)[0]
    assert np.array_equal(keyed_normals(3, [9, 5, 2], 17, 12, 8)[1], alone)
    for other in (keyed_normals(3, [5], 18, 12, 8), keyed_normals(3, [5], 17, 13, 8), keyed_normals(4, [5], 17, 12, 8)):
        assert not np.any(other[0] == alone)


def test_closed_loop_parts_on_threads_give_the_one_batch_results_noise_and_gait_figures_included(population, monkeypatch):
    # evaluate_with_states cuts the rows into `workers` parts walked side by side; each row's walk, its
    # keyed sensor noise and its gait figures must not depend on that
    from nao_cpg_env.envs import evaluation

    monkeypatch.setattr(evaluation, "CLOSED_LOOP_MIN_PART", 1)
    ev = GenomeWalkEvaluator("straight", n_cycles=1, model=rollout.probed_model())
    attitude = lambda g: AttitudeFeedbackCPG(g, np.full(len(ATTITUDE_GAIN_NAMES), 0.1), **_kw(ev))
    pop = np.vstack([population, population[:1]])
    one, one_states = evaluate_controllers(ev, pop, attitude, workers=1, sensors=NAO_LIKE_SENSORS)
    three, three_states = evaluate_controllers(ev, pop, attitude, workers=3, sensors=NAO_LIKE_SENSORS)
    _same(one, three)
    assert np.array_equal(one_states, three_states)
    assert one[0] != one[3]  # the same genome on another row: its own noise


def test_side_by_side_keeps_the_order_runs_numba_serially_and_raises_the_error():
    import threading

    import numba

    seen = []

    def work(x):
        seen.append((threading.get_ident(), numba.get_num_threads()))
        if x == 3:
            raise ValueError("item 3 is bad")
        return x * x

    mine = numba.get_num_threads()
    assert rollout.side_by_side(work, [4, 1, 2], workers=2) == [16, 1, 4]
    assert all(n == 1 for _, n in seen) and numba.get_num_threads() == mine  # the caller's setting untouched
    assert threading.get_ident() not in {t for t, _ in seen}
    with pytest.raises(ValueError, match="item 3 is bad"):
        rollout.side_by_side(work, [1, 3, 2], workers=1)
