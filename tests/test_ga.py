"""Tests of the staged GA (optimizers/): operators, fitness, staging, checkpoint/resume, backends, CLI."""

from __future__ import annotations

import json
import os
import pickle
import signal
from pathlib import Path

import numpy as np
import pytest

from nao_cpg_env.networks import paper_network
from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.metrics import relative_error, relative_error_shifted
from optimizers.backends import make_backend
from optimizers.checkpoint import Interrupted, load_checkpoint
from optimizers.encoding import BinaryCodec
from optimizers.fitness import CPGObjective, FitWindow, PeriodicReference, detect_period, load_periodic_reference
from optimizers.ga import DedupEvaluate, GASettings, GAStageOptimizer, best_individual, run_ga
from optimizers.operators import (
    bit_flip_mutation, bit_flip_probability, linear_ranking, reinsert_over_worst,
    single_point_crossover, stochastic_universal_sampling,
)
from optimizers.staging import StagedRun, stage_plans

DATA = Path(__file__).parent / "data"


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def net():
    return paper_network("straight")


@pytest.fixture(scope="module")
def synthetic(net):
    """(genome, reference): a grid genome on a 3.75 s limit cycle, and its own outputs folded as the reference."""
    d = json.loads((DATA / "synthetic_straight.json").read_text())
    genome = net.from_dict(dict(zip(d["gene_names"], d["genome"])))
    t = net.times(60.0)
    y = net.simulate(genome, 60.0)[0]
    ref = PeriodicReference.from_recording(t[t > 30], y[t > 30], CPG_JOINTS, period=d["period"])
    return genome, ref


def sine_reference(period=3.0, duration=18.0, dt=0.01, delay=0.0):
    t = np.arange(0.0, duration, dt)
    cols = [0.4 * np.sin(2 * np.pi * (t - delay) / period + k) + 0.1 * np.cos(4 * np.pi * (t - delay) / period) + 0.2 * k
            for k in range(8)]
    return t, np.stack(cols, axis=1)


# ------------------------------------------------------------------ encoding
def test_codec_maps_extreme_bit_strings_to_bounds_and_round_trips_grid_values():
    codec = BinaryCodec(np.array([-1.0, 0.0]), np.array([1.0, 20.0]), bits=10)
    assert codec.n_bits == 20
    np.testing.assert_allclose(codec.decode(np.zeros((1, 20), np.uint8))[0], [-1.0, 0.0])
    np.testing.assert_allclose(codec.decode(np.ones((1, 20), np.uint8))[0], [1.0, 20.0])
    # 1000000000 is 512 of 1023 levels
    bits = np.zeros(20, np.uint8)
    bits[0] = 1
    assert codec.decode(bits)[0] == pytest.approx(-1.0 + 2.0 * 512 / 1023)
    rng = np.random.default_rng(0)
    chrom = rng.integers(0, 2, (50, 20), dtype=np.uint8)
    np.testing.assert_array_equal(codec.encode(codec.decode(chrom)), chrom)


def test_codec_names_bad_gene_and_bad_chromosome_length():
    with pytest.raises(ValueError, match="'b'"):
        BinaryCodec(np.array([0.0, 2.0]), np.array([1.0, 1.0]), names=("a", "b"))
    codec = BinaryCodec(np.zeros(3), np.ones(3), bits=4)
    with pytest.raises(ValueError, match="12"):
        codec.decode(np.zeros((2, 11), np.uint8))


# ----------------------------------------------------------------- operators
def test_linear_ranking_gives_pressure_to_best_and_shares_ties():
    fit = linear_ranking(np.array([3.0, 1.0, 2.0, np.inf, 0.5]))
    assert fit[4] == pytest.approx(2.0) and fit[3] == pytest.approx(0.0)
    assert fit.sum() == pytest.approx(5.0)  # linear ranking preserves the mean fitness 1
    assert fit[4] > fit[1] > fit[2] > fit[0] > fit[3]
    tied = linear_ranking(np.array([1.0, 1.0, 2.0]))
    assert tied[0] == tied[1] and tied.sum() == pytest.approx(3.0)


def test_sus_selects_each_individual_floor_or_ceil_of_its_expected_count():
    rng = np.random.default_rng(1)
    fit = rng.random(37) * 3
    for _ in range(20):
        chosen = stochastic_universal_sampling(fit, 23, rng)
        counts = np.bincount(chosen, minlength=37)
        expected = 23 * fit / fit.sum()
        assert chosen.size == 23
        assert np.all(counts >= np.floor(expected) - 1e-9) and np.all(counts <= np.ceil(expected) + 1e-9)


