"""The robustness benchmark: one controller walked under a versioned set of perturbed conditions.

Each condition changes one thing against the nominal walk (floor and foot friction, mass,
servo gain, control delay, pushes, slope, an uneven floor, the timestep, the identified
servos); each is walked with ``seeds`` seeds for :data:`N_CYCLES` gait cycles after the
usual stand and transition (:mod:`nao_cpg_env.envs.evaluation`'s schedule). A run
*walks* (no fall over the whole walk), *falls* (torso below 0.20 m or tilted past
0.8 rad), or *diverges* (MuJoCo warning or error, non-finite state): a diverged run is
reported as such and left out of the success rate, and the benchmark goes on.

What a seed varies (the physics is deterministic, so a seed must change something real):

- every condition: the leg joints start perturbed from the stand keyframe by a uniform
  ``±INITIAL_NOISE`` rad each (zero velocity);
- pushes: in every :data:`PUSH_EVERY_CYCLES`-th cycle one push of :data:`PUSH_DURATION` s
  at a uniformly random phase of that cycle, forward or backward (sagittal) or left or
  right (lateral) with equal chance, along the gait's intended heading;
- the uneven floor: its bump layout.

Success per condition is the share of non-diverged runs that walk, with the Wilson 95 %
interval (:func:`wilson_interval`). All conditions of a model share batched
rollouts (:func:`nao_cpg_env.envs.rollout.simulate`, per-simulation model fields); the
uneven floor and the 1 ms timestep are models of their own. An open-loop source walks its
sub-batches one after the other, each on all the physics threads; a closed-loop one walks
them side by side, one physics thread each (:func:`_run_jobs`). A run's results do not
depend on which runs share its sub-batch (tested). :func:`run_population` walks a
whole population that way (one simulation per member, condition and seed; the members share
the seeds), :func:`run_robustness` one controller; a run's ctrl comes from a
:class:`ControlSource` (:class:`GenomeControls`: the genomes' open-loop CPG targets). See
``docs/robustness.md``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Protocol, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.paper import FORWARD_PER_CYCLE, YAW_PER_STEP

#: Version of the default condition set, seeds, schedule and figures; results of different versions do not
#: compare (2: ``cycle_chord_per_cycle`` averaged over every start, the circular path target re-centred).
ROBUSTNESS_VERSION: str = "2"
#: Gait cycles walked per run (after stand and transition).
N_CYCLES: int = 30
#: Seeds per condition of the default benchmark (sized to the 60 s budget; see docs/robustness.md).
DEFAULT_SEEDS: int = 5
#: Fewest seeds per condition: with fewer, even all-walked cannot exclude a coin flip (Wilson lower bound <= 0.5).
MIN_SEEDS: int = 4
#: First seed; run ``i`` of a condition uses ``BASE_SEED + i``.
BASE_SEED: int = 15_000
#: Uniform perturbation of each leg joint's start angle, rad.
INITIAL_NOISE: float = 0.01
#: Push schedule: one push in every this many cycles (from the first full CPG cycle on), lasting this long, s.
PUSH_EVERY_CYCLES: int = 3
PUSH_DURATION: float = 0.1
#: Uneven floor: bump amplitude (heights uniform in ±this, m), bump spacing (height-field cell, m),
#: half-size of the floor patch (m) and radius of the flat patch under the start pose (m).
BUMP_AMPLITUDE: float = 0.005
BUMP_CELL: float = 0.04
BUMP_HALF_SIZE: float = 3.0
BUMP_FLAT_RADIUS: float = 0.2
#: Identified NAO V6 servo values (HULKs RoboCup team, published in their NAO MuJoCo model, identified
#: from recorded joint traces): position gain N*m/rad, joint damping N*m*s/rad, armature kg*m^2, friction loss N*m.
IDENTIFIED_SERVO: dict[str, float] = {"kp": 21.1, "damping": 1.084, "armature": 0.045, "frictionloss": 0.03}
#: Simulations per batched rollout call; it bounds the memory of the per-step records (about 7 MB per
#: 30-cycle run). ``mujoco.batch`` steps a batch of 16 at 0.8-0.9 of a batch of 64-128's throughput
#: (``bench_robustness.py --batch-sizes``), but the whole default set showed no measurable gain from
#: 128 (``--sub-batches 16,128``), so 16 keeps the memory small.
SUB_BATCH: int = 16
#: A closed-loop source's sub-batches (:func:`_run_jobs`) are larger: its Python step is paid once per control
#: tick and sub-batch, so fewer, larger sub-batches cost less (``bench_robustness.py --sub-batches``).
CLOSED_LOOP_SUB_BATCH: int = 64
#: What one control tick's Python step costs, in physics steps of one simulation (about 0.35 ms against 11 us
#: on the machine of docs/robustness.md): it weighs the closed-loop sub-batches when the longest go first.
TICK_COST_STEPS: float = 30.0
#: Confidence level of the success intervals.
CONFIDENCE: float = 0.95


@dataclass(frozen=True)
class Condition:
    """One perturbation of the nominal walk (every field at its default = nominal)."""

    name: str
    description: str
    #: Sliding friction of floor and feet, times (MuJoCo takes the larger of a pair: both are scaled).
    friction_scale: float = 1.0
    #: Every body's mass and inertia, times.
    mass_scale: float = 1.0
    #: Added to the torso's mass, kg (its inertia scaled in proportion).
    torso_mass_delta: float = 0.0
    #: Servo position gain, times.
    kp_scale: float = 1.0
    #: Use :data:`IDENTIFIED_SERVO` for every leg servo and joint.
    identified_servo: bool = False
    #: Control delay, s (the ctrl applied at t is the one computed for t - delay).
    delay: float = 0.0
    #: Push force, N, and its axis ('sagittal' or 'lateral').
    push_force: float = 0.0
    push_axis: str = "sagittal"
    #: Floor slope along the start heading, degrees (positive: uphill), as tilted gravity.
    slope_deg: float = 0.0
    #: Uneven floor (a height field of ±BUMP_AMPLITUDE bumps).
    uneven: bool = False
    #: Physics timestep, s (None: the model's).
    timestep: float | None = None

    @property
    def group(self) -> str:
        """Which model the condition runs on: 'plane', 'uneven' or 'timestep'."""
        return "uneven" if self.uneven else "timestep" if self.timestep is not None else "plane"


def _default_conditions() -> tuple[Condition, ...]:
    c = [Condition("nominal", "the model as shipped")]
    for s in (0.5, 1.5):
        c.append(Condition(f"friction_x{s:g}", f"floor and foot friction x{s:g}", friction_scale=s))
    for s in (-10, 10):
        c.append(Condition(f"mass_{s:+d}%", f"every body's mass and inertia {s:+d} %", mass_scale=1 + s / 100))
    for d in (-0.3, 0.3):
        c.append(Condition(f"torso_{d:+g}kg", f"torso mass {d:+g} kg", torso_mass_delta=d))
    for s in (-20, 20):
        c.append(Condition(f"kp_{s:+d}%", f"servo position gain {s:+d} %", kp_scale=1 + s / 100))
    for ms in (10, 20):
        c.append(Condition(f"delay_{ms}ms", f"control delay {ms} ms", delay=ms / 1000))
    for axis in ("sagittal", "lateral"):
        for f in (5, 10, 15, 25):
            c.append(Condition(f"push_{f}N_{axis}", f"{f} N for {PUSH_DURATION:g} s, {axis}, random phase, every "
                                                   f"{PUSH_EVERY_CYCLES} cycles", push_force=float(f), push_axis=axis))
    for deg in (3, -3):
        c.append(Condition(f"slope_{deg:+d}deg", f"floor slope {deg:+d} deg along the start heading", slope_deg=float(deg)))
    c.append(Condition("uneven_5mm", f"height field, bumps ±{1e3 * BUMP_AMPLITUDE:g} mm every {1e2 * BUMP_CELL:g} cm",
                       uneven=True))
    c.append(Condition("timestep_1ms", "physics timestep 1 ms instead of 2 ms", timestep=0.001))
    c.append(Condition("identified_servos", "HULKs' identified NAO V6 servo: kp 21.1, damping 1.084, armature 0.045, "
                                            "friction loss 0.03", identified_servo=True))
    return tuple(c)


#: The default condition set of :data:`ROBUSTNESS_VERSION`.
DEFAULT_CONDITIONS: tuple[Condition, ...] = _default_conditions()
CONDITION_NAMES: tuple[str, ...] = tuple(c.name for c in DEFAULT_CONDITIONS)


def select_conditions(names: Sequence[str | Condition] | None) -> tuple[Condition, ...]:
    """The conditions asked for: default ones by name (all for ``None``), in the order given, or
    :class:`Condition` objects as they are; ``ValueError`` naming an unknown name."""
    if names is None:
        return DEFAULT_CONDITIONS
    if not names:
        raise ValueError("no robustness condition selected")
    by_name = {c.name: c for c in DEFAULT_CONDITIONS}
    out = []
    for n in names:
        if isinstance(n, Condition):
            out.append(n)
        elif n in by_name:
            out.append(by_name[n])
        else:
            raise ValueError(f"unknown robustness condition {n!r}; known: {', '.join(CONDITION_NAMES)}")
    if len({c.name for c in out}) != len(out):
        raise ValueError("a robustness condition is named twice")
    return tuple(out)


def seeds_to_separate(p_low: float = 0.80, p_high: float = 0.95, confidence: float = CONFIDENCE) -> int:
    """Fewest runs per condition at which the Wilson intervals of a controller that walks ``p_low`` of
    its runs and one that walks ``p_high`` no longer overlap (both observed at exactly their rates)."""
    for n in range(MIN_SEEDS, 100_000):
        if wilson_interval(round(p_low * n), n, confidence)[1] < wilson_interval(round(p_high * n), n, confidence)[0]:
            return n
    raise ValueError("the two rates cannot be separated")


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a success share ``successes / n`` (``(nan, nan)`` for ``n = 0``).

    The closed form (Wilson 1927), with the normal quantile from the standard library: importing
    ``scipy.stats`` for it costs seconds, a large part of the benchmark's budget (the test
    suite checks this against ``scipy.stats.binomtest``).
    """
    if n == 0:
        return float("nan"), float("nan")
    from statistics import NormalDist

    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def paired_difference(first: Sequence[dict[str, Any]], second: Sequence[dict[str, Any]],
                      confidence: float = CONFIDENCE) -> dict[str, Any]:
    """Success of ``second``'s runs minus ``first``'s, paired by ``(condition, seed)`` (the benchmark walks
    every controller on the same seeds, so a run's pair faced the same push, bumps and start).

    ``ValueError`` unless both hold the same pairs. A diverged run counts as a failure. Returns the pairs'
    counts (``both``, ``first_only``, ``second_only``, ``neither`` walked), the difference
    ``(second_only - first_only) / n`` with Newcombe's interval for paired proportions (1998, method 10:
    the two Wilson intervals combined with the pairs' correlation), and the exact McNemar p-value (a
    two-sided binomial test of the discordant pairs at 1/2). With many concordant pairs this interval is
    narrower than the two Wilson intervals' overlap suggests.
    """
    def walked(runs):
        out = {}
        for r in runs:
            key = (r["condition"], int(r["seed"]))
            if key in out:
                raise ValueError(f"run {key} appears twice")
            out[key] = r["outcome"] == "walked"
        return out

    a, b = walked(first), walked(second)
    if a.keys() != b.keys():
        missing = sorted(set(a) ^ set(b))[:3]
        raise ValueError(f"the two sets of runs are not paired (condition, seed): e.g. {missing} in one only")
    n = len(a)
    both = sum(a[k] and b[k] for k in a)
    first_only = sum(a[k] and not b[k] for k in a)
    second_only = sum(b[k] and not a[k] for k in a)
    neither = n - both - first_only - second_only
    out = {"n": n, "both": both, "first_only": first_only, "second_only": second_only, "neither": neither}
    if n == 0:
        return {**out, "difference": float("nan"), "difference_low": float("nan"), "difference_high": float("nan"),
                "mcnemar_p": float("nan")}
    p1, p2 = (both + first_only) / n, (both + second_only) / n
    l1, u1 = wilson_interval(both + first_only, n, confidence)
    l2, u2 = wilson_interval(both + second_only, n, confidence)
    denom = math.sqrt((both + first_only) * (second_only + neither) * (both + second_only) * (first_only + neither))
    phi = (both * neither - first_only * second_only) / denom if denom > 0 else 0.0
    diff = p2 - p1
    below = math.sqrt(max(0.0, (p2 - l2) ** 2 - 2 * phi * (p2 - l2) * (u1 - p1) + (u1 - p1) ** 2))
    above = math.sqrt(max(0.0, (u2 - p2) ** 2 - 2 * phi * (u2 - p2) * (p1 - l1) + (p1 - l1) ** 2))
    discordant, fewer = first_only + second_only, min(first_only, second_only)
    tail = sum(math.comb(discordant, k) for k in range(fewer + 1)) / 2.0 ** discordant if discordant else 1.0
    return {**out, "difference": diff, "difference_low": max(-1.0, diff - below), "difference_high": min(1.0, diff + above),
            "mcnemar_p": min(1.0, 2.0 * tail) if discordant and first_only != second_only else 1.0}


