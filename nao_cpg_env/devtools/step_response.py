"""Joint-space step response of the NAO servos (fixed base, legs hanging in the stand pose).

For each leg joint type, the left joint's target steps by each of ``--steps`` rad at t = 0
while every other joint holds the stand pose. Prints delay (time to 10 % of the
step), rise time (10 % -> 90 %), overshoot (% of the step) and the final error,
and writes them to ``results/step_response.json``.

    python scripts/dev/step_response.py [--steps 0.05 0.2] [--duration 0.6]

A 0.05 rad step stays inside the servo's linear range (kp * 0.05 = 2.5 N*m < the
3.0-3.35 N*m effort limit); a 0.2 rad step saturates the torque at first.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import mujoco
import numpy as np


from nao_cpg_env.robot import ACTUATOR_NAMES, load_model, reset_to_stand

#: Joint types and the direction of a step that stays inside the joint range from the stand pose.
STEP_JOINTS: dict[str, float] = {"LHipPitch": -1.0, "LKneePitch": 1.0, "LAnklePitch": 1.0, "LHipRoll": 1.0,
                                 "LAnkleRoll": 1.0, "LHipYawPitch": -1.0}


def step_trace(joint: str, step: float, duration: float, model: mujoco.MjModel | None = None):
    """Times and angles of ``joint`` after its target jumps by ``step`` rad (fixed base)."""
    if joint not in ACTUATOR_NAMES:
        raise ValueError(f"joint {joint!r} has no actuator; choose one of {ACTUATOR_NAMES}")
    model = load_model(fixed_base=True) if model is None else model
    data = mujoco.MjData(model)
    reset_to_stand(model, data)
    adr = model.joint(joint).qposadr[0]
    act = model.actuator(joint).id
    for _ in range(250):  # settle the hanging legs under gravity first
        mujoco.mj_step(model, data)
    q0 = data.qpos[adr]
    target = data.ctrl[act] + step
    data.ctrl[act] = target
    n = int(round(duration / model.opt.timestep))
    t = np.arange(1, n + 1) * model.opt.timestep
    q = np.empty(n)
    for i in range(n):
        mujoco.mj_step(model, data)
        q[i] = data.qpos[adr]
    return t, q, q0, target


def step_metrics(t: np.ndarray, q: np.ndarray, q0: float, target: float) -> dict[str, float]:
    """Delay (10 %), rise time (10-90 %), overshoot (% of step) and final error of a step trace."""
    step = target - q0
    frac = (q - q0) / step
    def first(level: float) -> float:
        idx = np.nonzero(frac >= level)[0]
        return float(t[idx[0]]) if idx.size else float("nan")
    t10, t90 = first(0.1), first(0.9)
    return {
        "step_rad": float(step),
        "delay_10pct_s": t10,
        "rise_time_10_90_s": t90 - t10,
        "overshoot_pct": float(max(0.0, frac.max() - 1.0) * 100),
        "final_error_rad": float(target - q[-1]),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=float, nargs="+", default=[0.05, 0.2], help="step sizes, rad")
    parser.add_argument("--duration", type=float, default=0.6, help="seconds recorded after the step")
    parser.add_argument("--out", type=Path, default=Path("results/step_response.json"))
    args = parser.parse_args()
    model = load_model(fixed_base=True)
    results: dict[str, dict[str, dict[str, float]]] = {}
    print(f"{'joint':14s} {'step':>6s} {'delay10%':>9s} {'rise10-90':>10s} {'overshoot':>10s} {'final err':>10s}")
    for step in args.steps:
        for joint, sign in STEP_JOINTS.items():
            m = step_metrics(*step_trace(joint, sign * step, args.duration, model))
            results.setdefault(f"{step:g}", {})[joint] = m
            print(f"{joint:14s} {m['step_rad']:6.3f} {m['delay_10pct_s'] * 1e3:7.1f}ms "
                  f"{m['rise_time_10_90_s'] * 1e3:8.1f}ms {m['overshoot_pct']:9.1f}% {m['final_error_rad']:10.4f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"duration": args.duration, "timestep": model.opt.timestep, "steps": results}, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
