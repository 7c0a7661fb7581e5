"""Generate the shipped reference gaits (commanded and measured) into assets/reference/.

    python scripts/build/make_reference.py [--gaits straight circular] [--out-dir assets/reference]

For each gait: generate the walk (whole-body CoM of the MuJoCo model), take a
steady cycle, add the servo feed-forward from inverse dynamics and express its
four non-CPG joints by the target rule (commanded reference), play it
open-loop in MuJoCo and phase-average the joint sensors over the last cycles
(measured reference). Writes ``<gait>.csv`` (the commanded one, the default the
optimizers fit: played as servo targets it walks), ``<gait>_measured.csv`` and
``<gait>_params.json``; prints and writes a summary JSON (``results/make_reference.json``).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np


from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.paths import asset_path
from nao_cpg_env.reference.build import apply_rule, periodic_smooth, phase_average, rule_from_cycle, tile
from nao_cpg_env.reference.feedforward import feedforward_offsets
from nao_cpg_env.reference.generator import GAIT_PARAMS, generate_walk
from nao_cpg_env.reference.model_com import model_com_function
from nao_cpg_env.reference.playback import play
from nao_cpg_env.robot import load_model



def write_csv(path: Path, time: np.ndarray, angles: np.ndarray) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", *LEG_JOINTS])
        for t, row in zip(time, angles):
            w.writerow([f"{t:.3f}", *(f"{v:.6f}" for v in row)])


def ranges(cycle: np.ndarray) -> dict:
    return {n: [round(float(cycle[:, j].min()), 3), round(float(cycle[:, j].max()), 3)] for j, n in enumerate(LEG_JOINTS)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gaits", nargs="+", default=["straight", "circular"], choices=sorted(GAIT_PARAMS))
    ap.add_argument("--out-dir", type=Path, default=asset_path("reference"))
    ap.add_argument("--cycles-out", type=int, default=6, help="cycles written to each CSV (6 x 3 s covers the 10-15 s fit window)")
    ap.add_argument("--playback-cycles", type=int, default=10)
    ap.add_argument("--average-cycles", type=int, default=5, help="last playback cycles phase-averaged into the measured reference")
    ap.add_argument("--no-feedforward", dest="feedforward", action="store_false", help="command the planned angles without servo feed-forward")
    ap.add_argument("--ff-smooth", type=int, default=10, help="periodic moving average (samples) applied to the feed-forward offsets")
    ap.add_argument("--json", type=Path, default=Path("results") / "make_reference.json")
    args = ap.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    model = load_model()
    com_fn = model_com_function(model)
    summary = {}
    for gait in args.gaits:
        params = GAIT_PARAMS[gait]
        walk = generate_walk(params, com_fn=com_fn)
        index = params.n_cycles // 2
        planned = walk.cycle(index)
        drift = float(np.max(np.abs(walk.cycle(index + 1) - planned)))
        turning = params.turn_per_step != 0.0
        n = params.samples_per_cycle
        offsets = np.zeros_like(planned)
        if args.feedforward:
            start = int(round(params.stand_time / params.dt)) + index * n
            offsets = periodic_smooth(feedforward_offsets(model, walk)[start : start + n], args.ff_smooth)
            if not turning:  # straight walking keeps HipYawPitch at 0
                offsets[:, [LEG_JOINTS.index("LHipYawPitch"), LEG_JOINTS.index("RHipYawPitch")]] = 0.0
        commanded = planned + offsets
        lower = np.array([model.joint(j).range[0] for j in LEG_JOINTS])
        upper = np.array([model.joint(j).range[1] for j in LEG_JOINTS])
        outside = [j for k, j in enumerate(LEG_JOINTS) if commanded[:, k].min() < lower[k] or commanded[:, k].max() > upper[k]]
        if outside:
            raise SystemExit(f"{gait}: commanded angles outside the joint ranges of {outside}")
        rule = rule_from_cycle(commanded, gait, turning)
        residual = float(np.max(np.abs(apply_rule(rule, commanded) - commanded)))
        result = play(commanded, params.dt, args.playback_cycles)
        if result.fell:
            raise SystemExit(f"{gait}: the commanded reference fell after {result.cycles_completed:.2f} cycles; measured reference not made")
        measured = apply_rule(rule, phase_average(result.measured, n, args.average_cycles))
        tracking = np.sqrt(np.mean((phase_average(result.measured, n, args.average_cycles) - planned) ** 2, axis=0))
        for name, cycle in ((f"{gait}.csv", commanded), (f"{gait}_measured.csv", measured)):
            t, a = tile(cycle, params.dt, args.cycles_out)
            write_csv(args.out_dir / name, t, a)
        meta = {
            "_doc": f"Reference gait '{gait}' made by scripts/make_reference.py. {gait}.csv (the default): the commanded joint targets, the "
            f"generator's steady cycle (LIPM + ZMP preview control + leg IK) plus the servo feed-forward (inverse dynamics, tau/kp); {gait}_measured.csv: the joint sensors during open-loop MuJoCo "
            f"playback of {gait}.csv, phase-averaged over the last {args.average_cycles} of {args.playback_cycles} cycles. Both exactly periodic, phase 0 at time 0 = start of the double support "
            "before the left swing; HipYawPitch and AnkleRoll columns follow target_rule (nao_cpg_env.targets).",
            "gait": gait,
            "period": params.period,
            "dt": params.dt,
            "phase_zero_time": 0.0,
            "files": {f"{gait}.csv": "commanded", f"{gait}_measured.csv": "measured"},
            "generator": params.to_dict(),
            "feedforward": {"enabled": args.feedforward, "smoothing_samples": args.ff_smooth},
            "target_rule": rule.to_json_dict(),
            "planned_ranges": ranges(planned),
            "commanded_ranges": ranges(commanded),
            "measured_ranges": ranges(measured),
        }
        (args.out_dir / f"{gait}_params.json").write_text(json.dumps(meta, indent=1) + "\n")
        summary[gait] = {
            "cycle_to_cycle_change_rad": drift,
            "rule_residual_commanded_rad": residual,
            "feedforward_offset_max_rad": {j: round(float(np.max(np.abs(offsets[:, k]))), 4) for k, j in enumerate(LEG_JOINTS)},
            "tracking_rms_measured_vs_planned_rad": {j: round(float(v), 4) for j, v in zip(LEG_JOINTS, tracking)},
            "playback": {k: v for k, v in result.to_json_dict().items() if k != "cycle_poses_xy_yaw"},
            "planned_ranges": meta["planned_ranges"],
        }
        print(gait, json.dumps(summary[gait]))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
