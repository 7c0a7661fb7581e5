"""The one fit pipeline (nao_cpg_env.fit): env and optimizers agree; the cycle objective's definition."""

from __future__ import annotations

import numpy as np
import pytest

from nao_cpg_env import fit
from nao_cpg_env.networks import paper_network
from optimizers import fitness
from optimizers.fitness import CPGObjective
from nao_cpg_env.genomes import default_genome, read_genome
from nao_cpg_env.paths import asset_path


@pytest.fixture(scope="module")
def straight():
    net = paper_network("straight")
    # the straight walker shipped first: its time constants leave room to scale both ways
    genome = read_genome(asset_path("genomes", "straight_v1.json"), net)
    return net, genome, fit.load_periodic_reference("straight")


def _scorer_outputs(ref, scorer, signal):
    """Outputs on the scorer's grid from a function of time -> (T, 8)."""
    t = np.arange(1, int(round(scorer.duration / scorer.dt)) + 1) * scorer.dt
    return signal(t)[None]


def test_env_fit_error_equals_the_optimizers_error_for_both_objectives(straight):
    from nao_cpg_env.population import evaluator_for

    net, genome, ref = straight
    genomes = np.stack([genome, np.clip(genome * 1.03, net.lower, net.upper)])
    for objective in fit.OBJECTIVES:
        ev = evaluator_for("straight", n_cycles=1, fit_objective=objective)
        infos = ev.evaluate(genomes)
        window = fit.window_for(objective, net, ref, 0.01)
        obj = CPGObjective(net, window, np.arange(net.n_genes), genome, search_shift=True, objective=objective)
        values = np.concatenate([obj(g[None]) for g in genomes])  # one at a time: no population effects
        for info, value in zip(infos, values):
            assert info["fit_error"] == value  # bit for bit: one pipeline
            assert info["fit_objective"] == objective
        assert infos[0]["fit_error_window" if objective == "window" else "fit_error_orbit"] == values[0]


def test_the_reference_itself_scores_zero_and_its_period(straight):
    net, _, ref = straight
    scorer = fit.FitScorer(net, ref, 0.01)
    y = _scorer_outputs(ref, scorer, lambda t: ref.at(t - 0.4))
    s = scorer.scores(y)
    assert s.window_error[0] < 1e-12 and s.orbit_shape_error[0] < 1e-12
    assert s.period[0] == pytest.approx(ref.period, rel=1e-4)
    assert s.period_term[0] < 0.02 and bool(s.settled[0])
    assert s.amplitude_term[0] < 1e-9
    assert abs(s.period_drift[0]) < 1e-4 and s.period_drift_term[0] == 0.0


def test_amplitude_term_is_the_log_decay_a_dying_orbit_accumulates(straight):
    # the reference oscillating about its mean with an envelope exp(-lam * t / P): every period the
    # oscillation (RMS about the mean) shrinks by exactly exp(-lam), whatever the waveform
    net, _, ref = straight
    scorer = fit.FitScorer(net, ref, 0.01)
    mean = ref.cycle.mean(axis=0)
    for lam in (0.003, 0.05):
        y = _scorer_outputs(ref, scorer, lambda t: mean + np.exp(-lam * t / ref.period)[:, None] * (ref.at(t) - mean))
        drift = fit.amplitude_drift(y[:, scorer.orbit.rows], 0.01, ref.period)
        assert drift == pytest.approx(np.full((1, 8), lam), rel=1e-9)
        a = fit.PERIOD_HORIZON / ref.period * lam
        s = scorer.scores(y)
        assert s.amplitude_term[0] == pytest.approx(a / (1 + a), rel=1e-9)
        assert s.orbit_error[0] == pytest.approx(s.orbit_shape_error[0] + s.period_term[0] + a / (1 + a), rel=1e-12)
        assert not s.settled[0] if lam > fit.SETTLED_TOLERANCE else True
    # a 5 %-per-cycle decay still matches the reference's shape closely over the window (the offsets
    # dominate the relative error), but the objective sees it
    assert s.orbit_shape_error[0] < 0.5 * s.orbit_error[0]
    # an oscillation that dies within the window scores the cap on that joint
    dying = _scorer_outputs(ref, scorer, lambda t: np.where(t[:, None] < scorer.orbit.times[0] + ref.period,
                                                             ref.at(t), mean))
    assert fit.amplitude_term(dying[:, scorer.orbit.rows], 0.01, ref.period)[0] == pytest.approx(fit.AMPLITUDE_TERM_CAP)


