"""Behaviour of the Matsuoka CPG network against independent truths (paper counts, analytic
scaling, convergence order, a plain re-implementation of the equations, one-way coupling)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from nao_cpg_env.cpg import CPGDivergenceError, CPGNetwork, CPGState, Coupling, Topology
from nao_cpg_env.networks import paper_genome, paper_network
from nao_cpg_env.joints import CPG_JOINTS

GAITS = ("straight", "circular")


def single_oscillator() -> CPGNetwork:
    """One two-neuron Matsuoka oscillator with symmetric mutual inhibition w."""
    return CPGNetwork(Topology(
        "single", shared=(), equal_inputs=True, couplings=(Coupling("w", ("osc",), ("osc",), ("transpose",)),),
        oscillators=("osc",), joints=("osc",), stages=(("osc",),),
    ))


# Matsuoka (1985) oscillation conditions: 1 + tau1/tau2 < w < 1 + beta (here 1.5 < 2.5 < 3.5).
OSC_PARAMS = {"osc.tau1": 0.5, "osc.tau2": 1.0, "osc.beta": 2.5, "osc.c1": 1.0, "osc.c2": 1.0,
              "osc.r": 1.0, "W[osc_e<-osc_f]": 2.5}


def upcrossing_periods(y: np.ndarray, dt: float) -> np.ndarray:
    """Intervals between linearly interpolated upward crossings of the mean."""
    y = y - y.mean()
    i = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    return np.diff((i + -y[i] / (y[i + 1] - y[i])) * dt)


def perturbed(net: CPGNetwork, base: np.ndarray, n: int, scale: float = 0.05, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(base * (1 + scale * rng.standard_normal((n, net.n_genes))), net.lower, net.upper)


def reference_heun(net: CPGNetwork, genome: np.ndarray, n_steps: int, dt: float) -> np.ndarray:
    """The paper's equations (Sec. II) written out with dense numpy, one genome, for comparison."""
    p = net.decode(genome)
    tau1 = np.repeat(p.tau1[0], 2)
    tau2 = np.repeat(p.tau2[0], 2)
    beta = np.repeat(p.beta[0], 2)
    r, W = p.r[0], p.W[0]
    s0 = net.initial_state(1)
    x, v = s0.x[0].copy(), s0.v[0].copy()

    def f(x, v):
        y = np.maximum(x, 0)
        return (-x - beta * v - W @ y + r) / tau1, (-v + y) / tau2

    out = []
    for _ in range(n_steps):
        k1x, k1v = f(x, v)
        k2x, k2v = f(x + dt * k1x, v + dt * k1v)
        x, v = x + dt / 2 * (k1x + k2x), v + dt / 2 * (k1v + k2v)
        y = np.maximum(x, 0)
        out.append(p.c1[0] * y[0::2] - p.c2[0] * y[1::2])
    return np.array(out)


# --------------------------------------------------------------------- description
@pytest.mark.parametrize("name, counts", [
    ("straight", {"internal": 35, "external": 7, "inhibition": 57}),
    ("circular", {"internal": 40, "external": 8, "inhibition": 57}),
    ("full", {"internal": 40, "external": 16, "inhibition": 232}),
])
def test_parameter_counts_match_paper(name, counts):
    net = paper_network(name)
    assert net.count() == counts
    assert net.n_genes == sum(counts.values()) == len(net.gene_names) == len(net.gene_kinds)
    assert [net.gene_kinds.count(k) for k in counts] == list(counts.values())


def test_straight_inhibition_blocks_have_paper_sizes():
    net = paper_network("straight")
    names = net.neuron_names
    block_of = {(t, s): cp.block for cp in net.topology.couplings for t in cp.targets for s in cp.sources}
    per_block: dict[str, int] = {}
    for g in net.genes:
        if g.kind == "inhibition":
            i, j = g.connections[0]
            block = block_of[(names[i][:3], names[j][:3])]
            per_block[block] = per_block.get(block, 0) + 1
    assert per_block == {"A1": 5, "A2": 12, "A3": 12, "A4": 4, "B1": 8, "B2": 8, "B3": 8}


