"""A controller stepped inside the batched physics: sensors in, leg targets out, every control period.

:class:`ControllerStepper` advances the simulations of a :class:`mujoco.batch.Batch`
(through :func:`nao_cpg_env.envs.rollout.simulate`) one control period at a time. At the
start of each period it reads every simulation's sensors (:func:`read_sensors`, as NAOqi
names them: leg joint angles, the 8 FSRs, the torso gyrometer and AngleX/AngleY), passes
them through a :class:`SensorModel` (noise, a one-cycle delay), steps the controller once
for the whole population and turns its leg targets into ``ctrl``. Within the period the
ctrl moves linearly from the previous command to the new one, reaching it at the period's
end (a timed command, as NAO's DCM interpolates), and the evaluator's start schedule is
applied per physics step: the stand pose while settling, then the half-cosine blend.

Timing: command ``j`` is computed at physics step ``walk_start - n_sub + j n_sub`` and
reached at ``walk_start + j n_sub`` (``n_sub`` physics steps per period). The sensors of
command ``j`` are MuJoCo's sensor stage of the period's last physics step before it (the
state one physics step before the period ends: ``mj_step`` computes sensors before it
integrates), with the torso angles from that same state.

With ``control_period`` equal to the CPG step, the per-step weights are the evaluator's
own arrays, so the open-loop CPG through this path gives the evaluator's ctrl bit for bit
(``tests/test_closed_loop.py``; throughput: ``docs/feedback.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from mujoco.batch import Batch, SimulationError
from numba import njit
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env import robot
from nao_cpg_env.controllers import Controller, Sensors
from nao_cpg_env.envs.evaluation import GenomeWalkEvaluator
from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.targets import limit_target_steps


@dataclass(frozen=True)
class SensorModel:
    """What the controller sees of the simulator's sensors.

    Gaussian noise (standard deviations, SI units: rad, N, rad/s, rad) is drawn per
    reading from ``seed``, the simulation's key and the tick (:func:`keyed_normals`: a simulation's
    noise does not depend on which simulations share its batch); ``delay_ticks`` control periods of delay (0: this period's
    reading, 1: the previous period's, as on a robot whose sensor read and command
    write fall in different DCM cycles). The defaults are ideal sensors. The simulator-only
    channels (joint velocities, the torso quaternion) are delayed but get no noise.
    """

    joint_noise: float = 0.0
    fsr_noise: float = 0.0
    gyro_noise: float = 0.0
    angle_noise: float = 0.0
    delay_ticks: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("joint_noise", "fsr_noise", "gyro_noise", "angle_noise"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"SensorModel.{name} must be a finite standard deviation >= 0, got {value!r}")
        if int(self.delay_ticks) != self.delay_ticks or self.delay_ticks < 0:
            raise ValueError(f"SensorModel.delay_ticks must be an integer >= 0, got {self.delay_ticks!r}")

    @property
    def ideal(self) -> bool:
        return self.delay_ticks == 0 and not any((self.joint_noise, self.fsr_noise, self.gyro_noise, self.angle_noise))


IDEAL_SENSORS = SensorModel()
#: A NAO-like setting: joint encoders 0.1 deg, FSR 0.5 N, gyro 0.01 rad/s, torso angles 0.5 deg, one cycle
#: late (plausible values, not measured NAO noise figures; see docs/feedback.md).
NAO_LIKE_SENSORS = SensorModel(joint_noise=float(np.deg2rad(0.1)), fsr_noise=0.5, gyro_noise=0.01,
                               angle_noise=float(np.deg2rad(0.5)), delay_ticks=1, seed=0)
#: The sensor settings a command can name.
SENSOR_SETTINGS: dict[str, SensorModel] = {"ideal": IDEAL_SENSORS, "nao-like": NAO_LIKE_SENSORS}


#: Where each noisy channel's draws start in a simulation's stream of one tick (joints, FSRs, gyro, angles).
_NOISE_CHANNELS: tuple[int, ...] = (0, 12, 20, 23)


def keyed_normals(seed: int, keys: ArrayLike, tick: int, first_channel: int, width: int) -> NDArray[np.float64]:
    """Standard normal draws ``(len(keys), width)``: entry ``(i, j)`` is a function of ``seed``, ``keys[i]``,
    ``tick`` and channel ``first_channel + j`` only (a counter-based generator: SplitMix64 hashes, Box-Muller),
    so a simulation keyed ``k`` gets the same noise whatever else is in its batch."""
    k = np.ascontiguousarray(np.asarray(keys, dtype=np.int64).reshape(-1))
    out = np.empty((k.size, int(width)))
    _keyed_normals(np.uint64(int(seed) % 2**64), k.view(np.uint64), np.uint64(int(tick) % 2**64), int(first_channel), out)
    return out


@njit(cache=True)
def _splitmix(x):
    z = x + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True, fastmath=False)
def _keyed_normals(seed, keys, tick, first_channel, out):
    scale = 1.0 / 9007199254740992.0  # 2**-53
    for i in range(out.shape[0]):
        base = _splitmix(_splitmix(seed) ^ keys[i])
        base = _splitmix(base ^ tick)
        for j in range(out.shape[1]):
            h = _splitmix(base ^ np.uint64(2 * (first_channel + j)))
            g = _splitmix(h ^ np.uint64(1))
            u1 = (float(h >> np.uint64(11)) + 0.5) * scale  # in (0, 1)
            u2 = float(g >> np.uint64(11)) * scale
            out[i, j] = math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def torso_angles(quat: NDArray[np.float64]) -> NDArray[np.float64]:
    """AngleX (roll) and AngleY (pitch, forward lean positive) of root quaternions ``(..., 4)`` (w, x, y, z),
    the Z-Y-X Euler angles NAOqi's inertial unit reports, ``(..., 2)``."""
    q = np.ascontiguousarray(quat, dtype=float)
    out = np.empty(q.shape[:-1] + (2,))
    _torso_angles_rows(q.reshape(-1, 4), out.reshape(-1, 2))
    return out


