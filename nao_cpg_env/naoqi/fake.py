"""A fake NAOqi session for tests and rehearsals: no network, no ``qi``, our MuJoCo NAO behind it.

:class:`FakeSession` offers the services and keys :mod:`nao_cpg_env.naoqi` uses
(``ALMotion``, ``ALRobotPosture``, ``ALMemory``, ``DCM``, ``ALAutonomousLife``) on a
simulated robot: the free-floating NAO model on the floor, starting in the ``stand``
keyframe with full stiffness. Time is simulated: the session's :attr:`clock` steps the
physics when the caller sleeps, and every call is recorded in :attr:`calls` with its time.

What the fake does with the calls (its own modelling, not NAOqi's exact behaviour):

- ``setAngles`` moves each motor's target towards the goal at ``fraction`` of its velocity
  limit; ``DCM.setAlias`` timed points are interpolated linearly, as the DCM does;
- ``goToPosture`` blends the targets into the posture in ``1 / speed`` s (blocking):
  ``StandInit`` is the model's stand keyframe, ``Crouch`` a deep knee bend (hip and ankle
  pitch and knee of the stand pose doubled);
- stiffness (0..1) scales each motor's torque limit, as NAOqi's stiffness does;
- ``moveToward`` plays the shipped reference gait (``circular`` when ``theta != 0``) in a
  loop: the fake's "own walk", a known trajectory for ``record``; ``stopMove`` holds;
- the fall manager raises ``robotHasFallen`` once the torso tilts beyond ``fall_tilt``.

Faults (:class:`Faults`): a push that topples the robot, a dropped connection (every call
raises ``RuntimeError`` until :meth:`FakeSession.reconnect`), late replies (calls take
``late_by`` s), a Ctrl-C (``KeyboardInterrupt`` from the clock at a given time).

``realtime=True`` runs the physics on a thread in step with the wall clock instead (for
serving the fake over a real ``qi`` connection, :mod:`nao_cpg_env.naoqi.serve`): callers
then keep their own clock, and blocking calls wait for the simulated time to pass.
"""

from __future__ import annotations

import threading
import time as _time
from dataclasses import dataclass
from typing import Any, Callable

import mujoco
import numpy as np

from nao_cpg_env import robot
from nao_cpg_env.envs.walking import MAX_TORSO_TILT, quat_tilt
from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.naoqi import keys
from nao_cpg_env.naoqi.safety import velocity_limits

_ACT_COLUMNS = [LEG_JOINTS.index(a) for a in robot.ACTUATOR_NAMES]
_PITCH_TO_CROUCH = ("HipPitch", "KneePitch", "AnklePitch")
_CHAINS = {"Body": robot.ACTUATOR_NAMES, "Legs": robot.ACTUATOR_NAMES,
           "LLeg": tuple(a for a in robot.ACTUATOR_NAMES if a.startswith("L")),
           "RLeg": tuple(a for a in robot.ACTUATOR_NAMES if a.startswith("R"))}


@dataclass
class Faults:
    """Faults to inject, by simulated time (s); ``None`` = off."""

    #: Start of a push on the torso (world frame force ``push_force`` N for ``push_duration`` s).
    push_at: float | None = None
    push_force: tuple[float, float, float] = (0.0, 60.0, 0.0)
    push_duration: float = 0.3
    #: From this time every call raises ``RuntimeError`` until ``reconnect()``.
    drop_at: float | None = None
    #: Whether ``reconnect()`` restores the connection.
    reconnectable: bool = True
    #: From this time every call takes ``late_by`` s to answer.
    late_at: float | None = None
    late_by: float = 0.05
    #: The clock raises ``KeyboardInterrupt`` when asked to sleep past this time (once).
    interrupt_at: float | None = None


@dataclass
class Call:
    time: float
    service: str
    method: str
    args: tuple


