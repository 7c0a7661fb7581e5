"""Genome -> CPG outputs -> joint targets -> MuJoCo -> walking figures -> reward, for many genomes at once.

:class:`GenomeWalkEvaluator` is the one implementation behind both the
``NaoCPG-v0`` environment's ``step`` (one genome) and
:func:`nao_cpg_env.evaluate_population` (a population): same code path, so the
same genome gives the same figures and reward either way. Each genome:

1. the CPG network runs from its initial state for ``cpg_duration`` seconds
   (one batched call for the whole population, at ``cpg_dt``);
2. the trajectory-fit errors are computed by :mod:`nao_cpg_env.fit` (the optimizers' own
   pipeline): the window objective over :data:`nao_cpg_env.paper.FIT_WINDOW` and the
   cycle objective over the settled orbit; ``fit_objective`` picks the one in the reward;
3. the CPG outputs from ``cpg_warmup`` seconds on (the oscillators' start-up
   transient left out) become the 12 leg targets by the project's fixed rule
   (:mod:`nao_cpg_env.targets`), interpolated to the physics step;
4. MuJoCo simulates, from the ``stand`` keyframe: ``settle_time`` s holding the
   stand pose, ``transition_time`` s blending from the stand pose into the CPG
   targets (``(1 - a) stand + a cpg``, ``a`` a half-cosine ramp from 0 to 1),
   then ``n_cycles`` gait cycles of pure CPG targets. Falls (torso below
   ``min_torso_height`` or tilted above ``max_torso_tilt``) end the rollout
   early; diverging physics is a failed rollout, never an exception;
5. walking figures (:mod:`nao_cpg_env.envs.walking`) are measured over the
   *walking window*, from the end of the settling phase (the start of the
   transition) to the end of the rollout or the fall, and weighted into the
   reward terms.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env import robot
from nao_cpg_env.networks import paper_network
from nao_cpg_env.cpg.network import DEFAULT_DT, CPGState
from nao_cpg_env.envs import rollout
from nao_cpg_env.envs.gaits import GaitSpec, cpg_phase, gait_spec
from nao_cpg_env.fit import FitScorer, check_objective, load_periodic_reference
from nao_cpg_env.envs.walking import (
    MAX_TORSO_TILT, MIN_TORSO_HEIGHT, check_fall_thresholds, cost_of_transport, cycle_chord_per_cycle, gait_figures,
    heading_error_per_cycle,
    lateral_drift_per_metre, quat_tilt, walking_metrics,
)
from nao_cpg_env.joints import CPG_JOINTS
from nao_cpg_env.metrics import overall, range_normalised_rmse
from nao_cpg_env.targets import limit_target_steps, rule_for_gait, velocity_limits
from nao_cpg_env.paper import FIT_WINDOW, GAIT_PERIOD, YAW_PER_STEP

# ----------------------------------------------------------------- schedule
#: Gait cycles walked per rollout.
N_CYCLES: int = 4
#: Seconds holding the stand pose before the CPG takes over (contacts settle).
SETTLE_TIME: float = 0.5
#: Seconds blending from the stand pose into the CPG targets.
TRANSITION_TIME: float = 1.0
#: Integration step of the CPG, seconds (the GA's grid).
CPG_DT: float = DEFAULT_DT
#: CPG time at which the robot starts following it, seconds: the start of the fit window,
#: so the robot walks the part of the CPG output the fit scores, not the start-up transient.
CPG_WARMUP: float = FIT_WINDOW[0]
#: Fewest rows a part of a closed-loop evaluation walks on a thread of its own: a smaller part's physics
#: per 10 ms tick is shorter than its controller's Python step, and two such parts cost more than one
#: batch on both threads (``scripts/bench/bench_closed_loop.py``, docs/feedback.md "Cost").
CLOSED_LOOP_MIN_PART: int = 32

# ------------------------------------------------------------------ rewards
#: Weight of ``min(path_distance / target_distance, 1)``: progress up to the paper's distance counts;
#: the cap keeps a forward fall (the torso lunges ~0.2 m) from paying more than it costs.
FORWARD_REWARD_WEIGHT: float = 1.0
#: Weight of ``|yaw_per_step - target| / YAW_PER_STEP``.
HEADING_COST_WEIGHT: float = 0.5
#: Reward for surviving the whole walking window (scaled by the fraction survived).
ALIVE_REWARD: float = 1.0
#: Penalty for a fall.
FALL_PENALTY: float = 1.0
#: Penalty for a failed rollout (diverging CPG or physics), instead of all physics terms.
FAILURE_PENALTY: float = 2.0
#: Weight of the mean torso tilt (rad) over the walking window.
UPRIGHT_COST_WEIGHT: float = 1.0
#: Weight of the mean absolute actuator power (W) over the walking window.
ENERGY_COST_WEIGHT: float = 0.01
#: Weight of the overall trajectory-fit error (relative error, 1 = 100 %).
FIT_COST_WEIGHT: float = 1.0
#: The fit error enters the reward capped at this value (a wild CPG keeps a finite reward).
FIT_ERROR_CAP: float = 10.0


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms of ``NaoCPG-v0`` (defaults: the module constants)."""

    forward_reward_weight: float = FORWARD_REWARD_WEIGHT
    heading_cost_weight: float = HEADING_COST_WEIGHT
    alive_reward: float = ALIVE_REWARD
    fall_penalty: float = FALL_PENALTY
    failure_penalty: float = FAILURE_PENALTY
    upright_cost_weight: float = UPRIGHT_COST_WEIGHT
    energy_cost_weight: float = ENERGY_COST_WEIGHT
    fit_cost_weight: float = FIT_COST_WEIGHT

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value):
                raise ValueError(f"reward weight {f.name} must be finite, got {value!r}")