@njit(cache=True, fastmath=False)
def _torso_angles_rows(quat, out):
    for i in range(quat.shape[0]):
        w, x, y, z = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        out[i, 0] = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        s = 2.0 * (w * y - z * x)
        out[i, 1] = math.asin(1.0 if s > 1.0 else -1.0 if s < -1.0 else s)  # NaN stays NaN


class SensorLayout:
    """Where the controller's sensors sit in a NAO model's ``sensordata`` and ``qpos``."""

    def __init__(self, model: mujoco.MjModel):
        adr = lambda name: int(model.sensor(name).adr[0])
        self.joints = np.array([adr(f"{j}_pos") for j in LEG_JOINTS], dtype=np.intp)
        self.joint_velocities = np.array([adr(f"{j}_vel") for j in LEG_JOINTS], dtype=np.intp)
        self.fsr = np.array([adr(n) for n in robot.FSR_NAMES], dtype=np.intp)
        g = adr(robot.IMU_SENSOR_NAMES[0])
        self.gyro = np.arange(g, g + 3, dtype=np.intp)
        free = np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
        if free.size == 0:
            raise ValueError("the model has no free joint: the torso angles need a floating base")
        self.quat = int(model.jnt_qposadr[free[0]]) + 3

    def read(self, sensordata: NDArray[np.float64], qpos: NDArray[np.float64],
             qpos_now: NDArray[np.float64] | None = None) -> tuple[NDArray[np.float64], ...]:
        """``(joint_angles, fsr, gyro, torso_angles, joint_velocities, torso_quaternion)`` of rows of
        ``sensordata (n, nsensordata)`` and ``qpos (n, nq)`` (the state the sensors were computed from);
        the quaternion is ``qpos_now``'s where given (the state after the step, as ``NaoCPGResidual-v0``
        observes it)."""
        quat = qpos[:, self.quat : self.quat + 4]
        now = quat if qpos_now is None else qpos_now[:, self.quat : self.quat + 4]
        return (sensordata[:, self.joints], sensordata[:, self.fsr], sensordata[:, self.gyro],
                torso_angles(quat), sensordata[:, self.joint_velocities], np.array(now, dtype=float))


def read_sensors(model: mujoco.MjModel, data: mujoco.MjData, time: float = 0.0) -> Sensors:
    """One simulation's :class:`~nao_cpg_env.controllers.Sensors` now (population of one)."""
    j, f, g, a, v, q = SensorLayout(model).read(data.sensordata[None, :], data.qpos[None, :])
    return Sensors(j, f, g, a, time, joint_velocities=v, torso_quaternion=q)