class FakeClock:
    """Simulated time of a :class:`FakeSession`: sleeping steps the physics."""

    def __init__(self, session: "FakeSession"):
        self._s = session

    def now(self) -> float:
        return self._s.time

    def sleep_until(self, t: float) -> None:
        f = self._s.faults
        if f.interrupt_at is not None and t >= f.interrupt_at:
            self._s.run_until(f.interrupt_at)
            f.interrupt_at = None
            raise KeyboardInterrupt
        self._s.run_until(t)


class _Signal:
    def __init__(self):
        self.callbacks: list[Callable] = []

    def connect(self, callback: Callable) -> int:
        self.callbacks.append(callback)
        return len(self.callbacks) - 1

    def disconnect(self, link: int) -> bool:
        return True


class _Subscriber:
    def __init__(self, signal: _Signal):
        self.signal = signal


class _Proxy:
    """Records each call, applies the connection faults, then runs the fake service's method."""

    def __init__(self, session: "FakeSession", name: str, impl: Any):
        self._session, self._name, self._impl = session, name, impl

    def __getattr__(self, method: str):
        target = getattr(self._impl, method)

        def call(*args):
            s = self._session
            s.calls.append(Call(s.time, self._name, method, args))
            f = s.faults
            if s.connected and f.drop_at is not None and s.time >= f.drop_at:
                s.connected = False
            if not s.connected:
                raise RuntimeError(f"fake NAOqi: connection lost ({self._name}.{method})")
            if f.late_at is not None and s.time >= f.late_at:
                s.run_until(s.time + f.late_by)
            return target(*args)

        return call