def test_orbit_objective_is_not_fooled_by_a_slip_a_fixed_point_or_a_multiple_period(straight):
    net, _, ref = straight
    scorer = fit.FitScorer(net, ref, 0.01)
    start, end = scorer.orbit.times[0], scorer.orbit.times[-1]
    # gains one whole cycle over the orbit window (matches at its start and at its end)
    slip = 1.0 + ref.period / (end - start)
    y_slip = _scorer_outputs(ref, scorer, lambda t: ref.at(start + (t - start) * slip))
    # decays to a fixed point (the reference's mean posture)
    y_fixed = _scorer_outputs(ref, scorer, lambda t: np.tile(ref.cycle.mean(axis=0), (t.size, 1)))
    # repeats only every two reference periods: odd cycles at half amplitude about the mean
    def doubled(t):
        y = ref.at(t)
        odd = (np.floor(t / ref.period) % 2 == 1)[:, None]
        mean = ref.cycle.mean(axis=0)
        return np.where(odd, mean + 0.5 * (y - mean), y)
    y_double = _scorer_outputs(ref, scorer, doubled)
    # twice the reference period (half the frequency)
    y_slow = _scorer_outputs(ref, scorer, lambda t: ref.at(t / 2))
    for name, y in [("slip", y_slip), ("fixed", y_fixed), ("slow", y_slow)]:
        assert scorer.scores(y).orbit_error[0] > 0.25, name
    s = scorer.scores(y_fixed)
    assert np.isnan(s.period[0]) and s.period_term[0] == fit.PERIOD_TERM_CAP and not s.settled[0]
    assert scorer.scores(y_slow).period_term[0] > 0.95 * fit.PERIOD_TERM_CAP
    # the period-2 orbit is scored on all its cycles, the weak ones included, and is not "settled"
    from nao_cpg_env.metrics import relative_error

    s = scorer.scores(y_double)
    direct = relative_error(y_double[0, scorer.orbit.rows], scorer.orbit.target(0.0)).mean()
    assert s.orbit_shape_error[0] == pytest.approx(direct, rel=1e-9) and direct > 0.1
    assert not s.settled[0]


def test_period_term_is_the_phase_error_a_period_error_accumulates():
    # 0.1 % off at P = 3 s: x = 2 pi * (120 / 3) * 0.001, the term x / (1 + x)
    x = 2 * np.pi * 40 * 0.001
    assert fit.period_term(np.array([3.003, 2.997]), 3.0) == pytest.approx([x / (1 + x)] * 2)
    assert fit.period_term(np.array([3.0]), 3.0)[0] == 0.0
    terms = fit.period_term(np.array([3.01, 3.1, 6.0, np.nan]), 3.0)
    assert np.all(np.diff(terms) > 0) and terms[-1] == fit.PERIOD_TERM_CAP  # a slope everywhere, 1 for no rhythm


def _accelerating(t, period, rate):
    """Phase in cycles of a rhythm whose phase speed grows linearly: ``(t + rate t^2 / 2) / period``."""
    return (t + 0.5 * rate * t**2) / period


def test_period_drift_is_the_change_of_the_crossing_interval():
    # a sine whose phase speeds up: its exact upward crossings of mean + level solve a quadratic
    dt, period, rate, level = 1e-3, 3.0, 0.004, 0.25
    t = np.arange(1, 12001) * dt
    y = np.sin(2 * np.pi * _accelerating(t, period, rate))
    measured_period, cycles, drift = fit.measure_rhythm(y[None], dt, level)
    c = y.mean() + level
    targets = period * (np.arange(1, 6) + np.arcsin(c) / (2 * np.pi))  # crossing k=0 is not armed yet
    crossings = (np.sqrt(1 + 2 * rate * targets) - 1) / rate
    intervals = np.diff(crossings[crossings < t[-1]])
    assert intervals.size == cycles[0] == 3
    assert drift[0] == pytest.approx(intervals[-1] - intervals[0], abs=1e-5)
    assert measured_period[0] == pytest.approx(intervals.mean(), abs=1e-5)
    # two crossings: a period but no drift
    _, _, short = fit.measure_rhythm(y[None, :6500], dt, level)
    assert np.isnan(short[0])


def test_period_drift_term_counts_only_the_drift_beyond_the_period_band():
    p, tol = 3.0, fit.PERIOD_DRIFT_TOLERANCE
    assert tol == 0.005  # the period band, +-0.5 %
    inside = fit.period_drift_term(np.array([0.0, 0.99 * tol * p, -0.99 * tol * p, np.nan]), p)
    assert np.all(inside == 0.0)
    x = 2 * np.pi * (120 / 3) * 0.001  # 0.1 % beyond the band
    assert fit.period_drift_term(np.array([(tol + 0.001) * p, -(tol + 0.001) * p]), p) == pytest.approx([x / (1 + x)] * 2)


