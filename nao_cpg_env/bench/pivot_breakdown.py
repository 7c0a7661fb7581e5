"""Where a circular walk's stance pivot comes from: support phase, the foot's share of the load, and the hip yaw.

    python scripts/bench/pivot_breakdown.py [--genome assets/genomes/circular.json] [--cycles 30]
        [--out results/pivot_breakdown.json]

The walking metrics' stance pivot (:func:`~nao_cpg_env.envs.walking.gait_figures`) is a foot's net heading
change while it is loaded (floor force over the load threshold), per gait cycle. This splits that turn of each
foot, per cycle, by whether the other foot is loaded too (double support) or not, and by the foot's share
of the two feet's floor force, for: the circular reference played as ``nao-cpg playback`` plays it; the
open-loop genome's nominal walk (the evaluator's, no start noise); and the same walk with its HipYawPitch
target held while both feet are loaded and made up in single support (:func:`held_yaw_walk`), which tells
whether the hip's yaw moving in double support is what turns the feet. Prints the numbers and writes JSON.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

#: Upper edges of the bands of a foot's share of the two feet's floor force.
SHARE_BANDS: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
#: HipYawPitch catch-up rate (rad/s) in single support of :func:`held_yaw_walk`.
CATCH_UP_RATE: float = 1.0


def pivot_breakdown(foot_yaw: ArrayLike, foot_force: ArrayLike, dt: float, *, hip_yaw: ArrayLike | None = None,
                    gait_period: float | None = None, load_threshold: float | None = None) -> dict[str, Any]:
    """Per foot (``left``, ``right``): the stance pivot as the walking metrics define it, and the mean per gait
    cycle of the foot's signed heading change while loaded, split into double and single support and into
    :data:`SHARE_BANDS` of its share of the feet's total force (each split sums to the whole). ``foot_yaw``
    and ``foot_force`` are ``(T, 2)`` (left, right) samples every ``dt`` s; cycles as
    :func:`~nao_cpg_env.envs.walking.gait_cycles` counts them. With ``hip_yaw`` ``(T,)`` (the HipYawPitch
    joint's angle), also how far it moves per cycle (summed ``|change|``) in double and in single support."""
    from nao_cpg_env.envs.walking import LOAD_THRESHOLD, gait_cycles
    from nao_cpg_env.paper import GAIT_PERIOD

    yaw, force = np.asarray(foot_yaw, dtype=float), np.asarray(foot_force, dtype=float)
    if yaw.ndim != 2 or yaw.shape[1] != 2 or force.shape != yaw.shape or yaw.shape[0] < 2:
        raise ValueError(f"foot_yaw and foot_force must both be (T >= 2, 2), got {yaw.shape} and {force.shape}")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    period = GAIT_PERIOD if gait_period is None else float(gait_period)
    threshold = LOAD_THRESHOLD if load_threshold is None else float(load_threshold)
    loaded = force > threshold
    cycles = gait_cycles(yaw.shape[0], dt, period)
    heading = np.unwrap(yaw, axis=0)
    total = np.maximum(force.sum(axis=1), 1e-12)
    out: dict[str, Any] = {"cycles": len(cycles), "share_bands": list(SHARE_BANDS)}
    for k, foot in enumerate(("left", "right")):
        both = loaded[1:, k] & loaded[:-1, k]  # as gait_figures counts a loaded step
        turn = np.where(both, np.diff(heading[:, k]), 0.0)
        double = loaded[1:, 1 - k] & loaded[:-1, 1 - k]
        share = np.minimum(force[1:, k] / total[1:], force[:-1, k] / total[:-1])
        band = np.searchsorted(np.asarray(SHARE_BANDS), share, side="left").clip(0, len(SHARE_BANDS) - 1)

        def per_cycle(mask) -> float:
            return float(np.mean([np.sum(turn[a: max(b - 1, a)][mask[a: max(b - 1, a)]]) for a, b in cycles]))

        out[foot] = {
            "stance_pivot": float(np.mean([abs(np.sum(turn[a: max(b - 1, a)])) for a, b in cycles])),
            "loaded_turn": per_cycle(np.ones_like(both)),
            "double_support": per_cycle(double), "single_support": per_cycle(~double),
            "by_share": [per_cycle(band == i) for i in range(len(SHARE_BANDS))],
        }
    if hip_yaw is not None:
        q = np.asarray(hip_yaw, dtype=float)
        if q.shape != (yaw.shape[0],):
            raise ValueError(f"hip_yaw must be ({yaw.shape[0]},), one angle per sample, got {q.shape}")
        step, double = np.abs(np.diff(q)), loaded[1:].all(axis=1) & loaded[:-1].all(axis=1)
        n = max(len(cycles), 1)
        out["hip_yaw_motion"] = {"double_support": float(step[double].sum() / n),
                                 "single_support": float(step[~double].sum() / n)}
    return out


def _channels(rows: list[tuple], data_step: float) -> dict[str, Any]:
    names = ("low_z", "foot_yaw", "foot_force", "hip_yaw")
    return {**{n: np.array([r[i] for r in rows]) for i, n in enumerate(names)}, "dt": data_step}


def _sample(feet, data, hip_yaw_adr: int) -> tuple:
    low, _, yaw, force, _ = feet(data)
    return low, yaw, force, float(data.qpos[hip_yaw_adr])


def reference_channels(cycles: int) -> dict[str, Any]:
    """The lowest foot-box corner, foot heading and force ``(T, 2)``, the HipYawPitch angle ``(T,)`` and the
    step ``dt`` (s) of the circular reference's playback."""
    from nao_cpg_env.cpg import DEFAULT_DT
    from nao_cpg_env.envs.rollout import FootSampler
    from nao_cpg_env.joints import LEG_JOINTS
    from nao_cpg_env.reference import load_reference
    from nao_cpg_env.reference.playback import load_model, play

    from nao_cpg_env.robot import HIP_YAW_PITCH_MASTER

    model = load_model()
    feet, adr = FootSampler(model), int(model.joint(HIP_YAW_PITCH_MASTER).qposadr[0])
    ref = load_reference("circular", dt=DEFAULT_DT, required=LEG_JOINTS)
    cycle = ref.select(LEG_JOINTS)[: int(round(ref.period / DEFAULT_DT))]
    rows: list[tuple] = []
    start = 2.0  # the playback's transition and hold (1.5 + 0.5 s)

    def record(_model, data) -> None:
        if data.time >= start - 1e-9:
            rows.append(_sample(feet, data, adr))

    result = play(cycle, DEFAULT_DT, cycles, model=model, frame_callback=record, frame_every=model.opt.timestep)
    if result.fell:
        raise RuntimeError("the circular reference fell in its playback")
    return _channels(rows, float(model.opt.timestep))


def held_yaw_walk(genome: ArrayLike, gait: str, cycles: int, hold: bool) -> dict[str, Any]:
    """:func:`reference_channels`' records of ``genome``'s nominal walk over the walking figures' window (the
    evaluator's; a plain ``mj_step`` loop on its ctrl, the states of its rollout); with ``hold``, the HipYawPitch ctrl stays where it is while both feet are loaded and follows its target
    again in single support at up to :data:`CATCH_UP_RATE`."""
    import mujoco

    from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
    from nao_cpg_env.envs.rollout import FootSampler
    from nao_cpg_env.envs.walking import LOAD_THRESHOLD
    from nao_cpg_env.robot import ACTUATOR_NAMES, HIP_YAW_PITCH_MASTER

    ev = GenomeWalkEvaluator(gait, n_cycles=cycles)
    model, feet = ev.model, FootSampler(ev.model)
    adr = int(model.joint(HIP_YAW_PITCH_MASTER).qposadr[0])
    ctrl = ev.control_sequences(np.asarray(genome, dtype=float)[None])[0]
    if not np.all(np.isfinite(ctrl)):
        raise ValueError("the genome's CPG diverges: there is no walk")
    hyp = ACTUATOR_NAMES.index(HIP_YAW_PITCH_MASTER)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, ev.keyframe)
    most = CATCH_UP_RATE * model.opt.timestep
    lag, last, rows = 0.0, float(ctrl[0, hyp]), []
    for k in range(ev.n_steps):
        c = ctrl[k].copy()
        if hold and k >= ev.walk_start_step:
            _, _, _, force, _ = feet(data)
            if np.all(force > LOAD_THRESHOLD):
                lag += c[hyp] - last
            else:
                lag -= min(max(lag, -most), most)
        last = float(c[hyp])
        c[hyp] -= lag
        data.ctrl[:] = c
        mujoco.mj_step(model, data)
        if k >= ev.walk_start_step - 1:  # the walking figures' window (sample k: after step k)
            rows.append(_sample(feet, data, adr))
        if data.qpos[2] < ev.min_torso_height:
            raise RuntimeError(f"the walk fell at {data.time:.2f} s")
    return _channels(rows, float(model.opt.timestep))


