"""Run a CPG genome on a NAO through NAOqi, after simulating the same command stream in MuJoCo.

The pipeline (docs/deploy.md), for the open-loop CPG:

1. :func:`command_stream`: the controller (:class:`~nao_cpg_env.controllers.OpenLoopCPG`
   in a :class:`~nao_cpg_env.controllers.StartBlend` from the model's stand pose) stepped at
   the control period, every target through the :class:`~nao_cpg_env.naoqi.safety.CommandFilter`:
   the commands the robot would get;
2. :func:`sim_first`: that stream simulated in MuJoCo from the stand keyframe (settle, then
   the stream, linearly interpolated to the physics step); refused on a fall or when the leg
   motors sit at their torque limit for more than ``max_saturated_fraction`` of the walk;
3. :func:`deploy`: on the robot: autonomous life off, stiffness ramp, ``StandInit``, a settle
   pause; the stream from the *measured* pose is checked again in MuJoCo (sim first on the exact
   stream the robot will get: open loop, it is known in advance; a refusal is a stop path);
   then the same controller blended from the measured pose, one command per control
   tick through a sender (ALMotion or DCM); any stop path (a torso angle beyond the threshold
   or NAOqi's fall event, Ctrl-C, a lost connection, a missed deadline, a diverged CPG, the
   second sim-first refusal) stops
   the CPG, sends ``Crouch`` and lowers the stiffness. Every tick's command and sensors are
   logged (a CSV the reference loader reads: its joint columns are ALMemory sensor keys).

A feedback controller (``DeployConfig.feedback_kinds`` and ``feedback_gains``, from a controller file)
reads the robot's sensors, so its commands are not known in advance: :func:`sim_first_closed_loop`
steps it inside the MuJoCo check on the model's sensors (NAOqi's names and units), each command
reached one control period after the sensors it answers, and judges that walk as :func:`sim_first`
does; :func:`check_controller` picks the check a config needs. On the robot the same check runs again
from the measured pose before anything moves, and the controller then answers the robot's own sensors.
"""

from __future__ import annotations

import csv
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env import robot
from nao_cpg_env.controllers import CONTROL_PERIOD_V5, FeedbackCPG, OpenLoopCPG, Sensors, StartBlend, check_gains, gain_layout
from nao_cpg_env.envs.evaluation import SETTLE_TIME, TRANSITION_TIME, half_cosine_ramp
from nao_cpg_env.envs.walking import MAX_TORSO_TILT, MIN_TORSO_HEIGHT, fall_index, quat_tilt, walking_metrics
from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.jsonio import write_json
from nao_cpg_env.naoqi import keys
from nao_cpg_env.naoqi.safety import (
    MAX_LATE_PERIODS, MAX_TORSO_ANGLE, RANGE_MARGIN, VELOCITY_FRACTION, CommandFilter, StopRun, torso_fall,
)
from nao_cpg_env.naoqi.senders import make_sender
from nao_cpg_env.naoqi.session import Session, clock_of, read_sensors
from nao_cpg_env.paper import GAIT_PERIOD

#: Default gait cycles walked after the blend.
N_CYCLES: int = 4
#: Default bounds of the sim-first torque check: the fraction of the simulated walk with any leg
#: motor at its torque limit, and the longest stretch one motor stays there, s (a third of a step).
#: Policy choices, not measurements; docs/deploy.md gives the shipped genomes' figures.
MAX_SATURATED_FRACTION: float = 0.2
MAX_SATURATED_RUN: float = 0.5
#: Seconds of the stiffness ramp before ``StandInit``, and the speed of posture changes.
STIFFNESS_RAMP_TIME: float = 1.0
POSTURE_SPEED: float = 0.5
#: Seconds the sim-first check takes to bring the model from its stand pose to a stream's start pose.
START_POSE_BLEND: float = 1.0
#: Stiffness the legs are lowered to after ``Crouch``, and how fast.
REST_STIFFNESS: float = 0.0
REST_STIFFNESS_TIME: float = 0.5

_CMD_COLUMNS = tuple(f"command/{j}" for j in LEG_JOINTS)


