"""Batched open-loop MuJoCo rollouts from the stand pose, with fall detection and early stop.

The physics stage of the pipeline: joint-target (``ctrl``) sequences in, torso
trajectories and actuator power out. Simulations run on a
:class:`mujoco.batch.Batch` thread pool in time chunks; after each chunk the
simulations that fell (torso too low or tilted, see :mod:`.walking`) or whose
physics diverged (a MuJoCo warning, a MuJoCo error or a non-finite state) stop
stepping. MuJoCo's batch keeps each simulation's full integration state
(warm-start included) between chunks, so results are bit-identical to one
uninterrupted ``mj_step`` loop per simulation, whatever the chunk size, the
number of simulations per call and the number of threads.

A model with the gait probes (:func:`add_gait_probes`: frame sensors on the foot
boxes and soles, a foot-foot contact sensor) also records, per step, the
channels the gait-quality figures need (:class:`FootChannels`), and tallies the
actuator figures (:class:`~nao_cpg_env.envs.walking.ActuatorTally`) over the
walking window, so nothing per joint and per step is kept.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Protocol, TypeVar

import mujoco
import numba
import numpy as np
from mujoco.batch import Batch, SimulationError
from numba import njit
from numpy.typing import NDArray

from nao_cpg_env import robot
from nao_cpg_env.envs.walking import MAX_TORSO_TILT, MIN_TORSO_HEIGHT, ActuatorTally, fall_indices, quat_tilt, yaw_of
from nao_cpg_env.targets import velocity_limits

T = TypeVar("T")
R = TypeVar("R")

#: Physics steps simulated between two fall checks.
CHUNK_STEPS: int = 250

#: ``pushes(ids, start, stop)`` -> force on the torso, N, ``(len(ids), stop-start, 3)``.
PushFn = Callable[[NDArray[np.intp], int, int], NDArray[np.float64]]
#: ``controls(ids, start, stop)`` -> ctrl of simulations ``ids`` for physics steps ``start..stop-1``, ``(len(ids), stop-start, nu)``.
ControlFn = Callable[[NDArray[np.intp], int, int], NDArray[np.float64]]


#: Sensors :func:`add_gait_probes` adds (measurement only: they do not change the physics).
FEET_TOUCH_SENSOR: str = "probe_feet_touch"
FOOT_GEOMS: tuple[str, str] = (robot.L_FOOT_GEOM, robot.R_FOOT_GEOM)
SOLE_SITES: tuple[str, str] = (robot.L_SOLE_SITE, robot.R_SOLE_SITE)


def add_gait_probes(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """Add to a NAO model spec the sensors the gait figures read: pose of each foot box, position
    of each sole site, and whether the two foot boxes touch. Returns ``spec``."""
    touch = spec.add_sensor(name=FEET_TOUCH_SENSOR, type=mujoco.mjtSensor.mjSENS_CONTACT,
                            objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=FOOT_GEOMS[0],
                            reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=FOOT_GEOMS[1])
    touch.intprm[0], touch.intprm[1], touch.intprm[2] = 1, 0, 1  # data "found", no reduction, one slot
    for geom in FOOT_GEOMS:
        spec.add_sensor(name=f"probe_{geom}_pos", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=geom)
        spec.add_sensor(name=f"probe_{geom}_quat", type=mujoco.mjtSensor.mjSENS_FRAMEQUAT, objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=geom)
    for site in SOLE_SITES:
        spec.add_sensor(name=f"probe_{site}_pos", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=site)
    return spec


def probed_model() -> mujoco.MjModel:
    """The NAO model to simulate (:func:`nao_cpg_env.robot.simulation_spec`) with the gait probes."""
    return add_gait_probes(robot.simulation_spec()).compile()


@dataclass
class FootChannels:
    """Per-step foot records of a probed rollout, ``[left, right]`` on the foot axis."""

    #: Height of the lowest foot-box corner, m, ``(n, T, 2)``.
    low_z: NDArray[np.float64]
    #: Horizontal position of each sole site, m, ``(n, T, 2, 2)`` (foot, xy).
    sole_xy: NDArray[np.float64]
    #: Heading of each foot box, rad, ``(n, T, 2)``.
    yaw: NDArray[np.float64]
    #: Normal force read by each foot's four FSRs, N, ``(n, T, 2)``.
    force: NDArray[np.float64]
    #: 1 while the two foot boxes touch, else 0, ``(n, T)``.
    touch: NDArray[np.float64]

    def of(self, i: int, start: int, stop: int) -> "FootChannels":
        """Simulation ``i``'s samples ``start..stop-1``."""
        return FootChannels(*(getattr(self, f)[i, start:stop] for f in ("low_z", "sole_xy", "yaw", "force", "touch")))


