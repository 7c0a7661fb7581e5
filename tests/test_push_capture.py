"""The push capture-point analysis: its geometry against MuJoCo's frames and an analytic pendulum state."""

import math
from types import SimpleNamespace

import mujoco
import numpy as np

from nao_cpg_env import robot
from nao_cpg_env.bench.push_capture import analyse, convex_hull, signed_distance, sole_corners
from nao_cpg_env.envs.rollout import FOOT_GEOMS


def test_hull_and_signed_distance_of_a_square():
    hull = convex_hull(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.2, 0.9]]))
    assert len(hull) == 4
    assert signed_distance(np.array([0.5, 0.5]), hull) == -0.5
    assert signed_distance(np.array([1.5, 0.5]), hull) == 0.5
    assert math.isclose(signed_distance(np.array([2.0, 2.0]), hull), math.sqrt(2))


def test_sole_corners_are_the_foot_boxes_bottom_corners_in_mujocos_frame():
    model = robot.load_model()
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    data.qpos[3:7] = [math.cos(0.3), 0, 0, math.sin(0.3)]  # turn the robot 0.6 rad about z
    mujoco.mj_forward(model, data)
    for name in FOOT_GEOMS:
        g = model.geom(name)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, data.geom_xmat[g.id])
        got = sole_corners(data.geom_xpos[g.id], quat, g.size)
        h = g.size
        want = [data.geom_xpos[g.id] + data.geom_xmat[g.id].reshape(3, 3) @ [sx * h[0], sy * h[1], -h[2]]
                for sx in (-1, 1) for sy in (-1, 1)]
        assert np.allclose(got, np.array(want)[:, :2], atol=1e-12)


def test_capture_point_distance_is_the_pendulums_velocity_over_omega_beyond_the_feet():
    # one loaded square foot 0.2 m wide centred under a centre of mass at 0.25 m moving sideways at v:
    # xi is v / omega to the side of the centre, 0.1 m from the edge
    dt, n, z, v = 0.002, 400, 0.25, 0.6
    g = 9.81
    omega = math.sqrt(g / z)
    com = np.zeros((1, n, 3))
    com[0, :, 1] = v * dt * np.arange(n) - v * dt * 200  # passes y = 0 at step 200
    com[0, :, 2] = z
    feet = np.zeros((1, n, 2, 8))
    feet[0, :, 0, 3] = 1.0  # identity quaternion
    feet[0, :, 0, 2] = 0.01
    feet[0, :, 0, 7] = 100.0  # loaded; the other foot carries nothing
    push = np.zeros((1, n, 3))
    push[0, 190:200, 1] = 25.0
    ev = SimpleNamespace(dt=dt, n_steps=n, model=SimpleNamespace(opt=SimpleNamespace(gravity=np.array([0, 0, -g]))),
                         walk_start_step=0, spec=SimpleNamespace(period=3.0))
    walk = {"seeds": [0], "ev": ev, "push": push, "com": com, "feet": feet,
            "fall": np.array([-1]), "half": [np.array([0.1, 0.1, 0.01])] * 2}
    (rec,) = analyse(walk, window=0.1, fall_within=1.0)
    last = 200 + 50 - 1  # the window's last step
    assert math.isclose(rec["largest_distance_m"], com[0, last, 1] + v / omega - 0.1, rel_tol=1e-9)
    outside = np.flatnonzero(com[0, 200:last + 1, 1] + v / omega > 0.1)
    assert not rec["fell_after"] and math.isclose(rec["first_outside_s"], outside[0] * dt)
    assert rec["push_start_s"] == (190 + 1) * dt
    assert rec["direction"] == "left" and rec["support"] == "left" and math.isclose(rec["cycle_phase"], 190 * dt / 3.0)


def test_a_prepared_condition_walks_as_the_benchmark_walks_it():
    # the tool's own stepping of rb.prepare_condition's runs falls where run_population's records say
    from nao_cpg_env import robustness as rb
    from nao_cpg_env.bench.push_capture import walk_condition
    from nao_cpg_env.controller_file import read_controller
    from nao_cpg_env.paths import asset_path

    spec = read_controller(asset_path("genomes", "straight.json"))
    bench = rb.run_population(spec.genome[None], "straight", conditions=["push_25N_sagittal"], seeds=4,
                              n_cycles=3, workers=2, min_seeds=1)[0]
    walk = walk_condition(spec, "push_25N_sagittal", seeds=4, base_seed=rb.BASE_SEED, n_cycles=3, workers=2)
    assert walk["seeds"] == [r["seed"] for r in bench["runs"]]
    outcomes = [run["outcome"] for run in bench["runs"]]
    assert "fell" in outcomes and "walked" in outcomes  # both kinds of run are compared
    for run, fall in zip(bench["runs"], walk["fall"]):
        assert (run["outcome"] == "fell") == (fall >= 0)
        if fall >= 0:
            assert math.isclose(run["time_to_fall"], (fall + 1) * walk["ev"].dt)
