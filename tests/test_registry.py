"""The optimizer registry, the ask/tell base, and checkpoints as data."""

from __future__ import annotations

import json
import pickle
import zipfile
from dataclasses import asdict, dataclass, field

import numpy as np
import pytest

from optimizers import registry
from optimizers.base import AskTellOptimizer
from optimizers.checkpoint import Interrupted, checkpoint_state, load_checkpoint, save_checkpoint


# ------------------------------------------------------------------ a newcomer's optimizer
@dataclass(frozen=True)
class HillClimbSettings:
    evaluations: int = 100
    batch: int = 4
    step: float = 0.1

    def __post_init__(self):
        if not 0.0 < self.step <= 1.0:
            raise ValueError(f"step must be in (0, 1], got {self.step}")

    def to_dict(self):
        return asdict(self)


@checkpoint_state
@dataclass
class HillClimbState:
    evaluations: int = 0
    centre: np.ndarray | None = None
    best: float = np.inf
    history: list[float] = field(default_factory=list)

    def to_data(self):
        return {"evaluations": self.evaluations, "centre": self.centre, "best": self.best, "history": self.history}

    @classmethod
    def from_data(cls, d):
        return cls(d["evaluations"], d["centre"], d["best"], list(d["history"]))


class HillClimb(AskTellOptimizer):
    """Gaussian steps around the best genome so far (the kind of file a newcomer adds)."""

    label = "hill climb"

    def initial_state(self, rng):
        start = self.seed_values if self.seed_values is not None else (self.lower + self.upper) / 2
        return HillClimbState(centre=start.copy())

    def ask(self, state, rng, remaining):
        n = min(self.settings.batch, remaining)
        if n <= 0:
            return None
        steps = self.settings.step * (self.upper - self.lower) * rng.standard_normal((n, self.lower.size))
        return np.clip(state.centre + steps, self.lower, self.upper)

    def tell(self, state, values, objectives, rng):
        i = int(np.argmin(np.where(np.isfinite(objectives), objectives, np.inf)))
        if objectives[i] < state.best:
            state.best, state.centre = float(objectives[i]), values[i].copy()
        state.evaluations += values.shape[0]
        state.history.append(state.best)
        return state

    def best(self, state):
        return state.centre


@pytest.fixture
def hill_climb():
    registry.register("hillclimb", HillClimbSettings, HillClimb, label="hill climb")
    yield "hillclimb"
    registry.unregister("hillclimb")


def test_a_registered_toy_optimizer_runs_a_staged_fit_end_to_end(hill_climb, tmp_path):
    from optimizers.protocol import RunConfig, run_protocol

    assert hill_climb in registry.names()
    settings = registry.settings_from(hill_climb, evaluations_per_stage=12, overrides={"batch": "4"})
    assert settings == HillClimbSettings(evaluations=12, batch=4)
    cfg = RunConfig(gait="straight", seed=0, settings=settings)
    result = run_protocol(cfg, tmp_path / "a", progress=False, figures=False)
    assert result["optimizer"] == "hill climb"
    assert [s["stage"] for s in result["stages"]] == [1, 2, 3, 4, 5]
    assert [s["evaluations"] for s in result["stages"]] == [12] * 5 and result["evaluations"] == 60
    assert all(len(s["history"]) == 3 for s in result["stages"])
    # the history is each stage's best so far: it never rises
    assert all(np.all(np.diff(s["history"]) <= 0) for s in result["stages"])
    assert json.loads((tmp_path / "a" / "result.json").read_text())["genome"] == result["genome"]
    # resuming a finished run from its checkpoint gives the same genome
    again = run_protocol(cfg, tmp_path / "a", progress=False, figures=False, resume=True)
    assert again["genome"] == result["genome"]