def half_cosine_ramp(s: ArrayLike) -> NDArray[np.float64]:
    """0 for ``s <= 0``, 1 for ``s >= 1``, ``(1 - cos(pi s)) / 2`` between."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * s))


def start_blend(times: ArrayLike, settle_time: float, transition_time: float) -> NDArray[np.float64]:
    """The walk's start: the weight of the controller's ctrl against the stand ctrl at ``times`` (s):
    0 while settling, then the half-cosine ramp over ``transition_time`` (a step without one)."""
    t = np.asarray(times, dtype=float)
    if transition_time > 0:
        return half_cosine_ramp((t - settle_time) / transition_time)
    return (t >= settle_time).astype(float)


def make_evaluator(gait: str = "straight", **env_kwargs: Any) -> "GenomeWalkEvaluator":
    """A :class:`GenomeWalkEvaluator` from ``NaoCPG-v0``'s keywords (reward weights by name, the rest as is)."""
    names = {f.name for f in fields(RewardWeights)}
    weights = RewardWeights(**{k: float(v) for k, v in env_kwargs.items() if k in names})
    rest = {k: v for k, v in env_kwargs.items() if k not in names}
    return GenomeWalkEvaluator(gait, weights=weights, **rest)


class GenomeWalkEvaluator:
    """Evaluate CPG genomes of one gait by walking them in MuJoCo (see the module docstring)."""

    def __init__(
        self,
        gait: str = "straight",
        *,
        n_cycles: int = N_CYCLES,
        settle_time: float = SETTLE_TIME,
        transition_time: float = TRANSITION_TIME,
        cpg_dt: float = CPG_DT,
        cpg_warmup: float = CPG_WARMUP,
        min_torso_height: float = MIN_TORSO_HEIGHT,
        max_torso_tilt: float = MAX_TORSO_TILT,
        weights: RewardWeights = RewardWeights(),
        model: mujoco.MjModel | None = None,
        fit_objective: str = "window",
    ):
        if int(n_cycles) != n_cycles or n_cycles < 1:
            raise ValueError(f"n_cycles must be a positive integer, got {n_cycles!r}")
        for name, value in (("settle_time", settle_time), ("transition_time", transition_time), ("cpg_warmup", cpg_warmup)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (np.isfinite(cpg_dt) and cpg_dt > 0):
            raise ValueError(f"cpg_dt must be positive, got {cpg_dt!r}")
        self.spec: GaitSpec = gait_spec(gait)
        self.gait = self.spec.name
        self.net = paper_network(self.gait)
        self.rule = rule_for_gait(self.gait)
        self.n_cycles = int(n_cycles)
        self.settle_time = float(settle_time)
        self.transition_time = float(transition_time)
        self.cpg_dt = float(cpg_dt)
        self.cpg_warmup = float(cpg_warmup)
        self.min_torso_height, self.max_torso_tilt = check_fall_thresholds(min_torso_height, max_torso_tilt)
        self.weights = weights
        self.fit_objective = check_objective(fit_objective)

        # a variant of the NAO model (e.g. another timestep or floor, with the probes) may be given
        self.model = rollout.probed_model() if model is None else model
        self.mass = float(np.sum(self.model.body_mass))
        self.gravity = float(np.linalg.norm(self.model.opt.gravity))
        self.keyframe = int(self.model.key(robot.STAND_KEYFRAME).id)
        self.stand_ctrl = self.model.key(robot.STAND_KEYFRAME).ctrl.copy()
        self.dt = float(self.model.opt.timestep)
        walk_time = self.n_cycles * GAIT_PERIOD
        self.walk_start_step = int(round(self.settle_time / self.dt))
        self.walk_time = self.transition_time + walk_time
        self.n_steps = self.walk_start_step + int(round(self.walk_time / self.dt))
        self.duration = self.n_steps * self.dt

        # CPG time grid, long enough for the fit window and for the walk
        self._fit = FitScorer(self.net, load_periodic_reference(self.gait), self.cpg_dt, FIT_WINDOW)
        needed = max(self._fit.duration, self.cpg_warmup + self.transition_time + walk_time + self.cpg_dt)
        self.cpg_steps = int(np.ceil(needed / self.cpg_dt - 1e-9))
        self.cpg_duration = self.cpg_steps * self.cpg_dt
        self.cpg_times = self.net.times(self.cpg_duration, self.cpg_dt)

        # physics step k applies ctrl during [k dt, (k+1) dt): CPG time of step k and blend weight
        t_phys = np.arange(self.n_steps) * self.dt
        tau = self.cpg_warmup + (t_phys - self.settle_time)
        pos = np.clip((tau - self.cpg_times[0]) / self.cpg_dt, 0.0, self.cpg_steps - 1.0)
        self._i0 = np.minimum(np.floor(pos).astype(np.intp), self.cpg_steps - 2)
        self._w = (pos - self._i0)[None, :, None]
        self._stand_targets = robot.stand_pose_vector(self.model)
        ramp = start_blend(t_phys, self.settle_time, self.transition_time)
        self._blend = ramp[None, :, None]
        #: Largest step of each ctrl entry between two physics steps: the joint's velocity limit x dt.
        self.ctrl_max_step = velocity_limits(robot.ACTUATOR_NAMES) * self.dt

    # ------------------------------------------------------------------ API
    @property
    def n_genes(self) -> int:
        return self.net.n_genes

    def evaluate(self, genomes: ArrayLike, workers: int = 1) -> list[dict[str, Any]]:
        """Figures and reward terms of each genome ``(P, n_genes)`` (or one ``(n_genes,)``).

        Genes must be finite and inside the network's bounds (``ValueError`` naming the
        gene otherwise). Returns one dict per genome: ``reward`` plus the ``info`` of
        ``NaoCPG-v0.step``. Identical for any ``workers`` (threads).
        """
        return self.evaluate_with_states(genomes, workers)[0]

    def evaluate_with_states(self, genomes: ArrayLike, workers: int = 1, *,
                             stepper: Callable[[NDArray[np.float64], NDArray[np.float64], CPGState], rollout.Stepper] | None = None,
                             ) -> tuple[list[dict[str, Any]], NDArray[np.float64]]:
        """:meth:`evaluate`, plus each genome's physics state where its rollout stopped
        (``mjSTATE_INTEGRATION`` rows, ``(P, nstate)``; the stand keyframe's for a failed CPG).

        ``stepper``: ``(genomes (n, n_genes), outputs (n, T, 8), warm_state, rows (n,)) -> rollout.Stepper``
        of simulated rows (``outputs``: their open-loop CPG's, which the fit error is computed from;
        ``warm_state``: the CPG state at the end of the warm-up, sample ``cpg_warmup / cpg_dt``; ``rows``:
        their indices in ``genomes``), which steps the rollouts itself (a closed-loop controller, see
        :func:`nao_cpg_env.envs.closed_loop.evaluate_controllers`) instead of playing the
        open-loop CPG's targets. The fit error stays the genome's open-loop CPG's. With ``workers`` > 1
        and at least :data:`CLOSED_LOOP_MIN_PART` rows per worker the rows are cut into parts, each with
        its own stepper, walked side by side on one physics thread each (a controller's Python step then
        overlaps another part's physics).
        """
        g = self.net.validate(genomes, check_bounds=True)
        if int(workers) != workers or workers < 1:
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        n_pop = g.shape[0]
        if stepper is None:
            outputs, cpg_diverged = self.net.simulate(g, duration=self.cpg_duration, dt=self.cpg_dt, return_status=True)
        else:
            outputs, cpg_diverged, warm_state = self.open_loop_with_warm_state(g)
        fit = self._fit.scores(outputs)
        fit_rmse = self._rmse(outputs, fit)
        ok = ~cpg_diverged & np.all(np.isfinite(outputs), axis=(1, 2))
        traj = None
        sims = np.flatnonzero(ok)
        if sims.size and stepper is None:
            traj = rollout.simulate(
                self.model, self.keyframe, self._controls(outputs[sims]), sims.size, self.n_steps, workers=int(workers),
                min_height=self.min_torso_height, max_tilt=self.max_torso_tilt, window_start=self.walk_start_step,
            )
        elif sims.size:
            traj = self._closed_loop(stepper, g, outputs, warm_state, sims, int(workers))
        states = np.tile(self.stand_state(), (n_pop, 1))
        if traj is not None:
            states[sims] = traj.final_state
        results = []
        row_of = {int(s): j for j, s in enumerate(sims)}
        for p in range(n_pop):
            j = row_of.get(p)
            results.append(self._score(p, j, traj, fit, fit_rmse[p], bool(cpg_diverged[p] or not ok[p])))
        return results, states

    def _closed_loop(self, stepper, genomes, outputs, warm_state: CPGState, sims: NDArray[np.intp],
                     workers: int) -> rollout.RolloutTrajectories:
        """The rollouts of rows ``sims`` stepped by ``stepper`` (:meth:`evaluate_with_states`), in
        ``workers`` parts side by side."""
        def walk(part: NDArray[np.intp], threads: int) -> rollout.RolloutTrajectories:
            made = stepper(genomes[part], outputs[part], CPGState(warm_state.x[part], warm_state.v[part]), part)
            return rollout.simulate(self.model, self.keyframe, made, part.size, self.n_steps, workers=threads,
                                    min_height=self.min_torso_height, max_tilt=self.max_torso_tilt,
                                    window_start=self.walk_start_step)

        parts = np.array_split(sims, max(1, min(workers, sims.size // CLOSED_LOOP_MIN_PART)))
        if len(parts) == 1:
            return walk(sims, workers)
        return rollout.concatenate_trajectories(rollout.side_by_side(lambda part: walk(part, 1), parts, len(parts)))

    def open_loop_with_warm_state(self, genomes: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_], CPGState]:
        """The CPG outputs ``(P, cpg_steps, 8)`` and divergence ``(P,)`` :meth:`evaluate` computes (the same
        numbers: integrated as the warm-up, then the rest from its end state), and the CPG state at the end
        of the warm-up (a closed-loop controller starts its ticks there; the initial state where
        ``cpg_warmup`` is 0, and for rows that diverged in it)."""
        n_warm = int(round(self.cpg_warmup / self.cpg_dt))
        start = self.net.initial_state(genomes.shape[0])
        if n_warm == 0:
            outputs, diverged = self.net.simulate(genomes, duration=self.cpg_duration, dt=self.cpg_dt, return_status=True)
            return outputs, diverged, start
        head, diverged, warm = self.net.simulate(genomes, duration=n_warm * self.cpg_dt, dt=self.cpg_dt,
                                                 return_status=True, return_state=True)
        warm = CPGState(np.where(diverged[:, None], start.x, warm.x), np.where(diverged[:, None], start.v, warm.v))
        tail, tail_diverged = self.net.simulate(genomes, duration=(self.cpg_steps - n_warm) * self.cpg_dt, dt=self.cpg_dt,
                                                return_status=True, initial_state=warm)
        tail[diverged] = np.nan
        return np.concatenate([head, tail], axis=1), diverged | tail_diverged, warm

    def control_sequences(self, genomes: ArrayLike) -> NDArray[np.float64]:
        """The ``ctrl`` every physics step of the rollout applies, ``(P, n_steps, nu)``, as :meth:`evaluate`
        feeds them (NaN rows for genomes whose CPG diverged). For playback and benchmarks."""
        g = self.net.validate(genomes, check_bounds=True)
        outputs, diverged = self.net.simulate(g, duration=self.cpg_duration, dt=self.cpg_dt, return_status=True)
        out = np.full((g.shape[0], self.n_steps, self.model.nu), np.nan)
        ok = ~diverged & np.all(np.isfinite(outputs), axis=(1, 2))
        if ok.any():
            out[ok] = self._controls(outputs[ok])(np.arange(int(ok.sum())), 0, self.n_steps)
        return out

    def replay(self, genome: ArrayLike, every: int = 1, stop_on_fall: bool = True):
        """Yield ``(step, data)`` every ``every`` physics steps of ``genome``'s rollout, run by a
        plain ``mj_step`` loop on :meth:`control_sequences` (the same states as :meth:`evaluate`'s
        rollout; for rendering a video). Stops after the fall unless ``stop_on_fall=False``."""
        if int(every) != every or every < 1:
            raise ValueError(f"every must be a positive integer, got {every!r}")
        ctrl = self.control_sequences(np.asarray(genome, dtype=float)[None, :])[0]
        if not np.all(np.isfinite(ctrl)):
            raise ValueError("the genome's CPG diverges: there is no rollout to replay")
        data = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, data, self.keyframe)
        adr = rollout.root_qpos_address(self.model)
        for k in range(self.n_steps):
            data.ctrl[:] = ctrl[k]
            mujoco.mj_step(self.model, data)
            fallen = data.qpos[adr + 2] < self.min_torso_height or quat_tilt(data.qpos[adr + 3 : adr + 7]) > self.max_torso_tilt
            if k % every == every - 1 or (fallen and stop_on_fall) or k == self.n_steps - 1:
                yield k, data
            if fallen and stop_on_fall:
                return

    def control_schedule(self) -> dict[str, Any]:
        """The per-physics-step schedule the rollout's ctrl follows, for a closed-loop stepper
        (:func:`nao_cpg_env.envs.closed_loop.evaluator_stepper`): ``stand_ctrl``, ``walk_start_step``,
        ``blend (n_steps,)``, ``cpg_index``/``cpg_weight (n_steps,)`` (the CPG samples each step
        interpolates between, and the weight of the later one) and ``max_step (nu,)`` (the rate limit)."""
        return {"stand_ctrl": self.stand_ctrl.copy(), "walk_start_step": self.walk_start_step,
                "blend": self._blend[0, :, 0].copy(), "cpg_index": self._i0.copy(), "cpg_weight": self._w[0, :, 0].copy(),
                "max_step": self.ctrl_max_step.copy()}

    def _controls(self, outputs: NDArray[np.float64]) -> rollout.ControlFn:
        """Controls of rollout steps ``start..stop-1`` from finite CPG outputs ``(n, cpg_steps, 8)``.

        The target rule is applied per chunk, to the CPG samples the chunk reads of the
        simulations still running (a fallen genome costs no further targets); the rule
        works sample by sample, so this equals converting the whole output at once.
        Targets the rule cannot give (non-finite) become NaN controls, which MuJoCo flags
        as an unstable simulation: a failed rollout. The ctrl is rate-limited
        (:func:`nao_cpg_env.targets.limit_target_steps`, ``ctrl_max_step`` per physics step,
        from the stand ctrl on), so a phase-estimator reset cannot make a target jump; the
        limiter's state is carried from chunk to chunk, so chunks must be asked for in order
        per simulation (a chunk starting at step 0 restarts it).
        """
        phase = cpg_phase(self.rule, outputs, self.cpg_dt)
        last_ctrl = np.tile(self.stand_ctrl, (outputs.shape[0], 1))
        next_start = np.zeros(outputs.shape[0], dtype=np.intp)

        def controls(ids: NDArray[np.intp], start: int, stop: int) -> NDArray[np.float64]:
            i0 = self._i0[start:stop]
            lo, hi = int(i0.min()), int(i0.max()) + 2
            targets = self.rule(outputs[ids, lo:hi], phase[ids, lo:hi])
            bad = ~np.all(np.isfinite(targets), axis=(1, 2))
            targets[bad] = self._stand_targets
            c = robot.leg_targets_to_ctrl(targets)
            c[bad] = np.nan
            j, w = i0 - lo, self._w[:, start:stop]
            cpg = (1.0 - w) * c[:, j] + w * c[:, j + 1]
            a = self._blend[:, start:stop]
            if start == 0:
                last_ctrl[ids] = self.stand_ctrl
            elif np.any(next_start[ids] != start):
                raise ValueError(f"controls of steps {start}..{stop} asked for out of order")
            limited = limit_target_steps((1.0 - a) * self.stand_ctrl + a * cpg, last_ctrl[ids], self.ctrl_max_step)
            last_ctrl[ids] = limited[:, -1]
            next_start[ids] = stop
            return limited

        return controls

    def stand_state(self) -> NDArray[np.float64]:
        """The ``mjSTATE_INTEGRATION`` state of the stand keyframe (where every rollout starts)."""
        data = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, data, self.keyframe)
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, data, state, spec)
        return state

    # ------------------------------------------------------------ internals
    def _rmse(self, outputs: NDArray[np.float64], fit) -> NDArray[np.float64]:
        """Range-normalised RMSE per joint ``(P, 8)`` over the fit window at each genome's best window shift."""
        win = self._fit.window
        y = outputs[:, win.rows]
        out = np.full((y.shape[0], len(CPG_JOINTS)), np.inf)
        for p in np.flatnonzero(np.all(np.isfinite(y), axis=(1, 2))):
            out[p] = range_normalised_rmse(y[p], win.target(float(fit.window_shift[p])))
        return out

    def _score(self, p: int, j: int | None, traj, fit, fit_rmse, cpg_failed: bool) -> dict[str, Any]:
        w = self.weights
        chosen = fit.window_per_joint[p] if self.fit_objective == "window" else fit.orbit_per_joint[p]
        fit_error = float(fit.error(self.fit_objective)[p])
        fit_error = fit_error if np.isfinite(fit_error) else float("inf")
        orbit, period = float(fit.orbit_error[p]), float(fit.period[p])
        info: dict[str, Any] = {
            "fit_error": fit_error,
            "fit_error_per_joint": dict(zip(CPG_JOINTS, map(float, chosen))),
            "fit_objective": self.fit_objective,
            "fit_error_window": float(fit.window_error[p]) if np.isfinite(fit.window_error[p]) else float("inf"),
            "fit_error_orbit": orbit if np.isfinite(orbit) else float("inf"),
            "fit_period": period if np.isfinite(period) else float("inf"),  # inf: no rhythm
            "fit_settled": bool(fit.settled[p]),
            "fit_rmse_range": float(overall(fit_rmse)) if np.all(np.isfinite(fit_rmse)) else float("inf"),
            "cpg_diverged": cpg_failed,
        }
        failed = cpg_failed or traj is None or bool(traj.failed[j])
        fell = False
        time_to_fall = self.duration
        if failed:
            figures = dict.fromkeys(
                ("forward_distance", "lateral_drift", "path_distance", "yaw", "yaw_per_step", "energy",
                 "mean_torso_height", "mean_tilt", "duration"), 0.0)
            quality = self.quality_figures(None, None, 0, 0)
            failure = "CPG diverged or gave non-finite targets" if cpg_failed else traj.failure[j]
        else:
            k = int(traj.fall_step[j])
            fell = k >= 0
            end = k + 1 if fell else self.n_steps
            if fell:
                time_to_fall = (k + 1) * self.dt
            start = min(max(self.walk_start_step - 1, 0), end)  # the sample at the end of settling
            m = walking_metrics(traj.position[j, start:end], traj.quat[j, start:end], traj.power[j, start:end], self.dt)
            figures = m.as_dict()
            quality = self.quality_figures(traj, j, start, end)
            failure = ""
        target_distance = self.n_cycles * self.spec.forward_per_cycle
        survived = figures["duration"] / self.walk_time
        terms = {
            "reward_fit": -w.fit_cost_weight * min(fit_error, FIT_ERROR_CAP),
        }
        if failed:
            terms.update(reward_forward=0.0, reward_heading=0.0, reward_upright=0.0, reward_energy=0.0,
                         reward_alive=-w.failure_penalty)
        else:
            mean_power = figures["energy"] / figures["duration"] if figures["duration"] > 0 else 0.0
            terms.update(
                reward_forward=w.forward_reward_weight * min(figures["path_distance"] / target_distance, 1.0),
                reward_heading=-w.heading_cost_weight * abs(figures["yaw_per_step"] - self.spec.yaw_per_step) / YAW_PER_STEP,
                reward_alive=w.alive_reward * survived - (w.fall_penalty if fell else 0.0),
                reward_upright=-w.upright_cost_weight * figures["mean_tilt"],
                reward_energy=-w.energy_cost_weight * mean_power,
            )
        reward = float(sum(terms.values()))
        out = {"reward": reward, **{k: float(v) for k, v in terms.items()}, **info}
        out.update({k: float(v) for k, v in figures.items() if k != "duration"})
        out.update(walk_duration=float(figures["duration"]), fell=bool(fell), time_to_fall=float(time_to_fall),
                   failed=bool(failed), failure=failure)
        out.update(quality)
        return out

    def quality_figures(self, traj, j: int | None, start: int, end: int, *, mass: float | None = None) -> dict[str, Any]:
        """The gait-quality figures of simulation ``j`` of a probed rollout over samples ``start..end-1``
        (zeros for ``traj=None``): :func:`~nao_cpg_env.envs.walking.gait_figures`, lateral drift per metre,
        heading error per cycle, cost of transport (``mass`` defaults to the model's), torque
        saturation and peak speed / limit per actuator (dicts by name, and their maxima)."""
        names = robot.ACTUATOR_NAMES
        if traj is not None and traj.feet is None:
            return {}  # a model given without the probes: no gait figures
        if traj is None or end - start < 2:
            feet = gait_figures(np.zeros((1, 2)), np.zeros((1, 2, 2)), np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1), self.dt).as_dict()
            zeros = dict.fromkeys(names, 0.0)
            return {**feet, "lateral_drift_per_metre": 0.0, "heading_error_per_cycle": 0.0, "cycle_chord_per_cycle": 0.0,
                    "positive_work": 0.0,
                    "cost_of_transport": 0.0, "torque_saturation": zeros, "torque_saturation_max": 0.0,
                    "peak_speed_ratio": dict(zeros), "peak_speed_ratio_max": 0.0}
        f = traj.feet.of(j, start, end)
        feet = gait_figures(f.low_z, f.sole_xy, f.yaw, f.force, f.touch, self.dt, gait_period=self.spec.period).as_dict()
        m = walking_metrics(traj.position[j, start:end], traj.quat[j, start:end], traj.power[j, start:end], self.dt)
        act = traj.actuators.figures(j)
        mass = self.mass if mass is None else float(mass)
        return {
            **feet,
            "lateral_drift_per_metre": lateral_drift_per_metre(m.lateral_drift, m.path_distance),
            "heading_error_per_cycle": heading_error_per_cycle(m.yaw, m.duration, self.spec.yaw_per_step, self.spec.period),
            "cycle_chord_per_cycle": cycle_chord_per_cycle(traj.position[j, start:end], self.dt, self.spec.period),
            "positive_work": act["positive_work"],
            "cost_of_transport": cost_of_transport(act["positive_work"], mass, self.gravity, m.path_distance),
            "torque_saturation": dict(zip(names, map(float, act["torque_saturation"]))),
            "torque_saturation_max": float(np.max(act["torque_saturation"])),
            "peak_speed_ratio": dict(zip(names, map(float, act["peak_speed_ratio"]))),
            "peak_speed_ratio_max": float(np.max(act["peak_speed_ratio"])),
        }