@dataclass(frozen=True)
class DeployConfig:
    """Settings of a deployment; every default is the simulator's or a module constant."""

    gait: str = "straight"
    control_period: float = CONTROL_PERIOD_V5
    n_cycles: int = N_CYCLES
    settle_time: float = SETTLE_TIME
    transition_time: float = TRANSITION_TIME
    range_margin: float = RANGE_MARGIN
    velocity_fraction: float = VELOCITY_FRACTION
    max_torso_angle: float = MAX_TORSO_ANGLE
    max_late_periods: float = MAX_LATE_PERIODS
    max_saturated_fraction: float = MAX_SATURATED_FRACTION
    max_saturated_run: float = MAX_SATURATED_RUN
    sender: str = "almotion"
    #: Sensory feedback (a controller file's kinds and gains, in ``gain_layout`` order); none: the open loop.
    feedback_kinds: tuple[str, ...] = ()
    feedback_gains: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.feedback_kinds or self.feedback_gains:
            names, bounds = gain_layout(self.feedback_kinds)  # ValueError naming an unknown kind
            gains = check_gains(np.asarray(self.feedback_gains, dtype=float), 1, names, bounds)[0]
            object.__setattr__(self, "feedback_kinds", tuple(self.feedback_kinds))
            object.__setattr__(self, "feedback_gains", tuple(float(g) for g in gains))
        if int(self.n_cycles) != self.n_cycles or self.n_cycles < 1:
            raise ValueError(f"n_cycles must be a positive integer, got {self.n_cycles!r}")
        for name in ("control_period", "max_torso_angle", "max_late_periods"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a positive number, got {getattr(self, name)!r}")
        if not 0 <= self.max_saturated_fraction <= 1:
            raise ValueError(f"max_saturated_fraction must be in [0, 1], got {self.max_saturated_fraction!r}")
        if not self.max_saturated_run >= 0:
            raise ValueError(f"max_saturated_run must be >= 0 s, got {self.max_saturated_run!r}")

    @property
    def n_ticks(self) -> int:
        """Control ticks of the blend plus ``n_cycles`` gait cycles."""
        return int(round((self.transition_time + self.n_cycles * GAIT_PERIOD) / self.control_period))

    @property
    def closed_loop(self) -> bool:
        """Whether the controller reads the sensors (a feedback controller)."""
        return bool(self.feedback_kinds)

    def controller(self, genome: ArrayLike, start_pose: ArrayLike) -> StartBlend:
        if self.closed_loop:
            cpg = FeedbackCPG(genome, np.array(self.feedback_gains), self.gait, kinds=self.feedback_kinds,
                              control_period=self.control_period)
        else:
            cpg = OpenLoopCPG(genome, self.gait, control_period=self.control_period)
        cpg.warm_up()  # before the robot moves, not in its first control cycle
        return StartBlend(cpg, start_pose, self.transition_time)

    def command_filter(self) -> CommandFilter:
        return CommandFilter(self.control_period, margin=self.range_margin, velocity_fraction=self.velocity_fraction)


@dataclass
class CommandStream:
    """Commands ``(N, 12)`` (LEG_JOINTS order) at ``time (N,)`` s from the start of the blend."""

    time: NDArray[np.float64]
    commands: NDArray[np.float64]
    targets: NDArray[np.float64]
    clipped: int = 0
    rate_limited: int = 0

    def write_csv(self, path: str | Path) -> Path:
        """``time`` + one column per leg joint (a CSV ``--reference`` also reads)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(("time",) + LEG_JOINTS)
            for t, row in zip(self.time, self.commands):
                w.writerow([f"{t:.4f}"] + [repr(float(v)) for v in row])
        return path


def command_stream(genome: ArrayLike, config: DeployConfig = DeployConfig(),
                   start_pose: ArrayLike | None = None) -> CommandStream:
    """The commands an open-loop deployment sends, from ``start_pose`` (default: the model's stand pose);
    a feedback controller's depend on its sensors (:func:`sim_first_closed_loop`)."""
    if config.closed_loop:
        raise ValueError("a feedback controller's commands depend on the robot's sensors: they are made by "
                         "sim_first_closed_loop (or check_controller), not known in advance")
    pose = robot.stand_pose_vector() if start_pose is None else np.asarray(start_pose, dtype=float)
    ctrl = config.controller(genome, pose)
    filt = config.command_filter()
    filt.reset(pose)
    targets = np.empty((config.n_ticks, len(LEG_JOINTS)))
    commands = np.empty_like(targets)
    for n in range(config.n_ticks):
        targets[n] = ctrl.step(None)[0]
        if not np.all(np.isfinite(targets[n])):
            raise ValueError(f"the genome's CPG diverges (non-finite targets at {n * config.control_period:.2f} s)")
        commands[n] = filt(targets[n])
    return CommandStream(np.arange(config.n_ticks) * config.control_period, commands, targets,
                         filt.counts.clipped, filt.counts.rate_limited)


@dataclass
class SimVerdict:
    """The sim-first check of a command stream."""

    accepted: bool
    fell: bool
    time_to_fall: float
    saturated_fraction: float
    max_saturated_fraction: float
    longest_saturation: float
    max_saturated_run: float
    forward_distance: float
    lateral_drift: float
    yaw: float
    mean_tilt: float
    reasons: list[str] = field(default_factory=list)

    def summary(self) -> str:
        verdict = "ACCEPTED" if self.accepted else "REFUSED (" + "; ".join(self.reasons) + ")"
        fall = f"fell at {self.time_to_fall:.2f} s" if self.fell else "no fall"
        return (f"sim first: {verdict}: {fall}, torque saturated {100 * self.saturated_fraction:.1f} % of the walk "
                f"(bound {100 * self.max_saturated_fraction:.1f} %), longest {self.longest_saturation:.2f} s "
                f"(bound {self.max_saturated_run:.2f} s), forward {self.forward_distance:.3f} m, "
                f"drift {self.lateral_drift:+.3f} m, yaw {self.yaw:+.3f} rad")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def sim_first(stream: CommandStream, config: DeployConfig = DeployConfig(),
              model: mujoco.MjModel | None = None) -> SimVerdict:
    """Simulate ``stream`` in MuJoCo from the stand keyframe and judge it (see the module docstring).

    A stream that starts elsewhere than the model's stand pose (the robot's measured pose)
    is reached first by a :data:`START_POSE_BLEND` s half-cosine blend from the stand pose;
    the settle pause then holds the stream's first command.
    """
    model = robot.load_model() if model is None else model
    dt = float(model.opt.timestep)
    ctrl_stream = robot.leg_targets_to_ctrl(stream.commands)

    def ctrl_at(r: int, data: mujoco.MjData) -> NDArray[np.float64]:
        u = r * dt / config.control_period
        i = min(int(np.floor(u + 1e-9)), ctrl_stream.shape[0] - 1)
        j = min(i + 1, ctrl_stream.shape[0] - 1)
        w = min(max(u - i, 0.0), 1.0)
        return (1 - w) * ctrl_stream[i] + w * ctrl_stream[j]

    return _simulate_and_judge(model, config, ctrl_stream[0], int(round(stream.time[-1] / dt)) + 1, ctrl_at,
                               float(stream.time[-1]))


def sim_first_closed_loop(genome: ArrayLike, config: DeployConfig, start_pose: ArrayLike | None = None,
                          model: mujoco.MjModel | None = None) -> tuple[CommandStream, SimVerdict]:
    """The sim-first check of a feedback controller: ``config``'s controller stepped every control period
    on the model's sensors (joint angles, FSRs in N, gyrometer, AngleX/AngleY: what ``read_sensors`` gives
    on the robot), through the command filter, each command reached linearly over the period after the
    sensors it answers (a one-period delay, as on the robot); from ``start_pose`` as :func:`sim_first`.
    Returns the commands it sent (the robot's will differ with its own sensors) and the verdict; a
    diverging CPG is a refusal."""
    from nao_cpg_env.envs.closed_loop import SensorLayout

    model = robot.load_model() if model is None else model
    layout = SensorLayout(model)
    dt = float(model.opt.timestep)
    pose = robot.stand_pose_vector(model) if start_pose is None else np.asarray(start_pose, dtype=float)
    ctrl = config.controller(genome, pose)
    filt = config.command_filter()
    filt.reset(pose)
    n = config.n_ticks
    targets, commands = np.full((n, len(LEG_JOINTS)), np.nan), np.full((n, len(LEG_JOINTS)), np.nan)
    hold = robot.leg_targets_to_ctrl(pose)
    state = {"tick": -1, "from": hold, "to": hold, "diverged": None}

    def ctrl_at(r: int, data: mujoco.MjData) -> NDArray[np.float64]:
        t = r * dt
        tick = min(int(np.floor(t / config.control_period + 1e-9)), n - 1)
        while state["tick"] < tick and state["diverged"] is None:  # a new control cycle: read, answer
            k = state["tick"] = state["tick"] + 1
            joints, fsr, gyro, angles, _, _ = layout.read(data.sensordata[None, :], data.qpos[None, :])
            target = ctrl.step(Sensors(joints, fsr, gyro, angles, k * config.control_period))[0]  # what NAOqi reports
            if not np.all(np.isfinite(target)):
                state["diverged"] = k
                break
            targets[k], commands[k] = target, filt(target)
            state["from"], state["to"] = state["to"], robot.leg_targets_to_ctrl(commands[k])
        w = min(max(t / config.control_period - state["tick"], 0.0), 1.0)
        return (1 - w) * state["from"] + w * state["to"]

    verdict = _simulate_and_judge(model, config, hold, int(round((n - 1) * config.control_period / dt)) + 1,
                                  ctrl_at, (n - 1) * config.control_period)
    if state["diverged"] is not None:
        verdict.accepted = False
        verdict.reasons.append(f"the CPG diverges (non-finite targets at {state['diverged'] * config.control_period:.2f} s)")
    sent = np.isfinite(commands).all(axis=1)
    stream = CommandStream(np.arange(n)[sent] * config.control_period, commands[sent], targets[sent],
                           filt.counts.clipped, filt.counts.rate_limited)
    return stream, verdict


def check_controller(genome: ArrayLike, config: DeployConfig = DeployConfig(), start_pose: ArrayLike | None = None,
                     model: mujoco.MjModel | None = None) -> tuple[CommandStream, SimVerdict]:
    """The command stream and sim-first verdict of ``config``'s controller from ``start_pose``: the open
    loop's stream and :func:`sim_first`, or :func:`sim_first_closed_loop` for a feedback controller."""
    if config.closed_loop:
        return sim_first_closed_loop(genome, config, start_pose, model)
    stream = command_stream(genome, config, start_pose)
    return stream, sim_first(stream, config, model)


def _simulate_and_judge(model: mujoco.MjModel, config: DeployConfig, first: NDArray[np.float64], walk: int,
                        ctrl_at: Callable[[int, mujoco.MjData], NDArray[np.float64]], duration: float) -> SimVerdict:
    """From the stand keyframe: blend to ``first``, settle on it, then ``walk`` physics steps of
    ``ctrl_at(step, data)``; the fall and torque-saturation verdict of that walk."""
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    dt = float(model.opt.timestep)
    stand_ctrl = data.ctrl.copy()
    blend = 0 if np.array_equal(first, stand_ctrl) else int(round(START_POSE_BLEND / dt))
    pre = blend + int(round(config.settle_time / dt))
    limit = np.abs(model.actuator_forcerange).min(axis=1) * (1 - 1e-6)
    pos = np.empty((walk + 1, 3))
    quat = np.empty((walk + 1, 4))
    power = np.empty(walk + 1)
    saturated = 0
    run = np.zeros(model.nu, dtype=int)
    longest = 0
    for k in range(pre + walk):
        if k < blend:
            a = float(half_cosine_ramp((k + 1) / blend))
            data.ctrl[:] = (1 - a) * stand_ctrl + a * first
        elif k < pre:
            data.ctrl[:] = first
        else:
            data.ctrl[:] = ctrl_at(k - pre, data)
        mujoco.mj_step(model, data)
        if k >= pre - 1:
            r = k - pre + 1
            pos[r], quat[r] = data.qpos[0:3], data.qpos[3:7]
            power[r] = float(np.sum(np.abs(data.actuator_force * data.actuator_velocity)))
            if k >= pre:
                at_limit = np.abs(data.actuator_force) >= limit
                saturated += bool(at_limit.any())
                run = np.where(at_limit, run + 1, 0)
                longest = max(longest, int(run.max()))
    k_fall = fall_index(pos[:, 2], quat_tilt(quat), min_height=MIN_TORSO_HEIGHT, max_tilt=MAX_TORSO_TILT)
    end = k_fall + 1 if k_fall >= 0 else walk + 1
    m = walking_metrics(pos[:end], quat[:end], power[:end], dt)
    fraction = saturated / walk
    reasons = []
    if k_fall >= 0:
        reasons.append(f"falls {k_fall * dt:.2f} s into the stream")
    if fraction > config.max_saturated_fraction:
        reasons.append(f"torque saturated {100 * fraction:.1f} % > {100 * config.max_saturated_fraction:.1f} % of the walk")
    if longest * dt > config.max_saturated_run:
        reasons.append(f"a motor at its torque limit for {longest * dt:.2f} s > {config.max_saturated_run:.2f} s")
    return SimVerdict(not reasons, k_fall >= 0, k_fall * dt if k_fall >= 0 else duration, fraction,
                      config.max_saturated_fraction, longest * dt, config.max_saturated_run, m.forward_distance, m.lateral_drift, m.yaw, m.mean_tilt, reasons)


@dataclass
class DeployReport:
    """What a deployment did."""

    stop_reason: str
    detail: str
    ticks_sent: int
    duration: float
    stop_actions: list[str]
    clipped: int
    rate_limited: int
    max_lateness: float
    verdict: dict[str, Any]
    #: The measured joint angles the blend started from (LEG_JOINTS order; empty if never read).
    start_pose: list[float] = field(default_factory=list)
    log: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class _FallFlag:
    def __init__(self):
        self.event = threading.Event()

    def __call__(self, value: Any = None) -> None:
        if value is None or bool(value):
            self.event.set()


def deploy(session: Session, genome: ArrayLike, config: DeployConfig = DeployConfig(), *,
           log_path: str | Path | None = None, reconnect: Callable[[], Session] | None = None,
           verdict: SimVerdict | None = None) -> DeployReport:
    """Run ``genome`` on the robot behind ``session`` (see the module docstring).

    ``verdict``: the sim-first verdict already computed for this genome and config (computed
    here otherwise); a refused stream raises ``ValueError`` before anything is sent.
    ``reconnect``: called to get a new session when the connection is lost, to send ``Crouch``.
    """
    if verdict is None:
        verdict = check_controller(genome, config)[1]
    if not verdict.accepted:
        raise ValueError(f"refused to deploy: {verdict.summary()}")
    clock = clock_of(session)
    motion, posture, memory = (session.service(n) for n in ("ALMotion", "ALRobotPosture", "ALMemory"))
    try:
        session.service("ALAutonomousLife").setState("disabled")
    except RuntimeError:
        pass  # no autonomous life on this robot (NAOqi 2.1 without it, or a simulator)
    sender = make_sender(config.sender, session)
    fall = _FallFlag()
    subscriber = memory.subscriber(keys.FALL_EVENT)
    subscriber.signal.connect(fall)
    rows: list[list[float]] = []
    controller = config.controller(genome, robot.stand_pose_vector())  # warmed up (DeployConfig.controller)
    filt = config.command_filter()
    period = config.control_period
    tick, t0, max_late, last_command, start_pose = 0, clock.now(), 0.0, None, []
    reason, detail = "completed", f"{config.n_cycles} gait cycles"
    try:
        try:
            motion.stiffnessInterpolation("Body", 1.0, STIFFNESS_RAMP_TIME)
            posture.goToPosture(keys.STAND_POSTURE, POSTURE_SPEED)
            clock.sleep_until(clock.now() + config.settle_time)
            start = read_sensors(memory)
            start_pose = start.joint_angles[0].tolist()
            exact = check_controller(genome, config, start_pose=start.joint_angles[0])[1]
            if not exact.accepted:  # the stream (or the closed loop's walk) from where the robot really stands
                raise StopRun("sim first", exact.summary())
            verdict = exact
            controller.reset(start.joint_angles[0])
            filt.reset(start.joint_angles[0])
            last_command = start.joint_angles[0].copy()
            sender.start()
            sender.send(filt(start.joint_angles[0]))  # hold where it stands: the first call's set-up costs before the clock starts
            filt.reset(start.joint_angles[0])
            read_sensors(memory)
            t0 = clock.now()
            for tick in range(config.n_ticks):
                deadline = t0 + tick * period
                clock.sleep_until(deadline)
                sensors = read_sensors(memory, clock.now() - t0)
                if fall.event.is_set():
                    raise StopRun("fall", "NAOqi's fall manager raised robotHasFallen")
                if torso_fall(sensors.torso_angles, config.max_torso_angle):
                    raise StopRun("fall", f"torso angle {np.round(sensors.torso_angles[0], 3).tolist()} rad beyond "
                                          f"{config.max_torso_angle} rad")
                target = controller.step(sensors)[0]
                if not np.all(np.isfinite(target)):
                    raise StopRun("cpg diverged", f"non-finite targets at tick {tick}")
                command = filt(target)
                sender.send(command)
                last_command = command
                rows.append([clock.now() - t0, *command, *_raw(sensors)])
                late = clock.now() - (deadline + period)
                max_late = max(max_late, late)
                if late > config.max_late_periods * period:
                    raise StopRun("missed deadline", f"tick {tick} sent {late * 1000:.1f} ms after its period ended")
            tick = config.n_ticks
        except KeyboardInterrupt:
            raise StopRun("interrupted", "Ctrl-C") from None
        except RuntimeError as exc:
            raise StopRun("lost connection", str(exc)) from None
    except StopRun as stop:
        reason, detail = stop.reason, stop.detail
    actions = _stop_robot(session, sender, last_command, reconnect, reason)
    report = DeployReport(reason, detail, len(rows), clock.now() - t0, actions, filt.counts.clipped,
                          filt.counts.rate_limited, max_late, verdict.as_dict(), start_pose)
    if log_path is not None:
        report.log = str(write_log(log_path, rows, report))
    return report


def _raw(sensors) -> list[float]:
    """The sensors back in ALMemory's units (FSR in kg), in :data:`keys.SENSOR_KEYS` order."""
    return [*sensors.joint_angles[0], *(sensors.fsr[0] / keys.GRAVITY), *sensors.gyro[0], *sensors.torso_angles[0]]


def _stop_robot(session: Session, sender, last_command, reconnect, reason: str) -> list[str]:
    """Stop the CPG (no more commands), ``Crouch``, lower the stiffness; what was done, in order."""
    actions = ["cpg stopped"]
    for attempt in range(2):
        try:
            if last_command is not None and attempt == 0:
                sender.stop(last_command)
                actions.append(f"{sender.name} hold")
            session.service("ALRobotPosture").goToPosture(keys.CROUCH_POSTURE, POSTURE_SPEED)
            actions.append("Crouch")
            session.service("ALMotion").stiffnessInterpolation("Body", REST_STIFFNESS, REST_STIFFNESS_TIME)
            actions.append(f"stiffness {REST_STIFFNESS}")
            return actions
        except RuntimeError as exc:
            actions.append(f"failed: {exc}")
            if reconnect is None or attempt:
                break
            try:
                session = reconnect()
                actions.append("reconnected")
            except (RuntimeError, ConnectionError) as exc2:
                actions.append(f"reconnect failed: {exc2}")
                break
    return actions


def write_log(path: str | Path, rows: list[list[float]], report: DeployReport) -> Path:
    """The run's log: a CSV (``time``, the commands, the sensors under their ALMemory keys) and
    ``<stem>.json`` beside it (the report)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("time",) + _CMD_COLUMNS + keys.SENSOR_KEYS)
        for row in rows:
            w.writerow([f"{row[0]:.4f}"] + [repr(float(v)) for v in row[1:]])
    report.log = str(path)
    write_json(path.with_suffix(".json"), report.as_dict())
    return path