def test_a_killed_toy_run_resumes_to_the_uninterrupted_result(hill_climb, tmp_path):
    from optimizers.backends import make_backend
    from optimizers.protocol import RunConfig, run_protocol

    settings = HillClimbSettings(evaluations=12, batch=4)
    cfg = RunConfig(gait="straight", seed=1, settings=settings)
    full = run_protocol(cfg, tmp_path / "full", progress=False, figures=False)

    class Stop(Exception):
        pass

    class Killed(HillClimb):
        steps = 0

        def tell(self, state, values, objectives, rng):
            Killed.steps += 1
            if Killed.steps == 8:  # stage 3, second batch, before its checkpoint
                raise Stop
            return super().tell(state, values, objectives, rng)

    with pytest.raises(Stop):
        run_protocol(cfg, tmp_path / "killed", progress=False, figures=False,
                     optimizer=lambda pool: Killed(settings, pool))
    resumed = run_protocol(cfg, tmp_path / "killed", progress=False, figures=False, resume=True)
    assert resumed["genome"] == full["genome"]
    assert [s["history"] for s in resumed["stages"]] == [s["history"] for s in full["stages"]]
    assert make_backend("serial").workers == 1


def test_names_get_label_and_plans():
    assert {"ga", "cmaes", "random"} <= set(registry.names())
    assert registry.label("cmaes") == "CMA-ES" and registry.label("ga") == "GA"
    assert registry.split_plan("random-joint") == ("random", "joint")
    assert registry.split_plan("ga") == ("ga", "staged")
    with pytest.raises(ValueError, match="optimizer must be one of"):
        registry.get("pso")
    with pytest.raises(ValueError, match="-joint"):
        registry.register("x-joint", HillClimbSettings, HillClimb)
    with pytest.raises(ValueError, match="dataclass"):
        registry.register("x", dict, HillClimb)


def test_settings_from_parses_field_types():
    s = registry.settings_from("cmaes", overrides={"sigma0": "0.1", "population": "none", "restarts": "bipop",
                                                   "max_restarts": "3"})
    assert (s.sigma0, s.population, s.restarts, s.max_restarts) == (0.1, None, "bipop", 3)
    assert registry.settings_from("cmaes", overrides={"population": "12"}).population == 12
    assert registry.settings_from("ga", overrides={"stall_generations": "None"}).stall_generations is None
    # typed values (from YAML) pass as they are
    assert registry.settings_from("random", 50, {"batch": 10, "spread": 0.2}).batch == 10
    # a budget: the GA's generations follow from it, CMA-ES gets IPOP restarts
    ga = registry.settings_from("ga", 4000)
    assert ga.population == 200 and ga.evaluations <= 4000 < ga.evaluations + ga.offspring
    assert registry.settings_from("cmaes", 500).restarts == "ipop"


@pytest.mark.parametrize("name, overrides, words", [
    ("cmaes", {"sigma0": "abc"}, ["cmaes", "sigma0", "abc", "not a number"]),
    ("cmaes", {"sigma0": "nan"}, ["cmaes", "sigma0", "nan", "finite"]),
    ("ga", {"mutation_rate": "inf"}, ["ga", "mutation_rate", "inf", "finite"]),
    ("cmaes", {"population": "2.5"}, ["cmaes", "population", "2.5", "integer"]),
    ("ga", {"population": "many"}, ["ga", "population", "many", "integer"]),
    ("cmaes", {"sigma": "0.1"}, ["CMA-ES", "no setting", "sigma"]),
    ("cmaes", {"sigma0": "2"}, ["cmaes", "sigma0", "2.0"]),
    ("random", {"batch": True}, ["random", "batch", "True", "integer"]),
])
def test_settings_from_errors_name_optimizer_field_and_value(name, overrides, words):
    with pytest.raises(ValueError) as info:
        registry.settings_from(name, 100, overrides)
    message = str(info.value)
    assert "\n" not in message
    for word in words:
        assert word in message, (word, message)


def test_settings_from_refuses_a_budget_below_the_ga_population():
    with pytest.raises(ValueError, match="population"):
        registry.settings_from("ga", 100)
    with pytest.raises(ValueError, match="generations follow from the evaluation budget"):
        registry.settings_from("ga", 1000, {"generations": "3"})


