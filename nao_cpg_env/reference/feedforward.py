"""Servo feed-forward from inverse dynamics: target offsets that make the position servos hold a planned walk.

The model's servos are soft position loops (``force = kp (target - q) - kv qdot``,
plus joint damping), so under load they sag: the swing foot drops and scuffs. For a planned
whole-body motion this module computes, per sample, the joint torques that realise
it with the ground wrench supplied by the supporting sole(s) (``mj_inverse`` with
contacts and the HipYawPitch coupling switched off, the free-joint wrench split
between the feet by the ZMP's position), and turns them into target offsets
``(tau + kv qdot) / kp``. The two HipYawPitch torques add up on the single motor.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..joints import LEG_JOINTS
from ..robot import ACTUATOR_NAMES, HIP_YAW_PITCH_MASTER, HIP_YAW_PITCH_SLAVE, L_SOLE_SITE, LEG_QPOS_START, LEG_QVEL_START, R_SOLE_SITE
from .generator import Walk
from ..kinematics import rot_y, rot_z


def _qpos_trajectory(walk: Walk) -> NDArray[np.float64]:
    t = walk.time.size
    qpos = np.zeros((t, 7 + len(LEG_JOINTS)))
    qpos[:, :3] = walk.torso_position
    rot = rot_z(walk.torso_yaw) @ rot_y(np.full(t, walk.params.torso_pitch))
    for i in range(t):
        mujoco.mju_mat2Quat(qpos[i, 3:7], np.ascontiguousarray(rot[i]).ravel())
    qpos[:, LEG_QPOS_START:] = walk.angles
    return qpos


def feedforward_offsets(model: mujoco.MjModel, walk: Walk) -> NDArray[np.float64]:
    """Target offsets ``(T, 12)`` (LEG_JOINTS order, RHipYawPitch's folded into LHipYawPitch's) for ``walk``."""
    dt = walk.params.dt
    qpos = _qpos_trajectory(walk)
    t = qpos.shape[0]
    nv = model.nv
    qvel = np.zeros((t, nv))
    for i in range(1, t - 1):
        mujoco.mj_differentiatePos(model, qvel[i], 2 * dt, qpos[i - 1], qpos[i + 1])
    qacc = np.zeros((t, nv))
    qacc[1:-1] = (qvel[2:] - qvel[:-2]) / (2 * dt)
    data = mujoco.MjData(model)
    saved = model.opt.disableflags
    model.opt.disableflags = saved | mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_EQUALITY
    sites = (model.site(L_SOLE_SITE).id, model.site(R_SOLE_SITE).id)
    jac = np.zeros((2, 6, nv))
    kp = {name: float(model.actuator(name).gainprm[0]) for name in ACTUATOR_NAMES}
    out = np.zeros((t, len(LEG_JOINTS)))
    try:
        for i in range(t):
            data.qpos[:] = qpos[i]
            data.qvel[:] = qvel[i]
            data.qacc[:] = qacc[i]
            mujoco.mj_inverse(model, data)
            f = data.qfrc_inverse.copy()
            for k, s in enumerate(sites):
                mujoco.mj_jacSite(model, data, jac[k, :3], jac[k, 3:], s)
            weights = _support_weights(walk, i, data, sites)
            a = [jac[k][:, :6].T for k in range(2)]  # (6 free dofs x 6 wrench)
            gram = sum(weights[k] * a[k] @ a[k].T for k in range(2))
            lam = np.linalg.solve(gram, f[:6])
            tau = f[LEG_QVEL_START:].copy()
            for k in range(2):
                wrench = weights[k] * a[k].T @ lam
                tau -= jac[k][:, LEG_QVEL_START:].T @ wrench
            out[i] = tau
    finally:
        model.opt.disableflags = saved
    master, slave = LEG_JOINTS.index(HIP_YAW_PITCH_MASTER), LEG_JOINTS.index(HIP_YAW_PITCH_SLAVE)
    out[:, master] += out[:, slave]
    out[:, slave] = 0.0
    for j, name in enumerate(LEG_JOINTS):
        if name in kp:
            # position actuator: force = kp (ctrl - q) - kv qdot, so ctrl = q + (tau + kv qdot) / kp
            kv = -float(model.actuator(name).biasprm[2])
            out[:, j] = (out[:, j] + kv * qvel[:, LEG_QVEL_START + j]) / kp[name]
    out[:, slave] = out[:, master]
    return out


def _support_weights(walk: Walk, i: int, data: mujoco.MjData, sites: tuple[int, int]) -> tuple[float, float]:
    """Share of the ground wrench on (left, right): all on the stance foot in single support, by ZMP in double."""
    support = walk.plan.support[i]
    if support in (0, 1):
        return (1.0, 1e-9) if support == 0 else (1e-9, 1.0)
    pl, pr = data.site_xpos[sites[0]][:2], data.site_xpos[sites[1]][:2]
    d = pl - pr
    alpha = float(np.clip((walk.zmp[i] - pr) @ d / max(d @ d, 1e-12), 0.02, 0.98))
    return alpha, 1.0 - alpha
