"""The population-major CPG kernel reproduces the row-by-row kernel bit for bit: outputs,
end states, divergence flags and positions, recordings, driven neurons, any thread count."""

from __future__ import annotations

import numpy as np
import pytest

from nao_cpg_env.cpg import kernel
from nao_cpg_env.networks import paper_genome, paper_network

GAITS = ("straight", "circular")


def mixed_genomes(net, base: np.ndarray, n: int, seed: int) -> np.ndarray:
    """Rows cycle through: the paper genome perturbed by 5 % (runs the whole time), one drawn
    uniformly within the bounds (often diverges, at varied steps), and one with strong mutual
    excitation and a fast knee (diverges within the first steps)."""
    rng = np.random.default_rng(seed)
    G = np.clip(base * (1 + 0.05 * rng.standard_normal((n, net.n_genes))), net.lower, net.upper)
    uniform = net.lower + rng.random((n, net.n_genes)) * (net.upper - net.lower)
    G[1::3] = uniform[1::3]
    blow = np.where(np.array(net.gene_kinds) == "inhibition", -12.0, base)
    blow[net.gene_index("lkp.tau1")] = 0.05
    G[2::3] = blow
    return G


def kernel_calls(monkeypatch, run) -> list[tuple[tuple, dict]]:
    """Arguments of every ``kernel.integrate`` call made by ``run()``."""
    calls = []
    real = kernel.integrate

    def spy(*args, **kwargs):
        calls.append((args, kwargs))
        return real(*args, **kwargs)

    monkeypatch.setattr(kernel, "integrate", spy)
    run()
    monkeypatch.setattr(kernel, "integrate", real)
    return calls


def assert_same(a: tuple, b: tuple) -> None:
    assert len(a) == len(b) == 5
    for u, v in zip(a, b):
        assert u.shape == v.shape and u.dtype == v.dtype
        assert np.array_equal(u, v, equal_nan=True)
        assert np.array_equal(np.isnan(u), np.isnan(v))


@pytest.mark.parametrize("name", GAITS)
@pytest.mark.parametrize("n_pop", [1, 3, 64, 200])
@pytest.mark.parametrize("parallel", [False, True])
def test_full_network_lanes_equal_rows(monkeypatch, name, n_pop, parallel):
    net = paper_network(name)
    G = mixed_genomes(net, paper_genome(name), n_pop, seed=n_pop)
    (args, kwargs), = kernel_calls(monkeypatch, lambda: net.simulate(G, 3.01, return_status=True))
    rows = kernel.integrate_rows(*args, **{**kwargs, "parallel": parallel})
    lanes = kernel.integrate_lanes(*args, **{**kwargs, "parallel": parallel})
    assert_same(lanes, rows)
    assert_same(kernel.integrate(*args, **kwargs), rows)
    out, _, _, diverged, _ = rows
    if n_pop >= 3:  # the mixture really exercises divergence, at several different steps
        assert diverged.any() and not diverged.all()
        first_nan = np.argmax(np.isnan(out[diverged, :, 0]), axis=1)
        assert np.unique(first_nan).size >= min(3, diverged.sum())
        assert np.isnan(out[diverged]).any(axis=(1, 2)).all() and np.isfinite(out[~diverged]).all()
    else:
        assert not diverged.any()


@pytest.mark.parametrize("name", GAITS)
@pytest.mark.parametrize("k", [1, 2, 4])
@pytest.mark.parametrize("n_pop", [1, 3, 64, 200])
def test_stage_simulator_lanes_equal_rows_with_drive_and_recording(monkeypatch, name, k, n_pop):
    net = paper_network(name)
    base = paper_genome(name)
    genes = list(net.stage_genes(k))
    G = mixed_genomes(net, base, n_pop, seed=10 * k + n_pop)[:, genes]
    f = net.stage_simulator(k, base, 2.0)
    calls = kernel_calls(monkeypatch, lambda: f(G, return_status=True))
    # one stage call per substep count in use (and the hip pitches' own run, recorded, for a new count)
    calls = [(a, kw) for a, kw in calls if kw.get("rec_idx") is None]
    assert calls
    for args, kwargs in calls:
        drive = kwargs["drive"]
        assert drive.shape[2] == (0 if k == 1 else 2)
        n = args[0].shape[1]
        rec_idx = np.arange(n + drive.shape[2])[::-1].copy()  # every neuron, the driven ones included
        for parallel in (False, True):
            rows = kernel.integrate_rows(*args, **{**kwargs, "rec_idx": rec_idx, "parallel": parallel})
            lanes = kernel.integrate_lanes(*args, **{**kwargs, "rec_idx": rec_idx, "parallel": parallel})
            assert_same(lanes, rows)
        rec = rows[4]
        live = ~rows[3]
        if drive.shape[2]:  # the driven neurons are recorded as they were fed in, at every substep
            np.testing.assert_array_equal(rec[live][:, :, :, : drive.shape[2]], np.broadcast_to(
                drive[None, :, :, ::-1], (live.sum(),) + drive.shape))


