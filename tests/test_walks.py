"""Walks that hold: the target rate limit, the gait-quality figures and the robustness benchmark."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nao_cpg_env import robot
from nao_cpg_env._assets import asset_path
from nao_cpg_env.envs.gaits import reference_cycle
from nao_cpg_env.joints import CPG_JOINTS, LEG_JOINTS
from nao_cpg_env.targets import TargetRateLimiter, estimate_phase, limit_target_steps, rule_for_gait


def _facts_velocity(names) -> np.ndarray:
    """Velocity limits read straight from the facts table (not through the package's accessor)."""
    joints = {j["name"]: j for j in json.loads(asset_path("nao", "nao_h25_v50.json").read_text())["joints"]}
    return np.array([joints[n]["velocity"] for n in names])


# ------------------------------------------------------------------ rate limit
def test_rate_limit_holds_through_a_phase_estimator_reset():
    """The reference cycle started 1.1 s late: the estimator's first crossing resets its phase, the
    phase-looked-up HipYawPitch jumps; the limited targets never step by more than v * dt and
    rejoin the rule's targets once caught up."""
    dt = 0.01
    rule = rule_for_gait("circular")
    t = np.arange(0.0, 12.0, dt)
    _, cycle = reference_cycle("circular", dt)
    y = cycle[((t + 1.1) / dt).astype(int) % cycle.shape[0]]
    phase = estimate_phase(y[:, CPG_JOINTS.index("LHipPitch")], dt, crossing_phase=rule.hip_crossing_phase)
    jumps = np.abs(np.diff(phase) - dt / 3.0)
    assert np.any((jumps > 0.05) & (jumps < 0.9)), "the phase estimator should reset (jump) in this signal"
    raw = rule(y, phase)
    max_step = _facts_velocity(LEG_JOINTS) * dt
    hyp = LEG_JOINTS.index("LHipYawPitch")
    assert np.max(np.abs(np.diff(raw[:, hyp]))) > 2 * max_step[hyp]  # the jump the rule alone gives
    limited = limit_target_steps(raw[None], raw[0][None], max_step)[0]
    assert np.all(np.abs(np.diff(limited, axis=0)) <= max_step * (1 + 1e-12))
    assert np.array_equal(limited[-300:], raw[-300:])  # caught up: the rule's own targets again
    slow = np.abs(np.diff(raw, axis=0)) <= max_step  # joints the rule moves slowly are untouched
    assert np.array_equal(limited[:, ~np.any(~slow, axis=0)], raw[:, ~np.any(~slow, axis=0)])
    # the online form gives the same sequence
    online = TargetRateLimiter(max_step)
    online.reset(raw[0])
    assert np.allclose([online(r) for r in raw], limited, rtol=0, atol=1e-12)


def test_limit_target_steps_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="do not match"):
        limit_target_steps(np.zeros((1, 5, 3)), np.zeros((1, 2)), np.ones(3))
    with pytest.raises(ValueError, match="max_step"):
        limit_target_steps(np.zeros((1, 5, 3)), np.zeros((1, 3)), np.zeros(3))


def test_rollout_controls_never_step_past_the_velocity_limit():
    from nao_cpg_env.cpg import paper_network
    from nao_cpg_env.population import evaluator_for

    ev = evaluator_for("circular", n_cycles=2)
    genome = json.loads(asset_path("genomes", "circular.json").read_text())["genome"]
    g = np.clip(np.asarray(genome, dtype=float)[None], paper_network("circular").lower, paper_network("circular").upper)
    ctrl = ev.control_sequences(g)[0]
    max_step = _facts_velocity(robot.ACTUATOR_NAMES) * ev.dt
    steps = np.abs(np.diff(np.vstack([ev.stand_ctrl, ctrl]), axis=0))
    assert np.all(steps <= max_step * (1 + 1e-9))


def test_residual_env_targets_step_at_most_velocity_limit_times_control_period():
    import gymnasium

    import nao_cpg_env  # noqa: F401

    env = gymnasium.make("NaoCPGResidual-v0", settle_time=0.0, transition_time=0.0)
    u = env.unwrapped
    env.reset(seed=0)
    max_step = _facts_velocity(robot.ACTUATOR_NAMES) * u.control_dt
    last = None
    for k in range(30):  # bang-bang residuals: +-0.15 rad asked for every 20 ms
        env.step(np.full(8, 1.0 if k % 2 else -1.0, np.float32))
        if last is not None:
            assert np.all(np.abs(u.data.ctrl - last) <= max_step * (1 + 1e-9))
        last = u.data.ctrl.copy()
    env.close()
