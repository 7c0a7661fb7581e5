"""The sixth stage (optimizers.feedback_tuning, nao-cpg tune-feedback): a registered optimizer tunes the
feedback gains with the genome fixed; the run checkpoints, resumes to the same result, and writes a
controller file that loads."""

from __future__ import annotations

import json

import pytest

from nao_cpg_env import robustness as rb
from nao_cpg_env.controller_file import read_controller
from nao_cpg_env.paths import asset_path
from optimizers import feedback_tuning as ft

TINY = ft.TrainingSet(conditions=("nominal",), seeds=1, n_cycles=1)


def _tune(out, **kw):
    return ft.tune_feedback(out, asset_path("genomes", "straight.json"), "straight", "cmaes", kinds=("load",),
                            evaluations=4, overrides={"population": 2}, training=TINY, **kw)


def test_tuning_resumes_to_the_uninterrupted_result_and_writes_a_loadable_controller(tmp_path, monkeypatch):
    whole = _tune(tmp_path / "whole")
    assert whole["evaluations"] == 4 and len(whole["log"]) == 4
    spec = read_controller(tmp_path / "whole" / "controller.json", "straight")
    assert spec.kinds == ("load",) and spec.gains[0] == whole["gains"]["k_load"]
    assert whole["best"]["objective"] == min(e["objective"] for e in whole["log"])
    # the first batch's checkpoint is written, then the run is killed; resuming gives the same run
    real_save = ft.save_checkpoint

    def save_then_die(path, payload):
        real_save(path, payload)
        raise KeyboardInterrupt

    monkeypatch.setattr(ft, "save_checkpoint", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        _tune(tmp_path / "cut")
    monkeypatch.setattr(ft, "save_checkpoint", real_save)
    resumed = _tune(tmp_path / "cut", resume=True)
    same = lambda a, b: json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)  # NaN progress compares too
    assert same(resumed["log"], whole["log"]) and resumed["gains"] == whole["gains"]
    with pytest.raises(ValueError, match="other settings"):
        ft.tune_feedback(tmp_path / "cut", asset_path("genomes", "straight.json"), "straight", "cmaes", kinds=("load",),
                         evaluations=6, overrides={"population": 2}, training=TINY, resume=True)
    from nao_cpg_env import robustness

    monkeypatch.setattr(robustness, "ROBUSTNESS_VERSION", robustness.ROBUSTNESS_VERSION + "-next")
    with pytest.raises(ValueError, match="benchmark_version"):  # its walking figures may mean another thing
        _tune(tmp_path / "cut", resume=True)


def test_the_search_starts_from_no_feedback():
    from nao_cpg_env.controllers import FEEDBACK_KIND_NAMES, gain_layout

    start = dict(zip(gain_layout(FEEDBACK_KIND_NAMES)[0], ft.neutral_gains(FEEDBACK_KIND_NAMES)))
    assert start.pop("reset_phase") == 0.5 and start.pop("reset_window") == 0.25  # inert while the strength is 0
    assert start.pop("lift_time") == 0.5  # inert while k_lift is 0
    assert set(start.values()) == {0.0}


def test_the_objective_counts_falls_by_their_time_and_a_lost_pace():
    assert ft.run_score({"outcome": "walked"}, 10.0) == 0.0
    assert ft.run_score({"outcome": "fell", "time_to_fall": 10.0}, 10.0) == 0.5
    assert ft.run_score({"outcome": "fell", "time_to_fall": 0.0}, 10.0) == 1.0
    assert ft.run_score({"outcome": "diverged"}, 10.0) == 1.0


def test_the_effort_term_charges_cost_of_transport_beyond_the_band_only():
    obj = ft.FeedbackObjective.__new__(ft.FeedbackObjective)  # the scoring alone, no physics
    obj.progress_figure, obj.run_time, obj.training = "forward_per_cycle", 10.0, ft.TrainingSet(effort_weight=2.0)
    obj.open_loop_progress, obj.open_loop_cot = 0.04, 2.0

    def payload(cot):
        return {"runs": [{"condition": "nominal", "outcome": "walked",
                          "figures": {"forward_per_cycle": 0.04, "cost_of_transport": cot}}]}

    assert obj.score_payload(payload(2.0 * (1 + ft.EFFORT_TOLERANCE)))["objective"] == 0.0  # the band's edge
    hard = obj.score_payload(payload(5.0))
    assert hard["effort_ratio"] == 2.5 and hard["objective"] == pytest.approx(2.0 * (2.5 - 1 - ft.EFFORT_TOLERANCE))
    assert hard["fall_score"] == 0.0
    with pytest.raises(ValueError, match="effort_weight"):
        ft.TrainingSet(effort_weight=-1.0)


def test_the_quality_term_charges_the_nominal_walks_distance_outside_the_walker_targets():
    obj = ft.FeedbackObjective.__new__(ft.FeedbackObjective)  # the scoring alone, no physics
    obj.progress_figure, obj.run_time, obj.gait = "forward_per_cycle", 10.0, "straight"
    obj.open_loop_progress, obj.open_loop_cot = 0.04, 2.0

    def payload(quality):
        return {"runs": [{"condition": "nominal", "outcome": "walked",
                          "figures": {"forward_per_cycle": 0.04, "cost_of_transport": 2.0}}],
                "conditions": [{"condition": "push_15N_lateral", "gait_quality_cost": 50.0},
                               {"condition": "nominal", "gait_quality_cost": quality}]}

    obj.training = ft.TrainingSet()  # weight 0 by default: version 3's objective, the figure not even read
    assert obj.score_payload(payload(1.5))["objective"] == 0.0
    obj.training = ft.TrainingSet(quality_weight=2.0)
    scored = obj.score_payload(payload(1.5))
    assert scored["objective"] == 3.0 and scored["quality_penalty"] == 3.0 and scored["gait_quality_cost"] == 1.5
    assert obj.score_payload(payload(0.0))["objective"] == 0.0  # every target met
    unscored = obj.score_payload(payload(float("nan")))  # no nominal run walked or fell: every target at the cap
    assert unscored["objective"] == 2.0 * rb.TARGET_COST_CAP * len(rb.WALKER_TARGETS["straight"])
    with pytest.raises(ValueError, match="quality_weight"):
        ft.TrainingSet(quality_weight=float("nan"))


def test_bad_training_sets_and_kinds_are_named(tmp_path):
    with pytest.raises(ValueError, match="must include 'nominal'"):
        ft.TrainingSet(conditions=("push_15N_sagittal",))
    with pytest.raises(ValueError, match="overlap the benchmark"):
        ft.TrainingSet(base_seed=rb.BASE_SEED)
    with pytest.raises(ValueError, match="unknown robustness condition"):
        ft.TrainingSet(conditions=("nominal", "lava"))
    with pytest.raises(ValueError, match="unknown feedback kind 'reflex'"):
        ft.tune_feedback(tmp_path, asset_path("genomes", "straight.json"), "straight", "cmaes", kinds=("reflex",),
                         evaluations=2, training=TINY)


def test_tune_feedback_command_refuses_the_other_gait_and_a_used_folder(tmp_path, capsys):
    from optimizers.commands import main

    args = ["tune-feedback", "--gait", "circular", "--genome", str(asset_path("genomes", "straight.json")),
            "--out", str(tmp_path / "x"), "--evaluations", "2", "--no-progress"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a 'circular' one" in err[0]
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "result.json").write_text(json.dumps({}))
    assert main(["tune-feedback", "--gait", "straight", "--out", str(tmp_path / "used"), "--no-progress"]) == 2
    assert "already holds a run" in capsys.readouterr().err
