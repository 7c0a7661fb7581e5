"""Speed of the NAO model next to Gymnasium's humanoid.xml, and its contact sensitivity.

Speed: single-thread MuJoCo steps per second (a Python ``mj_step`` loop and
``mujoco.rollout`` with 1 and 2 threads) while standing and while stepping in
place, Gymnasium's ``humanoid.xml`` measured in the same run, and the
real-time factor at the model's timestep. Also the model the evaluations simulate
(:func:`~nao_cpg_env.robot.simulation_spec`, without the unread accelerometer) stepping
in place against the full model, in alternating rounds of one Python loop each (CPU time
of the process, so a busy host's steal does not count): the median of the rounds' time
ratios, and whether the two pass through the same states bit for bit.

Sensitivity (``--sensitivity``): 10 s of stepping in place for each friction
cone and contact time constant; prints torso drift, yaw and height.

    python scripts/bench/bench_model.py [--seconds 10] [--repeats 3] [--sensitivity]

Writes ``results/bench_model.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout


from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.robot import (
    L_FOOT_GEOM, R_FOOT_GEOM, leg_targets_to_ctrl, load_model, reset_to_stand, simulation_spec, stand_pose_vector,
)

_IDX = {name: i for i, name in enumerate(LEG_JOINTS)}


def step_in_place_targets(model: mujoco.MjModel, times: np.ndarray, period: float = 1.0, sway: float = 0.12,
                          lift: float = 0.35) -> np.ndarray:
    """Open-loop stepping in place, (T, 12) leg targets: lateral sway by hip/ankle roll, alternate knee lifts."""
    stand = stand_pose_vector(model)
    out = np.tile(stand, (len(times), 1))
    phase = 2 * np.pi * times / period
    ramp = np.clip(times / period, 0.0, 1.0)
    roll = ramp * sway * np.sin(phase)
    for side, sign in (("L", 1.0), ("R", -1.0)):
        out[:, _IDX[side + "HipRoll"]] += roll
        out[:, _IDX[side + "AnkleRoll"]] -= roll
        bend = ramp * lift * np.maximum(0.0, sign * np.sin(phase)) ** 2
        out[:, _IDX[side + "KneePitch"]] += bend
        out[:, _IDX[side + "HipPitch"]] -= bend / 2
        out[:, _IDX[side + "AnklePitch"]] -= bend / 2
    return out


def humanoid_model() -> mujoco.MjModel:
    """Gymnasium's own humanoid.xml (shipped with the gymnasium package)."""
    import gymnasium

    path = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "humanoid.xml"
    if not path.exists():
        raise FileNotFoundError(f"Gymnasium's humanoid.xml not found at {path}")
    return mujoco.MjModel.from_xml_path(str(path))


def python_loop_rate(model: mujoco.MjModel, ctrl: np.ndarray, init=None) -> float:
    """Steps per second of a plain Python ``mj_step`` loop that sets ``ctrl`` each step."""
    data = mujoco.MjData(model)
    if init is not None:
        init(model, data)
    start = time.perf_counter()
    for row in ctrl:
        data.ctrl[:] = row
        mujoco.mj_step(model, data)
    return len(ctrl) / (time.perf_counter() - start)


def rollout_rate(model: mujoco.MjModel, ctrl: np.ndarray, nthread: int, init=None, batch: int = 2) -> float:
    """Steps per second of ``mujoco.rollout`` over ``batch`` copies of one control sequence."""
    data = mujoco.MjData(model)
    if init is not None:
        init(model, data)
    state_size = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state = np.empty(state_size)
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    states = np.tile(state, (batch, 1))
    controls = np.tile(ctrl[None], (batch, 1, 1))
    datas = [mujoco.MjData(model) for _ in range(max(nthread, 1))]
    with rollout.Rollout(nthread=nthread) as runner:
        start = time.perf_counter()
        runner.rollout([model] * batch, datas, states, controls)
        elapsed = time.perf_counter() - start
    return batch * len(ctrl) / elapsed


