"""MuJoCo playback of a robot motion (``br-sdk playback``): kinematic checks and video.

Kinematic replay (:func:`kinematic_checks`), every frame ``qpos = [root_pos, root_quat, dof_pos]``:

- joint limits: frames where a DoF is outside the robot's limits by more than :data:`LIMIT_TOL` (rad or m);
- joint speed: frames where a DoF's central-difference speed exceeds its velocity limit (where the description
  gives one) by more than 1 %;
- ground penetration: frames where a geom of the robot is more than :data:`PENETRATION_TOL` below the ground
  (MuJoCo's contact distance against the ground plane after ``mj_forward``);
- self-collision: frames where two bodies of the robot that MuJoCo does not filter (not parent and child)
  interpenetrate by more than :data:`PENETRATION_TOL`.

Physics replay (:func:`physics_replay`): MuJoCo simulates the motion from frame 0 (pose and finite-difference
velocity) with the model's position actuators tracking ``dof_pos`` (gains :data:`PHYSICS_KP` / :data:`PHYSICS_KV`,
joint armature at least :data:`PHYSICS_ARMATURE`, implicit-fast integration) and a *root assistance*: a PD wrench on
the root towards its reference pose (critically damped at :data:`ASSIST_HZ` for the robot's mass). The assistance
never lets the robot fall, and how much of it the motion needs is the measure: the residual force as a fraction of
the robot's weight (≈ 0 when the feet carry the body, ≈ 1 when the motion floats) and the residual torque as a
fraction of weight × nominal root height, plus how far the simulated keypoints drift from the kinematic ones. Open
contacts, floating or penetrating feet and impossible balance show up there; it is not the paper's Exec SR, which
needs a learned tracker.

Video (:func:`render_video`): offscreen rendering with ``mujoco.Renderer`` (needs EGL or OSMesa: the CLI sets
``MUJOCO_GL=egl`` when there is no display), a camera that follows the root, H.264 MP4 through PyAV.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from br_sdk.core.errors import BrSdkError
from br_sdk.core.motion_types import RobotMotion
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_robot

LIMIT_TOL = 1e-4
"""rad (m for slides): a DoF beyond its limit by more than this is a violation."""
PENETRATION_TOL = 0.01
"""m: geoms interpenetrating (with the ground or each other) by more than this are reported."""


class PlaybackError(BrSdkError):
    """A motion cannot be played back (wrong robot, no renderer, ...)."""


def check_video_path(path: str | Path) -> Path:
    """The video file name :func:`render_video` accepts (``.mp4``), refused with the fix otherwise."""
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise PlaybackError("the video must be an .mp4 file", file=path, field="--video", fix="e.g. --video out.mp4")
    return path


def _frames(mask: np.ndarray, limit: int = 20) -> list[int]:
    return [int(i) for i in np.flatnonzero(mask)[:limit]]


def kinematic_checks(rm: RobotMotion, emb: Embodiment) -> dict:
    """The kinematic replay's checks (module docstring) as one JSON-ready dict: per check the number of frames,
    the first frames (≤ 20) and what was violated."""
    check_robot(rm, emb)
    model, data = emb.model, mujoco.MjData(emb.model)
    names = list(emb.joint_names)
    lim = emb.limits
    q = np.asarray(rm.dof_pos, np.float64)
    below = q < lim.lower - LIMIT_TOL
    above = q > lim.upper + LIMIT_TOL
    out_of_range = below | above
    speed = np.abs(np.gradient(q, axis=0)) * rm.fps if len(q) > 1 else np.zeros_like(q)
    vmax = np.where(np.isfinite(lim.velocity) & (lim.velocity > 0), lim.velocity, np.inf)
    too_fast = speed > 1.01 * vmax
    pen = np.zeros(len(q))
    selfpen = np.zeros(len(q))
    pairs: dict[tuple[str, str], int] = {}
    for t, qp in enumerate(rm.qpos()):
        data.qpos[:] = qp
        mujoco.mj_forward(model, data)
        for c in data.contact[:data.ncon]:
            b1, b2 = int(model.geom_bodyid[c.geom1]), int(model.geom_bodyid[c.geom2])
            depth = -float(c.dist)
            if b1 == 0 or b2 == 0:
                pen[t] = max(pen[t], depth)
            else:
                selfpen[t] = max(selfpen[t], depth)
                if depth > PENETRATION_TOL:
                    key = tuple(sorted(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in (b1, b2)))
                    pairs[key] = pairs.get(key, 0) + 1
    penetrating, colliding = pen > PENETRATION_TOL, selfpen > PENETRATION_TOL
    return {
        "frames": rm.num_frames, "fps": rm.fps,
        "limit_frames": int(out_of_range.any(1).sum()), "limit_first_frames": _frames(out_of_range.any(1)),
        "limit_joints": [names[j] for j in np.flatnonzero(out_of_range.any(0))],
        "limit_max_excess": float(np.maximum(lim.lower - q, q - lim.upper).max(initial=0.0)),
        "speed_frames": int(too_fast.any(1).sum()), "speed_first_frames": _frames(too_fast.any(1)),
        "speed_joints": [names[j] for j in np.flatnonzero(too_fast.any(0))],
        "penetration_frames": int(penetrating.sum()), "penetration_first_frames": _frames(penetrating),
        "penetration_max_mm": 1000 * float(pen.max(initial=0.0)),
        "self_collision_frames": int(colliding.sum()), "self_collision_first_frames": _frames(colliding),
        "self_collision_pairs": [f"{a} / {b}" for (a, b), _ in sorted(pairs.items(), key=lambda kv: -kv[1])[:5]],
    }


PHYSICS_KP = 1000.0
"""N·m/rad (N/m): position-actuator stiffness in the physics replay (the compiled model's own is a soft 200)."""
PHYSICS_KV = 40.0
"""N·m·s/rad: its damping."""
PHYSICS_ARMATURE = 0.02
"""kg·m²: the least joint armature (rotor inertia) in the physics replay; descriptions often give none, and tiny
wrist and ankle links are then unstable under stiff position control."""
ASSIST_HZ = 2.0
"""Natural frequency of the root assistance (critically damped, scaled by mass and inertia)."""


def physics_replay(rm: RobotMotion, emb: Embodiment, progress: Callable[[int], None] | None = None) -> dict:
    """Simulate the motion with root assistance (module docstring).

    Returns:
        ``{"assist_force_mean", "assist_force_p95"}`` (fractions of the robot's weight), ``{"assist_torque_mean",
        "assist_torque_p95"}`` (fractions of weight × nominal root height), ``"keypoint_drift_mm"`` (mean distance of
        the simulated keypoints from the kinematic ones) and ``"joint_error_deg"`` (mean |q_sim − q_ref|).
    """
    check_robot(rm, emb)
    model = emb.model
    act = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, j) for j in emb.joint_names])
    if (act < 0).any():
        raise PlaybackError("the compiled model has no position actuator for every DoF", field="actuators",
                            fix="recompile the robot (br-sdk check NAME)")
    saved = (model.opt.integrator, model.dof_armature.copy(), model.actuator_gainprm.copy(),
             model.actuator_biasprm.copy())
    try:
        model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        model.dof_armature[6:] = np.maximum(model.dof_armature[6:], PHYSICS_ARMATURE)
        model.actuator_gainprm[act, 0] = PHYSICS_KP
        model.actuator_biasprm[act, 1:3] = (-PHYSICS_KP, -PHYSICS_KV)
        return _simulate(rm, emb, act, progress)
    finally:
        model.opt.integrator = saved[0]
        model.dof_armature[:], model.actuator_gainprm[:], model.actuator_biasprm[:] = saved[1:]