# ---------------------------------------------------------------- controllers
def load_controller(path: str | Path, gait: str | None = None) -> tuple[str, NDArray[np.float64]]:
    """``(gait, genome)`` from a controller file: a genome JSON (``assets/genomes/*.json`` or an
    optimizer's ``result.json``). ``ValueError`` for another kind of file, or a file of another gait
    than ``gait``."""
    from nao_cpg_env.envs.gaits import GAITS
    from nao_cpg_env.genomes import read_genome

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no controller file at {path}")
    if path.suffix == ".zip":
        raise ValueError(f"{path}: a residual policy; the robustness benchmark takes a genome JSON "
                         "(policies and feedback controllers come with the closed-loop work)")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a genome JSON ({exc})") from None
    if not isinstance(data, dict) or "genome" not in data or "gene_names" not in data:
        raise ValueError(f"{path}: not a genome file (a controller file needs 'gene_names' and 'genome' lists)")
    file_gait = data.get("gait")
    if file_gait is not None and file_gait not in GAITS:
        raise ValueError(f"{path}: unknown gait {file_gait!r} (known: {', '.join(GAITS)})")
    if gait is not None and file_gait is not None and gait != file_gait:
        raise ValueError(f"{path} is a {file_gait!r} genome, not a {gait!r} one")
    gait = gait or file_gait
    if gait is None:
        raise ValueError(f"{path} does not say its gait; give it (straight or circular)")
    if gait not in GAITS:
        raise ValueError(f"unknown gait {gait!r} (known: {', '.join(GAITS)})")
    try:
        genome = read_genome(path, gait)
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{path}: not a {gait!r} genome ({exc})") from None
    return gait, genome


