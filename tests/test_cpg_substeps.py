"""Heun substeps: the default integration is the ODE's solution (against scipy), and every way of
running it (rows, lanes, step, stages, the C reference) gives the same bits at equal substeps."""

from __future__ import annotations

import ctypes
import dataclasses
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from nao_cpg_env.cpg import MAX_SUBSTEPS, kernel, substeps_for
from nao_cpg_env.cpg.accuracy import output_error, tau1_family
from nao_cpg_env.cpg.network import DIVERGENCE_BOUND
from nao_cpg_env.networks import paper_genome, paper_network

REPO = Path(__file__).resolve().parents[1]


def _mixed_population(net, n=9, seed=3):
    """Paper genome perturbed, time constants spread so that rows get different default substeps."""
    rng = np.random.default_rng(seed)
    g = np.clip(paper_genome("straight") * (1 + 0.05 * rng.standard_normal((n, net.n_genes))), net.lower, net.upper)
    return g


#: Substep counts per row of :func:`_mixed_population` (several groups, one of them split by the lanes' chunks).
_MIXED_SUBSTEPS = np.array([1, 3, 16, 3, 2, 16, 1, 5, 3])


def _args(net, genomes):
    params = net.decode(genomes)
    every = np.arange(len(net.neuron_names))
    a = net._kernel_args(params, every, np.arange(len(net.oscillator_names)))
    s = net.initial_state(genomes.shape[0])
    return s, a


def _mixed_setup():
    """``(net, state, kernel args, substeps)`` of the straight network's :func:`_mixed_population`."""
    net = paper_network("straight")
    s, a = _args(net, _mixed_population(net))
    return net, s, a, _MIXED_SUBSTEPS


def assert_same(a, b):
    for u, v in zip(a, b):
        assert np.array_equal(u, v, equal_nan=True)


@pytest.mark.parametrize("parallel", [False, True])
def test_rows_lanes_and_single_rows_agree_with_mixed_substeps(parallel):
    net, s, a, n_sub = _mixed_setup()
    kw = dict(drive=np.zeros((300, 2, 0)), dt=0.01, n_steps=300, bound=DIVERGENCE_BOUND, substeps=n_sub)
    rows = kernel.integrate_rows(s.x, s.v, **a, **kw, parallel=parallel)
    lanes = kernel.integrate_lanes(s.x, s.v, **a, **kw, parallel=parallel)
    assert_same(rows[:4], lanes[:4])
    for p in (0, 2, 7):
        one = {k: (v[p : p + 1] if k not in ("indptr", "indices") else v) for k, v in a.items()}
        alone = kernel.integrate_rows(s.x[p : p + 1], s.v[p : p + 1], **one, **{**kw, "substeps": n_sub[p : p + 1]})
        assert np.array_equal(alone[0][0], rows[0][p])


@pytest.mark.parametrize("parallel", [False, True])
def test_a_prepared_lanes_plan_gives_the_rows_kernels_bits_and_is_reused(parallel):
    net, s, a, n_sub = _mixed_setup()
    plan = kernel.lanes_plan(n_sub, a["indptr"], a["indices"], len(net.neuron_names), 0, parallel)
    kw = dict(drive=np.zeros((1, 2, 0)), dt=0.01, n_steps=1, bound=DIVERGENCE_BOUND)
    x, v = s.x, s.v
    for _ in range(40):  # the plan stepped one output step at a time, as a closed-loop tick does
        out, x, v, div, _ = kernel.integrate(x, v, **a, **kw, plan=plan)
    rows = kernel.integrate_rows(s.x, s.v, **a, **{**kw, "n_steps": 40}, substeps=n_sub, parallel=parallel)
    assert np.array_equal(out[:, 0], rows[0][:, -1]) and np.array_equal(x, rows[1]) and np.array_equal(v, rows[2])
    with pytest.raises(ValueError, match="plan is for 9 rows"):
        kernel.integrate_lanes(s.x[:4], s.v[:4], **{k: (w[:4] if k not in ("indptr", "indices") else w) for k, w in a.items()},
                               **kw, plan=plan)


def test_one_cpg_step_caches_its_plan_and_matches_simulate():
    net = paper_network("straight")
    g = _mixed_population(net)
    params = net.decode(g)
    state = net.initial_state(g.shape[0])
    ys = []
    for _ in range(30):
        state, y = net.step(state, params, 0.01)
        ys.append(y)
    assert net._step_plan(params, 0.01, False) is net._step_plan(params, 0.01, False)
    assert np.array_equal(np.stack(ys, axis=1), net.simulate(g, 0.3))  # outputs at dt, 2 dt, ...: step for step


