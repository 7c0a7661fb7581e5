"""How much sagittal push the straight walker's feet can take, and whether a fast step saves the rest
(``scripts/bench/push_margin.py``).

    python scripts/bench/push_margin.py --controller assets/genomes/straight_steer.json --seeds 10 \\
        --lean=-0.05,-0.025,0,0.025,0.05 \\
        --capture catch_threshold=0.2,catch_reach=0.3,catch_time=0.3,catch_lift=0.3 \\
        --out results/push_margin.json

On a push condition (default the benchmark's 25 N sagittal push, its seeds and schedule); the walked
variants are counted per push as in ``push_capture.py`` (fatal: the run falls within 2 s of it), per
direction, and each also walks a light push condition it must not fall in:

- **the impulse against the feet**: the push's impulse over the robot's mass is the centre of mass's
  velocity change, and over ``omega = sqrt(g / z)`` (the linear inverted pendulum, ``z`` the standing
  centre of mass height) the capture point's shift, printed beside the sole's reach behind and ahead of
  the ankle (``nao_facts.foot_outline``) and the band of the sole over which the centre of mass would have
  to sit for the push to be taken either way without a step (the sole's length less twice the shift);
- **the posture**: a constant lean added to both ankle-pitch targets (rad, positive toes down) on top of
  the controller, which moves where the centre of mass sits over the feet when a push comes;
- **the crossover reach**: how far the swing foot can land past the loaded one (hip-roll limits, stand
  pose), for the lateral pushes toward the outside of the one loaded foot;
- **a capture step** (prototype, Pratt et al. 2006; Stephens 2007), on top of the controller: when the
  torso pitch's deviation from its running mean plus ``catch_lead`` times its rate passes
  ``catch_threshold``, the less loaded leg blends, over half of ``catch_time``, from the controller's
  targets to a pose ``catch_reach`` rad of hip pitch beyond the other leg's, toward the fall, its knee
  flexed by ``catch_lift * sin(pi t / catch_time)`` and its sole level with the floor (the ankle pitch
  ``-AngleY - hip - knee``). From touch-down it holds that pose for ``catch_hold`` s and then fades back
  to the controller over ``catch_time``.

The prototype is not a shipped feedback kind: on the measured seeds it does not save the pushes
(``docs/feedback.md``, "Why the 25 N pushes fell").
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from nao_cpg_env import robot
from nao_cpg_env import robustness as rb
from nao_cpg_env.bench.push_capture import analyse, sole_corners, walk_condition
from nao_cpg_env.controller_file import ControllerSpec, read_controller
from nao_cpg_env.controllers import BALANCE_MEAN_PERIODS, HEEL_STRIKE_FORCE, FeedbackCPG, Sensors
from nao_cpg_env.envs.evaluation import half_cosine_ramp, make_evaluator
from nao_cpg_env.envs.rollout import FOOT_GEOMS
from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.jsonio import write_json
from nao_cpg_env.nao_facts import foot_outline
from nao_cpg_env.paper import GAIT_PERIOD


@dataclass(frozen=True)
class CaptureStep:
    """The capture-step prototype's settings (see the module's docstring); ``catch_time`` 0: off."""

    catch_threshold: float = 0.2
    catch_lead: float = 0.17
    catch_reach: float = 0.3
    catch_time: float = 0.3
    catch_lift: float = 0.3
    catch_hold: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"capture step {f.name} = {v!r}: must be a finite number >= 0")

    @classmethod
    def parse(cls, text: str) -> "CaptureStep":
        """``NAME=VALUE,...`` (names of the fields; the others their defaults)."""
        known = {f.name for f in fields(cls)}
        values: dict[str, float] = {}
        for item in (t.strip() for t in text.split(",") if t.strip()):
            name, sep, value = item.partition("=")
            if not sep or name not in known:
                raise ValueError(f"--capture {text!r}: expected NAME=VALUE,... with NAME one of {', '.join(sorted(known))}")
            try:
                values[name] = float(value)
            except ValueError:
                raise ValueError(f"--capture {text!r}: {name} = {value!r} is not a number") from None
        return cls(**values)


# LEG_JOINTS columns (left, right) of the pitch joints the lean and the capture step move
_HIP_PITCHES, _KNEE_PITCHES, _ANKLE_PITCHES = ([LEG_JOINTS.index(side + j) for side in "LR"]
                                               for j in ("HipPitch", "KneePitch", "AnklePitch"))
#: Capture-step stages per row.
_IDLE, _STEP, _LAND, _HOLD, _FADE = range(5)


class PushVariantCPG(FeedbackCPG):
    """A feedback controller with a constant ankle-pitch ``lean`` (rad) and an optional :class:`CaptureStep`
    on top of its targets (an experiment's variant, not a feedback kind)."""

    def __init__(self, genomes, gains, gait: str = "straight", *, lean: float = 0.0,
                 capture: CaptureStep | None = None, **kwargs):
        super().__init__(genomes, gains, gait, **kwargs)
        self.lean, self.capture = float(lean), capture
        P = self.n_population
        self.stage = np.zeros(P, dtype=np.intp)
        self.catches = np.zeros(P, dtype=int)
        self._t = np.zeros(P)
        self._leg = np.zeros(P, dtype=np.intp)
        self._dir = np.zeros(P)
        self._frozen = np.zeros((P, 3))
        self._pitch_mean = np.full(P, np.nan)
        #: ``trace_row``: a row whose capture-step ticks :attr:`trace` records (time, lean, stage, leg, the two
        #: feet's FSR totals, AngleY, the step leg's hip-pitch target and reading).
        self.trace_row: int | None = None
        self.trace: list[tuple[float, ...]] = []

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "stage"):
            self.stage[:] = _IDLE
            self.catches[:] = 0
            self._pitch_mean[:] = np.nan

    def feedback_targets(self, targets: NDArray[np.float64], sensors: Sensors | None) -> NDArray[np.float64]:
        out = super().feedback_targets(targets, sensors).copy()
        out[:, _ANKLE_PITCHES] += self.lean
        if self.capture is not None and self.capture.catch_time > 0 and sensors is not None:
            self._capture(out, sensors)
        return out

    def _capture(self, out: NDArray[np.float64], sensors: Sensors) -> None:
        c, P = self.capture, self.n_population
        pitch, rate = sensors.torso_angles[:, 1], sensors.gyro[:, 1]
        force = self.foot_forces(sensors)
        ok = np.isfinite(pitch) & np.isfinite(rate) & np.all(np.isfinite(force), axis=1)
        mean = self._pitch_mean
        first = ok & ~np.isfinite(mean)
        mean[first] = pitch[first]
        upd = ok & ~first
        mean[upd] += self.control_period / (BALANCE_MEAN_PERIODS * GAIT_PERIOD) * (pitch[upd] - mean[upd])
        lean = np.where(ok, pitch - mean + c.catch_lead * rate, 0.0)
        stage, t = self.stage, self._t
        start = ok & (stage == _IDLE) & (np.abs(lean) > c.catch_threshold)
        self._leg[start] = np.argmin(force[start], axis=1)
        self._dir[start] = np.sign(lean[start])
        stage[start], t[start] = _STEP, 0.0
        self.catches += start
        active = stage != _IDLE
        t[active] += self.control_period
        rows, leg = np.arange(P), self._leg
        H, K, A = (np.asarray(cols)[leg] for cols in (_HIP_PITCHES, _KNEE_PITCHES, _ANKLE_PITCHES))
        Ho, Ko = (np.asarray(cols)[1 - leg] for cols in (_HIP_PITCHES, _KNEE_PITCHES))
        u = t / c.catch_time
        joints = sensors.joint_angles
        hip = joints[rows, Ho] - self._dir * c.catch_reach  # toward the fall: a forward fall steps forward
        knee = joints[rows, Ko] + np.where(stage == _STEP, np.sin(np.pi * np.clip(u, 0.0, 1.0)), 0.0) * c.catch_lift
        pose = np.stack([hip, knee, -np.where(ok, pitch, 0.0) - hip - knee], axis=1)  # the sole level with the floor
        held = (stage == _HOLD) | (stage == _FADE)
        pose[held] = self._frozen[held]
        w = np.where(stage == _FADE, 1.0 - half_cosine_ramp(u), np.where(held, 1.0, half_cosine_ramp(2.0 * u)))
        for j, cols in enumerate((H, K, A)):
            r, cc = rows[active], cols[active]
            out[r, cc] = (1.0 - w[active]) * out[r, cc] + w[active] * pose[active, j]
        if self.trace_row is not None:
            i = self.trace_row
            self.trace.append((sensors.time, lean[i], float(stage[i]), float(leg[i]), *force[i], pitch[i],
                               out[i, H[i]], joints[i, H[i]]))
        landed = (stage == _LAND) & ok & (force[rows, leg] >= HEEL_STRIKE_FORCE)
        missed = (stage == _LAND) & (t >= 2.0 * c.catch_time) & ~landed  # never touched down: hold it there
        stage[(stage == _STEP) & (u >= 1.0)] = _LAND
        for now in (landed, missed):
            self._frozen[now] = pose[now]
            stage[now], t[now] = _HOLD, 0.0
        fade = (stage == _HOLD) & (t >= c.catch_hold) & ~landed & ~missed
        stage[fade], t[fade] = _FADE, 0.0
        done = (stage == _FADE) & (t >= c.catch_time)
        stage[done] = _IDLE


