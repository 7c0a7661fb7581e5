"""CMA-ES on pycma: bounds, budget, restarts, determinism, resume, backends, and the staged run."""

from __future__ import annotations

import json
import math
import pickle

import numpy as np
import pytest

from optimizers.cmaes import (
    CMAESSettings,
    CMAESStageOptimizer,
    default_population,
    run_cmaes,
    to_genes,
    to_unit,
)
from optimizers.random_search import RandomSearchSettings, run_random_search

LOWER = np.array([-5.0, 0.0, 1.0, -2.0])
UPPER = np.array([5.0, 3.0, 2.0, -1.0])


class Sphere:
    """Picklable shifted sphere that records every genome it evaluates."""

    def __init__(self, centre):
        self.centre = np.asarray(centre, dtype=float)
        self.seen: list[np.ndarray] = []

    def __call__(self, x):
        x = np.atleast_2d(x)
        self.seen.append(x.copy())
        return ((x - self.centre) ** 2).sum(axis=1)


class BoxSphere(Sphere):
    """The sphere dressed as a stage objective (bounds, gene names, stage)."""

    stage, gene_names = 1, ("a", "b", "c", "d")
    lower, upper = LOWER, UPPER


def test_default_population_is_pycmas():
    import cma

    for n in (1, 11, 12, 32, 99):
        es = cma.CMAEvolutionStrategy(np.zeros(n), 0.3, {"verbose": -9, "verb_log": 0})
        assert default_population(n) == es.popsize == 4 + math.floor(3 * math.log(n))


def test_unit_transform_maps_box_corners():
    assert np.allclose(to_genes(np.zeros(4), LOWER, UPPER), LOWER)
    assert np.allclose(to_genes(np.ones(4), LOWER, UPPER), UPPER)
    assert np.allclose(to_unit((LOWER + UPPER) / 2, LOWER, UPPER), 0.5)


def test_finds_interior_optimum_within_budget_and_bounds():
    centre = np.array([1.5, 2.0, 1.25, -1.5])
    f = Sphere(centre)
    s = run_cmaes(f, LOWER, UPPER, CMAESSettings(evaluations=3000), np.random.default_rng(1))
    assert s.evaluations <= 3000
    assert s.evaluations == sum(x.shape[0] for x in f.seen)
    seen = np.vstack(f.seen)
    assert np.all(seen >= LOWER) and np.all(seen <= UPPER)
    assert np.allclose(to_genes(s.best_unit, LOWER, UPPER), centre, atol=1e-4)
    assert all(a >= b for a, b in zip(s.history, s.history[1:]))  # best so far never worsens
    assert s.history_evaluations == sorted(s.history_evaluations)


def test_optimum_outside_box_lands_on_its_projection():
    centre = np.array([9.0, -4.0, 1.5, 0.0])  # constrained minimiser of a sphere: the clipped centre
    s = run_cmaes(Sphere(centre), LOWER, UPPER, CMAESSettings(evaluations=3000), np.random.default_rng(2))
    assert np.allclose(to_genes(s.best_unit, LOWER, UPPER), np.clip(centre, LOWER, UPPER), atol=1e-3)


def test_same_seed_same_run_other_seed_other_run():
    settings = CMAESSettings(evaluations=300)
    a = run_cmaes(Sphere(np.zeros(4)), LOWER, UPPER, settings, np.random.default_rng(7))
    b = run_cmaes(Sphere(np.zeros(4)), LOWER, UPPER, settings, np.random.default_rng(7))
    c = run_cmaes(Sphere(np.zeros(4)), LOWER, UPPER, settings, np.random.default_rng(8))
    assert a.history == b.history and np.array_equal(a.best_unit, b.best_unit)
    assert a.history != c.history
    np.random.seed(0)  # pycma samples from its own generator, not numpy's global one
    d = run_cmaes(Sphere(np.zeros(4)), LOWER, UPPER, settings, np.random.default_rng(7))
    assert d.history == a.history


class _Stop(Exception):
    pass


@pytest.mark.parametrize("restarts", ["none", "bipop"])
def test_resume_from_pickled_state_is_bit_identical(restarts):
    settings = CMAESSettings(evaluations=2500, restarts=restarts)
    full = run_cmaes(Sphere(np.ones(4) * 0.5), LOWER, UPPER, settings, np.random.default_rng(3))
    saved = {}

    def stop_after(state, n=[0]):
        n[0] += 1
        if n[0] == 40:
            saved["blob"] = pickle.dumps((state, rng.bit_generator.state))
            raise _Stop

    rng = np.random.default_rng(3)
    with pytest.raises(_Stop):
        run_cmaes(Sphere(np.ones(4) * 0.5), LOWER, UPPER, settings, rng, on_generation=stop_after)
    state, rng_state = pickle.loads(saved["blob"])
    rng2 = np.random.default_rng(0)
    rng2.bit_generator.state = rng_state
    resumed = run_cmaes(Sphere(np.ones(4) * 0.5), LOWER, UPPER, settings, rng2, state=state)
    assert resumed.history == full.history
    assert np.array_equal(resumed.best_unit, full.best_unit)
    assert resumed.runs == full.runs