@pytest.mark.parametrize("rows", [3, 9])  # under MIN_LANES_ROWS (the rows kernel) and over it (the lanes)
def test_the_online_step_is_simulate_step_for_step_and_adds_its_extra_input_to_r(rows):
    net = paper_network("straight")
    g = _mixed_population(net)[:rows]
    params = net.decode(g)
    one = net.online_step(params, 0.01)
    state = net.initial_state(rows)
    ys = []
    for _ in range(30):
        state, y, div = one(state)
        ys.append(y)
    assert not div.any() and np.array_equal(np.stack(ys, axis=1), net.simulate(g, 0.3))
    # an extra input is a tonic input for that step: the same as a network whose r is raised by it
    extra = np.random.default_rng(1).uniform(-0.1, 0.1, (rows, len(net.neuron_names)))
    raised = dataclasses.replace(params, r=params.r + extra)
    s0 = net.initial_state(rows)
    got, want = one(s0, extra), net.step(s0, raised, 0.01, return_status=True)
    assert all(np.array_equal(a, b) for a, b in ((got[0].x, want[0].x), (got[0].v, want[0].v), (got[1], want[1])))
    with pytest.raises(ValueError, match="extra_input must be finite"):
        one(s0, np.full_like(extra, np.nan))


@pytest.mark.parametrize("layout", ["rows", "lanes"])
def test_substeps_equal_the_fine_step_sampled_every_substep(layout):
    net = paper_network("straight")
    g = _mixed_population(net, 5)
    s, a = _args(net, g)
    run = kernel.integrate_rows if layout == "rows" else kernel.integrate_lanes
    coarse = run(s.x, s.v, **a, drive=np.zeros((100, 2, 0)), dt=0.01, n_steps=100, bound=DIVERGENCE_BOUND, substeps=4)
    fine = run(s.x, s.v, **a, drive=np.zeros((400, 2, 0)), dt=0.01 / 4, n_steps=400, bound=DIVERGENCE_BOUND)
    # dt / 4 is the same double as the kernel's step: the same arithmetic, sampled every 4th step
    assert np.array_equal(coarse[0], fine[0][:, 3::4])
    assert np.array_equal(coarse[1], fine[1])


def test_step_and_stage_simulators_equal_simulate_at_the_default():
    for name in ("straight", "circular"):
        net = paper_network(name)
        base = paper_genome(name)
        rng = np.random.default_rng(1)
        g = np.clip(base * (1 + 0.05 * rng.standard_normal((6, base.size))), net.lower, net.upper)
        g[:, net.gene_index(net.gene_names[0])] = np.linspace(net.lower[0], 1.0, 6)  # tau spread
        y = net.simulate(g, 5.0)
        state, params = net.initial_state(6), net.decode(g)
        steps = []
        for _ in range(200):
            state, out = net.step(state, params)
            steps.append(out)
        assert np.array_equal(np.stack(steps, axis=1), y[:, :200])
        for k in range(1, net.n_stages + 1):
            sim = net.stage_simulator(k, base, 5.0)
            gk = np.repeat(base[None], 6, axis=0)
            gk[:, list(sim.genes)] = g[:, list(sim.genes)]
            assert np.array_equal(sim(gk[:, list(sim.genes)]), net.simulate(gk, 5.0)[:, :, list(sim.joints)])


def test_default_substeps_and_the_cap():
    net = paper_network("straight")
    assert net.substeps(paper_genome("straight")).tolist() == [16]  # smallest tau1 0.35 s
    assert net.substeps(paper_genome("straight"), dt=0.02).tolist() == [32]
    assert substeps_for(np.full((1, 8), 0.05), np.full((1, 8), 0.05), 0.01).tolist() == [32]
    tau = np.full((2, 8), 0.5)
    tau[1, 3] = 1e-3  # far below the bounds: more substeps than the cap
    with pytest.raises(ValueError, match=r"row\(s\) \[1\].*MAX_SUBSTEPS"):
        substeps_for(tau, np.full((2, 8), 0.5), 0.01)
    assert substeps_for(np.full((1, 8), 0.5), np.full((1, 8), 0.5), 0.01 * MAX_SUBSTEPS / 16)[0] == MAX_SUBSTEPS
    g = paper_genome("straight").copy()
    g[net.gene_index("lkp.tau1")] = 1e-4
    with pytest.raises(ValueError, match="MAX_SUBSTEPS"):
        net.simulate(g, 1.0, check_bounds=False)
    with pytest.raises(ValueError, match="substeps"):
        net.simulate(paper_genome("straight"), 1.0, substeps=0)


