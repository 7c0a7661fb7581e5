"""Compiled Heun (improved Euler) integration of a population of Matsuoka networks.

Per neuron ``i`` (``y = max(x, 0)``)::

    dx_i/dt = (-x_i - beta_i v_i - sum_j W[i <- j] y_j + r_i) / tau1_i
    dv_i/dt = (-v_i + y_i) / tau2_i

Heun's step: ``k1 = f(s)``, ``k2 = f(s + dt k1)``, ``s <- s + dt (k1 + k2) / 2``.
``W`` is sparse and shared in pattern across the population: ``indptr`` /
``indices`` list the sources of each target neuron (CSR), ``w[p, k]`` the
weights. Sources with index ``>= N`` are *driven* neurons whose output is read
from ``drive[t, substep, d]`` instead of being integrated (the upstream hip
pitches of a stage simulation). One row of the population is integrated by
exactly the same arithmetic whatever the population size, layout or thread count, so
batched, step-by-step and stage-wise results are bit-identical.

Two layouts: :func:`integrate_rows` integrates one row after the other (the state of a
row in registers / L1); :func:`integrate_lanes` is population-major, the state held as
``[neuron, row]`` so that the innermost loops run across the population and vectorise.
:func:`integrate` picks one by population size (``MIN_LANES_ROWS``, ``MIN_LANES_WORK``).
Neither uses fast-math (no reassociation, no FMA contraction).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import get_num_threads, njit, prange


@njit(cache=True, fastmath=False)
def _integrate_row(p, x0, v0, inv_tau1, inv_tau2, beta, r, w, indptr, indices, drive,
                   c1, c2, dt, n_sub, n_steps, bound, out, rec_idx, rec, x_end, v_end, diverged):
    n = x0.shape[1]
    n_drive = drive.shape[2]
    n_out = c1.shape[1]
    n_rec = rec_idx.shape[0]
    x = x0[p].copy()
    v = v0[p].copy()
    wp, bp, rp, it1, it2 = w[p], beta[p], r[p], inv_tau1[p], inv_tau2[p]  # row views
    c1p, c2p, outp = c1[p], c2[p], out[p]
    y = np.empty(n + n_drive)
    k1x = np.empty(n)
    k1v = np.empty(n)
    xp = np.empty(n)
    vp = np.empty(n)
    S = n_sub[p]
    h = dt / S
    half_h = 0.5 * h
    for t in range(n_steps):
        ok = True
        for u in range(S):
            tu = t * S + u
            for i in range(n):
                y[i] = x[i] if x[i] > 0.0 else 0.0
            for d in range(n_drive):
                y[n + d] = drive[tu, 0, d]
            for q in range(n_rec):
                rec[p, tu, 0, q] = y[rec_idx[q]]
            for i in range(n):
                s = 0.0
                for k in range(indptr[i], indptr[i + 1]):
                    s += wp[k] * y[indices[k]]
                k1x[i] = (-x[i] - bp[i] * v[i] - s + rp[i]) * it1[i]
                k1v[i] = (-v[i] + y[i]) * it2[i]
                xp[i] = x[i] + h * k1x[i]
                vp[i] = v[i] + h * k1v[i]
            for i in range(n):
                y[i] = xp[i] if xp[i] > 0.0 else 0.0
            for d in range(n_drive):
                y[n + d] = drive[tu, 1, d]
            for q in range(n_rec):
                rec[p, tu, 1, q] = y[rec_idx[q]]
            for i in range(n):
                s = 0.0
                for k in range(indptr[i], indptr[i + 1]):
                    s += wp[k] * y[indices[k]]
                k2x = (-xp[i] - bp[i] * vp[i] - s + rp[i]) * it1[i]
                k2v = (-vp[i] + y[i]) * it2[i]
                x[i] = x[i] + half_h * (k1x[i] + k2x)
                v[i] = v[i] + half_h * (k1v[i] + k2v)
                if not (abs(x[i]) <= bound and abs(v[i]) <= bound):  # also catches NaN
                    ok = False
            if not ok:
                break
        if not ok:
            diverged[p] = True
            break
        for m in range(n_out):
            ye = x[2 * m] if x[2 * m] > 0.0 else 0.0
            yf = x[2 * m + 1] if x[2 * m + 1] > 0.0 else 0.0
            outp[t, m] = c1p[m] * ye - c2p[m] * yf
    for i in range(n):
        x_end[p, i] = x[i]
        v_end[p, i] = v[i]


@njit(cache=True)
def _integrate_serial(x0, v0, inv_tau1, inv_tau2, beta, r, w, indptr, indices, drive,
                      c1, c2, dt, n_sub, n_steps, bound, out, rec_idx, rec, x_end, v_end, diverged):
    for p in range(x0.shape[0]):
        _integrate_row(p, x0, v0, inv_tau1, inv_tau2, beta, r, w, indptr, indices, drive,
                       c1, c2, dt, n_sub, n_steps, bound, out, rec_idx, rec, x_end, v_end, diverged)


@njit(cache=True, parallel=True)
def _integrate_parallel(x0, v0, inv_tau1, inv_tau2, beta, r, w, indptr, indices, drive,
                        c1, c2, dt, n_sub, n_steps, bound, out, rec_idx, rec, x_end, v_end, diverged):
    for p in prange(x0.shape[0]):
        _integrate_row(p, x0, v0, inv_tau1, inv_tau2, beta, r, w, indptr, indices, drive,
                       c1, c2, dt, n_sub, n_steps, bound, out, rec_idx, rec, x_end, v_end, diverged)


# --------------------------------------------------------------------------- population-major
#: Sources per neuron summed in the last (fused) lane pass; shorter source lists are
#: front-padded with zero terms (see :func:`_pad_sources`).
_FUSED = 4
#: Steps of outputs a chunk buffers before writing them out row by row.
_OUT_BLOCK = 32
#: Lanes (rows) per chunk at most; inner chunk boundaries are multiples of 4 (one AVX2 vector).
_LANES = 128
#: Fields of the per-neuron lane state ``st[neuron, field, lane]``.
_X, _V, _IT1, _IT2, _B, _R, _K1X, _K1V = range(8)
_N_FIELDS = 8
#: :func:`integrate` uses the population-major kernel for at least this many rows and
#: ``MIN_LANES_WORK`` Heun steps of rows (below, its set-up costs more than it saves), or for at least
#: this many rows given a prepared :class:`LanesPlan` (no set-up left).
MIN_LANES_ROWS = 4
MIN_LANES_WORK = 256


@njit(cache=True)
def _pad_sources(indptr, indices, zero_row):
    """Source lists front-padded to ``>= _FUSED`` entries: ``(ptr, src, wk)``; a padding entry reads
    the all-zero row ``zero_row`` with weight 0 (``wk = -1``). Exact: it adds +0.0 * +0.0 to the
    sum while the sum is still its start value +0.0."""
    n = indptr.shape[0] - 1
    total = 0
    for i in range(n):
        total += max(indptr[i + 1] - indptr[i], _FUSED)
    ptr = np.empty(n + 1, dtype=np.intp)
    src = np.empty(total, dtype=np.intp)
    wk = np.empty(total, dtype=np.intp)
    ptr[0] = 0
    e = 0
    for i in range(n):
        for _ in range(_FUSED - (indptr[i + 1] - indptr[i])):
            src[e] = zero_row
            wk[e] = -1
            e += 1
        for k in range(indptr[i], indptr[i + 1]):
            src[e] = indices[k]
            wk[e] = k
            e += 1
        ptr[i + 1] = e
    return ptr, src, wk


@njit(inline="always")
def _leading_sums(s, wl, src, y, ka, kf, na):
    """``s[l]`` = the sum, in source order, of terms ``ka .. kf-1`` of one neuron for the live lanes
    (the last ``_FUSED`` terms are added where the state is updated); False when there are none."""
    if kf <= ka:
        return False
    j = src[ka]
    for l in range(na):
        s[l] = 0.0 + wl[ka, l] * y[j, l]
    for e in range(ka + 1, kf):
        j = src[e]
        for l in range(na):
            s[l] += wl[e, l] * y[j, l]
    return True


@njit(cache=True, fastmath=False)
def _integrate_lanes(p0, p1, order, n_sub, x0, v0, inv_tau1, inv_tau2, beta, r, w, ptr, src, wk, drive,
                     c1, c2, dt, n_steps, bound, out, rec_idx, rec, x_end, v_end, diverged):
    """Rows ``order[p0 .. p1-1]`` (at most ``_LANES``, all with ``n_sub`` substeps) as lanes: every array is ``[neuron (or term), lane]``
    and the innermost loops run over the live lanes, which stay packed in ``0 .. na-1`` (a
    diverged lane is replaced by the last live one). Same IEEE operations per row as
    :func:`_integrate_row`. The fixed lane width lets the compiler address fields by constant offsets."""
    n = x0.shape[1]
    n_drive = drive.shape[2]
    n_out = c1.shape[1]
    n_rec = rec_idx.shape[0]
    n_terms = wk.shape[0]
    L = p1 - p0
    st = np.empty((n, _N_FIELDS, _LANES))  # per neuron: x, v, 1/tau1, 1/tau2, beta, r, k1x, k1v
    wl = np.empty((n_terms, _LANES))
    g1 = np.empty((n_out, _LANES))
    g2 = np.empty((n_out, _LANES))
    y1 = np.zeros((n + n_drive + 1, _LANES))  # outputs at the step's start; the last row stays 0
    y2 = np.zeros((n + n_drive + 1, _LANES))  # outputs at the Euler predictor
    s = np.zeros(_LANES)
    bad = np.zeros(_LANES, dtype=np.bool_)
    row = np.empty(_LANES, dtype=np.intp)
    ob = np.empty((_OUT_BLOCK, n_out, _LANES))  # outputs of steps t0 .. t, written out per row
    for l in range(L):
        row[l] = order[p0 + l]
    for i in range(n):
        for l in range(L):
            p = row[l]
            xi = x0[p, i]
            st[i, _X, l] = xi
            st[i, _V, l] = v0[p, i]
            st[i, _IT1, l] = inv_tau1[p, i]
            st[i, _IT2, l] = inv_tau2[p, i]
            st[i, _B, l] = beta[p, i]
            st[i, _R, l] = r[p, i]
            y1[i, l] = xi if xi > 0.0 else 0.0
    for e in range(n_terms):
        k = wk[e]
        for l in range(L):
            wl[e, l] = w[row[l], k] if k >= 0 else 0.0
    for m in range(n_out):
        for l in range(L):
            g1[m, l] = c1[row[l], m]
            g2[m, l] = c2[row[l], m]
    S = n_sub
    h = dt / S
    half_h = 0.5 * h
    na = L
    t0 = 0
    for t in range(n_steps):
        if na == 0:
            break
        tb = t - t0
        for u in range(S):
            if na == 0:
                break
            tu = t * S + u
            for d in range(n_drive):
                d1 = drive[tu, 0, d]
                d2 = drive[tu, 1, d]
                for l in range(na):
                    y1[n + d, l] = d1
                    y2[n + d, l] = d2
            for q in range(n_rec):
                j = rec_idx[q]
                for l in range(na):
                    rec[row[l], tu, 0, q] = y1[j, l]
            # k1 and the predictor's outputs y2 (the predictor itself is recomputed below)
            for i in range(n):
                ka = ptr[i]
                kf = ptr[i + 1] - _FUSED
                many = _leading_sums(s, wl, src, y1, ka, kf, na)
                j0, j1, j2, j3 = src[kf], src[kf + 1], src[kf + 2], src[kf + 3]
                for l in range(na):
                    acc = s[l] if many else 0.0
                    sm = (acc + wl[kf, l] * y1[j0, l] + wl[kf + 1, l] * y1[j1, l] + wl[kf + 2, l] * y1[j2, l]
                          + wl[kf + 3, l] * y1[j3, l])
                    xi = st[i, _X, l]
                    vi = st[i, _V, l]
                    ax = (-xi - st[i, _B, l] * vi - sm + st[i, _R, l]) * st[i, _IT1, l]
                    av = (-vi + y1[i, l]) * st[i, _IT2, l]
                    st[i, _K1X, l] = ax
                    st[i, _K1V, l] = av
                    xq = xi + h * ax
                    y2[i, l] = xq if xq > 0.0 else 0.0
            for q in range(n_rec):
                j = rec_idx[q]
                for l in range(na):
                    rec[row[l], tu, 1, q] = y2[j, l]
            # k2, the corrected state and its outputs y1
            for i in range(n):
                ka = ptr[i]
                kf = ptr[i + 1] - _FUSED
                many = _leading_sums(s, wl, src, y2, ka, kf, na)
                j0, j1, j2, j3 = src[kf], src[kf + 1], src[kf + 2], src[kf + 3]
                for l in range(na):
                    acc = s[l] if many else 0.0
                    sm = (acc + wl[kf, l] * y2[j0, l] + wl[kf + 1, l] * y2[j1, l] + wl[kf + 2, l] * y2[j2, l]
                          + wl[kf + 3, l] * y2[j3, l])
                    xi = st[i, _X, l]
                    vi = st[i, _V, l]
                    ax = st[i, _K1X, l]
                    av = st[i, _K1V, l]
                    xq = xi + h * ax
                    vq = vi + h * av
                    bx = (-xq - st[i, _B, l] * vq - sm + st[i, _R, l]) * st[i, _IT1, l]
                    bv = (-vq + y2[i, l]) * st[i, _IT2, l]
                    xn = xi + half_h * (ax + bx)
                    vn = vi + half_h * (av + bv)
                    st[i, _X, l] = xn
                    st[i, _V, l] = vn
                    y1[i, l] = xn if xn > 0.0 else 0.0
                    bad[l] |= not ((abs(xn) <= bound) & (abs(vn) <= bound))  # also catches NaN
            n_bad = 0
            for l in range(na):
                n_bad += bad[l]
            if n_bad:
                l = 0
                while l < na:
                    if not bad[l]:
                        l += 1
                        continue
                    p = row[l]
                    diverged[p] = True
                    for i in range(n):
                        x_end[p, i] = st[i, _X, l]
                        v_end[p, i] = st[i, _V, l]
                    for b in range(tb):
                        for m in range(n_out):
                            out[p, t0 + b, m] = ob[b, m, l]
                    for b in range(t, n_steps):
                        for m in range(n_out):
                            out[p, b, m] = np.nan
                    na -= 1
                    bad[l] = bad[na]  # move the last live lane into slot l and look at it again
                    bad[na] = False
                    if l < na:
                        row[l] = row[na]
                        for i in range(n):
                            st[i, _X, l] = st[i, _X, na]
                            st[i, _V, l] = st[i, _V, na]
                            y1[i, l] = y1[i, na]
                            st[i, _IT1, l] = st[i, _IT1, na]
                            st[i, _IT2, l] = st[i, _IT2, na]
                            st[i, _B, l] = st[i, _B, na]
                            st[i, _R, l] = st[i, _R, na]
                        for e in range(n_terms):
                            wl[e, l] = wl[e, na]
                        for m in range(n_out):
                            g1[m, l] = g1[m, na]
                            g2[m, l] = g2[m, na]
                            for b in range(tb):
                                ob[b, m, l] = ob[b, m, na]
        for m in range(n_out):
            for l in range(na):
                ob[tb, m, l] = g1[m, l] * y1[2 * m, l] - g2[m, l] * y1[2 * m + 1, l]
        if tb == _OUT_BLOCK - 1 or t == n_steps - 1:
            for l in range(na):
                p = row[l]
                for u in range(tb + 1):
                    for m in range(n_out):
                        out[p, t0 + u, m] = ob[u, m, l]
            t0 = t + 1
    for l in range(na):
        p = row[l]
        for i in range(n):
            x_end[p, i] = st[i, _X, l]
            v_end[p, i] = st[i, _V, l]


@njit(cache=True)
def _lanes_serial(bounds, order, chunk_sub, x0, v0, inv_tau1, inv_tau2, beta, r, w, ptr, src, wk, drive,
                  c1, c2, dt, n_steps, bound, out, rec_idx, rec, x_end, v_end, diverged):
    for c in range(bounds.shape[0] - 1):
        _integrate_lanes(bounds[c], bounds[c + 1], order, chunk_sub[c], x0, v0, inv_tau1, inv_tau2, beta, r, w, ptr, src, wk, drive,
                         c1, c2, dt, n_steps, bound, out, rec_idx, rec, x_end, v_end, diverged)


@njit(cache=True, parallel=True)
def _lanes_parallel(bounds, order, chunk_sub, x0, v0, inv_tau1, inv_tau2, beta, r, w, ptr, src, wk, drive,
                    c1, c2, dt, n_steps, bound, out, rec_idx, rec, x_end, v_end, diverged):
    for c in prange(bounds.shape[0] - 1):
        _integrate_lanes(bounds[c], bounds[c + 1], order, chunk_sub[c], x0, v0, inv_tau1, inv_tau2, beta, r, w, ptr, src, wk, drive,
                         c1, c2, dt, n_steps, bound, out, rec_idx, rec, x_end, v_end, diverged)


def _substeps(n_pop: int, substeps, n_steps: int, drive: np.ndarray, rec_idx) -> np.ndarray:
    """Heun substeps per output step of every row, ``(P,)`` ints >= 1 (``None``: 1). Driven
    neurons and recordings are sampled at every substep, so a call with either needs one count."""
    n_sub = np.ones(n_pop, dtype=np.intp) if substeps is None else \
        np.ascontiguousarray(np.broadcast_to(np.asarray(substeps, dtype=np.intp), (n_pop,)))
    if n_sub.size and n_sub.min() < 1:
        raise ValueError(f"substeps must be >= 1, got {int(n_sub.min())}")
    uniform = int(n_sub[0]) if n_sub.size and np.all(n_sub == n_sub[0]) else None
    if drive.shape[2] or (rec_idx is not None and len(rec_idx)):
        if uniform is None:
            raise ValueError("driven neurons or recorded neurons need one substep count for every row")
        if drive.shape[2] and drive.shape[0] != n_steps * uniform:
            raise ValueError(f"drive has {drive.shape[0]} rows, expected n_steps * substeps = {n_steps * uniform}")
    return n_sub


def _prepare(x0: np.ndarray, n_steps: int, rec_idx, n_sub: np.ndarray):
    """``(rec_idx, rec, x_end, v_end, diverged)`` buffers for one call."""
    rec_idx = np.zeros(0, dtype=np.intp) if rec_idx is None else np.ascontiguousarray(rec_idx, dtype=np.intp)
    n_pop = x0.shape[0]
    n_rec_steps = n_steps * (int(n_sub[0]) if rec_idx.shape[0] and n_pop else 1)
    rec = np.full((n_pop, n_rec_steps, 2, rec_idx.shape[0]), np.nan)
    return rec_idx, rec, np.empty(x0.shape), np.empty(x0.shape), np.zeros(n_pop, dtype=np.bool_)


def _use_threads(n_pop: int, parallel: bool | None) -> bool:
    return (n_pop > 1 and get_num_threads() > 1) if parallel is None else bool(parallel)


def integrate_rows(x0, v0, inv_tau1, inv_tau2, beta, r, w, indptr, indices, drive, c1, c2,
                   dt: float, n_steps: int, bound: float, rec_idx=None,
                   parallel: bool | None = None, substeps=None) -> tuple[np.ndarray, ...]:
    """:func:`integrate` with the row-by-row kernel."""
    c = np.ascontiguousarray
    x0 = c(x0, dtype=np.float64)
    drive = c(drive)
    n_sub = _substeps(x0.shape[0], substeps, int(n_steps), drive, rec_idx)
    rec_idx, rec, x_end, v_end, diverged = _prepare(x0, n_steps, rec_idx, n_sub)
    out = np.full((x0.shape[0], n_steps, c1.shape[1]), np.nan)
    kernel = _integrate_parallel if _use_threads(x0.shape[0], parallel) else _integrate_serial
    kernel(x0, c(v0), c(inv_tau1), c(inv_tau2), c(beta), c(r), c(w), c(indptr), c(indices), drive,
           c(c1), c(c2), float(dt), n_sub, int(n_steps), float(bound), out, rec_idx, rec, x_end, v_end, diverged)
    return out, x_end, v_end, diverged, rec


def _chunk_bounds(n_pop: int, n_threads: int) -> np.ndarray:
    """Row boundaries of near-equal chunks: a multiple of ``n_threads`` chunks of at most
    ``_LANES`` rows (fewer for tiny populations), inner boundaries multiples of 4."""
    n_chunks = -(-max(n_threads, -(-n_pop // _LANES)) // n_threads) * n_threads
    b = [0]
    for k in range(1, n_chunks):
        edge = min(n_pop, -(-(k * n_pop // n_chunks) // 4) * 4)
        if edge > b[-1]:
            b.append(edge)
    if b[-1] < n_pop:
        b.append(n_pop)
    return np.array(b, dtype=np.intp)


def _grouped_chunks(n_sub: np.ndarray, n_threads: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(order, bounds, chunk_substeps)``: rows ordered by substep count (stable), cut into
    chunks that never mix two counts; each group is split as :func:`_chunk_bounds` would split
    a population of its size."""
    order = np.argsort(n_sub, kind="stable").astype(np.intp)
    counts, starts = np.unique(n_sub[order], return_index=True)
    bounds, subs = [0], []
    for value, start, stop in zip(counts, starts, list(starts[1:]) + [n_sub.size]):
        for edge in _chunk_bounds(int(stop - start), n_threads)[1:]:
            bounds.append(int(start + edge))
            subs.append(int(value))
    return order, np.array(bounds, dtype=np.intp), np.array(subs, dtype=np.intp)