@pytest.mark.parametrize("name", GAITS + ("full",))
def test_names_bounds_and_stages(name):
    net = paper_network(name)
    assert net.joint_names == CPG_JOINTS
    assert len(set(net.gene_names)) == net.n_genes
    pattern = re.compile(r"^([a-z]{3}(/[a-z]{3})?\.(tau1|tau2|beta|c1|c2|r|r1|r2)|W\[[a-z]{3}_[ef]<-[a-z]{3}_[ef]\])$")
    assert all(pattern.match(n) for n in net.gene_names)
    assert net.lower.shape == net.upper.shape == (net.n_genes,)
    assert np.all(net.lower < net.upper)
    stages = [net.stage_genes(k) for k in range(1, 6)]
    assert sorted(i for s in stages for i in s) == list(range(net.n_genes))
    assert [net.stage_joints(k) for k in range(1, 6)] == [(0, 1), (2, 3), (4, 5), (6,), (7,)]
    with pytest.raises(ValueError, match="stage"):
        net.stage_genes(6)


def test_stage_gene_counts_straight():
    net = paper_network("straight")
    # stage 1: 5 internal + 1 input + A1 (5); stage 2/3: 10 + 2 + 12 + 8; stage 4/5: 5 + 1 + 2 + 4
    assert [len(net.stage_genes(k)) for k in range(1, 6)] == [11, 32, 32, 12, 12]


def test_inhibition_genes_may_be_negative():
    net = paper_network("straight")
    inh = np.array(net.gene_kinds) == "inhibition"
    assert np.all(net.lower[inh] < 0)


# ------------------------------------------------------------------- paper genome
@pytest.mark.parametrize("name", GAITS)
def test_paper_genome_decodes_to_paper_values(name):
    net = paper_network(name)
    d = net.to_dict(paper_genome(name))
    # spot values from Table 1 / Table 2 and the appendix (the paper's Tables 1, 2 and appendix)
    if name == "straight":
        assert d["lkp.tau2"] == 0.050 and d["lap.c2"] == 9.655 and d["lhp/rhp.r"] == 2.452
    else:
        assert d["rkp.c1"] == 20.00 and d["rhp.c1"] == 5.278 and d["lhp.c1"] == 2.311
    assert d["W[lap_f<-lap_e]"] == -5.267 and d["W[rap_f<-rap_e]"] == -11.202
    W = net.decode(paper_genome(name)).W[0]
    n = net.neuron_names.index
    assert W[n("rhp_e"), n("rhp_f")] == W[n("lhp_e"), n("lhp_f")] == 4.092  # A1 mirror tie
    assert W[n("rhp_f"), n("lhp_e")] == W[n("lhp_e"), n("rhp_f")] == 0.944
    assert W[n("lkp_e"), n("rhp_e")] == 0.0 and W[n("lhp_e"), n("lkp_e")] == 0.0  # no such connection


# ------------------------------------------------------------- oscillator maths
def test_single_oscillator_oscillates_and_period_scales_with_time_constants():
    net = single_oscillator()
    g = net.from_dict(OSC_PARAMS)
    y = net.simulate(g, 60.0)[0, 2000:, 0]
    periods = upcrossing_periods(y, 0.01)
    assert np.ptp(y) > 0.5 and periods.size >= 8
    assert periods.std() < 1e-3 * periods.mean()  # a limit cycle, not a decaying transient
    slow = g.copy()
    for name in ("osc.tau1", "osc.tau2"):
        slow[net.gene_index(name)] *= 2
    y2 = net.simulate(slow, 120.0)[0, 4000:, 0]
    assert upcrossing_periods(y2, 0.01).mean() / periods.mean() == pytest.approx(2.0, rel=0.02)


@pytest.mark.parametrize("case", ["single", "straight"])
def test_heun_is_second_order(case):
    net, g = (single_oscillator(), None) if case == "single" else (paper_network("straight"), paper_genome("straight"))
    g = net.from_dict(OSC_PARAMS) if g is None else g
    ref = net.simulate(g, 2.0, dt=0.01 / 32, substeps=1)[0][31::32]
    err = [np.abs(net.simulate(g, 2.0, dt=0.01 / k, substeps=1)[0][k - 1::k] - ref).max() for k in (2, 4)]
    assert 3.2 < err[0] / err[1] < 4.8


@pytest.mark.parametrize("name", GAITS)
def test_simulate_equals_plain_numpy_heun(name):
    net = paper_network(name)
    g = perturbed(net, paper_genome(name), 1, seed=3)[0]
    np.testing.assert_allclose(net.simulate(g, 3.0, substeps=1)[0], reference_heun(net, g, 300, 0.01), rtol=0, atol=1e-10)
    s = int(net.substeps(g)[0])  # the default: s Heun steps per 10 ms
    np.testing.assert_allclose(net.simulate(g, 3.0)[0], reference_heun(net, g, 300 * s, 0.01 / s)[s - 1 :: s], rtol=0, atol=1e-10)