def test_single_point_crossover_swaps_tails_of_pairs_and_keeps_every_bit():
    rng = np.random.default_rng(2)
    a = np.zeros((1, 30), np.uint8)
    b = np.ones((1, 30), np.uint8)
    kids = single_point_crossover(np.vstack([a, b, a]), 1.0, rng)
    cut = int(np.argmax(kids[0]))
    assert 1 <= cut <= 29
    np.testing.assert_array_equal(kids[0], np.r_[np.zeros(cut), np.ones(30 - cut)])
    np.testing.assert_array_equal(kids[1], 1 - kids[0])
    np.testing.assert_array_equal(kids[2], a[0])  # odd row copied
    pop = rng.integers(0, 2, (40, 30), dtype=np.uint8)
    out = single_point_crossover(pop, 0.7, rng)
    np.testing.assert_array_equal(out[0::2] + out[1::2], pop[0::2] + pop[1::2])  # bits only move within a pair
    np.testing.assert_array_equal(single_point_crossover(pop, 0.0, rng), pop)


def test_mutation_rate_readings_and_empirical_flip_rate():
    assert bit_flip_probability(0.5, "per-chromosome", 110) == pytest.approx(0.5 / 110)
    assert bit_flip_probability(0.5, "per-bit", 110) == 0.5
    assert bit_flip_probability(0.5, "per-gene", 110, bits_per_gene=10) == pytest.approx(0.05)
    with pytest.raises(ValueError, match="mutation mode"):
        bit_flip_probability(0.5, "per-individual", 110)
    rng = np.random.default_rng(3)
    pop = rng.integers(0, 2, (400, 250), dtype=np.uint8)
    np.testing.assert_array_equal(bit_flip_mutation(pop, 0.0, rng), pop)
    flipped = np.mean(bit_flip_mutation(pop, 0.02, rng) != pop)
    assert flipped == pytest.approx(0.02, abs=0.002)  # 100 000 bits: sd 0.00044


def test_reinsertion_replaces_the_worst_and_keeps_the_best_parents():
    parents = np.arange(5, dtype=np.uint8)[:, None] * np.ones((1, 3), np.uint8)
    obj = np.array([0.5, 0.1, np.nan, 0.3, 0.9])
    kids = np.full((3, 3), 7, np.uint8)
    pop, new_obj = reinsert_over_worst(parents, obj, kids, np.array([1.0, 2.0, 3.0]))
    assert {0.1, 0.3} <= set(new_obj.tolist())  # the two best parents survive
    assert sorted(new_obj.tolist()) == [0.1, 0.3, 1.0, 2.0, 3.0]
    assert (pop == 7).all(axis=1).sum() == 3


def test_generation_gap_gives_the_paper_budget():
    s = GASettings()
    assert (s.population, s.generations, s.offspring) == (200, 500, 180)
    assert s.evaluations == 200 + 500 * 180
    joint = GASettings.with_evaluations(5 * s.evaluations)
    assert joint.evaluations <= 5 * s.evaluations < joint.evaluations + joint.offspring
    with pytest.raises(ValueError, match="generation gap"):
        GASettings(generation_gap=1.5)


# ---------------------------------------------------------------- GA engine
def _sphere_problem():
    codec = BinaryCodec(np.full(6, -5.0), np.full(6, 5.0), bits=10)
    optimum = codec.decode(np.random.default_rng(9).integers(0, 2, codec.n_bits))  # a grid point

    def sphere(values):
        return np.sum((values - optimum) ** 2, axis=1)

    return codec, optimum, sphere


def test_ga_finds_known_optimum_monotonically_and_reproducibly():
    codec, optimum, sphere = _sphere_problem()
    settings = GASettings(population=60, generations=150, mutation_mode="per-chromosome")
    a = run_ga(sphere, codec, settings, np.random.default_rng(5))
    b = run_ga(sphere, codec, settings, np.random.default_rng(5))
    c = run_ga(sphere, codec, settings, np.random.default_rng(6))
    assert a.best_objective < 0.05  # from ~50 for random points
    assert np.all(np.diff(a.best_history) <= 0)  # the best parents always survive (gap < 1)
    assert a.evaluations == settings.evaluations
    np.testing.assert_array_equal(a.population, b.population)
    assert not np.array_equal(a.population, c.population)
    ind = best_individual(a)
    assert ind.fitness.values == (a.best_objective,)
    assert pickle.loads(pickle.dumps(ind)) == ind  # creator types at module level pickle


def test_dedup_evaluates_each_distinct_chromosome_once_with_unchanged_results():
    calls = []

    def f(chrom):
        calls.append(chrom.shape[0])
        return chrom.sum(axis=1).astype(float)

    dedup = DedupEvaluate(f)
    chrom = np.random.default_rng(0).integers(0, 2, (10, 12), dtype=np.uint8)
    batch = np.vstack([chrom, chrom[:4]])
    np.testing.assert_array_equal(dedup(batch), batch.sum(axis=1))
    np.testing.assert_array_equal(dedup(chrom[::-1]), chrom[::-1].sum(axis=1))
    assert dedup.simulations == 10


# ----------------------------------------------------------------- fitness
def test_shifted_relative_error_equals_relative_error_at_each_shift():
    rng = np.random.default_rng(4)
    y = rng.normal(size=(3, 50, 2))
    refs = rng.normal(size=(7, 50, 2)) + 1.0
    got = relative_error_shifted(y, refs)
    for s in range(7):
        np.testing.assert_allclose(got[:, s], relative_error(y, refs[s]), rtol=1e-10)


