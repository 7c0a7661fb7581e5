"""The controller seam: sensors in, the 12 leg joint targets out, once per control period.

A controller is stepped at its ``control_period`` (10 ms on NAO V5, 12 ms on V6; a
parameter) over a whole population at once: every array has a leading population axis
``P``. It reads :class:`Sensors` (named and laid out as NAOqi reports them, in SI units)
and returns leg targets ``(P, 12)`` in :data:`~nao_cpg_env.joints.LEG_JOINTS` order.
The same object drives the simulator, the dry-run command stream and the robot.

- :class:`OpenLoopCPG`: the paper's CPG in its online form (:meth:`CPGNetwork.step`)
  and the project's target rule (:mod:`nao_cpg_env.targets`), on the same time grid as
  :class:`~nao_cpg_env.envs.evaluation.GenomeWalkEvaluator`: the CPG is integrated at
  ``cpg_dt`` from its initial state, the robot follows it from ``cpg_warmup`` seconds of
  CPG time on, and control ticks between two CPG samples get the linear interpolation of
  the two samples' targets. With ``control_period`` a whole multiple of ``cpg_dt`` every
  tick is a CPG sample, and the targets are bit-identical to the evaluator's.
- :class:`StartBlend`: the simulator's start, around any controller: a half-cosine blend
  from a start pose into the controller's targets over ``transition_time``.
- :class:`PhaseTracker`: the online, population-wide form of
  :func:`nao_cpg_env.targets.estimate_phase` with its exact arithmetic (bit-identical).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.cpg.network import CPGState
from nao_cpg_env.networks import paper_network
from nao_cpg_env.envs.evaluation import CPG_DT, CPG_WARMUP, TRANSITION_TIME, half_cosine_ramp
from nao_cpg_env.envs.gaits import gait_spec
from nao_cpg_env.envs.walking import LOAD_THRESHOLD
from nao_cpg_env.joints import CPG_JOINTS, LEG_JOINTS
from nao_cpg_env.paper import GAIT_PERIOD
from nao_cpg_env.robot import FSR_NAMES
from nao_cpg_env.targets import rule_for_gait

#: NAO V5's motion cycle (DCM and ALMotion), seconds.
CONTROL_PERIOD_V5: float = 0.010
#: NAO V6's motion cycle, seconds.
CONTROL_PERIOD_V6: float = 0.012
#: Torso angles as NAOqi's inertial unit reports them: AngleX (roll), AngleY (pitch, forward lean positive).
TORSO_ANGLE_NAMES: tuple[str, ...] = ("AngleX", "AngleY")
#: Gyrometer axes of the torso inertial unit.
GYRO_NAMES: tuple[str, ...] = ("GyroscopeX", "GyroscopeY", "GyroscopeZ")

_LEFT_HIP = CPG_JOINTS.index("LHipPitch")
# LEG_JOINTS columns the balance and foot-placement reflexes add to (left, right: NAO's roll and pitch axes turn
# the same way on both legs)
_HIP_ROLLS, _ANKLE_ROLLS, _ANKLE_PITCHES, _HIP_PITCHES, _KNEE_PITCHES, _HIP_YAW_PITCHES = (
    [LEG_JOINTS.index(side + j) for side in "LR"]
    for j in ("HipRoll", "AnkleRoll", "AnklePitch", "HipPitch", "KneePitch", "HipYawPitch"))
_OUTWARD = np.array([1.0, -1.0])  # the roll that turns each leg (left, right) away from the other
_HIP_ROLLS_A, _ANKLE_ROLLS_A, _ANKLE_PITCHES_A, _HIP_PITCHES_A, _KNEE_PITCHES_A, _HIP_YAW_PITCHES_A = (
    np.array(c, dtype=np.int64) for c in (_HIP_ROLLS, _ANKLE_ROLLS, _ANKLE_PITCHES, _HIP_PITCHES, _KNEE_PITCHES, _HIP_YAW_PITCHES))


@dataclass(frozen=True)
class Sensors:
    """One control cycle's sensor readings for a population, SI units.

    ``joint_angles (P, 12)`` rad, LEG_JOINTS order; ``fsr (P, 8)`` N, in
    :data:`nao_cpg_env.robot.FSR_NAMES` order (left foot FL, FR, RL, RR, then right);
    ``gyro (P, 3)`` rad/s about the torso's x, y, z; ``torso_angles (P, 2)`` rad
    (AngleX roll, AngleY pitch); ``time`` s since the controller's start.

    Two simulator-only channels, ``None`` where a source lacks them (NAOqi reports neither
    directly): ``joint_velocities (P, 12)`` rad/s and ``torso_quaternion (P, 4)`` (w, x, y, z,
    world frame), which a residual policy trained in ``NaoCPGResidual-v0`` observes.
    """

    joint_angles: NDArray[np.float64]
    fsr: NDArray[np.float64]
    gyro: NDArray[np.float64]
    torso_angles: NDArray[np.float64]
    time: float = 0.0
    joint_velocities: NDArray[np.float64] | None = None
    torso_quaternion: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        shapes = {"joint_angles": len(LEG_JOINTS), "fsr": len(FSR_NAMES), "gyro": len(GYRO_NAMES),
                  "torso_angles": len(TORSO_ANGLE_NAMES), "joint_velocities": len(LEG_JOINTS), "torso_quaternion": 4}
        n = None
        for name, width in shapes.items():
            if getattr(self, name) is None:
                continue
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim == 1:
                value = value[None, :]
            if value.ndim != 2 or value.shape[1] != width:
                raise ValueError(f"sensors.{name} must have shape (P, {width}), got {np.shape(getattr(self, name))}")
            if n is not None and value.shape[0] != n:
                raise ValueError(f"sensors.{name} has {value.shape[0]} rows, the others {n}")
            n = value.shape[0]
            object.__setattr__(self, name, value)

    @property
    def n_population(self) -> int:
        return int(self.joint_angles.shape[0])


@runtime_checkable
class Controller(Protocol):
    """What the simulator and the robot step: ``reset()``, then ``step(sensors)`` once per period."""

    control_period: float
    n_population: int

    def reset(self) -> None:
        """Back to the start (tick 0)."""

    def step(self, sensors: Sensors | None) -> NDArray[np.float64]:
        """Leg targets ``(P, 12)`` for this tick, from this tick's sensors (open-loop ones accept ``None``)."""


class PhaseTracker:
    """Gait phase of ``n`` left hip-pitch signals, fed one sample at a time.

    The online form of :func:`nao_cpg_env.targets.estimate_phase` (same running mean over
    the last nominal period, same crossing rule, same floating-point operations in the
    same order), so its phases are bit-identical to the batch's. Memory is one window.
    """

    def __init__(self, n: int, dt: float, crossing_phase: float = 0.0, nominal_period: float = GAIT_PERIOD,
                 initial_phase: float = 0.0):
        if int(n) != n or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        if not dt > 0 or not nominal_period > 0:
            raise ValueError(f"dt and nominal_period must be > 0, got {dt}, {nominal_period}")
        self.n, self.dt = int(n), float(dt)
        self.crossing_phase, self.nominal_period = float(crossing_phase), float(nominal_period)
        self.initial_phase = float(initial_phase % 1.0)
        self.window = max(int(round(self.nominal_period / self.dt)), 2)
        self.reset()

    def reset(self) -> None:
        self._t = 0
        # running sums of the last window + 1 samples, a ring (slot t % (window + 1) holds the sum to sample t - 1)
        self._csum = np.zeros((self.window + 1, self.n))
        self._prev = np.zeros(self.n)
        self._phase = np.full(self.n, self.initial_phase)
        self._period = np.full(self.n, self.nominal_period)
        self._last = np.full(self.n, np.nan)

    def update(self, sample: ArrayLike) -> NDArray[np.float64]:
        """Feed the next sample ``(n,)``; returns the phase ``(n,)`` in [0, 1) at it."""
        x = np.ascontiguousarray(sample, dtype=float).reshape(self.n)
        _track_phase(x, self._t, self.window, self.dt, self.crossing_phase, self.nominal_period,
                     self._csum, self._prev, self._phase, self._period, self._last)
        self._t += 1
        return self._phase.copy()