def _simulate(rm: RobotMotion, emb: Embodiment, act: np.ndarray, progress: Callable[[int], None] | None) -> dict:
    model = emb.model
    data, ref = mujoco.MjData(model), mujoco.MjData(model)
    qpos = rm.qpos()
    n = len(qpos)
    root = int(model.jnt_bodyid[0])
    mass = float(model.body_subtreemass[root])
    weight, height = mass * float(np.linalg.norm(model.opt.gravity)), float(emb.nominal_qpos()[2])
    mujoco.mj_resetData(model, data)
    data.qpos[:] = qpos[0]
    mujoco.mj_forward(model, data)
    w = 2 * np.pi * ASSIST_HZ
    com_inertia = max(mass * 0.1, 1e-3)  # ≈ m r² with r ≈ 0.3 m: the body about its root
    kp_p, kd_p, kp_r, kd_r = mass * w * w, 2 * mass * w, com_inertia * w * w, 2 * com_inertia * w
    if n > 1:
        mujoco.mj_differentiatePos(model, data.qvel, 1.0 / rm.fps, qpos[0], qpos[1])
    sub = max(1, round(1.0 / (rm.fps * model.opt.timestep)))
    pts = emb.keypoint_points()
    bodies = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b, _ in pts])
    offsets = np.array([o for _, o in pts], np.float64)
    force, torque, drift, jerr = [], [], [], []
    frc = np.zeros(model.nv)
    for t in range(n - 1):
        step = _diff(model, qpos[t], qpos[t + 1])  # the reference's velocity × frame time
        v_ref = step[:3] * rm.fps
        for k in range(sub):
            a = (k + 1) / sub
            target = qpos[t].copy()  # the reference pose a fraction a of the way to the next frame
            mujoco.mj_integratePos(model, target, step * a, 1.0)
            data.ctrl[act] = target[7:]
            f = kp_p * (target[:3] - data.qpos[:3]) + kd_p * (v_ref - data.qvel[:3])
            rot, q_err, q_inv = np.empty(3), np.empty(4), np.empty(4)
            mujoco.mju_negQuat(q_inv, data.qpos[3:7])
            mujoco.mju_mulQuat(q_err, target[3:7], q_inv)
            mujoco.mju_quat2Vel(rot, q_err, 1.0)
            r_ref = np.empty(9)
            mujoco.mju_quat2Mat(r_ref, target[3:7])
            w_ref = r_ref.reshape(3, 3) @ step[3:6] * rm.fps  # free joint: local angular velocity → world
            omega = data.xmat[root].reshape(3, 3) @ data.qvel[3:6]
            tq = kp_r * rot + kd_r * (w_ref - omega)
            frc[:] = 0
            mujoco.mj_applyFT(model, data, f, tq, data.xpos[root], root, frc)
            data.qfrc_applied[:] = frc
            mujoco.mj_step(model, data)
        force.append(np.linalg.norm(f) / weight)
        torque.append(np.linalg.norm(tq) / (weight * height))
        ref.qpos[:] = qpos[t + 1]
        mujoco.mj_kinematics(model, ref)
        drift.append(np.linalg.norm(_points(data, bodies, offsets) - _points(ref, bodies, offsets), axis=-1).mean())
        jerr.append(np.abs(data.qpos[7:] - qpos[t + 1, 7:]).mean())
        if progress:
            progress(1)

    def stats(v: list[float]) -> tuple[float, float]:
        return (float(np.mean(v)), float(np.percentile(v, 95))) if v else (float("nan"), float("nan"))

    fm, fp = stats(force)
    tm, tp = stats(torque)
    return {"assist_force_mean": fm, "assist_force_p95": fp, "assist_torque_mean": tm, "assist_torque_p95": tp,
            "keypoint_drift_mm": 1000 * float(np.mean(drift)) if drift else float("nan"),
            "joint_error_deg": float(np.degrees(np.mean(jerr))) if jerr else float("nan")}


