"""The optimizer comparison and sweeps: budgets, traces, aggregation, and the scripts end to end."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from optimizers import comparison_plots, jobs, registry, summaries, sweeps, tracing
from optimizers.commands import main as nao_cpg

ROOT = Path(__file__).resolve().parent.parent


class _Command:
    """``nao-cpg NAME ...`` called in-process (``main(argv)`` returns the exit status)."""

    def __init__(self, name):
        self.name = name

    def main(self, argv):
        return nao_cpg([self.name, *argv])


def _script(name):
    return _Command(name)


def test_names_and_equal_total_budgets():
    assert registry.split_plan("cmaes-joint") == ("cmaes", "joint")
    assert registry.split_plan("ga") == ("ga", "staged")
    assert 5 * jobs.stage_budget(20000, "staged") == jobs.stage_budget(20000, "joint") == 20000
    with pytest.raises(ValueError, match="optimizer"):
        registry.split_plan("pso")


def test_ga_budget_follows_the_evaluations():
    s = registry.settings_from("ga", 4000)
    assert s.population == 200 and s.evaluations <= 4000 < s.evaluations + s.offspring
    with pytest.raises(ValueError, match="population"):
        registry.settings_from("ga", 100)
    with pytest.raises(ValueError, match="no setting"):
        registry.settings_from("cmaes", 100, {"sigma": 0.3})


def test_stage_curves_of_a_staged_run_are_offset_by_the_earlier_stages():
    trace = [{"stage": k, "joints": [], "evaluations": [10, 20], "best": [1.0 / k, 0.5 / k], "best_per_joint": []}
             for k in range(1, 6)]
    curves = tracing.stage_curves(trace, [(0, 1), (2, 3), (4, 5), (6,), (7,)])
    assert curves[0]["evaluations"] == [10, 20]
    assert curves[2]["evaluations"] == [50, 60] and curves[2]["error"] == [1 / 3, 0.5 / 3]
    assert tracing.evaluations_to_reach(curves[2], 0.2) == 60
    assert tracing.evaluations_to_reach(curves[2], 0.1) is None


def test_stage_curves_of_a_joint_run_split_its_best_genome_by_stage_joints():
    per_joint = [[0.1 * (j + 1) for j in range(8)], [0.05 * (j + 1) for j in range(8)]]
    trace = [{"stage": None, "joints": list(range(8)), "evaluations": [100, 200], "best": [0.45, 0.225],
              "best_per_joint": per_joint}]
    curves = tracing.stage_curves(trace, [(0, 1), (2, 3), (4, 5), (6,), (7,)])
    assert curves[0] == {"evaluations": [100, 200], "error": pytest.approx([0.15, 0.075])}
    assert curves[4]["error"] == pytest.approx([0.8, 0.4])


def test_median_reach_needs_half_the_runs():
    assert summaries.median_reach([100, None, 300]) == 300
    assert summaries.median_reach([100, None, None]) is None
    assert summaries.median_reach([100, 200, None, None]) is None  # the median lies between 200 and never


class _FakeObjective:
    stage, joints, search_shift = None, np.array([0, 1]), False

    def __call__(self, rows):
        return rows.sum(axis=1)

    def per_joint(self, rows):
        return np.abs(rows)


def test_tracing_backend_counts_every_row_and_keeps_the_best_so_far():
    from optimizers.backends import SerialBackend

    tracer = tracing.TracingBackend(SerialBackend())
    obj = _FakeObjective()
    for rows in ([[3.0, 1.0], [2.0, 1.0]], [[5.0, 5.0]], [[1.0, 0.5], [4.0, 4.0], [9.0, 9.0]]):
        tracer.map_rows(obj, np.array(rows))
    (seg,) = tracer.trace()
    assert seg["evaluations"] == [2, 3, 6]
    assert seg["best"] == [3.0, 3.0, 1.5]
    assert seg["best_per_joint"] == [[2.0, 1.0], [2.0, 1.0], [1.0, 0.5]]
    tracer.map_rows(_FakeObjective(), np.array([[0.0, 0.0]]))  # a new objective is a new stage
    assert len(tracer.trace()) == 2


def _record(label, seed, final, stages, plan="staged"):
    curve = {"evaluations": [10, 100], "error": [1.0, 0.01 * seed]}
    return {"optimizer": label, "label": label, "seed": seed, "plan": plan, "settings": {}, "evaluations": 100,
            "budget": 100, "seconds": float(seed), "final_error": final, "stage_errors": stages,
            "curves": [curve] * 5}


def test_summary_quartiles_and_reach():
    records = [_record("cmaes", s, f, [f] * 5) for s, f in zip(range(5), [0.1, 0.2, 0.3, 0.4, 0.5])]
    s = summaries.summarise_runs(records, thresholds=[0.025] * 5)["cmaes"]
    assert s["final_error_median"] == pytest.approx(0.3)
    assert s["final_error_iqr"] == pytest.approx([0.2, 0.4])
    assert s["stage_error_median"] == pytest.approx([0.3] * 5)
    # seeds 0, 1, 2 reach 0.025 at evaluation 100, seeds 3, 4 never: the median run reaches it
    assert s["evaluations_to_paper_error"] == [100] * 5
    assert s["evaluations_to_paper_error_per_seed"][0] == [100, 100, 100, None, None]
    assert s["seconds"] == pytest.approx(2.0)
    assert "| cmaes |" in summaries.summary_table({"cmaes": s}, thresholds=[0.025] * 5)


def test_band_is_a_step_function_over_seeds():
    runs = [{"curves": [{"evaluations": [10, 20], "error": [4.0, 2.0]}]},
            {"curves": [{"evaluations": [10, 20], "error": [8.0, 6.0]}]}]
    lo, med, hi = comparison_plots.band(runs, 0, np.array([5.0, 10.0, 15.0, 25.0]))
    assert np.isnan(med[0])
    assert med[1:] == pytest.approx([6.0, 6.0, 4.0])
    assert lo[3] == pytest.approx(3.0) and hi[3] == pytest.approx(5.0)


def test_sweep_points_expand_grid_and_list():
    config = {"optimizer": "cmaes", "evaluations": 100, "seeds": [0, 1],
              "grid": {"sigma0": [0.1, 0.2], "population": [None, 8, 12]},
              "list": [{"optimizer": "ga", "population": 10}]}
    points = sweeps.sweep_points(config)
    assert len(points) == 2 * 3 + 1
    assert points[-1] == {"optimizer": "ga", "evaluations": 100, "population": 10}
    assert len(sweeps.sweep_jobs(config, Path("unused"))) == 2 * len(points)
    with pytest.raises(ValueError, match="unknown key"):
        sweeps.sweep_points({**config, "seed": 3})
    with pytest.raises(ValueError, match="no setting"):
        sweeps.sweep_jobs({**config, "grid": {"sigma": [0.1]}}, Path("unused"))


def test_compare_script_end_to_end(tmp_path):
    """Tiny budgets: the files, the schema, and equal budgets for every optimizer."""
    compare = _script("compare")
    out = tmp_path / "cmp"
    rc = compare.main(["--evaluations", "100", "--seeds", "0", "1", "--optimizers", "cmaes", "random", "cmaes-joint",
                       "--backend", "serial", "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["optimizers"]) == {"cmaes", "random", "cmaes-joint"}
    for name, s in summary["optimizers"].items():
        assert {"final_error_median", "final_error_iqr", "stage_error_median", "evaluations_to_paper_error",
                "seconds"} <= set(s)
        assert len(s["evaluations_to_paper_error"]) == 5
    for run in summary["runs"]:
        assert run["evaluations"] <= 100
        if run["optimizer"] == "random":
            assert run["evaluations"] == 100
        assert all(c["evaluations"] == sorted(c["evaluations"]) for c in run["curves"])
        assert max(max(c["evaluations"] or [0]) for c in run["curves"]) <= 100
        if run["plan"] == "staged":  # one-way coupling: a stage's own best is the whole network's error there
            assert [c["error"][-1] for c in run["curves"]] == pytest.approx(run["stage_errors"], rel=1e-9)
    assert (out / "convergence.png").stat().st_size > 0 and "| cmaes |" in (out / "table.md").read_text()


def test_compare_script_rejects_too_small_ga_budget(tmp_path, capsys):
    compare = _script("compare")
    rc = compare.main(["--evaluations", "50", "--seeds", "0", "--optimizers", "ga", "--backend", "serial",
                       "--out", str(tmp_path)])
    assert rc == 2 and "population" in capsys.readouterr().err
    rc = compare.main(["--evaluations", "50", "--optimizers", "cmaes", "--set", "cmaes.sigma=0.1", "--out", str(tmp_path)])
    assert rc == 2 and "sigma" in capsys.readouterr().err


def test_sweep_script_writes_one_row_per_run(tmp_path):
    sweep = _script("sweep")
    cfg = tmp_path / "s.yaml"
    cfg.write_text("optimizer: random\nevaluations: 100\nseeds: [0, 1]\ngrid:\n  batch: [5, 10]\n"
                   "list:\n  - {optimizer: ga, population: 10}\n")
    assert sweep.main(["--config", str(cfg), "--backend", "serial", "--out", str(tmp_path / "o")]) == 0
    rows = list(csv.DictReader(open(tmp_path / "o" / "sweep.csv")))
    assert len(rows) == 3 * 2
    assert {r["batch"] for r in rows} == {"5", "10", ""}
    assert (tmp_path / "o" / "sweep.png").stat().st_size > 0


def test_sweep_script_names_a_missing_config(tmp_path, capsys):
    sweep = _script("sweep")
    assert sweep.main(["--config", str(tmp_path / "none.yaml")]) == 2
    assert "none.yaml" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["sweep_ga.yaml", "sweep_cmaes.yaml"])
def test_shipped_sweep_configs_are_valid(name):
    import yaml

    config = yaml.safe_load((ROOT / "configs" / name).read_text())
    assert len(sweeps.sweep_jobs(config, Path("unused"))) >= 2


def test_compare_walk_table_has_a_row_per_optimizer_and_condition(tmp_path):
    """--walk-table walks each optimizer's best genome on the benchmark's table conditions, with intervals."""
    from optimizers.walking_table import TABLE_CONDITIONS

    compare = _script("compare")
    out = tmp_path / "cmp"
    rc = compare.main(["--evaluations", "50", "--seeds", "0", "--optimizers", "random", "--backend", "serial",
                       "--walk-table", "--walk-seeds", "4", "--walk-cycles", "1", "--out", str(out)])
    assert rc == 0
    table = json.loads((out / "walking_table.json").read_text())
    rows = table["benchmark"]["rows"]
    assert set(rows) == {"random"} and set(rows["random"]["conditions"]) == set(TABLE_CONDITIONS)
    assert all(c["runs"] == 4 and c["success_low"] <= c["success_high"] for c in rows["random"]["conditions"].values())
    assert "| random | nominal |" in (out / "walking_table.md").read_text()


def test_compare_and_sweep_take_the_cycle_objective(tmp_path, capsys):
    from optimizers.sweeps import sweep_jobs

    compare = _script("compare")
    out = tmp_path / "cmp"
    assert compare.main(["--evaluations", "100", "--seeds", "0", "--optimizers", "random", "--objective", "cycle",
                         "--backend", "serial", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["objective"] == "cycle"
    run = summary["runs"][0]
    assert run["objective"] == "cycle"
    result = json.loads((Path(run["out"]) / "result.json").read_text())
    assert result["settings"]["objective"] == "cycle"
    # the run's final error is the cycle objective's window (4 periods from 20 s), not the paper's 10-15 s
    assert result["fit"]["orbit_window"][0] == pytest.approx(20.0)
    rc = compare.main(["--evaluations", "100", "--optimizers", "random", "--period-fit", "retime", "--out",
                       str(tmp_path / "bad")])
    assert rc == 2 and "--objective cycle" in capsys.readouterr().err
    jobs = sweep_jobs({"optimizer": "random", "evaluations": 100, "objective": "cycle", "period_fit": "retime"}, tmp_path)
    assert jobs[0]["objective"] == "cycle" and jobs[0]["period_fit"] == "retime"
    plain = sweep_jobs({"optimizer": "random", "evaluations": 100}, tmp_path)
    assert "objective" not in plain[0]  # the defaults leave a job's identity as it was
    with pytest.raises(ValueError, match="one of"):
        sweep_jobs({"optimizer": "random", "evaluations": 100, "objective": "orbit"}, tmp_path)