def speed(seconds: float, repeats: int) -> dict:
    nao = load_model()
    steps = int(round(seconds / nao.opt.timestep))
    times = np.arange(steps) * nao.opt.timestep
    stand_ctrl = np.tile(leg_targets_to_ctrl(stand_pose_vector(nao)), (steps, 1))
    walk_ctrl = leg_targets_to_ctrl(step_in_place_targets(nao, times))
    nao_pyramidal = load_model()
    nao_pyramidal.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    nao_simulated = simulation_spec().compile()
    hum = humanoid_model()
    hum_ctrl = np.zeros((steps, hum.nu))
    res = {"timestep_s": nao.opt.timestep, "seconds_simulated": seconds, "repeats": repeats}
    cases = {
        "nao_standing": (nao, stand_ctrl, reset_to_stand),
        "nao_stepping_in_place": (nao, walk_ctrl, reset_to_stand),
        "nao_stepping_in_place_pyramidal_cone": (nao_pyramidal, walk_ctrl, reset_to_stand),
        "gymnasium_humanoid": (hum, hum_ctrl, None),
    }
    rates: dict[str, dict[str, list[float]]] = {name: {} for name in cases}
    for _ in range(repeats):  # interleaved, so every case sees the same machine load
        for name, (model, ctrl, init) in cases.items():
            for key, fn in (("python_loop_steps_per_s", lambda: python_loop_rate(model, ctrl, init)),
                            ("rollout_1thread_steps_per_s", lambda: rollout_rate(model, ctrl, 1, init)),
                            ("rollout_2thread_steps_per_s", lambda: rollout_rate(model, ctrl, 2, init))):
                rates[name].setdefault(key, []).append(fn())
    for name, (model, _, _) in cases.items():
        r = {key: max(values) for key, values in rates[name].items()}
        r["timestep_s"] = model.opt.timestep
        r["real_time_factor_python_loop"] = r["python_loop_steps_per_s"] * model.opt.timestep
        r["real_time_factor_rollout_1thread"] = r["rollout_1thread_steps_per_s"] * model.opt.timestep
        res[name] = r
    res["nao_over_humanoid_python_loop"] = (res["nao_standing"]["python_loop_steps_per_s"]
                                            / res["gymnasium_humanoid"]["python_loop_steps_per_s"])
    res["simulation_model"] = sensor_cost(nao, nao_simulated, walk_ctrl, rounds=4 * repeats)
    return res


def sensor_cost(full: mujoco.MjModel, lean: mujoco.MjModel, ctrl: np.ndarray, rounds: int) -> dict:
    """CPU seconds of one Python ``mj_step`` loop over ``ctrl`` for ``full`` and ``lean``, alternating
    which goes first, and the median of the rounds' ratios ``full / lean`` (> 1: ``lean`` is cheaper)."""
    times: dict[str, list[float]] = {"full": [], "lean": []}
    for k in range(rounds):
        for name in (("full", "lean") if k % 2 else ("lean", "full")):
            model = full if name == "full" else lean
            data = mujoco.MjData(model)
            reset_to_stand(model, data)
            start = time.process_time()
            for row in ctrl:
                data.ctrl[:] = row
                mujoco.mj_step(model, data)
            times[name].append(time.process_time() - start)
    ratios = np.array(times["full"]) / np.array(times["lean"])
    return {"rounds": rounds, "cpu_s": times, "full_over_lean_median": float(np.median(ratios)),
            "full_over_lean_quartiles": np.quantile(ratios, [0.25, 0.75]).tolist(),
            "same_states": same_states(full, lean, ctrl)}


def same_states(full: mujoco.MjModel, lean: mujoco.MjModel, ctrl: np.ndarray) -> bool:
    """Whether two models driven by the same ``ctrl`` from the stand pose pass through the same states,
    bit for bit."""
    datas = [mujoco.MjData(full), mujoco.MjData(lean)]
    for model, data in zip((full, lean), datas):
        reset_to_stand(model, data)
    for row in ctrl:
        for model, data in zip((full, lean), datas):
            data.ctrl[:] = row
            mujoco.mj_step(model, data)
        if not (np.array_equal(datas[0].qpos, datas[1].qpos) and np.array_equal(datas[0].qvel, datas[1].qvel)):
            return False
    return True


