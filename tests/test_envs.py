"""Behaviour of the Gymnasium environments, the batched rollouts and the walking figures."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import subprocess
import sys
import warnings

import gymnasium
import mujoco
import numpy as np
import pytest

import nao_cpg_env  # noqa: F401  (registers the environments)
from nao_cpg_env import evaluate_population, robot
from nao_cpg_env.networks import paper_genome, paper_network
from nao_cpg_env.envs import rollout, walking
from nao_cpg_env.envs.evaluation import half_cosine_ramp
from nao_cpg_env.fit import FitWindow, ShiftSearch, load_periodic_reference
from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.residual_controller import CONTROL_DT
from nao_cpg_env.paper import GAIT_PERIOD

SHORT = dict(n_cycles=1, settle_time=0.2, transition_time=0.4)


def _quat_axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _genomes(gait: str, n: int, seed: int = 0) -> np.ndarray:
    """The paper genome plus ``n - 1`` small perturbations of it (inside the bounds)."""
    net = paper_network(gait)
    base = np.clip(paper_genome(gait), net.lower, net.upper)
    rng = np.random.default_rng(seed)
    out = [base] + [np.clip(base + 0.05 * (net.upper - net.lower) * rng.standard_normal(base.size), net.lower, net.upper)
                    for _ in range(n - 1)]
    return np.array(out)


# ------------------------------------------------------------------ walking figures
def test_quaternion_tilt_and_yaw_match_the_rotation_angles():
    for angle in (0.0, 0.3, 1.2, 2.5):
        assert walking.quat_tilt(_quat_axis_angle([1, 0, 0], angle)) == pytest.approx(angle, abs=1e-12)
        assert walking.quat_tilt(_quat_axis_angle([0, 1, 0], -angle)) == pytest.approx(angle, abs=1e-12)
        assert walking.quat_tilt(_quat_axis_angle([0, 0, 1], angle)) == pytest.approx(0.0, abs=1e-12)
        assert walking.quat_yaw(_quat_axis_angle([0, 0, 1], angle)) == pytest.approx(angle, abs=1e-12)


def test_fall_index_finds_the_first_bad_sample():
    h = np.full(10, 0.3)
    t = np.zeros(10)
    assert walking.fall_index(h, t) == -1
    h[6] = 0.1
    assert walking.fall_index(h, t) == 6
    t[3] = 1.0
    assert walking.fall_index(h, t) == 3
    h[1] = np.nan
    assert walking.fall_index(h, t) == 1


def test_straight_line_walk_figures_are_the_analytic_ones():
    dt, n, v, heading = 0.002, 1501, 0.05, 0.7
    s = v * dt * np.arange(n)
    pos = np.column_stack([s * np.cos(heading), s * np.sin(heading), np.full(n, 0.3)])
    quat = np.tile(_quat_axis_angle([0, 0, 1], heading), (n, 1))
    m = walking.walking_metrics(pos, quat, np.full(n, 4.0), dt)
    T = (n - 1) * dt
    assert m.forward_distance == pytest.approx(v * T, rel=1e-12)
    assert m.path_distance == pytest.approx(v * T, rel=1e-12)
    assert m.lateral_drift == pytest.approx(0.0, abs=1e-12)
    assert m.yaw == pytest.approx(0.0, abs=1e-12)
    assert m.energy == pytest.approx(4.0 * T, rel=1e-12)
    assert m.duration == pytest.approx(T)
    assert m.mean_torso_height == pytest.approx(0.3)


def test_arc_walk_figures_are_the_analytic_ones():
    dt, n, radius, rate = 0.002, 3001, 0.5, -0.2  # turning right
    t = dt * np.arange(n)
    psi = rate * t
    # start at the origin facing +x, centre of the circle at (0, -radius) for a right turn
    pos = np.column_stack([-radius * np.sin(psi), -radius + radius * np.cos(psi), np.full(n, 0.3)])
    quat = np.array([_quat_axis_angle([0, 0, 1], p) for p in psi])
    m = walking.walking_metrics(pos, quat, np.zeros(n), dt)
    T = t[-1]
    assert m.yaw == pytest.approx(rate * T, rel=1e-12)
    assert m.path_distance == pytest.approx(radius * abs(rate) * T, rel=1e-6)
    assert m.forward_distance == pytest.approx(radius * np.sin(abs(rate) * T), rel=1e-9)
    assert m.lateral_drift == pytest.approx(-radius * (1 - np.cos(rate * T)), rel=1e-9)
    assert m.yaw_per_step == pytest.approx(rate * GAIT_PERIOD / 2, rel=1e-12)


def test_walking_metrics_reject_bad_shapes():
    with pytest.raises(ValueError, match="position"):
        walking.walking_metrics(np.zeros((5, 2)), np.zeros((5, 4)), np.zeros(5), 0.01)
    with pytest.raises(ValueError, match="quat"):
        walking.walking_metrics(np.zeros((5, 3)), np.zeros((4, 4)), np.zeros(5), 0.01)
    with pytest.raises(ValueError, match="dt"):
        walking.walking_metrics(np.zeros((5, 3)), np.tile([1.0, 0, 0, 0], (5, 1)), np.zeros(5), 0.0)


def test_half_cosine_ramp_runs_from_zero_to_one():
    s = np.array([-1.0, 0.0, 0.5, 1.0, 2.0])
    assert np.allclose(half_cosine_ramp(s), [0.0, 0.0, 0.5, 1.0, 1.0])


# ------------------------------------------------------------------ batched rollouts
@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return robot.load_model()


def _wobble(model, n_sims, n_steps):
    stand = model.key(robot.STAND_KEYFRAME).ctrl
    k = np.arange(n_steps)
    amp = 0.05 * (1 + np.arange(n_sims))[:, None, None]
    return stand + amp * np.sin(2 * np.pi * k * model.opt.timestep / 1.5)[None, :, None]


def test_batched_rollout_equals_a_plain_mj_step_loop_at_any_thread_and_chunk_count(model):
    n_sims, n_steps = 3, 400
    ctrl = _wobble(model, n_sims, n_steps)
    controls = lambda ids, a, b: ctrl[ids, a:b]
    key = model.key(robot.STAND_KEYFRAME).id
    runs = [rollout.simulate(model, key, controls, n_sims, n_steps, workers=w, chunk_steps=c, stop_on_fall=False)
            for w, c in ((1, 400), (2, 37), (3, 100))]
    data = mujoco.MjData(model)
    for i in range(n_sims):
        mujoco.mj_resetDataKeyframe(model, data, key)
        for k in range(n_steps):
            data.ctrl[:] = ctrl[i, k]
            mujoco.mj_step(model, data)
        for r in runs:
            assert np.array_equal(r.position[i, -1], data.qpos[:3])
            assert np.array_equal(r.quat[i, -1], data.qpos[3:7])
    for r in runs[1:]:
        assert np.array_equal(r.position, runs[0].position)
        assert np.array_equal(r.power, runs[0].power)


def test_rollout_stops_at_a_fall_and_repeats_the_last_sample(model):
    key = model.key(robot.STAND_KEYFRAME).id
    stand = model.key(robot.STAND_KEYFRAME).ctrl
    controls = lambda ids, a, b: np.broadcast_to(stand, (ids.size, b - a, model.nu))
    # the standing torso (~0.32 m) is "fallen" under a 1 m threshold: fall at the first sample
    r = rollout.simulate(model, key, controls, 1, 300, chunk_steps=50, min_height=1.0)
    assert r.fall_step[0] == 0 and not r.failed[0]
    assert np.all(r.position[0, 50:] == r.position[0, 49])
    r = rollout.simulate(model, key, controls, 1, 300, chunk_steps=50)
    assert r.fall_step[0] == -1


def test_diverging_physics_is_a_flagged_failure_not_an_exception(model, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warnings to MUJOCO_LOG.TXT in the working directory
    key = model.key(robot.STAND_KEYFRAME).id
    stand = model.key(robot.STAND_KEYFRAME).ctrl

    def controls(ids, a, b):
        c = np.array(np.broadcast_to(stand, (ids.size, b - a, model.nu)))
        c[ids == 1] = np.nan
        return c

    r = rollout.simulate(model, key, controls, 2, 200, chunk_steps=100)
    assert r.failed.tolist() == [False, True]
    assert "unstable" in r.failure[1]


# ------------------------------------------------------------------ fit error
def test_fit_error_of_the_reference_itself_is_zero_at_any_phase():
    net = paper_network("straight")
    ref = load_periodic_reference("straight")
    win = FitWindow.build(net, ref, (10.0, 15.0), 0.01)
    search = ShiftSearch(win, np.arange(8))
    outputs = np.array([win.target(shift) for shift in (0.0, 0.37, 1.5)])
    _, rel = search.best(outputs)
    assert np.all(rel < 1e-12)
    # a silent CPG misses the whole reference: relative error exactly 1 (100 %) per joint
    _, rel = search.best(np.zeros((1, win.times.size, 8)))
    assert np.allclose(rel, 1.0, rtol=1e-12)


# ------------------------------------------------------------------ NaoCPG-v0
@pytest.fixture(scope="module")
def cpg_env():
    env = gymnasium.make("NaoCPG-v0", **SHORT)
    yield env
    env.close()


def test_registration_ids_and_lazy_import():
    assert "NaoCPG-v0" in gymnasium.registry and "NaoCPGResidual-v0" in gymnasium.registry
    code = "import sys, nao_cpg_env; assert 'mujoco' not in sys.modules; print('ok')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=os.getcwd())
    assert out.stdout.strip() == "ok", out.stderr
    env = gymnasium.make("nao_cpg_env:NaoCPG-v0", **SHORT)
    assert env.action_space.shape == (99,)
    env.close()
    assert gymnasium.make("NaoCPG-v0", gait="circular", **SHORT).action_space.shape == (105,)


def test_action_maps_onto_the_genome_bounds(cpg_env):
    env = cpg_env.unwrapped
    lower, upper = env.genome_lower, env.genome_upper
    assert np.allclose(env.action_to_genome(-np.ones(99)), lower)
    assert np.allclose(env.action_to_genome(np.ones(99)), upper)
    assert np.allclose(env.action_to_genome(np.zeros(99)), 0.5 * (lower + upper))
    g = _genomes("straight", 1)[0]
    assert np.allclose(env.action_to_genome(env.genome_to_action(g)), g, atol=1e-5 * (upper - lower).max())


def test_step_is_one_terminated_episode_with_documented_info(cpg_env):
    obs, _ = cpg_env.reset(seed=0)
    assert obs.dtype == np.float32 and obs[0] == 0 and obs[1] == pytest.approx(0.04)
    action = cpg_env.unwrapped.genome_to_action(_genomes("straight", 1)[0])
    obs, reward, terminated, truncated, info = cpg_env.step(action)
    assert terminated is True and truncated is False and isinstance(reward, float)
    terms = [k for k in info if k.startswith("reward_")]
    assert set(terms) == {"reward_forward", "reward_heading", "reward_alive", "reward_upright", "reward_energy", "reward_fit"}
    assert reward == pytest.approx(sum(info[k] for k in terms), abs=1e-12)
    for key in ("fit_error", "forward_distance", "lateral_drift", "yaw", "fell", "time_to_fall", "energy"):
        assert key in info
    assert set(info["fit_error_per_joint"]) == set(CPG_JOINTS)
    assert info["fit_error"] == pytest.approx(np.mean(list(info["fit_error_per_joint"].values())))


@pytest.mark.parametrize("gait", ["straight", "circular"])
def test_step_equals_evaluate_population_at_any_worker_count(gait):
    cpg_env = gymnasium.make("NaoCPG-v0", gait=gait, **SHORT)
    genomes = _genomes(gait, 3, seed=1)
    single = []
    for g in genomes:
        cpg_env.reset(seed=0)
        _, reward, _, _, info = cpg_env.step(cpg_env.unwrapped.genome_to_action(g))
        info.pop("action_clipped")
        single.append({"reward": reward, **info})
    genomes_as_stepped = np.array([cpg_env.unwrapped.action_to_genome(cpg_env.unwrapped.genome_to_action(g)) for g in genomes])
    genomes_as_stepped = np.clip(genomes_as_stepped, cpg_env.unwrapped.genome_lower, cpg_env.unwrapped.genome_upper)
    for workers in (1, 2, 3):
        assert evaluate_population(genomes_as_stepped, gait=gait, workers=workers, **SHORT) == single
    cpg_env.close()


def test_bad_actions_raise_or_are_clipped_and_counted(cpg_env):
    cpg_env.reset(seed=0)
    action = np.zeros(99, dtype=np.float32)
    action[17] = np.nan
    with pytest.raises(ValueError, match="index 17"):
        cpg_env.step(action)
    action[17] = np.inf
    with pytest.raises(ValueError, match="index 17"):
        cpg_env.step(action)
    with pytest.raises(ValueError, match="shape"):
        cpg_env.step(np.zeros(98, dtype=np.float32))
    base = cpg_env.unwrapped.genome_to_action(_genomes("straight", 1)[0])
    wild = base.copy()
    wild[[0, 5, 9]] = [3.0, -7.0, 1.5]
    clipped = np.clip(wild, -1, 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the passive checker warns about out-of-bounds actions
        _, r_wild, _, _, info_wild = cpg_env.step(wild)
    _, r_clip, _, _, info_clip = cpg_env.step(clipped)
    assert info_wild["action_clipped"] == 3 and info_clip["action_clipped"] == 0
    assert r_wild == r_clip


def test_evaluate_population_names_the_bad_gene():
    net = paper_network("straight")
    genomes = _genomes("straight", 2)
    genomes[1, 4] = net.upper[4] + 1.0
    with pytest.raises(ValueError, match=net.gene_names[4]):
        evaluate_population(genomes, **SHORT)
    with pytest.raises(ValueError, match="shape"):
        evaluate_population(genomes[:, :50], **SHORT)


def test_diverging_cpg_is_a_failed_rollout_with_the_penalty():
    net = paper_network("straight")
    g = _genomes("straight", 1)[0]
    g[np.array(net.gene_kinds) == "inhibition"] = net.lower[np.array(net.gene_kinds) == "inhibition"]  # all excitation
    (res,) = evaluate_population(g[None], **SHORT)
    assert res["failed"] and res["cpg_diverged"]
    assert res["reward_alive"] == -2.0 and np.isfinite(res["reward"])
    assert res["reward"] == pytest.approx(-2.0 - 10.0)


def test_fall_thresholds_end_the_walk_early():
    # under a 1 m height threshold the robot has "fallen" from the first physics step
    (res,) = evaluate_population(_genomes("straight", 1), min_torso_height=1.0, **SHORT)
    assert res["fell"] and res["time_to_fall"] == pytest.approx(0.002)
    assert res["reward_alive"] == -1.0 and res["walk_duration"] == 0.0


@pytest.mark.parametrize("gait", ["straight", "circular"])
def test_nao_cpg_passes_the_env_checkers(gait):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gymnasium.make("NaoCPG-v0", gait=gait, **SHORT).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check(env, skip_render_check=True)
        sb3_check(env, warn=False)
    env.close()


def test_vector_envs_sync_and_async():
    for mode in ("sync", "async"):
        envs = gymnasium.make_vec("NaoCPG-v0", num_envs=2, vectorization_mode=mode, **SHORT)
        envs.reset(seed=0)
        _, rewards, terminated, _, _ = envs.step(np.zeros((2, 99), dtype=np.float32))
        assert rewards.shape == (2,) and np.all(terminated) and rewards[0] == rewards[1]
        envs.close()


def test_render_rgb_array_headless():
    try:
        env = gymnasium.make("NaoCPG-v0", render_mode="rgb_array", width=64, height=48, **SHORT)
        env.reset(seed=0)
        frame = env.render()
    except Exception as err:  # no OpenGL backend on this machine
        pytest.skip(f"offscreen rendering unavailable: {err}")
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


# ------------------------------------------------------------------ NaoCPGResidual-v0
@pytest.fixture(scope="module")
def residual_env():
    env = gymnasium.make("NaoCPGResidual-v0", settle_time=CONTROL_DT, transition_time=0.0)
    yield env
    env.close()


def test_residual_observation_layout(residual_env):
    obs, info = residual_env.reset(seed=0)
    assert obs.shape == (49,)
    env = residual_env.unwrapped
    mujoco.mj_forward(env.model, env.data)
    assert np.allclose(obs[:12], robot.leg_qpos(env.model, env.data))
    assert obs[24] >= 0 and np.linalg.norm(obs[24:28]) == pytest.approx(1.0)
    assert np.all(obs[31:39] >= 0)  # FSR normal forces
    assert obs[31:39].sum() == pytest.approx(env.model.body_subtreemass[1] * 9.81, rel=0.3)  # standing: weight on the FSRs
    assert obs[39] ** 2 + obs[40] ** 2 == pytest.approx(1.0)


def test_residuals_shift_the_cpg_joint_targets_by_scale_times_action(residual_env):
    env = residual_env.unwrapped
    a = np.array([-1, -0.75, -0.5, -0.25, 0.25, 0.5, 0.75, 1.0], dtype=np.float32)  # exact in float32
    commands = {}
    for name, action in (("zero", np.zeros(8, np.float32)), ("a", a)):
        residual_env.reset(seed=0)
        for _ in range(3):
            residual_env.step(action)
        commands[name] = env.commands[max(env.commands)][0]  # the command this step moves to
    ctrl_zero, ctrl_a = commands["zero"], commands["a"]
    for k, joint in enumerate(CPG_JOINTS):
        i = robot.ACTUATOR_NAMES.index(joint)
        assert ctrl_a[i] - ctrl_zero[i] == pytest.approx(0.15 * float(a[k]), abs=1e-12)


def test_residual_reward_terms_sum_and_fall_terminates():
    env = gymnasium.make("NaoCPGResidual-v0", min_torso_height=1.0)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.zeros(8, np.float32))
    assert terminated and info["fell"] and not truncated
    assert reward == pytest.approx(sum(v for k, v in info.items() if k.startswith("reward_")), abs=1e-12)
    env.close()


def test_residual_reset_is_deterministic_per_seed():
    env = gymnasium.make("NaoCPGResidual-v0", reset_noise_scale=0.02)
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    env.close()


def test_pushes_act_on_the_torso_at_the_given_interval():
    kw = dict(settle_time=CONTROL_DT, transition_time=0.0)
    pushed = gymnasium.make("NaoCPGResidual-v0", push_magnitude=5.0, push_interval=0.2, push_duration=0.04, **kw)
    calm = gymnasium.make("NaoCPGResidual-v0", **kw)
    pushed.reset(seed=0)
    calm.reset(seed=0)
    flags = []
    for _ in range(20):
        _, _, _, _, info_p = pushed.step(np.zeros(8, np.float32))
        _, _, _, _, info_c = calm.step(np.zeros(8, np.float32))
        flags.append(info_p["pushing"])
        assert not info_c["pushing"]
    # 20 ms steps from one step before the walk: the push is on during the first two of every ten steps of it
    assert flags == ([False] + ([True, True] + [False] * 8) * 2)[:20]
    assert info_p["x_position"] != info_c["x_position"]
    pushed.close()
    calm.close()


def test_residual_passes_the_env_checkers_and_vectorises():
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gymnasium.make("NaoCPGResidual-v0").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check(env, skip_render_check=True)
        sb3_check(env, warn=False)
    env.close()
    envs = gymnasium.make_vec("NaoCPGResidual-v0", num_envs=2, vectorization_mode="sync")
    envs.reset(seed=0)
    obs, rewards, *_ = envs.step(np.zeros((2, 8), dtype=np.float32))
    assert obs.shape == (2, 49) and rewards.shape == (2,)
    envs.close()


def test_shift_search_agrees_with_the_metrics_module():
    from nao_cpg_env.metrics import relative_error_shifted

    net = paper_network("straight")
    win = FitWindow.build(net, load_periodic_reference("straight"), (10.0, 15.0), 0.01)
    search = ShiftSearch(win, np.arange(8))
    y = net.simulate(_genomes("straight", 3), 16.0)[:, win.rows]
    refs = np.stack([search.target(k) for k in range(search.shifts.size)])
    best, per_joint = search.best(y)
    for row, b, e in zip(y, best, per_joint):
        direct = relative_error_shifted(row, refs).mean(axis=-1)
        assert b == int(np.argmin(direct))
        assert np.allclose(e.mean(), direct.min(), rtol=1e-9)


def test_control_sequences_replayed_by_plain_mujoco_give_the_same_walk(model):
    from nao_cpg_env.population import evaluator_for

    ev = evaluator_for("straight", **SHORT)
    g = _genomes("straight", 1)
    (res,) = ev.evaluate(g)
    ctrl = ev.control_sequences(g)[0]
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, ev.keyframe)
    heights, tilts = [], []
    for k in range(ev.n_steps):
        data.ctrl[:] = ctrl[k]
        mujoco.mj_step(model, data)
        heights.append(data.qpos[2])
        tilts.append(walking.quat_tilt(data.qpos[3:7]))
        if heights[-1] < walking.MIN_TORSO_HEIGHT or tilts[-1] > walking.MAX_TORSO_TILT:
            break
    fell = k < ev.n_steps - 1 or heights[-1] < walking.MIN_TORSO_HEIGHT or tilts[-1] > walking.MAX_TORSO_TILT
    assert res["fell"] == fell
    assert res["time_to_fall"] == pytest.approx((k + 1) * ev.dt if fell else ev.duration)
    assert res["mean_torso_height"] == pytest.approx(np.mean(heights[ev.walk_start_step - 1:]), rel=1e-12)
    # the replay helper walks the same states
    replayed = [(step, d.qpos[2]) for step, d in ev.replay(g[0], every=50)]
    assert replayed[-1] == (k, heights[-1])
    assert all(h == heights[step] for step, h in replayed)


def test_residual_physics_failure_terminates_with_a_flag(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warnings to MUJOCO_LOG.TXT in the working directory
    env = gymnasium.make("NaoCPGResidual-v0")
    env.reset(seed=0)
    env.unwrapped.batch.bind("qpos")[0, robot.LEG_QPOS_START] = np.nan
    obs, reward, terminated, _, info = env.step(np.zeros(8, np.float32))
    assert terminated and info["failed"] and info["reward_alive"] == -2.0
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)
    env.close()


def test_residual_bad_actions_and_render():
    try:
        env = gymnasium.make("NaoCPGResidual-v0", render_mode="rgb_array", width=64, height=48)
        env.reset(seed=0)
        frame = env.render()
    except Exception as err:  # no OpenGL backend on this machine
        pytest.skip(f"offscreen rendering unavailable: {err}")
    assert frame.shape == (48, 64, 3) and frame.std() > 0
    action = np.zeros(8, np.float32)
    action[5] = np.nan
    with pytest.raises(ValueError, match="index 5"):
        env.step(action)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, _, _, _, info = env.step(np.array([2, 0, 0, 0, 0, 0, 0, -3], np.float32))
    assert info["action_clipped"] == 2
    env.close()


def test_chunked_controls_equal_the_whole_sequence():
    from nao_cpg_env.population import evaluator_for

    ev = evaluator_for("circular", **SHORT)
    g = _genomes("circular", 3, seed=2)
    whole = ev.control_sequences(g)
    outputs = ev.net.simulate(g, ev.cpg_duration, ev.cpg_dt)
    controls = ev._controls(outputs)
    for ids in (np.array([0, 1, 2]), np.array([2]), np.array([0, 2])):
        for a, b in ((0, 37), (37, 800), (800, ev.n_steps)):
            assert np.array_equal(controls(ids, a, b), whole[ids, a:b])


@pytest.mark.parametrize("env_id", ["NaoCPG-v0", "NaoCPGResidual-v0"])
@pytest.mark.parametrize("keyword, value", [("min_torso_height", float("nan")), ("max_torso_tilt", 0.0),
                                            ("energy_cost_weight", float("nan")), ("width", 0), ("cpg_dt", 0.0)])
def test_bad_keywords_raise_naming_the_keyword(env_id, keyword, value):
    with pytest.raises(ValueError, match=keyword if keyword != "width" else "width and height"):
        gymnasium.make(env_id, **{keyword: value})


def test_residual_genome_from_a_file(tmp_path):
    net = paper_network("straight")
    genome = np.clip(paper_genome("straight"), net.lower, net.upper)
    path = tmp_path / "g.json"
    path.write_text(json.dumps({"gene_names": list(net.gene_names), "genome": genome.tolist()}))
    env = gymnasium.make("NaoCPGResidual-v0", genome=str(path))
    np.testing.assert_array_equal(env.unwrapped.genome, genome)
    env.close()
    with pytest.raises(FileNotFoundError, match="no genome file"):
        gymnasium.make("NaoCPGResidual-v0", genome=str(tmp_path / "missing.json"))


def test_residual_env_schedule_grows_past_its_first_horizon_without_changing_the_walk(monkeypatch):
    from nao_cpg_env.envs import residual

    long_env = gymnasium.make("NaoCPGResidual-v0").unwrapped
    monkeypatch.setattr(residual, "_FIRST_HORIZON_STEPS", 600)  # 1.2 s: inside the blend
    short_env = gymnasium.make("NaoCPGResidual-v0").unwrapped
    first = short_env.stepper.n_steps
    assert first == int(round((0.5 + 1.0) / short_env.dt)) + 1  # at least to the blend's end
    a, _ = long_env.reset(seed=0)
    b, _ = short_env.reset(seed=0)
    action = np.full(8, 0.2, np.float32)
    for _ in range(120):  # 2.4 s
        a, *_ = long_env.step(action)
        b, *_ = short_env.step(action)
    np.testing.assert_array_equal(a, b)
    assert first < 120 * short_env.frame_skip <= short_env.stepper.n_steps
    long_env.close()
    short_env.close()