def test_an_orbit_whose_period_is_still_settling_pays_the_drift_term(straight):
    # the reference played on a clock that speeds up across the orbit window: its mean period over
    # the window can be the reference's while its last cycle is shorter than its first
    net, _, ref = straight
    scorer = fit.FitScorer(net, ref, 0.01)
    mid = 0.5 * (scorer.orbit.times[0] + scorer.orbit.times[-1])
    for rate, pays in ((0.002, True), (0.0001, False)):
        y = _scorer_outputs(ref, scorer, lambda t: ref.at(ref.period * _accelerating(t - mid, ref.period, rate)))
        s = scorer.scores(y)
        # the interval change: about the period's change over the ~2 periods between the first and last interval
        assert s.period_drift[0] == pytest.approx(-ref.period * rate * 2 * ref.period, rel=0.25)
        assert (s.period_drift_term[0] > 0.1) == pays and (s.period_drift_term[0] == 0.0) != pays
        assert s.orbit_error[0] == pytest.approx(s.orbit_shape_error[0] + s.period_term[0] + s.period_drift_term[0]
                                                 + s.amplitude_term[0], rel=1e-12)
        if pays:
            assert not s.settled[0]


def test_measure_period_of_a_sine_with_harmonics():
    dt = 0.01
    t = np.arange(1, 1201) * dt
    for period in (2.5, 3.0, 3.37):
        y = np.sin(2 * np.pi * t / period) + 0.3 * np.sin(6 * np.pi * t / period + 0.4)
        p, cycles = fit.measure_period(y[None], dt, 0.25)
        assert p[0] == pytest.approx(period, rel=2e-5) and cycles[0] >= 2


def test_cycle_objective_on_a_non_periodic_reference_names_the_file(tmp_path):
    from nao_cpg_env.reference import load_reference

    ref = load_reference("straight")
    t = ref.time
    rng = np.random.default_rng(0)
    walk = np.cumsum(rng.standard_normal((t.size, len(ref.joint_names))), axis=0) * 0.01
    path = tmp_path / "drifting.csv"
    header = "time," + ",".join(ref.joint_names)
    np.savetxt(path, np.column_stack([t, walk]), delimiter=",", header=header, comments="")
    with pytest.raises(ValueError, match="drifting.csv"):
        fit.load_periodic_reference(str(path), period=3.0, require_periodic=True)
    with pytest.raises(ValueError, match="drifting.csv"):
        fit.load_periodic_reference(str(path))


def test_cycle_objective_stage_one_adds_the_period_term(straight):
    net, genome, ref = straight
    window = fit.window_for("cycle", net, ref, 0.01)
    genes = np.asarray(net.stage_genes(1))
    cyc = CPGObjective(net, window, genes, genome, stage=1, search_shift=True, objective="cycle")
    win = CPGObjective(net, window, genes, genome, stage=1, search_shift=True, objective="window")
    values = genome[genes][None]
    period = cyc.periods(values)[0]
    assert np.isfinite(period)
    amplitude = fit.amplitude_term(cyc.outputs(values), 0.01, ref.period)[0]
    assert cyc(values)[0] == pytest.approx(win(values)[0] + fit.period_term(np.array([period]), ref.period)[0]
                                           + amplitude, rel=1e-12)