@njit(cache=True, fastmath=False)
def _track_phase(x, t, window, dt, crossing_phase, nominal_period, csum, prev, phase, period, last):
    """One :meth:`PhaseTracker.update` in place: the arithmetic of ``estimate_phase``'s kernel, row by row."""
    ring = csum.shape[0]
    lo = max(t + 1 - window, 0)
    lo_p, hi_p = 0.5 * nominal_period, 2 * nominal_period
    for i in range(x.shape[0]):
        total = csum[t % ring, i] + x[i]  # the running sum through sample t
        csum[(t + 1) % ring, i] = total
        value = x[i] - (total - csum[lo % ring, i]) / (t + 1 - lo)
        if t > 0:
            phase[i] = (phase[i] + dt / period[i]) % 1.0
            if t + 1 >= window and prev[i] < 0 and value >= 0:
                frac = value / (value - prev[i]) if value != prev[i] else 0.0
                t_cross = t * dt - dt * frac
                if np.isnan(last[i]) or t_cross - last[i] > 0.5 * period[i]:
                    if not np.isnan(last[i]):
                        period[i] = min(max(t_cross - last[i], lo_p), hi_p)
                    last[i] = t_cross
                    phase[i] = (crossing_phase + (t * dt - t_cross) / period[i]) % 1.0
        prev[i] = value