def test_detect_period_and_fold_recover_a_known_periodic_signal():
    t, y = sine_reference(period=2.7, duration=30.0)
    assert detect_period(t, y) == pytest.approx(2.7, abs=1e-4)
    ref = PeriodicReference.from_recording(t, y, CPG_JOINTS)
    tt = np.linspace(10.0, 15.0, 77)
    _, truth = sine_reference(period=2.7, duration=100.0)
    np.testing.assert_allclose(ref.at(tt), np.stack([np.interp(tt, np.arange(0, 100, 0.01), truth[:, j]) for j in range(8)], 1), atol=2e-4)


def test_reference_without_a_cpg_joint_names_it(net):
    t, y = sine_reference()
    names = list(CPG_JOINTS)
    names[3] = "LAnkleRoll"
    with pytest.raises(ValueError, match="LAnklePitch"):
        PeriodicReference.from_recording(t, y, names)


def test_periodic_fast_shift_search_equals_the_general_one(net, synthetic):
    genome, _ = synthetic
    t, y = sine_reference(period=3.0)
    window = FitWindow.build(net, PeriodicReference.from_recording(t, y, CPG_JOINTS, period=3.0))
    obj = CPGObjective(net, window, net.stage_genes(1), genome, stage=1, search_shift=True)
    assert obj._search.periodic  # 3 s = 300 steps: the circular-correlation path
    rng = np.random.default_rng(0)
    out = rng.normal(size=(5, window.times.size, 2))
    general = relative_error_shifted(out, np.stack([window.target(s, obj.joints) for s in obj.shifts]))
    np.testing.assert_allclose(obj._search.mean_errors(out), general.mean(axis=-1), rtol=1e-9, atol=1e-12)
    # the circular-correlation targets are the reference delayed by each candidate shift
    for m in (0, 7, 150):
        np.testing.assert_allclose(obj._search.target(m), window.target(obj.shifts[m], obj.joints), atol=1e-12)


def test_known_optimum_scores_near_zero_and_stage_equals_whole_network(net, synthetic):
    genome, ref = synthetic
    window = FitWindow.build(net, ref)
    rng = np.random.default_rng(1)
    for k in range(1, 6):
        genes = np.array(net.stage_genes(k))
        staged = CPGObjective(net, window, genes, genome, stage=k)
        whole = CPGObjective(net, window, genes, genome, stage=None, joints=net.stage_joints(k))
        values = np.vstack([genome[genes], net.lower[genes] + rng.random((4, genes.size)) * (net.upper[genes] - net.lower[genes])])
        e_stage, e_whole = staged(values), whole(values)
        assert e_stage[0] < 1e-2, f"stage {k}: the generating genome should fit its own outputs"
        assert np.all(e_stage[1:] > 10 * e_stage[0])
        finite = np.isfinite(e_stage)
        # one-way coupling: simulating only stage k's oscillators changes nothing
        np.testing.assert_allclose(e_stage[finite], e_whole[finite], rtol=1e-12)


def test_phase_search_recovers_a_known_delay(net, synthetic):
    genome, ref = synthetic
    delay = 0.73
    shifted = PeriodicReference(ref.period, ref.phase_time + delay, ref.cycle)  # at(t) = ref.at(t - delay)
    window = FitWindow.build(net, shifted)
    obj = CPGObjective(net, window, net.stage_genes(1), genome, stage=1, search_shift=True)
    best, err = obj.best_shifts(genome[np.array(net.stage_genes(1))][None, :])
    # target(s) = shifted.at(t - s) = ref.at(t - delay - s) matches the genome's own outputs at s = -delay (mod P)
    assert best[0] == pytest.approx(ref.period - delay, abs=0.006) and err[0] < 1e-2
    fixed = CPGObjective(net, window, net.stage_genes(1), genome, stage=1)
    assert fixed(genome[np.array(net.stage_genes(1))][None, :])[0] > 0.1


# --------------------------------------------------------- staging + resume
def _staged(net, ref, genome, tmp, seed=3, settings=None, optimizer=None):
    settings = settings or GASettings(population=20, generations=6)
    window = FitWindow.build(net, ref)
    config = {"settings": settings.to_dict(), "seed": seed}
    return StagedRun(net, window, genome, stage_plans(net), optimizer or GAStageOptimizer(settings, make_backend("serial"), progress=False),
                     seed, Path(tmp) / "checkpoint.npz", phase_search=True, config=config)


class _StopAfter:
    """Wraps an optimizer; after ``n`` steps in total it delivers SIGINT to this process."""

    def __init__(self, inner, n):
        self.inner, self.n, self.count = inner, n, 0

    def __call__(self, objective, rng, state, on_step):
        def step(s):
            self.count += 1
            if self.count == self.n:
                os.kill(os.getpid(), signal.SIGINT)
            on_step(s)

        return self.inner(objective, rng, state, step)


