"""Walks that hold: the target rate limit, the gait-quality figures and the robustness benchmark."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nao_cpg_env import robot
from nao_cpg_env.fit import load_periodic_reference
from nao_cpg_env.joints import CPG_JOINTS, LEG_JOINTS
from nao_cpg_env.targets import estimate_phase, limit_target_steps, rule_for_gait


ASSETS = robot.model_path().parents[1]  # the shipped assets folder (nao/, genomes/, reference/)


def asset_path(*parts):
    return ASSETS.joinpath(*parts)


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
    from nao_cpg_env.reference import load_reference

    ref = load_periodic_reference("circular")  # the mean cycle, from the recording's phase zero on
    cycle = ref.at(load_reference("circular").phase_zero_time + dt * np.arange(int(round(ref.period / dt))))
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


def test_limit_target_steps_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="do not match"):
        limit_target_steps(np.zeros((1, 5, 3)), np.zeros((1, 2)), np.ones(3))
    with pytest.raises(ValueError, match="max_step"):
        limit_target_steps(np.zeros((1, 5, 3)), np.zeros((1, 3)), np.zeros(3))


def test_rollout_controls_never_step_past_the_velocity_limit():
    from nao_cpg_env.networks import paper_network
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

    env = gymnasium.make("NaoCPGResidual-v0", settle_time=0.02, transition_time=0.0)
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


# ------------------------------------------------------------------ gait figures
from nao_cpg_env.envs import walking  # noqa: E402
from nao_cpg_env.paper import GAIT_PERIOD  # noqa: E402


def _yaw_quat(psi):
    return np.column_stack([np.cos(psi / 2), np.zeros_like(psi), np.zeros_like(psi), np.sin(psi / 2)])


def test_kinematic_feet_give_the_analytic_slip_clearance_and_support():
    """Two feet driven by formula over 4 cycles: the left one loaded all the time and sliding
    forward at a known speed (and turning at a known rate), the right one loaded for the first
    half of each cycle and lifted on a half-sine of 20 mm in the second half."""
    dt, period, n_cycles = 0.002, GAIT_PERIOD, 4
    n = int(round(n_cycles * period / dt)) + 1
    t = dt * np.arange(n)
    cycle_phase = np.mod(t, period) / period
    slide_speed, turn_rate, lift = 0.004, 0.01, 0.020  # m/s, rad/s, m
    swing = cycle_phase >= 0.5
    low_z = np.zeros((n, 2))
    low_z[:, 1] = np.where(swing, lift * np.sin(np.pi * (cycle_phase - 0.5) / 0.5), 0.0)
    xy = np.zeros((n, 2, 2))
    xy[:, 0, 0] = slide_speed * t
    xy[:, 1, 1] = -0.1
    yaw = np.column_stack([turn_rate * t, np.zeros(n)])
    force = np.column_stack([np.full(n, 40.0), np.where(swing, 0.0, 12.0)])
    touch = np.zeros(n)
    touch[:100] = 1.0  # feet touch for the first 100 samples
    g = walking.gait_figures(low_z, xy, yaw, force, touch, dt, gait_period=period)
    T = (n - 1) * dt
    assert g.slip_mm_per_cycle[0] == pytest.approx(1e3 * slide_speed * T / (T / period), rel=1e-9)
    assert g.slip_mm_per_cycle[1] == pytest.approx(0.0, abs=1e-12)  # loaded right foot stands still
    assert g.clearance_median_mm[1] == pytest.approx(20.0, abs=0.01)
    assert g.clearance_min_mm[1] == pytest.approx(20.0, abs=0.01)
    assert g.clearance_min_mm[0] == 0.0  # never unloaded, never lifted
    assert g.swing_count == (0, n_cycles)
    assert g.airborne_fraction[1] == pytest.approx(0.5, abs=2 / n)
    assert g.double_support_fraction == pytest.approx(0.5, abs=2 / n)
    assert g.single_support_fraction == pytest.approx(0.5, abs=2 / n)
    assert g.stance_pivot[0] == pytest.approx(turn_rate * period, rel=1e-3)  # turns all cycle long, loaded
    assert g.foot_contact_time == pytest.approx(99 * dt)
    # the right foot lands 0.1 m right of the left one, behind it by the left foot's slide
    land = np.array([int(round((c + 1) * period / dt)) for c in range(n_cycles)])
    assert g.step_length[1] == pytest.approx(float(np.median(
        -slide_speed * t[land] * np.cos(turn_rate * t[land] / 2) - 0.1 * np.sin(turn_rate * t[land] / 2))), abs=2e-5)


def test_arc_drift_per_metre_and_heading_error_are_the_analytic_ones():
    """Torso moved along a known arc at the circular gait's target turn rate."""
    dt, radius = 0.002, 0.3
    target = -0.349
    rate = 2 * target / GAIT_PERIOD
    t = dt * np.arange(int(round(5 * GAIT_PERIOD / dt)) + 1)
    psi = rate * t
    pos = np.column_stack([-radius * np.sin(psi), -radius + radius * np.cos(psi), np.full(t.size, 0.3)])
    m = walking.walking_metrics(pos, _yaw_quat(psi), np.zeros(t.size), dt)
    theta = abs(rate) * t[-1]
    assert walking.lateral_drift_per_metre(m.lateral_drift, m.path_distance) == pytest.approx(
        -(1 - np.cos(theta)) / theta, rel=1e-6)
    assert walking.heading_error_per_cycle(m.yaw, m.duration, target) == pytest.approx(0.0, abs=1e-12)
    assert walking.heading_error_per_cycle(m.yaw, m.duration, 0.0) == pytest.approx(2 * target, rel=1e-12)
    assert walking.lateral_drift_per_metre(0.01, 0.0) == float("inf")


def test_known_work_integral_saturation_and_speed():
    """f = 2 sin(wt) clamped to +-1, v = 3 cos(wt): positive work, saturated share and peak speed by hand."""
    dt, w = 1e-4, 2 * np.pi
    t = np.arange(0.0, 5.0, dt)  # five whole periods
    f = np.clip(2.0 * np.sin(w * t), -1.0, 1.0)[:, None]
    v = (3.0 * np.cos(w * t))[:, None]
    # int max(f v, 0) dt over one period: 4 quarter-lobes; on each, |f| = min(2|sin|, 1), |v| = 3|cos|
    # quarter integral = int_0^{pi/6} 6 sin cos + int_{pi/6}^{pi/2} 3 cos, in phase; /w for time; two positive quarters
    quarter = (3 * np.sin(np.pi / 6) ** 2 + 3 * (1 - np.sin(np.pi / 6))) / w
    a = walking.actuator_figures(f, v, [1.0], [6.0], dt)
    assert a["positive_work"] == pytest.approx(5 * 2 * quarter, rel=1e-3)
    assert a["torque_saturation"][0] == pytest.approx(2 / 3, abs=1e-3)  # |sin| >= 1/2 two thirds of the time
    assert a["peak_speed_ratio"][0] == pytest.approx(0.5, rel=1e-9)
    assert walking.cost_of_transport(a["positive_work"], 5.0, 9.81, 2.0) == pytest.approx(
        a["positive_work"] / (5.0 * 9.81 * 2.0))