class FakeSession:
    """A simulated NAO behind NAOqi's service names (see the module docstring)."""

    def __init__(self, faults: Faults | None = None, *, fall_tilt: float = MAX_TORSO_TILT, realtime: bool = False):
        self.faults = faults or Faults()
        self.realtime = bool(realtime)
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._running = False
        self.fall_tilt = float(fall_tilt)
        self.model = robot.load_model()
        self.data = mujoco.MjData(self.model)
        robot.reset_to_stand(self.model, self.data)
        self.dt = float(self.model.opt.timestep)
        self.time = 0.0
        self.connected = True
        self.calls: list[Call] = []
        self.clock = None if self.realtime else FakeClock(self)
        self._torso = self.model.body(robot.TORSO_BODY).id
        self._adr = {j: int(self.model.joint(j).qposadr[0]) for j in LEG_JOINTS}
        self._force_range = self.model.actuator_forcerange.copy()
        self._vmax = velocity_limits(1.0)[_ACT_COLUMNS]
        self.stiffness = np.ones(self.model.nu)
        self.fallen = False
        self.signals: dict[str, _Signal] = {}
        stand = robot.stand_pose_vector(self.model)
        crouch = stand.copy()
        for i, j in enumerate(LEG_JOINTS):
            if j[1:] in _PITCH_TO_CROUCH:
                crouch[i] = 2 * stand[i]
        self.postures = {keys.STAND_POSTURE: stand[_ACT_COLUMNS], keys.CROUCH_POSTURE: crouch[_ACT_COLUMNS]}
        self.posture = keys.STAND_POSTURE
        self.autonomous_life = "solitary"
        self._task: Callable[[float], np.ndarray] = self._hold(self.data.ctrl.copy())
        self._services = {name: _Proxy(self, name, impl) for name, impl in (
            ("ALMotion", _Motion(self)), ("ALRobotPosture", _Posture(self)), ("ALMemory", _Memory(self)),
            ("DCM", _DCM(self)), ("ALAutonomousLife", _AutonomousLife(self)))}

    # ---------------------------------------------------------------- session
    def service(self, name: str) -> Any:
        if not self.connected:
            raise RuntimeError(f"fake NAOqi: connection lost (service {name!r})")
        if name not in self._services:
            raise RuntimeError(f"fake NAOqi: no service {name!r}")
        return self._services[name]

    def reconnect(self) -> "FakeSession":
        """Restore the connection (if the fault allows) and return the session."""
        if self.faults.reconnectable:
            self.connected = True
            self.faults.drop_at = None
        return self

    def calls_to(self, method: str) -> list[Call]:
        return [c for c in self.calls if c.method == method]

    # ---------------------------------------------------------------- physics
    def run_until(self, t: float) -> None:
        """Step the physics until simulated time ``t`` (real time: wait until the physics thread is there)."""
        if self.realtime:
            while self.time + 0.5 * self.dt <= t and self._running:
                _time.sleep(0.001)
            return
        while self.time + 0.5 * self.dt <= t:
            self._physics_step()

    def start(self) -> None:
        """Real time: start the physics thread (simulated time follows the wall clock from now)."""
        if not self.realtime or self._thread is not None:
            return
        self._running = True
        start = _time.monotonic() - self.time

        def loop() -> None:
            while self._running:
                target = _time.monotonic() - start
                while self._running and self.time + 0.5 * self.dt <= target:
                    self._physics_step()
                _time.sleep(0.001)

        self._thread = threading.Thread(target=loop, name="fake-naoqi-physics", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def _physics_step(self) -> None:
        with self._lock:
            self._physics_step_locked()

    def _physics_step_locked(self) -> None:
        d = self.data
        d.ctrl[:] = np.clip(self._task(self.time), self.model.actuator_ctrlrange[:, 0], self.model.actuator_ctrlrange[:, 1])
        f = self.faults
        push = f.push_at is not None and f.push_at <= self.time < f.push_at + f.push_duration
        d.xfrc_applied[self._torso, :3] = f.push_force if push else 0.0
        mujoco.mj_step(self.model, d)
        self.time += self.dt
        if not self.fallen and quat_tilt(d.qpos[3:7]) > self.fall_tilt:
            self.fallen = True
            self._emit(keys.FALL_EVENT, 1.0)

    def _emit(self, event: str, value: Any) -> None:
        for cb in list(self.signals.get(event, _Signal()).callbacks):
            cb(value)

    def set_stiffness(self, names: Any, value: Any) -> None:
        idx = self._motor_indices(names)
        self.stiffness[idx] = np.clip(np.broadcast_to(np.asarray(value, dtype=float), (len(idx),)), 0.0, 1.0)
        self.model.actuator_forcerange[:] = self._force_range * self.stiffness[:, None]

    def _motor_indices(self, names: Any) -> list[int]:
        names = [names] if isinstance(names, str) else list(names)
        out: list[int] = []
        for n in names:
            if n in _CHAINS:
                out += [robot.ACTUATOR_NAMES.index(a) for a in _CHAINS[n]]
            elif n in robot.ACTUATOR_NAMES:
                out.append(robot.ACTUATOR_NAMES.index(n))
            elif n != robot.HIP_YAW_PITCH_SLAVE:
                raise RuntimeError(f"fake NAOqi: unknown joint or chain {n!r}")
        return out

    # ------------------------------------------------------------------ tasks
    @staticmethod
    def _hold(ctrl: np.ndarray) -> Callable[[float], np.ndarray]:
        ctrl = np.array(ctrl, dtype=float)
        return lambda t: ctrl

    def blend_to(self, goal: np.ndarray, duration: float) -> None:
        start, t0, goal = self.data.ctrl.copy(), self.time, np.asarray(goal, dtype=float)
        self._task = lambda t: start + (goal - start) * min(max((t - t0) / duration, 0.0), 1.0)
        self.run_until(t0 + duration)
        self._task = self._hold(goal)

    def approach(self, idx: list[int], goal: list[float], fraction: float) -> None:
        """setAngles: move the targets of motors ``idx`` towards ``goal`` at ``fraction`` of the velocity limit."""
        current = self.data.ctrl.copy()
        target = current.copy()
        target[idx] = goal
        rate = float(fraction) * self._vmax
        state = {"ctrl": current, "t": self.time}

        def task(t: float) -> np.ndarray:
            step = rate * max(t - state["t"], 0.0)
            state["ctrl"] = state["ctrl"] + np.clip(target - state["ctrl"], -step, step)
            state["t"] = t
            return state["ctrl"]

        self._task = task

    def sensor_values(self) -> dict[str, float]:
        with self._lock:
            return self._sensor_values()

    def _sensor_values(self) -> dict[str, float]:
        d = self.data
        values = {keys.joint_sensor_key(j): float(d.qpos[self._adr[j]]) for j in LEG_JOINTS}
        ctrl = {a: float(d.ctrl[i]) for i, a in enumerate(robot.ACTUATOR_NAMES)}
        ctrl[robot.HIP_YAW_PITCH_SLAVE] = ctrl[robot.HIP_YAW_PITCH_MASTER]
        values.update({keys.joint_actuator_key(j): ctrl[j] for j in LEG_JOINTS})
        for name in robot.FSR_NAMES:
            values[keys.fsr_key(name)] = float(d.sensor(name).data[0]) / keys.GRAVITY
        gyro = d.sensor("gyrometer").data
        for k, name in enumerate(("GyroscopeX", "GyroscopeY", "GyroscopeZ")):
            values[keys.inertial_key(name)] = float(gyro[k])
        w, x, y, z = d.qpos[3:7]
        values[keys.inertial_key("AngleX")] = float(np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
        values[keys.inertial_key("AngleY")] = float(np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0)))
        values[keys.FALL_EVENT] = float(self.fallen)
        return values


