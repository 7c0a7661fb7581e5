"""Open-loop playback of leg joint trajectories through the model's position servos.

From the ``stand`` keyframe the targets blend smoothly (half cosine over
``transition_time``) into the trajectory's first sample, are held for
``hold_time``, then the trajectory plays for ``cycles`` periods. Targets are
interpolated linearly to the physics step. Metrics are taken from the torso
position at the start of each gait cycle: ``forward_per_cycle`` and ``lateral_drift``
along and across the torso's heading at the first cycle, ``distance_per_cycle`` the
mean straight-line distance between successive cycle starts (meaningful when turning),
``yaw_per_step`` the magnitude of the torso's yaw change per step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..joints import LEG_JOINTS
from ..robot import TORSO_BODY, leg_qpos, leg_targets_to_ctrl, load_model, reset_to_stand, stand_pose_vector

#: Torso height (m) below which, or tilt (rad) above which, the robot counts as fallen.
FALL_HEIGHT: float = 0.20
FALL_TILT: float = 0.8


@dataclass
class PlaybackResult:
    """Outcome of a playback; ``measured`` are the joint sensors at the trajectory's samples (LEG_JOINTS order)."""

    fell: bool
    cycles: int
    cycles_completed: float
    forward_per_cycle: float
    distance_per_cycle: float
    lateral_drift: float
    yaw_per_step: float
    yaw_total: float
    turn_direction: str
    torso_height_mean: float
    measured_time: NDArray[np.float64] = field(repr=False)
    measured: NDArray[np.float64] = field(repr=False)
    cycle_poses: NDArray[np.float64] = field(repr=False)
    #: The torso's horizontal position ``(steps, 2)`` at every physics step (``timestep`` s) of the played cycles.
    torso_xy: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    timestep: float = 0.0

    def to_json_dict(self) -> dict:
        keys = ("fell", "cycles", "cycles_completed", "forward_per_cycle", "distance_per_cycle", "lateral_drift", "yaw_per_step", "yaw_total", "turn_direction", "torso_height_mean")
        out = {k: getattr(self, k) for k in keys}
        out["cycle_poses_xy_yaw"] = np.round(self.cycle_poses, 5).tolist()
        return out


def _torso_pose(data: mujoco.MjData, torso: int) -> tuple[NDArray[np.float64], float, float]:
    pos = data.xpos[torso].copy()
    mat = data.xmat[torso].reshape(3, 3)
    yaw = float(np.arctan2(mat[1, 0], mat[0, 0]))
    tilt = float(np.arccos(np.clip(mat[2, 2], -1.0, 1.0)))
    return pos, yaw, tilt


def play(
    cycle_targets: NDArray[np.float64],
    dt: float,
    cycles: int,
    model: mujoco.MjModel | None = None,
    transition_time: float = 1.5,
    hold_time: float = 0.5,
    frame_callback: Callable[[mujoco.MjModel, mujoco.MjData], None] | None = None,
    frame_every: float = 1 / 30,
) -> PlaybackResult:
    """Play one gait cycle of leg targets ``(N, 12)`` (LEG_JOINTS order, sample k at k*dt) ``cycles`` times."""
    targets = np.asarray(cycle_targets, dtype=float)
    if targets.ndim != 2 or targets.shape[1] != len(LEG_JOINTS):
        raise ValueError(f"cycle_targets must be (N, {len(LEG_JOINTS)}) in LEG_JOINTS order, got {targets.shape}")
    if cycles < 1:
        raise ValueError(f"cycles must be >= 1, got {cycles}")
    model = load_model() if model is None else model
    data = mujoco.MjData(model)
    reset_to_stand(model, data)
    torso = model.body(TORSO_BODY).id
    stand = stand_pose_vector(model)
    n = targets.shape[0]
    period = n * dt
    h = model.opt.timestep
    pre = transition_time + hold_time
    total = pre + cycles * period
    n_steps = int(round(total / h))
    per_sample = int(round(dt / h))
    fell = False
    heights, poses, measured, mtime, path = [], [], [], [], []
    next_frame = 0.0
    t_end = total
    for step in range(n_steps + 1):
        t = step * h
        if t < transition_time:
            s = 0.5 - 0.5 * np.cos(np.pi * t / transition_time)
            target = stand + s * (targets[0] - stand)
        elif t < pre:
            target = targets[0]
        else:
            x = (t - pre) / dt
            i = int(np.floor(x))
            frac = x - i
            target = targets[i % n] * (1 - frac) + targets[(i + 1) % n] * frac
        if t >= pre - 1e-9 and (step - int(round(pre / h))) % per_sample == 0:
            k = (step - int(round(pre / h))) // per_sample
            if k % n == 0:
                pos, yaw, _ = _torso_pose(data, torso)
                poses.append((pos[0], pos[1], yaw))
            if k < cycles * n:
                measured.append(leg_qpos(model, data))
                mtime.append(k * dt)
                heights.append(data.xpos[torso][2])
        if frame_callback is not None and t >= next_frame:
            frame_callback(model, data)
            next_frame += frame_every
        if t >= pre - 1e-9:
            path.append(data.xpos[torso][:2].copy())
        if step == n_steps:
            break
        data.ctrl[:] = leg_targets_to_ctrl(target)
        mujoco.mj_step(model, data)
        _, _, tilt = _torso_pose(data, torso)
        if data.xpos[torso][2] < FALL_HEIGHT or tilt > FALL_TILT:
            fell = True
            t_end = t
            break
    poses_arr = np.array(poses) if poses else np.zeros((1, 3))
    done = max(len(poses) - 1, 0)
    if done >= 1:
        d = poses_arr[-1, :2] - poses_arr[0, :2]
        yaw0 = poses_arr[0, 2]
        forward = float(d @ [np.cos(yaw0), np.sin(yaw0)]) / done
        lateral = float(d @ [-np.sin(yaw0), np.cos(yaw0)])
        yaw_total = float(np.sum(np.diff(np.unwrap(poses_arr[:, 2]))))
        distance = float(np.mean(np.linalg.norm(np.diff(poses_arr[:, :2], axis=0), axis=1)))
    else:
        forward = lateral = yaw_total = distance = 0.0
    yaw_step = abs(yaw_total) / (2 * done) if done else 0.0
    return PlaybackResult(
        fell=fell,
        cycles=cycles,
        cycles_completed=float(max(0.0, (t_end - pre) / period)) if fell else float(cycles),
        forward_per_cycle=forward,
        distance_per_cycle=distance,
        lateral_drift=abs(lateral),
        yaw_per_step=yaw_step,
        yaw_total=yaw_total,
        turn_direction="right" if yaw_total < 0 else "left",
        torso_height_mean=float(np.mean(heights)) if heights else float("nan"),
        measured_time=np.array(mtime),
        measured=np.array(measured) if measured else np.zeros((0, len(LEG_JOINTS))),
        cycle_poses=poses_arr,
        torso_xy=np.array(path) if path else np.zeros((0, 2)),
        timestep=float(h),
    )