# ---------------------------------------------------------------- physics set-up
def _spec(uneven_seed: int | None = None, timestep: float | None = None):
    """The probed NAO model spec, with a height-field floor for ``uneven_seed`` and another timestep."""
    import mujoco

    from nao_cpg_env import robot
    from nao_cpg_env.envs.rollout import add_gait_probes

    spec = robot.simulation_spec()
    if timestep is not None:
        spec.option.timestep = float(timestep)
    if uneven_seed is not None:
        n = int(round(2 * BUMP_HALF_SIZE / BUMP_CELL)) + 1
        rng = np.random.default_rng(uneven_seed)
        data = rng.uniform(0.0, 1.0, (n, n))
        xs = np.linspace(-BUMP_HALF_SIZE, BUMP_HALF_SIZE, n)
        flat = np.hypot(*np.meshgrid(xs, xs)) < BUMP_FLAT_RADIUS
        data[flat] = 0.5  # the start pose stands on z = 0
        spec.add_hfield(name="bumps", size=[BUMP_HALF_SIZE, BUMP_HALF_SIZE, 2 * BUMP_AMPLITUDE, 0.05],
                        nrow=n, ncol=n, userdata=data.ravel().tolist())
        floor = spec.geom(robot.FLOOR_GEOM)
        floor.type = mujoco.mjtGeom.mjGEOM_HFIELD
        floor.hfieldname = "bumps"
        floor.pos = [0.0, 0.0, -BUMP_AMPLITUDE]
    return add_gait_probes(spec)


def _apply_condition(batch, row: int, cond: Condition, model) -> float:
    """Write ``cond``'s model changes into simulation ``row`` of ``batch``; returns its total mass."""
    from nao_cpg_env import robot

    mass = float(np.sum(model.body_mass))
    if cond.friction_scale != 1.0:
        fr = batch.expand("geom_friction")
        for g in (robot.FLOOR_GEOM, robot.L_FOOT_GEOM, robot.R_FOOT_GEOM):
            fr[row, model.geom(g).id, 0] = model.geom_friction[model.geom(g).id, 0] * cond.friction_scale
    if cond.mass_scale != 1.0 or cond.torso_mass_delta != 0.0:
        m, inertia = batch.expand("body_mass"), batch.expand("body_inertia")
        scale = np.full(model.nbody, cond.mass_scale)
        torso = model.body(robot.TORSO_BODY).id
        scale[torso] = (model.body_mass[torso] * cond.mass_scale + cond.torso_mass_delta) / model.body_mass[torso]
        m[row] = model.body_mass * scale
        inertia[row] = model.body_inertia * scale[:, None]
        mass = float(np.sum(model.body_mass * scale))
    if cond.kp_scale != 1.0 or cond.identified_servo:
        gain, bias = batch.expand("actuator_gainprm"), batch.expand("actuator_biasprm")
        kp = model.actuator_gainprm[:, 0] * cond.kp_scale if not cond.identified_servo else np.full(model.nu, IDENTIFIED_SERVO["kp"])
        gain[row, :, 0] = kp
        bias[row, :, 1] = -kp
        if cond.identified_servo:
            bias[row, :, 2] = 0.0  # the identified model's damping is the joint's, not the servo's
    if cond.identified_servo:
        legs = slice(robot.LEG_QVEL_START, model.nv)
        batch.expand("dof_damping")[row, legs] = IDENTIFIED_SERVO["damping"]
        batch.expand("dof_armature")[row, legs] = IDENTIFIED_SERVO["armature"]
        batch.expand("dof_frictionloss")[row, legs] = IDENTIFIED_SERVO["frictionloss"]
    if cond.slope_deg != 0.0:
        g = float(np.linalg.norm(model.opt.gravity))
        a = math.radians(cond.slope_deg)
        batch.expand("opt.gravity")[row] = [-g * math.sin(a), 0.0, -g * math.cos(a)]  # uphill along +x
    return mass


@dataclass(frozen=True)
class _Run:
    """One walk of the benchmark: population member ``member`` under ``condition`` with ``seed``."""

    condition: Condition
    seed: int
    member: int = 0



def _push_schedule(cond: Condition, seed: int, dt: float, walk_start: int, n_steps: int, period: float,
                   yaw_rate: float) -> NDArray[np.float64]:
    """World-frame torso force ``(n_steps, 3)`` of a push condition for one seed."""
    rng = np.random.default_rng([seed, 1])
    force = np.zeros((n_steps, 3))
    per = int(round(period / dt))
    first = walk_start + int(round(1.0 * period / dt))  # from the first cycle after the transition's start
    length = max(int(round(PUSH_DURATION / dt)), 1)
    for c0 in range(first, n_steps - per, PUSH_EVERY_CYCLES * per):
        k = c0 + int(rng.integers(0, per))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        psi = yaw_rate * (k - walk_start) * dt
        axis = np.array([math.cos(psi), math.sin(psi), 0.0]) if cond.push_axis == "sagittal" \
            else np.array([-math.sin(psi), math.cos(psi), 0.0])
        force[k : min(k + length, n_steps)] = sign * cond.push_force * axis
    return force


def push_start_times(condition: str | Condition, seed: int, gait: str, n_cycles: int = N_CYCLES) -> NDArray[np.float64]:
    """Start times (s from the start of the run, as ``time_to_fall``) of a push condition's pushes for one seed."""
    from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator

    cond = select_conditions([condition])[0]
    if cond.push_force <= 0:
        raise ValueError(f"condition {cond.name!r} has no pushes")
    ev = GenomeWalkEvaluator(gait, n_cycles=n_cycles)
    force = _push_schedule(cond, seed, ev.dt, ev.walk_start_step, ev.n_steps, ev.spec.period,
                           2.0 * ev.spec.yaw_per_step / ev.spec.period)
    on = np.flatnonzero(np.abs(force).sum(axis=1) > 0)
    return on[np.r_[True, np.diff(on) > 1]] * ev.dt if on.size else np.zeros(0)


def _figures_of(ev, traj, j: int, mass: float) -> dict[str, Any]:
    from nao_cpg_env.envs.walking import walking_metrics

    k = int(traj.fall_step[j])
    end = k + 1 if k >= 0 else ev.n_steps
    start = min(max(ev.walk_start_step - 1, 0), end)
    m = walking_metrics(traj.position[j, start:end], traj.quat[j, start:end], traj.power[j, start:end], ev.dt)
    cycles = max(m.duration / ev.spec.period, 1e-9)
    out = {"forward_per_cycle": m.forward_distance / cycles, "path_per_cycle": m.path_distance / cycles,
           "yaw_per_step": m.yaw_per_step, "path_distance": m.path_distance, "lateral_drift": m.lateral_drift,
           "time_walked": m.duration}
    out.update(ev.quality_figures(traj, j, start, end, mass=mass))
    return out


class ControlSource(Protocol):
    """Where a run's ctrl comes from, per population member (the seam a closed-loop controller plugs into).

    :meth:`prepare` is called once per model group with that group's evaluator (its timestep and
    schedule) and the members walked there; it returns ``{member: why}`` for members that cannot
    walk at all (their runs are recorded as diverged). :meth:`chunk` gives the ctrl of one
    sub-batch's runs, in their order: a :data:`~nao_cpg_env.envs.rollout.ControlFn` (open loop, the
    run's control delay applied) or a :class:`~nao_cpg_env.envs.rollout.Stepper` (closed loop).
    """

    #: ``True``: :meth:`chunk` depends only on its runs (not on state :meth:`prepare` keeps), so the
    #: sub-batches of every group may walk side by side (a closed-loop source, whose Python step per tick
    #: then overlaps another sub-batch's physics); it then also has a ``control_period``.
    closed_loop: bool

    def prepare(self, ev, members: Sequence[int]) -> dict[int, str]: ...

    def chunk(self, ev, runs: Sequence[_Run]): ...