def test_probes_measure_the_foot_geometry_and_load():
    """Stand pose: both feet flat on the floor (lowest corner at 0), FSRs carry the weight; lifting the
    whole robot by 5 cm lifts the lowest corners by exactly 5 cm."""
    import mujoco

    from nao_cpg_env.envs import rollout

    model = rollout.probed_model()
    assert model.nq == robot.load_model().nq
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    for _ in range(250):
        mujoco.mj_step(model, data)
    probes = rollout._Probes(model)
    low, xy, yaw, force, touch = probes.channels(data.sensordata[None, None])
    assert np.all(np.abs(low) < 5e-4)
    assert force.sum() == pytest.approx(float(np.sum(model.body_mass)) * 9.81, rel=0.02)
    assert np.allclose(xy[0, 0, 0], data.site(robot.L_SOLE_SITE).xpos[:2])
    assert touch[0, 0] == 0.0
    data.qpos[2] += 0.05
    mujoco.mj_forward(model, data)
    low2 = probes.channels(data.sensordata[None, None])[0]
    assert np.allclose(low2 - low, 0.05, atol=1e-12)


def test_env_info_reports_the_gait_figures():
    from nao_cpg_env.networks import paper_genome, paper_network
    from nao_cpg_env.population import evaluate_population

    net = paper_network("straight")
    r = evaluate_population(np.clip(paper_genome("straight"), net.lower, net.upper)[None], "straight",
                            n_cycles=1, settle_time=0.2, transition_time=0.4)[0]
    for key in ("clearance_min_mm_left", "slip_mm_per_cycle_right", "swing_count_left", "double_support_fraction",
                "step_length_asymmetry", "foot_contact_time", "cost_of_transport", "lateral_drift_per_metre",
                "heading_error_per_cycle", "torque_saturation_max", "peak_speed_ratio_max"):
        assert key in r and np.isfinite(r[key]) or r[key] == float("inf")
    assert set(r["torque_saturation"]) == set(robot.ACTUATOR_NAMES)
    assert all(0 <= v <= 1 for v in r["torque_saturation"].values())


def test_foot_sampler_reads_what_the_probe_sensors_read():
    """The MjData sampler (any model) and the probe sensors (batched rollouts) agree on a walking state,
    and both see the feet touch when one foot is pushed into the other."""
    import mujoco

    from nao_cpg_env.envs import rollout

    model = rollout.probed_model()
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    rng = np.random.default_rng(3)
    data.ctrl[:] += 0.2 * rng.standard_normal(model.nu)
    for _ in range(300):
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    sampled = rollout.FootSampler(model)(data)
    probed = [c[0, 0] for c in rollout._Probes(model).channels(data.sensordata[None, None])]
    for a, b in zip(sampled[:4], probed[:4]):
        assert np.allclose(a, b, atol=1e-9)
    # hip yaw-pitch and roll turned in: the foot boxes overlap
    adr = robot.LEG_QPOS_START
    data.qpos[adr + LEG_JOINTS.index("LHipRoll")] = -0.3
    data.qpos[adr + LEG_JOINTS.index("RHipRoll")] = 0.3
    mujoco.mj_forward(model, data)
    assert rollout.FootSampler(model)(data)[4] == 1.0
    assert rollout._Probes(model).channels(data.sensordata[None, None])[4][0, 0] == 1.0


# ------------------------------------------------------------------ robustness benchmark
from nao_cpg_env import robustness as rb  # noqa: E402


@pytest.mark.parametrize("k, n", [(0, 4), (3, 4), (4, 5), (19, 20), (57, 60), (80, 80)])
def test_wilson_interval_matches_scipy(k, n):
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert rb.wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_seeds_to_separate_is_the_first_n_with_disjoint_intervals():
    n = rb.seeds_to_separate(0.8, 0.95)
    sep = lambda m: rb.wilson_interval(round(0.8 * m), m)[1] < rb.wilson_interval(round(0.95 * m), m)[0]
    assert sep(n) and not sep(n - 1)
    assert n > rb.DEFAULT_SEEDS  # the default budget cannot separate them per condition: documented


def test_default_condition_set_is_versioned_and_named_once():
    names = [c.name for c in rb.DEFAULT_CONDITIONS]
    assert len(set(names)) == len(names) == 24 and rb.ROBUSTNESS_VERSION
    assert {"nominal", "friction_x0.5", "friction_x1.5", "mass_-10%", "mass_+10%", "torso_-0.3kg", "torso_+0.3kg",
            "kp_-20%", "kp_+20%", "delay_10ms", "delay_20ms", "slope_+3deg", "slope_-3deg", "uneven_5mm",
            "timestep_1ms", "identified_servos"} <= set(names)
    assert sum(n.startswith("push_") for n in names) == 8
    with pytest.raises(ValueError, match="unknown robustness condition 'nominl'"):
        rb.select_conditions(["nominal", "nominl"])


def test_conditions_write_the_model_fields_they_name():
    from mujoco.batch import Batch

    model = rb._spec().compile()
    conds = [rb.select_conditions([n])[0] for n in ("friction_x1.5", "mass_+10%", "torso_-0.3kg", "kp_-20%",
                                                    "identified_servos", "slope_+3deg")]
    batch = Batch(model, nsim=len(conds), nthread=1)
    masses = [rb._apply_condition(batch, i, c, model) for i, c in enumerate(conds)]
    total = float(np.sum(model.body_mass))
    floor, lfoot = model.geom(robot.FLOOR_GEOM).id, model.geom(robot.L_FOOT_GEOM).id
    assert batch.expanded("geom_friction")[0, floor, 0] == pytest.approx(1.5 * model.geom_friction[floor, 0])
    assert batch.expanded("geom_friction")[0, lfoot, 0] == pytest.approx(1.5 * model.geom_friction[lfoot, 0])
    assert masses[1] == pytest.approx(1.1 * total) and masses[2] == pytest.approx(total - 0.3)
    assert np.allclose(batch.expanded("actuator_gainprm")[3, :, 0], 0.8 * model.actuator_gainprm[:, 0])
    assert np.allclose(batch.expanded("actuator_gainprm")[4, :, 0], 21.1)  # HULKs' identified NAO V6 servo
    assert np.allclose(batch.expanded("dof_damping")[4, robot.LEG_QVEL_START:], 1.084)
    assert np.allclose(batch.expanded("dof_armature")[4, robot.LEG_QVEL_START:], 0.045)
    assert np.allclose(batch.expanded("dof_frictionloss")[4, robot.LEG_QVEL_START:], 0.03)
    g = batch.expanded("opt.gravity")[5]
    assert np.degrees(np.arctan2(-g[0], -g[2])) == pytest.approx(3.0) and np.linalg.norm(g) == pytest.approx(9.81)


def test_push_schedule_follows_the_seed_and_the_axis():
    cond = rb.select_conditions(["push_15N_lateral"])[0]
    dt, start, n = 0.002, 250, 250 + int(round(31 / 0.002))
    a = rb._push_schedule(cond, 1, dt, start, n, GAIT_PERIOD, 0.0)
    b = rb._push_schedule(cond, 2, dt, start, n, GAIT_PERIOD, 0.0)
    on = np.linalg.norm(a, axis=1) > 0
    assert not np.array_equal(a, b)  # the seed moves the pushes
    assert np.allclose(np.linalg.norm(a[on], axis=1), 15.0) and np.all(a[on, 0] == 0)  # lateral: along y
    pushes = np.flatnonzero(np.diff(on.astype(int)) == 1)
    assert len(pushes) == 3 and np.all(np.diff(pushes) <= 2 * rb.PUSH_EVERY_CYCLES * GAIT_PERIOD / dt)
    assert on.sum() == 3 * round(rb.PUSH_DURATION / dt)


