"""A robot motion as the motion-tracking frameworks consume it: resampled, with MuJoCo body poses and velocities.

:func:`reference_track` turns a :class:`~br_sdk.core.motion_types.RobotMotion` into a :class:`ReferenceTrack`:

- resampling to ``fps`` (:func:`resample_robot_motion`): root position and joint angles linearly, the root
  orientation by spherical linear interpolation (``scipy.spatial.transform.Slerp``); output frames at ``k / fps``
  seconds, never past the last input frame;
- body poses by MuJoCo forward kinematics of the robot's compiled model (``mujoco.mj_kinematics``): the origin
  (``xpos``) and orientation (``xquat``, wxyz) of every body frame, world frame; quaternion signs continuous in time
  (each body's first with w ≥ 0), as are the root's;
- velocities (:func:`finite_difference`, :func:`so3_derivative`): positions and joint angles by central differences
  (one-sided at the two ends, ``numpy.gradient``), orientations by the SO(3) derivative
  ``ω_t = log(R_{t+1} R_{t-1}ᵀ) / (2 Δt)`` (one-sided at the ends), all in the world frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from br_sdk.core.errors import MotionError
from br_sdk.core.motion_types import RobotMotion
from br_sdk.core.rotations import continuous_quaternions
from br_sdk.robots.embodiment import Embodiment


def output_times(num_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    """Seconds of the output frames ``k / fps_out`` for ``k = 0 … floor((T − 1) · fps_out / fps_in)``."""
    if num_frames < 1:
        return np.zeros(0)
    n_out = math.floor((num_frames - 1) * fps_out / fps_in + 1e-9) + 1
    return np.arange(n_out) / fps_out


def resample_robot_motion(motion: RobotMotion, fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample a robot motion to ``fps``.

    Returns:
        (root_pos [T', 3] m, root_quat [T', 4] wxyz, dof_pos [T', d] rad), float64. The motion itself (as float64)
        when ``fps`` equals its rate.
    """
    pos = np.asarray(motion.root_pos, dtype=np.float64)
    quat = np.asarray(motion.root_quat, dtype=np.float64)
    quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    dof = np.asarray(motion.dof_pos, dtype=np.float64)
    t_n = motion.num_frames
    if math.isclose(fps, motion.fps, rel_tol=1e-9) or t_n < 2:
        return pos, quat, dof
    t_in = np.arange(t_n) / motion.fps
    t_out = np.minimum(output_times(t_n, motion.fps, fps), t_in[-1])
    u = t_out * motion.fps
    i0 = np.clip(np.floor(u).astype(int), 0, t_n - 1)
    i1 = np.minimum(i0 + 1, t_n - 1)
    w = (u - i0)[:, None]
    lerp = lambda a: (1.0 - w) * a[i0] + w * a[i1]  # noqa: E731
    rot = Slerp(t_in, Rotation.from_quat(quat, scalar_first=True))(t_out)
    out_quat = rot.as_quat(scalar_first=True)
    out_quat *= np.where(np.sum(out_quat * quat[i0], axis=1, keepdims=True) < 0, -1.0, 1.0)  # keep the sign
    return lerp(pos), out_quat, lerp(dof)


def finite_difference(x: np.ndarray, dt: float) -> np.ndarray:
    """d/dt of [T, ...] samples ``dt`` seconds apart: central differences, one-sided at the ends; zeros when T < 2."""
    x = np.asarray(x, dtype=np.float64)
    if len(x) < 2:
        return np.zeros_like(x)
    return np.gradient(x, dt, axis=0)


def so3_derivative(quat_wxyz: np.ndarray, dt: float) -> np.ndarray:
    """World-frame angular velocity [T, ..., 3] rad/s of orientations [T, ..., 4] (wxyz) ``dt`` seconds apart.

    Interior frames: ``log(R_{t+1} R_{t-1}ᵀ) / (2 Δt)``; the first and last: ``log(R_1 R_0ᵀ) / Δt`` and
    ``log(R_{T-1} R_{T-2}ᵀ) / Δt``. Zeros when T < 2.
    """
    q = np.asarray(quat_wxyz, dtype=np.float64)
    n = q.shape[0]
    if n < 2:
        return np.zeros((*q.shape[:-1], 3))

    def rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # log(R_a R_bᵀ), [k, ..., 3]
        ra = Rotation.from_quat(a.reshape(-1, 4), scalar_first=True)
        rb = Rotation.from_quat(b.reshape(-1, 4), scalar_first=True)
        return (ra * rb.inv()).as_rotvec().reshape(*a.shape[:-1], 3)

    out = np.empty((*q.shape[:-1], 3))
    if n > 2:
        out[1:-1] = rel(q[2:], q[:-2]) / (2 * dt)
    out[:1] = rel(q[1:2], q[:1]) / dt
    out[-1:] = rel(q[-1:], q[-2:-1]) / dt
    return out