class _Probes:
    """Sensor addresses and foot sizes of a probed model."""

    def __init__(self, model: mujoco.MjModel):
        adr = lambda name: int(model.sensor(name).adr[0])
        self.touch = adr(FEET_TOUCH_SENSOR)
        self.foot_pos = [adr(f"probe_{g}_pos") for g in FOOT_GEOMS]
        self.foot_quat = [adr(f"probe_{g}_quat") for g in FOOT_GEOMS]
        self.sole_pos = [adr(f"probe_{s}_pos") for s in SOLE_SITES]
        self.fsr = [[adr(n) for n in robot.FSR_NAMES[4 * k : 4 * k + 4]] for k in range(2)]
        self.half_size = [model.geom(g).size.copy() for g in FOOT_GEOMS]
        self._adr = np.array([[self.foot_pos[k], self.foot_quat[k], self.sole_pos[k], *self.fsr[k], self.touch] for k in range(2)],
                             dtype=np.intp)
        self._half = np.array(self.half_size, dtype=float)
        self.force_limit = np.abs(model.actuator_forcerange[:, 1]).copy()
        self.velocity_limit = velocity_limits([model.actuator(i).name for i in range(model.nu)])

    @staticmethod
    def of(model: mujoco.MjModel) -> "_Probes | None":
        try:
            model.sensor(FEET_TOUCH_SENSOR)
        except KeyError:
            return None
        return _Probes(model)

    def channels(self, sd: NDArray[np.float64]):
        """Foot channels of sensordata ``(n, t, nsensordata)``: ``(low_z, sole_xy, yaw, force, touch)``."""
        sd = np.ascontiguousarray(sd, dtype=float)
        lead = sd.shape[:-1]
        flat = sd.reshape(-1, sd.shape[-1])
        low, xy, yaw, force, touch = (np.empty((flat.shape[0],) + tail) for tail in ((2,), (2, 2), (2,), (2,), ()))
        _foot_channels(flat, self._adr, self._half, low, xy, yaw, force, touch)
        return (low.reshape(lead + (2,)), xy.reshape(lead + (2, 2)), yaw.reshape(lead + (2,)), force.reshape(lead + (2,)),
                touch.reshape(lead))


@njit(cache=True, fastmath=False)
def _foot_channels(sd, adr, half, low, xy, yaw, force, touch):
    """:meth:`_Probes.channels` of rows ``sd (N, nsensordata)``; ``adr (2, 8)`` per foot: box position and
    quaternion, sole site, FSRs 1-4, and the feet-touch sensor."""
    for i in range(sd.shape[0]):
        for k in range(2):
            p, q = adr[k, 0], adr[k, 1]
            w, x, y, z = sd[i, q], sd[i, q + 1], sd[i, q + 2], sd[i, q + 3]
            r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)  # world-z row of R
            low[i, k] = sd[i, p + 2] - (abs(r20) * half[k, 0] + abs(r21) * half[k, 1] + abs(r22) * half[k, 2])
            xy[i, k, 0], xy[i, k, 1] = sd[i, adr[k, 2]], sd[i, adr[k, 2] + 1]
            yaw[i, k] = yaw_of(w, x, y, z)
            force[i, k] = ((sd[i, adr[k, 3]] + sd[i, adr[k, 4]]) + sd[i, adr[k, 5]]) + sd[i, adr[k, 6]]
        touch[i] = 1.0 if sd[i, adr[0, 7]] > 0 else 0.0


class FootSampler:
    """The :class:`FootChannels` of one ``MjData`` now, read from its kinematics and contacts (any NAO
    model, probes or not): for step-by-step loops such as ``NaoCPGResidual-v0``'s walks."""

    def __init__(self, model: mujoco.MjModel):
        self.geoms = [model.geom(g).id for g in FOOT_GEOMS]
        self.sites = [model.site(s).id for s in SOLE_SITES]
        self.half_size = [model.geom(g).size.copy() for g in self.geoms]
        self._half = np.array(self.half_size)
        self._fsr = np.array([[int(model.sensor(n).adr[0]) for n in robot.FSR_NAMES[4 * k : 4 * k + 4]] for k in range(2)])
        self._pair = np.sort(np.array(self.geoms))

    def __call__(self, data: mujoco.MjData) -> tuple:
        """``(low_z (2,), sole_xy (2, 2), yaw (2,), force (2,), touch)`` of ``data``."""
        r = data.geom_xmat[self.geoms].reshape(2, 3, 3)
        low = data.geom_xpos[self.geoms, 2] - np.sum(np.abs(r[:, 2]) * self._half, axis=-1)
        yaw = np.arctan2(r[:, 1, 0], r[:, 0, 0])
        xy = data.site_xpos[self.sites, :2].copy()
        force = data.sensordata[self._fsr].sum(axis=-1)
        pairs = data.contact.geom[: data.ncon]
        touch = float(np.all(np.sort(pairs, axis=-1) == self._pair, axis=-1).any()) if data.ncon else 0.0
        return low, xy, yaw, force, touch