def test_push_start_times_lie_one_in_each_push_window_and_refuse_a_condition_without_pushes():
    t = rb.push_start_times("push_25N_lateral", 15003, "straight", n_cycles=12)
    # one push per PUSH_EVERY_CYCLES cycles, each at a random phase of the window's first cycle
    windows = np.floor((t - t[0]) / (rb.PUSH_EVERY_CYCLES * GAIT_PERIOD) + 0.5)
    assert np.array_equal(windows, np.arange(t.size)) and t.size == 4
    assert np.all(np.diff(t) > 0) and np.all(np.diff(t) < (rb.PUSH_EVERY_CYCLES + 1) * GAIT_PERIOD)
    assert not np.array_equal(t, rb.push_start_times("push_25N_lateral", 15004, "straight", n_cycles=12))
    with pytest.raises(ValueError, match="'nominal' has no pushes"):
        rb.push_start_times("nominal", 15003, "straight")


def test_uneven_floor_bumps_stay_within_the_amplitude_and_the_start_is_flat():
    import mujoco

    model = rb._spec(uneven_seed=7).compile()
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    heights = model.hfield_data * model.hfield_size[0, 2] + model.geom_pos[model.geom(robot.FLOOR_GEOM).id, 2]
    assert heights.min() >= -rb.BUMP_AMPLITUDE - 1e-12 and heights.max() <= rb.BUMP_AMPLITUDE + 1e-12
    assert heights.max() - heights.min() > 1.5 * rb.BUMP_AMPLITUDE
    from nao_cpg_env.envs import rollout

    low = rollout._Probes(model).channels(data.sensordata[None, None])[0]
    assert np.all(np.abs(low) < 1e-3)  # feet start on the flat patch at z = 0


