"""``NaoCPG-v0``: the CPG genome is the action; one step is one whole walk in MuJoCo."""

from __future__ import annotations

from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces, utils
from numpy.typing import NDArray

from nao_cpg_env._checks import real_array
from nao_cpg_env.envs import evaluation as ev
from nao_cpg_env.envs.walking import MAX_TORSO_TILT, MIN_TORSO_HEIGHT
from nao_cpg_env.rendering import RENDER_HEIGHT, RENDER_WIDTH, TrackingView

def warn_no_render_mode() -> None:
    """Gymnasium's convention for ``render()`` on an env made without ``render_mode``."""
    gymnasium.logger.warn("render() called without render_mode; make the env with render_mode='rgb_array'")


def action_to_genome(action: NDArray, lower: NDArray, upper: NDArray) -> NDArray[np.float64]:
    """Affine map of ``[-1, 1]`` onto ``[lower, upper]`` (per gene)."""
    a = np.asarray(action, dtype=np.float64)
    return lower + 0.5 * (a + 1.0) * (upper - lower)


def genome_to_action(genome: NDArray, lower: NDArray, upper: NDArray) -> NDArray[np.float32]:
    """Inverse of :func:`action_to_genome` (genes with ``lower == upper`` map to 0)."""
    span = np.where(upper > lower, upper - lower, 1.0)
    return (2.0 * (np.asarray(genome, dtype=np.float64) - lower) / span - 1.0).astype(np.float32)


def check_action(action: Any, shape: tuple[int, ...]) -> tuple[NDArray[np.float64], int]:
    """``action`` as float64 clipped to ``[-1, 1]``, and how many entries were clipped.

    ``ValueError`` for a wrong shape or a NaN / infinite entry (naming its index).
    """
    a = real_array(action, "action")
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise ValueError(f"action has a non-finite value {a.flat[bad[0]]!r} at index {int(bad[0])}"
                         + (f" (and {bad.size - 1} more)" if bad.size > 1 else ""))
    n_clipped = int(np.count_nonzero((a < -1.0) | (a > 1.0)))
    return np.clip(a, -1.0, 1.0), n_clipped