class LanesPlan(NamedTuple):
    """What :func:`integrate_lanes` derives from the substep counts, the thread count and the network's
    sources before integrating (:func:`lanes_plan`); a caller stepping one population again and again
    makes it once."""

    n_sub: np.ndarray
    threads: bool
    order: np.ndarray
    bounds: np.ndarray
    chunk_sub: np.ndarray
    ptr: np.ndarray
    src: np.ndarray
    wk: np.ndarray


def lanes_plan(n_sub: np.ndarray, indptr, indices, n_state: int, n_drive: int, parallel: bool | None = None) -> LanesPlan:
    """The :class:`LanesPlan` of rows with ``n_sub (P,)`` substeps (checked as :func:`integrate` checks them),
    CSR sources ``indptr`` / ``indices`` over ``n_state`` integrated and ``n_drive`` driven neurons."""
    n_sub = np.ascontiguousarray(n_sub, dtype=np.intp)
    threads = _use_threads(n_sub.size, parallel)
    order, bounds, chunk_sub = _grouped_chunks(n_sub, get_num_threads() if threads else 1)
    c = np.ascontiguousarray
    ptr, src, wk = _pad_sources(c(indptr, dtype=np.intp), c(indices, dtype=np.intp), n_state + n_drive)
    return LanesPlan(n_sub, threads, order, bounds, chunk_sub, ptr, src, wk)


