"""``NaoCPGResidual-v0``: a fixed CPG walks NAO online; the policy adds bounded residuals to its 8 joint targets.

The env steps one simulation through the controller seam that the robustness benchmark
uses (:class:`~nao_cpg_env.envs.closed_loop.ControllerStepper` on a
:class:`mujoco.batch.Batch`, the controller a
:class:`~nao_cpg_env.residual_controller.ResidualCPG` whose policy is the agent's action), so
a policy trained here meets on the benchmark the same observation, command timing, ramp and
rate limit.
"""

from __future__ import annotations

from pathlib import Path
from collections.abc import Mapping
from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces, utils
from mujoco.batch import Batch
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env import robot
from nao_cpg_env._checks import whole_steps
from nao_cpg_env.controller_file import read_feedback
from nao_cpg_env.envs.closed_loop import SENSOR_SETTINGS, ControllerStepper, SensorModel
from nao_cpg_env.envs.evaluation import (
    ALIVE_REWARD,
    CPG_DT,
    CPG_WARMUP,
    ENERGY_COST_WEIGHT,
    FAILURE_PENALTY,
    FALL_PENALTY,
    FORWARD_REWARD_WEIGHT,
    HEADING_COST_WEIGHT,
    SETTLE_TIME,
    TRANSITION_TIME,
    UPRIGHT_COST_WEIGHT,
    RewardWeights,
    start_blend,
)
from nao_cpg_env.envs.gaits import gait_spec
from nao_cpg_env.genomes import resolve_genome
from nao_cpg_env.envs.nao_cpg import check_action, warn_no_render_mode
from nao_cpg_env.rendering import RENDER_HEIGHT, RENDER_WIDTH, TrackingView
from nao_cpg_env.envs.walking import MAX_TORSO_TILT, MIN_TORSO_HEIGHT, check_fall_thresholds, quat_tilt, quat_yaw
from nao_cpg_env.joints import CPG_JOINTS, LEG_JOINTS
from nao_cpg_env.residual_controller import CONTROL_DT, OBSERVATION_SIZE, RESIDUAL_SCALE, ResidualCPG
from nao_cpg_env.targets import velocity_limits

__all__ = ["NaoCPGResidualEnv", "CONTROL_DT", "RESIDUAL_SCALE", "OBSERVATION_SIZE"]

# Reward weights: those shared with ``NaoCPG-v0`` come from :mod:`nao_cpg_env.envs.evaluation`
# (per-step terms are scaled so that their sum over one gait cycle is the weight; see the docstring).
#: Weight of the mean squared residual action.
RESIDUAL_COST_WEIGHT: float = 0.5
#: Per-step progress counts up to this multiple of the gait's target speed (0.04 m / 3 s):
#: a forward fall (the torso lunges ~0.2 m in a few steps) must not pay more than walking.
FORWARD_SPEED_CAP: float = 2.0
#: Perturbation defaults: off (magnitude 0 N); when on, a push every 2 s lasting 0.1 s.
PUSH_MAGNITUDE: float = 0.0
PUSH_INTERVAL: float = 2.0
PUSH_DURATION: float = 0.1
#: Physics steps the seam's schedule is first built for (it grows as an episode goes on).
_FIRST_HORIZON_STEPS: int = 16384
_RECORD = ("actuator_force", "actuator_velocity")


def sensor_model(sensors: str | SensorModel) -> SensorModel:
    """A :class:`SensorModel`, or one named in :data:`~nao_cpg_env.envs.closed_loop.SENSOR_SETTINGS`."""
    if isinstance(sensors, SensorModel):
        return sensors
    if isinstance(sensors, str) and sensors in SENSOR_SETTINGS:
        return SENSOR_SETTINGS[sensors]
    raise ValueError(f"sensors must be a SensorModel or one of {sorted(SENSOR_SETTINGS)}, got {sensors!r}")