def test_interrupted_run_resumes_bit_identically(net, synthetic, tmp_path):
    genome, ref = synthetic
    g_full, r_full = _staged(net, ref, genome, tmp_path / "a").run()
    assert [r.stage for r in r_full] == [1, 2, 3, 4, 5]
    assert sorted(sum((r.genes for r in r_full), [])) == sorted(net.gene_names)
    settings = GASettings(population=20, generations=6)
    stopper = _StopAfter(GAStageOptimizer(settings, make_backend("serial"), progress=False), n=7 + 3)  # stage 2, gen 2
    with pytest.raises(Interrupted):
        _staged(net, ref, genome, tmp_path / "b", optimizer=stopper).run()
    ck = load_checkpoint(tmp_path / "b" / "checkpoint.npz")
    assert len(ck["results"]) == 1 and ck["current"]["state"].generation == 2
    g_res, r_res = _staged(net, ref, genome, tmp_path / "b").run(resume=True)
    np.testing.assert_array_equal(g_res, g_full)
    assert [r.relative_error for r in r_res] == [r.relative_error for r in r_full]
    assert [r.history for r in r_res] == [r.history for r in r_full]


def test_resume_refuses_other_settings_and_missing_checkpoint(net, synthetic, tmp_path):
    genome, ref = synthetic
    _staged(net, ref, genome, tmp_path, settings=GASettings(population=10, generations=1)).run()
    with pytest.raises(ValueError, match="other settings"):
        _staged(net, ref, genome, tmp_path, settings=GASettings(population=12, generations=1)).run(resume=True)
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        _staged(net, ref, genome, tmp_path / "none").run(resume=True)


def test_circular_plan_freezes_inhibition_at_the_straight_genome():
    from optimizers.protocol import RunConfig, base_genome

    circ = paper_network("circular")
    genome, frozen, _ = base_genome(RunConfig(gait="circular"), circ)
    assert frozen.size == circ.count()["inhibition"] == 57
    plans = stage_plans(circ, frozen)
    free = np.concatenate([p.genes for p in plans])
    assert free.size == 48 and not set(free.tolist()) & set(frozen.tolist())
    joint = stage_plans(circ, frozen, "joint")[0]
    assert joint.stage is None and joint.genes.size == 48 and joint.joints.size == 8


def test_circular_inhibition_fit_frees_each_stage_s_own_connections():
    from optimizers.protocol import RunConfig, base_genome

    circ = paper_network("circular")
    genome, frozen, source = base_genome(RunConfig(gait="circular", circular_inhibition="fit"), circ)
    assert frozen.size == 0 and source is None
    plans = stage_plans(circ, frozen)
    free = np.concatenate([p.genes for p in plans])
    assert free.size == circ.n_genes == 105 and np.unique(free).size == 105  # every gene in exactly one stage
    inhibition = {i for i, k in enumerate(circ.gene_kinds) if k == "inhibition"}
    for plan in plans:  # a stage's connections are those into its own oscillators (one-way coupling kept)
        targets = {circ.gene_names[i].split("[")[1].split("_")[0] for i in plan.genes if i in inhibition}
        assert targets and targets <= {circ.oscillator_names[j] for j in plan.joints}
    for bad, message in ((dict(gait="straight", circular_inhibition="fit"), "circular gait only"),
                         (dict(gait="circular", circular_inhibition="free"), "must be one of"),
                         (dict(gait="circular", circular_inhibition="fit", straight_genome="x.json"), "none is frozen")):
        with pytest.raises(ValueError, match=message):
            RunConfig(**bad)


def test_rhythm_run_labels_keep_the_paper_s_folders_and_name_each_option():
    from optimizers.rhythm import run_label

    assert run_label("cycle") == "cycle" and run_label("cycle", "retime") == "cycle_retime"
    assert run_label("cycle", "retime", 0.05, "fit") == "cycle_retime_peak0.05_inhibitionfit"


# ---------------------------------------------------------------- backends
def test_process_backend_equals_serial(net, synthetic):
    genome, ref = synthetic
    window = FitWindow.build(net, ref)
    genes = np.array(net.stage_genes(2))
    obj = CPGObjective(net, window, genes, genome, stage=2)
    values = net.lower[genes] + np.random.default_rng(2).random((9, genes.size)) * (net.upper[genes] - net.lower[genes])
    serial = make_backend("serial").map_rows(obj, values)
    with make_backend("process", workers=2) as pool:
        parallel = pool.map_rows(obj, values)
    np.testing.assert_array_equal(parallel, serial)


def test_ray_backend_equals_serial(net, synthetic):
    ray = pytest.importorskip("ray")
    genome, ref = synthetic
    window = FitWindow.build(net, ref)
    genes = np.array(net.stage_genes(4))
    obj = CPGObjective(net, window, genes, genome, stage=4)
    values = net.lower[genes] + np.random.default_rng(3).random((6, genes.size)) * (net.upper[genes] - net.lower[genes])
    serial = make_backend("serial").map_rows(obj, values)
    try:
        with make_backend("ray", workers=2) as pool:
            np.testing.assert_array_equal(pool.map_rows(obj, values), serial)
    finally:
        ray.shutdown()