def _points(data: mujoco.MjData, bodies: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """[K, 3] world positions of points at ``offsets`` [K, 3] in ``bodies`` [K] (after kinematics)."""
    return data.xpos[bodies] + np.einsum("kij,kj->ki", data.xmat[bodies].reshape(-1, 3, 3), offsets)


def _diff(model: mujoco.MjModel, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    v = np.empty(model.nv)
    mujoco.mj_differentiatePos(model, v, 1.0, a, b)
    return v


def render_video(rm: RobotMotion, emb: Embodiment, path: str | Path, *, width: int = 640, height: int = 480,
                 fps: float = 30.0, progress: Callable[[int], None] | None = None) -> Path:
    """Render the motion to an H.264 MP4 at ``fps`` (≤ the motion's; frames are picked, not blended), the camera
    following the root. Returns the path."""
    import av

    check_robot(rm, emb)
    path = check_video_path(path)
    model = emb.model
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as e:
        raise PlaybackError(f"offscreen rendering is not available ({e})", field="MUJOCO_GL",
                            fix="install EGL or OSMesa and set MUJOCO_GL=egl (or osmesa)") from None
    rate = min(float(fps), rm.fps)
    idx = np.unique(np.round(np.arange(0, rm.num_frames, rm.fps / rate)).astype(int).clip(0, rm.num_frames - 1))
    data = mujoco.MjData(model)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = 3.0, 135.0, -15.0
    qpos = rm.qpos()
    look = qpos[idx, :3].copy()
    look[:, 2] = 0.8 * float(emb.nominal_qpos()[2])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part.mp4")
    try:
        with av.open(str(tmp), "w") as container:
            stream = container.add_stream("libx264" if "libx264" in av.codecs_available else "mpeg4",
                                          rate=round(rate))
            stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
            for k, t in enumerate(idx):
                data.qpos[:] = qpos[t]
                mujoco.mj_forward(model, data)
                cam.lookat[:] = look[k]
                renderer.update_scene(data, camera=cam)
                frame = av.VideoFrame.from_ndarray(renderer.render(), format="rgb24")
                for packet in stream.encode(frame):
                    container.mux(packet)
                if progress:
                    progress(1)
            for packet in stream.encode():
                container.mux(packet)
        tmp.replace(path)
    finally:
        renderer.close()
        tmp.unlink(missing_ok=True)
    return path