def _line(name: str, b: dict[str, Any]) -> str:
    parts = []
    for foot in ("left", "right"):
        f = b[foot]
        shares = " / ".join(f"{v:+.3f}" for v in f["by_share"])
        parts.append(f"{foot} pivot {f['stance_pivot']:.3f} (double support {f['double_support']:+.3f}, single "
                     f"{f['single_support']:+.3f}; by load share {shares})")
    line = f"{name}: " + "; ".join(parts)
    if "hip_yaw_motion" in b:
        m = b["hip_yaw_motion"]
        line += f"; HipYawPitch moves {m['double_support']:.3f} rad per cycle in double support, {m['single_support']:.3f} in single"
    c = b["clearance_mm"]
    return line + f"; swing clearance min / median L {c['min'][0]:.1f} / {c['median'][0]:.1f}, R {c['min'][1]:.1f} / {c['median'][1]:.1f} mm"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--genome", type=Path, default=None, help="an open-loop circular genome file "
                    "(default assets/genomes/circular.json)")
    ap.add_argument("--cycles", type=int, default=30)
    ap.add_argument("--out", type=Path, default=Path("results/pivot_breakdown.json"))
    args = ap.parse_args(argv)
    from nao_cpg_env.controller_file import read_controller
    from nao_cpg_env.envs.walking import gait_figures
    from nao_cpg_env.jsonio import write_json
    from nao_cpg_env.paths import asset_path

    path = args.genome or asset_path("genomes", "circular.json")
    spec = read_controller(path, gait="circular")
    if spec.closed_loop:
        raise ValueError(f"{path} is a feedback controller; give an open-loop genome file")
    report: dict[str, Any] = {"genome": str(path), "cycles": args.cycles, "catch_up_rate": CATCH_UP_RATE,
                              "walks": {}}
    walks = {"reference": lambda: reference_channels(args.cycles),
             "genome": lambda: held_yaw_walk(spec.genome, spec.gait, args.cycles, hold=False),
             "genome, HipYawPitch held in double support": lambda: held_yaw_walk(spec.genome, spec.gait, args.cycles,
                                                                                   hold=True)}
    print(f"share bands (upper edges): {SHARE_BANDS}")
    for name, walk in walks.items():
        ch = walk()
        b = report["walks"][name] = pivot_breakdown(ch["foot_yaw"], ch["foot_force"], ch["dt"], hip_yaw=ch["hip_yaw"])
        n = ch["low_z"].shape[0]
        figures = gait_figures(ch["low_z"], np.zeros((n, 2, 2)), ch["foot_yaw"], ch["foot_force"], np.zeros(n), ch["dt"])
        b["clearance_mm"] = {"min": list(figures.clearance_min_mm), "median": list(figures.clearance_median_mm)}
        print(_line(name, b), flush=True)
    write_json(args.out, report)
    print(f"wrote {args.out}")
    return 0