def test_no_branch_on_an_optimizer_name_outside_the_registry():
    """Optimizer names appear as string literals only in the registry and each optimizer's own file."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent / "optimizers"
    allowed = {"registry.py", "ga.py", "cmaes.py", "random_search.py", "nevergrad_search.py"}
    offenders = []
    for path in root.rglob("*.py"):
        if path.name in allowed:
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if re.search(r"""(==|!=|\bin\b|\bif\b|elif)\s*\(?["'](ga|cmaes|random)["']""", line) or \
               re.search(r"""["'](ga|cmaes|random)["']\s*(==|!=)""", line):
                offenders.append(f"{path.relative_to(root)}:{n}: {line.strip()}")
    assert not offenders, offenders


# ------------------------------------------------------------------ checkpoints as data
def _payload():
    from optimizers.ga import GAState

    bits = np.random.default_rng(0).integers(0, 2, size=(6, 13), dtype=np.uint8)
    state = GAState(3, bits, np.array([0.5, np.inf, 0.2, 0.3, np.nan, 0.1]), 42, [0.5, 0.2, 0.1])
    rng = np.random.Generator(np.random.PCG64(7))
    return {"config": {"window": (10.0, 15.0), "seed": 3, "settings": {"population": 6}}, "rng": rng.bit_generator.state,
            "genome": np.linspace(0, 1, 9), "current": {"index": 1, "state": state, "seconds": 1.5}, "results": []}


def _same(a, b):
    assert a["config"] == b["config"] and a["rng"] == b["rng"]
    np.testing.assert_array_equal(a["genome"], b["genome"])
    sa, sb = a["current"]["state"], b["current"]["state"]
    np.testing.assert_array_equal(sa.population, sb.population)
    np.testing.assert_array_equal(sa.objectives, sb.objectives)
    assert (sa.generation, sa.evaluations, sa.best_history) == (sb.generation, sb.evaluations, sb.best_history)


def test_checkpoint_round_trips_as_data_without_pickle(tmp_path):
    path = tmp_path / "checkpoint.npz"
    payload = _payload()
    save_checkpoint(path, payload)
    _same(load_checkpoint(path), payload)
    # an npz of plain arrays: readable with pickle disabled, and no pickle stream inside
    with np.load(path, allow_pickle=False) as z:
        assert set(z.files) >= {"meta", "sha256"}
        assert all(z[k].dtype != object for k in z.files)
    with zipfile.ZipFile(path) as z:
        for name in z.namelist():
            assert not z.read(name).startswith(b"\x80"), name  # no pickle protocol header


def test_resumed_rng_continues_the_same_stream(tmp_path):
    rng = np.random.Generator(np.random.PCG64(11))
    rng.random(5)
    save_checkpoint(tmp_path / "c.npz", {"rng": rng.bit_generator.state})
    again = np.random.Generator(np.random.PCG64(0))
    again.bit_generator.state = load_checkpoint(tmp_path / "c.npz")["rng"]
    np.testing.assert_array_equal(again.random(4), rng.random(4))


def test_truncated_checkpoint_is_a_one_line_error_naming_the_file(tmp_path):
    path = tmp_path / "checkpoint.npz"
    save_checkpoint(path, _payload())
    data = path.read_bytes()
    for cut in (0, 10, len(data) // 2, len(data) - 1):
        path.write_bytes(data[:cut])
        with pytest.raises(ValueError) as info:
            load_checkpoint(path)
        assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_bit_flips_never_load_wrong_values(tmp_path):
    """Every single-bit flip either is refused with the file named, or (in zip bookkeeping that
    holds no content) loads the exact original values."""
    path = tmp_path / "checkpoint.npz"
    payload = _payload()
    save_checkpoint(path, payload)
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(0)
    refused = 0
    for pos in rng.choice(len(data) * 8, size=300, replace=False):
        flipped = bytearray(data)
        flipped[pos // 8] ^= 1 << (pos % 8)
        path.write_bytes(bytes(flipped))
        try:
            loaded = load_checkpoint(path)
        except ValueError as exc:
            assert str(path) in str(exc)
            refused += 1
            continue
        _same(loaded, payload)
    assert refused > 200


def test_foreign_files_are_refused_naming_the_file(tmp_path):
    path = tmp_path / "checkpoint.npz"
    foreign = {
        "text": b"hello, not a checkpoint\n",
        "pickle": pickle.dumps({"version": 1, "config": {}}),
        "other npz": None,
    }
    for kind, data in foreign.items():
        if data is None:
            np.savez(path, meta=np.frombuffer(b'{"format": "x"}', dtype=np.uint8), values=np.arange(3))
        else:
            path.write_bytes(data)
        with pytest.raises(ValueError, match="not a usable checkpoint") as info:
            load_checkpoint(path)
        assert str(path) in str(info.value), kind
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_checkpoint(tmp_path / "none.npz")


def test_unregistered_objects_cannot_go_into_a_checkpoint(tmp_path):
    class Opaque:
        pass

    with pytest.raises(TypeError, match="Opaque"):
        save_checkpoint(tmp_path / "c.npz", {"state": Opaque()})
    with pytest.raises(TypeError, match="object array"):
        save_checkpoint(tmp_path / "c.npz", {"a": np.array([object()])})
    assert not (tmp_path / "c.npz").exists()


def test_cmaes_state_is_rebuilt_from_data_and_continues_identically(tmp_path):
    from optimizers.cmaes import CMAESSettings, run_cmaes

    lower, upper = np.zeros(5), np.ones(5)

    def sphere(x):
        return ((x - 0.3) ** 2).sum(axis=1)

    settings = CMAESSettings(evaluations=600, population=6, restarts="ipop")
    full = run_cmaes(sphere, lower, upper, settings, np.random.default_rng(2))
    rng = np.random.default_rng(2)
    stop = {}

    def save_then_stop(state, n=[0]):
        n[0] += 1
        if n[0] == 17:
            save_checkpoint(tmp_path / "c.npz", {"state": state, "rng": rng.bit_generator.state})
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_cmaes(sphere, lower, upper, settings, rng, on_generation=save_then_stop)
    ck = load_checkpoint(tmp_path / "c.npz")
    rng2 = np.random.default_rng(0)
    rng2.bit_generator.state = ck["rng"]
    resumed = run_cmaes(sphere, lower, upper, settings, rng2, state=ck["state"])
    assert resumed.history == full.history and resumed.runs == full.runs
    np.testing.assert_array_equal(resumed.best_unit, full.best_unit)
    assert stop == {}


def test_interrupted_pickles_across_a_process_boundary():
    import signal

    exc = pickle.loads(pickle.dumps(Interrupted(signal.SIGINT)))
    assert isinstance(exc, Interrupted) and exc.signum == signal.SIGINT and "--resume" in str(exc)


# ------------------------------------------------------------------ the optional Nevergrad optimizer
def test_nevergrad_optimizer_finds_a_sphere_and_resumes_from_its_checkpoint(tmp_path):
    pytest.importorskip("nevergrad")
    from optimizers.backends import SerialBackend
    from optimizers.base import FunctionObjective

    assert "nevergrad" in registry.names()
    lower, upper = np.zeros(4), np.ones(4)

    def sphere(x):
        return ((x - 0.7) ** 2).sum(axis=1)

    settings = registry.settings_from("nevergrad", 200, {"method": "TwoPointsDE", "batch": "10"})
    objective = FunctionObjective(sphere, lower, upper)

    def run(state=None, on_step=None, rng=None):
        opt = registry.create("nevergrad", settings, SerialBackend())
        opt.bind(objective)
        return opt.run(rng if rng is not None else np.random.default_rng(5), state, on_step)

    full = run()
    assert full.evaluations == 200 and full.best_objective < 0.05
    assert np.all((full.best_values >= 0) & (full.best_values <= 1))
    rng = np.random.default_rng(5)

    def save_then_stop(state, n=[0]):
        n[0] += 1
        if n[0] == 7:
            save_checkpoint(tmp_path / "c.npz", {"state": state, "rng": rng.bit_generator.state})
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(on_step=save_then_stop, rng=rng)
    ck = load_checkpoint(tmp_path / "c.npz")
    rng2 = np.random.default_rng(0)
    rng2.bit_generator.state = ck["rng"]
    resumed = run(state=ck["state"], rng=rng2)
    assert resumed.history == full.history
    np.testing.assert_array_equal(resumed.best_values, full.best_values)
    with pytest.raises(ValueError, match="method"):
        registry.settings_from("nevergrad", 100, {"method": "NoSuchOptimizer"})