def test_unknown_backend_is_a_clear_error():
    with pytest.raises(ValueError, match="backend"):
        make_backend("mpi")


# ---------------------------------------------------------------------- CLI
def _fit_command():
    """``nao-cpg fit`` in-process: ``.main(argv)`` returns the exit status."""
    from types import SimpleNamespace

    from optimizers.commands import main

    return SimpleNamespace(main=lambda argv: main(["fit", *argv]))


def test_run_ga_cli_writes_the_result_files(tmp_path):
    run_ga_cli = _fit_command()
    out = tmp_path / "run"
    rc = run_ga_cli.main(["--gait", "straight", "--seed", "1", "--population", "8", "--generations", "1",
                          "--out", str(out), "--no-progress"])
    assert rc == 0
    result = json.loads((out / "result.json").read_text())
    assert len(result["genome"]) == len(result["gene_names"]) == 99
    assert [s["stage"] for s in result["stages"]] == [1, 2, 3, 4, 5]
    assert set(result["stages"][0]) >= {"stage", "genes", "relative_error", "relative_error_per_joint", "evaluations", "seconds"}
    assert result["stages"][0]["evaluations"] == 8 + 1 * 7
    for name in ("table.md", "table.csv", "inhibition.csv", "fit.png", "convergence.png", "limit_cycle.png", "checkpoint.npz"):
        assert (out / name).is_file(), name
    assert set(result["limit_cycle"]) >= {"period", "reference_period", "late_window", "relative_error_late_mean"}
    rc = run_ga_cli.main(["--gait", "straight", "--reference", str(tmp_path / "missing.csv"), "--out", str(out), "--no-progress"])
    assert rc == 2


def test_a_stage_whose_every_genome_diverges_is_a_clear_error(net, synthetic):
    genome, ref = synthetic
    plan = stage_plans(net)[0]

    def diverging(objective, rng, state, on_step):
        wild = np.asarray(objective.upper, dtype=float).copy()
        wild[[i for i, n in enumerate(objective.gene_names) if n.startswith("W[")]] = -12.0  # all excitation
        return wild, 1, [np.inf]

    with pytest.raises(ValueError, match="stage 1: the best of the 1 genomes evaluated makes the CPG diverge"):
        StagedRun(net, FitWindow.build(net, ref), genome, [plan], diverging, 0).run()


