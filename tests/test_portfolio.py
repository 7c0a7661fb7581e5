"""The per-stage portfolio: its members run as they do alone, the best is kept, a run resumes exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from optimizers import registry
from optimizers.backends import SerialBackend
from optimizers.base import FunctionObjective
from optimizers.checkpoint import load_checkpoint, save_checkpoint
from optimizers.portfolio import PortfolioSettings, PortfolioStageOptimizer


def _sphere(n=5, centre=0.3):
    return FunctionObjective(lambda x: np.sum((np.atleast_2d(x) - centre) ** 2, axis=1), np.zeros(n), np.ones(n))


def _alone(name, budget, objective, rng):
    member = registry.create(name, registry.settings_from(name, evaluations_per_stage=budget), SerialBackend())
    member.bind(objective)
    state = member.run(rng)
    return state, member.best(state)


def test_each_member_runs_as_it_does_alone_and_the_best_is_kept():
    objective = _sphere()
    settings = PortfolioSettings(members="random,cmaes", evaluations=240, share="each")
    portfolio = PortfolioStageOptimizer(settings, SerialBackend())
    values, evaluations, history = portfolio(objective, np.random.default_rng(3), None, lambda s: None)
    # the same generator, the members one after the other, each alone
    rng = np.random.default_rng(3)
    random_state, random_best = _alone("random", 240, objective, rng)
    cmaes_state, cmaes_best = _alone("cmaes", 240, objective, rng)
    report = portfolio.last_report
    assert [m["name"] for m in report["members"]] == ["random", "cmaes"]
    assert report["members"][0]["best_objective"] == random_state.history[-1]
    assert report["members"][1]["best_objective"] == cmaes_state.history[-1]
    assert evaluations == random_state.evaluations + cmaes_state.evaluations <= 480
    winner = int(np.argmin([random_state.history[-1], cmaes_state.history[-1]]))
    assert report["chosen"] == ["random", "cmaes"][winner]
    np.testing.assert_array_equal(values, [random_best, cmaes_best][winner])
    assert history[-1] == min(random_state.history[-1], cmaes_state.history[-1])
    assert np.all(np.diff(history) <= 0)  # the best so far over the members


def test_split_shares_the_stage_budget():
    settings = PortfolioSettings(members="random,cmaes", evaluations=1001)
    assert settings.member_budgets() == (500, 501) and settings.total_evaluations == 1001
    assert PortfolioSettings(members="random,cmaes", evaluations=1001, share="each").total_evaluations == 2002
    portfolio = PortfolioStageOptimizer(settings, SerialBackend())
    _, evaluations, _ = portfolio(_sphere(), np.random.default_rng(0), None, lambda s: None)
    spent = [m["evaluations"] for m in portfolio.last_report["members"]]
    assert spent[0] == 500 and spent[1] <= 501 and evaluations == sum(spent)
    # the budget a command gives is the portfolio's, spent as its share says
    assert registry.settings_from("portfolio", evaluations_per_stage=90_200).member_budgets() == (45_100, 45_100)


@pytest.mark.parametrize("members", ["ga,cmaes", "cmaes,random"])
def test_a_stopped_portfolio_resumes_from_its_checkpoint_bit_identically(members, tmp_path):
    objective = _sphere()
    settings = PortfolioSettings(members=members, evaluations=1200)
    full = PortfolioStageOptimizer(settings, SerialBackend())
    full_values, full_evals, full_history = full(objective, np.random.default_rng(5), None, lambda s: None)

    class Stop(Exception):
        pass

    path = tmp_path / "checkpoint.npz"
    rng = np.random.default_rng(5)
    calls = {"n": 0}

    def on_step(state):
        save_checkpoint(path, {"rng": rng.bit_generator.state, "state": state})
        calls["n"] += 1
        if calls["n"] == 3 + (members == "ga,cmaes") * 2:  # inside the second member for the GA first
            raise Stop

    stopped = PortfolioStageOptimizer(settings, SerialBackend(), checkpoint_every=1)
    with pytest.raises(Stop):
        stopped(objective, rng, None, on_step)
    saved = load_checkpoint(path)
    rng = np.random.default_rng()
    rng.bit_generator.state = saved["rng"]
    resumed = PortfolioStageOptimizer(settings, SerialBackend())
    values, evals, history = resumed(objective, rng, saved["state"], lambda s: None)
    np.testing.assert_array_equal(values, full_values)
    assert (evals, history) == (full_evals, full_history)
    assert resumed.last_report == full.last_report


@pytest.mark.parametrize("kwargs, words", [
    ({"members": "cmaes"}, "at least two members"),
    ({"members": "cmaes,cmaes"}, "twice"),
    ({"members": "cmaes,annealing"}, "annealing"),
    ({"members": "cmaes,portfolio"}, "its own member"),
    ({"share": "half"}, "share"),
    ({"evaluations": 1}, "one per member"),
])
def test_bad_portfolio_settings_are_named(kwargs, words):
    with pytest.raises(ValueError, match=words):
        PortfolioSettings(**kwargs)


def test_a_staged_fit_with_the_portfolio_records_each_members_best_per_stage(tmp_path):
    from optimizers.commands import main

    out = tmp_path / "portfolio"
    assert main(["fit", "--optimizer", "portfolio", "--set", "members=random,cmaes", "--evaluations", "250",
                 "--seed", "0", "--no-progress", "--no-figures", "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["optimizer"] == "random search + CMA-ES"
    for stage in result["stages"]:
        report = stage["report"]
        assert [m["name"] for m in report["members"]] == ["random", "cmaes"]
        key = [np.inf if m["best_objective"] is None else m["best_objective"] for m in report["members"]]
        assert report["chosen"] == report["members"][int(np.argmin(key))]["name"]  # None: all it tried diverged
        assert stage["evaluations"] == sum(m["evaluations"] for m in report["members"]) <= 50