def test_ipop_doubles_population_and_spends_the_budget():
    lam0 = default_population(4)
    s = run_cmaes(Sphere(np.zeros(4)), LOWER, UPPER, CMAESSettings(evaluations=6000, restarts="ipop"),
                  np.random.default_rng(4))
    pops = [r["population"] for r in s.runs]
    assert len(pops) >= 3
    assert pops == [lam0 * 2**i for i in range(len(pops))]
    assert 6000 - s.evaluations < pops[-1]  # stopped only because the next generation would overrun
    assert sum(r["evaluations"] for r in s.runs) == s.evaluations


def test_bipop_alternates_large_and_small_regimes():
    lam0 = default_population(4)
    s = run_cmaes(Sphere(np.zeros(4)), LOWER, UPPER, CMAESSettings(evaluations=6000, restarts="bipop"),
                  np.random.default_rng(5))
    large = [r for r in s.runs if r["regime"] in ("first", "large")]
    small = [r for r in s.runs if r["regime"] == "small"]
    assert [r["population"] for r in large] == [lam0 * 2**i for i in range(len(large))]
    assert small, "no small-population restart"
    for r in small:
        assert 2 <= r["population"] <= lam0 * 2 ** (len(large) - 1)
        assert 0.25 * 1e-2 <= r["sigma0"] <= 0.25


def test_no_restarts_stops_when_pycma_stops():
    s = run_cmaes(Sphere(np.zeros(4)), LOWER, UPPER, CMAESSettings(evaluations=50000), np.random.default_rng(6))
    assert len(s.runs) == 1 and s.evaluations < 50000 and s.done


def test_diverged_genomes_do_not_break_the_search():
    def f(x):
        out = ((x - np.array([1.0, 1.0, 1.5, -1.5])) ** 2).sum(axis=1)
        return np.where(x[:, 0] > 2.0, np.inf, out)  # a third of the box "diverges"

    s = run_cmaes(f, LOWER, UPPER, CMAESSettings(evaluations=2000), np.random.default_rng(0))
    assert math.isfinite(s.best_objective) and s.best_objective < 1e-3


@pytest.mark.parametrize("kwargs, word", [({"sigma0": 0.0}, "sigma0"), ({"sigma0": 2.0}, "sigma0"),
                                          ({"population": 1}, "population"), ({"restarts": "lipop"}, "restarts"),
                                          ({"x0": "zero"}, "x0"), ({"evaluations": -1}, "evaluations")])
def test_bad_settings_are_named(kwargs, word):
    with pytest.raises(ValueError, match=word):
        CMAESSettings(**kwargs)


def test_budget_below_one_generation_is_refused():
    with pytest.raises(ValueError, match="below one CMA-ES generation"):
        run_cmaes(Sphere(np.zeros(4)), LOWER, UPPER, CMAESSettings(evaluations=5), np.random.default_rng(0))


def test_bad_bounds_name_the_gene():
    with pytest.raises(ValueError, match="knee"):
        run_cmaes(Sphere(np.zeros(2)), [0.0, 1.0], [1.0, 0.5], CMAESSettings(evaluations=10),
                  np.random.default_rng(0), names=("hip", "knee"))


def test_random_search_spends_exactly_the_budget_uniformly_in_bounds():
    f = Sphere(np.zeros(4))
    s = run_random_search(f, LOWER, UPPER, RandomSearchSettings(evaluations=1234, batch=100), np.random.default_rng(0))
    seen = np.vstack(f.seen)
    assert s.evaluations == seen.shape[0] == 1234
    assert np.all(seen >= LOWER) and np.all(seen <= UPPER)
    assert np.allclose(seen.mean(axis=0), (LOWER + UPPER) / 2, atol=0.1 * (UPPER - LOWER))
    assert s.best_objective == pytest.approx(f(seen).min())


def test_process_backend_gives_the_serial_result():
    from optimizers.backends import make_backend

    results = []
    for name in ("serial", "process"):
        with make_backend(name, workers=2) as pool:
            opt = CMAESStageOptimizer(CMAESSettings(evaluations=400), pool, progress=False)
            results.append(opt(BoxSphere(np.zeros(4)), np.random.default_rng(9), None, lambda s: None))
    assert np.array_equal(results[0][0], results[1][0]) and results[0][2] == results[1][2]


# ---------------------------------------------------------------- the staged protocol, end to end