def test_batched_equals_one_at_a_time():
    net = paper_network("straight")
    G = perturbed(net, paper_genome("straight"), 6)
    batch = net.simulate(G, 5.0)
    single = np.concatenate([net.simulate(g, 5.0) for g in G])
    np.testing.assert_allclose(batch, single, rtol=0, atol=1e-12)
    assert batch.shape == (6, 500, 8)
    assert net.times(5.0).shape == (500,) and net.times(5.0)[0] == 0.01 and net.times(5.0)[-1] == 5.0


@pytest.mark.parametrize("name", GAITS)
def test_one_way_coupling_changes_only_own_stage(name):
    """Any gene of stage k >= 2 leaves every joint outside stage k bit-identical (hip pitches included)."""
    net = paper_network(name)
    base = paper_genome(name)
    genes = [i for k in range(2, 6) for i in net.stage_genes(k)]
    G = np.repeat(base[None], len(genes), axis=0)
    for row, i in enumerate(genes):
        G[row, i] = base[i] + 0.1 * (net.upper[i] - base[i])
    out, diverged = net.simulate(G, 4.0, return_status=True)
    ref = net.simulate(base, 4.0)[0]
    assert not diverged.any()
    changed_own = 0
    for row, i in enumerate(genes):
        own = list(net.stage_joints(net.genes[i].stage))
        others = [j for j in range(8) if j not in own]
        assert np.array_equal(out[row][:, others], ref[:, others]), net.gene_names[i]
        changed_own += not np.array_equal(out[row][:, own], ref[:, own])
    assert changed_own >= 0.9 * len(genes)  # the genes do act on their own stage


def test_stage1_genes_move_hip_pitches():
    net = paper_network("straight")
    g = paper_genome("straight")
    g2 = g.copy()
    g2[net.gene_index("lhp/rhp.tau1")] *= 1.2
    assert not np.array_equal(net.simulate(g, 2.0)[0, :, :2], net.simulate(g2, 2.0)[0, :, :2])


@pytest.mark.parametrize("name", GAITS)
@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_stage_simulator_equals_full_simulate(name, k):
    net = paper_network(name)
    base = paper_genome(name)
    idx = np.array(net.stage_genes(k))
    G = perturbed(net, base, 4, seed=k)
    f = net.stage_simulator(k, base, 3.0)
    modified = np.repeat(base[None], 4, axis=0)
    modified[:, idx] = G[:, idx]
    expected = net.simulate(modified, 3.0)[:, :, list(net.stage_joints(k))]
    got = f(G[:, idx])
    assert got.shape == (4, 300, len(net.stage_joints(k)))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    out, diverged = f(G[:, idx], return_status=True)
    assert diverged.shape == (4,) and not diverged.any()


def test_stage_simulator_refuses_a_network_without_one_way_coupling():
    net = paper_network("full")
    g = np.clip(np.zeros(net.n_genes), net.lower, net.upper)
    with pytest.raises(ValueError, match="one-way"):
        net.stage_simulator(2, g, 1.0)


def test_stepping_equals_simulate():
    net = paper_network("straight")
    G = perturbed(net, paper_genome("straight"), 3)
    params = net.decode(G)
    state = net.initial_state(3)
    ys = []
    for _ in range(250):
        state, y = net.step(state, params, 0.01)
        ys.append(y)
    np.testing.assert_allclose(np.stack(ys, axis=1), net.simulate(G, 2.5), rtol=0, atol=1e-12)


def test_step_extra_input_acts_like_input():
    net = paper_network("straight")
    g = paper_genome("straight")
    params = net.decode(g)
    bump = np.zeros((1, 16))
    bump[0, 4] = 0.3  # lkp_e
    s_a, y_a = net.step(net.initial_state(1), params, 0.01, extra_input=bump)
    lifted = net.decode(g)
    r = lifted.r.copy()
    r[0, 4] += 0.3
    s_b, y_b = net.step(net.initial_state(1), type(lifted)(**{**lifted.__dict__, "r": r}), 0.01)
    np.testing.assert_array_equal(s_a.x, s_b.x)
    np.testing.assert_array_equal(y_a, y_b)


