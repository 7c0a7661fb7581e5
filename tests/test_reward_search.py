"""Genome search on the NaoCPG-v0 reward: equal budgets, the shared start, PPO's anchored actions."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")


def test_search_from_the_fit_optimum_never_ends_below_it_and_spends_the_budget(tmp_path):
    from nao_cpg_env import evaluate_population
    from optimizers import reward_search as rs

    from nao_cpg_env.genomes import resolve_genome

    start = resolve_genome(None, "straight")
    start_reward = evaluate_population(start[None, :], "straight")[0]["reward"]
    r = rs.run_search("random", start="fit", budget=4, seed=0, gait="straight", out_dir=tmp_path, workers=1)
    assert r["evaluations"] == 4
    best = [h["best_reward"] for h in r["history"]]
    assert best[0] == pytest.approx(start_reward) and best == sorted(best)
    assert r["reward"] == pytest.approx(best[-1]) and r["reward"] >= start_reward - 1e-9
    saved = json.loads((tmp_path / "result.json").read_text())
    assert len(saved["genome"]) == len(saved["gene_names"]) == 99
    # the reported reward is what the evaluator gives that genome
    assert evaluate_population(np.asarray(saved["genome"])[None, :], "straight")[0]["reward"] == pytest.approx(r["reward"])
    with pytest.raises(ValueError, match="start must be one of"):
        rs.run_search("random", start="middle", budget=4, seed=0, gait="straight", out_dir=tmp_path)
    with pytest.raises(ValueError, match="optimizer must be one of"):
        rs.stage_optimizer("hill-climb", 10, "fit", None)


def test_summary_counts_only_walks_that_neither_fall_nor_fail():
    from optimizers.reward_search import summarise_rewards

    def rec(seed, reward, fell, failed=False):
        return {"start": "fit", "optimizer": "ga", "seed": seed, "reward": reward, "evaluations": 10, "seconds": 1.0,
                "figures": {"fell": fell, "failed": failed, "forward_distance": 0.1, "fit_error": 0.07}}

    row = summarise_rewards([rec(0, 1.0, False), rec(1, 2.0, True), rec(2, 0.5, False, failed=True)])["rows"][0]
    assert row["walking"] == 1 and row["best_run_seed"] == 1
    assert row["reward_mean"] == pytest.approx(3.5 / 3) and row["fit_error_percent_mean"] == pytest.approx(7.0)


def test_anchored_action_zero_is_the_anchor_genome_and_is_what_the_step_records():
    pytest.importorskip("stable_baselines3")
    import gymnasium

    from optimizers.rl import AnchoredGenomeAction, GenomeInInfo
    from nao_cpg_env.genomes import resolve_genome

    anchor = resolve_genome(None, "straight")
    env = GenomeInInfo(AnchoredGenomeAction(gymnasium.make("NaoCPG-v0", n_cycles=1), anchor))
    env.reset(seed=0)
    lower, upper = env.unwrapped.genome_lower, env.unwrapped.genome_upper
    _, _, _, _, info = env.step(np.zeros(99, dtype=np.float32))
    np.testing.assert_allclose(info["genome"], anchor, atol=1e-6 * np.max(upper - lower))
    # offsets saturate at the bounds
    _, _, _, _, info = env.step(np.full(99, 2.0, dtype=np.float32))
    np.testing.assert_allclose(info["genome"], upper, rtol=1e-6)
    with pytest.raises(ValueError, match="anchor genome has 98 genes"):
        AnchoredGenomeAction(gymnasium.make("NaoCPG-v0"), anchor[:98])
