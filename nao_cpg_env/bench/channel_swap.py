"""Which of a genome's CPG channels make its walk's figures: the walk with channels swapped for the reference's.

    python scripts/bench/channel_swap.py [--genome assets/genomes/circular.json] [--cycles 30]
        [--out results/channel_swap.json]

Walks the open-loop genome's nominal walk (the evaluator's, no start noise) with chosen CPG channels
replaced by the reference cycle's angle at the CPG's own gait phase (the phase estimator's, so the swapped
channels keep the CPG's clock; the rule's HipYawPitch and ankle rolls follow the swapped angles): none, all
eight, each alone, and all but each; then all eight blended part of the way from the CPG's angles to the
reference's (:data:`BLEND_WEIGHTS`), which cuts the CPG's deviation from the reference by that share; and
all eight swapped for the reference's mean and first K harmonics (:data:`HARMONICS`). Each
walk's shape error is its angles' distance from the reference at their own phase (the fit error on the
CPG's clock). Prints per walk the turn, the path figure, the stance pivots and the
feet's contact time, with the genome's fit error per channel, and writes JSON.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
from nao_cpg_env.envs.gaits import cpg_phase
from nao_cpg_env.fit import PeriodicReference, load_periodic_reference
from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.metrics import relative_error
from nao_cpg_env.reference import load_reference
from nao_cpg_env.reference.harmonics import harmonic_reproduction

FIGURES: tuple[str, ...] = ("yaw_per_step", "cycle_chord_per_cycle", "stance_pivot_left", "stance_pivot_right",
                            "foot_contact_time")


class SwappedChannelsEvaluator(GenomeWalkEvaluator):
    """:class:`GenomeWalkEvaluator` whose CPG outputs ``channels`` (CPG_JOINTS names) are the reference cycle's
    angles at the CPG's gait phase (``weight`` < 1: that much of the way from the CPG's angles to them;
    ``harmonics`` K: the reference's mean and first K harmonics instead of the whole cycle)."""

    def __init__(self, gait: str, channels: Sequence[str], weight: float = 1.0, harmonics: int | None = None,
                 **kwargs: Any):
        unknown = [c for c in channels if c not in CPG_JOINTS]
        if unknown:
            raise ValueError(f"unknown CPG channel(s) {unknown}; the channels are {list(CPG_JOINTS)}")
        if not 0.0 <= weight <= 1.0:
            raise ValueError(f"weight must be in [0, 1] (0: the CPG's angles, 1: the reference's), got {weight!r}")
        if harmonics is not None and (int(harmonics) != harmonics or harmonics < 1):
            raise ValueError(f"harmonics must be a positive integer (or None: the whole cycle), got {harmonics!r}")
        super().__init__(gait, **kwargs)
        self.columns = [CPG_JOINTS.index(c) for c in channels]
        self.weight = float(weight)
        self.reference = load_periodic_reference(self.gait)
        self.source = self.reference if harmonics is None else replace(
            self.reference, cycle=harmonic_reproduction(self.reference.cycle, int(harmonics)))
        self.phase_zero_time = load_reference(self.gait).phase_zero_time  # the recording's time at gait phase 0

    def reference_at_phase(self, outputs: NDArray[np.float64], source: PeriodicReference | None = None) -> NDArray[np.float64]:
        """The reference cycle's angles ``(P, T, 8)`` (or ``source``'s) at the gait phase of CPG outputs ``(P, T, 8)``."""
        ref = self.reference if source is None else source
        phase = cpg_phase(self.rule, outputs, self.cpg_dt)
        times = self.phase_zero_time + phase.reshape(-1) * ref.period
        return ref.at(times).reshape(phase.shape + (len(CPG_JOINTS),))

    def swapped(self, outputs: NDArray[np.float64]) -> NDArray[np.float64]:
        """The CPG outputs ``(P, T, 8)`` with the chosen channels swapped (a copy)."""
        outputs = np.array(outputs, dtype=float)
        if self.columns:
            angles, w = self.reference_at_phase(outputs, self.source), self.weight
            outputs[..., self.columns] = w * angles[..., self.columns] + (1.0 - w) * outputs[..., self.columns]
        return outputs

    def shape_error(self, genome: NDArray[np.float64]) -> float:
        """How far the walked (swapped) angles of ``genome`` are from the reference at their own gait phase:
        :func:`~nao_cpg_env.metrics.relative_error` over the walk's CPG samples, mean over the 8 joints (the
        fit error on the CPG's own clock, so a period unlike the reference's does not count)."""
        outputs = self.swapped(self.net.simulate(genome[None], duration=self.cpg_duration, dt=self.cpg_dt))
        walk = slice(int(round(self.cpg_warmup / self.cpg_dt)), None)
        return float(np.mean(relative_error(outputs[0, walk], self.reference_at_phase(outputs)[0, walk])))

    def _controls(self, outputs: NDArray[np.float64]):
        return super()._controls(self.swapped(outputs))