def test_many_chunks_and_ragged_lengths(monkeypatch):
    """More rows than one chunk holds, a step count not a multiple of the output block."""
    net = paper_network("straight")
    G = mixed_genomes(net, paper_genome("straight"), 301, seed=7)
    (args, kwargs), = kernel_calls(monkeypatch, lambda: net.simulate(G, 1.01, return_status=True))
    rows = kernel.integrate_rows(*args, **kwargs)
    for parallel in (False, True):
        assert_same(kernel.integrate_lanes(*args, **{**kwargs, "parallel": parallel}), rows)


def test_stepping_one_row_equals_batched_simulate_bitwise():
    """Row kernel (one step at a time, few rows) against the population-major batch."""
    net = paper_network("straight")
    rng = np.random.default_rng(3)
    base = paper_genome("straight")
    G = np.clip(base * (1 + 0.05 * rng.standard_normal((8, net.n_genes))), net.lower, net.upper)
    batched = net.simulate(G, 0.5)
    params = net.decode(G)
    state = net.initial_state(8)
    ys = []
    for _ in range(50):
        state, y = net.step(state, params, 0.01)
        ys.append(y)
    np.testing.assert_array_equal(np.stack(ys, axis=1), batched)


def test_diverged_state_is_the_first_out_of_bounds():
    """Divergence rule: stop at the first step whose updated state leaves the bound."""
    net = paper_network("straight")
    G = mixed_genomes(net, paper_genome("straight"), 12, seed=5)
    params = net.decode(G)
    every = np.arange(16)
    args = net._kernel_args(params, every, np.arange(8))
    s0 = net.initial_state(12)
    bound = 50.0
    out, x_end, v_end, diverged, _ = kernel.integrate_lanes(
        s0.x, s0.v, drive=np.zeros((200, 2, 0)), dt=0.01, n_steps=200, bound=bound, **args)
    assert diverged.any()
    for p in np.flatnonzero(diverged):
        t = int(np.argmax(np.isnan(out[p, :, 0])))
        assert np.isnan(out[p, t:]).all() and np.isfinite(out[p, :t]).all()
        # the diverged state is out of bounds, the state one step earlier (re-run for t steps) is not
        assert not (np.abs(x_end[p]) <= bound).all() or not (np.abs(v_end[p]) <= bound).all()
        if t:
            one = {k: (a[p:p + 1] if a.ndim == 2 and a.shape[0] == 12 else a) for k, a in args.items()}
            _, xe, ve, dv, _ = kernel.integrate_rows(
                s0.x[p:p + 1], s0.v[p:p + 1], drive=np.zeros((t, 2, 0)), dt=0.01, n_steps=t, bound=bound, **one)
            assert not dv[0] and (np.abs(xe) <= bound).all() and (np.abs(ve) <= bound).all()


@pytest.mark.parametrize("name", GAITS)
def test_stage_simulators_equal_full_simulate_bitwise(name):
    """Stage-wise (driven hip pitches, few neurons) and whole-network batches agree exactly."""
    net = paper_network(name)
    base = paper_genome(name)
    rng = np.random.default_rng(11)
    G = np.clip(base * (1 + 0.05 * rng.standard_normal((64, net.n_genes))), net.lower, net.upper)
    for k in range(1, net.n_stages + 1):
        idx = list(net.stage_genes(k))
        modified = np.repeat(base[None], 64, axis=0)
        modified[:, idx] = G[:, idx]
        full = net.simulate(modified, 2.0)[:, :, list(net.stage_joints(k))]
        np.testing.assert_array_equal(net.stage_simulator(k, base, 2.0)(G[:, idx]), full)
