"""Stable-Baselines3 tooling: hyperparameter files, training smoke runs that save / reload / evaluate
deterministically, the evaluation JSON schema and the walking table."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

from optimizers import rl  # noqa: E402
from optimizers import walking_table as wt  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
METRIC_KEYS = ("forward_distance", "falls", "survival_time", "energy", "lateral_drift")
#: One gait cycle of walking after the transition, at 20 ms: the episode starts one step before the
#: stand ends (the first command is made then), so one step + 1.0 + 3.0 s.
SHORT_STEPS = int(round((0.02 + 1.0 + 3.0) / 0.02))


def _command(name: str):
    return importlib.import_module(f"optimizers.commands.{name}")


# ------------------------------------------------------------------ hyperparameters
def test_override_values_are_read_as_yaml():
    assert rl.parse_override("learning_rate=3e-4") == (["learning_rate"], 3e-4)
    assert rl.parse_override("policy_kwargs.net_arch=[32, 32]") == (["policy_kwargs", "net_arch"], [32, 32])
    assert rl.parse_override("normalize.norm_obs=false") == (["normalize", "norm_obs"], False)
    with pytest.raises(ValueError, match="key=value"):
        rl.parse_override("learning_rate")


def test_load_hyperparams_applies_overrides_and_names_what_is_missing(tmp_path):
    f = tmp_path / "h.yaml"
    f.write_text("Env-v0:\n  n_steps: 8\n  policy_kwargs: {net_arch: [4]}\n")
    hp = rl.load_hyperparams(f, "Env-v0", ["n_steps=16", "policy_kwargs.log_std_init=-2", "env_kwargs.push_magnitude=5"])
    assert hp == {"n_steps": 16, "policy_kwargs": {"net_arch": [4], "log_std_init": -2}, "env_kwargs": {"push_magnitude": 5}}
    assert rl.load_hyperparams(f, "Env-v0")["n_steps"] == 8  # the file itself is untouched
    with pytest.raises(ValueError, match="Other-v0"):
        rl.load_hyperparams(f, "Other-v0")
    with pytest.raises(FileNotFoundError, match="nothere.yaml"):
        rl.load_hyperparams(tmp_path / "nothere.yaml", "Env-v0")
    with pytest.raises(ValueError, match="not a mapping"):
        rl.load_hyperparams(f, "Env-v0", ["n_steps.x=1"])


@pytest.mark.parametrize("algo", rl.ALGOS)
@pytest.mark.parametrize("env_id", (rl.RESIDUAL_ENV, rl.GENOME_ENV))
def test_shipped_configs_give_valid_algorithm_keywords(algo, env_id):
    hp = rl.load_hyperparams(REPO / "configs" / f"{algo}.yaml", env_id)
    kwargs = rl.algorithm_kwargs(algo, hp)
    assert not set(kwargs) & set(rl.RUN_KEYS)
    assert hp["n_timesteps"] > 0 and hp["n_envs"] >= 1


def test_unknown_hyperparameter_is_named():
    with pytest.raises(ValueError, match="'n_stepz'"):
        rl.algorithm_kwargs("ppo", {"n_stepz": 3})
    with pytest.raises(ValueError, match="activation_fn"):
        rl.algorithm_kwargs("ppo", {"policy_kwargs": {"activation_fn": "swish"}})
    with pytest.raises(ValueError, match="algo"):
        rl.algorithm_class("dqn")
    schedule = rl.algorithm_kwargs("ppo", {"learning_rate": "lin_0.001"})["learning_rate"]
    assert schedule(1.0) == pytest.approx(1e-3) and schedule(0.5) == pytest.approx(5e-4) and schedule(0.0) == 0.0


# ---------------------------------------------------------------- residual training
@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    """A 1024-step PPO run of scripts/train_residual.py with 2 subprocess envs, evaluation and checkpoints."""
    out = tmp_path_factory.mktemp("ppo")
    summary = _command("train_residual").main([
        "--algo", "ppo", "--timesteps", "1024", "--n-envs", "2", "--seed", "3", "--out", str(out), "--push",
        "--eval-freq", "1024", "--eval-episodes", "1", "--checkpoint-freq", "512",
        "--hyperparams", "n_steps=256", "batch_size=128", "n_epochs=1"])
    return out, summary


def test_train_residual_saves_model_normalisation_logs_and_record(ppo_run):
    out, summary = ppo_run
    assert summary["timesteps"] >= 1024 and summary["n_envs"] == 2 and summary["steps_per_second"] > 0
    for name in ("model.zip", "vecnormalize.pkl", "config.json", "train.json", "best/best_model.zip",
                 "best/vecnormalize.pkl", "eval/evaluations.npz", "checkpoints/rl_model_512_steps.zip",
                 "checkpoints/rl_model_vecnormalize_512_steps.pkl"):
        assert (out / name).is_file(), name
    assert any((out / "tb").rglob("events.out.tfevents.*"))
    config = json.loads((out / "config.json").read_text())
    # --push: half of the 2 envs push, the other walks undisturbed
    assert config["push"] is True and summary["push_envs"] == 1
    assert config["env_overrides"] == [{"push_magnitude": wt.TABLE_PUSH_MAGNITUDE, "push_interval": wt.PUSH_INTERVAL,
                                        "push_duration": wt.PUSH_DURATION}, {}]
    assert "push_magnitude" not in config["env_kwargs"]
    from nao_cpg_env.networks import paper_network

    net = paper_network("straight")
    assert config["gene_names"] == list(net.gene_names)
    g = np.asarray(config["genome"])
    assert g.shape == (net.n_genes,) and np.all((g >= net.lower) & (g <= net.upper))


def test_reloaded_policy_applies_the_saved_normalisation_deterministically(ppo_run):
    out, _ = ppo_run
    policy = rl.load_policy(out / "model.zip")
    rms = policy.normalizer.obs_rms
    assert rms.count > 1000  # statistics of the training steps, not a fresh normaliser
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(5, 49)) * np.sqrt(rms.var) + rms.mean
    by_hand = np.clip((obs - rms.mean) / np.sqrt(rms.var + policy.normalizer.epsilon), -10.0, 10.0)
    expected, _ = policy.model.predict(by_hand, deterministic=True)
    again = rl.load_policy(out / "model.zip")
    for o, e in zip(obs, expected):
        a = policy(o)
        assert a.shape == (8,) and np.all(np.abs(a) <= 1.0)
        np.testing.assert_allclose(a, e, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(a, again(o))
    # checkpoints and the best model find their own statistics and the run's record
    assert rl.load_policy(out / "checkpoints" / "rl_model_512_steps.zip").normalizer is not None
    assert rl.load_policy(out / "best" / "best_model.zip").genome.shape == policy.genome.shape


def test_missing_model_or_statistics_are_named(ppo_run, tmp_path):
    out, _ = ppo_run
    with pytest.raises(FileNotFoundError, match="no model file"):
        rl.load_policy(tmp_path / "model.zip")
    (tmp_path / "model.zip").write_bytes((out / "model.zip").read_bytes())
    with pytest.raises(FileNotFoundError, match="config.json"):
        rl.load_policy(tmp_path / "model.zip")
    (tmp_path / "config.json").write_text((out / "config.json").read_text())
    with pytest.raises(FileNotFoundError, match="normalisation"):
        rl.load_policy(tmp_path / "model.zip")


def test_evaluate_residual_json_schema_and_determinism(ppo_run, tmp_path):
    out, _ = ppo_run
    ev = _command("evaluate_residual")
    args = ["--model", str(out / "model.zip"), "--episodes", "2", "--push", "--n-cycles", "1", "--seed", "7"]
    first = ev.main(args + ["--json", str(tmp_path / "a.json"), "--video", str(tmp_path / "a.mp4"), "--video-fps", "1"])
    second = json.loads((tmp_path / "a.json").read_text())
    ev.main(args + ["--json", str(tmp_path / "b.json")])
    again = json.loads((tmp_path / "b.json").read_text())
    assert isinstance(second["settings"]["same_code_as_training"], bool)
    for who in ("cpg", "residual"):
        block = second[who]
        for k in METRIC_KEYS:
            assert set(block[k]) == {"mean", "sd"} and block[k]["sd"] >= 0
            values = [e[k] for e in block["episodes"]]
            assert block[k]["mean"] == pytest.approx(np.mean(values)) and block[k]["sd"] == pytest.approx(np.std(values))
            assert block[k] == again[who][k]  # same seeds, deterministic policy: same figures
        assert [e["seed"] for e in block["episodes"]] == [7, 8]
        for e in block["episodes"]:
            assert e["falls"] in (0.0, 1.0)
            assert 0 < e["survival_time"] <= SHORT_STEPS * 0.02 + 1e-9
            assert (e["falls"] == 1.0) == (e["steps"] < SHORT_STEPS)  # a walk ends early only by falling
            assert e["energy"] >= 0
    assert second["settings"]["push"] is True and second["settings"]["push_magnitude"] == wt.TABLE_PUSH_MAGNITUDE
    assert first["cpg"]["forward_distance"] == second["cpg"]["forward_distance"]
    import imageio.v2 as imageio

    frames = imageio.mimread(tmp_path / "a.mp4", memtest=False)  # one frame at the reset, then one per 50 steps
    assert len(frames) == second["residual"]["episodes"][0]["steps"] // 50 + 1 and frames[0].ndim == 3


def test_sac_smoke_trains_saves_and_reloads(tmp_path):
    summary = _command("train_residual").main([
        "--algo", "sac", "--timesteps", "400", "--n-envs", "1", "--out", str(tmp_path), "--eval-freq", "0",
        "--checkpoint-freq", "0", "--no-tensorboard",
        "--hyperparams", "learning_starts=200", "batch_size=32", "train_freq=4", "gradient_steps=1", "buffer_size=1000"])
    assert summary["timesteps"] >= 400
    policy = rl.load_policy(tmp_path / "model.zip")
    obs = np.linspace(-1, 1, 49)
    np.testing.assert_array_equal(policy(obs), rl.load_policy(tmp_path / "model.zip")(obs))


# ------------------------------------------------------------------- walking figures
def test_zero_residual_policy_walks_exactly_like_the_pure_cpg():
    settings = wt.WalkSettings(n_cycles=1, push=True)
    pure = wt.walk(None, None, episodes=2, seed=5, settings=settings)
    zero = wt.walk(None, lambda obs: np.zeros(8), episodes=2, seed=5, settings=settings)
    for k in METRIC_KEYS:
        assert pure[k] == zero[k]


def test_walk_settings_reject_bad_input():
    with pytest.raises(ValueError, match="n_cycles"):
        wt.WalkSettings(n_cycles=0)
    with pytest.raises(ValueError, match="push_magnitude"):
        wt.WalkSettings(push=True, push_magnitude=0.0)
    with pytest.raises(ValueError, match="episodes"):
        wt.walk(None, episodes=0)
    with pytest.raises(ValueError, match="figure 'speed'"):
        wt.summarise_episodes([{"forward_distance": 1.0}], metrics=("speed",))


# ----------------------------------------------------------------- RL over the genome
def test_train_genome_rl_result_is_a_walkable_genome_with_its_true_reward(tmp_path):
    import gymnasium

    run = _command("train_genome_rl")
    args = ["--algo", "ppo", "--timesteps", "64", "--n-envs", "1", "--seed", "1", "--no-tensorboard",
            "--hyperparams", "n_steps=32", "batch_size=32", "n_epochs=2", "--history-every", "16"]
    out = run.main(args + ["--out", str(tmp_path / "a")])
    result = json.loads((tmp_path / "a" / "result.json").read_text())
    assert result["evaluations"] == 65 and result["training_timesteps"] == 64
    assert [h["evaluations"] for h in result["history"]] == [16, 32, 48, 64]
    best = [h["best_reward"] for h in result["history"]]
    assert best == sorted(best) and result["best_sampled_reward"] == pytest.approx(best[-1])
    # the reported reward is what the environment gives that genome
    env = gymnasium.make("NaoCPG-v0")
    env.reset(seed=0)
    _, reward, *_ = env.step(env.unwrapped.genome_to_action(np.asarray(result["genome"])))
    assert reward == pytest.approx(result["reward"], abs=1e-6)
    # same seed, same search
    run.main(args + ["--out", str(tmp_path / "b")])
    assert json.loads((tmp_path / "b" / "result.json").read_text())["genome"] == result["genome"]
    assert out["gene_names"] == list(env.unwrapped.gene_names)


def test_walking_table_has_every_entry_and_condition(ppo_run, tmp_path):
    out, _ = ppo_run
    genome_file = tmp_path / "g.json"
    policy_genome = json.loads((out / "config.json").read_text())["genome"]
    from nao_cpg_env.networks import paper_network

    genome_file.write_text(json.dumps({"gene_names": list(paper_network("straight").gene_names), "genome": policy_genome}))
    entries = {"GA": wt.genome_entry(genome_file), "CPG + residual": wt.residual_entry(out / "model.zip")}
    table = wt.walking_table(entries, episodes=1, n_cycles=1, seed=11, conditions=["nominal"], seeds=4)
    # every entry on the benchmark, the policy closed loop and the CPG under it open loop, same seeds
    assert list(table["benchmark"]["rows"]) == ["GA", "CPG + residual", "CPG + residual: pure CPG"]
    for row in table["benchmark"]["rows"].values():
        assert row["conditions"]["nominal"]["runs"] == 4
    # the policy's pure CPG is the GA genome's file: the same walks
    rows = table["benchmark"]["rows"]
    assert rows["GA"]["conditions"]["nominal"]["walked"] == rows["CPG + residual: pure CPG"]["conditions"]["nominal"]["walked"]
    # and both in the env
    assert set(table["env"]["rows"]) == {"CPG + residual", "CPG + residual: pure CPG"}
    for row in table["env"]["rows"].values():
        for condition in wt.CONDITIONS:
            assert row[condition]["n_episodes"] == 1 and row[condition]["episodes"][0]["seed"] == 11
            assert len(row[condition]["falls_interval"]) == 2
    md = wt.table_markdown(table)
    assert md.count("| GA |") == 1 and md.count("| CPG + residual |") == 3
    with pytest.raises(ValueError, match="at least one entry"):
        wt.walking_table({})


def test_best_runs_of_compare_and_of_genome_rl_pick_the_best(tmp_path):
    payload = {"runs": [{"optimizer": "ga", "final_error": 0.3, "out": "a"}, {"optimizer": "ga", "final_error": 0.1, "out": "b"},
                        {"optimizer": "cmaes", "final_error": 0.2, "out": "c"}]}
    assert wt.best_runs_of_compare(payload) == {"ga": Path("b") / "result.json", "cmaes": Path("c") / "result.json"}
    with pytest.raises(ValueError, match="'final_error'"):
        wt.best_runs_of_compare({"runs": [{"optimizer": "ga", "out": "a"}]})
    files = []
    for i, reward in enumerate((-3.0, 0.5, -1.0)):
        files.append(tmp_path / f"r{i}.json")
        files[-1].write_text(json.dumps({"reward": reward}))
    assert wt.best_genome_rl_result(files) == files[1]
    with pytest.raises(FileNotFoundError, match="missing.json"):
        wt.best_genome_rl_result([tmp_path / "missing.json"])


def test_a_changed_model_or_normalisation_file_is_refused_before_unpickling(ppo_run, tmp_path):
    import shutil

    out, _ = ppo_run
    copy = tmp_path / "run"
    shutil.copytree(out, copy)
    config = json.loads((copy / "config.json").read_text())
    assert set(config["files_sha256"]) == {"model.zip", "vecnormalize.pkl"}
    rl.load_policy(copy / "model.zip")  # intact: loads
    for name in ("vecnormalize.pkl", "model.zip"):
        shutil.copy(out / name, copy / name)
        with open(copy / name, "ab") as fh:
            fh.write(b"\0")
        with pytest.raises(ValueError, match="SHA-256") as info:
            rl.load_policy(copy / "model.zip")
        assert str(copy / name) in str(info.value)
        shutil.copy(out / name, copy / name)


def test_train_residual_over_a_feedback_controller_records_it_for_the_benchmark(tmp_path):
    from nao_cpg_env import robustness as rb
    from nao_cpg_env.controller_file import ControllerSpec, write_controller
    from nao_cpg_env.genomes import default_genome

    gains = np.array([0.3, 0.05, 0.2, 0.02])
    path = write_controller(tmp_path / "attitude.json", ControllerSpec("straight", default_genome("straight"), ("attitude",), gains))
    out = tmp_path / "run"
    with pytest.raises(ValueError, match="not both"):
        _command("train_residual").main(["--out", str(out), "--controller", str(path), "--genome", str(path)])
    _command("train_residual").main([
        "--algo", "ppo", "--timesteps", "256", "--n-envs", "1", "--seed", "0", "--out", str(out), "--controller", str(path),
        "--eval-freq", "0", "--checkpoint-freq", "0", "--no-tensorboard", "--hyperparams", "n_steps=128", "batch_size=64",
        "n_epochs=1"])
    config = json.loads((out / "config.json").read_text())
    assert config["env_kwargs"]["feedback"]["kinds"] == ["attitude"]
    spec = rl.residual_spec(rl.load_policy(out / "model.zip"))
    assert spec.kinds == ("attitude",) and np.allclose(spec.gains, gains)
    assert np.array_equal(spec.genome, default_genome("straight"))
    payload = rb.run_controller(spec, conditions=["nominal"], seeds=rb.MIN_SEEDS, n_cycles=1)
    assert payload["feedback"]["kinds"] == ["attitude"] and payload["feedback"]["gains"]["k_roll"] == pytest.approx(0.3)