def test_a_diverging_condition_is_recorded_as_diverged_and_the_rest_goes_on(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working folder
    blowup = rb.Condition("nan_gravity", "a non-finite gravity: the physics diverges at the first step",
                          slope_deg=float("nan"))
    gait, genome = rb.load_controller(asset_path("genomes", "straight.json"))
    p = rb.run_robustness(genome, gait, conditions=["nominal", blowup], seeds=rb.MIN_SEEDS, n_cycles=1)
    nominal, bad = p["conditions"]
    assert bad["diverged"] == rb.MIN_SEEDS and bad["fell"] == 0 and np.isnan(bad["success"])
    assert nominal["walked"] + nominal["fell"] == rb.MIN_SEEDS and nominal["diverged"] == 0
    assert all(r["failure"] for r in p["runs"] if r["outcome"] == "diverged")


def test_controller_files_of_the_wrong_kind_or_gait_are_one_line_errors(tmp_path):
    with pytest.raises(ValueError, match="not a 'straight' one"):
        rb.load_controller(asset_path("genomes", "circular.json"), "straight")
    data = json.loads(asset_path("genomes", "circular.json").read_text())
    data.pop("gait")
    (tmp_path / "nogait.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match="not a 'straight' genome"):
        rb.load_controller(tmp_path / "nogait.json", "straight")
    (tmp_path / "policy.zip").write_bytes(b"PK")
    with pytest.raises(ValueError, match="residual policy"):
        rb.load_controller(tmp_path / "policy.zip")
    (tmp_path / "other.json").write_text('{"rewards": [1, 2]}')
    with pytest.raises(ValueError, match="not a genome file"):
        rb.load_controller(tmp_path / "other.json")
    with pytest.raises(ValueError, match="seeds must be an integer >= 4"):
        rb.run_robustness(np.zeros(3), "straight", seeds=3)


def test_robustness_command_writes_table_figure_and_json_and_refuses_bad_input(tmp_path, capsys):
    from optimizers.commands import main

    out = tmp_path / "rb"
    args = ["robustness", "--controller", str(asset_path("genomes", "straight.json")), "--out", str(out),
            "--conditions", "nominal", "--seeds", "4", "--cycles", "1", "--quiet"]
    assert main(args) == 0
    payload = json.loads((out / "robustness.json").read_text())
    assert payload["version"] == rb.ROBUSTNESS_VERSION and payload["conditions"][0]["runs"] == 4
    assert (out / "robustness.png").stat().st_size > 0 and "| nominal |" in (out / "robustness.md").read_text()
    assert main(args) == 2 and "exists" in capsys.readouterr().err  # no silent overwrite
    assert main(args[:5] + ["--conditions", "nope", "--force"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown robustness condition 'nope'" in err[0]
    assert main(args + ["--force", "--gait", "circular"]) == 2
    assert "not a 'circular' one" in capsys.readouterr().err


def test_gait_quality_cost_is_zero_inside_the_targets_and_grows_outside():
    good = {"forward_per_cycle": 0.04, "lateral_drift_per_metre": 0.0, "clearance_min_mm_left": 20.0,
            "clearance_min_mm_right": 16.0, "slip_mm_per_cycle_left": 1.0, "slip_mm_per_cycle_right": 0.0,
            "torque_saturation_max": 0.0}
    assert rb.gait_quality_cost(good, "straight") == 0.0
    low_clearance = {**good, "clearance_min_mm_right": 7.5}  # half the 15 mm target: cost 0.5
    assert rb.gait_quality_cost(low_clearance, "straight") == pytest.approx(0.5)
    assert rb.gait_quality_cost({**good, "lateral_drift_per_metre": float("inf")}, "straight") == rb.TARGET_COST_CAP
    info = {k: v for k, v in good.items() if k != "forward_per_cycle"} | {"forward_distance": 0.16}
    assert rb.gait_quality_cost(info, "straight", n_cycles=4) == 0.0
    with pytest.raises(ValueError, match="no 'yaw_per_step'"):
        rb.gait_quality_cost(good, "circular")


def test_physics_stage_cost_adds_the_weighted_gait_quality_cost():
    from nao_cpg_env.networks import paper_genome, paper_network
    from nao_cpg_env.population import evaluate_population
    from optimizers.protocol import WalkObjective

    net = paper_network("straight")
    genome = np.clip(paper_genome("straight"), net.lower, net.upper)
    genes = np.arange(net.n_genes)
    plain = WalkObjective(net, "straight", genes, genome, fit_weight=0.0, n_cycles=1, quality_weight=0.0)
    scored = WalkObjective(net, "straight", genes, genome, fit_weight=0.0, n_cycles=1, quality_weight=0.5)
    info = evaluate_population(genome[None], "straight", n_cycles=1, fit_cost_weight=0.0)[0]
    diff = scored(genome[None])[0] - plain(genome[None])[0]
    assert diff == pytest.approx(0.5 * rb.gait_quality_cost(info, "straight", 1), rel=1e-9)


def test_nao_cpg_help_lists_the_robustness_command(capsys):
    from optimizers.commands import main

    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0 and "robustness" in capsys.readouterr().out


def test_cycle_chord_of_a_known_arc():
    """Torso on a circle of radius R turning dpsi per cycle: successive cycle starts lie 2 R sin(dpsi / 2) apart."""
    dt, radius, per_cycle = 0.002, 0.1, -0.698
    t = dt * np.arange(int(round(4 * GAIT_PERIOD / dt)) + 1)
    psi = per_cycle * t / GAIT_PERIOD
    pos = np.column_stack([-radius * np.sin(psi), -radius + radius * np.cos(psi), np.full(t.size, 0.3)])
    assert walking.cycle_chord_per_cycle(pos, dt) == pytest.approx(2 * radius * np.sin(abs(per_cycle) / 2), rel=1e-9)
    assert walking.cycle_chord_per_cycle(pos[:100], dt) == 0.0


def test_channel_swap_blends_on_the_cpgs_clock_and_names_bad_input():
    from nao_cpg_env.bench.channel_swap import SwappedChannelsEvaluator, swap_sets

    with pytest.raises(ValueError, match="LHipYaw"):
        SwappedChannelsEvaluator("circular", ["LHipYaw"], n_cycles=1)
    with pytest.raises(ValueError, match="weight"):
        SwappedChannelsEvaluator("circular", ["LHipRoll"], weight=1.5, n_cycles=1)
    with pytest.raises(ValueError, match="harmonics"):
        SwappedChannelsEvaluator("circular", ["LHipRoll"], harmonics=0, n_cycles=1)
    from nao_cpg_env.controller_file import read_controller
    from nao_cpg_env.paths import asset_path

    genome = read_controller(asset_path("genomes", "circular.json")).genome
    ends = [SwappedChannelsEvaluator("circular", CPG_JOINTS, weight=w, n_cycles=1) for w in (0.0, 0.5, 1.0)]
    y = ends[0].net.simulate(genome[None], duration=20.0, dt=ends[0].cpg_dt)
    none, half, full = (ev.swapped(y) for ev in ends)
    np.testing.assert_array_equal(none, y)  # weight 0: the CPG's own angles
    np.testing.assert_allclose(half, 0.5 * (none + full), rtol=0, atol=1e-12)  # a blend on one clock
    ref = ends[2].reference_at_phase(y)
    np.testing.assert_array_equal(full, ref)  # weight 1: the reference at the CPG's phase
    one = SwappedChannelsEvaluator("circular", CPG_JOINTS, harmonics=1, n_cycles=1).swapped(y)
    cycle = one[0, -300:] - one[0, -300:].mean(axis=0)  # the last 3 s: one sine per joint, mean removed
    spectrum = np.abs(np.fft.rfft(cycle, axis=0))
    assert np.all(spectrum[2:].max(axis=0) < 0.05 * spectrum[1])  # nothing above the first harmonic
    assert np.all(np.abs(ref) <= np.abs(ends[2].reference.cycle).max(axis=0) + 1e-12)
    sets = swap_sets()
    assert len(sets) == 2 + 2 * len(CPG_JOINTS) and all(len(v) == 7 for k, v in sets.items() if k.startswith("all but"))


def test_pivot_breakdown_splits_a_known_turn_by_support_and_load_share():
    """Per 3 s cycle the left foot turns 0.1 rad in double support carrying 20 % of the load, 0.04 rad in
    double support carrying 60 %, and 0.3 rad in the air (not a pivot); the right foot turns 0.05 rad alone on
    the floor. The split must give exactly those, and the pivots the walking metrics' own."""
    from nao_cpg_env.bench.pivot_breakdown import SHARE_BANDS, pivot_breakdown
    from nao_cpg_env.envs.walking import gait_figures

    dt, per, n_cycles = 0.01, 300, 4
    force, rate = np.zeros((per, 2)), np.zeros((per, 2))
    force[0:100] = (12.0, 48.0)  # double support, left share 0.2
    rate[0:100, 0] = 0.1 / 100
    force[100:150] = (30.0, 20.0)  # double support, left share 0.6
    rate[100:150, 0] = 0.04 / 50
    force[150:220] = (0.0, 50.0)  # left swing: turns in the air
    rate[150:220, 0] = 0.3 / 70
    rate[150:220, 1] = 0.05 / 70  # the right foot turns alone on the floor
    force[220:] = (25.0, 25.0)
    force, rate = np.tile(force, (n_cycles, 1)), np.tile(rate, (n_cycles, 1))
    yaw = np.vstack([np.zeros((1, 2)), np.cumsum(rate, axis=0)])[:-1]
    yaw = np.angle(np.exp(1j * yaw))  # wrapped, as sensors give it
    b = pivot_breakdown(yaw, force, dt)
    left, right = b["left"], b["right"]
    assert left["double_support"] == pytest.approx(0.14, abs=2e-3) and left["single_support"] == pytest.approx(0.0, abs=1e-9)
    share = dict(zip(SHARE_BANDS, left["by_share"]))
    assert share[0.25] == pytest.approx(0.1, abs=2e-3) and share[0.75] == pytest.approx(0.04, abs=2e-3)
    assert share[0.5] == pytest.approx(0.0, abs=1e-9) and share[1.0] == pytest.approx(0.0, abs=1e-9)
    assert right["single_support"] == pytest.approx(0.05, abs=2e-3) and right["double_support"] == pytest.approx(0.0, abs=1e-9)
    assert sum(left["by_share"]) == pytest.approx(left["loaded_turn"], abs=1e-12)
    figures = gait_figures(np.zeros((yaw.shape[0], 2)), np.zeros((yaw.shape[0], 2, 2)), yaw, force,
                           np.zeros(yaw.shape[0]), dt)
    assert (left["stance_pivot"], right["stance_pivot"]) == pytest.approx(figures.stance_pivot, abs=1e-12)
    hip_rate = np.zeros(per)
    hip_rate[0:100], hip_rate[150:220] = 0.2 / 100, -0.5 / 70  # in double support, in the left swing
    hip = np.cumsum(np.r_[0.0, np.tile(hip_rate, n_cycles)])[:-1]
    motion = pivot_breakdown(yaw, force, dt, hip_yaw=hip)["hip_yaw_motion"]
    assert motion == pytest.approx({"double_support": 0.2, "single_support": 0.5}, abs=1e-9)
    with pytest.raises(ValueError, match="foot_yaw"):
        pivot_breakdown(yaw[:, :1], force, dt)
    with pytest.raises(ValueError, match="hip_yaw"):
        pivot_breakdown(yaw, force, dt, hip_yaw=hip[:-1])


def test_pivot_breakdown_walk_is_the_evaluators_walk():
    """The bench's plain mj_step loop, nothing held, gives the stance pivots the evaluator's batched rollout gives."""
    from nao_cpg_env.bench.pivot_breakdown import held_yaw_walk, pivot_breakdown
    from nao_cpg_env.controller_file import read_controller
    from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
    from nao_cpg_env.paths import asset_path

    genome = read_controller(asset_path("genomes", "circular.json")).genome
    walk = held_yaw_walk(genome, "circular", 2, hold=False)
    b = pivot_breakdown(walk["foot_yaw"], walk["foot_force"], walk["dt"])
    info = GenomeWalkEvaluator("circular", n_cycles=2).evaluate(genome[None])[0]
    assert b["left"]["stance_pivot"] == pytest.approx(info["stance_pivot_left"], abs=1e-9)
    assert b["right"]["stance_pivot"] == pytest.approx(info["stance_pivot_right"], abs=1e-9)


def test_cycle_chord_does_not_depend_on_where_the_window_opens():
    """A torso on a circle whose distance from the centre sways once a cycle, R0 + a cos(2 pi t / T): the chord cut
    at phase phi is 2 (R0 + a cos 2 pi phi) sin(dpsi / 2); averaged over every start it is 2 R0 sin(dpsi / 2), for a
    window opening at any phase."""
    from nao_cpg_env.bench.path_figure import chords_at_phases

    dt, r0, sway, per_cycle = 0.002, 0.06, 0.03, -0.69
    per = int(round(GAIT_PERIOD / dt))
    t = dt * np.arange(8 * per)
    psi = per_cycle * t / GAIT_PERIOD
    r = r0 + sway * np.cos(2 * np.pi * t / GAIT_PERIOD)
    pos = np.column_stack([r * np.cos(psi), r * np.sin(psi), np.full(t.size, 0.3)])
    expected = 2 * r0 * np.sin(abs(per_cycle) / 2)
    for opens in (0, per // 4, per // 3, per // 2):
        window = pos[opens:opens + 6 * per]  # five whole periods of starts
        assert walking.cycle_chord_per_cycle(window, dt) == pytest.approx(expected, rel=1e-9)
    phases = np.arange(10) / 10
    chords = chords_at_phases(pos, np.mod(t / GAIT_PERIOD, 1.0), phases)
    cut = 2 * (r0 + sway * np.cos(2 * np.pi * phases)) * np.sin(abs(per_cycle) / 2)
    np.testing.assert_allclose(chords, cut, rtol=2e-3)  # within a sample of the phase
    assert chords.max() / chords.min() > 2  # cut at one phase, the same walk reads as another circle
    assert walking.cycle_chord_per_cycle(pos[: 6 * per + 1], dt) == pytest.approx(expected, rel=1e-9)  # whole periods kept


def _blow_up(genome):
    """``genome`` with strong mutual excitation and a fast knee, inside the bounds: its CPG diverges."""
    from nao_cpg_env.networks import paper_network

    net = paper_network("straight")
    g = np.where(np.array(net.gene_kinds) == "inhibition", -12.0, genome)
    g[net.gene_index("lkp.tau1")] = 0.05
    return np.clip(g, net.lower, net.upper)


def test_a_population_walks_each_member_on_the_same_seeds_and_a_diverging_member_alone_fails(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    gait, genome = rb.load_controller(asset_path("genomes", "straight.json"))
    conds = ["nominal", "kp_-20%", "push_15N_sagittal", "delay_10ms"]
    pop = np.stack([genome, _blow_up(genome), genome])
    a, bad, b = rb.run_population(pop, gait, conditions=conds, seeds=2, min_seeds=1, n_cycles=1)
    assert [p["member"] for p in (a, bad, b)] == [0, 1, 2]
    assert a["conditions"] == b["conditions"] and a["runs"] == b["runs"] and a["overall"] == b["overall"]
    assert a["overall"]["runs"] == 8 and a["overall"]["diverged"] == 0 and np.isfinite(a["overall"]["gait_quality_cost"])
    assert bad["cannot_walk"] and bad["overall"]["diverged"] == 8 and bad["overall"]["walked"] == 0
    assert bad["overall"]["gait_quality_cost"] == np.inf and all("CPG diverges" in r["failure"] for r in bad["runs"])
    # the one-genome front gives the member's payload (and refuses a genome that cannot walk)
    alone = rb.run_robustness(genome, gait, conditions=conds[:2], seeds=rb.MIN_SEEDS, n_cycles=1)
    first = rb.run_population(np.stack([_blow_up(genome), genome]), gait, conditions=conds[:2], seeds=rb.MIN_SEEDS,
                              n_cycles=1)[1]
    assert alone["conditions"] == first["conditions"] and alone["runs"] == first["runs"]
    assert alone["overall"]["gait_quality_cost"] == pytest.approx(
        np.mean([rb.gait_quality_cost(c["figures"], gait) for c in alone["conditions"]]))
    with pytest.raises(ValueError, match="CPG diverges"):
        rb.run_robustness(_blow_up(genome), gait, conditions=["nominal"], seeds=rb.MIN_SEEDS, n_cycles=1)
    with pytest.raises(ValueError, match="seeds must be an integer >= 1"):
        rb.run_population(pop, gait, seeds=0, min_seeds=1)


def _search_payload(gait, runs, n_cycles=2):
    return {"settings": {"gait": gait, "n_cycles": n_cycles}, "runs": runs}


def test_search_cost_is_the_mean_gait_quality_cost_plus_the_fall_cost():
    from nao_cpg_env.envs.evaluation import TRANSITION_TIME

    walk_time = TRANSITION_TIME + 2 * GAIT_PERIOD
    good = {"forward_per_cycle": 0.04, "lateral_drift_per_metre": 0.0, "clearance_min_mm_left": 20.0,
            "clearance_min_mm_right": 16.0, "slip_mm_per_cycle_left": 1.0, "slip_mm_per_cycle_right": 0.0,
            "torque_saturation_max": 0.0, "time_walked": walk_time}
    shuffle = {**good, "clearance_min_mm_right": 7.5}  # half the clearance target: cost 0.5
    fell = {**good, "time_walked": walk_time / 4}  # fell a quarter of the way in
    runs = [{"outcome": "walked", "figures": good}, {"outcome": "walked", "figures": shuffle},
            {"outcome": "fell", "figures": fell}]
    expected = (0.0 + 0.5 + rb.FALL_COST * (1 + 0.75)) / 3
    assert rb.search_cost(_search_payload("straight", runs)) == pytest.approx(expected)
    most = len(rb.WALKER_TARGETS["straight"]) * rb.TARGET_COST_CAP
    worst = 2 * most + 2 * rb.FALL_COST
    assert rb.search_cost(_search_payload("straight", [{"outcome": "diverged"}])) == worst
    # progress is a constraint: a walk at half the band's lower edge pays half of every target's cap
    half = {**good, "forward_per_cycle": 0.5 * rb.WALKER_TARGETS["straight"]["forward_per_cycle"][0]}
    cost = rb.search_cost(_search_payload("straight", [{"outcome": "walked", "figures": half}]))
    assert cost == pytest.approx(rb.gait_quality_cost(half, "straight") + 0.5 * most)
    # the circular gait: the turn toward zero (or the wrong way) and a short path fall short
    lo, hi = rb.WALKER_TARGETS["circular"]["yaw_per_step"]
    chord = rb.WALKER_TARGETS["circular"]["cycle_chord_per_cycle"][0]
    assert rb.progress_shortfall({"yaw_per_step": hi, "cycle_chord_per_cycle": chord}, "circular") == 0.0
    assert rb.progress_shortfall({"yaw_per_step": 0.1, "cycle_chord_per_cycle": chord / 2}, "circular") == 0.75
    assert set(rb.SEARCH_CONDITIONS) <= set(rb.CONDITION_NAMES)
    # the search seeds stay clear of the benchmark's, even at the seed count that separates 80 % from 95 %
    search = set(range(rb.SEARCH_BASE_SEED, rb.SEARCH_BASE_SEED + rb.SEARCH_SEEDS))
    assert not search & set(range(rb.BASE_SEED, rb.BASE_SEED + rb.seeds_to_separate()))


def test_improving_cost_ranks_any_candidate_worse_on_a_term_behind_every_candidate_that_is_not():
    ref = {"clearance_min_mm_left": 0.5, "lateral_drift_per_metre": 5.0, rb.WALK_TERM: 1.0}
    better = {"clearance_min_mm_left": 0.4, "lateral_drift_per_metre": 4.0, rb.WALK_TERM: 1.0}
    # a far lower plain sum, bought with a little clearance: ranked behind the reference itself
    trade = {"clearance_min_mm_left": 0.6, "lateral_drift_per_metre": 0.0, rb.WALK_TERM: 0.0}
    assert rb.improving_cost(better, ref) == pytest.approx(5.4)
    assert rb.improving_cost(ref, ref) == pytest.approx(6.5)
    assert rb.improving_cost(trade, ref) == pytest.approx(6.5 + 0.1)
    assert rb.improving_cost(better, ref) < rb.improving_cost(ref, ref) < rb.improving_cost(trade, ref)
    assert sum(trade.values()) < sum(better.values())  # what the plain search cost would have chosen
    worse_twice = {**trade, rb.WALK_TERM: 1.5}
    assert rb.improving_cost(worse_twice, ref) > rb.improving_cost(trade, ref)
    # a tolerance (in the targets' scale units) forgives that much on each term, and no more
    assert rb.improving_cost(trade, ref, tolerance=0.1) == pytest.approx(sum(trade.values()))
    assert rb.improving_cost(trade, ref, tolerance=0.05) == pytest.approx(6.5 + 3 * 0.05 + 0.05)
    assert rb.improving_cost(trade, ref, tolerance=0.05) > max(sum(t.values()) for t in (trade, better, ref))
    with pytest.raises(ValueError, match="terms"):
        rb.improving_cost({"walk": 0.0}, ref)
    with pytest.raises(ValueError, match="tolerance"):
        rb.improving_cost(ref, ref, tolerance=-0.1)
    # the cost within the constraints may be another figure; behind on a term, the ceiling plus the excess
    assert rb.improving_cost(better, ref, cost=3.0, ceiling=100.0) == 3.0
    assert rb.improving_cost(trade, ref, cost=3.0, ceiling=100.0) == pytest.approx(100.1)
    # the terms add up to the search cost, one per walker target and one for progress and falls
    runs = [{"outcome": "diverged", "condition": "kp_-20%"}]
    terms = rb.search_terms(_search_payload("straight", runs))
    assert set(terms) == set(rb.WALKER_TARGETS["straight"]) | {rb.WALK_TERM}
    assert sum(terms.values()) == pytest.approx(rb.search_cost(_search_payload("straight", runs)))
    assert sum(terms.values()) == rb.worst_search_cost("straight")
    with pytest.raises(ValueError, match="no run of the condition"):
        rb.search_terms(_search_payload("straight", runs), conditions=[rb.TARGET_CONDITION])


def test_improving_walk_objective_holds_the_reference_walker_and_the_command_records_where_it_stands(
        monkeypatch, tmp_path, capsys):
    monkeypatch.chdir(tmp_path)
    from nao_cpg_env.networks import paper_network
    from optimizers.protocol import ImprovingWalkObjective, walk_objective

    net = paper_network("straight")
    _, genome = rb.load_controller(asset_path("genomes", "straight.json"))
    genes = np.arange(net.n_genes)
    conds = ["nominal"]
    plain = walk_objective("robust", net, "straight", genes, genome, 0.0)
    plain.conditions, plain.n_cycles = tuple(conds), 1
    walk = ImprovingWalkObjective(net, "straight", genes, genome, fit_weight=0.0, n_cycles=1, conditions=conds)
    costs = walk(np.stack([genome, _blow_up(genome)]))
    # the start genome is its own reference: its plain search cost; a diverging one is behind on every term
    assert costs[0] == pytest.approx(plain(genome[None])[0])
    assert costs[1] > costs[0]
    against = ImprovingWalkObjective(net, "straight", genes, genome, fit_weight=0.0, n_cycles=1, conditions=conds,
                                     reference=_blow_up(genome))
    assert against(genome[None])[0] == pytest.approx(costs[0])  # ahead of a diverging reference on every term
    # fit+walk: the fit error is a term too, the reference's its own (not the start genome's)
    fitted = ImprovingWalkObjective(net, "straight", genes, genome, fit_weight=1.0, n_cycles=1, conditions=conds,
                                    reference=_blow_up(genome))
    assert fitted.reference_terms["fit"] == 10.0 and fitted.terms(genome[None])[0]["fit"] < 1.0
    # the targets are held on the nominal runs: a subset without them is refused
    with pytest.raises(ValueError, match="checks the walker targets on 'nominal'"):
        ImprovingWalkObjective(net, "straight", genes, genome, fit_weight=0.0, conditions=["kp_-20%"])
    with pytest.raises(ValueError, match="reference walker has 3 genes"):
        ImprovingWalkObjective(net, "straight", genes, genome, fit_weight=0.0, reference=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="for the 'improve' walk objective"):
        walk_objective("robust", net, "straight", genes, genome, 0.0, reference=genome)
    with pytest.raises(ValueError, match="tolerance must be"):
        walk_objective("improve", net, "straight", genes, genome, 0.0, tolerance=float("nan"))

    monkeypatch.setattr(rb, "SEARCH_CYCLES", 1)
    monkeypatch.setattr(rb, "SEARCH_CONDITIONS", ("nominal",))
    from optimizers.commands import main

    args = ["walk-search", "--gait", "straight", "--evaluations", "2", "--optimizer", "random", "--set", "batch=2",
            "--set", "spread=0.2", "--gene-kinds", "external", "--objective", "improve", "--out", str(tmp_path / "wi"),
            "--no-progress"]
    assert main(args) == 0
    stage = json.loads((tmp_path / "wi" / "result.json").read_text())["walk_stage"]
    assert stage["objective"] == "improve" and stage["against"] == "shipped straight"
    assert set(stage["reference_terms"]) == set(stage["best_terms"]) == set(rb.WALKER_TARGETS["straight"]) | {"walk"}
    assert stage["behind_reference_on"] == sorted(k for k, v in stage["best_terms"].items()
                                                  if v > stage["reference_terms"][k])
    assert main(args + ["--finish"]) == 0
    capsys.readouterr()
    assert main(args + ["--finish", "--tolerance", "0.1"]) == 2  # the checkpoint was made without it
    assert "another reference walker" in capsys.readouterr().err
    assert main(args[:-3] + ["--objective", "robust", "--against", str(asset_path("genomes", "straight.json")),
                             "--out", str(tmp_path / "wr")]) == 2
    assert "--against" in capsys.readouterr().err


def test_robust_walk_objective_scores_the_search_subset_and_adds_the_env_fit_error(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    from nao_cpg_env.networks import paper_network
    from nao_cpg_env.population import evaluate_population
    from optimizers.protocol import RobustWalkObjective, walk_objective

    net = paper_network("straight")
    _, genome = rb.load_controller(asset_path("genomes", "straight.json"))
    genes = np.arange(net.n_genes)
    walk = RobustWalkObjective(net, "straight", genes, genome, fit_weight=0.0, n_cycles=1, conditions=["nominal", "kp_-20%"])
    both = RobustWalkObjective(net, "straight", genes, genome, fit_weight=1.0, n_cycles=1, conditions=["nominal", "kp_-20%"])
    values = np.stack([genome, _blow_up(genome)])
    costs = walk(values)
    payloads = rb.run_population(values, "straight", conditions=["nominal", "kp_-20%"], seeds=rb.SEARCH_SEEDS,
                                 base_seed=rb.SEARCH_BASE_SEED, n_cycles=1, min_seeds=1)
    assert costs.tolist() == [rb.search_cost(p) for p in payloads]
    assert costs[1] > costs[0]  # the diverging genome costs the most
    fit_error = evaluate_population(genome[None], "straight", n_cycles=1)[0]["fit_error"]
    assert both(genome[None])[0] - costs[0] == pytest.approx(min(fit_error, 10.0), rel=1e-9)
    assert isinstance(walk_objective("robust", net, "straight", genes, genome, 0.0), RobustWalkObjective)
    with pytest.raises(ValueError, match="walk objective"):
        walk_objective("sideways", net, "straight", genes, genome, 0.0)


def test_walk_search_command_keeps_the_start_unless_beaten_and_refuses_bad_kinds(monkeypatch, tmp_path, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(rb, "SEARCH_CYCLES", 1)
    monkeypatch.setattr(rb, "SEARCH_CONDITIONS", ("nominal",))
    from optimizers.commands import main

    args = ["walk-search", "--gait", "straight", "--evaluations", "4", "--optimizer", "random", "--set", "batch=2",
            "--set", "spread=0.2", "--gene-kinds", "external", "--out", str(tmp_path / "ws"), "--no-progress"]
    assert main(args) == 0
    result = json.loads((tmp_path / "ws" / "result.json").read_text())
    # --finish keeps the checkpoint's best: after the last batch's checkpoint, the finished run's result
    assert main(args + ["--finish"]) == 0
    finished = json.loads((tmp_path / "ws" / "result.json").read_text())
    assert finished["genome"] == result["genome"] and finished["walk_stage"]["stopped_early"]
    assert finished["walk_stage"]["best_cost"] == result["walk_stage"]["best_cost"]
    _, start = rb.load_controller(asset_path("genomes", "straight.json"))
    _, found = rb.load_controller(tmp_path / "ws" / "result.json")
    stage = result["walk_stage"]
    assert stage["objective"] == "robust" and stage["evaluations"] == 4
    from nao_cpg_env.networks import paper_network

    kinds = np.array(paper_network("straight").gene_kinds)
    assert np.array_equal(found[kinds != "external"], start[kinds != "external"])  # only the kinds asked for move
    if stage["improved"]:
        assert stage["best_cost"] < stage["cost_of_fit_optimum"]
    else:
        assert np.array_equal(found, start)
    capsys.readouterr()
    assert main(args[:-3] + ["--gene-kinds", "tonic", "--out", str(tmp_path / "ws2")]) == 2
    assert "known kinds are" in capsys.readouterr().err
    assert main(args[:-3] + ["--out", str(tmp_path / "ws3"), "--finish"]) == 2
    assert "needs the search's checkpoint" in capsys.readouterr().err


def test_walk_search_under_feedback_walks_closed_loop_and_writes_the_controller(monkeypatch, tmp_path, capsys):
    monkeypatch.chdir(tmp_path)
    import dataclasses

    from nao_cpg_env.controller_file import read_controller
    from nao_cpg_env.networks import paper_network
    from optimizers.protocol import RobustWalkObjective

    net = paper_network("straight")
    steer = read_controller(asset_path("genomes", "straight_steer.json"))
    genes = np.arange(net.n_genes)
    conds = ["nominal", "push_10N_sagittal"]
    values = np.stack([steer.genome, _blow_up(steer.genome)])
    # zero gains are the open loop bit for bit, so the closed-loop costs are the open-loop ones
    zero = dataclasses.replace(steer, gains=np.zeros_like(steer.gains))
    open_loop = RobustWalkObjective(net, "straight", genes, steer.genome, 0.0, n_cycles=2, conditions=conds)
    closed = RobustWalkObjective(net, "straight", genes, steer.genome, 0.0, n_cycles=2, conditions=conds, feedback=zero)
    assert closed(values).tolist() == open_loop(values).tolist()
    # with its gains every candidate walks under the controller: the costs are those of its benchmark runs
    fed = RobustWalkObjective(net, "straight", genes, steer.genome, 0.0, n_cycles=2, conditions=conds, feedback=steer)
    payload = rb.run_population(rb.ControllerControls(steer), "straight", conditions=conds, seeds=rb.SEARCH_SEEDS,
                                base_seed=rb.SEARCH_BASE_SEED, n_cycles=2, members=1, min_seeds=1)[0]
    assert fed(steer.genome[None])[0] == rb.search_cost(payload)
    with pytest.raises(ValueError, match="circular gait, the search for straight"):
        RobustWalkObjective(net, "straight", genes, steer.genome, 0.0,
                            feedback=read_controller(asset_path("genomes", "circular_steer.json")))
    from optimizers.protocol import walk_objective

    wider = walk_objective("improve", net, "straight", genes, steer.genome, 0.0, subset_seeds=3, subset_cycles=7,
                           subset_conditions=["nominal", "identified_servos"])
    assert (wider.seeds, wider.n_cycles, wider.conditions) == (3, 7, ("nominal", "identified_servos"))
    with pytest.raises(ValueError, match="subset_seeds must be a whole number"):
        walk_objective("robust", net, "straight", genes, steer.genome, 0.0, subset_seeds=0)
    with pytest.raises(ValueError, match="'robust' and 'improve'"):
        walk_objective("nominal", net, "straight", genes, steer.genome, 0.0, subset_cycles=2)

    monkeypatch.setattr(rb, "SEARCH_CYCLES", 1)
    monkeypatch.setattr(rb, "SEARCH_CONDITIONS", ("nominal",))
    from optimizers.commands import main

    args = ["walk-search", "--gait", "straight", "--evaluations", "2", "--optimizer", "random", "--set", "batch=2",
            "--set", "spread=0.2", "--gene-kinds", "external", "--objective", "improve", "--controller",
            str(asset_path("genomes", "straight_steer.json")), "--out", str(tmp_path / "wf"), "--no-progress"]
    assert main(args) == 0
    written = read_controller(tmp_path / "wf" / "controller.json")
    _, found = rb.load_controller(tmp_path / "wf" / "result.json")
    assert written.kinds == steer.kinds and np.array_equal(written.gains, steer.gains)
    assert np.array_equal(written.genome, found)
    stage = json.loads((tmp_path / "wf" / "result.json").read_text())["walk_stage"]
    assert stage["feedback"]["gains"] == dict(zip(steer.gain_names, map(float, steer.gains)))
    capsys.readouterr()
    for extra, message in ((["--genome", str(asset_path("genomes", "straight.json"))], "not both"),
                           (["--objective", "nominal"], "robust or improve"),
                           (["--controller", str(asset_path("genomes", "straight.json"))], "has no feedback"),
                           (["--controller", str(asset_path("genomes", "circular_steer.json"))], "circular"),
                           (["--subset-conditions", "nominal,moonwalk"], "moonwalk")):
        assert main(args[:-3] + extra + ["--out", str(tmp_path / "bad"), "--no-progress"]) == 2
        assert message in capsys.readouterr().err


def test_walking_table_puts_genomes_on_the_benchmark_and_calls_a_difference_only_for_disjoint_intervals(tmp_path,
                                                                                                       monkeypatch):
    monkeypatch.chdir(tmp_path)
    from optimizers import walking_table as wt

    _, genome = rb.load_controller(asset_path("genomes", "straight.json"))
    entries = {"shipped": wt.WalkEntry(genome=genome), "blows up": wt.WalkEntry(genome=_blow_up(genome))}
    table = wt.walking_table(entries, conditions=["nominal"], seeds=rb.MIN_SEEDS, n_cycles=1)
    rows = table["benchmark"]["rows"]
    assert rows["blows up"]["cannot_walk"] and rows["blows up"]["conditions"]["nominal"]["diverged"] == rb.MIN_SEEDS
    assert rows["shipped"]["conditions"]["nominal"]["walked"] == rb.MIN_SEEDS and "env" not in table
    md = wt.table_markdown(table)
    assert "| shipped | nominal | 1.00 [0.51, 1.00] |" in md  # Wilson 95 % of 4/4
    # differences: only disjoint intervals count
    row = lambda k, n: {"conditions": {"c": dict(zip(("success_low", "success_high"), rb.wilson_interval(k, n)))}}
    found = wt.differences({"a": row(30, 30), "b": row(20, 30), "c": row(27, 30)}, ["c"])["c"]
    assert found == [{"higher": "a", "lower": "b"}]  # 30/30 vs 27/30 and 27/30 vs 20/30 overlap
    with pytest.raises(ValueError, match="walk-seeds must be >= 4"):
        wt.table_options(3, None)


def test_a_candidate_is_better_on_the_targets_only_if_it_is_nowhere_farther_outside_a_band():
    from nao_cpg_env.bench.walker_choice import better_on_targets

    band = {"a": (0.0, 1.0), "b": (10.0, 20.0)}
    rec = lambda a, b, success=0.8: {"success": success, "targets": {
        k: {"value": v, "low": band[k][0], "high": band[k][1], "met": band[k][0] <= v <= band[k][1]}
        for k, v in (("a", a), ("b", b))}}
    assert better_on_targets(rec(2.0, 5.0), rec(1.5, 5.0))  # nearer on one, as near on the other
    assert not better_on_targets(rec(2.0, 5.0), rec(0.5, 4.0))  # trades b for a: another compromise
    assert not better_on_targets(rec(2.0, 5.0), rec(1.0, 5.0, success=0.7))  # lower success
    assert better_on_targets(rec(2.0, 5.0), rec(2.0, 5.0, success=0.9))
    assert not better_on_targets(rec(2.0, 5.0), rec(2.0, 5.0))
    assert not better_on_targets(rec(0.5, 5.0), rec(1.2, 9.0))  # a met target must stay met



def test_fit_command_selects_the_walk_objective_and_refuses_an_unknown_one():
    from optimizers.commands import _args, build_parser
    from optimizers.protocol import RunConfig

    args = build_parser().parse_args(["fit", "--fitness", "walk", "--walk-objective", "robust", "--out", "x"])
    assert _args.run_config(args, RunConfig().settings).walk_objective == "robust"
    args = build_parser().parse_args(["fit", "--fitness", "walk", "--walk-objective", "improve", "--out", "x"])
    assert _args.run_config(args, RunConfig().settings).walk_objective == "improve"
    assert RunConfig().walk_objective == "nominal"  # the physics stage as before unless asked
    with pytest.raises(ValueError, match="walk objective must be one of"):
        RunConfig(walk_objective="sideways")


def test_quaternion_figures_and_the_tally_refuse_wrong_shapes_by_name():
    # a quarter turn about z: yaw pi/2, tilt 0; a quarter turn about x: tilt pi/2
    half = np.sqrt(0.5)
    assert walking.quat_yaw([half, 0.0, 0.0, half]) == pytest.approx(np.pi / 2)
    assert walking.quat_tilt(np.array([[half, half, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])) == pytest.approx([np.pi / 2, 0.0])
    for fn in (walking.quat_yaw, walking.quat_tilt):
        with pytest.raises(ValueError, match="last axis of 4"):
            fn(np.zeros((3, 3)))
    tally = walking.ActuatorTally(2, 3, np.ones(3), np.ones(3), 0.01)
    with pytest.raises(ValueError, match="do not match"):
        tally.add([0, 1], np.zeros((2, 5, 3)), np.zeros((2, 5, 3)), np.ones((2, 4), dtype=bool))


def _paired_runs(first_walked, second_walked):
    as_runs = lambda walked: [{"condition": "c", "seed": i, "outcome": "walked" if w else "fell"} for i, w in enumerate(walked)]
    return as_runs(first_walked), as_runs(second_walked)


def test_paired_difference_counts_pairs_mirrors_and_tends_to_the_wald_interval():
    from statistics import NormalDist

    both, first_only, second_only, neither = 7000, 300, 700, 2000
    first = [1] * both + [1] * first_only + [0] * second_only + [0] * neither
    second = [1] * both + [0] * first_only + [1] * second_only + [0] * neither
    d = rb.paired_difference(*_paired_runs(first, second))
    n = len(first)
    assert (d["both"], d["first_only"], d["second_only"], d["neither"]) == (both, first_only, second_only, neither)
    assert d["difference"] == pytest.approx((second_only - first_only) / n)
    # many pairs: the large-sample interval of a paired difference, D +- z sqrt((b + c) / n^2 - (c - b)^2 / n^3)
    z = NormalDist().inv_cdf(0.975)
    half = z * np.sqrt((first_only + second_only) / n**2 - (second_only - first_only) ** 2 / n**3)
    assert d["difference_low"] == pytest.approx(d["difference"] - half, abs=2e-3)
    assert d["difference_high"] == pytest.approx(d["difference"] + half, abs=2e-3)
    swapped = rb.paired_difference(*_paired_runs(second, first))
    assert swapped["difference"] == -d["difference"]
    assert (swapped["difference_low"], swapped["difference_high"]) == pytest.approx((-d["difference_high"], -d["difference_low"]))


@pytest.mark.parametrize("first_only, second_only", [(0, 5), (3, 9), (6, 6), (1, 0)])
def test_paired_difference_mcnemar_is_the_exact_binomial_test_of_the_discordant_pairs(first_only, second_only):
    from scipy.stats import binomtest

    first = [1] * 20 + [1] * first_only + [0] * second_only + [0] * 4
    second = [1] * 20 + [0] * first_only + [1] * second_only + [0] * 4
    d = rb.paired_difference(*_paired_runs(first, second))
    assert d["mcnemar_p"] == pytest.approx(binomtest(min(first_only, second_only), first_only + second_only, 0.5).pvalue)


def test_paired_difference_covers_the_true_difference_about_95_percent_of_the_time():
    # paired walks: a shared push strength decides most outcomes, each controller adds its own luck
    rng = np.random.default_rng(0)
    p_first, p_second, n, trials, covered = 0.85, 0.9, 150, 600, 0
    for _ in range(trials):
        shared = rng.random(n)
        own = rng.random((2, n))
        first = np.where(rng.random(n) < 0.7, shared < p_first, own[0] < p_first)
        second = np.where(rng.random(n) < 0.7, shared < p_second, own[1] < p_second)
        d = rb.paired_difference(*_paired_runs(first, second))
        covered += d["difference_low"] <= p_second - p_first <= d["difference_high"]
    assert 0.92 <= covered / trials <= 0.98


def test_paired_difference_names_runs_that_do_not_pair():
    first, second = _paired_runs([1, 1, 0], [1, 0])
    with pytest.raises(ValueError, match="not paired"):
        rb.paired_difference(first, second)
    with pytest.raises(ValueError, match="appears twice"):
        rb.paired_difference(first + first[:1], second + first[2:])
