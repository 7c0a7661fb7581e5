"""The paper's parameter values (Zhang et al. 2013, Table 1, Table 2 and the appendix), as genomes.

The appendix matrix is garbled in the text extracted from the published PDF
(minus signs lost, rows interleaved); ``APPENDIX_W`` is a best reading, signs
uncertain (rows: inhibited neuron, columns: source, neuron order of
:data:`~nao_cpg_env.cpg.topology.NEURONS`). One entry, ``W[rhr_f <- rhr_e]``
(A4, last row), is unreadable; the extracted text shows a 0 there and 0.0 is used.

These values do **not** reproduce the paper's Fig. 5. Integrated from this
package's initial state (``nao-cpg demo-cpg``), the straight genome settles
on a 4.9 s cycle (paper: 3 s) with the hip pitches in anti-phase but swinging
about +0.19 rad with amplitude 0.91 rad (Fig. 5: about -0.6 to -0.2 rad); the
circular genome happens to give a 3.0 s cycle, again with other ranges than
Fig. 6. The numbers are a structural guide and the source of the gene bounds,
not a result to reproduce; do not edit them to "fix" this.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from nao_cpg_env.cpg.topology import OSCILLATORS

# Table 1, straight walking; lhp and rhp share one column. Keys: tau1, tau2, beta, r, c1, c2.
_T1_COLUMNS = ("lhp/rhp", "lkp", "lap", "rkp", "rap", "lhr", "rhr")
_T1 = {
    "tau1": (0.399, 1.358, 2.906, 2.370, 2.722, 1.390, 1.728),
    "tau2": (1.511, 0.050, 1.238, 0.912, 0.722, 1.531, 2.018),
    "beta": (5.191, 12.00, 5.467, 9.279, 8.540, 6.370, 8.059),
    "r": (2.452, 0.645, 0.646, 2.235, 2.510, 4.581, 2.862),
    "c1": (1.261, 2.070, 1.138, 6.000, 0.868, 1.860, 3.971),
    "c2": (0.610, 1.883, 9.655, 2.188, 2.252, 1.155, 1.003),
}
#: Table 1 as ``{oscillator: {param: value}}`` (lhp and rhp equal).
TABLE1: dict[str, dict[str, float]] = {
    o: {p: _T1[p][_T1_COLUMNS.index("lhp/rhp" if o in ("lhp", "rhp") else o)] for p in _T1} for o in OSCILLATORS
}
_T2 = {
    "tau1": (0.350, 0.350, 0.874, 1.590, 0.771, 1.815, 1.865, 0.824),
    "tau2": (1.343, 1.343, 0.155, 0.680, 0.982, 0.651, 0.510, 1.636),
    "beta": (9.854, 9.854, 11.95, 5.056, 8.985, 8.751, 7.261, 11.99),
    "r": (0.880, 0.880, 1.408, 0.575, 0.704, 1.132, 0.880, 1.050),
    "c1": (2.311, 5.278, 4.123, 1.965, 20.00, 2.159, 4.534, 5.226),
    "c2": (2.827, 2.985, 0.839, 11.70, 1.255, 6.393, 3.062, 3.267),
}
#: Table 2 (circular walking) as ``{oscillator: {param: value}}``.
TABLE2: dict[str, dict[str, float]] = {o: {p: _T2[p][k] for p in _T2} for k, o in enumerate(OSCILLATORS)}

_Z = np.zeros((4, 4))
_A1 = [[0, 4.092, 1.543, 0.944], [4.921, 0, 0.944, 5.941], [1.543, 0.944, 0, 4.092], [0.944, 5.941, 4.921, 0]]
_A2 = [[0, 1.179, -5.977, 0.804], [5.660, 0, 2.317, 2.446], [2.258, 0.135, 0, 0.440], [3.959, 2.235, -5.267, 0]]
_A3 = [[0, 4.710, 3.924, 2.845], [5.860, 0, 1.331, 1.672], [1.097, 0.006, 0, 1.191], [0.628, 1.367, -11.202, 0]]
_A4 = [[0, 6.000, 0, 0], [0.953, 0, 0, 0], [0, 0, 0, 0.546], [0, 0, 0.0, 0]]  # [3][2] unreadable -> 0.0
_B1 = [[2.938, 5.003, 0, 0], [2.821, -2.991, 0, 0], [-1.672, 5.026, 0, 0], [2.199, 2.024, 0, 0]]
_B2 = [[0, 0, 5.414, -1.120], [0, 0, 1.601, -0.422], [0, 0, -1.414, 4.804], [0, 0, 10.874, -2.258]]
_B3 = [[4.815, 2.282, 0, 0], [-0.370, 0.346, 0, 0], [0, 0, -3.584, -1.402], [0, 0, 6.000, -0.522]]
#: Appendix inhibition matrix (16 x 16), block form [[A1,0,0,0],[B1,A2,0,0],[B2,0,A3,0],[B3,0,0,A4]].
APPENDIX_W: NDArray[np.float64] = np.block([
    [np.array(_A1), _Z, _Z, _Z],
    [np.array(_B1), np.array(_A2), _Z, _Z],
    [np.array(_B2), _Z, np.array(_A3), _Z],
    [np.array(_B3), _Z, _Z, np.array(_A4)],
])
APPENDIX_W.setflags(write=False)
