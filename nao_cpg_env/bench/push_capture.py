"""Where a push leaves the robot: the capture point after each push against the feet that carry it
(``scripts/bench/push_capture.py``).

    python scripts/bench/push_capture.py --controller assets/genomes/straight_steer.json \\
        --conditions push_15N_sagittal,push_25N_sagittal,push_15N_lateral,push_25N_lateral --seeds 10 \\
        --out results/push_capture.json

Every run of the named push conditions walks as in the robustness benchmark (its seeds, start noise and
push schedule; a controller file closed loop, a genome open loop). From each push's end on, for
``--window`` s, the script takes the instantaneous capture point of the linear inverted pendulum
(Pratt, Carff, Drakunov & Goswami 2006: ``xi = c + c_dot / omega``, ``omega = sqrt(g / z_c)``, ``c`` the
whole robot's centre of mass) and its signed distance to the support polygon (the convex hull of the
sole corners of the feet whose FSRs carry more than the walking metrics' loaded-foot force; > 0:
outside). A capture point outside the polygon cannot be brought back by any torque the feet can take
(an ankle or hip strategy moves the centre of pressure inside the polygon only): the robot has to step,
and the step has to land before the body has fallen too far. Prints per condition the runs, the falls,
and for the pushes a fall follows within ``--fall-within`` s and for the others the median and range of
the largest distance over the window, and the falls per push direction (in the gait's heading frame) and
per foot carrying the load when the push starts.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from nao_cpg_env import robot
from nao_cpg_env import robustness as rb
from nao_cpg_env.controller_file import read_controller
from nao_cpg_env.envs.rollout import FOOT_GEOMS, push_control, root_qpos_address
from nao_cpg_env.envs.walking import LOAD_THRESHOLD, fall_indices, quat_tilt
from nao_cpg_env.jsonio import write_json


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise hull of 2-D ``points (n, 2)`` (Andrew's monotone chain)."""
    pts = sorted(map(tuple, np.asarray(points, dtype=float)))
    if len(pts) <= 2:
        return np.array(pts)
    cross = lambda o, a, b: (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def signed_distance(point: np.ndarray, hull: np.ndarray) -> float:
    """Distance of ``point`` to the polygon ``hull`` (counter-clockwise): > 0 outside, < 0 inside."""
    if len(hull) == 0:
        return math.inf
    best, inside = math.inf, len(hull) >= 3
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        ab, ap = b - a, point - a
        t = float(np.clip(ap @ ab / max(ab @ ab, 1e-300), 0.0, 1.0))
        best = min(best, float(np.linalg.norm(ap - t * ab)))
        inside &= ab[0] * ap[1] - ab[1] * ap[0] >= 0.0
    return -best if inside else best


def sole_corners(pos: np.ndarray, quat: np.ndarray, half: np.ndarray) -> np.ndarray:
    """World xy of the four bottom corners of a foot box at ``pos`` / ``quat`` (w, x, y, z), ``(4, 2)``."""
    w, x, y, z = quat
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    local = np.array([[sx * half[0], sy * half[1], -half[2]] for sx in (-1, 1) for sy in (-1, 1)])
    return (pos + local @ rot.T)[:, :2]


def walk_condition(spec, condition: str, seeds: int, base_seed: int, n_cycles: int, workers: int) -> dict:
    """Walk one push condition's runs; per run the torso fall step and the records the analysis needs."""
    cond = rb.select_conditions([condition])[0]
    if cond.push_force <= 0:
        raise SystemExit(f"{condition} is not a push condition")
    source = rb.ControllerControls(spec) if spec.closed_loop else rb.GenomeControls(spec.genome[None])
    try:
        prepared = rb.prepare_condition(source, spec.gait, cond, seeds=seeds, base_seed=base_seed, n_cycles=n_cycles,
                                        workers=workers)
    except ValueError as err:
        raise SystemExit(str(err)) from None
    batch, qpos0, push, controls = prepared.batch, prepared.initial_qpos, prepared.pushes, prepared.controls
    ev, model = prepared.evaluator, prepared.model
    batch.reset(keyframe=ev.keyframe)
    batch.bind("qpos")[:] = qpos0
    batch.forward()
    adr = root_qpos_address(model)
    sensor = lambda name: int(model.sensor(name).adr[0])
    foot_pos = [sensor(f"probe_{f}_pos") for f in FOOT_GEOMS]
    foot_quat = [sensor(f"probe_{f}_quat") for f in FOOT_GEOMS]
    fsr = [[sensor(n) for n in robot.FSR_NAMES[4 * k : 4 * k + 4]] for k in range(2)]
    spec_ctrl, n_control, xfrc = push_control(model)
    n, T = len(prepared.seeds), ev.n_steps
    com = np.empty((n, T, 3))
    feet = np.empty((n, T, 2, 8))  # per foot: pos 3, quat 4, force 1
    fall = np.full(n, -1)
    ids = np.arange(n)
    record = ("qpos", "sensordata", "subtree_com")
    for start in range(0, T, 250):
        stop = min(start + 250, T)
        full = np.zeros((n, stop - start, n_control))
        full[..., xfrc] = push[:, start:stop]
        rec = {"qpos": np.empty((n, stop - start, model.nq)), "sensordata": np.empty((n, stop - start, model.nsensordata)),
               "subtree_com": np.empty((n, stop - start, model.nbody, 3))}
        if hasattr(controls, "advance"):
            controls.advance(batch, ids, start, stop, record, rec, control=full, control_spec=spec_ctrl)
        else:
            full[..., : model.nu] = controls(ids, start, stop)
            batch.rollout(stop - start, full, control_spec=spec_ctrl, record=record, out=rec)
        com[:, start:stop] = rec["subtree_com"][:, :, 0]
        sd = rec["sensordata"]
        for k in range(2):
            feet[:, start:stop, k, :3] = sd[..., foot_pos[k] : foot_pos[k] + 3]
            feet[:, start:stop, k, 3:7] = sd[..., foot_quat[k] : foot_quat[k] + 4]
            feet[:, start:stop, k, 7] = sd[..., fsr[k]].sum(axis=-1)
        q = rec["qpos"]
        at = fall_indices(q[:, :, adr + 2], quat_tilt(q[:, :, adr + 3 : adr + 7]))
        for i in range(n):
            if fall[i] < 0 and at[i] >= 0:
                fall[i] = start + int(at[i])
    half = [model.geom(f).size.copy() for f in FOOT_GEOMS]
    return {"condition": cond, "seeds": prepared.seeds, "ev": ev, "push": push, "com": com, "feet": feet, "fall": fall, "half": half,
            "yaw_rate": prepared.yaw_rate}


def analyse(walk: dict, window: float, fall_within: float) -> list[dict]:
    """One record per push: its start, the largest capture-point distance over the window after its end,
    when the capture point first left the polygon, and whether (and when) the run fell after it."""
    ev, dt = walk["ev"], walk["ev"].dt
    g = float(np.linalg.norm(ev.model.opt.gravity))
    out = []
    for i, seed in enumerate(walk["seeds"]):
        on = np.linalg.norm(walk["push"][i], axis=1) > 0
        starts = np.flatnonzero(on & ~np.r_[False, on[:-1]])
        ends = np.flatnonzero(on & ~np.r_[on[1:], False]) + 1
        fall = int(walk["fall"][i])
        for s, e in zip(starts, ends):
            if 0 <= fall < s:
                break  # fallen before this push
            stop = min(e + int(round(window / dt)), ev.n_steps - 1, fall if fall >= 0 else ev.n_steps - 1)
            dist, first_out = [], None
            for k in range(e, stop):
                c, v = walk["com"][i, k], (walk["com"][i, k + 1] - walk["com"][i, k - 1]) / (2 * dt)
                xi = c[:2] + v[:2] / math.sqrt(g / c[2])
                corners = [sole_corners(walk["feet"][i, k, f, :3], walk["feet"][i, k, f, 3:7], walk["half"][f])
                           for f in range(2) if walk["feet"][i, k, f, 7] > LOAD_THRESHOLD]
                d = signed_distance(xi, convex_hull(np.vstack(corners))) if corners else math.inf
                dist.append(d)
                if first_out is None and d > 0:
                    first_out = (k - e) * dt
            finite = [d for d in dist if math.isfinite(d)]
            fell_after = fall >= 0 and (fall - s) * dt <= fall_within
            psi = walk.get("yaw_rate", 0.0) * (s - ev.walk_start_step) * dt  # the gait's heading, as the schedule's
            f = walk["push"][i, s, :2]
            forward, left = f[0] * math.cos(psi) + f[1] * math.sin(psi), -f[0] * math.sin(psi) + f[1] * math.cos(psi)
            loaded = [bool(walk["feet"][i, s, k, 7] > LOAD_THRESHOLD) for k in range(2)]
            out.append({"seed": seed, "push_start_s": float((s + 1) * dt), "fell_after": bool(fell_after),
                        "direction": ("forward" if forward > 0 else "backward") if abs(forward) >= abs(left)
                        else ("left" if left > 0 else "right"),
                        "cycle_phase": float(((s - ev.walk_start_step) * dt / ev.spec.period) % 1.0),
                        "support": "double" if all(loaded) else "left" if loaded[0] else "right" if loaded[1] else "none",
                        "fall_after_s": float((fall - s) * dt) if fall >= 0 else None,
                        "largest_distance_m": float(max(finite)) if finite else None,
                        "first_outside_s": first_out, "no_foot_loaded_s": float(sum(not math.isfinite(d) for d in dist) * dt)})
    return out


def _summary(values: list[float]) -> str:
    if not values:
        return "-"
    v = np.array(values)
    return f"median {100 * np.median(v):+.1f} cm [{100 * v.min():+.1f}, {100 * v.max():+.1f}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", type=Path, default=Path("assets/genomes/straight_steer.json"))
    ap.add_argument("--conditions", default="push_15N_sagittal,push_25N_sagittal,push_15N_lateral,push_25N_lateral")
    ap.add_argument("--seeds", type=int, default=rb.DEFAULT_SEEDS)
    ap.add_argument("--base-seed", type=int, default=rb.BASE_SEED)
    ap.add_argument("--cycles", type=int, default=rb.N_CYCLES)
    ap.add_argument("--window", type=float, default=0.3, help="s after each push's end the capture point is followed")
    ap.add_argument("--fall-within", type=float, default=2.0, help="a fall this soon after a push is that push's")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("results/push_capture.json"))
    args = ap.parse_args(argv)
    spec = read_controller(args.controller)
    t0 = time.perf_counter()
    rows = []
    for name in (c.strip() for c in args.conditions.split(",") if c.strip()):
        walk = walk_condition(spec, name, args.seeds, args.base_seed, args.cycles, args.workers)
        pushes = analyse(walk, args.window, args.fall_within)
        falls = int(np.sum(walk["fall"] >= 0))
        fatal = [p for p in pushes if p["fell_after"]]
        other = [p for p in pushes if not p["fell_after"]]
        line = {"condition": name, "runs": len(walk["seeds"]), "fell": falls, "pushes": pushes,
                "fatal_pushes": len(fatal), "other_pushes": len(other),
                "fatal_outside": sum(p["first_outside_s"] is not None for p in fatal),
                "other_outside": sum(p["first_outside_s"] is not None for p in other)}
        by_way = {}
        for p in pushes:
            key = f"{p['direction']}, {p['support']} support"
            n, k = by_way.get(key, (0, 0))
            by_way[key] = (n + 1, k + int(p["fell_after"]))
        line["falls_by_direction_and_support"] = {k: {"pushes": n, "fell": f} for k, (n, f) in sorted(by_way.items())}
        rows.append(line)
        print(f"{name}: {falls}/{len(walk['seeds'])} fell; pushes a fall followed: {len(fatal)}, capture point outside "
              f"the feet in {line['fatal_outside']}, largest distance {_summary([p['largest_distance_m'] for p in fatal if p['largest_distance_m'] is not None])}; "
              f"other pushes: {len(other)}, outside in {line['other_outside']}, "
              f"{_summary([p['largest_distance_m'] for p in other if p['largest_distance_m'] is not None])}", flush=True)
        print("  falls / pushes: " + ", ".join(f"{k} {v['fell']}/{v['pushes']}"
                                              for k, v in line["falls_by_direction_and_support"].items()), flush=True)
    wall = time.perf_counter() - t0
    write_json(args.out, {"controller": str(args.controller), "seeds": args.seeds, "base_seed": args.base_seed,
                          "window_s": args.window, "fall_within_s": args.fall_within, "wall_time_s": wall, "conditions": rows})
    print(f"wrote {args.out} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