class OpenLoopCPG:
    """The paper's open-loop CPG with the project's target rule, stepped online (see the module docstring).

    ``genomes``: ``(n_genes,)`` or ``(P, n_genes)`` of ``gait``'s network, inside its
    bounds. A row whose CPG diverges gives NaN targets from then on (the caller decides:
    the simulator counts a failed rollout, the robot stops).
    """

    #: Open loop: its targets do not depend on the sensors (a simulator may step it ahead).
    reads_sensors: bool = False

    def __init__(self, genomes: ArrayLike, gait: str = "straight", *, control_period: float = CONTROL_PERIOD_V5,
                 cpg_dt: float = CPG_DT, cpg_warmup: float = CPG_WARMUP):
        for name, value in (("control_period", control_period), ("cpg_dt", cpg_dt)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
        if not (np.isfinite(cpg_warmup) and cpg_warmup >= 0):
            raise ValueError(f"cpg_warmup must be a finite number >= 0, got {cpg_warmup!r}")
        self.gait = gait
        self.net = paper_network(gait)
        self.rule = rule_for_gait(gait)
        self.genomes = self.net.validate(genomes, check_bounds=True)
        self.params = self.net.decode(self.genomes)
        self.n_population = int(self.genomes.shape[0])
        self.control_period, self.cpg_dt, self.cpg_warmup = float(control_period), float(cpg_dt), float(cpg_warmup)
        self.warmup_steps = int(round(self.cpg_warmup / self.cpg_dt))
        if abs(self.warmup_steps * self.cpg_dt - self.cpg_warmup) > 1e-9:
            raise ValueError(f"cpg_warmup {cpg_warmup!r} s is not a whole number of CPG steps of {cpg_dt!r} s")
        ratio = self.control_period / self.cpg_dt
        #: CPG steps per control tick when the period is a whole multiple of ``cpg_dt`` (no interpolation), else None.
        self.steps_per_tick: int | None = int(round(ratio)) if abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1 else None
        self._warm = None
        self._cold = True
        self._fresh = False
        self._adopted: NDArray[np.float64] | None = None
        self._adopted_state: CPGState | None = None
        self._online = None  # the CPG's one-step kernel call, made on the first single step
        self.reset()

    def reset(self) -> None:
        """Back to tick 0: the CPG warmed up to ``cpg_warmup`` (integrated once, on first use, then
        restored from a copy)."""
        if self._warm is not None and not self._fresh:
            self._state, self._phase, self._outputs, self._k, self._diverged = copy.deepcopy(self._warm)
        self.tick = 0
        self._fresh = True

    def warm_up(self) -> None:
        """Integrate (or read, :meth:`adopt_outputs`) the CPG's warm-up now rather than on the first tick (a
        robot's first control cycle must not pay for it); a no-op once done."""
        self._warm_up()

    def _warm_up(self) -> None:
        """Integrate the warm-up (once; every public entry calls this first)."""
        if not self._cold:
            return
        self._cold, fresh = False, self._fresh
        self._state = self.net.initial_state(self.n_population)
        self._phase = PhaseTracker(self.n_population, self.cpg_dt, self.rule.hip_crossing_phase)
        # CPG sample k (time k * cpg_dt) -> its outputs (P, 8), gait phase (P,) and diverged rows (P,)
        self._outputs: dict[int, tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]] = {}
        self._k = 0
        self._diverged = np.zeros(self.n_population, dtype=bool)
        self._advance_to(self.warmup_steps)
        self._forget_before(self.warmup_steps - 1)
        self._warm = copy.deepcopy((self._state, self._phase, self._outputs, self._k, self._diverged))
        self._fresh = fresh  # the warm state is tick 0's

    def adopt_outputs(self, outputs: ArrayLike, warm_state: CPGState | None = None) -> None:
        """Read CPG samples from ``outputs (P, T, 8)`` instead of integrating them again: the rows' open-loop
        outputs at samples ``1 .. T`` from the initial state (``CPGNetwork.simulate(genomes, T * cpg_dt,
        cpg_dt)``, as :class:`~nao_cpg_env.envs.evaluation.GenomeWalkEvaluator` computes them for the fit),
        finite; the targets are the same. Without ``warm_state`` every sample is read (open loop only; the
        controller cannot step past sample ``T``). With ``warm_state``, the CPG state at the end of the
        warm-up (sample ``warmup_steps``), only the warm-up is read and the CPG is integrated on from that
        state: any controller, feedback included (the warm-up has none). Before the first tick."""
        if warm_state is None and self.reads_sensors:
            raise ValueError(f"{type(self).__name__} reads its sensors: only its warm-up can be adopted (give warm_state)")
        if not self._cold:
            raise ValueError("adopt_outputs must come before the controller is stepped")
        y = np.asarray(outputs, dtype=float)
        shape = (self.n_population, len(self.net.oscillator_names))
        if y.ndim != 3 or (y.shape[0], y.shape[2]) != shape or y.shape[1] < self.warmup_steps + 1:
            raise ValueError(f"outputs must have shape ({shape[0]}, T > {self.warmup_steps}, {shape[1]}), got {y.shape}")
        if warm_state is not None:
            y = y[:, : self.warmup_steps]
            x, v = np.asarray(warm_state.x, dtype=float), np.asarray(warm_state.v, dtype=float)
            n = (self.n_population, len(self.net.neuron_names))
            if x.shape != n or v.shape != n or not (np.isfinite(x).all() and np.isfinite(v).all()):
                raise ValueError(f"warm_state must be finite CPG states of shape {n}, got {x.shape} and {v.shape}")
            self._adopted_state = CPGState(x.copy(), v.copy())
        if not np.all(np.isfinite(y)):
            raise ValueError("outputs must be finite (a diverged row cannot be adopted)")
        self._adopted = y

    @property
    def warmed_up(self) -> bool:
        """Whether the warm-up has been integrated (or adopted) yet: it is on the first tick."""
        return not self._cold

    @property
    def diverged(self) -> NDArray[np.bool_]:
        """Rows whose CPG has diverged (their targets are NaN)."""
        self._warm_up()
        return self._diverged.copy()

    def _advance_to(self, k: int, extra_input: NDArray[np.float64] | None = None) -> None:
        """Integrate the CPG until sample ``k`` exists (``extra_input (P, n_neurons)`` added to every
        step's tonic input), keeping each new sample's outputs and phase (the target rule is applied
        to the samples a tick reads, :meth:`_targets`)."""
        self._warm_up()
        self._fresh = False
        n = k - self._k
        if n <= 0:
            return
        if self._adopted is not None and (self._k < self._adopted.shape[1] or self._adopted_state is None):
            last = self._adopted.shape[1]
            if k > last and self._adopted_state is None:
                raise ValueError(f"CPG sample {k} is past the adopted outputs (samples 1..{last})")
            m = min(k, last) - self._k
            out = self._adopted[:, self._k : self._k + m]
            phases = np.stack([self._phase.update(out[:, i, _LEFT_HIP]) for i in range(m)], axis=1)
            self._store_samples(m, out, phases, np.zeros((self.n_population, m), dtype=bool))
            if self._k < last:
                return
            if self._adopted_state is not None:  # the warm-up's end: integrate on from its state
                self._state = self._adopted_state
            if k == self._k:
                return
            n = k - self._k
        n_out = len(self.net.oscillator_names)
        ys, phases = np.empty((self.n_population, n, n_out)), np.empty((self.n_population, n))
        dead = np.empty((self.n_population, n), dtype=bool)
        if extra_input is None and n > 1 and not self._diverged.any():
            # open loop: the block in one integration (the same steps as one at a time)
            state, out, div = self.net.steps(self._state, self.params, n, self.cpg_dt, return_status=True)
            if not div.any():
                for i in range(n):
                    phases[:, i] = self._phase.update(out[:, i, _LEFT_HIP])
                self._state = state
                dead[:] = False
                self._store_samples(n, out, phases, dead)
                return
        for i in range(n):
            if self._online is None:
                self._online = self.net.online_step(self.params, self.cpg_dt)
            state, y, div = self._online(self._state, extra_input)
            if not (div.any() or self._diverged.any()):  # no row diverged (yet): nothing to mask
                dead[:, i] = False
                phases[:, i] = self._phase.update(y[:, _LEFT_HIP])
                ys[:, i] = y
                self._state = state
                continue
            self._diverged |= div
            dead[:, i] = self._diverged
            phases[:, i] = self._phase.update(np.where(self._diverged, 0.0, y[:, _LEFT_HIP]))
            ys[:, i] = np.where(self._diverged[:, None], 0.0, y)
            # a diverged row cannot be stepped on: restart its state (its targets stay NaN)
            if div.any():
                fresh = self.net.initial_state(self.n_population)
                state = type(state)(np.where(self._diverged[:, None], fresh.x, state.x),
                                    np.where(self._diverged[:, None], fresh.v, state.v))
            self._state = state
        self._store_samples(n, ys, phases, dead)

    def _store_samples(self, n: int, outputs: NDArray[np.float64], phases: NDArray[np.float64],
                       dead: NDArray[np.bool_]) -> None:
        for i in range(n):
            self._outputs[self._k + 1 + i] = (outputs[:, i], phases[:, i], dead[:, i])
        self._k += n

    def _targets(self, ks: Sequence[int]) -> NDArray[np.float64]:
        """Leg targets ``(P, len(ks), 12)`` of samples ``ks`` (the rule works sample by sample, so a block
        equals one sample at a time); NaN for rows diverged by then."""
        if len(ks) == 1:
            y, phase, dead = (a[:, None] for a in self._outputs[ks[0]])
        else:
            y, phase, dead = (np.stack([self._outputs[k][j] for k in ks], axis=1) for j in range(3))
        targets = self.rule(y, phase)
        targets[dead] = np.nan
        return targets

    def _forget_before(self, k: int) -> None:
        # samples are kept one control tick longer than the targets need (a residual policy observes the last tick's)
        keep = k - (self.steps_per_tick or 1)
        for key in [key for key in self._outputs if key < keep]:
            del self._outputs[key]

    def output(self, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """CPG sample ``k``'s raw outputs ``(P, 8)`` (``CPG_JOINTS`` order; 0 for diverged rows) and the gait
        phase the target rule gave it ``(P,)``; samples from the last tick's on are kept."""
        self._warm_up()
        if k not in self._outputs:
            raise ValueError(f"CPG sample {k} is not kept (kept: {min(self._outputs, default=None)}..{self._k})")
        return self._outputs[k][:2]

    def sample_of_tick(self, tick: int) -> int:
        """The CPG sample whose targets tick ``tick`` gives (a whole number of CPG steps per tick only)."""
        if self.steps_per_tick is None:
            raise ValueError(f"control_period {self.control_period} s is not a whole number of CPG steps of {self.cpg_dt} s")
        return self.warmup_steps + tick * self.steps_per_tick

    def steps_ahead(self, n: int) -> NDArray[np.float64]:
        """The targets of the next ``n`` ticks at once, ``(P, n, 12)`` (equal to ``n`` calls of :meth:`step`
        without sensors; open loop only)."""
        if self.reads_sensors:
            raise ValueError(f"{type(self).__name__} reads its sensors: step it one tick at a time")
        if self.steps_per_tick is None:
            return np.stack([self.step(None) for _ in range(n)], axis=1)
        ks = self.warmup_steps + (self.tick + np.arange(n)) * self.steps_per_tick
        self._advance_to(int(ks[-1]))
        out = self._targets([int(k) for k in ks])
        self._forget_before(int(ks[-1]) - 1)
        self.tick += n
        return out

    def cpg_time(self, tick: int) -> float:
        """CPG time (s) the control tick ``tick`` follows."""
        return self.cpg_warmup + tick * self.control_period

    def feedback_input(self, sensors: Sensors | None) -> NDArray[np.float64] | None:
        """The sensory term added to the neurons' tonic input this tick, ``(P, n_neurons)``, or ``None``
        (open loop: this class)."""
        return None

    def feedback_reset(self, sensors: Sensors | None) -> None:
        """Change the CPG state at the start of this tick from the sensors (a phase reset); open loop: nothing."""

    def feedback_targets(self, targets: NDArray[np.float64], sensors: Sensors | None) -> NDArray[np.float64]:
        """This tick's leg targets ``(P, 12)`` after the joint-space reflexes (open loop: ``targets`` as given)."""
        return targets

    def step(self, sensors: Sensors | None = None) -> NDArray[np.float64]:
        """Leg targets ``(P, 12)`` of the next tick (:meth:`feedback_reset` first, then the CPG steps it
        integrates get :meth:`feedback_input`, then :meth:`feedback_targets`)."""
        out = self.advance_tick(sensors)
        out = out if out is not None else self._targets([self.sample_of_tick(self.tick - 1)])[:, 0]
        return self.feedback_targets(out, sensors)

    def advance_tick(self, sensors: Sensors | None = None) -> NDArray[np.float64] | None:
        """Integrate the CPG through the next tick (:meth:`feedback_reset`, :meth:`feedback_input`), the
        targets left to the caller: ``None`` where the tick is a CPG sample (:meth:`sample_of_tick`,
        :meth:`output`), else the tick's targets interpolated between two samples."""
        self._warm_up()
        n = self.tick
        self._fresh = False
        self.feedback_reset(sensors)
        extra = self.feedback_input(sensors)
        self.tick = n + 1
        if self.steps_per_tick is not None:
            k = self.warmup_steps + n * self.steps_per_tick
            self._advance_to(k, extra)
            self._forget_before(k - 1)
            return None
        pos = (self.warmup_steps * self.cpg_dt + n * self.control_period) / self.cpg_dt
        k0 = int(np.floor(pos + 1e-9))
        w = max(pos - k0, 0.0)
        self._advance_to(k0 + 1, extra)
        a, b = self._targets([k0 if k0 in self._outputs else k0 + 1, k0 + 1]).transpose(1, 0, 2)
        self._forget_before(k0)
        return (1.0 - w) * a + w * b


class StartBlend:
    """Half-cosine blend from ``start_pose`` into ``controller``'s targets over ``transition_time`` s
    (the simulator's start: ``(1 - a) start + a target``, ``a`` from 0 at tick 0 to 1).

    ``start_pose``: ``(12,)`` or ``(P, 12)``; :meth:`reset` may give a new one (the robot's
    measured pose).
    """

    def __init__(self, controller: Controller, start_pose: ArrayLike, transition_time: float = TRANSITION_TIME):
        if not (np.isfinite(transition_time) and transition_time >= 0):
            raise ValueError(f"transition_time must be a finite number >= 0, got {transition_time!r}")
        self.controller = controller
        self.control_period = controller.control_period
        self.n_population = controller.n_population
        self.transition_time = float(transition_time)
        self.start_pose = self._pose(start_pose)
        self.tick = 0

    def _pose(self, pose: ArrayLike) -> NDArray[np.float64]:
        p = np.asarray(pose, dtype=float)
        p = np.broadcast_to(p, (self.n_population, len(LEG_JOINTS))) if p.shape[-1:] == (len(LEG_JOINTS),) else None
        if p is None or not np.all(np.isfinite(p)):
            raise ValueError(f"start_pose must be finite leg angles of shape (12,) or ({self.n_population}, 12), got {np.shape(pose)}")
        return p.copy()

    def reset(self, start_pose: ArrayLike | None = None) -> None:
        if start_pose is not None:
            self.start_pose = self._pose(start_pose)
        self.controller.reset()
        self.tick = 0

    def blend_weight(self, tick: int) -> float:
        """``a`` at ``tick``."""
        if self.transition_time == 0:
            return 1.0
        return float(half_cosine_ramp(tick * self.control_period / self.transition_time))

    def step(self, sensors: Sensors | None = None) -> NDArray[np.float64]:
        target = self.controller.step(sensors)
        a = self.blend_weight(self.tick)
        self.tick += 1
        return target if a == 1.0 else (1.0 - a) * self.start_pose + a * target


# ---------------------------------------------------------------- sensory feedback
@dataclass(frozen=True)
class FeedbackKind:
    """One kind of sensory feedback: its gains (genes) in order, their bounds, and what it does."""

    name: str
    gain_names: tuple[str, ...]
    gain_bounds: tuple[tuple[float, float], ...]
    description: str
    #: A search's start: gains that do nothing (strengths 0) with the other gains at a sensible middle.
    neutral: tuple[float, ...] = ()


#: Gains of the attitude feedback, in gene order, and their bounds (per rad, per rad/s): a few times the
#: largest gain the shipped walkers survive a push with (docs/feedback.md, "Gain bounds").
ATTITUDE_GAIN_NAMES: tuple[str, ...] = ("k_roll", "k_roll_rate", "k_pitch", "k_pitch_rate")
ATTITUDE_GAIN_BOUNDS: tuple[tuple[float, float], ...] = ((-1.0, 1.0), (-0.2, 0.2), (-1.0, 1.0), (-0.2, 0.2))
#: Oscillators the attitude terms enter: torso roll -> the hip-roll ones, torso pitch -> the ankle-pitch ones.
ROLL_OSCILLATORS: tuple[str, ...] = ("lhr", "rhr")
PITCH_OSCILLATORS: tuple[str, ...] = ("lap", "rap")
#: Phase reset gains: how far the hip-pitch state moves to the nominal cycle's state at a heel strike (0: not at
#: all, 1: onto it); the gait phase that state has at a left heel strike (the right one's: + 0.5); and the
#: window: a strike resets only while the controller's gait phase is within this much of the target (the
#: phase-dependent form; 0.5: always), so that a foot's extra touches in mid-swing do not reset the cycle.
PHASE_RESET_GAIN_NAMES: tuple[str, ...] = ("reset_strength", "reset_phase", "reset_window")
PHASE_RESET_GAIN_BOUNDS: tuple[tuple[float, float], ...] = ((0.0, 1.0), (0.0, 1.0), (0.0, 0.5))
#: Load feedback gain: the input added to a leg's hip-pitch extensor per unit of that leg's share of the load.
LOAD_GAIN_NAMES: tuple[str, ...] = ("k_load",)
LOAD_GAIN_BOUNDS: tuple[tuple[float, float], ...] = ((-0.2, 0.2),)
#: Balance reflex gains (rad of joint target per rad of torso angle, per rad/s of its rate): torso roll into
#: both hip rolls (the hip strategy) and both ankle rolls (the ankle strategy), torso pitch into both ankle
#: pitches. Bounds as the attitude feedback's, for the same reason (docs/feedback.md).
BALANCE_GAIN_NAMES: tuple[str, ...] = ("k_hip_roll", "k_hip_roll_rate", "k_ankle_roll", "k_ankle_roll_rate",
                                       "k_ankle_pitch", "k_ankle_pitch_rate")
BALANCE_GAIN_BOUNDS: tuple[tuple[float, float], ...] = ((-1.0, 1.0), (-0.2, 0.2)) * 3
#: The attitude the balance reflex acts on is the torso angles' deviation from their running mean, an
#: exponential average over this many gait periods (so a walker's standing lean and slope are not fed back).
BALANCE_MEAN_PERIODS: float = 1.0
#: Foot-placement gains (rad of swing-hip target per rad of torso angle deviation, per rad/s): the swing leg's
#: hip roll and hip pitch move with the torso's roll and pitch so the foot lands where the body is going
#: (the stepping strategy); the swing ankle turns back by the same angle so the sole stays parallel.
STEP_GAIN_NAMES: tuple[str, ...] = ("k_step_roll", "k_step_roll_rate", "k_step_pitch", "k_step_pitch_rate")
STEP_GAIN_BOUNDS: tuple[tuple[float, float], ...] = ((-1.0, 1.0), (-0.2, 0.2)) * 2
#: Swing lift: from the tick a foot is unloaded while the other carries the load, that swing leg's knee flexes
#: by ``k_lift * sin(pi * t / lift_time)`` (``t`` the time since lift-off; nothing from ``lift_time`` on, so the
#: leg is the CPG's again for the touch-down; ``lift_time`` 0: no lift) and its hip and ankle pitch by half of
#: it each the other way: the leg shortens with the sole kept parallel and the swing foot clears the floor by
#: more (the unloaded leg's flexion of the load-regulated stance-to-swing transition: Duysens, Clarac & Cruse
#: 2000; Pearson 2004). ``lift_gate`` (rad/s): the lift is scaled by ``1 - |GyroscopeX| / lift_gate`` (none at and
#: past it; 0: never gated), so a torso rolling under a push brings the swing foot down rather than up.
LIFT_GAIN_NAMES: tuple[str, ...] = ("k_lift", "lift_time", "lift_gate")
LIFT_GAIN_BOUNDS: tuple[tuple[float, float], ...] = ((0.0, 0.6), (0.0, 1.5), (0.0, 2.0))
#: Steering: ``e`` the heading error (the integrated GyroscopeZ minus the gait's target yaw rate, from the
#: controller's start) and ``r`` the yaw-rate error; while one foot carries the load alone, HipYawPitch (one
#: motor for both legs) gets ``sigma * (k_heading * e + k_heading_rate * r)``, ``sigma`` +1 on the left stance
#: and -1 on the right (the stance hip turns the pelvis on the planted foot, as the circular gait's profile
#: does), and the swing leg's hip roll ``lateral_trim`` (its ankle roll the negative: the sole stays level), so
#: every step lands that far to the side and a walker that crabs sideways is trimmed back onto its course;
#: ``step_width`` turns each swing hip outward (left +, right -: NAO's roll axes turn the same way on both legs),
#: so the feet land further apart and do not touch.
STEER_GAIN_NAMES: tuple[str, ...] = ("k_heading", "k_heading_rate", "lateral_trim", "step_width")
STEER_GAIN_BOUNDS: tuple[tuple[float, float], ...] = ((-1.0, 1.0), (-0.2, 0.2), (-0.05, 0.05), (-0.05, 0.1))
#: The hip-pitch oscillators (left, right): the phase reset and the load feedback act on them.
HIP_PITCH_OSCILLATORS: tuple[str, ...] = ("lhp", "rhp")
#: A heel strike: a foot's FSR total rising through the walking metrics' loaded-foot force (N); the detector
#: re-arms once the force has fallen below this share of it (hysteresis against sensor noise).
HEEL_STRIKE_FORCE: float = LOAD_THRESHOLD
HEEL_STRIKE_REARM: float = 0.5
#: Samples of the nominal cycle: the CPG is recorded for this many gait periods after its warm-up.
NOMINAL_RECORD_PERIODS: float = 3.0

FEEDBACK_KINDS: dict[str, FeedbackKind] = {
    "attitude": FeedbackKind("attitude", ATTITUDE_GAIN_NAMES, ATTITUDE_GAIN_BOUNDS,
                             "torso roll/pitch and their rates into the hip-roll and ankle-pitch oscillators (Taga 1991)",
                             (0.0, 0.0, 0.0, 0.0)),
    "phase_reset": FeedbackKind("phase_reset", PHASE_RESET_GAIN_NAMES, PHASE_RESET_GAIN_BOUNDS,
                                "heel strike resets the hip-pitch oscillators toward the nominal cycle's state "
                                "(Aoi & Tsuchiya 2005; Righetti & Ijspeert 2006)", (0.0, 0.5, 0.25)),
    "load": FeedbackKind("load", LOAD_GAIN_NAMES, LOAD_GAIN_BOUNDS,
                         "a leg's share of the FSR load into its hip-pitch extensor: stance lasts longer under load",
                         (0.0,)),
    "balance": FeedbackKind("balance", BALANCE_GAIN_NAMES, BALANCE_GAIN_BOUNDS,
                            "torso roll and pitch (deviation from their running mean) and their rates straight into "
                            "the hip-roll, ankle-roll and ankle-pitch targets: the hip and ankle strategies "
                            "(Stephens 2007; Faber & Behnke 2007)", (0.0,) * 6),
    "step": FeedbackKind("step", STEP_GAIN_NAMES, STEP_GAIN_BOUNDS,
                         "torso roll and pitch (deviation from their running mean) and their rates into the swing "
                         "leg's hip roll and hip pitch, the swing sole kept parallel: foot placement (Raibert 1986; "
                         "Stephens 2007)", (0.0,) * 4),
    "lift": FeedbackKind("lift", LIFT_GAIN_NAMES, LIFT_GAIN_BOUNDS,
                         "the unloaded leg's knee flexes (hip and ankle pitch keep the sole parallel) while the other "
                         "foot carries the load, a half sine over lift_time from lift-off: swing clearance "
                         "(Duysens, Clarac & Cruse 2000; Pearson 2004)", (0.0, 0.5, 0.0)),
    "steer": FeedbackKind("steer", STEER_GAIN_NAMES, STEER_GAIN_BOUNDS,
                          "the integrated yaw rate's error against the gait's into the stance hip's HipYawPitch, and "
                          "a lateral trim and a step width of every swing foot: course holding (Raibert 1986; "
                          "Collins & Kuo 2013)",
                          (0.0, 0.0, 0.0, 0.0)),
}
#: Every feedback kind, in the order their gains are laid out when combined.
FEEDBACK_KIND_NAMES: tuple[str, ...] = tuple(FEEDBACK_KINDS)


def check_kinds(kinds: Sequence[str] | str) -> tuple[str, ...]:
    """Feedback kinds in canonical order (:data:`FEEDBACK_KIND_NAMES`); ``ValueError`` naming an unknown or doubled one."""
    kinds = (kinds,) if isinstance(kinds, str) else tuple(kinds)
    if not kinds:
        raise ValueError(f"no feedback kind given; choose from {', '.join(FEEDBACK_KIND_NAMES)}")
    for k in kinds:
        if k not in FEEDBACK_KINDS:
            raise ValueError(f"unknown feedback kind {k!r}; known: {', '.join(FEEDBACK_KIND_NAMES)}")
    if len(set(kinds)) != len(kinds):
        raise ValueError(f"a feedback kind is named twice in {list(kinds)}")
    return tuple(k for k in FEEDBACK_KIND_NAMES if k in kinds)


def gain_layout(kinds: Sequence[str] | str) -> tuple[tuple[str, ...], tuple[tuple[float, float], ...]]:
    """``(gain names, bounds)`` of ``kinds`` combined: each kind's gains, kinds in canonical order."""
    names: tuple[str, ...] = ()
    bounds: tuple[tuple[float, float], ...] = ()
    for k in check_kinds(kinds):
        names += FEEDBACK_KINDS[k].gain_names
        bounds += FEEDBACK_KINDS[k].gain_bounds
    return names, bounds


@dataclass(frozen=True)
class NominalCycle:
    """One settled cycle of each row's open-loop CPG, as states of some neurons by gait phase.

    ``phases (P, N)``: ascending gait phases in [0, 1) (the target rule's phase: ``hip_crossing_phase``
    at the upward crossing of the left hip pitch through its mean); ``states (P, N, 2 n)``: ``x`` then
    ``v`` of ``neurons`` at those phases (NaN rows: no settled cycle, e.g. a diverged CPG).
    """

    neurons: NDArray[np.intp]
    phases: NDArray[np.float64]
    states: NDArray[np.float64]

    def state_at(self, phase: ArrayLike) -> NDArray[np.float64]:
        """States ``(P, 2 n)`` at ``phase (P,)``: linear interpolation between samples, wrapping at 1."""
        phase = np.broadcast_to(np.asarray(phase, dtype=float) % 1.0, (self.phases.shape[0],))
        out = np.full((self.phases.shape[0], self.states.shape[2]), np.nan)
        for p in range(self.phases.shape[0]):
            ph = self.phases[p]
            if not np.all(np.isfinite(ph)):
                continue
            xp = np.concatenate([ph[-1:] - 1.0, ph, ph[:1] + 1.0])
            s = self.states[p]
            fp = np.concatenate([s[-1:], s, s[:1]])
            i = int(np.clip(np.searchsorted(xp, phase[p], side="right") - 1, 0, xp.size - 2))
            w = (phase[p] - xp[i]) / (xp[i + 1] - xp[i])
            out[p] = fp[i] if w == 0.0 else (1.0 - w) * fp[i] + w * fp[i + 1]
        return out


def record_nominal_cycle(net, params, state, dt: float, n_steps: int, crossing_phase: float,
                         neurons: NDArray[np.intp], hip_output: int = _LEFT_HIP) -> NominalCycle:
    """Step the open-loop CPG ``n_steps`` from ``state`` and keep its last full cycle (between the last two
    upward crossings of output ``hip_output`` through its mean over the record) as a :class:`NominalCycle`."""
    n_pop = params.r.shape[0]
    xs = np.empty((n_pop, n_steps, 2 * neurons.size))
    hip = np.empty((n_pop, n_steps))
    dead = np.zeros(n_pop, dtype=bool)
    for i in range(n_steps):
        state, y, div = net.step(state, params, dt, return_status=True)
        dead |= div
        if div.any():
            fresh = net.initial_state(n_pop)
            state = type(state)(np.where(dead[:, None], fresh.x, state.x), np.where(dead[:, None], fresh.v, state.v))
        xs[:, i] = np.concatenate([state.x[:, neurons], state.v[:, neurons]], axis=1)
        hip[:, i] = y[:, hip_output]
    m = n_steps
    phases = np.full((n_pop, m), np.nan)
    states = np.full((n_pop, m, 2 * neurons.size), np.nan)
    for p in range(n_pop):
        s = hip[p] - hip[p].mean()
        up = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0))
        if dead[p] or up.size < 2:
            continue
        a, b = up[-2], up[-1]
        t_cross = lambda k: k + s[k] / (s[k] - s[k + 1])  # fractional sample index of the crossing after sample k
        t0, t1 = t_cross(a), t_cross(b)
        idx = np.arange(a + 1, b + 1)  # samples in (t0, t1]
        ph = (crossing_phase + (idx - t0) / (t1 - t0)) % 1.0
        sel = np.argsort(ph, kind="stable")
        k = idx.size
        phases[p, :k], states[p, :k] = ph[sel], xs[p, idx[sel]]
        if k < m:  # pad with the last sample (a repeated phase adds nothing to the interpolation)
            phases[p, k:], states[p, k:] = phases[p, k - 1], states[p, k - 1]
    return NominalCycle(neurons, phases, states)