class PreparedStep:
    """One output step of :func:`integrate` with a ``plan`` (serial; no drive, no recordings) on fixed kernel
    arrays ``args`` (:func:`integrate`'s per-neuron arrays and CSR sources, ``r`` the tonic input without
    any extra), set up once: the kernel call :func:`integrate` makes for these arrays, so the same bits,
    without its per-call conversions and buffers (a controller's tick)."""

    def __init__(self, args: dict, plan: LanesPlan, dt: float, bound: float):
        if plan.threads:
            raise ValueError("a prepared step is serial: make its plan with parallel=False")
        c = np.ascontiguousarray
        self.args = {name: c(value) for name, value in args.items()}
        self.plan, self.dt, self.bound = plan, float(dt), float(bound)
        self.n_pop, self.n_out = self.args["r"].shape[0], self.args["c1"].shape[1]
        self._lanes = self.n_pop >= MIN_LANES_ROWS  # the kernel integrate() picks for a plan
        self._n_sub = c(plan.n_sub, dtype=np.intp)
        self._drive = np.zeros((1, 2, 0))
        self._rec_idx = np.zeros(0, dtype=np.intp)
        self._rec = np.full((self.n_pop, 1, 2, 0), np.nan)

    def __call__(self, x0: np.ndarray, v0: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(out (P, 1, M), x_end, v_end, diverged (P,))`` of one step from ``x0``, ``v0`` with tonic input ``r``."""
        a, plan = self.args, self.plan
        x0 = np.ascontiguousarray(x0, dtype=np.float64)
        v0 = np.ascontiguousarray(v0, dtype=np.float64)
        x_end, v_end = np.empty(x0.shape), np.empty(x0.shape)
        diverged = np.zeros(self.n_pop, dtype=np.bool_)
        if self._lanes:
            out = np.empty((self.n_pop, 1, self.n_out))
            _lanes_serial(plan.bounds, plan.order, plan.chunk_sub, x0, v0, a["inv_tau1"], a["inv_tau2"], a["beta"], r,
                          a["w"], plan.ptr, plan.src, plan.wk, self._drive, a["c1"], a["c2"], self.dt, 1, self.bound,
                          out, self._rec_idx, self._rec, x_end, v_end, diverged)
        else:
            out = np.full((self.n_pop, 1, self.n_out), np.nan)
            _integrate_serial(x0, v0, a["inv_tau1"], a["inv_tau2"], a["beta"], r, a["w"], a["indptr"], a["indices"],
                              self._drive, a["c1"], a["c2"], self.dt, self._n_sub, 1, self.bound, out, self._rec_idx,
                              self._rec, x_end, v_end, diverged)
        return out, x_end, v_end, diverged


def integrate_lanes(x0, v0, inv_tau1, inv_tau2, beta, r, w, indptr, indices, drive, c1, c2,
                    dt: float, n_steps: int, bound: float, rec_idx=None,
                    parallel: bool | None = None, substeps=None, plan: LanesPlan | None = None) -> tuple[np.ndarray, ...]:
    """:func:`integrate` with the population-major kernel: rows grouped by substep count and
    split into chunks of at most ``_LANES`` (as many per thread), each integrated as lanes by
    :func:`_integrate_lanes`. ``plan``: a :func:`lanes_plan` of these rows' substeps and sources (then
    ``substeps`` and ``parallel`` are the plan's)."""
    c = np.ascontiguousarray
    x0 = c(x0, dtype=np.float64)
    drive = c(drive)
    n_pop = x0.shape[0]
    if plan is None:
        n_sub = _substeps(n_pop, substeps, int(n_steps), drive, rec_idx)
        plan = lanes_plan(n_sub, indptr, indices, x0.shape[1], drive.shape[2], parallel)
    elif plan.n_sub.shape != (n_pop,):
        raise ValueError(f"the plan is for {plan.n_sub.size} rows, got {n_pop}")
    elif drive.shape[2] or (rec_idx is not None and len(rec_idx)):
        _substeps(n_pop, plan.n_sub, int(n_steps), drive, rec_idx)  # the plan's counts were checked when it was made
    rec_idx, rec, x_end, v_end, diverged = _prepare(x0, n_steps, rec_idx, plan.n_sub)
    out = np.empty((n_pop, n_steps, c1.shape[1]))  # every element is written (NaN after divergence)
    kernel = _lanes_parallel if plan.threads and plan.bounds.size > 2 else _lanes_serial
    kernel(plan.bounds, plan.order, plan.chunk_sub, x0, c(v0), c(inv_tau1), c(inv_tau2), c(beta), c(r), c(w),
           plan.ptr, plan.src, plan.wk, drive,
           c(c1), c(c2), float(dt), int(n_steps), float(bound), out, rec_idx, rec, x_end, v_end, diverged)
    return out, x_end, v_end, diverged, rec


def integrate(x0, v0, inv_tau1, inv_tau2, beta, r, w, indptr, indices, drive, c1, c2,
              dt: float, n_steps: int, bound: float, rec_idx=None,
              parallel: bool | None = None, substeps=None, plan: LanesPlan | None = None) -> tuple[np.ndarray, ...]:
    """Run the kernel; returns ``(out (P,T,M), x_end, v_end, diverged (P,), rec (P,T*S,2,R))``.

    Every output step ``dt`` is made of ``substeps`` Heun steps of ``dt / substeps`` (per row,
    ``(P,)`` or one int; default 1); outputs are sampled once per output step. Driven neurons
    (``drive (T*S, 2, D)``) and recordings are per substep and need one count for all rows.
    Rows that diverge stop early; their remaining outputs are left as NaN (``x_end``,
    ``v_end``: the first state out of bounds). ``parallel=None`` uses threads when the
    population has more than one row and numba has more than one thread
    (``numba.set_num_threads``). Populations of ``MIN_LANES_ROWS`` rows and ``MIN_LANES_WORK``
    Heun steps (rows x steps x the largest substep count) or more go to :func:`integrate_lanes`,
    others to :func:`integrate_rows`; the results are the same bit for bit. ``plan``: a
    :func:`lanes_plan` of these rows (its substeps and threading are used; with it, any
    ``MIN_LANES_ROWS`` rows go to :func:`integrate_lanes`).
    """
    n_pop = x0.shape[0]
    n_sub = plan.n_sub if plan is not None else substeps
    if plan is not None:
        parallel = plan.threads
        lanes = n_pop >= MIN_LANES_ROWS
    else:
        top = 1 if n_sub is None or not np.size(n_sub) else int(np.max(n_sub))
        lanes = n_pop >= MIN_LANES_ROWS and n_pop * int(n_steps) * top >= MIN_LANES_WORK
    if lanes:
        return integrate_lanes(x0, v0, inv_tau1, inv_tau2, beta, r, w, indptr, indices, drive, c1, c2, dt, n_steps, bound,
                               rec_idx=rec_idx, parallel=parallel, substeps=n_sub, plan=plan)
    return integrate_rows(x0, v0, inv_tau1, inv_tau2, beta, r, w, indptr, indices, drive, c1, c2, dt, n_steps, bound,
                          rec_idx=rec_idx, parallel=parallel, substeps=n_sub)
