"""Offscreen pictures of the NAO model: the tracking view the envs render, a frame grabber for
open-loop playback, the stand picture and the joint-sweep video."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from nao_cpg_env import robot
from nao_cpg_env.joints import LEG_JOINTS

#: Offscreen render size, pixels.
RENDER_WIDTH: int = 480
RENDER_HEIGHT: int = 360
#: The model's camera that follows the robot.
RENDER_CAMERA: str = robot.TRACK_CAMERA


class TrackingView:
    """Offscreen ``rgb_array`` frames of an ``MjData`` from the model's tracking camera (renderer made on first use)."""

    def __init__(self, model: mujoco.MjModel, width: int = RENDER_WIDTH, height: int = RENDER_HEIGHT):
        if int(width) != width or int(height) != height or width < 1 or height < 1:
            raise ValueError(f"render width and height must be positive integers, got {width!r}, {height!r}")
        self.model, self.width, self.height = model, int(width), int(height)
        self._renderer: mujoco.Renderer | None = None

    def frame(self, data: mujoco.MjData) -> NDArray[np.uint8]:
        """The current scene of ``data``, ``(height, width, 3)`` uint8 (a fresh array)."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._renderer.update_scene(data, camera=RENDER_CAMERA)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class FrameGrabber:
    """A ``play(..., frame_callback=...)`` callback appending one frame per call to ``frames``,
    from a camera that tracks the torso (renderer made on first use)."""

    def __init__(self, frames: list, width: int = 640, height: int = 480, distance: float = 1.2,
                 elevation: float = -15.0, azimuth: float = 120.0):
        self.frames, self.width, self.height = frames, width, height
        self.distance, self.elevation, self.azimuth = distance, elevation, azimuth
        self._renderer: mujoco.Renderer | None = None
        self._camera: mujoco.MjvCamera | None = None

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if self._renderer is None:
            self._renderer = mujoco.Renderer(model, self.height, self.width)
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            cam.trackbodyid = model.body(robot.TORSO_BODY).id
            cam.distance, cam.elevation, cam.azimuth = self.distance, self.elevation, self.azimuth
            self._camera = cam
        self._renderer.update_scene(data, self._camera)
        self.frames.append(self._renderer.render().copy())


SWEEP = (("HipPitch", -0.6), ("KneePitch", 0.8), ("AnklePitch", 0.4), ("HipRoll", 0.25), ("AnkleRoll", 0.2))


def _camera(lookat, distance: float, azimuth: float, elevation: float) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    return cam


def render_stand(path: Path, width: int = 640, height: int = 480) -> None:
    """PNG of the free-floating model settled on the floor in its stand pose."""
    import imageio.v2 as imageio

    model = robot.load_model()
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    for _ in range(250):
        mujoco.mj_step(model, data)
    with mujoco.Renderer(model, height, width) as renderer:
        renderer.update_scene(data, _camera([0.0, 0.0, 0.26], 1.0, 135.0, -15.0))
        imageio.imwrite(path, renderer.render())


def render_sweep(path: Path, width: int = 640, height: int = 480, fps: int = 30, seconds_per_joint: float = 1.5) -> None:
    """MP4 of the torso bolted in the air, hip pitch, knee, ankle pitch, hip roll and ankle roll of both legs moved in turn."""
    import imageio.v2 as imageio

    model = robot.load_model(fixed_base=True)
    data = mujoco.MjData(model)
    robot.reset_to_stand(model, data)
    stand = robot.stand_pose_vector(model)
    steps_per_frame = int(round(1.0 / (fps * model.opt.timestep)))
    with mujoco.Renderer(model, height, width) as renderer, imageio.get_writer(path, fps=fps) as video:
        cam = _camera([0.0, 0.0, 0.38], 1.1, 135.0, -10.0)
        for suffix, amplitude in SWEEP:
            for frame in range(int(seconds_per_joint * fps)):
                s = amplitude * np.sin(np.pi * frame / (seconds_per_joint * fps)) ** 2
                targets = stand.copy()
                for side in "LR":
                    sign = -1.0 if (side == "R" and "Roll" in suffix) else 1.0
                    targets[LEG_JOINTS.index(side + suffix)] += sign * s
                data.ctrl[:] = robot.leg_targets_to_ctrl(targets)
                for _ in range(steps_per_frame):
                    mujoco.mj_step(model, data)
                renderer.update_scene(data, cam)
                video.append_data(renderer.render())
