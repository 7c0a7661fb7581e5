"""The fast paths of the hot spots against independent formulas and against their general paths."""

from __future__ import annotations

import numpy as np
import pytest

from nao_cpg_env.cpg import CPGState
from nao_cpg_env.joints import CPG_JOINTS, LEG_JOINTS
from nao_cpg_env.kinematics import hip_yaw_pitch_rotation, rot_x, rot_y, sole_level_ankle_roll
from nao_cpg_env.networks import paper_genome, paper_network
from nao_cpg_env.targets import estimate_phase, rule_for_gait

GAITS = ("straight", "circular")


def _matrix_sole_level_roll(q, hr, p, side):
    """The definition: atan2(-R[2,1], R[2,2]) of R = HipYawPitch(q) Rx(hr) Ry(p), by matrix products."""
    r = hip_yaw_pitch_rotation(q, side) @ rot_x(hr) @ rot_y(p)
    return np.arctan2(-r[..., 2, 1], r[..., 2, 2])


@pytest.mark.parametrize("side", ["left", "right"])
def test_closed_form_sole_level_roll_equals_rotation_matrices(side):
    rng = np.random.default_rng(0)
    q, hr, p = rng.uniform(-1.2, 1.2, (3, 5000))
    np.testing.assert_allclose(sole_level_ankle_roll(q, hr, p, side), _matrix_sole_level_roll(q, hr, p, side), rtol=0, atol=1e-12)
    assert np.shape(sole_level_ankle_roll(0.1, np.zeros((2, 3)), 0.2, side)) == (2, 3)  # still broadcasts


def test_sole_level_roll_rejects_a_bad_side():
    with pytest.raises(ValueError, match="side"):
        sole_level_ankle_roll(0.0, 0.0, 0.0, "middle")


def _periodic_interp(profile, phase):
    """Independent periodic linear interpolation of samples at k/N."""
    n = len(profile)
    return np.interp(np.mod(phase, 1.0), np.arange(n + 1) / n, np.append(profile, profile[0]))


@pytest.mark.parametrize("gait", GAITS)
def test_rule_batch_equals_its_definition(gait):
    rule = rule_for_gait(gait)
    rng = np.random.default_rng(1)
    y = rng.uniform(-0.8, 0.8, (3, 50, 8))
    phase = rng.uniform(-1.0, 2.0, (3, 50))
    out = rule(y, phase)
    hyp = np.zeros_like(phase) if rule.hip_yaw_pitch_profile is None else _periodic_interp(rule.hip_yaw_pitch_profile, phase)
    for k, (leg, side) in enumerate((("L", "left"), ("R", "right"))):
        col = {j: y[..., CPG_JOINTS.index(leg + j)] for j in ("HipRoll", "HipPitch", "KneePitch", "AnklePitch")}
        ankle = _matrix_sole_level_roll(hyp, col["HipRoll"], col["HipPitch"] + col["KneePitch"] + col["AnklePitch"], side)
        if rule.ankle_roll_offset_profile is not None:
            ankle = ankle + _periodic_interp(np.asarray(rule.ankle_roll_offset_profile)[:, k], phase)
        np.testing.assert_allclose(out[..., LEG_JOINTS.index(leg + "AnkleRoll")], ankle, rtol=0, atol=1e-12)
        np.testing.assert_allclose(out[..., LEG_JOINTS.index(leg + "HipYawPitch")], hyp, rtol=0, atol=1e-12)
        for j, v in col.items():
            np.testing.assert_array_equal(out[..., LEG_JOINTS.index(leg + j)], v)


@pytest.mark.parametrize("gait", GAITS)
def test_rule_single_sample_path_is_bit_identical_to_batch(gait):
    rule = rule_for_gait(gait)
    rng = np.random.default_rng(2)
    y = rng.uniform(-0.8, 0.8, (40, 8))
    phase = rng.uniform(-1.0, 2.0, 40)
    batch = rule(y, phase)
    for t in range(40):
        np.testing.assert_array_equal(rule(y[t][None], phase[t][None])[0], batch[t])
        np.testing.assert_array_equal(rule(y[t], phase[t]), batch[t])
        assert rule(y[t][None, None], phase[t][None, None]).shape == (1, 1, len(LEG_JOINTS))
    with pytest.raises(ValueError, match="phase"):
        rule(y[0][None], np.array([np.nan]))


def test_estimate_phase_rows_are_independent_and_bit_identical_alone():
    rng = np.random.default_rng(4)
    t = 0.01 * np.arange(1, 1201)
    rows = np.sin(2 * np.pi * t / 3.0)[None] + 0.05 * rng.standard_normal((4, t.size))
    rows[2] = np.nan  # a diverged genome
    batch = estimate_phase(rows, 0.01, crossing_phase=0.25)
    for i in range(4):
        np.testing.assert_array_equal(estimate_phase(rows[i], 0.01, crossing_phase=0.25), batch[i])
    np.testing.assert_array_equal(estimate_phase(rows.reshape(2, 2, -1), 0.01, crossing_phase=0.25), batch.reshape(2, 2, -1))
    assert np.all((batch >= 0) & (batch < 1))


def test_estimate_phase_locks_to_a_sine():
    """A clean sine of the nominal period rises through its mean at t = k*3 s: phase = crossing phase there."""
    dt = 0.01
    t = dt * np.arange(0, 1500)
    phase = estimate_phase(np.sin(2 * np.pi * (t - 0.5) / 3.0), dt, crossing_phase=0.1)
    expected = np.mod(0.1 + (t - 0.5) / 3.0, 1.0)
    late = t > 4.0
    diff = np.angle(np.exp(2j * np.pi * (phase[late] - expected[late])))
    assert np.max(np.abs(diff)) < 1e-3


def test_cpg_step_cache_keeps_params_apart():
    """Alternating two params objects (and extra input) through one network gives each one's own trajectory."""
    net = paper_network("circular")
    genomes = np.stack([paper_genome("circular"), np.clip(paper_genome("circular") * 1.05, net.lower, net.upper)])
    params = [net.decode(g, check_bounds=False) for g in genomes]
    reference = [net.simulate(g, 0.5, check_bounds=False)[0] for g in genomes]
    states = [net.initial_state(1), net.initial_state(1)]
    for t in range(50):
        for k in (0, 1):
            states[k], y = net.step(states[k], params[k], 0.01)
            np.testing.assert_array_equal(y[0], reference[k][t])
    bump = np.full((1, len(net.neuron_names)), 0.2)
    shifted = net.decode(genomes[0], check_bounds=False)
    shifted = type(shifted)(**{**shifted.__dict__, "r": shifted.r + bump})
    s_a, y_a = net.step(net.initial_state(1), params[0], 0.01, extra_input=bump)
    s_b, y_b = net.step(net.initial_state(1), shifted, 0.01)
    np.testing.assert_array_equal(y_a, y_b)
    np.testing.assert_array_equal(s_a.x, s_b.x)
    _, y_plain = net.step(net.initial_state(1), params[0], 0.01)  # the extra input did not stick to the cache
    assert not np.array_equal(y_plain, y_a)
    assert isinstance(s_a, CPGState)