class _Motion:
    def __init__(self, s: FakeSession):
        self.s = s

    def wakeUp(self):
        self.s.set_stiffness("Body", 1.0)

    def rest(self):
        self.s.blend_to(self.s.postures[keys.CROUCH_POSTURE], 1.0)
        self.s.set_stiffness("Body", 0.0)

    def setStiffnesses(self, names, stiffness):
        self.s.set_stiffness(names, stiffness)

    def stiffnessInterpolation(self, names, stiffness, duration):
        s = self.s
        idx = s._motor_indices(names)
        start, t0, goal, duration = s.stiffness[idx].copy(), s.time, float(np.asarray(stiffness).reshape(-1)[0]), float(duration)
        while s.realtime and s.time < t0 + duration - 1e-12 and s._running:
            a = min((s.time - t0) / duration, 1.0)
            s.set_stiffness([robot.ACTUATOR_NAMES[i] for i in idx], start + (goal - start) * a)
            _time.sleep(0.005)
        while not s.realtime and s.time < t0 + duration - 1e-12:
            a = min((s.time + s.dt - t0) / duration, 1.0)
            s.set_stiffness([robot.ACTUATOR_NAMES[i] for i in idx], start + (goal - start) * a)
            s._physics_step()
        s.set_stiffness([robot.ACTUATOR_NAMES[i] for i in idx], goal)

    def getStiffnesses(self, names):
        return [float(self.s.stiffness[i]) for i in self.s._motor_indices(names)]

    def setAngles(self, names, angles, fraction):
        names = [names] if isinstance(names, str) else list(names)
        angles = list(np.broadcast_to(np.asarray(angles, dtype=float), (len(names),)))
        pairs = [(robot.ACTUATOR_NAMES.index(n), a) for n, a in zip(names, angles) if n != robot.HIP_YAW_PITCH_SLAVE]
        if not 0 < float(fraction) <= 1:
            raise RuntimeError(f"fake NAOqi: fractionMaxSpeed must be in (0, 1], got {fraction}")
        self.s.approach([i for i, _ in pairs], [a for _, a in pairs], float(fraction))

    def getAngles(self, names, use_sensors):
        values = self.s.sensor_values()
        key = keys.joint_sensor_key if use_sensors else keys.joint_actuator_key
        names = [names] if isinstance(names, str) else list(names)
        return [values[key(n)] for n in names]

    def moveInit(self):
        self.s.blend_to(self.s.postures[keys.STAND_POSTURE], 1.0)

    def moveToward(self, x, y, theta, config=()):
        from nao_cpg_env.reference import load_reference

        s = self.s
        ref = load_reference("circular" if theta else "straight")
        targets = robot.leg_targets_to_ctrl(ref.periodic(ref.period, ref.dt).angles)
        n, t0 = targets.shape[0], s.time
        start = s.data.ctrl.copy()

        def task(t: float) -> np.ndarray:
            u = (t - t0) / ref.dt
            i = int(np.floor(u))
            w = u - i
            walk = (1 - w) * targets[i % n] + w * targets[(i + 1) % n]
            a = min((t - t0) / 1.0, 1.0)  # 1 s blend from where the robot stands into the walk
            return (1 - a) * start + a * walk

        s._task = task
        s.moving = True

    def moveTo(self, x, y, theta, config=()):
        self.moveToward(1.0 if x else 0.0, 0.0, theta, config)

    def stopMove(self):
        self.s._task = self.s._hold(self.s.data.ctrl.copy())
        self.s.moving = False

    def setMoveArmsEnabled(self, left, right):
        return None