#: The joint-space reflexes, in the order they add to the targets, and the gains :func:`_reflex_rows` reads.
_REFLEX_KINDS: tuple[str, ...] = ("balance", "step", "lift", "steer")
_REFLEX_GAIN_NAMES: tuple[str, ...] = BALANCE_GAIN_NAMES + STEP_GAIN_NAMES + LIFT_GAIN_NAMES + STEER_GAIN_NAMES


@njit(cache=True, fastmath=False)
def _foot_totals(fsr, r):
    """Row ``r``'s FSR total per foot ``(left, right)`` of ``fsr (P, 8)`` (four sensors a foot), summed in order."""
    n = fsr.shape[1] // 2
    left, right = 0.0, 0.0
    for i in range(n):
        left += fsr[r, i]
        right += fsr[r, n + i]
    return left, right


@njit(cache=True, fastmath=False)
def _reflex_rows(on, g, angles, gyro, fsr, mean, swing_time, heading_error, balance_rate, control_period,
                 yaw_rate, targets, out, drops):
    """:meth:`FeedbackCPG.feedback_targets` row by row: ``out (P, 12)`` = ``targets`` plus the reflexes
    ``on (4,)`` (:data:`_REFLEX_KINDS`) with gains ``g (P, 17)`` (:data:`_REFLEX_GAIN_NAMES`); updates the
    attitude running ``mean (P, 2)``, ``swing_time (P, 2)`` and ``heading_error (P,)`` in place and counts each
    kind's dropped rows into ``drops (4,)``."""
    hr, ar, ap, hp, kp, hy = _HIP_ROLLS_A, _ANKLE_ROLLS_A, _ANKLE_PITCHES_A, _HIP_PITCHES_A, _KNEE_PITCHES_A, _HIP_YAW_PITCHES_A
    for r in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[r, j] = targets[r, j]
        a0, a1, w0, w1 = angles[r, 0], angles[r, 1], gyro[r, 0], gyro[r, 1]
        seen = np.isfinite(a0) and np.isfinite(a1) and np.isfinite(w0) and np.isfinite(w1)
        d0 = d1 = r0 = r1 = 0.0
        if seen:
            if not np.isfinite(mean[r, 0]):  # the first reading: the mean starts there
                mean[r, 0], mean[r, 1] = a0, a1
            else:
                mean[r, 0] += balance_rate * (a0 - mean[r, 0])
                mean[r, 1] += balance_rate * (a1 - mean[r, 1])
            d0, d1, r0, r1 = a0 - mean[r, 0], a1 - mean[r, 1], w0, w1
        force_l, force_r = _foot_totals(fsr, r)
        fsr_ok = np.isfinite(force_l) and np.isfinite(force_r)
        loaded_l = force_l >= HEEL_STRIKE_FORCE if fsr_ok else True
        loaded_r = force_r >= HEEL_STRIKE_FORCE if fsr_ok else True
        # a swing leg: its foot off the floor while the other is on it (no swing leg without finite FSR frames)
        swing = (not loaded_l and loaded_r, not loaded_r and loaded_l)  # left, right
        if on[0]:  # balance
            if not seen:
                drops[0] += 1
            roll_hip = g[r, 0] * d0 + g[r, 1] * r0
            roll_ankle = g[r, 2] * d0 + g[r, 3] * r0
            pitch_ankle = g[r, 4] * d1 + g[r, 5] * r1
            for leg in range(2):
                out[r, hr[leg]] += roll_hip
                out[r, ar[leg]] += roll_ankle
                out[r, ap[leg]] += pitch_ankle
        if on[1]:  # step
            ok = seen and fsr_ok
            if not ok:
                drops[1] += 1
            roll = g[r, 6] * d0 + g[r, 7] * r0
            pitch = g[r, 8] * d1 + g[r, 9] * r1
            for leg in range(2):
                s = 1.0 if swing[leg] and ok else 0.0
                leg_roll, leg_pitch = s * roll, s * pitch
                out[r, hr[leg]] += leg_roll
                out[r, ar[leg]] -= leg_roll
                out[r, hp[leg]] += leg_pitch
                out[r, ap[leg]] -= leg_pitch
        if on[2]:  # lift
            if not fsr_ok:
                drops[2] += 1
            gate = g[r, 12]  # rad/s of torso roll rate at which the lift is gone (0: never gated)
            w = abs(w0) if np.isfinite(w0) else 0.0
            scale = min(max(1.0 - w / gate, 0.0), 1.0) if gate > 0 else 1.0
            for leg in range(2):
                since = swing_time[r, leg] + control_period if swing_time[r, leg] >= 0 else 0.0
                t = since if swing[leg] else -1.0
                swing_time[r, leg] = t
                lift_time = g[r, 11]
                lifting = swing[leg] and t < lift_time  # lift_time 0: never
                lift = (np.sin(np.pi * (t / lift_time)) if lifting else 0.0) * g[r, 10]
                lift = lift * scale
                out[r, kp[leg]] += lift
                out[r, hp[leg]] -= 0.5 * lift
                out[r, ap[leg]] -= 0.5 * lift
        if on[3]:  # steer
            rate = gyro[r, 2] - yaw_rate
            ok = fsr_ok and np.isfinite(rate)
            if not ok:
                drops[3] += 1
                rate = 0.0
            heading_error[r] += rate * control_period
            s_l = 1.0 if swing[0] and ok else 0.0
            s_r = 1.0 if swing[1] and ok else 0.0
            turn = (s_r - s_l) * (g[r, 13] * heading_error[r] + g[r, 14] * rate)  # + while the left foot stands
            for leg in range(2):
                out[r, hy[leg]] += turn
            for leg in range(2):
                trim = (s_r if leg else s_l) * (g[r, 15] + g[r, 16] * _OUTWARD[leg])
                out[r, hr[leg]] += trim
                out[r, ar[leg]] -= trim


