"""Declarative description of a Matsuoka CPG network and the gene layout derived from it.

A :class:`Topology` says *which* parameters exist and which are tied together;
:func:`gene_layout` turns it into an ordered list of :class:`Gene` plus the
index arrays that decode a genome into per-oscillator, per-neuron and
per-connection arrays. Nothing here integrates anything.

Neurons: oscillator ``k`` owns the extensor neuron ``2k`` (``<osc>_e``) and the
flexor neuron ``2k + 1`` (``<osc>_f``), the order of the paper's appendix.
A connection ``(i, j)`` is the weight ``W[i <- j]``: neuron ``j`` inhibits
neuron ``i`` (negative weight: excites).

Ties (symmetries a :class:`Coupling` may declare; connections in one orbit of
the generated group share one gene):

- ``"mirror"``: swap left and right oscillators (``lhp`` <-> ``rhp``), keeping
  the neuron type, e.g. ``W[lhp_e<-lhp_f] = W[rhp_e<-rhp_f]``;
- ``"transpose"``: ``W[i <- j] = W[j <- i]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

#: The paper's oscillator short names in network order: left / right hip pitch, left knee and
#: ankle pitch, right knee and ankle pitch, left / right hip roll (Fig. 3). The robot's joint
#: each one drives is given to :func:`paper_topologies` by the caller.
OSCILLATORS: tuple[str, ...] = ("lhp", "rhp", "lkp", "lap", "rkp", "rap", "lhr", "rhr")

def neuron_names(oscillators: tuple[str, ...]) -> tuple[str, ...]:
    """Neuron names in network order: extensor then flexor of each oscillator."""
    return tuple(f"{o}_{t}" for o in oscillators for t in ("e", "f"))


#: The paper network's neurons: ``lhp_e, lhp_f, rhp_e, ...`` (the appendix's order).
NEURONS: tuple[str, ...] = neuron_names(OSCILLATORS)

#: Internal parameters of one oscillator, in gene order.
INTERNAL_PARAMS: tuple[str, ...] = ("tau1", "tau2", "beta", "c1", "c2")

#: The oscillators each of the paper's five GA stages fits (Sec. III), stage 1 first.
STAGE_OSCILLATORS: tuple[tuple[str, ...], ...] = (("lhp", "rhp"), ("lkp", "lap"), ("rkp", "rap"), ("lhr",), ("rhr",))

#: Gene bounds ``(lower, upper)`` per parameter type, and why (see the package docstring's table).
BOUNDS: dict[str, tuple[float, float]] = {
    "tau1": (0.05, 3.0),
    "tau2": (0.05, 3.0),
    "beta": (0.0, 12.0),
    "c1": (0.0, 20.0),
    "c2": (0.0, 20.0),
    "r": (0.0, 5.0),
    "W": (-12.0, 12.0),
}

_TIES = ("mirror", "transpose")


@dataclass(frozen=True)
class Coupling:
    """All connections from the neurons of ``sources`` to the neurons of ``targets``.

    Self-connections (a neuron onto itself) are never included. ``block`` is the
    paper's block name (A1..A4, B1..B3), kept for documentation.
    """

    block: str
    targets: tuple[str, ...]
    sources: tuple[str, ...]
    ties: tuple[str, ...] = ()


@dataclass(frozen=True)
class Topology:
    """Which parameters a CPG network of any size has.

    ``oscillators``: names in network order (a name starting with ``l``/``r`` has a
    mirror partner if the other side's name exists); ``joints``: the joint each drives.
    ``stages``: oscillator groups fitted in turn (stage 1 first; together all oscillators).
    ``shared``: groups of oscillators with one set of internal parameters and
    one input (the straight gait's hip pitches). ``equal_inputs``: ``r1 = r2``
    per oscillator (one external gene) instead of two. ``couplings``: the
    inhibitory connections that exist; every other weight is zero.
    """

    name: str
    shared: tuple[tuple[str, ...], ...]
    equal_inputs: bool
    couplings: tuple[Coupling, ...]
    oscillators: tuple[str, ...] = OSCILLATORS
    joints: tuple[str, ...] = ()
    stages: tuple[tuple[str, ...], ...] = STAGE_OSCILLATORS
    description: str = ""

    @property
    def neurons(self) -> tuple[str, ...]:
        return neuron_names(self.oscillators)


@dataclass(frozen=True)
class Gene:
    """One gene: name, kind ("internal" | "external" | "inhibition"), bounds, stage, what it sets."""

    name: str
    kind: str
    param: str
    lower: float
    upper: float
    stage: int
    oscillators: tuple[str, ...]
    connections: tuple[tuple[int, int], ...] = field(default=())


@dataclass(frozen=True)
class GeneLayout:
    """Genes in genome order plus the decode index arrays (gene index per destination)."""

    genes: tuple[Gene, ...]
    internal_index: dict[str, NDArray[np.intp]]  # param -> (n_osc,) gene index
    input_index: NDArray[np.intp]                 # (n_neurons,) gene index of r
    connections: NDArray[np.intp]                 # (n_conn, 2) (target, source), sorted
    connection_gene: NDArray[np.intp]             # (n_conn,) gene index


def _mirror_neuron(n: int, oscillators: tuple[str, ...]) -> int:
    osc, kind = oscillators[n // 2], n % 2
    partner = {"l": "r", "r": "l"}.get(osc[0], "") + osc[1:]
    if partner not in oscillators:
        raise ValueError(f"oscillator {osc!r} has no left/right mirror partner in {oscillators}")
    return 2 * oscillators.index(partner) + kind


def _orbit(conn: tuple[int, int], ties: tuple[str, ...], oscillators: tuple[str, ...]) -> list[tuple[int, int]]:
    """All connections reachable from ``conn`` under the tie group, in discovery order."""
    seen = [conn]
    frontier = [conn]
    while frontier:
        i, j = frontier.pop(0)
        images = []
        if "mirror" in ties:
            images.append((_mirror_neuron(i, oscillators), _mirror_neuron(j, oscillators)))
        if "transpose" in ties:
            images.append((j, i))
        for image in images:
            if image not in seen:
                seen.append(image)
                frontier.append(image)
    return seen


def _stage_of(topology: Topology, oscillators: tuple[str, ...], what: str) -> int:
    stages = {k for k, group in enumerate(topology.stages, 1) for o in oscillators if o in group}
    if len(stages) != 1:
        raise ValueError(f"{what} touches oscillators {oscillators} of stages {sorted(stages)}; a gene must belong to one stage")
    return stages.pop()


def gene_layout(topology: Topology) -> GeneLayout:
    """Derive the genes of ``topology`` (internal, then external, then inhibition genes)."""
    OSC, NEU = topology.oscillators, topology.neurons
    if len(set(OSC)) != len(OSC) or len(topology.joints) != len(OSC):
        raise ValueError(f"topology {topology.name!r}: oscillator names must be unique, one joint each")
    if sorted(o for g in topology.stages for o in g) != sorted(OSC):
        raise ValueError(f"topology {topology.name!r}: stages {topology.stages} must partition {OSC}")
    for coupling in topology.couplings:
        unknown = [o for o in coupling.targets + coupling.sources if o not in OSC]
        if unknown:
            raise ValueError(f"coupling {coupling.block}: unknown oscillator(s) {unknown}")
        bad = [t for t in coupling.ties if t not in _TIES]
        if bad:
            raise ValueError(f"coupling {coupling.block}: unknown tie(s) {bad}; allowed {_TIES}")
    grouped = {o for group in topology.shared for o in group}
    groups = list(topology.shared) + [(o,) for o in OSC if o not in grouped]
    if sorted(o for g in groups for o in g) != sorted(OSC):
        raise ValueError(f"topology {topology.name!r}: shared groups {topology.shared} overlap or name unknown oscillators")

    genes: list[Gene] = []
    groups.sort(key=lambda g: OSC.index(g[0]))
    n_osc, n_neurons = len(OSC), len(NEU)
    internal_index = {p: np.full(n_osc, -1, dtype=np.intp) for p in INTERNAL_PARAMS}
    input_index = np.full(n_neurons, -1, dtype=np.intp)

    for group in groups:
        stage = _stage_of(topology, group, f"group {group}")
        for param in INTERNAL_PARAMS:
            for o in group:
                internal_index[param][OSC.index(o)] = len(genes)
            genes.append(Gene(f"{'/'.join(group)}.{param}", "internal", param, *BOUNDS[param], stage, group))
    for group in groups:
        stage = _stage_of(topology, group, f"group {group}")
        inputs = (("r", (0, 1)),) if topology.equal_inputs else (("r1", (0,)), ("r2", (1,)))
        for label, kinds in inputs:
            for o in group:
                for kind in kinds:
                    input_index[2 * OSC.index(o) + kind] = len(genes)
            genes.append(Gene(f"{'/'.join(group)}.{label}", "external", "r", *BOUNDS["r"], stage, group))

    owner: dict[tuple[int, int], int] = {}
    for coupling in topology.couplings:
        base = [
            (2 * OSC.index(t) + a, 2 * OSC.index(s) + b)
            for t in coupling.targets for s in coupling.sources for a in (0, 1) for b in (0, 1)
        ]
        first_gene = len(genes)
        for conn in base:
            if conn[0] == conn[1] or owner.get(conn, -1) >= first_gene:
                continue  # self-connection, or already tied to a gene of this coupling
            orbit = _orbit(conn, coupling.ties, OSC)
            clash = [c for c in orbit if c in owner]
            if clash:
                raise ValueError(
                    f"topology {topology.name!r}: connection W[{NEU[clash[0][0]]}<-{NEU[clash[0][1]]}] "
                    f"declared twice (again in block {coupling.block})"
                )
            targets = tuple(dict.fromkeys(OSC[i // 2] for i, _ in orbit))
            name = f"W[{NEU[conn[0]]}<-{NEU[conn[1]]}]"
            stage = _stage_of(topology, targets, name)
            for c in orbit:
                owner[c] = len(genes)
            genes.append(Gene(name, "inhibition", "W", *BOUNDS["W"], stage, targets, tuple(orbit)))

    connections = np.array(sorted(owner), dtype=np.intp).reshape(-1, 2)
    connection_gene = np.array([owner[tuple(c)] for c in connections.tolist()], dtype=np.intp)
    assert all((idx >= 0).all() for idx in internal_index.values()) and (input_index >= 0).all()
    return GeneLayout(tuple(genes), internal_index, input_index, connections, connection_gene)


def _paper_couplings() -> tuple[Coupling, ...]:
    """The paper's Fig. 3 / Sec. II structure: blocks A1..A4, B1..B3 of its appendix matrix."""
    return (
        Coupling("A1", ("lhp",), ("lhp",), ("mirror",)),               # within each hip pitch, L = R
        Coupling("A1", ("lhp",), ("rhp",), ("mirror", "transpose")),   # between the hip pitches, L = R
        Coupling("A2", ("lkp", "lap"), ("lkp", "lap")),
        Coupling("A3", ("rkp", "rap"), ("rkp", "rap")),
        Coupling("A4", ("lhr",), ("lhr",)),
        Coupling("A4", ("rhr",), ("rhr",)),
        Coupling("B1", ("lkp", "lap"), ("lhp",)),
        Coupling("B2", ("rkp", "rap"), ("rhp",)),
        Coupling("B3", ("lhr",), ("lhp",)),
        Coupling("B3", ("rhr",), ("rhp",)),
    )


def paper_topologies(joints: tuple[str, ...]) -> dict[str, Topology]:
    """The paper's networks, ``"straight"``, ``"circular"`` and ``"full"`` (the count check), with
    oscillator ``k`` of :data:`OSCILLATORS` driving ``joints[k]``."""
    joints = tuple(joints)
    if len(joints) != len(OSCILLATORS):
        raise ValueError(f"the paper's network drives {len(OSCILLATORS)} joints ({', '.join(OSCILLATORS)}), "
                         f"got {len(joints)} joint names")
    straight = Topology(
        "straight", shared=(("lhp", "rhp"),), equal_inputs=True, couplings=_paper_couplings(), joints=joints,
        description="straight walking (Table 1): hip pitches share internal parameters and input; 99 genes",
    )
    circular = Topology(
        "circular", shared=(), equal_inputs=True, couplings=_paper_couplings(), joints=joints,
        description="circular walking (Table 2): every oscillator has its own parameters; 105 genes",
    )
    full = Topology(
        "full", shared=(), equal_inputs=False, joints=joints,
        couplings=tuple(Coupling("w", (o,), (o,), ("transpose",)) for o in OSCILLATORS)
        + tuple(Coupling("inter", (a,), (b,)) for a in OSCILLATORS for b in OSCILLATORS if a != b),
        description=(
            "fully coupled (the paper's 40 + 16 + 232 count): Matsuoka's symmetric within-oscillator "
            "inhibition w (8) + all four neuron pairs between every ordered pair of oscillators (56 x 4)"
        ),
    )
    return {t.name: t for t in (straight, circular, full)}


#: The paper's network names.
PAPER_NETWORKS: tuple[str, ...] = ("straight", "circular", "full")
