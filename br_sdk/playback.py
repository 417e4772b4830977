"""MuJoCo playback of a robot motion (``br-sdk playback``): kinematic checks and video.

Kinematic replay (:func:`kinematic_checks`), every frame ``qpos = [root_pos, root_quat, dof_pos]``:

- joint limits: frames where a DoF is outside the robot's limits by more than :data:`LIMIT_TOL` (rad or m);
- joint speed: frames where a DoF's central-difference speed exceeds its velocity limit (where the description
  gives one) by more than 1 %;
- ground penetration: frames where a geom of the robot is more than :data:`PENETRATION_TOL` below the ground
  (MuJoCo's contact distance against the ground plane after ``mj_forward``);
- self-collision: frames where two bodies of the robot that MuJoCo does not filter (not parent and child)
  interpenetrate by more than :data:`PENETRATION_TOL`.

Video (:func:`render_video`): offscreen rendering with ``mujoco.Renderer`` (needs EGL or OSMesa: the CLI sets
``MUJOCO_GL=egl`` when there is no display), a camera that follows the root, H.264 MP4 through PyAV.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from br_sdk.embodiment import Embodiment
from br_sdk.errors import BrSdkError
from br_sdk.evaluation import check_robot
from br_sdk.motion_types import RobotMotion

LIMIT_TOL = 1e-4
"""rad (m for slides): a DoF beyond its limit by more than this is a violation."""
PENETRATION_TOL = 0.01
"""m: geoms interpenetrating (with the ground or each other) by more than this are reported."""


class PlaybackError(BrSdkError):
    """A motion cannot be played back (wrong robot, no renderer, ...)."""


def _qpos(rm: RobotMotion) -> np.ndarray:
    return np.concatenate([rm.root_pos, rm.root_quat, rm.dof_pos], axis=1).astype(np.float64)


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
    for t, qp in enumerate(_qpos(rm)):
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


def render_video(rm: RobotMotion, emb: Embodiment, path: str | Path, *, width: int = 640, height: int = 480,
                 fps: float = 30.0, progress: Callable[[int], None] | None = None) -> Path:
    """Render the motion to an H.264 MP4 at ``fps`` (≤ the motion's; frames are picked, not blended), the camera
    following the root. Returns the path."""
    import av

    check_robot(rm, emb)
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise PlaybackError("the video must be an .mp4 file", file=path, field="--video", fix="e.g. --video out.mp4")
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
    qpos = _qpos(rm)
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