@njit(cache=True, fastmath=False)
def _neuron_input_rows(on, g, roll_signs, pitch_signs, load_extensor, angles, gyro, fsr, extra, drops):
    """:meth:`FeedbackCPG.feedback_input`'s terms row by row, added to ``extra (P, n_neurons)`` (zeros): the
    attitude term (``on[0]``, gains ``g[:, :4]`` in :data:`ATTITUDE_GAIN_NAMES` order) on the neurons'
    ``roll_signs`` / ``pitch_signs``, the load term (``on[1]``, ``g[:, 4]``) on the hip-pitch extensors
    ``load_extensor`` (left, right); each kind's dropped rows counted into ``drops (2,)``."""
    for r in range(extra.shape[0]):
        if on[0]:
            u = g[r, 0] * angles[r, 0] + g[r, 1] * gyro[r, 0]
            v = g[r, 2] * angles[r, 1] + g[r, 3] * gyro[r, 1]
            if np.isfinite(u) and np.isfinite(v):
                for j in range(extra.shape[1]):
                    extra[r, j] += u * roll_signs[j] + v * pitch_signs[j]
            else:  # a dropped reading (NaN), or an infinite one
                drops[0] += 1
        if on[1]:
            force_l, force_r = _foot_totals(fsr, r)
            total = force_l + force_r
            if not np.isfinite(total):
                drops[1] += 1
            elif total >= HEEL_STRIKE_FORCE:
                extra[r, load_extensor[0]] += g[r, 4] * (force_l / total)
                extra[r, load_extensor[1]] += g[r, 4] * (force_r / total)