class Stepper(Protocol):
    """Closed loop: steps simulations itself, reading their state as it goes
    (:class:`nao_cpg_env.envs.closed_loop.ControllerStepper`)."""

    def advance(self, batch: Batch, ids: NDArray[np.intp], start: int, stop: int, record: tuple[str, ...],
                out: dict[str, NDArray[np.float64]], control: NDArray[np.float64] | None = None,
                control_spec: int = int(mujoco.mjtState.mjSTATE_CTRL)) -> NDArray[np.bool_]:
        """Step ``ids`` over steps ``start..stop-1`` recording into ``out``; returns which raised a MuJoCo error
        (its message in ``errors``, by simulation). ``control``: the chunk's full ``control_spec`` inputs
        (pushes), whose first ``nu`` columns the stepper fills with its ctrl."""

    errors: dict[int, str]


@dataclass
class RolloutTrajectories:
    """Per-simulation records of a batched rollout, one sample after every physics step.

    Samples after a simulation stopped (fall or failure) repeat its last sample.
    """

    #: Root (torso) position, ``(n, T, 3)``.
    position: NDArray[np.float64]
    #: Root orientation quaternion ``(w, x, y, z)``, ``(n, T, 4)``.
    quat: NDArray[np.float64]
    #: Summed absolute actuator power ``sum |force * velocity|``, W, ``(n, T)``.
    power: NDArray[np.float64]
    #: Index of the first fallen sample, ``-1`` if the simulation never fell, ``(n,)``.
    fall_step: NDArray[np.intp]
    #: Whether the physics diverged (MuJoCo warning or error, non-finite state), ``(n,)``.
    failed: NDArray[np.bool_]
    #: MuJoCo's message for each failed simulation ('' otherwise).
    failure: list[str]
    #: Physics step, seconds.
    dt: float
    #: ``mjSTATE_INTEGRATION`` state of each simulation where it stopped, ``(n, nstate)``.
    final_state: NDArray[np.float64]
    #: Foot records (probed models only, else ``None``).
    feet: FootChannels | None = None
    #: Actuator figures over the walking window (probed models only, else ``None``).
    actuators: ActuatorTally | None = None


def side_by_side(work: Callable[[T], R], items: Sequence[T], workers: int) -> list[R]:
    """``[work(item) for item in items]``, run on ``min(workers, len(items))`` threads in the order given,
    each thread's numba kernels serial (``numba.set_num_threads`` is thread-local), so that one item's
    Python overlaps another's physics (MuJoCo's batch releases the GIL); an error stops the items not
    yet started and is raised."""
    def alone(item: T) -> R:
        numba.set_num_threads(1)
        return work(item)

    with ThreadPoolExecutor(max_workers=max(1, min(int(workers), len(items)))) as pool:
        futures = [pool.submit(alone, item) for item in items]
        try:
            return [f.result() for f in futures]
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def concatenate_trajectories(parts: list[RolloutTrajectories]) -> RolloutTrajectories:
    """The records of several rollouts of one model and length, their simulations one after the other."""
    first = parts[0]
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])
    feet = None if first.feet is None else FootChannels(*(np.concatenate([getattr(p.feet, f) for p in parts])
                                                         for f in ("low_z", "sole_xy", "yaw", "force", "touch")))
    tally = None
    if first.actuators is not None:
        a = first.actuators
        tally = ActuatorTally(sum(p.actuators.samples.size for p in parts), a.force_limit.size, a.force_limit,
                              a.velocity_limit, a.dt)
        for name in ("samples", "saturated", "peak_speed", "positive_work"):
            setattr(tally, name, np.concatenate([getattr(p.actuators, name) for p in parts]))
    return RolloutTrajectories(cat("position"), cat("quat"), cat("power"), cat("fall_step"), cat("failed"),
                               [f for p in parts for f in p.failure], first.dt, cat("final_state"), feet, tally)


