"""A residual policy on the controller seam: ``NaoCPGResidual-v0``'s policy stepped inside the batched physics.

:class:`ResidualCPG` is the open-loop CPG plus a policy's bounded corrections of its 8
outputs, built from :class:`~nao_cpg_env.controllers.Sensors` as the residual env builds its
observation (same 49 entries, same order), so a policy trained there runs on the
robustness benchmark's batched path (:class:`ResidualSpec`). The policy is any callable
``obs (n, 49) -> actions (n, 8)`` in [-1, 1] (``optimizers.rl.load_policy`` gives one from a
``model.zip``), so this module needs neither torch nor SB3.

Timing: tick ``j`` is computed one control period before command ``j`` is reached
(:mod:`nao_cpg_env.envs.closed_loop`), from the sensors and CPG sample of that time; its
residual is added to the CPG sample at the period's end, so that with a zero residual the
targets are :class:`~nao_cpg_env.controllers.OpenLoopCPG`'s at the same period exactly.
``NaoCPGResidual-v0`` steps this same controller through the same
:class:`~nao_cpg_env.envs.closed_loop.ControllerStepper` (one simulation, the agent's action
as the policy), so a policy sees in training the observations, command ramps and rate limit
it meets on the benchmark.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.controllers import FeedbackCPG, OpenLoopCPG, Sensors, check_gains, check_kinds, gain_layout
from nao_cpg_env.envs.evaluation import CPG_DT, CPG_WARMUP
from nao_cpg_env._checks import whole_steps
from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.paper import GAITS

#: Control period of the residual policy (one ``NaoCPGResidual-v0`` step), seconds.
CONTROL_DT: float = 0.02
#: Bound of the residual added to each CPG joint target, radians.
RESIDUAL_SCALE: float = 0.15
#: Length of the policy's observation (the table in ``NaoCPGResidual-v0``'s docstring).
OBSERVATION_SIZE: int = 49
#: ``policy(obs (n, 49)) -> actions (n, 8)`` in [-1, 1] (values outside are clipped, as the env clips them).
ResidualPolicy = Callable[[NDArray[np.float64]], NDArray]
#: Policy calls are made one at a time: a policy need not be thread-safe (an SB3 model's ``predict`` is not:
#: two threads' batches can come back swapped), and the benchmark walks its sub-batches on threads.
_POLICY_LOCK = threading.Lock()


class ResidualCPG:
    """The CPG of ``genomes`` (``(n_genes,)`` or ``(P, n_genes)``) with ``policy``'s residuals
    (``residual_scale * a`` rad on the 8 CPG outputs), one policy call per control period for the
    whole population.

    The CPG under the policy is :class:`~nao_cpg_env.controllers.OpenLoopCPG`, or with feedback
    ``kinds`` and their ``gains`` a :class:`~nao_cpg_env.controllers.FeedbackCPG` stepped on the
    same sensors at the same period (:attr:`base`). A row whose sensors are missing or not finite
    this tick (a dropout) gets no residual that tick (the CPG's own target: the documented
    fallback); :attr:`fallbacks` counts the row-ticks. A row whose CPG diverges gets NaN targets
    (the simulator records a failed run). The last observation is kept in :attr:`last_observation`.
    """

    reads_sensors: bool = True

    def __init__(self, genomes: ArrayLike, gait: str, policy: ResidualPolicy, *, residual_scale: float = RESIDUAL_SCALE,
                 control_period: float = CONTROL_DT, cpg_dt: float = CPG_DT, cpg_warmup: float = CPG_WARMUP,
                 kinds: Sequence[str] = (), gains: ArrayLike | None = None):
        if gait not in GAITS:
            raise ValueError(f"unknown gait {gait!r} (known: {', '.join(GAITS)})")
        if not callable(policy):
            raise ValueError(f"policy must be a callable obs (n, {OBSERVATION_SIZE}) -> actions (n, 8), got {type(policy).__name__}")
        if not (np.isfinite(residual_scale) and residual_scale >= 0):
            raise ValueError(f"residual_scale must be a finite number >= 0, got {residual_scale!r}")
        # ticks must be CPG samples (the residual is added to one), and tick 0 needs the sample a period before
        steps_per_tick = whole_steps(control_period, cpg_dt, "control_period", "cpg_dt")
        warmup_steps = whole_steps(cpg_warmup, cpg_dt, "cpg_warmup", "cpg_dt", allow_zero=True)
        if warmup_steps < steps_per_tick:
            raise ValueError(f"cpg_warmup ({cpg_warmup} s) must be at least one control period ({control_period} s)")
        timing = dict(control_period=control_period, cpg_dt=cpg_dt, cpg_warmup=cpg_warmup)
        if kinds:
            if gains is None:
                raise ValueError(f"feedback kinds {list(kinds)} need their gains")
            self.base: OpenLoopCPG = FeedbackCPG(genomes, gains, gait, kinds=kinds, **timing)
        else:
            self.base = OpenLoopCPG(genomes, gait, **timing)
        self.gait, self.policy = gait, policy
        self.kinds = tuple(getattr(self.base, "kinds", ()))
        self.rule = self.base.rule
        self.genomes = self.base.genomes
        self.n_population = self.base.n_population
        self.residual_scale = float(residual_scale)
        self.control_period, self.cpg_dt, self.cpg_warmup = float(control_period), float(cpg_dt), float(cpg_warmup)
        self.reset()

    def reset(self) -> None:
        """Back to tick 0 (the CPG warmed up once, then restored)."""
        self.base.reset()
        self._observed: tuple[Sensors, int, NDArray[np.float64]] | None = None
        self.fallbacks = 0
        self.last_observation: NDArray[np.float64] | None = None

    @property
    def tick(self) -> int:
        return self.base.tick

    @property
    def diverged(self) -> NDArray[np.bool_]:
        """Rows whose CPG has diverged (their targets are NaN)."""
        return self.base.diverged

    def _last_sample(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The CPG outputs and phase of the last tick's sample (the one the robot is moving to)."""
        return self.base.output(self.base.sample_of_tick(self.tick - 1))

    @property
    def phase(self) -> NDArray[np.float64]:
        """The gait phase each row's target rule is at, in [0, 1)."""
        return self._last_sample()[1].copy()

    def observation(self, sensors: Sensors) -> NDArray[np.float64]:
        """``NaoCPGResidual-v0``'s observation ``(P, 49)`` of this tick's sensors and CPG sample (built once
        per tick and sensors object: the env and the tick read the same)."""
        cached = self._observed
        if cached is not None and cached[0] is sensors and cached[1] == self.tick:
            return cached[2]
        missing = [n for n in ("joint_velocities", "torso_quaternion") if getattr(sensors, n) is None]
        if missing:
            raise ValueError(f"a residual policy observes {' and '.join(missing)}: the sensors do not carry them "
                             "(the simulator's ControllerStepper does; NAOqi readings do not)")
        if sensors.n_population != self.n_population:
            raise ValueError(f"sensors for {sensors.n_population} rows, the controller has {self.n_population}")
        y, phase = self._last_sample()
        quat = np.where(sensors.torso_quaternion[:, :1] < 0, -sensors.torso_quaternion, sensors.torso_quaternion)
        angle = 2.0 * np.pi * phase
        obs = np.concatenate([sensors.joint_angles, sensors.joint_velocities, quat, sensors.gyro, sensors.fsr,
                              np.sin(angle)[:, None], np.cos(angle)[:, None], y], axis=1)
        self._observed = (sensors, self.tick, obs)
        return obs

    def step(self, sensors: Sensors | None) -> NDArray[np.float64]:
        """Leg targets ``(P, 12)`` of the next tick: the CPG one period on, plus the policy's residual."""
        residual = np.zeros((self.n_population, len(CPG_JOINTS)))
        if sensors is not None:
            obs = self.observation(sensors)
            self.last_observation = obs
            ok = np.all(np.isfinite(obs), axis=1) & ~self.base.diverged
            self.fallbacks += int(self.n_population - ok.sum())
            if ok.any():
                with _POLICY_LOCK:
                    a = np.asarray(self.policy(obs[ok]), dtype=float)
                if a.shape != (int(ok.sum()), len(CPG_JOINTS)):
                    raise ValueError(f"the policy returned actions of shape {a.shape}, expected ({int(ok.sum())}, {len(CPG_JOINTS)})")
                bad = ~np.all(np.isfinite(a), axis=1)
                if bad.any():
                    raise ValueError(f"the policy returned non-finite actions for row(s) {np.flatnonzero(ok)[bad].tolist()}")
                residual[ok] = self.residual_scale * np.clip(a, -1.0, 1.0)
        else:
            self.fallbacks += self.n_population
        tick = self.tick
        self.base.advance_tick(sensors)  # the CPG one period on (with its feedback, if any)
        y, phase = self.base.output(self.base.sample_of_tick(tick))
        targets = self.base.feedback_targets(self.rule(y + residual, phase), sensors)
        targets[self.base.diverged] = np.nan
        return targets