class FeedbackCPG(OpenLoopCPG):
    """The CPG with sensory feedback of one or several :data:`FEEDBACK_KINDS` (sources: ``docs/feedback.md``).

    ``gains``: ``(n_gains,)`` or ``(P, n_gains)``, the kinds' gains one after the other in
    :data:`FEEDBACK_KIND_NAMES` order (:func:`gain_layout`), each inside its bounds. Per kind:

    - ``attitude``: ``u = k_roll * AngleX + k_roll_rate * GyroscopeX`` enters the hip-roll oscillators and
      ``v = k_pitch * AngleY + k_pitch_rate * GyroscopeY`` the ankle-pitch ones, ``-u`` on the extensor and
      ``+u`` on the flexor of each (an antagonist pair: the oscillator's output is pushed by ``-u``);
    - ``phase_reset``: when a foot's FSR total rises through :data:`HEEL_STRIKE_FORCE` (a heel strike), the
      hip-pitch oscillators' state ``s`` (``x`` and ``v`` of their four neurons) becomes
      ``s + reset_strength * (s_nominal(phi) - s)``, ``s_nominal`` the genome's own settled open-loop cycle
      (:class:`NominalCycle`) and ``phi = reset_phase`` for the left foot, ``reset_phase + 0.5`` for the right,
      if the gait phase the controller is at is within ``reset_window`` of ``phi`` (else nothing);
    - ``load``: ``k_load * F_leg / (F_left + F_right)`` (the leg's share of the FSR load; 0 while the total is
      under :data:`HEEL_STRIKE_FORCE`) enters that leg's hip-pitch extensor;
    - ``balance``, a reflex on the targets rather than the oscillators: with ``d`` the torso angles' deviation
      from their running mean (:data:`BALANCE_MEAN_PERIODS`) and ``w`` the gyro, both hip-roll targets get
      ``k_hip_roll * d_roll + k_hip_roll_rate * w_x``, both ankle-roll targets ``k_ankle_roll * d_roll +
      k_ankle_roll_rate * w_x`` and both ankle-pitch targets ``k_ankle_pitch * d_pitch + k_ankle_pitch_rate * w_y``;
    - ``step`` (foot placement): while one foot is unloaded and the other loaded, that swing leg's hip roll gets
      ``k_step_roll * d_roll + k_step_roll_rate * w_x`` and its hip pitch ``k_step_pitch * d_pitch +
      k_step_pitch_rate * w_y``, its ankle roll and pitch the negatives (the sole stays parallel);
    - ``lift`` (swing clearance): while one foot is unloaded and the other loaded, that swing leg's knee pitch
      gets ``+k_lift * sin(pi * t / lift_time)`` (``t`` since its lift-off, 0 from ``lift_time`` on) times
      ``max(0, 1 - |w_x| / lift_gate)`` (``lift_gate`` 0: 1), and its hip and ankle pitch minus half of that each
      (the leg shortens, the sole stays parallel);
    - ``steer`` (course holding): with ``e = integral(w_z - yaw_rate) dt`` since the start (``yaw_rate`` the gait's
      target, 0 for straight walking) and ``sigma`` +1 while only the left foot is loaded, -1 while only the
      right, both HipYawPitch targets get ``sigma * (k_heading * e + k_heading_rate * (w_z - yaw_rate))``, and the
      swing leg's hip roll ``lateral_trim`` plus ``step_width`` outward (``+`` left, ``-`` right; its ankle roll the
      negative).

    Zero gains give :class:`OpenLoopCPG` bit for bit. Sensor dropout: a kind whose readings are not finite
    for a row (NaN from a dropped IMU or FSR frame), or a tick without sensors, does nothing for that row
    that tick (it runs open loop until the sensor returns; a heel strike needs the foot seen unloaded again
    after an FSR dropout). ``dropouts[kind]`` counts the row-ticks.
    """

    reads_sensors = True

    def __init__(self, genomes: ArrayLike, gains: ArrayLike, gait: str = "straight",
                 kinds: Sequence[str] | str = FEEDBACK_KIND_NAMES, **kwargs):
        super().__init__(genomes, gait, **kwargs)
        self.kinds = check_kinds(kinds)
        self.gain_names, self.gain_bounds = gain_layout(self.kinds)
        self.n_gains = len(self.gain_names)
        self.gains = check_gains(gains, self.n_population, self.gain_names, self.gain_bounds)
        self.gain = {name: self.gains[:, j] for j, name in enumerate(self.gain_names)}
        names = self.net.neuron_names

        def signs(oscillators, flexor=1.0):  # -1 on each oscillator's extensor, +flexor on its flexor
            out = np.zeros(len(names))
            for o in oscillators:
                out[names.index(f"{o}_e")], out[names.index(f"{o}_f")] = -1.0, flexor
            return out

        self._roll_signs, self._pitch_signs = signs(ROLL_OSCILLATORS), signs(PITCH_OSCILLATORS)
        self._load_extensor = np.array([names.index(f"{o}_e") for o in HIP_PITCH_OSCILLATORS], dtype=np.int64)
        self.hip_neurons = np.array([names.index(f"{o}_{t}") for o in HIP_PITCH_OSCILLATORS for t in "ef"], dtype=np.intp)
        self.dropouts = {k: 0 for k in self.kinds}
        self._nominal: NominalCycle | None = None
        self.heel_strikes = np.zeros((self.n_population, 2), dtype=int)  # per row: left, right
        self.resets = np.zeros(self.n_population, dtype=int)  # heel strikes that reset (inside the window)
        self._armed = np.zeros((self.n_population, 2), dtype=bool)
        self._balance_rate = self.control_period / (BALANCE_MEAN_PERIODS * GAIT_PERIOD)
        self._attitude_mean = np.full((self.n_population, len(TORSO_ANGLE_NAMES)), np.nan)
        self._swing_time = np.full((self.n_population, 2), -1.0)  # s since each foot's lift-off (-1: not swinging)
        spec = gait_spec(self.gait)
        self.target_yaw_rate = 2.0 * spec.yaw_per_step / spec.period  # rad/s the gait's heading turns at
        self.heading_error = np.zeros(self.n_population)  # rad: the integrated yaw-rate error (steer)
        self._reflex_kinds = tuple(k for k in _REFLEX_KINDS if k in self.kinds)  # on the targets
        self._reflex_on = np.array([k in self.kinds for k in _REFLEX_KINDS])
        self._input_on = np.array([k in self.kinds for k in ("attitude", "load")])
        self._input_gains = self._gain_columns(ATTITUDE_GAIN_NAMES + LOAD_GAIN_NAMES)
        self._reflex_gains = self._gain_columns(_REFLEX_GAIN_NAMES)

    def _gain_columns(self, names: tuple[str, ...]) -> NDArray[np.float64]:
        """``(P, len(names))``: the gains ``names`` in that order, for a compiled pass; 0 for an absent kind's."""
        out = np.zeros((self.n_population, len(names)))
        for j, name in enumerate(names):
            if name in self.gain:
                out[:, j] = self.gain[name]
        return out

    @property
    def nominal(self) -> NominalCycle | None:
        """The genome's settled open-loop cycle the phase reset pulls towards (``None`` without that kind)."""
        self._warm_up()
        return self._nominal

    def _warm_up(self) -> None:
        cold = self._cold
        super()._warm_up()
        if cold and "phase_reset" in self.kinds:  # recorded from the warm state, once
            n = int(round(NOMINAL_RECORD_PERIODS * GAIT_PERIOD / self.cpg_dt))
            self._nominal = record_nominal_cycle(self.net, self.params, self._warm[0], self.cpg_dt, n,
                                                 self.rule.hip_crossing_phase, self.hip_neurons)

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "_armed"):
            self._armed[:] = False
            self.heel_strikes[:] = 0
            self.resets[:] = 0
            self.dropouts = {k: 0 for k in self.kinds}
            self._attitude_mean[:] = np.nan
            self._swing_time[:] = -1.0
            self.heading_error[:] = 0.0

    def feedback_targets(self, targets: NDArray[np.float64], sensors: Sensors | None) -> NDArray[np.float64]:
        reflexes = self._reflex_kinds
        if not reflexes:
            return targets
        if sensors is None:
            for k in reflexes:
                self._drop(k, np.ones(self.n_population, dtype=bool))
            return targets
        self._check_rows(sensors)
        out = np.empty_like(targets, dtype=float)
        drops = np.zeros(len(_REFLEX_KINDS), dtype=np.int64)
        _reflex_rows(self._reflex_on, self._reflex_gains, sensors.torso_angles, sensors.gyro, sensors.fsr,
                     self._attitude_mean, self._swing_time, self.heading_error, self._balance_rate,
                     self.control_period, self.target_yaw_rate, np.asarray(targets, dtype=float), out, drops)
        for kind, n in zip(_REFLEX_KINDS, drops):
            if kind in self.dropouts:
                self.dropouts[kind] += int(n)
        return out

    @staticmethod
    def foot_forces(sensors: Sensors) -> NDArray[np.float64]:
        """FSR total per foot ``(P, 2)``, left then right (NaN where any of its four FSRs is)."""
        return sensors.fsr.reshape(-1, 2, len(FSR_NAMES) // 2).sum(axis=2)

    def _drop(self, kind: str, bad: NDArray[np.bool_]) -> None:
        self.dropouts[kind] += int(np.count_nonzero(bad))

    def feedback_reset(self, sensors: Sensors | None) -> None:
        if "phase_reset" not in self.kinds:
            return
        if sensors is None:
            self._drop("phase_reset", np.ones(self.n_population, dtype=bool))
            self._armed[:] = False
            return
        self._check_rows(sensors)
        force = self.foot_forces(sensors)
        seen = np.isfinite(force)
        self._drop("phase_reset", ~seen.all(axis=1))
        strike = self._armed & seen & (force >= HEEL_STRIKE_FORCE)
        self._armed = seen & np.where(self._armed, ~strike, force < HEEL_STRIKE_REARM * HEEL_STRIKE_FORCE)
        self.heel_strikes += strike
        s = self.gain["reset_strength"]
        rows = np.flatnonzero(strike.any(axis=1) & (s > 0) & ~self._diverged)
        if rows.size == 0:
            return
        left = strike[rows, 0]  # both at once: the left one
        phase = np.zeros(self.n_population)
        phase[rows] = (self.gain["reset_phase"][rows] + np.where(left, 0.0, 0.5)) % 1.0
        now = self._phase._phase[rows]  # the gait phase the target rule is at
        off = np.abs((now - phase[rows] + 0.5) % 1.0 - 0.5)
        target = self.nominal.state_at(phase)[rows]
        ok = np.all(np.isfinite(target), axis=1) & (off <= self.gain["reset_window"][rows])
        self.resets += np.bincount(rows[ok], minlength=self.n_population)
        rows, target = rows[ok], target[ok]
        h, n = self.hip_neurons, self.hip_neurons.size
        x, v = self._state.x.copy(), self._state.v.copy()
        k = s[rows, None]
        x[np.ix_(rows, h)] += k * (target[:, :n] - x[np.ix_(rows, h)])
        v[np.ix_(rows, h)] += k * (target[:, n:] - v[np.ix_(rows, h)])
        self._state = type(self._state)(x, v)

    def _check_rows(self, sensors: Sensors) -> None:
        if sensors.n_population != self.n_population:
            raise ValueError(f"sensors for {sensors.n_population} rows, the controller has {self.n_population}")

    def feedback_input(self, sensors: Sensors | None) -> NDArray[np.float64] | None:
        extra = np.zeros((self.n_population, len(self.net.neuron_names)))
        if sensors is None:
            for kind in self.kinds:
                if kind in ("attitude", "load"):  # the kinds with a neuron input (the others count their own)
                    self._drop(kind, np.ones(self.n_population, dtype=bool))
            return extra
        self._check_rows(sensors)
        if self._input_on.any():
            drops = np.zeros(2, dtype=np.int64)
            _neuron_input_rows(self._input_on, self._input_gains, self._roll_signs, self._pitch_signs,
                               self._load_extensor, sensors.torso_angles, sensors.gyro,
                               sensors.fsr, extra, drops)
            for kind, n in zip(("attitude", "load"), drops):
                if kind in self.dropouts:
                    self.dropouts[kind] += int(n)
        return extra


class AttitudeFeedbackCPG(FeedbackCPG):
    """:class:`FeedbackCPG` with the attitude (vestibular) feedback only (Taga 1991, Matsuoka 1985):
    ``gains`` in :data:`ATTITUDE_GAIN_NAMES` order."""

    def __init__(self, genomes: ArrayLike, gains: ArrayLike, gait: str = "straight", **kwargs):
        super().__init__(genomes, gains, gait, kinds=("attitude",), **kwargs)


class PhaseResetCPG(FeedbackCPG):
    """:class:`FeedbackCPG` with the phase reset at heel strike only (Aoi & Tsuchiya 2005): ``gains`` in
    :data:`PHASE_RESET_GAIN_NAMES` order."""

    def __init__(self, genomes: ArrayLike, gains: ArrayLike, gait: str = "straight", **kwargs):
        super().__init__(genomes, gains, gait, kinds=("phase_reset",), **kwargs)


class LoadFeedbackCPG(FeedbackCPG):
    """:class:`FeedbackCPG` with the load feedback only: ``gains`` in :data:`LOAD_GAIN_NAMES` order."""

    def __init__(self, genomes: ArrayLike, gains: ArrayLike, gait: str = "straight", **kwargs):
        super().__init__(genomes, gains, gait, kinds=("load",), **kwargs)


class BalanceReflexCPG(FeedbackCPG):
    """:class:`FeedbackCPG` with the balance reflex only (joint-space hip and ankle strategies): ``gains`` in
    :data:`BALANCE_GAIN_NAMES` order."""

    def __init__(self, genomes: ArrayLike, gains: ArrayLike, gait: str = "straight", **kwargs):
        super().__init__(genomes, gains, gait, kinds=("balance",), **kwargs)


def check_gains(gains: ArrayLike, n_population: int, names: tuple[str, ...],
                bounds: tuple[tuple[float, float], ...]) -> NDArray[np.float64]:
    """Feedback gains as ``(n_population, len(names))``, or ``ValueError`` naming the wrong one."""
    g = np.asarray(gains, dtype=float)
    if g.ndim == 1:
        g = g[None, :]
    if g.ndim != 2 or g.shape[1] != len(names):
        raise ValueError(f"feedback gains must have {len(names)} entries ({', '.join(names)}), got shape {np.shape(gains)}")
    if g.shape[0] == 1:
        g = np.repeat(g, n_population, axis=0)
    if g.shape[0] != n_population:
        raise ValueError(f"feedback gains for {g.shape[0]} rows, the genomes have {n_population}")
    for j, (name, (lo, hi)) in enumerate(zip(names, bounds)):
        bad = ~np.isfinite(g[:, j]) | (g[:, j] < lo) | (g[:, j] > hi)
        if bad.any():
            raise ValueError(f"feedback gain {name} = {float(g[bad, j][0])!r} (row {int(np.flatnonzero(bad)[0])}) is not in [{lo}, {hi}]")
    return g.copy()