def _c_library(tmp_path):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    lib = tmp_path / "libcpgref.so"
    subprocess.run([cc, "-O2", "-ffp-contract=off", "-shared", "-fPIC", "-o", str(lib),
                    str(REPO / "scripts" / "bench" / "bench_cpg_ref.c"), "-lm"], check=True)
    return ctypes.CDLL(str(lib))


def test_c_reference_equals_the_kernels_at_equal_substeps(tmp_path):
    lib = _c_library(tmp_path)
    net = paper_network("straight")
    g = _mixed_population(net, 6)
    s, a = _args(net, g)
    T, S = 200, 3
    rows = kernel.integrate_rows(s.x, s.v, **a, drive=np.zeros((T, 2, 0)), dt=0.01, n_steps=T, bound=DIVERGENCE_BOUND,
                                 substeps=S)
    lanes = kernel.integrate_lanes(s.x, s.v, **a, drive=np.zeros((T, 2, 0)), dt=0.01, n_steps=T, bound=DIVERGENCE_BOUND,
                                   substeps=S)
    dbl = lambda arr: np.ascontiguousarray(arr, dtype=np.float64)  # noqa: E731
    lng = lambda arr: np.ascontiguousarray(arr, dtype=np.int64)  # noqa: E731
    bufs = [dbl(s.x), dbl(s.v), dbl(a["inv_tau1"]), dbl(a["inv_tau2"]), dbl(a["beta"]), dbl(a["r"]), dbl(a["w"])]
    ind = [lng(a["indptr"]), lng(a["indices"])]
    gains = [dbl(a["c1"]), dbl(a["c2"])]
    ptr = lambda arr: arr.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
    L, D = ctypes.c_long, ctypes.c_double
    for symbol in ("cpg_heun_sub", "cpg_heun_lanes_sub"):
        out = np.full((g.shape[0], T, 8), np.nan)
        div = np.zeros(g.shape[0], dtype=np.uint8)
        getattr(lib, symbol)(L(g.shape[0]), L(16), L(8), L(T), D(0.01), L(S), D(DIVERGENCE_BOUND), *map(ptr, bufs),
                             L(a["w"].shape[1]), *map(ptr, ind), *map(ptr, gains), ptr(out), ptr(div))
        assert np.array_equal(out, rows[0]), symbol
        assert np.array_equal(out, lanes[0]), symbol


def _matsuoka_rhs(net, genome):
    """The network's ODE as an independent right-hand side (dense W from decode)."""
    p = net.decode(genome)
    osc = np.repeat(np.arange(len(net.oscillator_names)), 2)
    tau1, tau2, beta = p.tau1[0, osc], p.tau2[0, osc], p.beta[0, osc]
    W, r = p.W[0], p.r[0]
    n = r.size

    def rhs(_t, s):
        x, v = s[:n], s[n:]
        y = np.maximum(x, 0.0)
        return np.concatenate([(-x - beta * v - W @ y + r) / tau1, (-v + y) / tau2])

    return rhs, p


def _solve_ivp_outputs(net, genome, duration):
    from scipy.integrate import solve_ivp

    rhs, p = _matsuoka_rhs(net, genome)
    s0 = net.initial_state(1)
    sol = solve_ivp(rhs, (0.0, duration), np.concatenate([s0.x[0], s0.v[0]]), method="DOP853",
                    t_eval=net.times(duration), rtol=1e-11, atol=1e-12)
    assert sol.success
    y = np.maximum(sol.y[: len(net.neuron_names)].T, 0.0)
    return (p.c1[0] * y[:, 0::2] - p.c2[0] * y[:, 1::2])[None]


@pytest.mark.parametrize("case", ["paper_straight", "tau1_0.05", "tau1_0.1"])
def test_default_integration_matches_solve_ivp_on_small_time_constants(case):
    """Outputs over 10-30 s at the same times, largest joint relative error: the paper's genome
    (lkp tau2 at the bound 0.05 s) within 1 %; genomes with every tau1 at 0.05 or 0.1 s (W >= 0,
    the issue's family; some are near-chaotic) within 1 % in the median of five."""
    net = paper_network("straight")
    duration, window = 30.0, (10.0, 30.0)
    times = net.times(duration)
    if case == "paper_straight":
        genomes = paper_genome("straight")[None]
    else:
        genomes = tau1_family(net, float(case.split("_")[1]), 5, seed=0)
    default, coarse = [], []
    for genome in genomes:
        ref = _solve_ivp_outputs(net, genome, duration)
        default.append(output_error(net.simulate(genome, duration), ref, times, window)[0])
        coarse.append(output_error(net.simulate(genome, duration, substeps=1), ref, times, window)[0])
    assert np.median(default) <= 0.01, (case, default, coarse)
    assert np.median(coarse) > 2 * np.median(default)  # the test can tell the integrations apart
