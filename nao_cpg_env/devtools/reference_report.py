"""Harmonic content of the reference gaits: the error floor of a K-harmonic reproduction, and whether it walks.

    python scripts/dev/reference_report.py [--refs straight circular straight_measured circular_measured] [--k 1 2 3 4] [--cycles 10]

For each reference and K: the mean + first K harmonics of each CPG joint over one
cycle, its relative error (``nao_cpg_env.metrics.relative_error``) against the
reference over the fit window (10-15 s), and the open-loop playback of that
K-harmonic gait (its four other joints by the target rule) for ``--cycles``
cycles. K = 0 in the output means the unfiltered reference. Prints a markdown
table and writes ``results/reference_report.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.metrics import overall, relative_error
from nao_cpg_env.paper import FIT_WINDOW
from nao_cpg_env.reference import load_reference
from nao_cpg_env.reference.harmonics import harmonic_amplitudes, harmonic_reproduction
from nao_cpg_env.reference.playback import play
from nao_cpg_env.targets import rule_for_gait

SHORT = {"LHipPitch": "LHP", "RHipPitch": "RHP", "LKneePitch": "LKP", "LAnklePitch": "LAP", "RKneePitch": "RKP", "RAnklePitch": "RAP", "LHipRoll": "LHR", "RHipRoll": "RHR"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--refs", nargs="+", default=["straight", "circular", "straight_measured", "circular_measured"])
    ap.add_argument("--k", nargs="+", type=int, default=[1, 2, 3, 4])
    ap.add_argument("--cycles", type=int, default=10)
    ap.add_argument("--json", type=Path, default=Path("results") / "reference_report.json")
    args = ap.parse_args()
    report = {}
    lines = ["| reference | K | " + " | ".join(SHORT[j] for j in CPG_JOINTS) + " | mean | walks 10 cycles | forward m/cycle | yaw rad/step |", "|" + "---|" * (len(CPG_JOINTS) + 6)]
    for name in args.refs:
        ref = load_reference(name, dt=0.01)
        gait = name.split("_")[0]
        rule = rule_for_gait(gait)
        n = int(round(ref.period / 0.01))
        cycle8 = ref.select(CPG_JOINTS)[:n]
        phase = np.arange(n) / n
        window = (ref.time >= FIT_WINDOW[0] - 1e-9) & (ref.time < FIT_WINDOW[1] - 1e-9)
        target = ref.select(CPG_JOINTS)[window]
        idx = np.round(ref.time[window] / 0.01).astype(int) % n
        entry = {"harmonic_amplitudes_rad": {j: np.round(harmonic_amplitudes(cycle8, 6)[:, c], 4).tolist() for c, j in enumerate(CPG_JOINTS)}, "by_k": {}}
        for k in [0, *args.k]:
            approx = cycle8 if k == 0 else harmonic_reproduction(cycle8, k)
            err = relative_error(approx[idx], target)
            result = play(rule(approx, phase), 0.01, args.cycles)
            entry["by_k"][k] = {
                "relative_error": {j: float(e) for j, e in zip(CPG_JOINTS, err)},
                "relative_error_mean": float(overall(err)),
                **{key: val for key, val in result.to_json_dict().items() if key != "cycle_poses_xy_yaw"},
            }
            walk = "yes" if not result.fell else f"no (fell in cycle {int(result.cycles_completed) + 1})"
            lines.append(
                f"| {name} | {'full' if k == 0 else k} | " + " | ".join(f"{100 * e:.1f}" for e in err) + f" | {100 * overall(err):.1f} | {walk} | "
                + (f"{result.forward_per_cycle:.3f} | {result.yaw_per_step:.3f} |" if not result.fell else "- | - |")
            )
            print(lines[-1], flush=True)
        report[name] = entry
    table = "\n".join(lines)
    print("\nRelative error (%) of the K-harmonic reproduction over the fit window, CPG joints:\n" + table)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"table_markdown": table, "references": report}, indent=1) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
