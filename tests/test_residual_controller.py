"""A residual policy on the controller seam (nao_cpg_env.residual_controller): its observation is the
residual env's, a zero residual is the open-loop CPG at the same period, dropouts fall back to open loop,
and the robustness benchmark runs it closed loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nao_cpg_env import robustness as rb
from nao_cpg_env.controller_file import ControllerSpec
from nao_cpg_env.controllers import OpenLoopCPG, Sensors
from nao_cpg_env.envs.closed_loop import evaluate_controllers
from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
from nao_cpg_env.envs.residual import CONTROL_DT, NaoCPGResidualEnv
from nao_cpg_env.genomes import default_genome, read_genome
from nao_cpg_env.paths import asset_path
from nao_cpg_env.residual_controller import ResidualCPG, ResidualSpec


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


def test_the_seam_gives_the_policy_the_residual_envs_observation():
    # before the walk both hold the stand pose, so the first observation the policy gets through the
    # batched physics is the one NaoCPGResidual-v0 gives at the same time
    ev = GenomeWalkEvaluator("straight", n_cycles=1)
    g = default_genome("straight")
    seen = []

    def recording(obs):
        seen.append(obs.copy())
        return np.zeros((obs.shape[0], 8))

    make = lambda rows: ResidualCPG(rows, "straight", recording, cpg_dt=ev.cpg_dt, cpg_warmup=ev.cpg_warmup)
    evaluate_controllers(ev, g[None], make, workers=1)
    env = NaoCPGResidualEnv("straight", genome=g)
    obs, _ = env.reset(seed=0)
    n_before = int(round((ev.settle_time - CONTROL_DT) / CONTROL_DT))  # tick 0 is computed one period before the walk
    for _ in range(n_before):
        obs, *_ = env.step(np.zeros(8))
    np.testing.assert_allclose(seen[0][0], obs, rtol=0, atol=1e-9)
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