def test_fit_window_option_sets_what_the_errors_cover(tmp_path, capsys):
    run_ga_cli = _fit_command()
    out = tmp_path / "run"
    args = ["--gait", "straight", "--population", "6", "--generations", "1", "--out", str(out), "--no-progress", "--no-figures"]
    assert run_ga_cli.main(args + ["--fit-window", "4", "7"]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["settings"]["window"] == [4.0, 7.0]
    # the reported whole-network error is the relative error over 4-7 s, recomputed here independently
    net = paper_network("straight")
    genome = np.array(result["genome"])
    t = net.times(7.0)
    inside = (t >= 4.0 - 1e-9) & (t <= 7.0 + 1e-9)
    window = FitWindow.build(net, load_periodic_reference("straight"), (4.0, 7.0))
    y = net.simulate(genome, 7.0)[0][inside]
    err = relative_error(y, window.target(result["reference"]["shift"]))
    assert result["relative_error_mean"] == pytest.approx(float(np.mean(err)), rel=1e-9)
    assert run_ga_cli.main(args + ["--fit-window", "7", "4"]) == 2
    assert "fit window" in capsys.readouterr().err


def test_limit_cycle_of_a_cpg_fitted_to_its_own_output_has_its_period_and_no_drift(net, synthetic):
    from optimizers.results import limit_cycle

    genome, ref = synthetic
    lc = limit_cycle(net, FitWindow.build(net, ref), genome, 0.0)
    assert lc["period"] == pytest.approx(ref.period, rel=1e-3)
    assert abs(lc["phase_drift_per_cycle"]) < 1e-3
    assert lc["relative_error_late_mean"] < 0.02 and lc["relative_error_late_best_shift_mean"] < 0.02
    # the reference delayed by a third of a cycle: the late error at the kept shift is large, at its own best shift not
    delayed = PeriodicReference(ref.period, ref.phase_time + ref.period / 3, ref.cycle)
    lc = limit_cycle(net, FitWindow.build(net, delayed), genome, 0.0)
    assert lc["relative_error_late_mean"] > 0.3 and lc["relative_error_late_best_shift_mean"] < 0.02


def test_limit_cycle_of_a_diverging_cpg_says_so(net, synthetic):
    from optimizers.results import limit_cycle

    genome, ref = synthetic
    wild = genome.copy()
    wild[[i for i, k in enumerate(net.gene_kinds) if k == "inhibition"]] = -12.0  # all excitation
    lc = limit_cycle(net, FitWindow.build(net, ref), wild, 0.0)
    assert lc["period"] is None and lc["relative_error_late_mean"] is None and "diverged" in lc["error"]
    json.dumps(lc, allow_nan=False)  # no NaN or inf reaches result.json


def test_limit_cycle_figure_of_a_diverging_cpg_is_drawn(net, synthetic, tmp_path):
    from optimizers.results import plot_limit_cycle

    genome, ref = synthetic
    wild = genome.copy()
    wild[[i for i, k in enumerate(net.gene_kinds) if k == "inhibition"]] = -12.0
    plot_limit_cycle(tmp_path / "lc.png", net, FitWindow.build(net, ref), wild, 0.0, "diverging")
    assert (tmp_path / "lc.png").stat().st_size > 0


def test_limit_cycle_period_scales_with_the_time_constants_and_the_drift_shows_late(net, synthetic):
    from optimizers.results import limit_cycle

    genome, ref = synthetic
    slow = genome.copy()
    taus = [i for i, n in enumerate(net.gene_names) if n.endswith((".tau1", ".tau2"))]
    slow[taus] *= 1.1  # the Matsuoka equations rescale in time: every period 10 % longer
    lc = limit_cycle(net, FitWindow.build(net, ref), slow, 0.0)
    assert lc["period"] == pytest.approx(1.1 * ref.period, rel=5e-3)
    assert lc["phase_drift_per_cycle"] == pytest.approx(1 / 1.1 - 1, abs=5e-3)
    assert lc["relative_error_late_mean"] > 0.2


# ------------------------------------------------------------ physics stage
def test_ga_started_from_a_seed_genome_never_gets_worse_than_it():
    codec, optimum, sphere = _sphere_problem()
    seed_chrom = codec.encode(optimum + 0.5)
    start = np.tile(seed_chrom, (20, 1))
    state = run_ga(sphere, codec, GASettings(population=20, generations=5), np.random.default_rng(0), initial_population=start)
    assert state.best_objective <= sphere(codec.decode(seed_chrom)[None, :])[0]


def test_walk_objective_fit_term_is_the_capped_fit_error(net):
    pytest.importorskip("mujoco")
    from optimizers.protocol import WalkObjective, base_genome, RunConfig
    from nao_cpg_env import evaluate_population

    genome, _, _ = base_genome(RunConfig(), net)
    genes = np.arange(net.n_genes)
    walk = WalkObjective(net, "straight", genes, genome, fit_weight=0.0, n_cycles=1)
    both = WalkObjective(net, "straight", genes, genome, fit_weight=1.0, n_cycles=1)
    fit_error = evaluate_population(genome[None, :], "straight", n_cycles=1)[0]["fit_error"]
    diff = both(genome[None, :])[0] - walk(genome[None, :])[0]
    assert diff == pytest.approx(min(fit_error, 10.0), rel=1e-9)


def test_physics_stage_resumed_from_its_checkpoint_equals_an_uninterrupted_run(net, tmp_path, monkeypatch):
    pytest.importorskip("mujoco")
    from optimizers import protocol
    from optimizers.protocol import RunConfig, base_genome, optimize_walk

    monkeypatch.setattr(protocol, "WALK_POPULATION", 4)
    monkeypatch.setattr(protocol, "WALK_GENERATIONS", 3)
    cfg = RunConfig(fitness="walk", seed=3)
    genome, frozen, _ = base_genome(cfg, net)
    whole, whole_info = optimize_walk(cfg, net, genome, frozen, "serial", 1, None, False)

    real_save, saves = protocol.save_checkpoint, []

    def save_then_stop(path, payload):
        real_save(path, payload)
        saves.append(path)
        if len(saves) == 2:  # killed after generation 1's checkpoint
            raise Interrupted(signal.SIGTERM)

    ck = tmp_path / protocol.WALK_CHECKPOINT_NAME
    monkeypatch.setattr(protocol, "save_checkpoint", save_then_stop)
    with pytest.raises(Interrupted):
        optimize_walk(cfg, net, genome, frozen, "serial", 1, None, False, checkpoint_path=ck)
    monkeypatch.setattr(protocol, "save_checkpoint", real_save)
    assert load_checkpoint(ck)["state"].generation == 1
    resumed, info = optimize_walk(cfg, net, genome, frozen, "serial", 1, None, False, checkpoint_path=ck, resume=True)
    np.testing.assert_array_equal(resumed, whole)
    assert info["history"] == whole_info["history"] and info["evaluations"] == whole_info["evaluations"]
    other = genome.copy()
    other[0] += 1e-6
    with pytest.raises(ValueError, match="another fit genome"):
        optimize_walk(cfg, net, other, frozen, "serial", 1, None, False, checkpoint_path=ck, resume=True)
    from nao_cpg_env import robustness

    monkeypatch.setattr(robustness, "ROBUSTNESS_VERSION", robustness.ROBUSTNESS_VERSION + "-next")
    with pytest.raises(ValueError, match="benchmark version"):  # its walking figures may mean another thing
        optimize_walk(cfg, net, genome, frozen, "serial", 1, None, False, checkpoint_path=ck, resume=True)


def test_gray_code_neighbouring_levels_differ_in_one_bit_and_round_trip():
    codec = BinaryCodec(np.zeros(1), np.full(1, 1023.0), bits=10, coding="gray")
    levels = np.arange(1024.0)[:, None]
    bits = codec.encode(levels)
    assert np.all(np.abs(np.diff(bits.astype(int), axis=0)).sum(axis=1) == 1)
    np.testing.assert_array_equal(codec.decode(bits), levels)
    # the same bit strings mean other values in plain binary (3 = 0b11 is Gray for 2)
    plain = BinaryCodec(np.zeros(1), np.full(1, 1023.0), bits=10)
    assert plain.decode(codec.encode(np.array([[2.0]])))[0, 0] == 3.0
    with pytest.raises(ValueError, match="coding"):
        BinaryCodec(np.zeros(1), np.ones(1), coding="excess-3")
    with pytest.raises(ValueError, match="coding"):
        GASettings(coding="grey")


def test_stage_spread_variants_name_ga_settings_and_reject_unknown_ones():
    from optimizers import stage_spread as module

    kw = module.parse_variant("gray,pressure=1.5,generations=100,per-chromosome")
    assert kw == {"coding": "gray", "selective_pressure": 1.5, "generations": 100, "mutation_mode": "per-chromosome"}
    assert isinstance(kw["generations"], int)
    GASettings(**kw)
    with pytest.raises(ValueError, match="'elitism' is not a GA setting"):
        module.parse_variant("elitism=2")
    # the CMA-ES variants get the default GA's budget of evaluations per stage
    optimizer, settings = module.stage_optimizer("cmaes-ipop", None)
    assert optimizer.label == "CMA-ES" and settings["restarts"] == "ipop"
    assert settings["evaluations"] == GASettings().population + GASettings().offspring * GASettings().generations


def test_reproduce_paper_aggregates_the_per_seed_runs(tmp_path, monkeypatch):
    from optimizers.commands import main as nao_cpg

    out = tmp_path / "repro"
    argv = ["reproduce", "--population", "20", "--generations", "2", "--seeds", "0", "1", "--compare", "--no-walk",
            "--out", str(out)]
    assert nao_cpg(argv) == 0
    summary = json.loads((out / "reproduction.json").read_text())
    net = paper_network("straight")
    runs = [json.loads((out / "straight" / f"seed_{s}" / "result.json").read_text()) for s in (0, 1)]
    for k in range(5):
        joints = [net.joint_names[j] for j in net.stage_joints(k + 1)]
        per_seed = [np.mean([r["relative_error_full_network"][j] for j in joints]) for r in runs]
        assert summary["variants"]["straight"]["stage_mean"][k] == pytest.approx(np.mean(per_seed), rel=1e-12)
    lc = summary["variants"]["straight"]["limit_cycle"]
    assert sorted(lc) == ["0", "1"] and lc["0"]["period"] == runs[0]["limit_cycle"]["period"]
    md = (out / "reproduction.md").read_text()
    assert "REDUCED BUDGET" in md and "Left running (straight" in md
    # a run written before result.json held limit_cycle: --reuse recomputes it
    path = out / "straight" / "seed_0" / "result.json"
    old = json.loads(path.read_text())
    recorded = old.pop("limit_cycle")
    path.write_text(json.dumps(old))
    assert nao_cpg(argv + ["--reuse"]) == 0
    again = json.loads((out / "reproduction.json").read_text())["variants"]["straight"]["limit_cycle"]["0"]
    assert again["period"] == recorded["period"] and again["relative_error_late_mean"] == recorded["relative_error_late_mean"]
    assert (out / "straight_limit_cycle.png").is_file() and (out / "circular" / "seed_1" / "limit_cycle.png").is_file()


def test_stage_spread_reruns_several_stages_and_counts_runs_at_or_below_the_paper(tmp_path):
    from nao_cpg_env.paper import STAGE_ERRORS
    from optimizers.commands import stage_spread as module

    run_ga_cli = _fit_command()
    assert run_ga_cli.main(["--population", "20", "--generations", "2", "--out", str(tmp_path / "run"),
                            "--no-progress", "--no-figures"]) == 0
    report = module.main(["--result", str(tmp_path / "run" / "result.json"), "--stage", "4", "5", "--seeds", "0", "1",
                          "--variant", "population=12,generations=2", "--json", str(tmp_path / "spread.json")])
    assert json.loads((tmp_path / "spread.json").read_text()) == json.loads(json.dumps(report))
    for stage in ("4", "5"):
        v = report["stages"][stage]["variants"]["population=12,generations=2"]
        assert len(v["errors"]) == 2 and v["settings"]["population"] == 12
        assert v["at_or_below_paper"] == sum(e <= STAGE_ERRORS[int(stage) - 1] for e in v["errors"])
        assert v["min"] == min(v["errors"]) and all(0 < e < 10 for e in v["errors"])


def test_stage_spread_of_a_cycle_run_scores_its_stages_on_the_settled_orbit(tmp_path, monkeypatch):
    from optimizers import staging
    from optimizers.commands import stage_spread as module

    run_ga_cli = _fit_command()
    assert run_ga_cli.main(["--population", "12", "--generations", "1", "--objective", "cycle", "--out",
                            str(tmp_path / "run"), "--no-progress", "--no-figures"]) == 0
    seen = []
    real = staging.StagedRun.objective

    def spy(self, *args, **kwargs):
        obj = real(self, *args, **kwargs)
        seen.append((obj.objective, float(obj.window.times[0])))
        return obj

    monkeypatch.setattr(staging.StagedRun, "objective", spy)
    report = module.main(["--result", str(tmp_path / "run" / "result.json"), "--stage", "2", "--seeds", "0",
                          "--variant", "population=8,generations=1"])
    assert np.isfinite(report["stages"]["2"]["variants"]["population=8,generations=1"]["errors"][0])
    # the run's cycle objective on its orbit window (which starts at the settled time, not at 10 s)
    assert seen and all(objective == "cycle" and start > 15.0 for objective, start in seen)


def test_stage_spread_reruns_stage_one_of_a_retimed_run_with_its_period_fit(tmp_path, monkeypatch):
    from optimizers import staging
    from optimizers.commands import stage_spread as module

    assert _fit_command().main(["--population", "12", "--generations", "1", "--objective", "cycle", "--period-fit",
                                "retime", "--out", str(tmp_path / "run"), "--no-progress", "--no-figures"]) == 0
    seen = []
    real = staging.StagedRun.run

    def spy(self, *args, **kwargs):
        seen.append(self.period_fit)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(staging.StagedRun, "run", spy)
    module.main(["--result", str(tmp_path / "run" / "result.json"), "--stage", "1", "--seeds", "0",
                 "--variant", "population=8,generations=1"])
    assert seen == ["retime"]  # the run's, not the variant's settings' default


def test_refine_keeps_the_better_genes_of_a_stage_and_leaves_every_other_joint_alone(tmp_path):
    from nao_cpg_env.networks import paper_network
    from optimizers.commands import main
    from optimizers.commands import refine as module
    from optimizers.staging import stage_plans

    assert _fit_command().main(["--population", "12", "--generations", "1", "--objective", "cycle", "--out",
                                str(tmp_path / "run"), "--no-progress", "--no-figures"]) == 0
    source = json.loads((tmp_path / "run" / "result.json").read_text())
    argv = ["--result", str(tmp_path / "run" / "result.json"), "--stage", "3", "--out", str(tmp_path / "refined"),
            "--variant", "population=12,generations=3", "--seed", "1"]
    refined = module.main(argv)
    net = paper_network("straight")
    plan = stage_plans(net)[2]
    before, after = np.array(source["genome"]), np.array(refined["genome"])
    others = np.setdiff1d(np.arange(net.n_genes), plan.genes)
    assert np.array_equal(before[others], after[others])
    row = refined["refine"]["stages"]["3"]
    assert refined["stages"][2]["relative_error"] == min(row["run"], row["rerun"])
    assert row["run"] == source["stages"][2]["relative_error"]
    assert np.array_equal(before[plan.genes], after[plan.genes]) == (row["kept"] == "run")
    # one-way coupling: the other joints' outputs are the source genome's, bit for bit
    y0 = net.simulate(before[None], 20.0)[0]
    y1 = net.simulate(after[None], 20.0)[0]
    moved = np.setdiff1d(np.arange(len(net.joint_names)), plan.joints)
    assert np.array_equal(y0[:, moved], y1[:, moved])
    assert refined["evaluations"] == source["evaluations"] + row["evaluations"]
    assert refined["left_running"]["late_window"] == [100.0, 120.0]
    on_disk = json.loads((tmp_path / "refined" / "result.json").read_text())
    assert on_disk["genome"] == refined["genome"]
    # the same call again resumes the finished rerun from its checkpoint: the same genes
    assert module.main(argv)["genome"] == refined["genome"]
    # stage 1 is refused, with the reason
    assert main(["refine", "--result", str(tmp_path / "run" / "result.json"), "--stage", "2", "2",
                 "--out", str(tmp_path / "x")]) == 2
    with pytest.raises(ValueError, match="stages 2-5 are fitted to its hip pitches"):
        from optimizers.stage_spread import refine

        refine(tmp_path / "run" / "result.json", [1], tmp_path / "x")
    # --stage above-paper: the stages 2-5 above the paper's figures (7.5 / 4.4 / 6.7 / 4.5 / 5.2 %)
    from optimizers.stage_spread import stages_above_paper

    crafted = dict(source, stages=[dict(row, relative_error=e) for row, e in
                                   zip(source["stages"], [0.50, 0.045, 0.066, 0.0451, 0.052])])
    assert stages_above_paper(crafted) == [2, 4]
    (tmp_path / "crafted.json").write_text(json.dumps(crafted))
    picked = module.main(["--result", str(tmp_path / "crafted.json"), "--stage", "above-paper", "--out",
                          str(tmp_path / "picked"), "--variant", "population=12,generations=1"])
    assert sorted(picked["refine"]["stages"]) == ["2", "4"]