@dataclass(frozen=True)
class PushVariantSpec(ControllerSpec):
    """A closed-loop controller file's spec whose :meth:`make` gives a :class:`PushVariantCPG`."""

    lean: float = 0.0
    capture: CaptureStep | None = None
    trace_row: int | None = None
    made: list = field(default_factory=list, compare=False)

    def make(self, genomes=None, gains=None, **kwargs):
        kwargs.setdefault("control_period", self.control_period)
        c = PushVariantCPG(self.genome if genomes is None else genomes, self.gains if gains is None else gains,
                           self.gait, kinds=self.kinds, lean=self.lean, capture=self.capture, **kwargs)
        c.trace_row = self.trace_row
        self.made.append(c)
        return c


def impulse_bound(condition: str, gait: str = "straight") -> dict[str, float]:
    """The push's impulse as a capture-point shift (linear inverted pendulum at the standing centre of mass
    height) beside the sole's reach behind (heel) and ahead of (toe) the ankle, m."""
    cond = rb.select_conditions([condition])[0]
    ev = make_evaluator(gait)
    model, data = ev.model, mujoco.MjData(ev.model)
    mujoco.mj_resetDataKeyframe(model, data, ev.keyframe)
    mujoco.mj_forward(model, data)
    mass = float(np.sum(model.body_mass))
    z = float(data.subtree_com[0, 2])
    omega = math.sqrt(float(np.linalg.norm(model.opt.gravity)) / z)
    dv = cond.push_force * rb.PUSH_DURATION / mass
    shift = dv / omega
    sole = foot_outline()
    length = sole["x_max"] - sole["x_min"]
    return {"mass_kg": mass, "com_height_m": z, "omega_per_s": omega, "velocity_change_m_s": dv,
            "capture_point_shift_m": shift, "heel_behind_ankle_m": -sole["x_min"], "toe_ahead_of_ankle_m": sole["x_max"],
            "sole_length_m": length,
            # where over one sole the centre of mass would have to sit to take the push either way without a step
            "both_ways_band_m": length - 2.0 * shift}