def _run(out, evaluations=60, plan="staged", optimizer=None, resume=False):
    from optimizers.jobs import stage_budget
    from optimizers.protocol import RunConfig, run_protocol

    settings = CMAESSettings(evaluations=stage_budget(evaluations, plan), population=6)
    cfg = RunConfig(gait="straight", seed=0, plan=plan, settings=settings)
    make = optimizer or (lambda pool: CMAESStageOptimizer(settings, pool, progress=False, checkpoint_every=1))
    return run_protocol(cfg, out, progress=False, figures=False, optimizer=make, resume=resume)


def test_staged_run_writes_the_ga_result_schema(tmp_path):
    from nao_cpg_env.networks import paper_network

    result = _run(tmp_path)
    net = paper_network("straight")
    assert [s["stage"] for s in result["stages"]] == [1, 2, 3, 4, 5]
    assert result["gene_names"] == list(net.gene_names) and len(result["genome"]) == net.n_genes
    assert all(s["evaluations"] <= 12 for s in result["stages"])
    assert np.all(np.asarray(result["genome"]) >= net.lower) and np.all(np.asarray(result["genome"]) <= net.upper)
    on_disk = json.loads((tmp_path / "result.json").read_text())
    assert on_disk["optimizer"] == "CMA-ES" and on_disk["settings"]["settings"]["population"] == 6
    assert (tmp_path / "table.md").is_file()


def test_killed_staged_run_resumes_to_the_same_genome(tmp_path):
    full = _run(tmp_path / "full", evaluations=150)

    class Killer(CMAESStageOptimizer):
        calls = 0

        def __call__(self, objective, rng, state, on_step):
            def step(s):
                on_step(s)
                Killer.calls += 1
                if Killer.calls == 7:  # in stage 2, after its checkpoint
                    raise _Stop

            return super().__call__(objective, rng, state, step)

    settings = CMAESSettings(evaluations=30, population=6)
    with pytest.raises(_Stop):
        _run(tmp_path / "killed", evaluations=150,
             optimizer=lambda pool: Killer(settings, pool, progress=False, checkpoint_every=1))
    resumed = _run(tmp_path / "killed", evaluations=150, resume=True)
    assert resumed["genome"] == full["genome"]
    assert [s["history"] for s in resumed["stages"]] == [s["history"] for s in full["stages"]]


# ------------------------------------------------------------ starting from a known genome
def test_cmaes_started_at_a_genome_samples_its_first_generation_around_it():
    start = np.array([4.0, 0.5, 1.9, -1.1])
    f = Sphere(start)
    run_cmaes(f, LOWER, UPPER, CMAESSettings(evaluations=8, population=8, sigma0=0.01), np.random.default_rng(0), start=start)
    first = f.seen[0]
    assert np.abs(first - start).max() < 0.1 * (UPPER - LOWER).max()
    with pytest.raises(ValueError, match="start must be 4"):
        run_cmaes(f, LOWER, UPPER, CMAESSettings(evaluations=8), np.random.default_rng(0), start=start[:3])


def test_x0_base_starts_every_restart_at_the_objectives_current_genes():
    """``x0="base"``: a stage being refined starts at the genes its objective's genome has (clipped into the
    box), every restart too; an objective without a genome is refused by name."""
    from optimizers.backends import SerialBackend

    class Refined(BoxSphere):
        base_genome = np.array([9.0, 4.0, 0.5, 1.5, -1.5, 7.0])  # genes 1..4 are free; 0.5 lies below its box
        genes = np.array([1, 2, 3, 4])

    f = Refined(np.zeros(4))
    opt = CMAESStageOptimizer(CMAESSettings(evaluations=3000, x0="base", restarts="ipop", sigma0=0.3), SerialBackend(),
                              progress=False)
    opt.bind(f)
    state = opt.run(np.random.default_rng(1))
    start = np.clip(Refined.base_genome[Refined.genes], LOWER, UPPER)
    assert len(state.runs) >= 2
    for run in state.runs:
        np.testing.assert_allclose(run["x0"], to_unit(start, LOWER, UPPER))
    with pytest.raises(ValueError, match="base genome"):
        CMAESStageOptimizer(CMAESSettings(x0="base"), SerialBackend(), progress=False).bind(BoxSphere(np.zeros(4)))


def test_random_search_around_a_start_stays_near_it_and_in_bounds():
    start = np.array([4.9, 0.1, 1.5, -1.5])
    f = Sphere(start)
    state = run_random_search(f, LOWER, UPPER, RandomSearchSettings(evaluations=400, batch=100, spread=0.05),
                              np.random.default_rng(0), start=start)
    seen = np.concatenate(f.seen)
    assert seen.shape == (400, 4) and np.all(seen >= LOWER) and np.all(seen <= UPPER)
    sd = (seen - start).std(axis=0) / (UPPER - LOWER)
    assert np.all(sd < 0.06)  # clipping at the box only narrows the spread
    assert state.best_objective == pytest.approx(f(state.best_values[None, :])[0])
