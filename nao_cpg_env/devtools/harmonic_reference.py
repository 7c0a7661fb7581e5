"""Write the K-harmonic version of a reference gait as a CSV the GA can fit (``run_ga.py --reference``).

    python scripts/build/harmonic_reference.py --gait straight --k 2 --out results/harmonic/straight_k2.csv
    nao-cpg fit --gait straight --reference results/harmonic/straight_k2.csv --period 3.0 --seed 0 --out runs/k2_s0

Every joint column of the reference becomes the mean plus its first K harmonics over the
reference's period (``nao_cpg_env.reference.harmonics.harmonic_reproduction`` of its folded
mean cycle), repeated over as many whole cycles as the recording holds: a smoother gait of the
same period, timing and amplitude, for asking how much of the GA's error is the reference's
fine shape. Prints the K-harmonic floor of the original reference per joint.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np



def main(argv=None) -> Path:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gait", default="straight", help="a shipped gait name or a reference CSV")
    ap.add_argument("--k", type=int, required=True, help="harmonics kept (>= 1)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    if args.k < 1:
        raise SystemExit(f"--k must be >= 1, got {args.k}")

    from nao_cpg_env.metrics import relative_error
    from nao_cpg_env.reference import load_reference
    from nao_cpg_env.reference.harmonics import harmonic_reproduction

    ref = load_reference(args.gait)
    names = list(ref.joint_names)
    # fold every column (not only the CPG joints) onto the period: the mean of its whole cycles
    n = int(round(ref.period / ref.dt))
    n_cycles = int(np.floor((ref.time[-1] - ref.time[0]) / ref.period + 1e-9))
    if n_cycles < 1:
        raise SystemExit(f"{args.gait}: shorter than one period of {ref.period} s")
    phase_t = ref.time[0] + np.arange(n) * (ref.period / n)
    cycles = [np.stack([np.interp(phase_t + c * ref.period, ref.time, col) for col in ref.angles.T], axis=1)
              for c in range(n_cycles)]
    cycle = np.mean(cycles, axis=0)
    smooth = harmonic_reproduction(cycle, args.k)
    floor = relative_error(smooth, cycle)  # zero columns (HipYawPitch) give 0 / tiny: shown only where finite and the column moves
    moving = np.ptp(cycle, axis=0) > 1e-9
    t = np.arange(n * n_cycles) * (ref.period / n)
    angles = np.tile(smooth, (n_cycles, 1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time"] + names)
        for ti, row in zip(t, angles):
            w.writerow([f"{ti:.4f}"] + [f"{v:.6f}" for v in row])
    print(f"{args.gait}: period {ref.period} s, {n_cycles} cycles, K = {args.k}; relative error of the K-harmonic "
          "cycle against the original, per joint: " + ", ".join(f"{j} {100 * e:.1f} %" for j, e, m in zip(names, floor, moving)
                                                               if m))
    print(f"wrote {args.out}")
    return args.out


if __name__ == "__main__":
    main()