def push_control(model: mujoco.MjModel) -> tuple[int, int, slice]:
    """``(control_spec, its width, the torso force's columns)`` of rollout inputs that carry a push: the ctrl
    in the first ``nu`` columns, then every body's applied wrench (the torso's force where the slice says)."""
    spec = int(mujoco.mjtState.mjSTATE_CTRL) | int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)
    torso = model.body(robot.TORSO_BODY).id
    return spec, mujoco.mj_stateSize(model, spec), slice(model.nu + 6 * torso, model.nu + 6 * torso + 3)


def root_qpos_address(model: mujoco.MjModel) -> int:
    """``qpos`` address of the model's free (root) joint; ``ValueError`` if it has none."""
    free = np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
    if free.size == 0:
        raise ValueError("the model has no free joint: a walking robot needs a floating base")
    return int(model.jnt_qposadr[free[0]])


def simulate(
    model: mujoco.MjModel,
    keyframe: int,
    controls: ControlFn | Stepper,
    n_sims: int,
    n_steps: int,
    *,
    workers: int = 1,
    chunk_steps: int = CHUNK_STEPS,
    stop_on_fall: bool = True,
    min_height: float = MIN_TORSO_HEIGHT,
    max_tilt: float = MAX_TORSO_TILT,
    window_start: int = 0,
    batch: Batch | None = None,
    pushes: "PushFn | None" = None,
    initial_qpos: NDArray[np.float64] | None = None,
) -> RolloutTrajectories:
    """Roll ``n_sims`` simulations out from ``keyframe`` for ``n_steps`` physics steps.

    ``controls`` gives each chunk's ctrl, or is a :class:`Stepper` that steps the chunk
    itself (a closed-loop controller). ``workers`` threads (the calling one
    included) share the simulations. With ``stop_on_fall`` a simulation stops at
    the end of the chunk in which it fell; the records up to its fall are the
    same either way. ``window_start``: first step the actuator tally counts (a
    probed model's; it ends at the fall). ``batch``: a prepared
    :class:`mujoco.batch.Batch` of ``n_sims`` simulations of ``model`` (per-simulation
    model fields set, e.g. by the robustness conditions) instead of a fresh one.
    ``pushes(ids, start, stop)``: the torso's applied force ``(len(ids), stop-start, 3)``, N.
    ``initial_qpos`` ``(n_sims, nq)``: start from these positions instead of the keyframe's (zero velocity).
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if n_sims < 1 or n_steps < 1:
        raise ValueError(f"need at least one simulation and one step, got n_sims={n_sims}, n_steps={n_steps}")
    if chunk_steps < 1:
        raise ValueError(f"chunk_steps must be >= 1, got {chunk_steps}")
    adr = root_qpos_address(model)
    if batch is None:
        batch = Batch(model, nsim=n_sims, nthread=min(workers, n_sims))
    elif batch.nsim != n_sims:
        raise ValueError(f"the batch holds {batch.nsim} simulations, expected {n_sims}")
    batch.reset(keyframe=keyframe)
    if initial_qpos is not None:
        if np.shape(initial_qpos) != (n_sims, model.nq):
            raise ValueError(f"initial_qpos must be ({n_sims}, {model.nq}), got {np.shape(initial_qpos)}")
        batch.bind("qpos")[:] = initial_qpos
        batch.forward()
    probes = _Probes.of(model)
    feet = tally = None
    if probes is not None:
        feet = FootChannels(np.empty((n_sims, n_steps, 2)), np.empty((n_sims, n_steps, 2, 2)), np.empty((n_sims, n_steps, 2)),
                            np.empty((n_sims, n_steps, 2)), np.empty((n_sims, n_steps)))
        tally = ActuatorTally(n_sims, model.nu, probes.force_limit, probes.velocity_limit, float(model.opt.timestep))
    record = ("qpos", "actuator_force", "actuator_velocity") + (("sensordata",) if probes is not None else ())
    ctrl_size = model.nu
    spec_ctrl, n_control, xfrc_slice = push_control(model) if pushes is not None else \
        (int(mujoco.mjtState.mjSTATE_CTRL), ctrl_size, None)
    position = np.empty((n_sims, n_steps, 3))
    quat = np.empty((n_sims, n_steps, 4))
    power = np.empty((n_sims, n_steps))
    fall_step = np.full(n_sims, -1, dtype=np.intp)
    failed = np.zeros(n_sims, dtype=bool)
    failure = [""] * n_sims
    active = np.arange(n_sims, dtype=np.intp)
    warnings_before = batch.warning[:, :, 1].sum(axis=1).copy()
    start = 0
    while start < n_steps and active.size:
        stop = min(start + chunk_steps, n_steps)
        stepper = getattr(controls, "advance", None)
        if stepper is None:
            ctrl = np.asarray(controls(active, start, stop), dtype=np.float64)
            expected = (active.size, stop - start, model.nu)
            if ctrl.shape != expected:
                raise ValueError(f"controls returned shape {ctrl.shape}, expected {expected}")
        n_active, n_chunk = active.size, stop - start
        rec = {
            "qpos": np.empty((n_active, n_chunk, model.nq)),
            "actuator_force": np.empty((n_active, n_chunk, model.nu)),
            "actuator_velocity": np.empty((n_active, n_chunk, model.nu)),
        }
        if probes is not None:
            rec["sensordata"] = np.empty((n_active, n_chunk, model.nsensordata))
        if pushes is not None:
            full = np.zeros((n_active, n_chunk, n_control))
            if stepper is None:
                full[..., :ctrl_size] = ctrl
            full[..., xfrc_slice] = pushes(active, start, stop)
            ctrl = full
        raised = np.zeros(n_active, dtype=bool)
        try:
            if stepper is None:
                batch.rollout(n_chunk, ctrl, control_spec=spec_ctrl, record=record, ids=active, out=rec)
            else:
                raised = stepper(batch, active, start, stop, record, rec,
                                 control=full if pushes is not None else None, control_spec=spec_ctrl)
        except SimulationError as err:
            # the simulations in err.ids kept their state; the others ran to completion
            raised = np.isin(active, err.ids)
        if raised.any():
            for i in active[raised]:
                message = controls.errors.get(int(i), "") if stepper is not None else batch.error(int(i))
                failure[i] = f"MuJoCo error: {message}"
            for arr in rec.values():
                arr[raised] = np.nan
        qpos = rec["qpos"]
        position[active, start:stop] = qpos[:, :, adr : adr + 3]
        quat[active, start:stop] = qpos[:, :, adr + 3 : adr + 7]
        power[active, start:stop] = np.sum(np.abs(rec["actuator_force"] * rec["actuator_velocity"]), axis=-1)
        if probes is not None:
            for arr, value in zip((feet.low_z, feet.sole_xy, feet.yaw, feet.force, feet.touch), probes.channels(rec["sensordata"])):
                arr[active, start:stop] = value
        warnings_now = batch.warning[:, :, 1].sum(axis=1)
        finite = np.all(np.isfinite(qpos), axis=(1, 2))
        # elementwise: the same as one simulation at a time
        falls_at = fall_indices(qpos[:, :, adr + 2], quat_tilt(qpos[:, :, adr + 3 : adr + 7]),
                                min_height=min_height, max_tilt=max_tilt)
        still = np.ones(active.size, dtype=bool)
        for j, i in enumerate(active):
            if raised[j] or warnings_now[i] > warnings_before[i] or not finite[j]:
                failed[i] = True
                failure[i] = failure[i] or "MuJoCo warning: unstable simulation (NaN/Inf/huge value or full contact buffer)"
                still[j] = False
                continue
            if fall_step[i] < 0:
                k = int(falls_at[j])
                if k >= 0:
                    fall_step[i] = start + k
                    if stop_on_fall:
                        still[j] = False
        if tally is not None:
            steps = np.arange(start, stop)
            last = np.where(fall_step[active] >= 0, fall_step[active], n_steps)
            valid = (steps[None, :] >= window_start) & (steps[None, :] <= last[:, None]) & ~raised[:, None]
            tally.add(active, rec["actuator_force"], rec["actuator_velocity"], valid)
        stopped = active[~still]
        if stopped.size and stop < n_steps:
            _repeat_last(position, quat, power, stopped, stop, n_steps)
            if feet is not None:
                for arr in (feet.low_z, feet.sole_xy, feet.yaw, feet.force, feet.touch):
                    arr[stopped, stop:n_steps] = arr[stopped, stop - 1 : stop]
        active = active[still]
        start = stop
    return RolloutTrajectories(position, quat, power, fall_step, failed, failure, float(model.opt.timestep), batch.state.copy(),
                               feet, tally)


def _repeat_last(position, quat, power, ids, start: int, n_steps: int) -> None:
    """Fill the samples from ``start`` on of stopped simulations with their last one."""
    for arr in (position, quat, power):
        arr[ids, start:n_steps] = arr[ids, start - 1 : start]