def sensitivity(seconds: float) -> dict:
    """Stepping in place under each cone and contact time constant: drift, yaw, single-support share."""
    out = {}
    for cone in ("pyramidal", "elliptic"):
        for timeconst in (0.004, 0.008, 0.02):
            model = load_model()
            model.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL if cone == "pyramidal" else mujoco.mjtCone.mjCONE_ELLIPTIC
            feet = [model.geom(L_FOOT_GEOM).id, model.geom(R_FOOT_GEOM).id]
            model.geom_solref[feet, 0] = timeconst
            model.geom_solref[model.geom("floor").id, 0] = timeconst
            data = mujoco.MjData(model)
            reset_to_stand(model, data)
            z0 = data.qpos[2]
            steps = int(round(seconds / model.opt.timestep))
            ctrl = leg_targets_to_ctrl(step_in_place_targets(model, np.arange(steps) * model.opt.timestep))
            single = 0
            peak = np.zeros(model.nu)
            limit = model.actuator_forcerange[:, 1]
            for row in ctrl:
                data.ctrl[:] = row
                mujoco.mj_step(model, data)
                peak = np.maximum(peak, np.abs(data.actuator_force))
                touching = {data.contact[i].geom[0] for i in range(data.ncon)} | \
                           {data.contact[i].geom[1] for i in range(data.ncon)}
                single += sum(f in touching for f in feet) == 1
            w, x, y, z = data.qpos[3:7]
            out[f"{cone}_solref{timeconst}"] = {
                "drift_xy_m": float(np.hypot(*data.qpos[:2])),
                "x_m": float(data.qpos[0]), "y_m": float(data.qpos[1]),
                "yaw_rad": float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))),
                "height_change_m": float(data.qpos[2] - z0),
                "single_support_fraction": single / steps,
                "warnings": int(sum(wr.number for wr in data.warning)),
                "peak_torque_over_limit": {model.actuator(i).name: float(peak[i] / limit[i]) for i in range(model.nu)},
            }
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    parser.add_argument("--sensitivity", action="store_true", help="also run the contact sensitivity study")
    parser.add_argument("--out", type=Path, default=Path("results/bench_model.json"))
    args = parser.parse_args()
    res = {"mujoco": mujoco.__version__, "machine": platform.processor() or platform.machine()}
    res["speed"] = speed(args.seconds, args.repeats)
    print(f"{'case':40s} {'loop st/s':>10s} {'rollout1':>10s} {'rollout2':>10s} {'RTF(loop)':>10s}")
    for name in ("nao_standing", "nao_stepping_in_place", "nao_stepping_in_place_pyramidal_cone",
                 "gymnasium_humanoid"):
        r = res["speed"][name]
        print(f"{name:40s} {r['python_loop_steps_per_s']:10.0f} {r['rollout_1thread_steps_per_s']:10.0f} "
              f"{r['rollout_2thread_steps_per_s']:10.0f} {r['real_time_factor_python_loop']:10.1f}")
    print(f"NAO standing / humanoid.xml (Python loop): {res['speed']['nao_over_humanoid_python_loop']:.1f}x; "
          f"timestep {res['speed']['timestep_s'] * 1e3:g} ms")
    sim = res["speed"]["simulation_model"]
    print(f"stepping in place, full model's CPU time / the simulation model's (no accelerometer), "
          f"{sim['rounds']} alternating rounds: median {sim['full_over_lean_median']:.3f} "
          f"(quartiles {sim['full_over_lean_quartiles'][0]:.3f}-{sim['full_over_lean_quartiles'][1]:.3f}); "
          f"same states: {sim['same_states']}")
    if args.sensitivity:
        res["sensitivity"] = sensitivity(args.seconds)
        print(f"\n{'contact':28s} {'x (m)':>8s} {'y (m)':>8s} {'yaw(rad)':>9s} {'dz (m)':>8s} {'single%':>8s} "
              f"{'peak torque/limit':>18s}")
        for name, r in res["sensitivity"].items():
            worst = max(r["peak_torque_over_limit"], key=r["peak_torque_over_limit"].get)
            print(f"{name:28s} {r['x_m']:8.4f} {r['y_m']:8.4f} {r['yaw_rad']:9.4f} {r['height_change_m']:8.4f} "
                  f"{100 * r['single_support_fraction']:7.1f}% {r['peak_torque_over_limit'][worst]:6.2f} {worst}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
