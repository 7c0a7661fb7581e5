"""How the two hip pitches move against each other: the reference's and a fitted CPG's.

    python scripts/bench/hip_phase.py --out results/hip_phase.json
    python scripts/bench/hip_phase.py --result runs/circular_s0/result.json --out results/hip_phase_s0.json

For each reference gait (its cycle, :func:`nao_cpg_env.fit.load_periodic_reference`) and each genome
given (``--result``: a ``result.json`` or genome file, its gait read from it; the CPG's settled orbit,
one period from the orbit window's start): per hip pitch the mean and the amplitudes of the first four
harmonics, the first harmonic's phase of the right hip pitch against the left one (180 degrees:
antiphase, as in a walk whose legs swing in turn), and how far the right hip pitch is from the left
one half a period later (relative error; 0 for a left-right symmetric gait). For a genome also the
per-joint relative error of its two hip pitches against the reference at the best phase on the orbit
window (the stage-1 figure). Prints one line per entry and writes them as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from nao_cpg_env import fit
from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.jsonio import write_json

HARMONICS = 4
LEFT, RIGHT = CPG_JOINTS.index("LHipPitch"), CPG_JOINTS.index("RHipPitch")


def hip_figures(cycle: np.ndarray) -> dict:
    """The figures above for one period of joint angles ``cycle (N, 8)`` sampled evenly."""
    n = cycle.shape[0]
    spectra = {name: np.fft.rfft(cycle[:, j]) / n for name, j in (("LHipPitch", LEFT), ("RHipPitch", RIGHT))}
    out = {name: {"mean": float(cycle[:, j].mean()),
                  "harmonic_amplitudes": [float(2 * abs(spectra[name][k])) for k in range(1, HARMONICS + 1)]}
           for name, j in (("LHipPitch", LEFT), ("RHipPitch", RIGHT))}
    lag = np.angle(spectra["RHipPitch"][1]) - np.angle(spectra["LHipPitch"][1])
    out["right_minus_left_phase_deg"] = float(np.degrees(lag) % 360.0)
    half = np.roll(cycle[:, LEFT], -(n // 2))
    out["right_vs_left_half_period_later"] = float(np.linalg.norm(cycle[:, RIGHT] - half) / np.linalg.norm(cycle[:, RIGHT]))
    return out


def genome_entry(path: Path) -> dict:
    from nao_cpg_env.genomes import read_genome
    from nao_cpg_env.networks import paper_network

    data = json.loads(path.read_text())
    gait = data.get("gait") or data.get("topology")
    if gait not in ("straight", "circular"):
        raise ValueError(f"{path}: no 'gait' (or 'topology') of straight or circular in the file")
    net = paper_network(gait)
    genome = read_genome(path, net)
    ref = fit.load_periodic_reference(gait, require_periodic=True)
    dt = fit.DEFAULT_DT
    window = fit.window_for("cycle", net, ref, dt)
    y = net.simulate(genome[None], window.duration, dt)[0]
    first, per = window.rows.start, int(round(ref.period / dt))  # one period from the orbit window's start
    hips = np.array([LEFT, RIGHT])
    search = fit.ShiftSearch(window, hips)
    best, per_joint = search.best(y[None, window.rows][:, :, hips])
    return {"source": str(path), "gait": gait, **hip_figures(y[first:first + per]),
            "stage1_error_per_joint": {"LHipPitch": float(per_joint[0][0]), "RHipPitch": float(per_joint[0][1])},
            "best_shift_s": float(search.shifts[best[0]])}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--result", type=Path, nargs="*", default=[], help="result.json or genome files to add")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    entries = []
    for gait in ("straight", "circular"):
        ref = fit.load_periodic_reference(gait, require_periodic=True)
        entries.append({"source": f"reference {gait}", "gait": gait, **hip_figures(np.asarray(ref.cycle))})
    entries += [genome_entry(path) for path in args.result]
    for e in entries:
        amp = lambda name: "/".join(f"{a:.3f}" for a in e[name]["harmonic_amplitudes"])  # noqa: E731
        err = e.get("stage1_error_per_joint")
        tail = "" if err is None else f"  stage 1 L {100 * err['LHipPitch']:.1f} % R {100 * err['RHipPitch']:.1f} %"
        print(f"{e['source']}: L mean {e['LHipPitch']['mean']:.3f} harmonics {amp('LHipPitch')} rad; "
              f"R mean {e['RHipPitch']['mean']:.3f} harmonics {amp('RHipPitch')} rad; R - L phase "
              f"{e['right_minus_left_phase_deg']:.1f} deg; R vs L half a period later "
              f"{100 * e['right_vs_left_half_period_later']:.1f} %{tail}")
    write_json(args.out, {"harmonics": HARMONICS, "entries": entries})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