# ------------------------------------------------------------------- initial state
def test_initial_state_deterministic_and_seeded():
    net = paper_network("straight")
    a, b = net.initial_state(4), net.initial_state(4)
    np.testing.assert_array_equal(a.x, b.x)
    assert np.all(a.v == 0) and np.count_nonzero(a.x[0]) == 8
    np.random.seed(123)
    before = np.random.random()
    np.random.seed(123)
    n1, n2 = net.initial_state(4, noise=0.01, seed=7), net.initial_state(4, noise=0.01, seed=7)
    assert np.random.random() == before  # global RNG untouched
    np.testing.assert_array_equal(n1.x, n2.x)
    assert not np.array_equal(n1.x, a.x)
    out = net.simulate(np.repeat(paper_genome("straight")[None], 4, 0), 1.0, initial_state=n1)
    assert np.isfinite(out).all()


# ---------------------------------------------------------------------- named access
@pytest.mark.parametrize("name", GAITS + ("full",))
def test_dict_round_trip(name):
    net = paper_network(name)
    g = np.random.default_rng(1).uniform(net.lower, net.upper)
    d = net.to_dict(g)
    assert list(d) == list(net.gene_names)
    np.testing.assert_array_equal(net.from_dict(d), g)


def test_from_dict_names_unknown_and_missing():
    net = paper_network("straight")
    d = net.to_dict(paper_genome("straight"))
    d["lkp.tau9"] = 1.0
    del d["W[lap_e<-lhp_f]"]
    with pytest.raises(ValueError, match=r"lkp\.tau9.*W\[lap_e<-lhp_f\]"):
        net.from_dict(d)


# ------------------------------------------------------------------------ bad input
def test_bad_genomes_name_the_gene():
    net = paper_network("straight")
    g = paper_genome("straight")
    with pytest.raises(ValueError, match="99"):
        net.simulate(g[:-1], 1.0)
    for bad in (np.nan, np.inf):
        b = g.copy()
        b[net.gene_index("lap.beta")] = bad
        with pytest.raises(ValueError, match=r"lap\.beta"):
            net.simulate(b, 1.0)
        with pytest.raises(ValueError, match=r"lap\.beta"):
            net.simulate(b, 1.0, check_bounds=False)
    b = np.repeat(g[None], 3, 0)
    b[2, net.gene_index("W[lkp_e<-lhp_f]")] = 13.0
    with pytest.raises(ValueError, match=r"W\[lkp_e<-lhp_f\].*individual\(s\) \[2\]"):
        net.simulate(b, 1.0)
    with pytest.raises(ValueError, match=r"W\[lkp_e<-lhp_f\]"):
        net.validate(b)
    assert np.isfinite(net.simulate(b, 1.0, check_bounds=False)).all()
    with pytest.raises(ValueError, match="dt"):
        net.simulate(g, 1.0, dt=0.0)
    with pytest.raises(ValueError, match="whole number"):
        net.simulate(g, 1.005, dt=0.01)
    with pytest.raises(ValueError, match="unknown network"):
        paper_network("zigzag")


def test_divergence_is_reported():
    net = paper_network("straight")
    g = paper_genome("straight")
    blow = g.copy()
    for i, kind in enumerate(net.gene_kinds):  # strong mutual excitation, fast neurons
        if kind == "inhibition":
            blow[i] = -12.0
    blow[net.gene_index("lkp.tau1")] = 0.05
    G = np.stack([g, blow, g])
    out, diverged = net.simulate(G, 5.0, return_status=True)
    assert diverged.tolist() == [False, True, False]
    assert np.isnan(out[1]).all() and np.isfinite(out[[0, 2]]).all()
    with pytest.raises(CPGDivergenceError, match=r"\[1\]") as info:
        net.simulate(G, 5.0)
    assert isinstance(info.value, ValueError) and info.value.rows.tolist() == [1]
    state, y, div = net.step(CPGState(np.full((1, 16), 1e5), np.zeros((1, 16))), net.decode(g), 0.01,
                             return_status=True)
    assert div.tolist() == [True] and np.isnan(state.x).all()


def test_online_step_rejects_what_is_not_a_state_or_params():
    net = paper_network("straight")
    params = net.decode(paper_genome("straight"))
    with pytest.raises(ValueError, match="state must be a CPGState"):
        net.step(np.zeros((1, 16)), params, 0.01)
    with pytest.raises(ValueError, match="params must be a CPGParams"):
        net.step(net.initial_state(1), paper_genome("straight"), 0.01)
