"""Matsuoka CPG network of Zhang et al. (ROBIO 2013): 8 two-neuron oscillators, batched Heun integration.

Generic machinery only (numpy and numba, no robot names): the NAO networks of the paper, with the
joint each oscillator drives, are built in :mod:`nao_cpg_env.networks`::

    from nao_cpg_env.networks import paper_network, paper_genome
    net = paper_network("straight")              # 99 genes; "circular": 105; "full": 288
    y = net.simulate(paper_genome("straight"), duration=20.0)   # (1, 2000, 8), radians
    t = net.times(20.0)                          # 0.01, 0.02, ..., 20.0 (t = 0 not included)

Equations (per neuron ``i``, ``y = max(x, 0)``; each oscillator owns an extensor ``_e`` and a flexor ``_f``)::

    tau1 dx_i/dt = -x_i - beta v_i - sum_j W[i <- j] y_j + r_i
    tau2 dv_i/dt = -v_i + y_i
    output       = c1 y_e - c2 y_f

``W`` holds all inhibition (positive inhibits, negative excites), the within-oscillator
mutual inhibition included. Heun's method (improved Euler): every output step ``dt`` is
``substeps`` Heun steps of ``dt / substeps``, by default (``substeps="auto"``, ``substeps_for``)
steps of at most ``MAX_STEP`` (16 per 10 ms) and ``MAX_STEP_PER_TAU`` times the smallest
``tau1`` (32 per 10 ms at its bound), at most ``MAX_SUBSTEPS``: within 1 % of the ODE's solution (docs/cpg.md).

Topologies (one declarative description, :mod:`nao_cpg_env.cpg.topology`):

============  ========  ========  ==========  ======================================================
name          internal  external  inhibition  what is tied
============  ========  ========  ==========  ======================================================
``straight``  35        7         57          lhp/rhp share internals and r; A1 left-right symmetric
``circular``  40        8         57          nothing shared (Table 2); same 57 connections
``full``      40        16        232         nothing; every connection on (paper's count check)
============  ========  ========  ==========  ======================================================

Gene bounds (every Table 1 / Table 2 / appendix value lies inside):

=========  ============  =================================================================
gene       range         reason
=========  ============  =================================================================
tau1       [0.05, 3]     tables 0.35-2.906; Table 1's 0.050 (lkp tau2) is a round number at
tau2       [0.05, 3]     the GA's lower bound; 3 s = the gait cycle, the longest useful time
                         constant; > 0 keeps the ODE defined
beta       [0, 12]       Table 1 lkp 12.00, Table 2 11.99 / 11.95 sit at the bound 12;
                         adaptation is non-negative
c1, c2     [0, 20]       Table 2 rkp c1 = 20.00 sits at the bound; gains are non-negative
                         (the sign comes from extensor minus flexor)
r          [0, 5]        tables 0.575-4.581, next round number 5; tonic drive non-negative
W          [-12, 12]     appendix |W| up to 11.202 (A3), 10.874 (B2); negative = excitation
=========  ============  =================================================================

Initial state (deterministic): ``v = 0``, ``x = 0`` except ``x = 0.1`` on the extensor of
each left oscillator and the flexor of each right one; ``initial_state(P, noise, seed)``
adds a seeded perturbation (never the global RNG).

Divergence: any ``|x|`` or ``|v|`` above ``DIVERGENCE_BOUND`` (1e4) or non-finite. The row
is returned as NaN with ``return_status=True``; otherwise :class:`CPGDivergenceError`
(a ``ValueError``) names the population indices.

The paper genome (Table 1/2 + the reconstructed appendix) does not reproduce the paper's
Fig. 5; see :mod:`nao_cpg_env.cpg.paper_values`.
"""

from __future__ import annotations

from nao_cpg_env.cpg.network import (
    DEFAULT_DT, DIVERGENCE_BOUND, INITIAL_KICK, MAX_STEP, MAX_STEP_PER_TAU, MAX_SUBSTEPS, CPGDivergenceError, CPGNetwork,
    CPGParams, CPGState, substeps_for,
)
from nao_cpg_env.cpg.paper_values import APPENDIX_W, TABLE1, TABLE2
from nao_cpg_env.cpg.topology import NEURONS, OSCILLATORS, PAPER_NETWORKS, Coupling, Topology, paper_topologies

__all__ = [
    "paper_topologies", "PAPER_NETWORKS", "APPENDIX_W", "TABLE1", "TABLE2", "CPGNetwork", "CPGParams", "CPGState", "CPGDivergenceError",
    "DEFAULT_DT", "DIVERGENCE_BOUND", "INITIAL_KICK", "MAX_STEP", "MAX_STEP_PER_TAU", "MAX_SUBSTEPS", "substeps_for",
    "Topology", "Coupling", "OSCILLATORS", "NEURONS",
]
