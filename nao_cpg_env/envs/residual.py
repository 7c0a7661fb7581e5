"""``NaoCPGResidual-v0``: a fixed CPG walks NAO online; the policy adds bounded residuals to its 8 joint targets."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces, utils
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env import robot
from nao_cpg_env.paths import asset_path
from nao_cpg_env.networks import paper_genome, paper_network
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
    half_cosine_ramp,
)
from nao_cpg_env.envs.gaits import gait_spec
from nao_cpg_env.genomes import resolve_genome
from nao_cpg_env.envs.nao_cpg import check_action, warn_no_render_mode
from nao_cpg_env.rendering import RENDER_HEIGHT, RENDER_WIDTH, TrackingView
from nao_cpg_env.envs.walking import MAX_TORSO_TILT, MIN_TORSO_HEIGHT, check_fall_thresholds, quat_tilt, quat_yaw
from nao_cpg_env.joints import CPG_JOINTS, LEG_JOINTS
from nao_cpg_env.targets import HipPhaseEstimator, TargetRateLimiter, rule_for_gait, velocity_limits

#: Control step (one env step), seconds.
CONTROL_DT: float = 0.02
#: Bound of the residual added to each CPG joint target, radians.
RESIDUAL_SCALE: float = 0.15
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
#: Length of the observation (see the class docstring's table).
OBSERVATION_SIZE: int = 49

_CPG_COLUMNS = np.array([LEG_JOINTS.index(j) for j in CPG_JOINTS])


class NaoCPGResidualEnv(gymnasium.Env, utils.EzPickle):
    r"""
    ## Description
    NAO walks in MuJoCo under a fixed Matsuoka CPG (Zhang et al., ROBIO 2013) that runs online,
    step by step with the control loop; every `control_dt` (20 ms) the policy adds bounded
    residuals to the CPG's 8 joint targets. The CPG and the rule for the other four leg
    joints (`nao_cpg_env.targets`, applied to the corrected angles, so the feet stay level)
    are the same as in `NaoCPG-v0`, as are the start (`stand` keyframe, `settle_time` holding
    it, `transition_time` blending into the CPG) and the fall thresholds. Optional random
    pushes on the torso train and test robustness.

    ## Action Space
    `Box(-1, 1, (8,), float32)`: residuals `residual_scale * a` (rad) added to the CPG
    outputs, in `nao_cpg_env.joints.CPG_JOINTS` order (LHipPitch, RHipPitch, LKneePitch,
    LAnklePitch, RKneePitch, RAnklePitch, LHipRoll, RHipRoll). Out-of-range entries are
    clipped and counted in `info["action_clipped"]`; NaN / inf raise `ValueError` naming the index.

    ## Observation Space
    `Box(-inf, inf, (49,), float64)`:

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
    0 for straight, -0.349 rad per 1.5 s step for circular), `u*` its unit vector:

    | Term              | Value                                                                 |
    |-------------------|-----------------------------------------------------------------------|
    | `reward_forward`  | `forward_reward_weight * clip(dp . u*, +-2 v* control_dt) / 0.04 m` (torso displacement this step, `v*` = 0.04 m / 3 s; the cap keeps a forward fall from paying) |
    | `reward_heading`  | `-heading_cost_weight * c * abs(wrap(psi - psi*))` (rad)               |
    | `reward_alive`    | `alive_reward * c` while standing; `-fall_penalty` on the falling step, `-failure_penalty` if the physics diverged |
    | `reward_upright`  | `-upright_cost_weight * c * tilt` (rad)                                |
    | `reward_energy`   | `-energy_cost_weight * c * mean absolute actuator power` (W)           |
    | `reward_residual` | `-residual_cost_weight * c * mean(a^2)`                                |

    `info` also has `x_position`, `y_position`, `heading`, `tilt`, `torso_height`, `phase`,
    `power`, `fell`, `failed`, `pushing`, `action_clipped`.

    ## Starting State
    The `stand` keyframe plus, with `reset_noise_scale > 0`, uniform noise of that size on the
    leg angles (from `np_random`, so `reset(seed=...)` is deterministic). The CPG starts from
    its state at `cpg_warmup - settle_time` s (simulated once from its initial state), the
    phase estimator from what it saw up to then.

    ## Episode End
    ### Termination
    A fall (torso below `min_torso_height` or tilted beyond `max_torso_tilt`) or diverging
    physics (MuJoCo warning, non-finite state; flagged `failed`).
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
    | `settle_time`          | float | `0.5`        | s holding the stand pose                                        |
    | `transition_time`      | float | `1.0`        | s blending into the CPG targets                                 |
    | `forward_reward_weight`, `heading_cost_weight`, `alive_reward`, `fall_penalty`, `failure_penalty`, `upright_cost_weight`, `energy_cost_weight`, `residual_cost_weight` | float | `1, 0.5, 1, 1, 2, 1, 0.01, 0.5` | see Rewards |
    | `min_torso_height`     | float | `0.20`       | fall threshold, m                                               |
    | `max_torso_tilt`       | float | `0.8`        | fall threshold, rad                                             |
    | `push_magnitude`       | float | `0.0`        | horizontal push force on the torso, N (0: no pushes)            |
    | `push_interval`        | float | `2.0`        | s between push starts (first one after settling + transition)   |
    | `push_duration`        | float | `0.1`        | s each push lasts                                               |
    | `reset_noise_scale`    | float | `0.0`        | uniform noise on the initial leg angles, rad                    |
    | `render_mode`          | str   | `None`       | `"rgb_array"`                                                   |
    | `width`, `height`      | int   | `480`, `360` | render size                                                     |

    ## Version History
    * v0: first version.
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
    ):
        utils.EzPickle.__init__(
            self, gait, genome, control_dt, residual_scale, cpg_dt, cpg_warmup, settle_time, transition_time,
            forward_reward_weight, heading_cost_weight, alive_reward, fall_penalty, failure_penalty,
            upright_cost_weight, energy_cost_weight, residual_cost_weight, min_torso_height, max_torso_tilt,
            push_magnitude, push_interval, push_duration, reset_noise_scale, render_mode, width, height,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.spec_gait = gait_spec(gait)
        self.gait = self.spec_gait.name
        self.model = robot.load_model()
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self.frame_skip = whole_steps(control_dt, self.dt, "control_dt", "the physics step")
        self.cpg_substeps = whole_steps(control_dt, cpg_dt, "control_dt", "cpg_dt")
        for name, value in (("residual_scale", residual_scale), ("settle_time", settle_time),
                            ("transition_time", transition_time), ("push_magnitude", push_magnitude),
                            ("reset_noise_scale", reset_noise_scale)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if push_magnitude > 0 and not (push_interval > 0 and 0 < push_duration <= push_interval):
            raise ValueError(f"pushes need 0 < push_duration <= push_interval, got {push_duration}, {push_interval}")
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

        # the fixed CPG, simulated online up to the start of the episode once
        self.net = paper_network(self.gait)
        self.genome = resolve_genome(genome, self.gait)
        self.params = self.net.decode(self.genome)
        self.rule = rule_for_gait(self.gait)
        state = self.net.initial_state(1)
        estimator = HipPhaseEstimator(self.cpg_dt, crossing_phase=self.rule.hip_crossing_phase)
        y = np.zeros((1, len(CPG_JOINTS)))
        phase = estimator.initial_phase
        for _ in range(int(round((cpg_warmup - settle_time) / self.cpg_dt))):
            state, y, diverged = self.net.step(state, self.params, self.cpg_dt, return_status=True)
            if diverged[0]:
                raise ValueError(f"the {self.gait!r} genome's CPG diverges during its warm-up; give a genome whose network oscillates")
            phase = estimator.update(float(y[0, CPG_JOINTS.index("LHipPitch")]))
        self._cpg_start = (state, y.copy(), phase, estimator)

        self._torso = self.model.body(robot.TORSO_BODY).id
        self._root_adr = int(self.model.jnt_qposadr[self.model.joint("root").id])
        sensor = lambda n: slice(self.model.sensor(n).adr[0], self.model.sensor(n).adr[0] + self.model.sensor(n).dim[0])
        self._s_pos = np.concatenate([np.arange(self.model.sensor(f"{j}_pos").adr[0], self.model.sensor(f"{j}_pos").adr[0] + 1) for j in LEG_JOINTS])
        self._s_vel = np.concatenate([np.arange(self.model.sensor(f"{j}_vel").adr[0], self.model.sensor(f"{j}_vel").adr[0] + 1) for j in LEG_JOINTS])
        self._s_gyro = sensor(robot.IMU_SENSOR_NAMES[0])
        self._s_fsr = np.array([self.model.sensor(n).adr[0] for n in robot.FSR_NAMES])
        self.stand_ctrl = self.model.key(robot.STAND_KEYFRAME).ctrl.copy()
        # no target steps by more than the joint's velocity limit x the control period
        self._limiter = TargetRateLimiter(velocity_limits(robot.ACTUATOR_NAMES) * self.control_dt)
        self.action_space = spaces.Box(-1.0, 1.0, (len(CPG_JOINTS),), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (OBSERVATION_SIZE,), np.float64)
        self._yaw_rate = 2.0 * self.spec_gait.yaw_per_step / self.spec_gait.period
        self._view = TrackingView(self.model, width, height)
        self._reset_state()

    # ------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._reset_state()
        if self.reset_noise_scale > 0:
            s = self.reset_noise_scale
            adr = robot.LEG_QPOS_START
            self.data.qpos[adr : adr + len(LEG_JOINTS)] += self.np_random.uniform(-s, s, len(LEG_JOINTS))
            mujoco.mj_forward(self.model, self.data)
        self._push_direction = None
        return self._observation(), self._info(0.0, False, False, 0)

    def step(self, action):
        a, n_clipped = check_action(action, self.action_space.shape)
        residual = self.residual_scale * a
        x0, y0 = self.data.qpos[self._root_adr : self._root_adr + 2].copy()
        targets = self.rule((self._y[0] + residual)[None, :], np.array([self._phase]))[0]
        cpg_ctrl = self._limiter(robot.leg_targets_to_ctrl(targets))
        energy = 0.0
        warnings_before = int(self.data.warning.number.sum())
        blending = self.data.time < self.settle_time + self.transition_time
        if not blending:
            self.data.ctrl[:] = cpg_ctrl
        for _ in range(self.frame_skip):
            if blending:
                blend = float(half_cosine_ramp((self.data.time - self.settle_time) / self.transition_time)) \
                    if self.transition_time > 0 else float(self.data.time >= self.settle_time)
                self.data.ctrl[:] = (1.0 - blend) * self.stand_ctrl + blend * cpg_ctrl
            if self.push_magnitude > 0:
                self._apply_push()
            mujoco.mj_step(self.model, self.data)
            energy += np.abs(self.data.actuator_force * self.data.actuator_velocity).sum() * self.dt
        energy = float(energy)
        for _ in range(self.cpg_substeps):
            self._cpg_state, self._y, diverged = self.net.step(self._cpg_state, self.params, self.cpg_dt, return_status=True)
            self._phase = self._estimator.update(float(self._y[0, CPG_JOINTS.index("LHipPitch")]))
        failed = int(self.data.warning.number.sum()) > warnings_before or not np.all(np.isfinite(self.data.qpos))
        quat = self.data.qpos[self._root_adr + 3 : self._root_adr + 7]
        height = float(self.data.qpos[self._root_adr + 2])
        tilt = float(quat_tilt(quat)) if not failed else np.inf
        fell = not failed and (height < self.min_torso_height or tilt > self.max_torso_tilt)
        c = self.control_dt / self.spec_gait.period
        t_walk = self.data.time - self.settle_time
        psi_star = self._psi0 + self._yaw_rate * max(t_walk, 0.0)
        if failed:
            terms = dict(reward_forward=0.0, reward_heading=0.0, reward_alive=-float(self.weights.failure_penalty),
                         reward_upright=0.0, reward_energy=0.0)
        else:
            dx, dy = self.data.qpos[self._root_adr] - x0, self.data.qpos[self._root_adr + 1] - y0
            cap = FORWARD_SPEED_CAP * self.spec_gait.forward_per_cycle / self.spec_gait.period * self.control_dt
            progress = float(np.clip(dx * np.cos(psi_star) + dy * np.sin(psi_star), -cap, cap))
            heading_error = float(np.angle(np.exp(1j * (float(quat_yaw(quat)) - psi_star))))
            terms = dict(
                reward_forward=self.weights.forward_reward_weight * progress / self.spec_gait.forward_per_cycle,
                reward_heading=-self.weights.heading_cost_weight * c * abs(heading_error),
                reward_alive=-float(self.weights.fall_penalty) if fell else self.weights.alive_reward * c,
                reward_upright=-self.weights.upright_cost_weight * c * tilt,
                reward_energy=-self.weights.energy_cost_weight * c * energy / self.control_dt,
            )
        terms["reward_residual"] = -self.residual_cost_weight * c * float(np.mean(a * a))
        reward = float(sum(terms.values()))
        info = self._info(energy / self.control_dt, fell, failed, n_clipped)
        info.update({k: float(v) for k, v in terms.items()})
        obs = self._observation() if not failed else np.zeros(self.observation_space.shape)
        return obs, reward, bool(fell or failed), False, info

    def render(self):
        if self.render_mode is None:
            warn_no_render_mode()
            return None
        return self._view.frame(self.data)

    def close(self):
        self._view.close()

    # ------------------------------------------------------------ internals
    def _reset_state(self) -> None:
        robot.reset_to_stand(self.model, self.data)
        state, y, phase, estimator = self._cpg_start
        self._cpg_state, self._y, self._phase = state, y.copy(), phase
        self._estimator = copy.deepcopy(estimator)
        self._limiter.reset()
        self._psi0 = float(quat_yaw(self.data.qpos[self._root_adr + 3 : self._root_adr + 7]))
        self._push_direction = None

    def _apply_push(self) -> None:
        self.data.xfrc_applied[self._torso, :3] = 0.0
        if self.push_magnitude <= 0:
            return
        t = self.data.time - (self.settle_time + self.transition_time)
        if t < 0:
            return
        k, into = divmod(t, self.push_interval)
        if into < self.push_duration:
            if self._push_direction is None or self._push_direction[0] != k:
                angle = float(self.np_random.uniform(0.0, 2.0 * np.pi))
                self._push_direction = (k, np.array([np.cos(angle), np.sin(angle), 0.0]))
            self.data.xfrc_applied[self._torso, :3] = self.push_magnitude * self._push_direction[1]

    def _observation(self) -> NDArray[np.float64]:
        sd = self.data.sensordata
        quat = self.data.qpos[self._root_adr + 3 : self._root_adr + 7].copy()
        if quat[0] < 0:
            quat = -quat
        return np.concatenate([
            sd[self._s_pos], sd[self._s_vel], quat, sd[self._s_gyro], sd[self._s_fsr],
            [np.sin(2 * np.pi * self._phase), np.cos(2 * np.pi * self._phase)], self._y[0],
        ]).astype(np.float64)

    def _info(self, power: float, fell: bool, failed: bool, n_clipped: int) -> dict[str, Any]:
        qpos = self.data.qpos
        quat = qpos[self._root_adr + 3 : self._root_adr + 7]
        return {
            "x_position": float(qpos[self._root_adr]), "y_position": float(qpos[self._root_adr + 1]),
            "torso_height": float(qpos[self._root_adr + 2]), "heading": float(quat_yaw(quat)),
            "tilt": float(quat_tilt(quat)), "phase": float(self._phase), "power": float(power),
            "fell": bool(fell), "failed": bool(failed), "pushing": bool(np.any(self.data.xfrc_applied[self._torso] != 0)),
            "action_clipped": int(n_clipped),
        }


def whole_steps(total: float, step: float, what: str, of: str, allow_zero: bool = False) -> int:
    """``total / step`` as a whole number (>= 1, or >= 0 with ``allow_zero``); ``ValueError`` naming ``what`` otherwise."""
    if not (np.isfinite(total) and np.isfinite(step) and step > 0):
        raise ValueError(f"{what} ({total}) and {of} ({step}) must be positive finite numbers")
    n = int(round(total / step))
    if n < (0 if allow_zero else 1) or abs(n * step - total) > 1e-9:
        raise ValueError(f"{what} ({total}) must be a whole number (>= {0 if allow_zero else 1}) of {of} ({step})")
    return n
