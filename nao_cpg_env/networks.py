"""The paper's CPG networks on NAO: the generic Matsuoka machinery of :mod:`nao_cpg_env.cpg` with
oscillator ``k`` driving ``nao_cpg_env.joints.CPG_JOINTS[k]``, and the paper's genomes (Table 1 / 2
plus the reconstructed appendix)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from nao_cpg_env.cpg import APPENDIX_W, TABLE1, TABLE2, CPGNetwork, paper_topologies
from nao_cpg_env.joints import CPG_JOINTS

__all__ = ["paper_network", "paper_genome"]


@lru_cache(maxsize=None)
def paper_network(name: str = "straight") -> CPGNetwork:
    """The paper's network: ``"straight"`` (99 genes), ``"circular"`` (105) or ``"full"`` (288, count check)."""
    topologies = paper_topologies(CPG_JOINTS)
    if name not in topologies:
        raise ValueError(f"unknown network {name!r}; choose one of {sorted(topologies)}")
    return CPGNetwork(topologies[name])


def paper_genome(name: str = "straight") -> NDArray[np.float64]:
    """Table 1 (``"straight"``) or Table 2 (``"circular"``) plus the reconstructed appendix W, as a genome.

    The circular gait keeps the straight gait's inhibition (the paper's protocol).
    Does not reproduce the paper's Fig. 5 (see :mod:`nao_cpg_env.cpg.paper_values`).
    """
    tables = {"straight": TABLE1, "circular": TABLE2}
    if name not in tables:
        raise ValueError(f"the paper gives values for {sorted(tables)} only, not {name!r}")
    net, table = paper_network(name), tables[name]
    values = []
    for gene in net.genes:
        if gene.kind == "inhibition":
            candidates = {float(APPENDIX_W[i, j]) for i, j in gene.connections}
        else:
            candidates = {table[o][gene.param] for o in gene.oscillators}
        if len(candidates) != 1:
            raise ValueError(f"paper values of tied gene {gene.name!r} disagree: {sorted(candidates)}")
        values.append(candidates.pop())
    on_pattern = np.zeros_like(APPENDIX_W, dtype=bool)
    on_pattern[net._layout.connections[:, 0], net._layout.connections[:, 1]] = True
    if np.any(APPENDIX_W[~on_pattern] != 0):
        raise ValueError("appendix W has weights outside the network's connections")
    genome = np.array(values)
    net.validate(genome)
    return genome
