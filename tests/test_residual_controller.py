"""A residual policy on the controller seam (nao_cpg_env.residual_controller): its observation is the
residual env's, a zero residual is the open-loop CPG at the same period, dropouts fall back to open loop,
and the robustness benchmark runs it closed loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nao_cpg_env import robustness as rb
from nao_cpg_env.controller_file import ControllerSpec
from nao_cpg_env.controllers import OpenLoopCPG, Sensors, gain_layout
from nao_cpg_env.envs.closed_loop import evaluate_controllers
from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
from nao_cpg_env.envs.residual import NaoCPGResidualEnv
from nao_cpg_env.genomes import default_genome, read_genome
from nao_cpg_env.paths import asset_path
from nao_cpg_env.residual_controller import CONTROL_DT, OBSERVATION_SIZE, ResidualCPG, ResidualSpec


def zero_policy(obs):
    return np.zeros((obs.shape[0], 8))


def _sensors(n, rng, **changes):
    fields = dict(joint_angles=rng.normal(size=(n, 12)), fsr=rng.uniform(0, 20, (n, 8)), gyro=rng.normal(size=(n, 3)),
                  torso_angles=rng.normal(0, 0.05, (n, 2)), joint_velocities=rng.normal(size=(n, 12)),
                  torso_quaternion=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)))
    fields.update(changes)
    return Sensors(**fields)


def test_a_zero_residual_is_the_open_loop_cpg_at_the_same_period():
    g = np.vstack([default_genome("straight")] * 2)
    rng = np.random.default_rng(0)
    res = ResidualCPG(g, "straight", zero_policy)
    ref = OpenLoopCPG(g, "straight", control_period=CONTROL_DT)
    for _ in range(60):
        assert np.array_equal(res.step(_sensors(2, rng)), ref.step(None))
    # reset goes back to tick 0
    res.reset(), ref.reset()
    assert np.array_equal(res.step(_sensors(2, rng)), ref.step(None))


def test_the_residual_moves_only_the_cpg_joints_by_the_bounded_amount():
    g = default_genome("straight")
    rng = np.random.default_rng(1)
    big = lambda obs: np.full((obs.shape[0], 8), 5.0)  # clipped to 1, as the env clips
    res, ref = ResidualCPG(g, "straight", big, residual_scale=0.1), ResidualCPG(g, "straight", zero_policy)
    a, b = res.step(_sensors(1, rng)), ref.step(_sensors(1, rng))
    from nao_cpg_env.joints import CPG_JOINTS, LEG_JOINTS

    hip_pitch = LEG_JOINTS.index("LHipPitch")
    assert a[0, hip_pitch] - b[0, hip_pitch] == pytest.approx(0.1)
    assert CPG_JOINTS.index("LHipPitch") == 0


def test_nan_sensors_fall_back_to_open_loop_for_that_row_only():
    g = np.vstack([default_genome("straight")] * 2)
    rng = np.random.default_rng(2)
    push = lambda obs: np.full((obs.shape[0], 8), 0.5)
    res, ref = ResidualCPG(g, "straight", push), ResidualCPG(g, "straight", zero_policy)
    s = _sensors(2, rng)
    fsr = s.fsr.copy()
    fsr[1, 3] = np.nan
    a, b = res.step(_sensors(2, rng, fsr=fsr)), ref.step(s)
    assert np.array_equal(a[1], b[1]) and not np.array_equal(a[0], b[0])
    assert res.fallbacks == 1


def test_bad_sensors_and_policies_are_named():
    g = default_genome("straight")
    rng = np.random.default_rng(3)
    with pytest.raises(ValueError, match="observes joint_velocities and torso_quaternion"):
        ResidualCPG(g, "straight", zero_policy).step(Sensors(np.zeros(12), np.zeros(8), np.zeros(3), np.zeros(2)))
    with pytest.raises(ValueError, match="actions of shape \\(1, 3\\)"):
        ResidualCPG(g, "straight", lambda o: np.zeros((1, 3))).step(_sensors(1, rng))
    with pytest.raises(ValueError, match="non-finite actions for row"):
        ResidualCPG(g, "straight", lambda o: np.full((1, 8), np.nan)).step(_sensors(1, rng))
    with pytest.raises(ValueError, match="whole number"):
        ResidualCPG(g, "straight", zero_policy, control_period=0.015)
    with pytest.raises(ValueError, match="unknown gait"):
        ResidualCPG(g, "sideways", zero_policy)


def test_the_residual_env_walks_as_the_benchmark_steps_its_policy():
    # a policy that reacts to what it sees, walked by the benchmark's batched seam (the evaluator's
    # schedule) and by NaoCPGResidual-v0 (its own): the same observations and walk, step for step
    ev = GenomeWalkEvaluator("straight", n_cycles=1)
    g = default_genome("straight")
    weights = np.random.default_rng(0).normal(0.0, 0.005, (OBSERVATION_SIZE, 8))
    policy = lambda obs: np.tanh(obs @ weights)
    seen = []

    def recording(obs):
        seen.append(obs.copy())
        return policy(obs)

    make = lambda rows: ResidualCPG(rows, "straight", recording, cpg_dt=ev.cpg_dt, cpg_warmup=ev.cpg_warmup)
    (result,), _ = evaluate_controllers(ev, g[None], make, workers=1)
    env = NaoCPGResidualEnv("straight", genome=g)
    obs, info = env.reset(seed=0)
    assert info["time"] == pytest.approx(ev.settle_time - CONTROL_DT)  # tick 0 is made one period before the walk
    n = 150  # 3 s: settling, the blend and a cycle of walking
    assert np.any(np.abs(policy(np.stack(seen[:n]))) > 0.5)  # the residuals are not small
    for k in range(n):
        np.testing.assert_allclose(obs, seen[k][0], rtol=0, atol=1e-9, err_msg=f"step {k}")
        obs, *_ = env.step(policy(obs[None])[0])
    env.close()


def test_the_benchmark_runs_a_residual_policy_closed_loop():
    g = default_genome("straight")
    kw = dict(conditions=["nominal", "push_25N_lateral"], seeds=1, min_seeds=1, n_cycles=1)
    open_loop = ControllerSpec("straight", g, control_period=CONTROL_DT)
    ref = rb.run_population(rb.ControllerControls(open_loop), "straight", members=1, **kw)[0]
    zero = rb.run_population(rb.ControllerControls(ResidualSpec("straight", g, zero_policy)), "straight", members=1, **kw)[0]
    assert zero["runs"] == ref["runs"]
    lean = ResidualSpec("straight", g, lambda o: np.full((o.shape[0], 8), 0.3))
    moved = rb.run_population(rb.ControllerControls(lean), "straight", members=1, **kw)[0]
    assert moved["runs"][0]["figures"] != ref["runs"][0]["figures"]
    payload = rb.run_controller(ResidualSpec("straight", g, zero_policy, provenance={"model": "zero"}),
                                conditions=["nominal"], seeds=rb.MIN_SEEDS, n_cycles=1)
    assert payload["residual"]["model"] == "zero" and json.dumps(payload)


def test_the_robustness_command_walks_the_shipped_residual_policy(tmp_path):
    pytest.importorskip("stable_baselines3")
    from optimizers.commands import main
    from optimizers.rl import load_policy, shipped_residual_model

    policy = load_policy(shipped_residual_model("straight"))
    # trained on the straight walker shipped now, which it records and walks
    assert np.array_equal(policy.genome, default_genome("straight"))
    # the policy shipped before it stays loadable beside it, with the walker it was trained on
    v1_policy = load_policy(asset_path("policies", "straight_residual_ppo_v1", "model.zip"))
    assert np.array_equal(v1_policy.genome, read_genome(asset_path("genomes", "straight_v1.json"), "straight"))
    out = tmp_path / "rb"
    args = ["robustness", "--residual", "shipped", "--out", str(out), "--conditions", "nominal", "--seeds", "4",
            "--cycles", "1", "--quiet"]
    assert main(args) == 0
    payload = json.loads((out / "robustness.json").read_text())
    assert payload["controller"] == "shipped" and payload["residual"]["algo"] == "ppo"
    assert payload["conditions"][0]["runs"] == 4
    assert main(args + ["--force", "--gait", "circular"]) == 2  # no circular policy is shipped: one line


def test_a_residual_policy_over_a_feedback_cpg_adds_to_that_cpg():
    # with a zero residual the benchmark walks the feedback CPG itself (at the policy's period); a feedback
    # gain changes the walk under the same policy; the gains are the spec's, named
    g = default_genome("straight")
    names, _ = gain_layout(("attitude",))
    gains = np.array([0.3, 0.05, 0.2, 0.02])
    kw = dict(conditions=["push_25N_lateral"], seeds=1, min_seeds=1, n_cycles=1)
    feedback = ControllerSpec("straight", g, ("attitude",), gains, control_period=CONTROL_DT)
    ref = rb.run_population(rb.ControllerControls(feedback), "straight", members=1, **kw)[0]
    zero = ResidualSpec("straight", g, zero_policy, kinds=("attitude",), gains=gains)
    assert zero.gain_names == names
    assert rb.run_population(rb.ControllerControls(zero), "straight", members=1, **kw)[0]["runs"] == ref["runs"]
    open_zero = ResidualSpec("straight", g, zero_policy)
    assert rb.run_population(rb.ControllerControls(open_zero), "straight", members=1, **kw)[0]["runs"] != ref["runs"]
    with pytest.raises(ValueError, match="k_roll"):
        ResidualSpec("straight", g, zero_policy, kinds=("attitude",), gains=np.array([99.0, 0, 0, 0]))
    with pytest.raises(ValueError, match="need their gains"):
        ResidualCPG(g, "straight", zero_policy, kinds=("attitude",))


def test_a_residual_policy_over_the_balance_reflex_keeps_the_reflex_on_its_targets():
    # the reflex acts on the targets after the rule, so it must survive the residual's own target path
    g = default_genome("straight")
    gains = np.array([0.0, 0.05, 0.0, 0.1, 0.0, 0.05])
    kw = dict(conditions=["push_25N_lateral"], seeds=1, min_seeds=1, n_cycles=1)
    feedback = ControllerSpec("straight", g, ("balance",), gains, control_period=CONTROL_DT)
    ref = rb.run_population(rb.ControllerControls(feedback), "straight", members=1, **kw)[0]
    zero = ResidualSpec("straight", g, zero_policy, kinds=("balance",), gains=gains)
    assert rb.run_population(rb.ControllerControls(zero), "straight", members=1, **kw)[0]["runs"] == ref["runs"]
    open_zero = ResidualSpec("straight", g, zero_policy)
    assert rb.run_population(rb.ControllerControls(open_zero), "straight", members=1, **kw)[0]["runs"] != ref["runs"]


def test_the_residual_env_takes_a_feedback_block():
    g = default_genome("straight")
    block = {"kinds": ["attitude"], "gains": {"k_roll": 0.3, "k_roll_rate": 0.05, "k_pitch": 0.2, "k_pitch_rate": 0.02}}
    env = NaoCPGResidualEnv("straight", genome=g, feedback=block, push_magnitude=25.0, push_interval=1.0)
    plain = NaoCPGResidualEnv("straight", genome=g, push_magnitude=25.0, push_interval=1.0)
    assert env.controller.kinds == ("attitude",)
    a, _ = env.reset(seed=1)
    b, _ = plain.reset(seed=1)
    np.testing.assert_array_equal(a, b)  # standing: the same start
    for _ in range(120):
        a, *_ = env.step(np.zeros(8))
        b, *_ = plain.step(np.zeros(8))
    assert not np.array_equal(a[41:], b[41:])  # the feedback moved the CPG's outputs
    with pytest.raises(ValueError, match="missing \\['k_pitch_rate'\\]"):
        NaoCPGResidualEnv("straight", feedback={"kinds": ["attitude"], "gains": {k: 0.0 for k in list(block["gains"])[:3]}})



class _UnsafePolicy:
    """A policy that keeps its batch in an attribute between reading and answering (as SB3's predict can
    mix up two threads' batches): thread-unsafe unless its calls are serialised."""

    def __call__(self, obs):
        import time

        self.batch = np.asarray(obs)
        time.sleep(1e-4)
        return np.tanh(self.batch[:, :8])


def test_a_thread_unsafe_policy_walks_the_benchmark_on_threads_as_alone(monkeypatch):
    g = default_genome("straight")
    kw = dict(conditions=["nominal", "push_15N_lateral", "timestep_1ms"], seeds=2, min_seeds=1, n_cycles=1, members=1)
    spec = ResidualSpec("straight", g, _UnsafePolicy())
    monkeypatch.setattr(rb, "CLOSED_LOOP_SUB_BATCH", 1)  # six sub-batches, two threads
    pool = rb.run_population(rb.ControllerControls(spec), "straight", workers=2, **kw)[0]
    monkeypatch.setattr(rb, "CLOSED_LOOP_SUB_BATCH", 64)
    alone = rb.run_population(rb.ControllerControls(spec), "straight", workers=1, **kw)[0]
    assert pool["runs"] == alone["runs"]