#: Ticks an open-loop controller is stepped ahead at once (at least; its commands are kept until read):
#: few CPG integrations per rollout, a bounded store (10 s at 10 ms).
OPEN_LOOP_LOOKAHEAD_TICKS: int = 1000
#: ``make_controller(genomes (n, n_genes))`` -> a controller of ``n`` rows.
ControllerFactory = Callable[[NDArray[np.float64]], Controller]


def evaluator_stepper(evaluator: GenomeWalkEvaluator, controller: Controller,
                      sensors: "SensorModel | None" = None, ctrl_delay_steps: ArrayLike | None = None,
                      noise_keys: ArrayLike | None = None) -> "ControllerStepper":
    """A :class:`ControllerStepper` of ``controller`` on ``evaluator``'s schedule (settle, blend, rate
    limit; with ``control_period == cpg_dt`` its interpolation weights are the evaluator's, so the
    open-loop CPG gives ``evaluate``'s ctrl exactly)."""
    for name in ("cpg_dt", "cpg_warmup"):
        mine, theirs = getattr(evaluator, name), getattr(controller, name, getattr(evaluator, name))
        if abs(theirs - mine) > 1e-12:
            raise ValueError(f"the controller's {name} is {theirs!r}, the evaluator's {mine!r}: make it with the same")
    sch = evaluator.control_schedule()
    schedule = None
    if abs(controller.control_period - evaluator.cpg_dt) < 1e-12:
        start = sch["walk_start_step"]
        key0 = int(round(sch["cpg_index"][start] + sch["cpg_weight"][start]))  # the CPG sample command 0 is
        schedule = (sch["cpg_index"] - key0, sch["cpg_weight"])
    return ControllerStepper(controller, evaluator.model, stand_ctrl=sch["stand_ctrl"], walk_start_step=sch["walk_start_step"],
                             blend=sch["blend"], sensors=IDEAL_SENSORS if sensors is None else sensors,
                             schedule=schedule, max_step=sch["max_step"], ctrl_delay_steps=ctrl_delay_steps,
                             noise_keys=noise_keys)


def evaluate_controllers(evaluator: GenomeWalkEvaluator, genomes: ArrayLike, make_controller: ControllerFactory,
                         workers: int = 1, sensors: "SensorModel | None" = None, share_open_loop: bool = True,
                         ) -> tuple[list[dict[str, Any]], NDArray[np.float64]]:
    """``evaluator.evaluate_with_states`` with ``make_controller(genomes of the simulated rows)`` stepped
    inside the physics every control period (``sensors``: a :class:`SensorModel`, default ideal).

    ``share_open_loop``: a controller that can (``adopt_outputs``, as
    :class:`~nao_cpg_env.controllers.OpenLoopCPG` and its feedback kinds) reads the CPG outputs the
    evaluator has integrated for the fit error instead of integrating them a second time (the same
    targets): an open-loop one all of them, a sensor-reading one its warm-up; ``False``: each integrates
    its own. A genome's sensor noise is keyed by its row in ``genomes``."""
    def stepper(rows: NDArray[np.float64], outputs: NDArray[np.float64], warm_state, ids: NDArray[np.intp]) -> ControllerStepper:
        controller = make_controller(rows)
        made = evaluator_stepper(evaluator, controller, sensors, noise_keys=ids)  # checks the controller's cpg_dt and warm-up
        if share_open_loop and hasattr(controller, "adopt_outputs") and not controller.warmed_up:
            controller.adopt_outputs(outputs, warm_state if controller.reads_sensors else None)
        return made

    return evaluator.evaluate_with_states(genomes, workers, stepper=stepper)


@njit(cache=True, fastmath=False)
def _blend_commands(cmds, lower, weight, blend, stand, out):
    """The ctrl of physics steps from commands ``cmds (n, m, nu)``, into ``out (n, L, nu)``: at step ``k``
    with ``blend[k] > 0``, ``(1 - a) stand + a ((1 - w) cmds[lower[k]] + w cmds[lower[k] + 1])`` (``a``, ``w``
    the step's blend and weight; the evaluator's arithmetic, operation for operation), else ``stand``."""
    for r in range(out.shape[0]):
        for k in range(out.shape[1]):
            a = blend[k]
            if a > 0:
                lo, w = lower[k], weight[k]
                for j in range(out.shape[2]):
                    cmd = (1.0 - w) * cmds[r, lo, j] + w * cmds[r, lo + 1, j]
                    out[r, k, j] = (1.0 - a) * stand[j] + a * cmd
            else:
                for j in range(out.shape[2]):
                    out[r, k, j] = stand[j]


