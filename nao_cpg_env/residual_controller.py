"""A residual policy on the controller seam: ``NaoCPGResidual-v0``'s policy stepped inside the batched physics.

:class:`ResidualCPG` is the open-loop CPG plus a policy's bounded corrections of its 8
outputs, built from :class:`~nao_cpg_env.controllers.Sensors` as the residual env builds its
observation (same 49 entries, same order), so a policy trained there runs on the
robustness benchmark's batched path (:class:`ResidualSpec`). The policy is any callable
``obs (n, 49) -> actions (n, 8)`` in [-1, 1] (``optimizers.rl.load_policy`` gives one from a
``model.zip``), so this module needs neither torch nor SB3.

Timing against the env: tick ``j`` is computed one control period before command ``j`` is
reached (:mod:`nao_cpg_env.envs.closed_loop`), from the sensors and CPG sample of that time,
as the env's step at that time; its residual is added to the CPG sample at the period's end,
so that with a zero residual the targets are :class:`~nao_cpg_env.controllers.OpenLoopCPG`'s
at the same period exactly. The env holds each command over its period; the seam ramps
to it (NAO's timed commands), so the residual reaches the joints half a period later on
average than in training.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.controllers import PhaseTracker, Sensors
from nao_cpg_env.envs.evaluation import CPG_DT, CPG_WARMUP
from nao_cpg_env.envs.residual import CONTROL_DT, OBSERVATION_SIZE, RESIDUAL_SCALE, whole_steps
from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.networks import paper_network
from nao_cpg_env.paper import GAITS
from nao_cpg_env.targets import rule_for_gait

#: ``policy(obs (n, 49)) -> actions (n, 8)`` in [-1, 1] (values outside are clipped, as the env clips them).
ResidualPolicy = Callable[[NDArray[np.float64]], NDArray]

_LEFT_HIP = CPG_JOINTS.index("LHipPitch")


class ResidualCPG:
    """The open-loop CPG of ``genomes`` (``(n_genes,)`` or ``(P, n_genes)``) with ``policy``'s residuals
    (``residual_scale * a`` rad on the 8 CPG outputs), one policy call per control period for the
    whole population.

    A row whose sensors are missing or not finite this tick (a dropout) gets no residual that tick
    (the open-loop CPG's target: the documented fallback); :attr:`fallbacks` counts the row-ticks.
    A row whose CPG diverges gets NaN targets (the simulator records a failed run). The last
    observation is kept in :attr:`last_observation`.
    """

    reads_sensors: bool = True

    def __init__(self, genomes: ArrayLike, gait: str, policy: ResidualPolicy, *, residual_scale: float = RESIDUAL_SCALE,
                 control_period: float = CONTROL_DT, cpg_dt: float = CPG_DT, cpg_warmup: float = CPG_WARMUP):
        if gait not in GAITS:
            raise ValueError(f"unknown gait {gait!r} (known: {', '.join(GAITS)})")
        if not callable(policy):
            raise ValueError(f"policy must be a callable obs (n, {OBSERVATION_SIZE}) -> actions (n, 8), got {type(policy).__name__}")
        if not (np.isfinite(residual_scale) and residual_scale >= 0):
            raise ValueError(f"residual_scale must be a finite number >= 0, got {residual_scale!r}")
        self.steps_per_tick = whole_steps(control_period, cpg_dt, "control_period", "cpg_dt")
        warmup_steps = whole_steps(cpg_warmup, cpg_dt, "cpg_warmup", "cpg_dt", allow_zero=True)
        if warmup_steps < self.steps_per_tick:
            raise ValueError(f"cpg_warmup ({cpg_warmup} s) must be at least one control period ({control_period} s)")
        self.gait, self.policy = gait, policy
        self.net = paper_network(gait)
        self.rule = rule_for_gait(gait)
        self.genomes = self.net.validate(genomes, check_bounds=True)
        self.params = self.net.decode(self.genomes)
        self.n_population = int(self.genomes.shape[0])
        self.residual_scale = float(residual_scale)
        self.control_period, self.cpg_dt, self.cpg_warmup = float(control_period), float(cpg_dt), float(cpg_warmup)
        self._start_steps = warmup_steps - self.steps_per_tick  # tick 0 is computed one period before the walk
        self._warm = None
        self.reset()

    def reset(self) -> None:
        """Back to tick 0: the CPG at ``cpg_warmup - control_period`` s (integrated once, then restored)."""
        if self._warm is None:
            self._state = self.net.initial_state(self.n_population)
            self._tracker = PhaseTracker(self.n_population, self.cpg_dt, self.rule.hip_crossing_phase)
            self._y = np.zeros((self.n_population, len(CPG_JOINTS)))
            self._phase = np.full(self.n_population, self._tracker.initial_phase)
            self._diverged = np.zeros(self.n_population, dtype=bool)
            self._advance(self._start_steps)
            self._warm = copy.deepcopy((self._state, self._tracker, self._y, self._phase, self._diverged))
        self._state, self._tracker, self._y, self._phase, self._diverged = copy.deepcopy(self._warm)
        self.tick = 0
        self.fallbacks = 0
        self.last_observation: NDArray[np.float64] | None = None

    def _advance(self, n: int) -> None:
        for _ in range(n):
            state, y, div = self.net.step(self._state, self.params, self.cpg_dt, return_status=True)
            self._diverged |= div
            if div.any():  # a diverged row cannot be stepped on: restart its state (its targets stay NaN)
                fresh = self.net.initial_state(self.n_population)
                state = type(state)(np.where(self._diverged[:, None], fresh.x, state.x),
                                    np.where(self._diverged[:, None], fresh.v, state.v))
            self._state = state
            self._y = np.where(self._diverged[:, None], 0.0, y)
            self._phase = self._tracker.update(self._y[:, _LEFT_HIP])

    def observation(self, sensors: Sensors) -> NDArray[np.float64]:
        """``NaoCPGResidual-v0``'s observation ``(P, 49)`` of this tick's sensors and CPG sample."""
        missing = [n for n in ("joint_velocities", "torso_quaternion") if getattr(sensors, n) is None]
        if missing:
            raise ValueError(f"a residual policy observes {' and '.join(missing)}: the sensors do not carry them "
                             "(the simulator's ControllerStepper does; NAOqi readings do not)")
        if sensors.n_population != self.n_population:
            raise ValueError(f"sensors for {sensors.n_population} rows, the controller has {self.n_population}")
        quat = np.where(sensors.torso_quaternion[:, :1] < 0, -sensors.torso_quaternion, sensors.torso_quaternion)
        angle = 2.0 * np.pi * self._phase
        return np.concatenate([sensors.joint_angles, sensors.joint_velocities, quat, sensors.gyro, sensors.fsr,
                               np.sin(angle)[:, None], np.cos(angle)[:, None], self._y], axis=1)

    def step(self, sensors: Sensors | None) -> NDArray[np.float64]:
        """Leg targets ``(P, 12)`` of the next tick: the CPG one period on, plus the policy's residual."""
        residual = np.zeros((self.n_population, len(CPG_JOINTS)))
        if sensors is not None:
            obs = self.observation(sensors)
            self.last_observation = obs
            ok = np.all(np.isfinite(obs), axis=1) & ~self._diverged
            self.fallbacks += int(self.n_population - ok.sum())
            if ok.any():
                a = np.asarray(self.policy(obs[ok]), dtype=float)
                if a.shape != (int(ok.sum()), len(CPG_JOINTS)):
                    raise ValueError(f"the policy returned actions of shape {a.shape}, expected ({int(ok.sum())}, {len(CPG_JOINTS)})")
                bad = ~np.all(np.isfinite(a), axis=1)
                if bad.any():
                    raise ValueError(f"the policy returned non-finite actions for row(s) {np.flatnonzero(ok)[bad].tolist()}")
                residual[ok] = self.residual_scale * np.clip(a, -1.0, 1.0)
        else:
            self.fallbacks += self.n_population
        self._advance(self.steps_per_tick)
        targets = self.rule(self._y + residual, self._phase)
        targets[self._diverged] = np.nan
        self.tick += 1
        return targets


@dataclass(frozen=True)
class ResidualSpec:
    """A residual policy and the genome it corrects, as the robustness benchmark takes a controller
    (:func:`nao_cpg_env.robustness.run_controller`): closed loop, no feedback gains."""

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

    def make(self, genomes: ArrayLike | None = None, gains: ArrayLike | None = None, **kwargs) -> ResidualCPG:
        """The :class:`ResidualCPG` of ``genomes`` (default the spec's); ``kwargs``: ``cpg_dt``, ``cpg_warmup``."""
        kwargs.setdefault("control_period", self.control_period)
        return ResidualCPG(self.genome if genomes is None else genomes, self.gait, self.policy,
                           residual_scale=self.residual_scale, **kwargs)

    def record(self) -> dict[str, Any]:
        """What a benchmark payload says of the controller."""
        return {"residual_scale": self.residual_scale, "control_period": self.control_period, **self.provenance}