class NaoCPGEnv(gymnasium.Env, utils.EzPickle):
    r"""
    ## Description
    NAO H25 walks in MuJoCo driven by the 8-oscillator Matsuoka CPG of Zhang et al.
    (ROBIO 2013). The action is a whole CPG genome (99 genes for the straight gait, 105 for
    the circular one); one step runs the CPG with it, turns its outputs into joint targets,
    walks the robot for ``n_cycles`` gait cycles and scores the walk and the CPG's fit to
    the reference gait. The episode then ends: this is a one-step (bandit) environment for
    black-box optimizers and for RL over genomes. :func:`nao_cpg_env.evaluate_population`
    gives the same result for many genomes at once, fast.

    ## Action Space
    `Box(-1, 1, (n_genes,), float32)`, mapped affinely onto the genome bounds
    `net.lower .. net.upper` of `paper_network(gait)` (gene order `net.gene_names`):
    `gene = lower + (a + 1) / 2 * (upper - lower)`. Out-of-range entries are clipped and
    counted in `info["action_clipped"]`; a NaN or infinite entry raises `ValueError`
    naming its index. :func:`genome_to_action` is the inverse map.

    ## Observation Space
    A constant context vector, `Box((4,), float32)`:

    | Num | Observation                                   | Min  | Max | Unit    |
    |-----|-----------------------------------------------|------|-----|---------|
    | 0   | gait index (0 straight, 1 circular)           | 0    | 1   | -       |
    | 1   | target forward progress per cycle (0.04)      | 0    | 1   | m       |
    | 2   | target yaw per step (0, or -0.349: right turn)| -pi  | pi  | rad     |
    | 3   | gait cycle (3.0)                              | 0    | 10  | s       |

    ## Episode (one step)
    1. CPG from its initial state, `cpg_dt` output steps (each made of Heun substeps, see
       `nao_cpg_env.cpg`), long enough for the fit window (10-15 s,
       `nao_cpg_env.paper.FIT_WINDOW`), the orbit window (20-32 s, docs/fit.md) and the walk;
    2. leg targets by the project's rule (`nao_cpg_env.targets`) from the CPG outputs from
       `cpg_warmup` s on, linearly interpolated to the 2 ms physics step;
    3. from the `stand` keyframe: `settle_time` s holding the stand pose, `transition_time`
       s blending into the CPG targets (half-cosine ramp), `n_cycles` x 3 s of CPG targets.
    The *walking window* (where walking figures are measured) runs from the end of settling
    to the end of the rollout or the fall.

    ## Rewards
    `reward = reward_forward + reward_heading + reward_alive + reward_upright + reward_energy + reward_fit`, each in `info`:

    | Term             | Value                                                                                       |
    |------------------|---------------------------------------------------------------------------------------------|
    | `reward_forward` | `forward_reward_weight * min(path_distance / (n_cycles * 0.04 m), 1)` (capped: a forward fall must not pay) |
    | `reward_heading` | `-heading_cost_weight * abs(yaw_per_step - target_yaw_per_step) / 0.349 rad`                |
    | `reward_alive`   | `alive_reward * walk_duration / walking window length - fall_penalty * fell`; `-failure_penalty` for a failed rollout |
    | `reward_upright` | `-upright_cost_weight * mean_tilt` (rad)                                                    |
    | `reward_energy`  | `-energy_cost_weight * energy / walk_duration` (mean absolute actuator power, W)            |
    | `reward_fit`     | `-fit_cost_weight * min(fit_error, 10)`; `fit_error` is the `fit_objective`'s error         |

    A failed rollout (CPG or physics diverged) gets 0 for the forward, heading, upright and
    energy terms.

    `info` also holds the raw figures: `fit_error` (the `fit_objective`'s error, from
    `nao_cpg_env.fit`, the optimizers' own pipeline: for `"window"` the overall relative
    error of the CPG outputs to the reference over the fit window,
    `nao_cpg_env.metrics.relative_error`, mean of the 8 joints, at the time shift of the
    reference that fits best: the CPG's phase is its own; for `"cycle"` the same over 4
    reference periods from 20 s on plus the period term, docs/fit.md), `fit_error_window`,
    `fit_error_orbit` (both objectives, whichever is chosen), `fit_period` (s, the left hip
    pitch's over the orbit window; inf: no rhythm), `fit_settled`, `fit_objective`,
    `fit_error_per_joint` (dict by joint, the chosen objective's), `fit_rmse_range`
    (range-normalised RMSE, stricter), `forward_distance` (along the initial heading, m),
    `lateral_drift` (perpendicular to it, left positive, m), `path_distance` (along the
    torso's own heading, m), `yaw` and `yaw_per_step` (rad, left positive), `energy`
    (J, integral of the summed absolute actuator power), `mean_torso_height` (m),
    `mean_tilt` (rad), `walk_duration` (s), `fell`, `time_to_fall` (s from the start of
    the rollout; the rollout's length if it did not fall), `failed`, `cpg_diverged`,
    `failure` (MuJoCo's message), `action_clipped`.
    Which relative error matches the paper: `fit_error` (||y - y_ref|| / ||y_ref||), as
    argued in `nao_cpg_env.metrics`: scale-free, and lenient in the way the paper's
    4-8 % figures for joints swinging about large offsets require.

    ## Starting State
    The `stand` keyframe of the NAO model; deterministic (no noise), so `reset(seed=...)`
    only seeds `np_random`.

    ## Episode End
    ### Termination
    Always after the one step (`terminated=True`). Inside the rollout a fall (torso below
    `min_torso_height` or tilted beyond `max_torso_tilt`, first sample counts) or diverging
    physics (a MuJoCo warning or error, a non-finite state) stops the simulation early.
    ### Truncation
    None.

    ## Arguments
    | Parameter               | Type    | Default      | Description                                                      |
    |-------------------------|---------|--------------|------------------------------------------------------------------|
    | `gait`                  | str     | `"straight"` | `"straight"` (99 genes) or `"circular"` (105 genes)              |
    | `n_cycles`              | int     | `4`          | gait cycles walked after the transition                          |
    | `settle_time`           | float   | `0.5`        | s holding the stand pose first                                   |
    | `transition_time`       | float   | `1.0`        | s blending from stand into the CPG targets                       |
    | `cpg_dt`                | float   | `0.01`       | CPG integration step, s                                          |
    | `cpg_warmup`            | float   | `10.0`       | CPG time at which the robot starts following it, s               |
    | `min_torso_height`      | float   | `0.20`       | fall: torso origin below this height, m                          |
    | `max_torso_tilt`        | float   | `0.8`        | fall: torso z-axis tilted beyond this, rad                       |
    | `forward_reward_weight` | float   | `1.0`        | see Rewards                                                      |
    | `heading_cost_weight`   | float   | `0.5`        | see Rewards                                                      |
    | `alive_reward`          | float   | `1.0`        | see Rewards                                                      |
    | `fall_penalty`          | float   | `1.0`        | see Rewards                                                      |
    | `failure_penalty`       | float   | `2.0`        | see Rewards                                                      |
    | `upright_cost_weight`   | float   | `1.0`        | see Rewards                                                      |
    | `energy_cost_weight`    | float   | `0.01`       | see Rewards                                                      |
    | `fit_cost_weight`       | float   | `1.0`        | see Rewards                                                      |
    | `fit_objective`         | str     | `"window"`   | `"window"` (the paper's 10-15 s) or `"cycle"` (the settled orbit), docs/fit.md |
    | `controller`            | callable | `None`      | closed loop: `genomes (n, n_genes) -> Controller` (made with this env's `cpg_dt` and `cpg_warmup`), stepped every control period inside the batched physics (docs/feedback.md); `None`: the open-loop CPG |
    | `sensors`               | SensorModel | `None`   | what a closed-loop controller's sensors see (noise, delay); `None`: ideal |
    | `render_mode`           | str     | `None`       | `"rgb_array"`: the robot where the last rollout stopped          |
    | `width`, `height`       | int     | `480`, `360` | render size, pixels                                              |

    ## Version History
    * v0: first version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        gait: str = "straight",
        n_cycles: int = ev.N_CYCLES,
        settle_time: float = ev.SETTLE_TIME,
        transition_time: float = ev.TRANSITION_TIME,
        cpg_dt: float = ev.CPG_DT,
        cpg_warmup: float = ev.CPG_WARMUP,
        min_torso_height: float = MIN_TORSO_HEIGHT,
        max_torso_tilt: float = MAX_TORSO_TILT,
        forward_reward_weight: float = ev.FORWARD_REWARD_WEIGHT,
        heading_cost_weight: float = ev.HEADING_COST_WEIGHT,
        alive_reward: float = ev.ALIVE_REWARD,
        fall_penalty: float = ev.FALL_PENALTY,
        failure_penalty: float = ev.FAILURE_PENALTY,
        upright_cost_weight: float = ev.UPRIGHT_COST_WEIGHT,
        energy_cost_weight: float = ev.ENERGY_COST_WEIGHT,
        fit_cost_weight: float = ev.FIT_COST_WEIGHT,
        fit_objective: str = "window",
        controller: Any = None,
        sensors: Any = None,
        render_mode: str | None = None,
        width: int = RENDER_WIDTH,
        height: int = RENDER_HEIGHT,
    ):
        kwargs = dict(
            n_cycles=n_cycles, settle_time=settle_time, transition_time=transition_time, cpg_dt=cpg_dt,
            cpg_warmup=cpg_warmup, min_torso_height=min_torso_height, max_torso_tilt=max_torso_tilt,
            forward_reward_weight=forward_reward_weight, heading_cost_weight=heading_cost_weight,
            alive_reward=alive_reward, fall_penalty=fall_penalty, failure_penalty=failure_penalty,
            upright_cost_weight=upright_cost_weight, energy_cost_weight=energy_cost_weight,
            fit_cost_weight=fit_cost_weight, fit_objective=fit_objective,
        )
        utils.EzPickle.__init__(self, gait, render_mode=render_mode, width=width, height=height, controller=controller,
                                sensors=sensors, **kwargs)
        if controller is not None and not callable(controller):
            raise ValueError(f"controller must be a callable genomes (n, n_genes) -> Controller, got {type(controller).__name__}")
        self.controller, self.sensors = controller, sensors
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.evaluator = ev.make_evaluator(gait, **kwargs)
        self.gait = self.evaluator.gait
        net = self.evaluator.net
        self.genome_lower = np.asarray(net.lower, dtype=np.float64)
        self.genome_upper = np.asarray(net.upper, dtype=np.float64)
        self.gene_names = net.gene_names
        self.action_space = spaces.Box(-1.0, 1.0, (net.n_genes,), np.float32)
        self.observation_space = spaces.Box(
            np.array([0.0, 0.0, -np.pi, 0.0], dtype=np.float32), np.array([1.0, 1.0, np.pi, 10.0], dtype=np.float32),
            dtype=np.float32,
        )
        self._context = self.evaluator.spec.context()
        self._view = TrackingView(self.evaluator.model, width, height)
        self._render_data: mujoco.MjData | None = None
        self._last_state = self.evaluator.stand_state()

    def action_to_genome(self, action: NDArray) -> NDArray[np.float64]:
        """The genome an (in-range) action stands for."""
        return action_to_genome(action, self.genome_lower, self.genome_upper)

    def genome_to_action(self, genome: NDArray) -> NDArray[np.float32]:
        """The action that stands for ``genome``."""
        return genome_to_action(genome, self.genome_lower, self.genome_upper)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._last_state = self.evaluator.stand_state()
        return self._context.copy(), {"gait": self.gait}

    def step(self, action):
        a, n_clipped = check_action(action, self.action_space.shape)
        genome = np.clip(self.action_to_genome(a), self.genome_lower, self.genome_upper)
        if self.controller is None:
            results, states = self.evaluator.evaluate_with_states(genome[None, :], workers=1)
        else:
            from nao_cpg_env.envs.closed_loop import evaluate_controllers

            results, states = evaluate_controllers(self.evaluator, genome[None, :], self.controller, 1, self.sensors)
        info = dict(results[0])
        reward = float(info.pop("reward"))
        info["action_clipped"] = n_clipped
        self._last_state = states[0]
        return self._context.copy(), reward, True, False, info

    def render(self):
        if self.render_mode is None:
            warn_no_render_mode()
            return None
        model = self.evaluator.model
        if self._render_data is None:
            self._render_data = mujoco.MjData(model)
        mujoco.mj_setState(model, self._render_data, self._last_state, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(model, self._render_data)
        return self._view.frame(self._render_data)

    def close(self):
        self._view.close()