@dataclass(frozen=True)
class ResidualSpec:
    """A residual policy and the genome it corrects, as the robustness benchmark takes a controller
    (:func:`nao_cpg_env.robustness.run_controller`): closed loop; with feedback ``kinds`` and ``gains``
    the CPG under the policy is that feedback CPG (``gain_names`` follow from the kinds)."""

    gait: str
    genome: NDArray[np.float64]
    policy: ResidualPolicy
    residual_scale: float = RESIDUAL_SCALE
    control_period: float = CONTROL_DT
    provenance: dict[str, Any] = field(default_factory=dict)
    kinds: tuple[str, ...] = ()
    gains: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    gain_names: tuple[str, ...] = ()
    closed_loop: bool = True

    def __post_init__(self) -> None:
        kinds = check_kinds(self.kinds) if self.kinds else ()
        object.__setattr__(self, "kinds", kinds)
        names, bounds = gain_layout(kinds) if kinds else ((), ())
        object.__setattr__(self, "gains", check_gains(self.gains, 1, names, bounds)[0] if kinds else np.zeros(0))
        object.__setattr__(self, "gain_names", names)

    def make(self, genomes: ArrayLike | None = None, gains: ArrayLike | None = None, **kwargs) -> ResidualCPG:
        """The :class:`ResidualCPG` of ``genomes`` (default the spec's) over the spec's feedback CPG (``gains``
        rows, default the spec's) or open-loop CPG; ``kwargs``: ``cpg_dt``, ``cpg_warmup``."""
        kwargs.setdefault("control_period", self.control_period)
        if self.kinds:
            kwargs.update(kinds=self.kinds, gains=self.gains if gains is None else gains)
        return ResidualCPG(self.genome if genomes is None else genomes, self.gait, self.policy,
                           residual_scale=self.residual_scale, **kwargs)

    def record(self) -> dict[str, Any]:
        """What a benchmark payload says of the controller."""
        return {"residual_scale": self.residual_scale, "control_period": self.control_period, **self.provenance}
