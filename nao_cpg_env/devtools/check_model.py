"""Measure the NAO model's facts: mass, zero-pose kinematics, standing drift and foot force.

Holds the ``stand`` keyframe for ``--seconds`` and prints the torso height drift,
the worst torso tilt, the HipYawPitch pair's largest gap, the summed vertical
contact force against the weight, the FSR readings and MuJoCo's warnings.

    python scripts/dev/check_model.py [--seconds 10]

Writes ``results/check_model.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import mujoco
import numpy as np


from nao_cpg_env.robot import (
    L_FOOT_GEOM, L_SOLE_SITE, R_FOOT_GEOM, R_SOLE_SITE, TORSO_BODY, fsr_forces, load_model, reset_to_stand,
)


def zero_pose_soles(model: mujoco.MjModel) -> dict[str, list[float]]:
    """Sole sites relative to the torso origin with every joint at zero."""
    data = mujoco.MjData(model)
    data.qpos[:] = 0.0
    data.qpos[3] = 1.0
    mujoco.mj_kinematics(model, data)
    torso = data.xpos[model.body(TORSO_BODY).id]
    return {s: (data.site_xpos[model.site(s).id] - torso).tolist() for s in (L_SOLE_SITE, R_SOLE_SITE)}


def foot_clearance(hyp_values=(0.4, 0.2, 0.0, -0.2, -0.4, -0.8), inward_roll_values=(0.05, 0.1, 0.2)) -> dict:
    """Signed distance (m) between the two foot boxes: stand pose, toe-in/out by HipYawPitch, legs rolled inward."""
    model = load_model(fixed_base=True)
    data = mujoco.MjData(model)
    a, b = model.geom(L_FOOT_GEOM).id, model.geom(R_FOOT_GEOM).id
    frame = np.zeros(6)

    def distance(**angles: float) -> float:
        reset_to_stand(model, data)
        for name, angle in angles.items():
            data.qpos[model.joint(name).qposadr[0]] = angle
        mujoco.mj_kinematics(model, data)
        return float(mujoco.mj_geomDistance(model, data, a, b, 0.5, frame))

    return {
        "stand": distance(),
        "hip_yaw_pitch": {str(h): distance(LHipYawPitch=h, RHipYawPitch=h) for h in hyp_values},
        "both_hip_rolls_inward": {str(r): distance(LHipRoll=-r, RHipRoll=r) for r in inward_roll_values},
    }


def hold_stand(model: mujoco.MjModel, seconds: float) -> dict:
    data = mujoco.MjData(model)
    reset_to_stand(model, data)
    torso = model.body(TORSO_BODY).id
    z0 = float(data.xpos[torso][2])
    hyp = model.joint("LHipYawPitch").qposadr[0], model.joint("RHipYawPitch").qposadr[0]
    dz, tilt, gap = [], [], []
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, data)
        dz.append(data.xpos[torso][2] - z0)
        tilt.append(np.degrees(np.arccos(np.clip(data.xmat[torso][8], -1, 1))))
        gap.append(abs(data.qpos[hyp[0]] - data.qpos[hyp[1]]))
    force, vertical = np.zeros(6), 0.0
    for i in range(data.ncon):
        mujoco.mj_contactForce(model, data, i, force)
        vertical += float((data.contact[i].frame.reshape(3, 3).T @ force[:3])[2])
    weight = float(model.body_subtreemass[torso] * -model.opt.gravity[2])
    return {
        "torso_height_start_m": z0,
        "torso_height_drift_max_m": float(np.max(np.abs(dz))),
        "torso_height_first_step_m": float(dz[0]),
        "torso_height_final_change_m": float(dz[-1]),
        "torso_tilt_max_deg": float(np.max(tilt)),
        "hip_yaw_pitch_gap_max_rad": float(np.max(gap)),
        "vertical_contact_force_N": vertical,
        "weight_N": weight,
        "force_over_weight": vertical / weight,
        "fsr_N": fsr_forces(model, data),
        "contacts": int(data.ncon),
        "warnings": {str(mujoco.mjtWarning(i)): int(w.number) for i, w in enumerate(data.warning) if w.number},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="how long to hold the stand pose")
    parser.add_argument("--out", type=Path, default=Path("results/check_model.json"))
    args = parser.parse_args()
    model = load_model()
    res = {
        "total_mass_kg": float(model.body_subtreemass[model.body(TORSO_BODY).id]),
        "zero_pose_sole_rel_torso_m": zero_pose_soles(model),
        "timestep_s": model.opt.timestep,
        "stand": hold_stand(model, args.seconds),
        "foot_clearance_m": foot_clearance(),
        "foot_foot_collision": bool(model.geom_conaffinity[model.geom(L_FOOT_GEOM).id]
                                    & model.geom_contype[model.geom(R_FOOT_GEOM).id]),
    }
    print(f"total mass {res['total_mass_kg']:.5f} kg (published 5.305 kg)")
    for site, p in res["zero_pose_sole_rel_torso_m"].items():
        print(f"zero pose {site}: x {p[0]:+.5f}  y {p[1]:+.5f}  z {p[2]:+.5f} m from the torso origin")
    s = res["stand"]
    print(f"stand {args.seconds:g} s: torso height drift max {s['torso_height_drift_max_m'] * 1e3:.3f} mm "
          f"(first step {s['torso_height_first_step_m'] * 1e3:+.3f} mm), tilt max {s['torso_tilt_max_deg']:.3f} deg, "
          f"HipYawPitch gap max {s['hip_yaw_pitch_gap_max_rad']:.2e} rad")
    print(f"vertical contact force {s['vertical_contact_force_N']:.3f} N vs weight {s['weight_N']:.3f} N "
          f"(ratio {s['force_over_weight']:.5f}); FSR sum {sum(s['fsr_N'].values()):.3f} N; warnings {s['warnings']}")
    fc = res["foot_clearance_m"]
    print(f"foot-foot clearance: stand {fc['stand'] * 1e3:.1f} mm; HipYawPitch "
          + ", ".join(f"{k}: {v * 1e3:.1f}" for k, v in fc["hip_yaw_pitch"].items())
          + " mm; both hip rolls inward " + ", ".join(f"{k}: {v * 1e3:.1f}" for k, v in fc["both_hip_rolls_inward"].items())
          + f" mm (negative = overlap); foot-foot collision {'on' if res['foot_foot_collision'] else 'off'}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
