"""Controller files (a genome plus feedback kinds and gains) and the robustness benchmark running them
closed loop: a zero-gain controller walks the open-loop genome's runs exactly, under delays and pushes."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from nao_cpg_env import robustness as rb
from nao_cpg_env.controller_file import ControllerSpec, read_controller, write_controller
from nao_cpg_env.controllers import FEEDBACK_KIND_NAMES, FeedbackCPG, OpenLoopCPG, gain_layout
from nao_cpg_env.genomes import default_genome
from nao_cpg_env.paths import asset_path

N_ALL = len(gain_layout(FEEDBACK_KIND_NAMES)[0])


@pytest.fixture()
def genome_file(tmp_path):
    return shutil.copy(asset_path("genomes", "straight.json"), tmp_path / "straight.json")


def test_a_controller_file_round_trips_with_its_genome_by_file_and_hash(tmp_path, genome_file):
    lo, hi = np.array(gain_layout(FEEDBACK_KIND_NAMES)[1]).T
    gains = lo + (hi - lo) * np.linspace(0.1, 0.9, N_ALL)  # every gain a different value inside its bounds
    spec = ControllerSpec("straight", default_genome("straight"), FEEDBACK_KIND_NAMES, gains)
    path = write_controller(tmp_path / "c.json", spec, genome_file=genome_file)
    data = json.loads(path.read_text())
    assert data["genome_file"] == "straight.json" and "genome" not in data
    back = read_controller(path)
    assert back.kinds == FEEDBACK_KIND_NAMES and np.array_equal(back.gains, gains)
    assert np.array_equal(back.genome, spec.genome)
    made = back.make()
    assert isinstance(made, FeedbackCPG) and np.array_equal(made.gains[0], gains)
    inline = read_controller(write_controller(tmp_path / "inline.json", spec))
    assert np.array_equal(inline.genome, spec.genome) and inline.genome_file is None
    # a plain genome file is the open-loop controller
    plain = read_controller(genome_file)
    assert not plain.closed_loop and isinstance(plain.make(), OpenLoopCPG)


def test_bad_controller_files_are_named(tmp_path, genome_file):
    spec = ControllerSpec("straight", default_genome("straight"), ("load",), [0.15])
    path = write_controller(tmp_path / "c.json", spec, genome_file=genome_file)
    with pytest.raises(ValueError, match="'straight' controller, not a 'circular' one"):
        read_controller(path, "circular")
    data = json.loads(path.read_text())
    data["feedback"]["kinds"] = ["load", "phase_reset"]  # gains for one kind, kinds for two: a wrong gain count
    (tmp_path / "count.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match="1 gains .* take 4 .*missing \\['reset_strength'"):
        read_controller(tmp_path / "count.json")
    data = json.loads(path.read_text())
    data["feedback"]["gains"]["k_load"] = 9.0
    (tmp_path / "bound.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match="k_load = 9.0"):
        read_controller(tmp_path / "bound.json")
    data = json.loads(path.read_text())
    data["version"] = 99
    (tmp_path / "version.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match="version 99"):
        read_controller(tmp_path / "version.json")
    genome = json.loads(genome_file.read_text())
    genome["genome"][0] *= 1.01
    genome_file.write_text(json.dumps(genome))
    with pytest.raises(ValueError, match="has changed since the gains were made"):
        read_controller(path)
    with pytest.raises(ValueError, match="a circular genome|'circular' genome"):
        read_controller(write_controller(tmp_path / "other.json", spec, genome_file=asset_path("genomes", "circular.json")))


def test_zero_gain_feedback_in_the_benchmark_walks_the_genome_runs_exactly_with_delays_and_pushes():
    g = default_genome("straight")
    conds = ["nominal", "delay_20ms", "push_25N_sagittal"]
    kw = dict(conditions=conds, seeds=1, min_seeds=1, n_cycles=1)
    ref = rb.run_population(g[None], "straight", **kw)[0]
    spec = ControllerSpec("straight", g, FEEDBACK_KIND_NAMES, np.zeros(N_ALL))
    got = rb.run_population(rb.ControllerControls(spec), "straight", members=1, **kw)[0]
    assert got["runs"] == ref["runs"]
    # and feedback changes them (the controller is really in the loop)
    on = ControllerSpec("straight", g, ("load",), [0.15])
    moved = rb.run_population(rb.ControllerControls(on), "straight", members=1, **kw)[0]
    assert moved["runs"][0]["figures"] != ref["runs"][0]["figures"]


def test_robustness_command_runs_a_controller_file_and_refuses_the_other_gait(tmp_path, genome_file, capsys):
    from optimizers.commands import main

    spec = ControllerSpec("straight", default_genome("straight"), ("attitude",), [0.5, 0.05, 0.5, 0.05])
    path = write_controller(tmp_path / "c.json", spec, genome_file=genome_file)
    out = tmp_path / "rb"
    args = ["robustness", "--controller", str(path), "--out", str(out), "--conditions", "nominal", "--seeds", "4",
            "--cycles", "1", "--quiet", "--sensors", "nao-like"]
    assert main(args) == 0
    payload = json.loads((out / "robustness.json").read_text())
    assert payload["feedback"]["kinds"] == ["attitude"] and payload["sensors"] == "nao-like"
    assert payload["conditions"][0]["runs"] == 4
    assert main(args + ["--force", "--gait", "circular"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a 'circular' one" in err[0]


@pytest.mark.parametrize("gait, other", [("straight", "circular"), ("circular", "straight")])
def test_the_shipped_feedback_controllers_are_balance_reflexes_on_the_shipped_genomes(gait, other):
    spec = read_controller(asset_path("genomes", f"{gait}_feedback.json"))
    assert spec.gait == gait and spec.kinds == ("balance",)
    np.testing.assert_array_equal(spec.genome, default_genome(gait))
    gains = dict(zip(spec.gain_names, spec.gains))
    assert gains.pop("k_ankle_roll_rate") > 0  # the roll damper both walkers use
    assert all(gains[k] == 0 for k in gains if k not in ("k_ankle_pitch", "k_hip_roll_rate"))
    with pytest.raises(ValueError, match=gait):
        read_controller(asset_path("genomes", f"{gait}_feedback.json"), gait=other)


def test_the_shipped_lift_controller_is_the_balance_reflex_with_a_swing_lift_on_the_shipped_genome():
    spec = read_controller(asset_path("genomes", "straight_lift.json"))
    assert spec.gait == "straight" and spec.kinds == ("balance", "lift")
    np.testing.assert_array_equal(spec.genome, default_genome("straight"))
    gains = dict(zip(spec.gain_names, spec.gains))
    assert gains["k_lift"] > 0 and 0 < gains["lift_time"] < 1.5  # the lift is over within a 1.5 s step
    assert gains["lift_gate"] > 0  # and it gives way to a roll
    with pytest.raises(ValueError, match="straight"):
        read_controller(asset_path("genomes", "straight_lift.json"), gait="circular")


def test_the_shipped_steering_controller_is_the_lift_controller_with_a_course_hold_on_the_shipped_genome():
    lift = read_controller(asset_path("genomes", "straight_lift.json"))
    spec = read_controller(asset_path("genomes", "straight_steer.json"))
    assert spec.gait == "straight" and spec.kinds == ("balance", "lift", "steer")
    np.testing.assert_array_equal(spec.genome, default_genome("straight"))
    gains = dict(zip(spec.gain_names, spec.gains))
    assert {k: gains[k] for k in lift.gain_names} == dict(zip(lift.gain_names, lift.gains))  # the lift walker's reflexes
    assert gains["k_heading"] < 0 and gains["step_width"] > 0  # a heading hold and feet set apart
    with pytest.raises(ValueError, match="straight"):
        read_controller(asset_path("genomes", "straight_steer.json"), gait="circular")


def test_the_shipped_circular_steering_controller_is_the_circular_reflex_with_the_feet_set_apart():
    reflex = read_controller(asset_path("genomes", "circular_feedback.json"))
    spec = read_controller(asset_path("genomes", "circular_steer.json"))
    assert spec.gait == "circular" and spec.kinds == ("balance", "steer")
    np.testing.assert_array_equal(spec.genome, default_genome("circular"))
    gains = dict(zip(spec.gain_names, spec.gains))
    reflex_gains = dict(zip(reflex.gain_names, reflex.gains))
    # the reflex's gains, plus a pitch-rate damping of the ankles that the wider stance needs
    assert {k: gains[k] for k in reflex.gain_names if k != "k_ankle_pitch_rate"} == \
        {k: v for k, v in reflex_gains.items() if k != "k_ankle_pitch_rate"}
    assert gains["k_ankle_pitch_rate"] > reflex_gains["k_ankle_pitch_rate"] == 0
    assert gains["step_width"] > 0 and gains["k_heading"] == gains["k_heading_rate"] == gains["lateral_trim"] == 0


def test_split_evenly_keeps_order_and_sizes_within_one():
    for n in (0, 1, 5, 16, 17, 105, 210):
        for most in (1, 16, 64):
            parts = rb.split_evenly(list(range(n)), most)
            assert [i for p in parts for i in p] == list(range(n))
            sizes = [len(p) for p in parts]
            assert all(0 < s <= most for s in sizes) and (not sizes or max(sizes) - min(sizes) <= 1)
            assert len(parts) == -(-n // most)


def test_closed_loop_sub_batches_on_threads_walk_as_one_sequential_batch(monkeypatch):
    # a run's records do not depend on which runs share its sub-batch, how many threads walk them or in
    # which order the sub-batches finish: three model groups, pushes and delays, two members, noisy sensors
    from nao_cpg_env.envs.closed_loop import NAO_LIKE_SENSORS

    g = default_genome("straight")
    spec = ControllerSpec("straight", g, ("balance", "steer"), [0, 0, 0, 0.1, 0, 0.05, -0.5, 0, 0.01, 0.05])
    source = lambda: rb.ControllerControls(spec, genomes=np.stack([g, g]), gains=np.stack([spec.gains, 0 * spec.gains]),
                                           sensors=NAO_LIKE_SENSORS)
    kw = dict(conditions=["nominal", "delay_10ms", "push_15N_lateral", "timestep_1ms", "uneven_5mm"], seeds=2,
              min_seeds=1, n_cycles=1, members=2)
    monkeypatch.setattr(rb, "CLOSED_LOOP_SUB_BATCH", 1000)
    one = rb.run_population(source(), "straight", workers=1, **kw)
    monkeypatch.setattr(rb, "CLOSED_LOOP_SUB_BATCH", 3)
    pool = rb.run_population(source(), "straight", workers=2, **kw)
    assert [p["runs"] for p in pool] == [p["runs"] for p in one]
    assert pool[0]["runs"] != pool[1]["runs"]  # the members differ: the gains are in the loop
