"""The circular walk's path figure, and why it is averaged over where a cycle starts.

    python scripts/bench/path_figure.py [--controller assets/genomes/circular.json ...] [--cycles 30]
        [--phases 20] [--seeds 4] [--out results/path_figure.json]

A turning walk's torso sways toward and away from the centre of its circle within every cycle, so the
chord between the torso's positions one cycle apart depends on the gait phase at which it is cut. This
plays the circular reference (``nao-cpg playback``'s walk) and walks each open-loop genome file (the
evaluator's replay), and reports for each the path per cycle with the cycles cut where its own gait phase
(the reference's clock; the CPG's phase estimator) passes each of ``--phases`` phases, their range, and
:func:`~nao_cpg_env.envs.walking.cycle_chord_per_cycle` (every start averaged; for a genome also over its
own cycle, which its CPG's period sets). Every ``--controller`` (a
feedback controller too) is also walked on the benchmark's nominal condition, ``--seeds`` runs, and the
median of its figure reported. Prints the numbers and writes JSON.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


def phase_crossings(phase: ArrayLike, at: float) -> NDArray[np.intp]:
    """Samples where a gait phase ``(T,)`` (in [0, 1), rising, wrapping at 1) passes ``at``: one per cycle
    (a crossing within half the median cycle of the previous one, e.g. an estimator's reset, is dropped)."""
    d = np.mod(np.asarray(phase, dtype=float) - at, 1.0)
    idx = np.flatnonzero(d[1:] < d[:-1] - 0.5) + 1
    if idx.size > 2:
        half = 0.5 * np.median(np.diff(idx))
        keep = [idx[0]]
        for k in idx[1:]:
            if k - keep[-1] >= half:
                keep.append(k)
        idx = np.asarray(keep, dtype=np.intp)
    return idx


def chords_at_phases(position: ArrayLike, phase: ArrayLike, phases: ArrayLike) -> NDArray[np.float64]:
    """The mean chord between successive positions ``(T, >=2)`` where the gait ``phase (T,)`` passes each of
    ``phases``: the path per cycle with the cycles cut there (NaN where fewer than two crossings)."""
    p = np.asarray(position, dtype=float)[:, :2]
    out = []
    for at in np.asarray(phases, dtype=float):
        idx = phase_crossings(phase, float(at))
        out.append(float(np.mean(np.linalg.norm(np.diff(p[idx], axis=0), axis=-1))) if idx.size >= 2 else math.nan)
    return np.asarray(out)


def _by_phase(phases: NDArray[np.float64], chords: NDArray[np.float64]) -> dict[str, Any]:
    order = np.argsort(phases)
    return {"phase": [round(float(v), 4) for v in phases[order]], "chord": [round(float(v), 5) for v in chords[order]],
            "min": float(np.nanmin(chords)), "max": float(np.nanmax(chords))}


def reference_path(cycles: int, cuts: int) -> dict[str, Any]:
    """The commanded circular reference, played as ``nao-cpg playback`` plays it."""
    from nao_cpg_env.cpg import DEFAULT_DT
    from nao_cpg_env.envs.walking import cycle_chord_per_cycle
    from nao_cpg_env.joints import LEG_JOINTS
    from nao_cpg_env.reference import load_reference
    from nao_cpg_env.reference.playback import play

    ref = load_reference("circular", dt=DEFAULT_DT, required=LEG_JOINTS)
    cycle = ref.select(LEG_JOINTS)[: int(round(ref.period / DEFAULT_DT))]
    period = len(cycle) * DEFAULT_DT
    result = play(cycle, DEFAULT_DT, cycles)
    if result.fell:
        raise RuntimeError("the circular reference fell in its playback")
    clock = np.mod(np.arange(result.torso_xy.shape[0]) * result.timestep / period, 1.0)
    phases = np.arange(cuts) / cuts
    return {"cycle_chord_per_cycle": cycle_chord_per_cycle(result.torso_xy, result.timestep, period),
            "chord_at_phase_0": float(result.distance_per_cycle),
            "by_phase": _by_phase(phases, chords_at_phases(result.torso_xy, clock, phases))}


def genome_path(genome: NDArray[np.float64], gait: str, cycles: int, cuts: int) -> dict[str, Any]:
    """One open-loop genome's nominal walk (the evaluator's replay, no start noise), cut as the reference is."""
    from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
    from nao_cpg_env.envs.gaits import cpg_phase
    from nao_cpg_env.envs.walking import cycle_chord_per_cycle
    from nao_cpg_env.paper import GAIT_PERIOD

    ev = GenomeWalkEvaluator(gait, n_cycles=cycles)
    start = ev.walk_start_step - 1  # where the walking figures' window opens
    path = np.array([d.qpos[:2].copy() for k, d in ev.replay(genome, every=1) if k >= start])
    if path.shape[0] < ev.n_steps - start:
        raise RuntimeError("the genome fell in its nominal walk")
    outputs, _, _ = ev.open_loop_with_warm_state(genome[None])
    phase = cpg_phase(ev.rule, outputs, ev.cpg_dt)[0][ev.control_schedule()["cpg_index"]][start:]
    phases = np.arange(cuts) / cuts
    zero = phase_crossings(phase, 0.0)
    if zero.size < 2:
        raise RuntimeError(f"the genome's gait phase passes 0 only {zero.size} time(s) in {cycles} cycles")
    own = float(np.mean(np.diff(zero))) * ev.dt  # the walker's own cycle, from its phase estimator
    return {"cycle_chord_per_cycle": cycle_chord_per_cycle(path, ev.dt, GAIT_PERIOD),
            "own_period": own, "cycle_chord_per_own_cycle": cycle_chord_per_cycle(path, ev.dt, own),
            "by_phase": _by_phase(phases, chords_at_phases(path, phase, phases))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", action="append", type=Path, default=None,
                    help="a circular genome or controller file (repeatable; default assets/genomes/circular.json)")
    ap.add_argument("--cycles", type=int, default=30)
    ap.add_argument("--phases", type=int, default=20, help="cut phases per cycle")
    ap.add_argument("--seeds", type=int, default=4, help="nominal benchmark runs per controller")
    ap.add_argument("--out", type=Path, default=Path("results/path_figure.json"))
    args = ap.parse_args(argv)
    from nao_cpg_env import robustness as rb
    from nao_cpg_env.controller_file import read_controller
    from nao_cpg_env.jsonio import write_json
    from nao_cpg_env.paths import asset_path

    files = args.controller or [asset_path("genomes", "circular.json")]
    report: dict[str, Any] = {"cycles": args.cycles, "phases": args.phases, "seeds": args.seeds,
                              "reference_cycle_chord_constant": rb.REFERENCE_CYCLE_CHORD,
                              "reference": reference_path(args.cycles, args.phases), "controllers": {}}
    r = report["reference"]
    print(f"circular reference: cycle_chord_per_cycle {r['cycle_chord_per_cycle']:.4f} m; cut at its phase 0 "
          f"{r['chord_at_phase_0']:.4f} m; cut at one phase {r['by_phase']['min']:.4f}-{r['by_phase']['max']:.4f} m")
    for path in files:
        spec = read_controller(path, gait="circular")
        entry: dict[str, Any] = {}
        if not spec.closed_loop:
            entry = genome_path(spec.genome, spec.gait, args.cycles, args.phases)
        payload = rb.run_controller(spec, conditions=["nominal"], seeds=args.seeds)
        figures = payload["conditions"][0]["figures"]
        entry["nominal_median"] = {k: figures.get(k) for k in ("cycle_chord_per_cycle", "yaw_per_step",
                                                                "stance_pivot_left", "stance_pivot_right")}
        entry["targets"] = payload["walker_targets"]
        report["controllers"][str(path)] = entry
        line = f"{path}: nominal median cycle_chord_per_cycle {figures.get('cycle_chord_per_cycle'):.4f} m"
        if "by_phase" in entry:
            line += (f"; replay {entry['cycle_chord_per_cycle']:.4f} m (per its own {entry['own_period']:.3f} s cycle "
                     f"{entry['cycle_chord_per_own_cycle']:.4f} m), cut at one phase of its own cycle "
                     f"{entry['by_phase']['min']:.4f}-{entry['by_phase']['max']:.4f} m")
        print(line)
    write_json(args.out, report)
    print(f"wrote {args.out}")
    return 0