class ControllerStepper:
    """Steps ``controller`` (population ``n_sims``) inside :func:`~nao_cpg_env.envs.rollout.simulate`.

    ``stand_ctrl (nu,)``: the ctrl while settling; ``walk_start_step``: the physics step at
    which command 0 is reached (the end of settling); ``blend (n_steps,)``: the start blend
    weight per physics step (0: stand ctrl, 1: the controller's).
    ``schedule``: optional ``(lower, weight)`` per physics step, the command index the
    step's ctrl starts from and its weight towards the next (default: linear within each
    period); the evaluator passes its own arrays so that the open-loop CPG is bit-identical.
    ``max_step (nu,)``: the rate limit of the ctrl per physics step
    (:func:`nao_cpg_env.targets.limit_target_steps`, from the stand ctrl on), or ``None``.
    ``ctrl_delay_steps (n_sims,)``: a control delay per simulation, in physics steps: the ctrl applied
    at step ``k`` is the one computed for ``k - d`` (the stand ctrl before the start), as the robustness
    benchmark's delay conditions delay an open-loop walk; the sensors are not delayed (that is the
    :class:`SensorModel`'s ``delay_ticks``).
    ``noise_keys (n_sims,)``: integers keying each simulation's sensor noise (:func:`keyed_normals`; default
    ``0 .. n_sims - 1``); simulations with the same key read the same noise.
    """

    def __init__(self, controller: Controller, model: mujoco.MjModel, *, stand_ctrl: NDArray[np.float64],
                 walk_start_step: int, blend: NDArray[np.float64], sensors: SensorModel = IDEAL_SENSORS,
                 schedule: tuple[NDArray[np.intp], NDArray[np.float64]] | None = None,
                 max_step: NDArray[np.float64] | None = None, ctrl_delay_steps: ArrayLike | None = None,
                 noise_keys: ArrayLike | None = None):
        dt = float(model.opt.timestep)
        ratio = controller.control_period / dt
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"control_period {controller.control_period!r} s is not a whole number of physics steps of {dt!r} s")
        self.controller = controller
        #: False for a controller that declares ``reads_sensors = False`` (open loop): it is stepped ahead.
        self.reads_sensors = bool(getattr(controller, "reads_sensors", True))
        self.n_sims = int(controller.n_population)
        self.n_sub = int(round(ratio))
        self.dt = dt
        self.nu = model.nu
        self.layout = SensorLayout(model)
        self.sensor_model = sensors
        self.stand_ctrl = np.asarray(stand_ctrl, dtype=float)
        self.walk_start_step = int(walk_start_step)
        self.blend = np.asarray(blend, dtype=float).reshape(-1)
        self.max_step = None if max_step is None else np.asarray(max_step, dtype=float)
        delay = np.zeros(self.n_sims, dtype=int) if ctrl_delay_steps is None else np.asarray(ctrl_delay_steps)
        if delay.shape != (self.n_sims,) or np.any(delay < 0) or not np.all(delay == np.round(delay)):
            raise ValueError(f"ctrl_delay_steps must be {self.n_sims} whole numbers of steps >= 0, got {ctrl_delay_steps!r}")
        self.ctrl_delay_steps = delay.astype(int)
        keys = np.arange(self.n_sims) if noise_keys is None else np.asarray(noise_keys)
        if keys.shape != (self.n_sims,) or not np.all(keys == np.round(keys)):
            raise ValueError(f"noise_keys must be {self.n_sims} integers, got {noise_keys!r}")
        self.noise_keys = keys.astype(np.int64)
        n_steps = self.blend.size
        k = np.arange(n_steps)
        #: The default schedule (linear within each period) can be grown past its end (:meth:`ensure_steps`).
        self.growable = schedule is None
        if schedule is None:
            lower, weight = self._linear_schedule(k)
        else:
            lower, weight = (np.asarray(a) for a in schedule)
            if lower.shape != (n_steps,) or weight.shape != (n_steps,):
                raise ValueError(f"schedule arrays must have shape ({n_steps},)")
        self.lower, self.weight = lower.astype(np.intp), weight.astype(float)
        # the physics step at which command j is computed
        self.first_tick_step = self.walk_start_step - self.n_sub
        active = self.blend > 0
        if np.any(active & ((k < self.first_tick_step + self.n_sub * (self.lower + 1)) | (self.lower < 0))):
            raise ValueError("the schedule reads a command before it is computed")
        self.reset()

    def _linear_schedule(self, k: NDArray[np.intp]) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        u = (k - self.walk_start_step) / self.n_sub
        lower = np.floor(u).astype(np.intp)
        return lower, u - lower

    @property
    def n_steps(self) -> int:
        """Physics steps the schedule covers."""
        return int(self.blend.size)

    def ensure_steps(self, n_steps: int) -> None:
        """Grow the default schedule to at least ``n_steps`` physics steps (the blend held at its last
        value, which must be 1: past the start); for an open-ended walk such as ``NaoCPGResidual-v0``'s."""
        if n_steps <= self.n_steps:
            return
        if not self.growable or self.blend[-1] != 1.0:
            raise ValueError(f"this schedule covers {self.n_steps} physics steps and cannot grow to {n_steps}")
        n = max(int(n_steps), 2 * self.n_steps)
        k = np.arange(self.n_steps, n)
        lower, weight = self._linear_schedule(k)
        self.blend = np.concatenate([self.blend, np.ones(k.size)])
        self.lower, self.weight = np.concatenate([self.lower, lower]), np.concatenate([self.weight, weight])

    def reset(self) -> None:
        self.controller.reset()
        self.commands: dict[int, NDArray[np.float64]] = {}  # command index -> ctrl (n_sims, nu)
        self.next_tick = 0
        self._reading: tuple | None = None  # per simulation: the sensors of the state one step before its current one
        self._prev_qpos: NDArray[np.float64] | None = None
        self._next_start = 0
        self.errors: dict[int, str] = {}  # simulation -> MuJoCo's error message
        self._last_ctrl = np.tile(self.stand_ctrl, (self.n_sims, 1))  # the rate limiter's state
        top = int(self.ctrl_delay_steps.max())
        self._delayed = np.tile(self.stand_ctrl, (self.n_sims, top, 1))  # each simulation's last `top` ctrl
        self.history: list[Sensors] = []
        self._pending: tuple[int, Sensors] | None = None  # (tick, the sensors it reads), drawn once
        self.ticks_run = 0
        self._begun = False
        self._parts: dict[tuple, dict[str, NDArray[np.float64]]] = {}

    def begin(self, batch: Batch) -> None:
        """Start at physics step 0 of ``batch`` (reset, its state as it is now): what :meth:`advance` does
        itself when asked for steps from 0; callers that read :meth:`next_sensors` first call it."""
        self.reset()
        if batch.nsim != self.n_sims:
            raise ValueError(f"the batch holds {batch.nsim} simulations, the controller {self.n_sims}")
        if self.reads_sensors:
            sd, qpos = batch.bind("sensordata"), batch.bind("qpos")
            batch.forward()  # the sensors of the start state (the state itself is not changed)
            self._prev_qpos = np.array(qpos, dtype=float)
            self._reading = tuple(np.array(a) for a in self.layout.read(np.array(sd, dtype=float), self._prev_qpos))
        self._begun = True

    @property
    def next_tick_step(self) -> int:
        """The physics step at which the next command is computed."""
        return self.first_tick_step + self.next_tick * self.n_sub

    def next_sensors(self) -> Sensors:
        """The sensors the next tick reads, as the controller will get them (noise and delay applied once;
        the tick gets the same object). Only between chunks that end at a tick's step."""
        if not self.reads_sensors or self._reading is None:
            raise ValueError("no sensor reading yet: call begin() (or advance from step 0) first")
        return self._sensors_for(self.next_tick)

    def _sensors_for(self, tick: int) -> Sensors:
        if self._pending is None or self._pending[0] != tick:
            self._pending = (tick, self._sensors(self._reading, tick))
        return self._pending[1]

    # ------------------------------------------------------------ sensors
    def _sensors(self, reading: tuple, tick: int) -> Sensors | None:
        joints, fsr, gyro, angles, velocities, quat = (np.array(a, dtype=float) for a in reading)
        m = self.sensor_model
        if not m.ideal:
            for arr, sd, first in zip((joints, fsr, gyro, angles), (m.joint_noise, m.fsr_noise, m.gyro_noise, m.angle_noise),
                                      _NOISE_CHANNELS):
                if sd > 0:
                    arr += sd * keyed_normals(m.seed, self.noise_keys, tick, first, arr.shape[1])
        now = Sensors(joints, fsr, gyro, angles, time=tick * self.controller.control_period,
                      joint_velocities=velocities, torso_quaternion=quat)
        self.history.append(now)
        if len(self.history) > m.delay_ticks + 1:
            self.history.pop(0)
        return self.history[0]

    def _tick(self, reading: tuple | None) -> None:
        """Step the controller once: command ``next_tick`` from ``reading`` (``None``: open loop)."""
        j = self.next_tick
        self._store(np.asarray(self.controller.step(None if reading is None else self._sensors_for(j)), dtype=float))

    def _store(self, targets: NDArray[np.float64]) -> None:
        """Keep ``targets (P, 12)`` as command ``next_tick``, in ctrl form."""
        j = self.next_tick
        if targets.shape != (self.n_sims, len(LEG_JOINTS)):
            raise ValueError(f"the controller returned targets of shape {targets.shape}, expected ({self.n_sims}, {len(LEG_JOINTS)})")
        bad = ~np.all(np.isfinite(targets), axis=1)
        if bad.any():
            c = robot.leg_targets_to_ctrl(np.where(bad[:, None], 0.0, targets))
            c[bad] = np.nan  # MuJoCo flags NaN ctrl as an unstable simulation: a failed rollout
        else:
            c = robot.leg_targets_to_ctrl(targets)
        self.commands[j] = c
        self.next_tick = j + 1
        self.ticks_run += 1

    def _ticks_ahead(self, n: int) -> None:
        """Commands of the next ``n`` ticks of an open-loop controller (``steps_ahead`` where it has one)."""
        ahead = getattr(self.controller, "steps_ahead", None)
        if ahead is None:
            for _ in range(n):
                self._tick(None)
            return
        targets = np.asarray(ahead(n), dtype=float)
        if targets.shape != (self.n_sims, n, len(LEG_JOINTS)):
            raise ValueError(f"steps_ahead({n}) returned shape {targets.shape}, expected ({self.n_sims}, {n}, {len(LEG_JOINTS)})")
        bad = ~np.all(np.isfinite(targets), axis=2)
        c = robot.leg_targets_to_ctrl(np.where(bad[..., None], 0.0, targets))
        c[bad] = np.nan
        for i in range(n):
            self.commands[self.next_tick] = c[:, i]
            self.next_tick += 1
        self.ticks_run += n

    def _ticks_before(self, step: int) -> int:
        """How many commands are computed at physics steps before ``step``."""
        return -(-(step - self.first_tick_step) // self.n_sub)

    def _ctrl(self, ids: NDArray[np.intp], start: int, stop: int) -> NDArray[np.float64]:
        """ctrl of simulations ``ids`` for physics steps ``start..stop-1`` (their commands already computed)."""
        a = self.blend[start:stop]
        out = np.empty((ids.size, stop - start, self.nu))
        live = a > 0
        lower = self.lower[start:stop]
        first, last = (int(lower[live].min()), int(lower[live].max()) + 2) if live.any() else (0, 0)
        cmds = np.zeros((ids.size, 0, self.nu)) if last == first else \
            np.stack([self.commands[i][ids] for i in range(first, last)], axis=1)  # commands first .. last - 1
        _blend_commands(cmds, np.ascontiguousarray(lower - first), np.ascontiguousarray(self.weight[start:stop]),
                        np.ascontiguousarray(a), self.stand_ctrl, out)
        if self.max_step is not None:
            out = limit_target_steps(out, self._last_ctrl[ids], self.max_step)
            self._last_ctrl[ids] = out[:, -1]
        top = self._delayed.shape[1]
        if top:
            m = stop - start
            joined = np.concatenate([self._delayed[ids], out], axis=1)  # steps start - top .. stop - 1
            d = self.ctrl_delay_steps[ids]
            out = np.stack([joined[i, top - d[i] : top - d[i] + m] for i in range(ids.size)])
            self._delayed[ids] = joined[:, -top:]
        return out

    # ------------------------------------------------------------ stepping
    def advance(self, batch: Batch, ids: NDArray[np.intp], start: int, stop: int, record: tuple[str, ...],
                out: dict[str, NDArray[np.float64]], control: NDArray[np.float64] | None = None,
                control_spec: int = int(mujoco.mjtState.mjSTATE_CTRL)) -> NDArray[np.bool_]:
        """Step simulations ``ids`` of ``batch`` over physics steps ``start..stop-1`` (in order, from 0),
        recording ``record`` into ``out`` (``(len(ids), stop - start, ...)``). ``control``: the chunk's
        full ``control_spec`` inputs (e.g. pushes), whose first ``nu`` columns get the ctrl. Returns which
        of ``ids`` raised a MuJoCo error (they stop; the others go on)."""
        if start == 0 and not self._begun:
            self.begin(batch)
        elif start != self._next_start:
            raise ValueError(f"physics steps {start}..{stop} asked for out of order (expected {self._next_start})")
        # an open-loop controller needs no readings: only what the caller records
        rec = tuple(dict.fromkeys(tuple(record) + (("qpos", "sensordata") if self.reads_sensors else ())))
        raised = np.zeros(ids.size, dtype=bool)
        live = np.arange(ids.size)
        k = start
        while k < stop and live.size:
            if self.reads_sensors:
                while self.first_tick_step + self.next_tick * self.n_sub <= k:
                    self._tick(self._reading)
                seg_stop = min(stop, self.first_tick_step + self.next_tick * self.n_sub)
            else:  # an open-loop controller is stepped ahead (one rollout per chunk, few CPG integrations)
                n_ticks = self._ticks_before(stop) - self.next_tick
                if n_ticks > 0:
                    left = self._ticks_before(self.blend.size) - self.next_tick
                    self._ticks_ahead(min(max(n_ticks, OPEN_LOOP_LOOKAHEAD_TICKS), left))
                seg_stop = stop
            sim_ids = ids[live]
            ctrl = self._ctrl(sim_ids, k, seg_stop)
            if control is not None:
                full = control[live, k - start : seg_stop - start].copy()
                full[..., : self.nu] = ctrl
                ctrl = full
            part = self._buffers(batch, rec, out, sim_ids.size, seg_stop - k)
            every = sim_ids.size == batch.nsim  # ids are sorted and unique: all of them, in order
            failed_now = np.zeros(sim_ids.size, dtype=bool)
            try:
                batch.rollout(seg_stop - k, ctrl, control_spec=control_spec, record=rec, ids=None if every else sim_ids,
                              out=part)
            except SimulationError as err:
                failed_now = np.isin(sim_ids, err.ids)
                for i in sim_ids[failed_now]:
                    self.errors[int(i)] = batch.error(int(i))
            for name in record:
                out[name][live, k - start : seg_stop - start] = part[name]
            if self.reads_sensors:
                self._remember(sim_ids, part, seg_stop - k)
            raised[live[failed_now]] = True
            live = live[~failed_now]
            k = seg_stop
            oldest = int(self.lower[min(k, self.lower.size - 1)]) - 1  # commands before it are not read again
            for j in [j for j in self.commands if j < oldest]:
                del self.commands[j]
        self._next_start = stop
        if stop > start:
            self._begun = False
        return raised

    def _buffers(self, batch: Batch, rec: tuple[str, ...], out: dict, n: int, m: int) -> dict[str, NDArray[np.float64]]:
        """Record arrays of ``n`` simulations over ``m`` steps, reused from call to call (each call's records
        are copied out before the next)."""
        key = (rec, n, m)
        if key not in self._parts:
            self._parts[key] = {name: np.empty((n, m) + out_shape(out, name, batch)) for name in rec}
        return self._parts[key]

    def _remember(self, sim_ids: NDArray[np.intp], part: dict, n: int) -> None:
        """Keep each simulation's reading of the state one physics step before its current one."""
        before_last = part["qpos"][:, -2] if n >= 2 else self._prev_qpos[sim_ids]
        reading = self.layout.read(part["sensordata"][:, -1], before_last, part["qpos"][:, -1])
        if sim_ids.size == self.n_sims:  # all (ids are sorted and unique): replace
            self._reading = reading
            self._prev_qpos = np.array(part["qpos"][:, -1])
            return
        for dst, src in zip(self._reading, reading):
            dst[sim_ids] = src
        self._prev_qpos[sim_ids] = part["qpos"][:, -1]


def out_shape(out: dict, name: str, batch: Batch) -> tuple[int, ...]:
    """Trailing shape of record ``name`` (from ``out`` where it is there, else the batch's field)."""
    if name in out:
        return out[name].shape[2:]
    return np.shape(batch.bind(name))[1:]