class GenomeControls:
    """The open-loop source: each member genome's CPG targets as the evaluator feeds them
    (:meth:`~nao_cpg_env.envs.evaluation.GenomeWalkEvaluator.control_sequences`), computed once per
    model group; a run's control delay shifts its member's sequence (the stand ctrl before)."""

    closed_loop: bool = False  # chunk reads the group's sequences prepare keeps

    def __init__(self, genomes: ArrayLike):
        self.genomes = np.atleast_2d(np.asarray(genomes, dtype=float))
        self._ctrl: dict[int, NDArray[np.float64]] = {}

    def prepare(self, ev, members: Sequence[int]) -> dict[int, str]:
        members = list(members)
        ctrl = ev.control_sequences(self.genomes[members])
        self._ctrl, bad = {}, {}
        for i, m in enumerate(members):
            if np.all(np.isfinite(ctrl[i])):
                self._ctrl[m] = ctrl[i]
            else:
                bad[m] = "the genome's CPG diverges (non-finite targets): it cannot walk under any condition"
        return bad

    def chunk(self, ev, runs: Sequence[_Run]):
        delays = np.array([int(round(r.condition.delay / ev.dt)) for r in runs])
        top = int(delays.max())
        stand = np.tile(ev.stand_ctrl, (top, 1))
        padded = np.stack([np.vstack([stand, self._ctrl[r.member]]) for r in runs])

        def controls(ids, start, stop):
            ids = np.asarray(ids, dtype=np.intp)
            steps = (top - delays[ids])[:, None] + np.arange(start, stop)[None, :]
            return padded[ids[:, None], steps]

        return controls


class ControllerControls:
    """The closed-loop source: member ``m`` is the controller ``spec.make(genomes[m], gains[m])`` (a
    :class:`~nao_cpg_env.controller_file.ControllerSpec`'s kinds), stepped every control period inside
    the sub-batch's physics (:class:`~nao_cpg_env.envs.closed_loop.ControllerStepper`) with ``sensors``
    (a :class:`~nao_cpg_env.envs.closed_loop.SensorModel`, default ideal); a run's control delay delays
    its ctrl as it delays an open-loop walk's, and its seed keys its sensor noise. ``genomes (P, n_genes)`` / ``gains (P, n_gains)``: default
    the spec's own, one member."""

    #: Its sub-batches walk side by side (:func:`_run_jobs`): each one's chunk depends only on its runs.
    closed_loop: bool = True

    def __init__(self, spec, genomes: ArrayLike | None = None, gains: ArrayLike | None = None, sensors=None):
        self.spec, self.sensors = spec, sensors
        self.control_period = float(spec.control_period)
        self.genomes = np.atleast_2d(spec.genome if genomes is None else np.asarray(genomes, dtype=float))
        g = spec.gains if gains is None else np.asarray(gains, dtype=float)
        self.gains = np.broadcast_to(np.atleast_2d(g), (self.genomes.shape[0], spec.gains.size)) if spec.kinds else None
        self.n_members = self.genomes.shape[0]

    def prepare(self, ev, members: Sequence[int]) -> dict[int, str]:
        # a genome whose open-loop CPG diverges cannot walk (the feedback's own divergence is a failed run)
        members = list(members)
        unique, where = np.unique(self.genomes[members], axis=0, return_inverse=True)
        bad_unique = GenomeControls(unique).prepare(ev, range(unique.shape[0]))
        return {m: bad_unique[int(k)] for m, k in zip(members, np.ravel(where)) if int(k) in bad_unique}

    def chunk(self, ev, runs: Sequence[_Run]):
        from nao_cpg_env.envs.closed_loop import evaluator_stepper

        rows = [r.member for r in runs]
        kw = dict(cpg_dt=ev.cpg_dt, cpg_warmup=ev.cpg_warmup)
        controller = self.spec.make(self.genomes[rows], None if self.gains is None else self.gains[rows], **kw)
        delays = np.array([int(round(r.condition.delay / ev.dt)) for r in runs])
        # a run's sensor noise is keyed by its seed: the same whatever shares its sub-batch (members share it)
        return evaluator_stepper(ev, controller, self.sensors, ctrl_delay_steps=delays, noise_keys=[r.seed for r in runs])