class _Posture:
    def __init__(self, s: FakeSession):
        self.s = s

    def goToPosture(self, name, speed):
        if name not in self.s.postures:
            raise RuntimeError(f"fake NAOqi: no posture {name!r}")
        self.s.blend_to(self.s.postures[name], 1.0 / max(float(speed), 1e-3))
        self.s.posture = name
        return True

    def getPosture(self):
        return self.s.posture


class _Memory:
    def __init__(self, s: FakeSession):
        self.s = s

    def getData(self, key):
        values = self.s.sensor_values()
        if key not in values:
            raise RuntimeError(f"fake NAOqi: no ALMemory key {key!r}")
        return values[key]

    def getListData(self, key_list):
        values = self.s.sensor_values()
        return [values.get(k) for k in key_list]

    def subscriber(self, event):
        return _Subscriber(self.s.signals.setdefault(event, _Signal()))


class _DCM:
    def __init__(self, s: FakeSession):
        self.s = s
        self.aliases: dict[str, list[str]] = {}
        self.points: list[tuple[float, np.ndarray]] = []

    def getTime(self, delay_ms):
        return int(round(1000 * self.s.time)) + int(delay_ms)

    def createAlias(self, spec):
        name, key_list = spec
        self.aliases[name] = list(key_list)
        return spec

    def setAlias(self, spec):
        name, update, _form, _dummy, times, values = spec
        if name not in self.aliases:
            raise RuntimeError(f"fake NAOqi DCM: no alias {name!r}")
        s = self.s
        joints = [k.split("/")[2] for k in self.aliases[name]]
        idx = [robot.ACTUATOR_NAMES.index(j) for j in joints]
        when = [t / 1000.0 for t in times]
        if update == "ClearAll":
            self.points = []
        elif update == "ClearAfter":
            self.points = [p for p in self.points if p[0] <= when[0]]
        for k, t in enumerate(when):
            v = s.data.ctrl.copy() if not self.points else self.points[-1][1].copy()
            v[idx] = [row[k] for row in values]
            self.points.append((t, v))
        prev = {"t": s.time, "v": s.data.ctrl.copy()}

        def task(t: float) -> np.ndarray:
            while self.points and self.points[0][0] <= t:
                prev["t"], prev["v"] = self.points.pop(0)
            if not self.points:
                return prev["v"]
            t1, v1 = self.points[0]
            a = (t - prev["t"]) / (t1 - prev["t"]) if t1 > prev["t"] else 1.0
            return prev["v"] + (v1 - prev["v"]) * a

        s._task = task


class _AutonomousLife:
    def __init__(self, s: FakeSession):
        self.s = s

    def getState(self):
        return self.s.autonomous_life

    def setState(self, state):
        self.s.autonomous_life = str(state)