class NaoCPGResidualEnv(gymnasium.Env, utils.EzPickle):
    r"""
    ## Description
    NAO walks in MuJoCo under a fixed Matsuoka CPG (Zhang et al., ROBIO 2013) that runs online,
    step by step with the control loop; every `control_dt` (20 ms) the policy adds bounded
    residuals to the CPG's 8 joint targets. The CPG and the rule for the other four leg
    joints (`nao_cpg_env.targets`, applied to the corrected angles, so the feet stay level)
    are the same as in `NaoCPG-v0`, as are the start (`stand` keyframe, `settle_time` holding
    it, `transition_time` blending into the CPG), the rate limit (no ctrl moves faster than
    its joint's velocity limit) and the fall thresholds. Each step's command is a timed one,
    as NAO's DCM takes it: the ctrl moves linearly from the last command to the new one over
    the step, reaching it at the step's end. The physics runs through the controller seam of
    the robustness benchmark (`nao_cpg_env.envs.closed_loop`), the controller being
    `nao_cpg_env.residual_controller.ResidualCPG`, so a policy trained here walks there
    unchanged. Optional random pushes on the torso train and test robustness.

    ## Action Space
    `Box(-1, 1, (8,), float32)`: residuals `residual_scale * a` (rad) added to the CPG
    outputs, in `nao_cpg_env.joints.CPG_JOINTS` order (LHipPitch, RHipPitch, LKneePitch,
    LAnklePitch, RKneePitch, RAnklePitch, LHipRoll, RHipRoll). Out-of-range entries are
    clipped and counted in `info["action_clipped"]`; NaN / inf raise `ValueError` naming the index.

    ## Observation Space
    `Box(-inf, inf, (49,), float64)`, read at the step's start as the seam reads sensors
    (MuJoCo's sensor stage of the last physics step; the quaternion of the state after it),
    through `sensors` (ideal by default; noise and a one-step delay with `"nao-like"`):

    | Index  | Observation                                                                 | Unit   |
    |--------|-----------------------------------------------------------------------------|--------|
    | 0-11   | leg joint angles, `LEG_JOINTS` order (joint sensors)                        | rad    |
    | 12-23  | leg joint velocities, same order                                            | rad/s  |
    | 24-27  | torso orientation quaternion (w, x, y, z), w >= 0                           | -      |
    | 28-30  | torso angular velocity (gyrometer, torso frame)                             | rad/s  |
    | 31-38  | FSR normal forces, `robot.FSR_NAMES` order (LFsrFL ... RFsrRR)              | N      |
    | 39-40  | sin, cos of the gait phase (online estimate from the CPG's left hip pitch) | -      |
    | 41-48  | CPG outputs (uncorrected joint targets), `CPG_JOINTS` order                | rad    |

    ## Rewards
    Per step, scaled by `c = control_dt / 3 s` so that each weight is the term's sum over one
    gait cycle; `psi*` is the intended heading `psi_0 + target_yaw_rate * t` (target yaw rate
    0 for straight, -0.349 rad per 1.5 s step for circular; `t` from the end of settling), `u*`
    its unit vector:

    | Term              | Value                                                                 |
    |-------------------|-----------------------------------------------------------------------|
    | `reward_forward`  | `forward_reward_weight * clip(dp . u*, +-2 v* control_dt) / 0.04 m` (torso displacement this step, `v*` = 0.04 m / 3 s; the cap keeps a forward fall from paying) |
    | `reward_heading`  | `-heading_cost_weight * c * abs(wrap(psi - psi*))` (rad)               |
    | `reward_alive`    | `alive_reward * c` while standing; `-fall_penalty` on the falling step, `-failure_penalty` if the physics diverged |
    | `reward_upright`  | `-upright_cost_weight * c * tilt` (rad)                                |
    | `reward_energy`   | `-energy_cost_weight * c * mean absolute actuator power` (W)           |
    | `reward_residual` | `-residual_cost_weight * c * mean(a^2)`                                |

    `info` also has `x_position`, `y_position`, `heading`, `tilt`, `torso_height`, `phase`,
    `power`, `fell`, `failed`, `pushing`, `action_clipped`, `time` (simulation time, s).

    ## Starting State
    The `stand` keyframe plus, with `reset_noise_scale > 0`, uniform noise of that size on the
    leg angles (from `np_random`, so `reset(seed=...)` is deterministic), held for
    `settle_time - control_dt`: the first observation is the one the first command is made
    from, one step before the robot starts to follow the CPG (actions before that would have
    nothing to move). The CPG starts from its state at `cpg_warmup - control_dt` s of CPG time
    (simulated once from its initial state), the phase estimator from what it saw up to then.

    ## Episode End
    ### Termination
    A fall (torso below `min_torso_height` or tilted beyond `max_torso_tilt`) or diverging
    physics (MuJoCo warning or error, non-finite state; flagged `failed`).
    ### Truncation
    `max_episode_steps` (1000 steps = 20 s when made through `gymnasium.make`).

    ## Arguments
    | Parameter              | Type  | Default      | Description                                                     |
    |------------------------|-------|--------------|-----------------------------------------------------------------|
    | `gait`                 | str   | `"straight"` | `"straight"` or `"circular"`                                    |
    | `genome`               | array or path | `None` | CPG genome, or a genome JSON file (`gene_names`, `genome`); `None`: `assets/genomes/<gait>.json`, else `paper_genome(gait)` |
    | `control_dt`           | float | `0.02`       | seconds per env step (a multiple of `cpg_dt` and of the 2 ms physics step) |
    | `residual_scale`       | float | `0.15`       | residual bound, rad                                             |
    | `cpg_dt`               | float | `0.01`       | CPG step, s                                                     |
    | `cpg_warmup`           | float | `10.0`       | CPG time when the robot starts following it, s                  |
    | `settle_time`          | float | `0.5`        | s holding the stand pose (at least `control_dt`)                |
    | `transition_time`      | float | `1.0`        | s blending into the CPG targets                                 |
    | `forward_reward_weight`, `heading_cost_weight`, `alive_reward`, `fall_penalty`, `failure_penalty`, `upright_cost_weight`, `energy_cost_weight`, `residual_cost_weight` | float | `1, 0.5, 1, 1, 2, 1, 0.01, 0.5` | see Rewards |
    | `min_torso_height`     | float | `0.20`       | fall threshold, m                                               |
    | `max_torso_tilt`       | float | `0.8`        | fall threshold, rad                                             |
    | `push_magnitude`       | float | `0.0`        | horizontal push force on the torso, N (0: no pushes)            |
    | `push_interval`        | float | `2.0`        | s between push starts (first one after settling + transition)   |
    | `push_duration`        | float | `0.1`        | s each push lasts                                               |
    | `reset_noise_scale`    | float | `0.0`        | uniform noise on the initial leg angles, rad                    |
    | `sensors`              | str or `SensorModel` | `"ideal"` | what the observation (and the feedback) sees: `"ideal"`, `"nao-like"` (noise, one step late) or a `nao_cpg_env.envs.closed_loop.SensorModel` |
    | `feedback`             | dict  | `None`       | a controller file's feedback block, `{"kinds": [...], "gains": {name: value}}`: the CPG under the policy is that feedback CPG (`nao_cpg_env.controllers.FeedbackCPG`), stepped every `control_dt`; `None`: open loop |
    | `render_mode`          | str   | `None`       | `"rgb_array"`                                                   |
    | `width`, `height`      | int   | `480`, `360` | render size                                                     |

    ## Version History
    * v0: first version. Stepped through the controller seam since the residual policy shipped
      as `assets/policies/straight_residual_ppo/` v3 (before: its own `mj_step` loop, each command
      held over its step, the first observation at time 0); policies trained on the earlier
      form walk differently on this one.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1.0 / CONTROL_DT))}

    def __init__(
        self,
        gait: str = "straight",
        genome: ArrayLike | str | Path | None = None,
        control_dt: float = CONTROL_DT,
        residual_scale: float = RESIDUAL_SCALE,
        cpg_dt: float = CPG_DT,
        cpg_warmup: float = CPG_WARMUP,
        settle_time: float = SETTLE_TIME,
        transition_time: float = TRANSITION_TIME,
        forward_reward_weight: float = FORWARD_REWARD_WEIGHT,
        heading_cost_weight: float = HEADING_COST_WEIGHT,
        alive_reward: float = ALIVE_REWARD,
        fall_penalty: float = FALL_PENALTY,
        failure_penalty: float = FAILURE_PENALTY,
        upright_cost_weight: float = UPRIGHT_COST_WEIGHT,
        energy_cost_weight: float = ENERGY_COST_WEIGHT,
        residual_cost_weight: float = RESIDUAL_COST_WEIGHT,
        min_torso_height: float = MIN_TORSO_HEIGHT,
        max_torso_tilt: float = MAX_TORSO_TILT,
        push_magnitude: float = PUSH_MAGNITUDE,
        push_interval: float = PUSH_INTERVAL,
        push_duration: float = PUSH_DURATION,
        reset_noise_scale: float = 0.0,
        render_mode: str | None = None,
        width: int = RENDER_WIDTH,
        height: int = RENDER_HEIGHT,
        sensors: str | SensorModel = "ideal",
        feedback: Mapping[str, Any] | None = None,
    ):
        utils.EzPickle.__init__(
            self, gait, genome, control_dt, residual_scale, cpg_dt, cpg_warmup, settle_time, transition_time,
            forward_reward_weight, heading_cost_weight, alive_reward, fall_penalty, failure_penalty,
            upright_cost_weight, energy_cost_weight, residual_cost_weight, min_torso_height, max_torso_tilt,
            push_magnitude, push_interval, push_duration, reset_noise_scale, render_mode, width, height, sensors,
            feedback,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.spec_gait = gait_spec(gait)
        self.gait = self.spec_gait.name
        self.model = robot.simulation_spec().compile()
        self._data = mujoco.MjData(self.model)
        self._data_stale = True
        self.dt = float(self.model.opt.timestep)
        self.frame_skip = whole_steps(control_dt, self.dt, "control_dt", "the physics step")
        whole_steps(control_dt, cpg_dt, "control_dt", "cpg_dt")
        for name, value in (("residual_scale", residual_scale), ("settle_time", settle_time),
                            ("transition_time", transition_time), ("push_magnitude", push_magnitude),
                            ("reset_noise_scale", reset_noise_scale)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if push_magnitude > 0 and not (push_interval > 0 and 0 < push_duration <= push_interval):
            raise ValueError(f"pushes need 0 < push_duration <= push_interval, got {push_duration}, {push_interval}")
        settle_steps = whole_steps(settle_time, self.dt, "settle_time", "the physics step", allow_zero=True)
        if settle_steps < self.frame_skip:
            raise ValueError(f"settle_time ({settle_time} s) must be at least control_dt ({control_dt} s): "
                             "the first command is made one step before the walk starts")
        if not cpg_warmup >= settle_time:
            raise ValueError(f"cpg_warmup ({cpg_warmup}) must be >= settle_time ({settle_time})")
        self.control_dt = float(control_dt)
        self.cpg_dt = float(cpg_dt)
        self.residual_scale = float(residual_scale)
        self.settle_time, self.transition_time = float(settle_time), float(transition_time)
        # the weights NaoCPG-v0 shares (one dataclass, validated there), and the residual's own
        self.weights = RewardWeights(forward_reward_weight=forward_reward_weight, heading_cost_weight=heading_cost_weight,
                                     alive_reward=alive_reward, fall_penalty=fall_penalty, failure_penalty=failure_penalty,
                                     upright_cost_weight=upright_cost_weight, energy_cost_weight=energy_cost_weight)
        if not np.isfinite(residual_cost_weight):
            raise ValueError(f"reward weight residual_cost_weight must be finite, got {residual_cost_weight!r}")
        self.residual_cost_weight = residual_cost_weight
        self.min_torso_height, self.max_torso_tilt = check_fall_thresholds(min_torso_height, max_torso_tilt)
        self.push_magnitude, self.push_interval, self.push_duration = float(push_magnitude), float(push_interval), float(push_duration)
        self.reset_noise_scale = float(reset_noise_scale)
        self.sensors = sensor_model(sensors)

        # the fixed CPG (with its feedback, if any) and the agent's action as its residual policy, warmed up once
        self.genome = resolve_genome(genome, self.gait)
        self.feedback_kinds, self.feedback_gains = read_feedback(feedback, "NaoCPGResidual-v0 feedback") \
            if feedback is not None else ((), np.zeros(0))
        self._action = np.zeros(len(CPG_JOINTS))
        self.controller = ResidualCPG(self.genome, self.gait, lambda obs: self._action[None, :], residual_scale=self.residual_scale,
                                      control_period=self.control_dt, cpg_dt=self.cpg_dt, cpg_warmup=cpg_warmup,
                                      kinds=self.feedback_kinds, gains=self.feedback_gains if feedback is not None else None)
        if self.controller.diverged.any():
            raise ValueError(f"the {self.gait!r} genome's CPG diverges during its warm-up; give a genome whose network oscillates")
        # one simulation, stepped through the seam on the evaluator's schedule (settle, blend, rate limit)
        self.stand_ctrl = self.model.key(robot.STAND_KEYFRAME).ctrl.copy()
        self._keyframe = int(self.model.key(robot.STAND_KEYFRAME).id)
        # the schedule covers the start (settling, the blend) and grows as the episode goes on
        blend_steps = settle_steps + int(np.ceil(self.transition_time / self.dt - 1e-9))
        t = np.arange(max(_FIRST_HORIZON_STEPS, blend_steps + 1)) * self.dt
        blend = start_blend(t, self.settle_time, self.transition_time)
        self.stepper = ControllerStepper(self.controller, self.model, stand_ctrl=self.stand_ctrl, walk_start_step=settle_steps,
                                         blend=blend, sensors=self.sensors,
                                         max_step=velocity_limits(robot.ACTUATOR_NAMES) * self.dt)
        self.batch = Batch(self.model, nsim=1, nthread=1, persistent=True)
        self._ids = np.zeros(1, dtype=np.intp)
        self._torso = self.model.body(robot.TORSO_BODY).id
        self._root_adr = int(self.model.jnt_qposadr[self.model.joint("root").id])
        self._control_spec = int(mujoco.mjtState.mjSTATE_CTRL)
        if self.push_magnitude > 0:
            self._control_spec |= int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)
        self._n_control = mujoco.mj_stateSize(self.model, self._control_spec)
        self._push_columns = slice(self.model.nu + 6 * self._torso, self.model.nu + 6 * self._torso + 3)
        self.action_space = spaces.Box(-1.0, 1.0, (len(CPG_JOINTS),), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (OBSERVATION_SIZE,), np.float64)
        self._yaw_rate = 2.0 * self.spec_gait.yaw_per_step / self.spec_gait.period
        self._view = TrackingView(self.model, width, height)
        self._push_directions: dict[int, NDArray[np.float64]] = {}
        self._start()

    # ------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        noise = None
        if self.reset_noise_scale > 0:
            s = self.reset_noise_scale
            noise = self.np_random.uniform(-s, s, len(LEG_JOINTS))
        self._start(noise)
        return self._observation(), self._info(0.0, 0, False)

    def step(self, action):
        a, n_clipped = check_action(action, self.action_space.shape)
        self._action = a
        start = self.stepper.next_tick_step
        stop = start + self.frame_skip
        self.stepper.ensure_steps(stop)
        qpos = self.batch.bind("qpos")
        x0, y0 = qpos[0, self._root_adr : self._root_adr + 2].copy()
        warnings_before = int(self.batch.warning[0, :, 1].sum())
        control, pushing = self._pushes(start, stop)
        out = {name: np.empty((1, self.frame_skip, self.model.nu)) for name in _RECORD}
        raised = self.stepper.advance(self.batch, self._ids, start, stop, _RECORD, out,
                                      control=control, control_spec=self._control_spec)
        self._data_stale = True
        failed = bool(raised[0]) or int(self.batch.warning[0, :, 1].sum()) > warnings_before \
            or not np.all(np.isfinite(qpos[0]))
        energy = float(np.sum(np.abs(out["actuator_force"] * out["actuator_velocity"]))) * self.dt if not failed else 0.0
        info = self._info(energy / self.control_dt, n_clipped, pushing)  # the torso's pose, read once
        tilt = info["tilt"] if not failed else np.inf
        fell = not failed and (info["torso_height"] < self.min_torso_height or tilt > self.max_torso_tilt)
        info["fell"], info["failed"] = bool(fell), bool(failed)
        c = self.control_dt / self.spec_gait.period
        psi_star = self._psi0 + self._yaw_rate * max(stop * self.dt - self.settle_time, 0.0)
        if failed:
            terms = dict(reward_forward=0.0, reward_heading=0.0, reward_alive=-float(self.weights.failure_penalty),
                         reward_upright=0.0, reward_energy=0.0)
        else:
            dx, dy = qpos[0, self._root_adr] - x0, qpos[0, self._root_adr + 1] - y0
            cap = FORWARD_SPEED_CAP * self.spec_gait.forward_per_cycle / self.spec_gait.period * self.control_dt
            progress = float(np.clip(dx * np.cos(psi_star) + dy * np.sin(psi_star), -cap, cap))
            heading_error = float(np.angle(np.exp(1j * (info["heading"] - psi_star))))
            terms = dict(
                reward_forward=self.weights.forward_reward_weight * progress / self.spec_gait.forward_per_cycle,
                reward_heading=-self.weights.heading_cost_weight * c * abs(heading_error),
                reward_alive=-float(self.weights.fall_penalty) if fell else self.weights.alive_reward * c,
                reward_upright=-self.weights.upright_cost_weight * c * tilt,
                reward_energy=-self.weights.energy_cost_weight * c * energy / self.control_dt,
            )
        terms["reward_residual"] = -self.residual_cost_weight * c * float(np.mean(a * a))
        reward = float(sum(terms.values()))
        info.update({k: float(v) for k, v in terms.items()})
        obs = self._observation() if not failed else np.zeros(self.observation_space.shape)
        return obs, reward, bool(fell or failed), False, info

    def render(self):
        if self.render_mode is None:
            warn_no_render_mode()
            return None
        mujoco.mj_forward(self.model, self.data)  # the positions of the state now (the batch's are of the step before)
        return self._view.frame(self.data)

    def close(self):
        self._view.close()

    # ------------------------------------------------------------ internals
    @property
    def data(self) -> mujoco.MjData:
        """The simulation's ``MjData`` as the last step left it (a copy of the batch's, made when read)."""
        if self._data_stale:
            self.batch.get_data(0, data=self._data)
            self._data_stale = False
        return self._data

    @property
    def commands(self) -> dict[int, NDArray[np.float64]]:
        """The seam's commands still kept, ``{tick: ctrl (1, nu)}`` (the last one is this step's)."""
        return self.stepper.commands

    def _start(self, noise: NDArray[np.float64] | None = None) -> None:
        """Back to the stand pose (plus ``noise`` on the leg angles), settled up to the first command."""
        self.batch.reset(keyframe=self._keyframe)
        if noise is not None:
            adr = robot.LEG_QPOS_START
            self.batch.bind("qpos")[0, adr : adr + noise.size] += noise
            self.batch.forward()
        self._action = np.zeros(len(CPG_JOINTS))
        self._push_directions = {}
        self.stepper.begin(self.batch)
        first = self.stepper.next_tick_step
        if first > 0:
            self.stepper.advance(self.batch, self._ids, 0, first, (), {})
        self._data_stale = True
        self._psi0 = float(quat_yaw(self.batch.bind("qpos")[0, self._root_adr + 3 : self._root_adr + 7]))

    def _pushes(self, start: int, stop: int) -> tuple[NDArray[np.float64] | None, bool]:
        """The control inputs with the torso pushes of physics steps ``start..stop-1`` (``None``: no pushes),
        and whether a push acts on the last of them."""
        if self.push_magnitude <= 0:
            return None, False
        t = np.arange(start, stop) * self.dt - (self.settle_time + self.transition_time)
        k, into = np.divmod(np.maximum(t, 0.0), self.push_interval)
        on = (t >= 0) & (into < self.push_duration)
        control = np.zeros((1, stop - start, self._n_control))
        for i in np.flatnonzero(on):
            key = int(k[i])
            if key not in self._push_directions:  # a new push: its direction from np_random
                angle = float(self.np_random.uniform(0.0, 2.0 * np.pi))
                self._push_directions[key] = np.array([np.cos(angle), np.sin(angle), 0.0])
            control[0, i, self._push_columns] = self.push_magnitude * self._push_directions[key]
        return control, bool(on[-1])

    def _observation(self) -> NDArray[np.float64]:
        return self.controller.observation(self.stepper.next_sensors())[0].astype(np.float64)

    def _info(self, power: float, n_clipped: int, pushing: bool, fell: bool = False, failed: bool = False) -> dict[str, Any]:
        qpos = self.batch.bind("qpos")[0]
        quat = qpos[self._root_adr + 3 : self._root_adr + 7]
        return {
            "x_position": float(qpos[self._root_adr]), "y_position": float(qpos[self._root_adr + 1]),
            "torso_height": float(qpos[self._root_adr + 2]), "heading": float(quat_yaw(quat)),
            "tilt": float(quat_tilt(quat)), "phase": float(self.controller.phase[0]), "power": float(power),
            "fell": bool(fell), "failed": bool(failed), "pushing": bool(pushing), "action_clipped": int(n_clipped),
            "time": float(self.stepper.next_tick_step * self.dt),
        }