def run_controller(spec, *, conditions: Sequence[str | Condition] | None = None, seeds: int = DEFAULT_SEEDS,
                   base_seed: int = BASE_SEED, n_cycles: int = N_CYCLES, workers: int = 2, sensors=None,
                   progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """:func:`run_robustness` of a controller file's :class:`~nao_cpg_env.controller_file.ControllerSpec`:
    a feedback controller on the closed-loop path (:class:`ControllerControls`), a genome alone on the
    fast open-loop one."""
    if not spec.closed_loop:
        return run_robustness(spec.genome, spec.gait, conditions=conditions, seeds=seeds, base_seed=base_seed,
                              n_cycles=n_cycles, workers=workers, progress=progress)
    _check_counts(seeds, n_cycles, workers, MIN_SEEDS)
    payload = run_population(ControllerControls(spec, sensors=sensors), spec.gait, conditions=conditions, seeds=seeds,
                             base_seed=base_seed, n_cycles=n_cycles, workers=workers, members=1, progress=progress)[0]
    if payload.pop("cannot_walk"):
        raise ValueError("the genome's CPG diverges: it cannot walk under any condition")
    payload.pop("member")
    from nao_cpg_env.controller_file import feedback_block

    payload["feedback"] = feedback_block(spec)
    if hasattr(spec, "record"):  # a residual policy (nao_cpg_env.residual_controller.ResidualSpec)
        payload["residual"] = spec.record()
    return payload


@dataclass
class _Group:
    """One model group's shared pieces: its base model, evaluator, yaw rate and the members that cannot walk."""

    name: str
    base_model: Any
    ev: Any
    yaw_rate: float
    cannot_walk: dict[int, str]


def _prepare_group(gait: str, source: ControlSource, runs: list[_Run], n_cycles: int) -> _Group:
    from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator

    base_model = _spec(timestep=runs[0].condition.timestep).compile()
    ev = GenomeWalkEvaluator(gait, n_cycles=n_cycles, model=base_model)
    cannot_walk = source.prepare(ev, sorted({r.member for r in runs}))
    return _Group(runs[0].condition.group, base_model, ev, 2.0 * ev.spec.yaw_per_step / ev.spec.period, cannot_walk)


def split_evenly(items: Sequence[int], most: int) -> list[list[int]]:
    """``items`` in order, cut into the fewest chunks of at most ``most`` whose sizes differ by one at most."""
    n = len(items)
    k = -(-n // most) if n else 0
    cuts = [round(i * n / k) for i in range(k + 1)] if k else [0]
    return [list(items[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]


def _prepare_chunk(g: _Group, chunk: list[_Run], nthread: int):
    """The batch (condition fields set), start positions, push schedule and masses of one sub-batch."""
    from mujoco.batch import Batch

    from nao_cpg_env import robot

    n, base_model, ev = len(chunk), g.base_model, g.ev
    batch = Batch(base_model, nsim=n, nthread=min(nthread, n))
    if g.name == "uneven":
        batch.set_models([_spec(uneven_seed=r.seed).compile() for r in chunk])
        masses = [float(np.sum(base_model.body_mass))] * n
    else:
        masses = [_apply_condition(batch, i, r.condition, base_model) for i, r in enumerate(chunk)]
        if any(r.condition.mass_scale != 1.0 or r.condition.torso_mass_delta or r.condition.identified_servo
               for r in chunk):
            batch.set_const()
    qpos0 = np.tile(base_model.key(robot.STAND_KEYFRAME).qpos, (n, 1))
    legs = slice(robot.LEG_QPOS_START, base_model.nq)
    for i, r in enumerate(chunk):
        qpos0[i, legs] += np.random.default_rng([r.seed, 0]).uniform(-INITIAL_NOISE, INITIAL_NOISE, base_model.nq - robot.LEG_QPOS_START)
    push_forces = None
    if any(r.condition.push_force > 0 for r in chunk):
        push_forces = np.stack([_push_schedule(r.condition, r.seed, ev.dt, ev.walk_start_step, ev.n_steps,
                                               ev.spec.period, g.yaw_rate) if r.condition.push_force > 0
                                else np.zeros((ev.n_steps, 3)) for r in chunk])
    return batch, qpos0, push_forces, masses


def _walk_chunk(g: _Group, chunk: list[_Run], controls, prepared, workers: int) -> list[dict[str, Any]]:
    """Walk one prepared sub-batch; one record per run, in order."""
    from nao_cpg_env.envs import rollout

    batch, qpos0, push_forces, masses = prepared
    ev = g.ev
    traj = rollout.simulate(g.base_model, ev.keyframe, controls, len(chunk), ev.n_steps, workers=workers,
                            batch=batch, window_start=ev.walk_start_step, initial_qpos=qpos0,
                            pushes=None if push_forces is None else (lambda ids, a, b: push_forces[ids, a:b]))
    out = []
    for i, r in enumerate(chunk):
        outcome = "diverged" if traj.failed[i] else "fell" if traj.fall_step[i] >= 0 else "walked"
        rec = {"condition": r.condition.name, "seed": r.seed, "member": r.member, "outcome": outcome,
               "time_to_fall": float((traj.fall_step[i] + 1) * ev.dt) if outcome == "fell" else None,
               "failure": traj.failure[i]}
        if outcome != "diverged":
            rec["figures"] = _figures_of(ev, traj, i, masses[i])
        out.append(rec)
    return out


@dataclass
class PreparedCondition:
    """One condition's seeded runs set up exactly as the benchmark walks them (its model changes, start
    noise and push schedule), for tools that step them with their own records (``bench/push_capture.py``)."""

    condition: Condition
    #: The runs' seeds, in batch order.
    seeds: list[int]
    #: The batch of ``len(seeds)`` simulations, the condition's model fields set.
    batch: Any
    #: The condition group's base model and its walk evaluator (timing, keyframe).
    model: Any
    evaluator: Any
    #: Start qpos per run, ``(n, nq)``; world-frame torso force per run and physics step, ``(n, T, 3)`` or None.
    initial_qpos: NDArray[np.float64]
    pushes: NDArray[np.float64] | None
    #: The gait's target yaw rate, rad/s (the pushes' heading frame turns with it).
    yaw_rate: float
    #: The control source's chunk for these runs: a ``controls(ids, start, stop)`` or a closed-loop stepper.
    controls: Any


def prepare_condition(source: ControlSource, gait: str, condition: str | Condition, *, seeds: int,
                      base_seed: int = BASE_SEED, n_cycles: int = N_CYCLES, workers: int = 2) -> PreparedCondition:
    """Set up ``seeds`` runs of one condition (seeds ``base_seed`` on) for population member 0 of ``source``.

    Raises ``ValueError`` when the member's CPG diverges (it cannot walk)."""
    cond = select_conditions([condition])[0]
    runs = [_Run(cond, base_seed + i, 0) for i in range(seeds)]
    g = _prepare_group(gait, source, runs, n_cycles)
    if g.cannot_walk:
        raise ValueError(g.cannot_walk[0])
    batch, qpos0, pushes, _ = _prepare_chunk(g, runs, workers)
    return PreparedCondition(cond, [r.seed for r in runs], batch, g.base_model, g.ev, qpos0, pushes, g.yaw_rate,
                             source.chunk(g.ev, runs))


def _unwalkable(g: _Group, runs: list[_Run]) -> dict[int, dict[str, Any]]:
    return {i: {"condition": r.condition.name, "seed": r.seed, "member": r.member, "outcome": "diverged",
                "time_to_fall": None, "failure": g.cannot_walk[r.member], "cannot_walk": True}
            for i, r in enumerate(runs) if r.member in g.cannot_walk}


def _run_group(gait: str, source: ControlSource, runs: list[_Run], n_cycles: int, workers: int,
               progress: Callable[[str], None] | None) -> list[dict[str, Any]]:
    """Walk the runs of one model group ('plane', 'uneven', 'timestep') in sub-batches of at most
    :data:`SUB_BATCH`, one after the other, each on ``workers`` threads; one record per run (with its
    ``member``), in the order of ``runs``."""
    g = _prepare_group(gait, source, runs, n_cycles)
    records = _unwalkable(g, runs)
    todo = [i for i in range(len(runs)) if i not in records]
    done = 0
    for rows in split_evenly(todo, SUB_BATCH):
        chunk = [runs[i] for i in rows]
        if progress:
            progress(f"{g.name}: runs {done + 1}-{done + len(chunk)} of {len(todo)} ({', '.join(sorted({r.condition.name for r in chunk}))})")
        done += len(chunk)
        prepared = _prepare_chunk(g, chunk, workers)
        records.update(zip(rows, _walk_chunk(g, chunk, source.chunk(g.ev, chunk), prepared, workers)))
    return [records[i] for i in range(len(runs))]


def _run_jobs(gait: str, source: ControlSource, groups: list[list[_Run]], n_cycles: int, workers: int,
              progress: Callable[[str], None] | None) -> list[list[dict[str, Any]]]:
    """Walk the runs of every model group as sub-batches of at most :data:`CLOSED_LOOP_SUB_BATCH` on a pool of
    ``workers`` threads, each sub-batch one physics thread (a closed-loop controller's Python step of one
    sub-batch overlaps another's physics); the longest first. Records per group, in the order of its runs."""
    import threading

    from nao_cpg_env.envs.rollout import side_by_side

    prepared_groups = [_prepare_group(gait, source, runs, n_cycles) for runs in groups]
    records = [_unwalkable(g, runs) for g, runs in zip(prepared_groups, groups)]
    parts = [(k, rows) for k, runs in enumerate(groups)
             for rows in split_evenly([i for i in range(len(runs)) if i not in records[k]], CLOSED_LOOP_SUB_BATCH)]
    while len(parts) < workers and parts and max(len(r) for _, r in parts) > 1:  # no thread left idle
        k, rows = parts.pop(max(range(len(parts)), key=lambda j: len(parts[j][1])))
        parts += [(k, half) for half in split_evenly(rows, -(-len(rows) // 2))]
    jobs = []
    for k, rows in parts:
        ev = prepared_groups[k].ev
        jobs.append((len(rows) * ev.n_steps + TICK_COST_STEPS * ev.n_steps * ev.dt / source.control_period, k, rows))
    jobs.sort(key=lambda j: -j[0])

    setting_up = threading.Lock()  # model compiles and batch set-up one at a time; the walks side by side

    def walk(job: tuple[int, tuple[float, int, list[int]]]) -> list[dict[str, Any]]:
        j, (_, k, rows) = job
        g, chunk = prepared_groups[k], [groups[k][i] for i in rows]
        if progress:
            progress(f"{g.name}: sub-batch {j + 1} of {len(jobs)}, {len(chunk)} runs "
                     f"({', '.join(sorted({r.condition.name for r in chunk}))})")
        with setting_up:
            prepared, controls = _prepare_chunk(g, chunk, 1), source.chunk(g.ev, chunk)
        return _walk_chunk(g, chunk, controls, prepared, 1)

    for (_, k, rows), recs in zip(jobs, side_by_side(walk, list(enumerate(jobs)), workers)):
        records[k].update(zip(rows, recs))
    return [[rec[i] for i in range(len(runs))] for rec, runs in zip(records, groups)]


#: Figures summarised per condition (median over its non-diverged runs).
SUMMARY_FIGURES: tuple[str, ...] = (
    "forward_per_cycle", "path_per_cycle", "cycle_chord_per_cycle", "yaw_per_step", "lateral_drift_per_metre", "heading_error_per_cycle",
    "clearance_min_mm_left", "clearance_min_mm_right", "slip_mm_per_cycle_left", "slip_mm_per_cycle_right",
    "airborne_fraction_left", "airborne_fraction_right", "swing_count_left", "swing_count_right",
    "double_support_fraction", "single_support_fraction", "stance_pivot_left", "stance_pivot_right",
    "step_length_asymmetry", "foot_contact_time", "cost_of_transport", "torque_saturation_max", "peak_speed_ratio_max",
)


def summarise_condition(cond: Condition, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts, success share with its Wilson interval, and median figures of one condition's runs."""
    walked = sum(r["outcome"] == "walked" for r in runs)
    fell = sum(r["outcome"] == "fell" for r in runs)
    diverged = sum(r["outcome"] == "diverged" for r in runs)
    n = walked + fell
    low, high = wilson_interval(walked, n)
    figures = {}
    scored = [r["figures"] for r in runs if "figures" in r]
    for k in SUMMARY_FIGURES:
        values = np.array([f[k] for f in scored], dtype=float)
        figures[k] = float(np.median(values)) if values.size else float("nan")
    return {"condition": cond.name, "description": cond.description, "runs": len(runs), "walked": walked,
            "fell": fell, "diverged": diverged, "success": walked / n if n else float("nan"),
            "success_low": low, "success_high": high, "figures": figures}


def _check_counts(seeds: int, n_cycles: int, workers: int, min_seeds: int) -> None:
    if int(seeds) != seeds or seeds < min_seeds:
        raise ValueError(f"--seeds must be an integer >= {min_seeds}: with fewer, a 95 % interval cannot tell "
                         f"a controller that always walks from a coin flip (got {seeds!r})" if min_seeds >= MIN_SEEDS
                         else f"seeds must be an integer >= {min_seeds}, got {seeds!r}")
    if int(n_cycles) != n_cycles or n_cycles < 1:
        raise ValueError(f"n_cycles must be a positive integer, got {n_cycles!r}")
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")


def _payload(gait: str, conds: Sequence[Condition], results: list[dict[str, Any]], seeds: int, base_seed: int,
             n_cycles: int) -> dict[str, Any]:
    """One controller's JSON payload from its run records."""
    by_name = {c.name: [r for r in results if r["condition"] == c.name] for c in conds}
    summaries = [summarise_condition(c, by_name[c.name]) for c in conds]
    for s in summaries:  # the median figures against the walker targets (nan: no run scored)
        s["gait_quality_cost"] = gait_quality_cost(s["figures"], gait) if s["walked"] + s["fell"] else float("nan")
    walked = sum(s["walked"] for s in summaries)
    n = walked + sum(s["fell"] for s in summaries)
    low, high = wilson_interval(walked, n)
    costs = [s["gait_quality_cost"] for s in summaries if s["walked"] + s["fell"]]
    payload = {
        "version": ROBUSTNESS_VERSION,
        "settings": {"gait": gait, "n_cycles": int(n_cycles), "seeds": int(seeds), "base_seed": int(base_seed),
                     "initial_noise": INITIAL_NOISE, "push_every_cycles": PUSH_EVERY_CYCLES,
                     "push_duration": PUSH_DURATION, "confidence": CONFIDENCE,
                     "conditions": [asdict(c) for c in conds]},
        "conditions": summaries,
        "overall": {"runs": len(results), "walked": walked, "fell": n - walked,
                    "diverged": sum(s["diverged"] for s in summaries),
                    "success": walked / n if n else float("nan"), "success_low": low, "success_high": high,
                    # mean over the conditions with a scored run of their median figures' cost; inf: none walked
                    "gait_quality_cost": float(np.mean(costs)) if costs else math.inf},
        "runs": results,
    }
    if any(c.name == "nominal" for c in conds):
        payload["walker_targets"] = check_walker_targets(payload)
    return payload


def run_population(genomes: ArrayLike | ControlSource, gait: str, *, conditions: Sequence[str | Condition] | None = None,
                   seeds: int = DEFAULT_SEEDS, base_seed: int = BASE_SEED, n_cycles: int = N_CYCLES, workers: int = 2,
                   members: int | None = None, min_seeds: int = MIN_SEEDS,
                   progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Walk every member of a population under every condition with ``seeds`` seeds, all in one
    batched run (one simulation per member, condition and seed; the members share the seeds);
    returns one payload per member, as :func:`run_robustness` returns for one.

    ``genomes`` ``(P, n_genes)`` of ``gait``, or any :class:`ControlSource` (then ``members``
    says how many). A member whose CPG diverges has every run recorded as diverged (and a
    ``gait_quality_cost`` of inf); the other members are not affected. ``min_seeds``: the
    fewest seeds accepted (below :data:`MIN_SEEDS` only for a search's small subsets, whose
    per-condition intervals mean little).
    """
    _check_counts(seeds, n_cycles, workers, min_seeds)
    if hasattr(genomes, "prepare") and hasattr(genomes, "chunk"):
        source, n_members = genomes, members
        if n_members is None or int(n_members) != n_members or n_members < 1:
            raise ValueError(f"a control source needs members (how many), got {members!r}")
    else:
        g = np.atleast_2d(np.asarray(genomes, dtype=float))
        if g.ndim != 2 or g.shape[0] < 1:
            raise ValueError(f"genomes must be (P, n_genes) with P >= 1, got shape {np.shape(genomes)}")
        source, n_members = GenomeControls(g), g.shape[0]
    conds = select_conditions(conditions)
    runs = [_Run(c, int(base_seed) + i, m) for c in conds for i in range(int(seeds)) for m in range(int(n_members))]
    groups = [g for g in ([r for r in runs if r.condition.group == name] for name in ("plane", "uneven", "timestep")) if g]
    results: list[dict[str, Any]] = []
    if getattr(source, "closed_loop", False):
        for recs in _run_jobs(gait, source, groups, int(n_cycles), int(workers), progress):
            results += recs
    else:
        for group_runs in groups:
            results += _run_group(gait, source, group_runs, int(n_cycles), int(workers), progress)
    out = []
    for m in range(int(n_members)):
        mine = [r for r in results if r["member"] == m]
        cannot_walk = any(r.get("cannot_walk") for r in mine)
        mine = [{k: v for k, v in r.items() if k not in ("member", "cannot_walk")} for r in mine]
        payload = _payload(gait, conds, mine, int(seeds), int(base_seed), int(n_cycles))
        payload["member"] = m
        payload["cannot_walk"] = cannot_walk
        out.append(payload)
    return out


def run_robustness(genome: ArrayLike, gait: str, *, conditions: Sequence[str | Condition] | None = None, seeds: int = DEFAULT_SEEDS,
                   base_seed: int = BASE_SEED, n_cycles: int = N_CYCLES, workers: int = 2,
                   progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Walk ``genome`` of ``gait`` under every condition with ``seeds`` seeds; returns the JSON payload
    (``settings``, ``conditions`` summaries in order, ``overall``, and every ``run``): the one-member
    :func:`run_population`. ``ValueError`` for a genome whose CPG diverges."""
    _check_counts(seeds, n_cycles, workers, MIN_SEEDS)
    g = np.asarray(genome, dtype=float)
    if g.ndim != 1:
        raise ValueError(f"genome must be one vector of genes, got shape {g.shape}")
    payload = run_population(g[None], gait, conditions=conditions, seeds=seeds, base_seed=base_seed, n_cycles=n_cycles,
                             workers=workers, progress=progress)[0]
    if payload.pop("cannot_walk"):
        raise ValueError("the genome's CPG diverges: it cannot walk under any condition")
    payload.pop("member")
    return payload


# ---------------------------------------------------------------- walker targets
#: The circular reference walk's :func:`~nao_cpg_env.envs.walking.cycle_chord_per_cycle`, m per cycle
#: (``nao-cpg playback --gait circular --cycles 30`` prints it; tested). Issue 15 quoted the chord between the
#: reference's own cycle starts, one phase's cut, near the largest any phase gives (docs/robustness.md, "The
#: path figure").
REFERENCE_CYCLE_CHORD: float = 0.039
#: What a shipped walker must reach (issue 15, "walkers chosen on what matters"): per gait,
#: ``figure: (low, high)`` on the nominal condition's medians, plus the success share over the set.
#: The circular path target is +-30 % of :data:`REFERENCE_CYCLE_CHORD`.
WALKER_TARGETS: dict[str, dict[str, tuple[float, float]]] = {
    "straight": {
        "forward_per_cycle": (0.75 * FORWARD_PER_CYCLE, 1.25 * FORWARD_PER_CYCLE),
        "lateral_drift_per_metre": (-0.05, 0.05),
        "clearance_min_mm_left": (15.0, math.inf),
        "clearance_min_mm_right": (15.0, math.inf),
        "slip_mm_per_cycle_left": (0.0, 2.0),
        "slip_mm_per_cycle_right": (0.0, 2.0),
        "torque_saturation_max": (0.0, 0.01),
    },
    "circular": {
        "yaw_per_step": (-1.25 * YAW_PER_STEP, -0.75 * YAW_PER_STEP),
        "cycle_chord_per_cycle": (0.7 * REFERENCE_CYCLE_CHORD, 1.3 * REFERENCE_CYCLE_CHORD),
        "stance_pivot_left": (0.0, 0.02),
        "stance_pivot_right": (0.0, 0.02),
        "foot_contact_time": (0.0, 0.0),
    },
}
#: Success share over the default set a shipped walker must reach.
WALKER_SUCCESS_TARGET: float = 0.80


#: A violated target's cost is its distance outside the band over this scale (a band's natural size).
_TARGET_SCALES: dict[str, float] = {
    "forward_per_cycle": FORWARD_PER_CYCLE, "lateral_drift_per_metre": 0.05, "clearance_min_mm_left": 15.0,
    "clearance_min_mm_right": 15.0, "slip_mm_per_cycle_left": 2.0, "slip_mm_per_cycle_right": 2.0,
    "torque_saturation_max": 0.01, "yaw_per_step": YAW_PER_STEP, "cycle_chord_per_cycle": REFERENCE_CYCLE_CHORD,
    "stance_pivot_left": 0.02, "stance_pivot_right": 0.02, "foot_contact_time": 0.1,
}
#: Cap of one target's cost (a wild genome keeps a finite cost).
TARGET_COST_CAP: float = 10.0


def target_distances(figures: dict[str, Any], gait: str, n_cycles: int | None = None) -> dict[str, float]:
    """Per walker target of the gait (:data:`WALKER_TARGETS`), how far the walk's figure lies outside
    its band over the band's scale, capped at :data:`TARGET_COST_CAP` (0 where the target is met).

    ``figures``: ``NaoCPG-v0``'s ``info`` or a robustness run's ``figures`` (``forward_per_cycle`` and
    ``path_per_cycle`` are derived from ``forward_distance`` / ``path_distance`` over ``n_cycles``
    when absent).
    """
    if gait not in WALKER_TARGETS:
        raise ValueError(f"unknown gait {gait!r} (known: {', '.join(WALKER_TARGETS)})")
    values = dict(figures)
    if n_cycles:
        values.setdefault("forward_per_cycle", values.get("forward_distance", 0.0) / n_cycles)
        values.setdefault("path_per_cycle", values.get("path_distance", 0.0) / n_cycles)
    out: dict[str, float] = {}
    for k, (lo, hi) in WALKER_TARGETS[gait].items():
        if k not in values:
            raise ValueError(f"the figures have no {k!r} (a gait-quality figure of the walking metrics)")
        v = float(values[k])
        outside = (lo - v) if v < lo else (v - hi) if v > hi else 0.0
        if not math.isfinite(v):
            outside = math.inf
        out[k] = min(outside / _TARGET_SCALES[k], TARGET_COST_CAP)
    return out


def gait_quality_cost(figures: dict[str, Any], gait: str, n_cycles: int | None = None) -> float:
    """How far a walk's figures lie outside the gait's :data:`WALKER_TARGETS` bands: the sum of
    :func:`target_distances`; 0 when every target is met."""
    return float(sum(target_distances(figures, gait, n_cycles).values()))


#: The condition on which the walker targets are checked (its medians; the success is over the set).
TARGET_CONDITION: str = "nominal"


def check_walker_targets(payload: dict[str, Any]) -> dict[str, Any]:
    """Each walker target of the payload's gait against its measured value: ``{name: {value, low, high, met}}``
    (the figures from the ``nominal`` condition, which must be in the payload), plus ``success`` and ``nominal_walked``."""
    gait = payload["settings"]["gait"]
    by_name = {c["condition"]: c for c in payload["conditions"]}
    if TARGET_CONDITION not in by_name:
        raise ValueError(f"the walker targets are checked on the {TARGET_CONDITION!r} condition; run it too")
    nominal = by_name[TARGET_CONDITION]
    out: dict[str, Any] = {}
    for k, (lo, hi) in WALKER_TARGETS[gait].items():
        v = nominal["figures"][k]
        out[k] = {"value": v, "low": lo, "high": hi, "met": bool(lo <= v <= hi)}
    o = payload["overall"]
    out["success"] = {"value": o["success"], "low": WALKER_SUCCESS_TARGET, "high": 1.0,
                      "met": bool(o["success"] >= WALKER_SUCCESS_TARGET)}
    out["nominal_walked"] = {"value": nominal["walked"], "low": nominal["runs"], "high": nominal["runs"],
                             "met": nominal["walked"] == nominal["runs"]}
    return out


# ---------------------------------------------------------------- the search subset
#: The small, seeded subset of the conditions a walker search scores (the physics stage's
#: ``--walk-objective robust``): the nominal walk, a grippier floor (where the shipped straight
#: walker shuffles), a sagittal push (where it falls) and a weaker servo. Its seeds start at
#: :data:`SEARCH_BASE_SEED`, away from the benchmark's, so a walker is not chosen on the runs it is
#: then measured on.
SEARCH_CONDITIONS: tuple[str, ...] = ("nominal", "friction_x1.5", "push_10N_sagittal", "kp_-20%")
SEARCH_SEEDS: int = 1
SEARCH_BASE_SEED: int = 25_000
#: Gait cycles per search run (after stand and transition): two pushes in a push condition.
SEARCH_CYCLES: int = 5
#: Cost of a fallen search run, and the most its shortened walk adds (times the share of the walk
#: it missed): a fall outweighs the gait-quality cost of the shipped walkers' nominal walks.
FALL_COST: float = 20.0


#: The targets that say the gait makes its progress (straight: forward per cycle; circular: the turn
#: per step and the path made good per cycle). The search treats them as constraints: missing one
#: by a share ``s`` of its band's edge costs ``s`` times the most every target together can cost, so
#: a walker that stops walking can never buy its way out with low drift, slip or saturation.
PROGRESS_TARGETS: dict[str, tuple[str, ...]] = {"straight": ("forward_per_cycle",),
                                                 "circular": ("yaw_per_step", "cycle_chord_per_cycle")}


def progress_shortfall(figures: dict[str, Any], gait: str) -> float:
    """Mean over the gait's :data:`PROGRESS_TARGETS` of how far the walk falls short of the band's
    edge nearer zero, as a share of that edge (0: progress enough, 1: none or backwards)."""
    out = []
    for k in PROGRESS_TARGETS[gait]:
        lo, hi = WALKER_TARGETS[gait][k]
        edge = lo if lo > 0 else hi
        v = float(figures[k])
        out.append(1.0 if not math.isfinite(v) else min(max((edge - v) / edge, 0.0), 1.0))
    return float(np.mean(out))


#: The search term beside the walker targets' (:func:`search_terms`): progress and falls.
WALK_TERM: str = "walk"


def search_terms(payload: dict[str, Any], n_cycles: int | None = None,
                 conditions: Sequence[str] | None = None) -> dict[str, float]:
    """One walker's cost on a (search) payload of :func:`run_population`, term by term: per walker
    target, the mean over the runs of its :func:`target_distances`; and :data:`WALK_TERM`, the mean of
    the progress constraint (:func:`progress_shortfall` times the most the targets can cost) plus
    :data:`FALL_COST` for a fall and ``FALL_COST`` times the share of the walk it missed. A diverged
    run costs the most a run can (every target capped, no progress, fallen at the start).
    ``conditions``: only the runs of these conditions (default all)."""
    from nao_cpg_env.envs.evaluation import TRANSITION_TIME
    from nao_cpg_env.paper import GAIT_PERIOD

    s = payload["settings"]
    gait, cycles = s["gait"], int(n_cycles or s["n_cycles"])
    walk_time = TRANSITION_TIME + cycles * GAIT_PERIOD
    most = len(WALKER_TARGETS[gait]) * TARGET_COST_CAP
    diverged = {**{k: TARGET_COST_CAP for k in WALKER_TARGETS[gait]}, WALK_TERM: most + 2 * FALL_COST}
    runs = payload["runs"]
    if conditions is not None:
        runs = [r for r in runs if r["condition"] in set(conditions)]
        if not runs:
            raise ValueError(f"the payload has no run of the condition(s) {', '.join(conditions)}")
    rows = []
    for r in runs:
        if r["outcome"] == "diverged":
            rows.append(diverged)
            continue
        f = r["figures"]
        missed = 1.0 - min(max(f["time_walked"] / walk_time, 0.0), 1.0)
        rows.append({**target_distances(f, gait), WALK_TERM: most * progress_shortfall(f, gait)
                     + FALL_COST * (r["outcome"] == "fell") + FALL_COST * missed})
    rows = rows or [diverged]
    return {k: float(np.mean([row[k] for row in rows])) for k in diverged}


def search_cost(payload: dict[str, Any], n_cycles: int | None = None) -> float:
    """One walker's cost on a (search) payload: the sum of its :func:`search_terms` (the mean over its
    runs of the run's :func:`gait_quality_cost`, the progress constraint and the fall cost)."""
    return float(sum(search_terms(payload, n_cycles).values()))


def worst_search_cost(gait: str) -> float:
    """The most :func:`search_cost` can be: a diverged run's (every target capped, no progress, fallen)."""
    return float(2 * len(WALKER_TARGETS[gait]) * TARGET_COST_CAP + 2 * FALL_COST)


def improving_cost(terms: dict[str, float], reference: dict[str, float], tolerance: float = 0.0,
                   cost: float | None = None, ceiling: float | None = None) -> float:
    """The cost of a search that may only improve on a reference walker, term by term (e.g. the
    :func:`search_terms` of both): ``cost`` (default the sum of ``terms``) where no term exceeds the
    reference's by more than ``tolerance`` (in the targets' scale units, e.g. 0.05 = 0.75 mm of
    clearance or 0.1 mm/cycle of slip); otherwise ``ceiling`` plus the total excess beyond the
    tolerance. ``ceiling``, the most a candidate within the tolerance can cost, defaults to the
    reference's sum plus the tolerance per term. So a candidate behind the reference on any term
    ranks behind every candidate that is not, and among those the less behind ranks first (the
    feasibility rule of constrained evolutionary search, Deb 2000)."""
    if set(terms) != set(reference):
        raise ValueError(f"the reference's terms {sorted(reference)} are not the candidate's {sorted(terms)}")
    if not (math.isfinite(tolerance) and tolerance >= 0.0):
        raise ValueError(f"the tolerance must be a finite number >= 0, got {tolerance}")
    excess = sum(max(terms[k] - reference[k] - tolerance, 0.0) for k in terms)
    if ceiling is None:
        ceiling = sum(reference.values()) + tolerance * len(terms)
    if excess > 0.0 or not math.isfinite(excess):
        return float(ceiling + excess)
    return float(sum(terms.values()) if cost is None else cost)


# ---------------------------------------------------------------- reports
def table_markdown(payload: dict[str, Any]) -> str:
    """One markdown table: per condition, success with its interval, counts and the main gait figures."""
    s = payload["settings"]
    head = ["condition", "success [95 % CI]", "walked/fell/diverged", "path m/cycle", "rad/step", "drift/m",
            "clearance L/R mm", "slip L/R mm/cycle", "CoT", "sat. max"]
    lines = [f"Robustness v{payload['version']}, {s['gait']} gait, {s['n_cycles']} cycles, {s['seeds']} seeds per "
             f"condition (from {s['base_seed']}); Wilson {100 * s['confidence']:g} % intervals; figures: medians.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    if "feedback" in payload:  # a closed-loop controller: say which
        fb = payload["feedback"]
        lines.insert(1, "Feedback controller (closed loop): " + ", ".join(fb["kinds"]) + "; gains " + ", ".join(
            f"{k} {v:.3g}" for k, v in fb["gains"].items()) + ".")
    for c in payload["conditions"]:
        f = c["figures"]
        lines.append("| " + " | ".join([
            c["condition"], f"{c['success']:.2f} [{c['success_low']:.2f}, {c['success_high']:.2f}]",
            f"{c['walked']}/{c['fell']}/{c['diverged']}", f"{f['path_per_cycle']:.3f}", f"{f['yaw_per_step']:.3f}",
            f"{f['lateral_drift_per_metre']:.2f}", f"{f['clearance_min_mm_left']:.1f}/{f['clearance_min_mm_right']:.1f}",
            f"{f['slip_mm_per_cycle_left']:.1f}/{f['slip_mm_per_cycle_right']:.1f}", f"{f['cost_of_transport']:.2f}",
            f"{f['torque_saturation_max']:.3f}"]) + " |")
    o = payload["overall"]
    lines += ["", f"All conditions: {o['walked']}/{o['walked'] + o['fell']} walked "
                  f"({o['success']:.2f} [{o['success_low']:.2f}, {o['success_high']:.2f}]), {o['diverged']} diverged."]
    if "walker_targets" in payload:
        lines += ["", "Walker targets (nominal medians; success over the set): " + ", ".join(
            f"{k} {t['value']:.3g} {'ok' if t['met'] else 'MISSED'}" for k, t in payload["walker_targets"].items())]
    return "\n".join(lines) + "\n"


def plot_success(payload: dict[str, Any], path: str | Path) -> Path:
    """Bar chart of the success share per condition with its interval, to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conds = payload["conditions"]
    x = np.arange(len(conds))
    succ = np.array([c["success"] for c in conds], dtype=float)
    low = np.array([c["success_low"] for c in conds], dtype=float)
    high = np.array([c["success_high"] for c in conds], dtype=float)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.4 * len(conds) + 2), 4.0))
    ax.bar(x, np.nan_to_num(succ), color="tab:blue", alpha=0.8)
    below, above = np.clip(np.nan_to_num(succ - low), 0, None), np.clip(np.nan_to_num(high - succ), 0, None)
    ax.errorbar(x, np.nan_to_num(succ), yerr=[below, above], fmt="none",
                ecolor="k", capsize=3)
    for i, c in enumerate(conds):
        if c["diverged"]:
            ax.text(i, 0.02, f"{c['diverged']} div.", rotation=90, ha="center", va="bottom", fontsize=7, color="tab:red")
    ax.axhline(0.8, color="tab:orange", lw=0.8, ls="--")
    ax.axhline(0.95, color="tab:green", lw=0.8, ls="--")
    ax.set_xticks(x, [c["condition"] for c in conds], rotation=60, ha="right", fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success (no fall)")
    s = payload["settings"]
    ax.set_title(f"robustness v{payload['version']}: {s['gait']}, {s['n_cycles']} cycles, {s['seeds']} seeds, "
                 f"{100 * s['confidence']:g} % Wilson", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