def crossover_reach() -> dict[str, float]:
    """How far toward the other side a swing foot can land, from the stand pose (m, world y, left +): the
    left sole's outer edge, and the right sole's farthest-left edge with RHipRoll at its inward limit (the
    other joints as they stand). A push toward the outside of the left foot alone needs the right foot past
    that edge (a crossover step); the mirror case is the same by the model's symmetry."""
    model = robot.load_model()
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    mujoco.mj_forward(model, data)
    left, right = (model.geom(g) for g in FOOT_GEOMS)

    def farthest_left(geom) -> float:  # of the sole's (the foot box's bottom face's) corners
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, data.geom_xmat[geom.id])
        return float(sole_corners(data.geom_xpos[geom.id], quat, geom.size)[:, 1].max())

    outer = farthest_left(left)
    joint = model.joint("RHipRoll")
    data.qpos[joint.qposadr[0]] = model.jnt_range[joint.id].max()  # inward for the right leg
    mujoco.mj_forward(model, data)
    reach = farthest_left(right)
    return {"loaded_sole_outer_edge_m": outer, "swing_sole_farthest_edge_m": reach, "short_by_m": outer - reach}


def measure(spec: PushVariantSpec, condition: str, seeds: int, base_seed: int, n_cycles: int, workers: int) -> dict[str, Any]:
    """Fatal pushes per direction, runs fallen, and capture steps taken, for one variant."""
    spec.made.clear()
    walk = walk_condition(spec, condition, seeds, base_seed, n_cycles, workers)
    pushes = analyse(walk, 0.3, 2.0)
    by: dict[str, dict[str, int]] = {}
    for p in pushes:
        d = by.setdefault(p["direction"], {"pushes": 0, "fatal": 0})
        d["pushes"] += 1
        d["fatal"] += int(p["fell_after"])
    catches = int(sum(int(c.catches.sum()) for c in spec.made))
    if spec.trace_row is not None:
        _print_trace(spec, walk, pushes)
    return {"condition": condition, "runs": seeds, "fell": int(np.sum(walk["fall"] >= 0)), "by_direction": by,
            "pushes": len(pushes), "fatal": sum(int(p["fell_after"]) for p in pushes), "capture_steps": catches}