def test_a_tiny_cycle_fit_records_both_objectives_and_its_integration(tmp_path):
    import json

    from optimizers.commands import main

    out = tmp_path / "cycle"
    assert main(["fit", "--seed", "1", "--population", "8", "--generations", "1", "--no-progress", "--no-figures",
                 "--objective", "cycle", "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["objective"] == "cycle" and result["settings"]["objective"] == "cycle"
    assert result["stages"][0]["objective"] == "cycle" and result["stages"][0]["period_term"] >= 0
    assert set(result["fit"]) >= {"window_error", "orbit_error", "period", "settled"}
    assert result["integration"]["method"] == "Heun" and result["integration"]["substeps"] >= 16
    assert set(result["integration"]) >= {"error_vs_converged", "diverges", "diverges_converged", "trusted"}
    assert "orbit error" in (out / "table.md").read_text()
    assert main(["fit", "--substeps", "zero", "--out", str(tmp_path / "bad")]) == 2  # a one-line error
    assert result["settings"]["integration_check"] is True


def test_the_integration_check_can_be_switched_off_and_each_stage_is_told(monkeypatch, tmp_path):
    import json

    from optimizers import staging
    from optimizers.commands import main

    seen = []
    real = staging.CPGObjective

    def spy(*args, **kwargs):
        seen.append(kwargs["check_integration"])
        return real(*args, **kwargs)

    monkeypatch.setattr(staging, "CPGObjective", spy)
    out = tmp_path / "off"
    assert main(["fit", "--seed", "1", "--population", "8", "--generations", "1", "--no-progress", "--no-figures",
                 "--no-integration-check", "--out", str(out)]) == 0
    assert seen and not any(seen)
    assert json.loads((out / "result.json").read_text())["settings"]["integration_check"] is False


def test_scaling_the_time_constants_scales_time_and_nothing_else():
    # tau1 dx/dt = f(x, v), tau2 dv/dt = g(x, v): with every tau times k the same orbit runs k times slower,
    # so Heun at k dt on the scaled network takes the original's steps (same substeps)
    from nao_cpg_env.fit import time_constant_genes, time_scaled

    net = paper_network("straight")
    g = read_genome(asset_path("genomes", "straight_v1.json"), net)  # room to scale both ways
    k = 0.9 * float(np.min(net.upper[time_constant_genes(net)] / g[time_constant_genes(net)]))
    k = min(k, 1.5)
    y, _ = net.simulate(g[None], 20.0, dt=0.01, return_status=True, substeps=8)
    ys, _ = net.simulate(time_scaled(net, g, k)[None], 20.0 * k, dt=0.01 * k, return_status=True, substeps=8)
    n = min(y.shape[1], ys.shape[1])
    np.testing.assert_allclose(ys[0, :n], y[0, :n], rtol=0, atol=1e-9)
    assert len(time_constant_genes(net)) == 2 * len(net.oscillator_names) - 2  # lhp/rhp share theirs in the straight network


def test_retime_pins_the_period_and_keeps_the_shape():
    from nao_cpg_env.fit import retime

    net = paper_network("straight")
    ref = fit.load_periodic_reference("straight")
    g = read_genome(asset_path("genomes", "straight_v1.json"), net)  # room to scale both ways
    slow = g.copy()
    slow[fit.time_constant_genes(net)] *= 0.97  # a period about 3 % short
    retimed, record = retime(net, slow, ref)
    assert abs(record["before"]["period"] / ref.period - 1) > 0.02
    assert abs(record["after"]["period"] / ref.period - 1) < 1e-6
    assert record["after"]["period_term"] < 1e-4
    # one orbit, one period: the too-fast genome and the original retime to the same network
    other, _ = retime(net, g, ref)
    np.testing.assert_allclose(retimed, other, rtol=1e-6)
    assert record["after"]["orbit_shape_error"] < record["before"]["orbit_shape_error"]


def test_retime_names_the_time_constants_a_factor_would_push_out_of_bounds():
    from nao_cpg_env.fit import time_scaled

    net = paper_network("straight")
    with pytest.raises(ValueError, match=r"out of bounds: .*tau"):
        time_scaled(net, default_genome("straight"), 100.0)
    with pytest.raises(ValueError, match="positive number"):
        time_scaled(net, default_genome("straight"), -1.0)
    lifted = time_scaled(net, default_genome("straight"), 100.0, check_bounds=False)  # for a report only
    taus = fit.time_constant_genes(net)
    np.testing.assert_allclose(lifted[taus], 100.0 * default_genome("straight")[taus])


def test_a_fit_with_retime_ends_on_the_reference_period_and_a_finished_fit_resumes_into_it(tmp_path):
    import json

    from optimizers.commands import main

    out = tmp_path / "fit"
    args = ["fit", "--seed", "1", "--population", "8", "--generations", "1", "--no-progress", "--no-figures", "--out", str(out)]
    assert main(args) == 0
    plain = json.loads((out / "result.json").read_text())
    assert plain["retime"] is None and abs(plain["fit"]["period"] / 3.0 - 1) > 0.01
    assert main(args + ["--resume", "--retime"]) == 0  # no new fit: the stages are in the checkpoint
    result = json.loads((out / "result.json").read_text())
    assert [s["relative_error"] for s in result["stages"]] == [s["relative_error"] for s in plain["stages"]]
    assert result["fit"]["period"] == pytest.approx(3.0, rel=1e-6)
    net = paper_network("straight")
    taus = fit.time_constant_genes(net)
    ratio = np.asarray(result["genome"])[taus] / np.asarray(plain["genome"])[taus]
    np.testing.assert_allclose(ratio, result["retime"]["factor"], rtol=1e-12)  # every time constant, one factor
    others = np.setdiff1d(np.arange(net.n_genes), taus)
    assert np.array_equal(np.asarray(result["genome"])[others], np.asarray(plain["genome"])[others])


def test_time_stretched_is_the_signal_at_scaled_time():
    dt, period = 0.01, 3.0
    t = dt * np.arange(1, 4001)
    y = np.stack([np.sin(2 * np.pi * t / period), np.cos(4 * np.pi * t / period)], axis=-1)[None]
    times = np.arange(2000, 3200) * dt
    same = fit.time_stretched(y, dt, 1.0, times)
    np.testing.assert_array_equal(same[0], y[0, 1999:3199])  # factor 1 reads the samples themselves
    for k in (0.85, 1.2):
        stretched = fit.time_stretched(np.repeat(y, 2, axis=0), dt, [k, 1.0], times)
        exact = np.stack([np.sin(2 * np.pi * times / (k * period)), np.cos(4 * np.pi * times / (k * period))], axis=-1)
        np.testing.assert_allclose(stretched[0], exact, atol=5e-4)  # linear interpolation on a 10 ms grid
        np.testing.assert_array_equal(stretched[1], same[0])
    with pytest.raises(ValueError, match="outputs cover"):
        fit.time_stretched(y, dt, 0.5, times)  # would need 64 s of a 40 s record


def test_retimed_search_scores_the_time_scaled_genome_and_retime_values_pins_the_period(straight):
    net, genome, ref = straight
    window = fit.window_for("cycle", net, ref, 0.01)
    genes = np.asarray(net.stage_genes(1))
    kwargs = dict(stage=1, search_shift=True, objective="cycle")
    retimed = CPGObjective(net, window, genes, genome, period_fit="retime", **kwargs)
    plain = CPGObjective(net, window, genes, genome, **kwargs)
    assert retimed.retimes and not plain.retimes
    values = genome[genes].copy()
    taus = np.flatnonzero([n.endswith(fit.TIME_CONSTANT_GENES) for n in retimed.gene_names])
    values[taus] *= 0.95  # about 5 % fast: the plain objective's period term is large
    period = plain.periods(values[None])[0]
    assert abs(period / ref.period - 1) > 0.03
    # the independent truth: the Matsuoka time-scale symmetry, integrated afresh
    scaled = values.copy()
    scaled[taus] *= ref.period / period
    assert retimed(values[None])[0] == pytest.approx(plain(scaled[None])[0], abs=2e-3)
    assert plain(values[None])[0] > retimed(values[None])[0] + 0.3
    pinned, factor = retimed.retime_values(values[None])
    assert plain.periods(pinned)[0] == pytest.approx(ref.period, rel=1e-6)
    np.testing.assert_allclose(pinned[0, taus] / values[taus], factor[0], rtol=1e-12)  # one factor, every tau
    others = np.setdiff1d(np.arange(values.size), taus)
    np.testing.assert_array_equal(pinned[0, others], values[others])


def test_retimed_period_fit_names_what_it_needs(straight):
    from optimizers.protocol import RunConfig

    net, genome, ref = straight
    window = fit.window_for("cycle", net, ref, 0.01)
    genes = np.asarray(net.stage_genes(1))
    with pytest.raises(ValueError, match="needs objective='cycle'"):
        CPGObjective(net, window, genes, genome, stage=1, period_fit="retime")
    tau = [g for g in genes if net.gene_names[g].endswith(".tau1")][0]
    with pytest.raises(ValueError, match=rf"{net.gene_names[tau]}.*not free"):
        CPGObjective(net, window, np.setdiff1d(genes, [tau]), genome, stage=1, objective="cycle", period_fit="retime")
    with pytest.raises(ValueError, match="one of"):
        CPGObjective(net, window, genes, genome, stage=1, objective="cycle", period_fit="exact")
    with pytest.raises(ValueError, match="--objective cycle"):
        RunConfig(period_fit="retime")
    # stages that do not run the hip pitch are entrained by it: nothing to retime
    later = CPGObjective(net, window, np.asarray(net.stage_genes(2)), genome, stage=2, objective="cycle",
                         period_fit="retime")
    assert not later.retimes


def test_a_retimed_cycle_fit_retimes_stage_one_and_resumes_bit_identically(tmp_path):
    from optimizers import registry
    from optimizers.ga import GASettings
    from optimizers.protocol import RunConfig, run_protocol

    settings = GASettings(population=16, generations=3)  # seed 1 finds a rhythm on this budget
    cfg = RunConfig(seed=1, objective="cycle", period_fit="retime", settings=settings)
    whole = run_protocol(cfg, tmp_path / "whole", progress=False, figures=False)
    first = whole["stages"][0]
    assert first["period"] == pytest.approx(3.0, rel=1e-6) and first["retime_factor"] != 1.0
    assert all(s["retime_factor"] is None for s in whole["stages"][1:])
    assert whole["fit"]["period"] == pytest.approx(3.0, rel=1e-6)  # the later stages keep the rhythm

    class Stop(Exception):
        pass

    def stopping(pool):  # the GA, stopped after its 6th checkpoint (stage 2: stage 1 was retimed and kept)
        ga = registry.create("ga", settings, pool)
        calls = [0]

        def run(objective, rng, state, on_step):
            def step(opt_state):
                on_step(opt_state)
                calls[0] += 1
                if calls[0] == 6:
                    raise Stop

            return ga(objective, rng, state, step)

        return run

    with pytest.raises(Stop):
        run_protocol(cfg, tmp_path / "cut", progress=False, figures=False, optimizer=stopping)
    resumed = run_protocol(cfg, tmp_path / "cut", resume=True, progress=False, figures=False)
    assert resumed["genome"] == whole["genome"]
    strip = lambda stages: [{k: v for k, v in s.items() if k != "seconds"} for s in stages]  # noqa: E731
    assert strip(resumed["stages"]) == strip(whole["stages"])


def test_rhythm_table_reports_a_run_whose_whole_network_diverges_instead_of_crashing(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    summary = {"objective": "cycle", "period_fit": "retime", "runs": [
        {"gait": "circular", "optimizer": "cmaes", "seed": 4, "seconds": 1.0, "genome": [0.0] * 10,
         "stages": [{"stage": k, "error": 0.1 * k} for k in range(1, 6)],
         "left_running": {"late_window": [100.0, 120.0], "diverged": True}}]}
    path = tmp_path / "rhythm_cycle_retime.json"
    path.write_text(json.dumps(summary))
    out = tmp_path / "table.json"
    done = subprocess.run([sys.executable, str(root / "scripts" / "bench" / "rhythm_table.py"), str(path), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "diverges" in done.stdout and "10.0 / 20.0 / 30.0 / 40.0 / 50.0" in done.stdout
    (row,) = json.loads(out.read_text())["rows"]
    assert "diverges" in row["error"]


def test_a_genome_record_says_whether_its_integration_is_the_converged_one(capsys):
    """The shipped genomes integrate to within 1 % of a 1e-4 s Heun integration (docs/cpg.md); a genome
    whose knee excites itself diverges under both, and a fit returning it says so on stderr."""
    from pathlib import Path

    from nao_cpg_env.genomes import INTEGRATION_TOLERANCE, integration_record
    from optimizers.commands._args import warn_untrusted_integration

    net = paper_network("straight")
    genome = read_genome(asset_path("genomes", "straight.json"), net)
    good = integration_record(net, genome)
    assert good["trusted"] and not good["diverges"] and 0 <= good["error_vs_converged"] <= INTEGRATION_TOLERANCE
    wild = np.where(np.array(net.gene_kinds) == "inhibition", -12.0, genome)  # strong mutual excitation
    wild[net.gene_index("lkp.tau1")] = 0.05
    bad = integration_record(net, wild)
    assert bad["diverges"] and bad["diverges_converged"] and bad["error_vs_converged"] is None
    warn_untrusted_integration(bad, Path("run/result.json"))
    assert "diverges when the whole network is integrated" in capsys.readouterr().err
    warn_untrusted_integration(good, Path("run/result.json"))
    assert capsys.readouterr().err == ""


def _coarse_batch(net, genome, n=6, smallest=0.8):
    """``genome`` with every tau1 scaled by 1 ... ``smallest``: errors and integration differences in
    different orders at one Heun step."""
    tau1 = [i for i, name in enumerate(net.gene_names) if name.endswith("tau1")]
    pop = np.tile(genome, (n, 1))
    pop[:, tau1] = np.clip(genome[tau1] * np.linspace(1.0, smallest, n)[:, None], net.lower[tau1], net.upper[tau1])
    return pop


def test_the_integration_measure_sees_a_single_heun_step_at_the_smallest_time_constant(straight):
    # the accuracy study (docs/cpg.md): at tau1 = 0.05 s one 10 ms Heun step is tens of percent off;
    # the default substep rule is well inside the check's bound for the shipped walker
    net, genome, ref = straight
    window = fit.window_for("window", net, ref, 0.01)
    every = np.arange(net.n_genes)
    small = genome.copy()
    tau1 = [i for i, name in enumerate(net.gene_names) if name.endswith("tau1")]
    small[tau1] = net.lower[tau1]
    coarse = CPGObjective(net, window, every, genome, substeps=1).integration_difference(small[None])[0]
    assert not coarse <= 0.05  # > 5 %, or one of the two diverges (inf) / both (nan)
    auto = CPGObjective(net, window, every, genome).integration_difference(default_genome("straight")[None])[0]
    assert auto <= fitness.INTEGRATION_CHECK_TOLERANCE / 10


def test_the_integration_check_scores_a_best_that_integrates_otherwise_as_diverged(straight, monkeypatch):
    net, genome, ref = straight
    window = fit.window_for("window", net, ref, 0.01)
    every = np.arange(net.n_genes)
    pop = _coarse_batch(net, genome)
    plain = CPGObjective(net, window, every, genome, substeps=1, check_integration=False)(pop)
    measure = CPGObjective(net, window, every, genome, substeps=1)
    diff = measure.integration_difference(pop)
    order = [i for i in np.argsort(plain, kind="stable") if np.isfinite(plain[i])]
    assert len(order) >= 2
    partial = False
    for tol in (0.0, *sorted(d for d in diff[order] if np.isfinite(d)), np.inf):
        monkeypatch.setattr(fitness, "INTEGRATION_CHECK_TOLERANCE", tol)
        checked = measure(pop)
        passing = [i for i in order if diff[i] <= tol]
        flagged = order[: order.index(passing[0])] if passing else order
        # the candidates better than the first that passes score as diverged; the rest keep their error
        assert np.all(np.isinf(checked[flagged]))
        keep = np.setdiff1d(np.arange(pop.shape[0]), flagged)
        np.testing.assert_array_equal(checked[keep], plain[keep])
        if passing:
            assert int(np.argmin(checked)) == passing[0]
        partial |= 0 < len(flagged) < len(order)
    assert partial  # some tolerance flags the best but not all: the check walks down the batch


def test_the_stage_integration_check_refines_the_hip_pitches_that_feed_the_stage(straight):
    # a stage objective integrates its feed at the finer count too: at the default the difference is tiny,
    # with one step and the stage's time constants at their lower bound it is not
    net, genome, ref = straight
    window = fit.window_for("cycle", net, ref, 0.01)
    genes = np.asarray(net.stage_genes(2))
    vals = genome[genes][None].copy()
    auto = CPGObjective(net, window, genes, genome, stage=2, objective="cycle").integration_difference(vals)[0]
    assert auto <= fitness.INTEGRATION_CHECK_TOLERANCE / 10
    names = [net.gene_names[g] for g in genes]
    vals[0, [j for j, n in enumerate(names) if n.endswith("tau1")]] = net.lower[[g for g in genes if net.gene_names[g].endswith("tau1")]]
    coarse = CPGObjective(net, window, genes, genome, stage=2, objective="cycle", substeps=1).integration_difference(vals)[0]
    assert not coarse <= 0.05


def test_the_check_flags_a_stage_whose_stability_is_an_integration_error():
    # a genome a circular CMA-ES fit kept after stage 2 (tests/data): its knee-ankle loop is bounded at its
    # own 16 substeps and at twice that, and explodes at the converged step (the independent truth here)
    from pathlib import Path

    net = paper_network("circular")
    genome = read_genome(Path(__file__).parent / "data" / "circular_stage2_integration_trap.json", net)
    assert int(net.substeps(genome[None])[0]) == 16
    for substeps, diverges in ((16, False), (32, False), (100, True)):
        assert net.simulate(genome[None], 10.0, substeps=substeps, return_status=True, check_bounds=False)[1][0] == diverges
    window = fit.window_for("cycle", net, fit.load_periodic_reference("circular"), 0.01)
    genes = np.asarray(net.stage_genes(2))
    values = genome[genes][None]
    plain = CPGObjective(net, window, genes, genome, stage=2, objective="cycle", check_integration=False)(values)
    checked = CPGObjective(net, window, genes, genome, stage=2, objective="cycle")(values)
    assert np.isfinite(plain[0]) and np.isinf(checked[0])


def test_neuron_outputs_give_the_joint_outputs(straight):
    net, genome, _ = straight
    y = net.simulate(genome[None], 6.0)[0]
    n = fit.neuron_outputs(net, genome, 6.0)
    p = net.decode(genome[None])
    # the output equation: each joint is c1 y_extensor - c2 y_flexor of its oscillator
    joint = p.c1[0] * n[:, 0::2] - p.c2[0] * n[:, 1::2]
    np.testing.assert_allclose(joint, y, atol=1e-9)


def test_the_output_scale_symmetry_is_exact_for_the_hip_pitches_from_a_start_scaled_alike(straight):
    from nao_cpg_env.cpg import CPGState

    net, genome, _ = straight
    s = 1.5  # within the genes' bounds for this genome (r up, c1 and c2 down)
    scaled = fit.output_scaled(net, genome, s, net.stage_genes(1))
    start = net.initial_state(1)
    hips = list(net.stage_joints(1))
    y0 = net.simulate(genome[None], 30.0)[0][:, hips]
    y1 = net.simulate(scaled[None], 30.0, initial_state=CPGState(s * start.x, s * start.v))[0][:, hips]
    np.testing.assert_allclose(y1, y0, atol=1e-9)  # the Matsuoka equations are positively homogeneous
    # the neurons the later stages listen to are s times as large
    neurons = [2 * j + k for j in hips for k in (0, 1)]
    peak0 = fit.neuron_outputs(net, genome, 30.0)[2000:, neurons].max()
    peak1 = fit.neuron_outputs(net, scaled, 30.0)[2000:, neurons].max()
    assert peak1 == pytest.approx(s * peak0, rel=1e-3)  # the start is not scaled here: the orbit's, not exact


def test_rescale_neurons_reaches_the_peak_or_stops_at_the_bounds(straight):
    net, genome, ref = straight
    genes, hips = net.stage_genes(1), net.stage_joints(1)
    scaled, record = fit.rescale_neurons(net, genome, genes, hips, 0.05, ref)
    assert record["peak_after"] == pytest.approx(0.05, rel=0.01) and not record["clipped"]
    others = np.setdiff1d(np.arange(net.n_genes), genes)
    assert np.array_equal(scaled[others], genome[others])
    huge, record = fit.rescale_neurons(net, genome, genes, hips, 1e6, ref)
    assert record["clipped"] and np.all(huge <= net.upper) and np.all(huge >= net.lower)
    r = net.gene_index("lhp/rhp.r")
    assert huge[r] == pytest.approx(net.upper[r])  # the tonic input's bound is what stopped it
    with pytest.raises(ValueError, match="lhp/rhp.c1 = .* \\(bounds"):
        fit.output_scaled(net, genome, 1e-6, genes)


def test_rescale_neurons_keeps_the_orbit_of_a_multistable_genome():
    from pathlib import Path

    from nao_cpg_env.cpg import DEFAULT_DT, CPGState

    net = paper_network("straight")
    # a portfolio stage-1 fit whose hip pitches, output-scaled by the factor that sets their neurons'
    # peak to 0.05, settle from the network's fixed start on another orbit
    genome = read_genome(Path(__file__).parent / "data" / "straight_stage1_multistable_scale.json", net)
    ref = fit.load_periodic_reference("straight")
    genes, hips = net.stage_genes(1), net.stage_joints(1)
    assert fit.orbit_difference(net, genome, genome, hips, ref) == 0.0
    wanted = 0.05 / fit.neuron_peak(net, genome, hips, ref)
    naive = fit.output_scaled(net, genome, wanted, genes)
    assert fit.orbit_difference(net, genome, naive, hips, ref) > 0.1
    # the other orbit is the unscaled genome's own from a start scaled by 1 / factor (the symmetry is
    # exact from a start scaled alike): the network is multistable, the scaling did not break it
    start = net.initial_state(1)
    y_other = net.simulate(genome[None], 32.0, initial_state=CPGState(start.x / wanted, start.v / wanted))[0][:, hips]
    y_naive = net.simulate(naive[None], 32.0)[0][:, hips]
    np.testing.assert_allclose(y_naive, y_other, atol=1e-8)

    scaled, record = fit.rescale_neurons(net, genome, genes, hips, 0.05, ref)
    assert record["orbit_kept"] and record["tried"][0]["factor"] == pytest.approx(wanted)
    assert record["tried"][0]["orbit_difference"] > fit.ORBIT_KEPT_TOLERANCE
    assert wanted < record["factor"] < 1.0 and record["orbit_difference"] <= fit.ORBIT_KEPT_TOLERANCE
    # independently of the check's own measure: the hip pitch keeps its period and its swing
    y0, y1 = (net.simulate(g[None], fit.orbit_window_span(ref, DEFAULT_DT)[1])[0][-1200:, hips] for g in (genome, scaled))
    np.testing.assert_allclose(np.ptp(y1, axis=0), np.ptp(y0, axis=0), rtol=0.01)
    np.testing.assert_allclose(y1.mean(axis=0), y0.mean(axis=0), rtol=0.01)


def test_rescale_neurons_keeps_the_genome_unscaled_when_no_factor_keeps_the_orbit(straight, monkeypatch):
    net, genome, ref = straight
    monkeypatch.setattr(fit, "ORBIT_KEPT_TOLERANCE", -1.0)  # no orbit passes
    kept, record = fit.rescale_neurons(net, genome, net.stage_genes(1), net.stage_joints(1), 0.05, ref)
    assert np.array_equal(kept, genome) and record["factor"] == 1.0 and not record["orbit_kept"]
    assert len(record["tried"]) == fit.RESCALE_TRIES


def test_a_fit_with_a_neuron_peak_scales_stage_one_and_keeps_its_shape(tmp_path):
    from optimizers.ga import GASettings
    from optimizers.protocol import RunConfig, run_protocol

    settings = GASettings(population=16, generations=3)
    plain = run_protocol(RunConfig(seed=1, objective="cycle", settings=settings), tmp_path / "plain",
                         progress=False, figures=False)
    peaked = run_protocol(RunConfig(seed=1, objective="cycle", settings=settings, neuron_peak=0.05),
                          tmp_path / "peak", progress=False, figures=False)
    record = peaked["stages"][0]["neuron_scale"]
    assert plain["stages"][0]["neuron_scale"] is None
    assert record["peak_after"] == pytest.approx(record["factor"] * record["peak_before"], rel=0.02)
    if record["clipped"]:  # this small budget's genome: a scaled gene stops at its bound on the way
        net = paper_network("straight")
        genome = np.array(peaked["genome"])
        scaled = [i for i in net.stage_genes(1) if net.gene_names[i].endswith(fit.TONIC_GENES + fit.OUTPUT_GAIN_GENES)]
        assert np.any(np.isclose(genome[scaled], net.upper[scaled]))
    else:
        assert record["peak_after"] == pytest.approx(0.05, rel=0.02)
    # the same stage-1 search; only the neurons' scale (and the kept phase) differ
    assert peaked["stages"][0]["relative_error"] == pytest.approx(plain["stages"][0]["relative_error"], abs=5e-3)
    assert peaked["settings"]["neuron_peak"] == 0.05
    for bad, message in ((0.0, "positive number"), (float("nan"), "positive number")):
        with pytest.raises(ValueError, match=message):
            RunConfig(neuron_peak=bad)
    with pytest.raises(ValueError, match="staged plan"):
        RunConfig(neuron_peak=0.05, plan="joint")