def swap_sets() -> dict[str, tuple[str, ...]]:
    """The channel sets walked: none, all, each alone, all but each."""
    sets: dict[str, tuple[str, ...]] = {"none (the genome)": (), "all eight": CPG_JOINTS}
    sets.update({f"{c} only": (c,) for c in CPG_JOINTS})
    sets.update({f"all but {c}": tuple(o for o in CPG_JOINTS if o != c) for c in CPG_JOINTS})
    return sets


#: Weights of the blends of all eight channels: the CPG's deviation from the reference cut to 1 - weight.
BLEND_WEIGHTS: tuple[float, ...] = (0.25, 0.5, 0.75, 0.9)
#: Harmonics K of the truncated references swapped in for all eight channels: what a CPG that reproduced
#: the reference's mean and first K harmonics exactly, on its own clock, would walk.
HARMONICS: tuple[int, ...] = (1, 2, 3, 4)


def _walk(genome: NDArray[np.float64], gait: str, n_cycles: int, channels: Sequence[str], weight: float,
          harmonics: int | None = None) -> dict[str, Any]:
    ev = SwappedChannelsEvaluator(gait, channels, weight, harmonics, n_cycles=n_cycles)
    info = ev.evaluate(genome[None])[0]
    out = {"channels": list(channels), "weight": weight, "harmonics": harmonics, "shape_error": ev.shape_error(genome),
           "fell": bool(info["fell"]), **{k: float(info[k]) for k in FIGURES}}
    if not channels:  # the genome's own walk: its fit error too (the paper's window figure)
        out["fit_error_per_joint"] = info["fit_error_per_joint"]
    return out


def swapped_walks(genome: NDArray[np.float64], gait: str, n_cycles: int) -> dict[str, dict[str, Any]]:
    """Each :func:`swap_sets` walk's :data:`FIGURES` and whether it fell, then the :data:`BLEND_WEIGHTS`
    blends of all eight channels and the :data:`HARMONICS` truncations of the reference swapped in for them."""
    out = {name: _walk(genome, gait, n_cycles, channels, 1.0) for name, channels in swap_sets().items()}
    out.update({f"all eight, weight {w:g}": _walk(genome, gait, n_cycles, CPG_JOINTS, w) for w in BLEND_WEIGHTS})
    out.update({f"all eight, {k} harmonic{'s' if k > 1 else ''}": _walk(genome, gait, n_cycles, CPG_JOINTS, 1.0, k)
                for k in HARMONICS})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--genome", type=Path, default=None, help="an open-loop genome file (default assets/genomes/circular.json)")
    ap.add_argument("--cycles", type=int, default=30)
    ap.add_argument("--out", type=Path, default=Path("results/channel_swap.json"))
    args = ap.parse_args(argv)
    from nao_cpg_env.controller_file import read_controller
    from nao_cpg_env.jsonio import write_json
    from nao_cpg_env.paths import asset_path

    path = args.genome or asset_path("genomes", "circular.json")
    spec = read_controller(path)
    if spec.closed_loop:
        raise ValueError(f"{path} is a feedback controller; give an open-loop genome file")
    walks = swapped_walks(spec.genome, spec.gait, args.cycles)
    fit = walks["none (the genome)"].pop("fit_error_per_joint")
    print(f"{path} ({spec.gait}): fit error per channel " + ", ".join(f"{k} {v:.3f}" for k, v in fit.items()))
    for name, w in walks.items():
        print(f"{name:>25}: {'FELL ' if w['fell'] else ''}shape error {w['shape_error']:.3f}, yaw/step {w['yaw_per_step']:+.3f}, path {w['cycle_chord_per_cycle']:.4f} m, "
              f"pivot L/R {w['stance_pivot_left']:.3f}/{w['stance_pivot_right']:.3f} rad, feet touching {w['foot_contact_time']:.2f} s")
    write_json(args.out, {"genome": str(path), "gait": spec.gait, "n_cycles": args.cycles, "fit_error_per_joint": fit,
                          "walks": walks})
    print(f"wrote {args.out}")
    return 0