def _print_trace(spec: PushVariantSpec, walk: dict, pushes: list[dict]) -> None:
    """The traced run's capture-step ticks from its first fatal push on, every 30 ms for 0.6 s."""
    seed = walk["seeds"][spec.trace_row]
    fatal = [p for p in pushes if p["seed"] == seed and p["fell_after"]]
    if not fatal or not spec.made or not spec.made[0].trace:
        print(f"  trace: seed {seed} has no fatal push (or took no tick)")
        return
    start = fatal[0]["push_start_s"]
    offset = walk["ev"].settle_time - spec.control_period  # controller time 0 is this far into the run
    print(f"  trace of seed {seed}, {fatal[0]['direction']} push at {start:.2f} s (run time):")
    print("    t s   lean   stage leg  F_left F_right  AngleY  hip target  hip reading")
    for t, lean, stage, leg, fl, fr, pitch, target, reading in spec.made[0].trace[::3]:
        if start - 0.05 <= t + offset <= start + 0.6:
            print(f"    {t + offset:5.2f} {lean:+6.3f}  {int(stage)}     {'LR'[int(leg)]}  {fl:6.1f} {fr:6.1f}  "
                  f"{pitch:+6.3f}  {target:+6.3f}      {reading:+6.3f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", type=Path, default=Path("assets/genomes/straight_steer.json"))
    ap.add_argument("--condition", default="push_25N_sagittal")
    ap.add_argument("--check-condition", default="push_5N_sagittal",
                    help="a light push condition every variant also walks: it must not fall there")
    ap.add_argument("--seeds", type=int, default=rb.DEFAULT_SEEDS)
    ap.add_argument("--base-seed", type=int, default=rb.BASE_SEED)
    ap.add_argument("--cycles", type=int, default=rb.N_CYCLES)
    ap.add_argument("--lean", default="0", help="ankle-pitch leans to try, rad, comma separated")
    ap.add_argument("--capture", action="append", default=[], metavar="NAME=VALUE,...",
                    help="a capture-step variant (without lean); repeatable")
    ap.add_argument("--trace", type=int, default=None, metavar="RUN",
                    help="print the capture steps of run RUN (0-based) of the first --capture variant, around its first fatal push")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("results/push_margin.json"))
    args = ap.parse_args(argv)
    try:
        leans = [float(x) for x in args.lean.split(",") if x.strip()]
        captures = [CaptureStep.parse(c) for c in args.capture]
    except ValueError as e:
        raise SystemExit(str(e) if "--capture" in str(e) else f"--lean {args.lean!r}: {e}") from None
    if args.trace is not None and not 0 <= args.trace < args.seeds:
        raise SystemExit(f"--trace {args.trace}: a run of 0..{args.seeds - 1} (--seeds {args.seeds})")
    if args.trace is not None and not captures:
        raise SystemExit("--trace traces the first --capture variant; give one")
    base = read_controller(args.controller)
    if not base.kinds:
        raise SystemExit(f"{args.controller}: an open-loop genome; the variants need a feedback controller file")
    fields_ = {f.name: getattr(base, f.name) for f in fields(ControllerSpec)}
    variants = [(f"lean {x:+.3f} rad", PushVariantSpec(**fields_, lean=x)) for x in leans]
    variants += [(f"capture step {c}", PushVariantSpec(**fields_, capture=c, trace_row=args.trace if k == 0 else None))
                 for k, c in enumerate(captures)]
    t0 = time.perf_counter()
    bound = impulse_bound(args.condition, base.gait)
    print(f"{args.condition}: velocity change {bound['velocity_change_m_s']:.2f} m/s, capture point shift "
          f"{100 * bound['capture_point_shift_m']:.1f} cm (omega {bound['omega_per_s']:.2f}/s); the sole reaches "
          f"{100 * bound['heel_behind_ankle_m']:.1f} cm behind and {100 * bound['toe_ahead_of_ankle_m']:.1f} cm ahead of the ankle: to take it either way on one sole the centre of "
          f"mass would have to sit in a band {1000 * bound['both_ways_band_m']:.1f} mm long", flush=True)
    reach = crossover_reach()
    print(f"crossover: with RHipRoll at its inward limit the right sole reaches y = {100 * reach['swing_sole_farthest_edge_m']:+.1f} cm, "
          f"{100 * reach['short_by_m']:.1f} cm short of the left sole's outer edge ({100 * reach['loaded_sole_outer_edge_m']:+.1f} cm)", flush=True)
    rows = []
    for label, spec in variants:
        row = {"variant": label, "lean": spec.lean, "capture": None if spec.capture is None else vars(spec.capture),
               "push": measure(spec, args.condition, args.seeds, args.base_seed, args.cycles, args.workers),
               "check": measure(replace(spec, trace_row=None), args.check_condition, args.seeds, args.base_seed,
                                args.cycles, args.workers)}
        rows.append(row)
        p = row["push"]
        print(f"{label}: {args.condition} fatal {p['fatal']}/{p['pushes']} pushes ("
              + ", ".join(f"{d} {v['fatal']}/{v['pushes']}" for d, v in sorted(p["by_direction"].items()))
              + f"), capture steps {p['capture_steps']}; {args.check_condition} fell {row['check']['fell']}/{args.seeds}"
              f" (capture steps {row['check']['capture_steps']})", flush=True)
    wall = time.perf_counter() - t0
    write_json(args.out, {"controller": str(args.controller), "condition": args.condition, "seeds": args.seeds,
                          "base_seed": args.base_seed, "impulse": bound, "crossover": reach, "variants": rows, "wall_time_s": wall})
    print(f"wrote {args.out} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