def body_poses(model: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo forward kinematics (``mj_kinematics``) of qpos rows [T, nq].

    Returns:
        (xpos [T, nbody, 3] m, xquat [T, nbody, 4] wxyz) of every body frame (body 0 = the world), float64.
    """
    data = mujoco.MjData(model)
    qpos = np.asarray(qpos, dtype=np.float64)
    pos = np.empty((len(qpos), model.nbody, 3))
    quat = np.empty((len(qpos), model.nbody, 4))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        pos[t] = data.xpos
        quat[t] = data.xquat
    return pos, quat


@dataclass
class ReferenceTrack:
    """A robot motion at the export rate with everything the trackers read (float64, world frame, Z-up).

    Attributes:
        fps: frames per second.
        joint_names: the d joint names (the robot description's order, ``qpos[7:]``).
        body_names: the compiled model's body names, body 0 = ``world``.
        root_pos: [T, 3] m. root_quat: [T, 4] wxyz. dof_pos: [T, d] rad (m for slide joints).
        root_lin_vel: [T, 3] m/s. root_ang_vel: [T, 3] rad/s. dof_vel: [T, d] rad/s.
        body_pos: [T, nbody, 3] m, body frame origins. body_quat: [T, nbody, 4] wxyz.
        body_lin_vel: [T, nbody, 3] m/s of the body frame origins. body_ang_vel: [T, nbody, 3] rad/s.
    """

    fps: float
    joint_names: tuple[str, ...]
    body_names: tuple[str, ...]
    root_pos: np.ndarray
    root_quat: np.ndarray
    dof_pos: np.ndarray
    root_lin_vel: np.ndarray
    root_ang_vel: np.ndarray
    dof_vel: np.ndarray
    body_pos: np.ndarray
    body_quat: np.ndarray
    body_lin_vel: np.ndarray
    body_ang_vel: np.ndarray

    @property
    def num_frames(self) -> int:
        return len(self.root_pos)

    def qpos(self) -> np.ndarray:
        """[T, 7 + d]: MuJoCo qpos rows (root position, root quaternion wxyz, joints)."""
        return np.concatenate([self.root_pos, self.root_quat, self.dof_pos], axis=1)


def reference_track(motion: RobotMotion, emb: Embodiment, fps: float | None = None) -> ReferenceTrack:
    """Resample ``motion`` to ``fps`` (default: its own rate) and add body poses and velocities (module docstring).

    Raises:
        MotionError: ``fps`` not positive, or the motion has no frames.
    """
    fps = float(motion.fps if fps is None else fps)
    if not (math.isfinite(fps) and fps > 0):
        raise MotionError(f"fps must be positive, got {fps:g}", field="fps", fix="give a rate such as 50")
    if motion.num_frames == 0:
        raise MotionError("the robot motion has no frames", field="root_pos")
    pos, quat, dof = resample_robot_motion(motion, fps)
    quat = continuous_quaternions(quat, first_w_positive=True)  # no sign jumps between frames, the first w ≥ 0
    dt = 1.0 / fps
    m = emb.model
    qpos = np.concatenate([pos, quat, dof], axis=1)
    bpos, bquat = body_poses(m, qpos)
    bquat = continuous_quaternions(bquat, first_w_positive=True)
    names = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in range(m.nbody))
    return ReferenceTrack(
        fps=fps, joint_names=tuple(emb.joint_names), body_names=names, root_pos=pos, root_quat=quat, dof_pos=dof,
        root_lin_vel=finite_difference(pos, dt), root_ang_vel=so3_derivative(quat, dt),
        dof_vel=finite_difference(dof, dt), body_pos=bpos, body_quat=bquat,
        body_lin_vel=finite_difference(bpos, dt), body_ang_vel=so3_derivative(bquat, dt))


def converter_velocities(model: mujoco.MjModel, track: ReferenceTrack) -> tuple[np.ndarray, np.ndarray]:
    """Body velocities as holosoma's converter makes them (``convert_data_format_mj.py``), world orientation.

    The converter sets ``qvel`` to (root linear velocity, root angular velocity, joint velocities) with the root's
    angular velocity in the **world** frame, in the slot MuJoCo reads as the body frame, and reads each body's
    velocity with ``mj_objectVelocity`` (``flg_local = 0``): at the body's centre of mass. So the angular velocity of
    every body carries ``R(q) ω`` for the root's ω (exact for a root that turns about its own axis only, such as yaw
    while upright) and the linear one is the centre-of-mass velocity that follows from it.

    Returns:
        (linear [T, nbody, 3] m/s, angular [T, nbody, 3] rad/s), body 0 = the world (zeros).
    """
    data = mujoco.MjData(model)
    qpos = track.qpos()
    qvel = np.concatenate([track.root_lin_vel, track.root_ang_vel, track.dof_vel], axis=1)
    lin = np.empty((track.num_frames, model.nbody, 3))
    ang = np.empty_like(lin)
    res = np.zeros(6)
    for t in range(track.num_frames):
        data.qpos[:] = qpos[t]
        data.qvel[:] = qvel[t]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)
        for b in range(model.nbody):
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b, res, 0)
            ang[t, b], lin[t, b] = res[:3], res[3:]
    return lin, ang


def mujoco_qvel(track: ReferenceTrack) -> np.ndarray:
    """[T, 6 + d]: MuJoCo's ``qvel`` of the motion: root linear velocity (world frame), root angular velocity in the
    **root's own frame** (``Rᵀ ω``, what MuJoCo's free joint means), joint velocities."""
    rot = Rotation.from_quat(track.root_quat, scalar_first=True)
    return np.concatenate([track.root_lin_vel, rot.inv().apply(track.root_ang_vel), track.dof_vel], axis=1)
