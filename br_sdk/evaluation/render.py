"""Offscreen rendering of robot motions with MuJoCo (``br-sdk playback --video``, the demo report's clips).

``mujoco.Renderer`` needs an OpenGL context without a window: EGL or OSMesa (Debian: ``libegl1`` +
``libgl1-mesa-dri``, or ``libosmesa6``; ``MUJOCO_GL=egl`` / ``osmesa`` picks it when MuJoCo is imported, and the CLI
sets ``egl`` when there is no display). Without one, :func:`open_renderer` raises :class:`PlaybackError` naming the
set-up (docs/viewer.md), and the reports fall back to plots.

- :func:`render_video`: the robot alone (or the executed robot with the reference as a ghost) to an H.264 MP4, the
  camera following the root.
- :func:`render_clip`: a short clip of the human's 18 keypoints and bones beside the robot, as a GIF (plays inline in
  a Markdown report) or an MP4, with a PNG poster frame.
"""
from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from br_sdk.core.errors import BrSdkError
from br_sdk.core.io import atomic_write_bytes
from br_sdk.core.keypoints import PARENTS
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_robot
from br_sdk.robots.registry import resolve_robot

GL_FIX = ("install EGL or OSMesa (Debian: libegl1 libgl1-mesa-dri, or libosmesa6) and set MUJOCO_GL=egl (or osmesa) "
          "before MuJoCo is imported; docs/viewer.md")
"""The fix named when offscreen rendering is unavailable."""

GHOST_RGBA = (0.3, 0.6, 1.0, 0.35)
"""Colour and opacity of the reference drawn as a ghost over the simulated robot."""

HUMAN_RGBA = (0.95, 0.45, 0.1, 1.0)
"""Colour of the human skeleton in rendered clips (orange: apart from every robot's greys and blacks)."""

CAMERA = (3.0, 135.0, -15.0)
"""Free camera of the renders: distance (m), azimuth (deg), elevation (deg); it follows the robot's root."""


class PlaybackError(BrSdkError):
    """A motion cannot be played back or rendered (wrong robot, no renderer, ...)."""


def check_video_path(path: str | Path) -> Path:
    """The video file name :func:`render_video` accepts (``.mp4``), refused with the fix otherwise."""
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise PlaybackError("the video must be an .mp4 file", file=path, field="path", fix="name it e.g. out.mp4")
    return path


def open_renderer(model: mujoco.MjModel, width: int, height: int, *, fast: bool = False) -> mujoco.Renderer:
    """A ``mujoco.Renderer`` of ``width`` × ``height`` pixels (the model's offscreen buffer grown to fit), or a
    :class:`PlaybackError` naming the GL set-up when no offscreen context can be made.

    ``fast``: no multisampling (the buffer is made without it; the model's setting is restored) — with
    :func:`fast_scene` for report clips, which a software OpenGL (llvmpipe) renders several times faster."""
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    samples = model.vis.quality.offsamples
    if fast:
        model.vis.quality.offsamples = 0
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as e:
        raise PlaybackError(f"offscreen rendering is not available ({str(e).splitlines()[0] if str(e) else e!r})",
                            field="MUJOCO_GL", fix=GL_FIX) from None
    finally:
        model.vis.quality.offsamples = samples


def fast_scene(scene: mujoco.MjvScene) -> None:
    """Switch off shadows and reflections in a scene after ``update_scene`` (most of a software renderer's time)."""
    scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0


def _camera(distance: float = CAMERA[0]) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = distance, CAMERA[1], CAMERA[2]
    return cam


def camera_right(azimuth_deg: float = CAMERA[1]) -> np.ndarray:
    """float64 [3]: the horizontal unit vector pointing to the right of the image for a free camera at this azimuth
    (MuJoCo looks along (cos az, sin az) horizontally; right is that direction turned −90° about z)."""
    a = np.radians(azimuth_deg)
    return np.array([np.sin(a), -np.cos(a), 0.0])


def _frame_indices(num_frames: int, src_fps: float, fps: float) -> np.ndarray:
    rate = min(float(fps), src_fps)
    return np.unique(np.round(np.arange(0, num_frames, src_fps / rate)).astype(int).clip(0, num_frames - 1))


def render_video(rm: RobotMotion, emb: Embodiment, path: str | Path, *, width: int = 640, height: int = 480,
                 fps: float = 30.0, progress: Callable[[int], None] | None = None,
                 sim_qpos: np.ndarray | None = None) -> Path:
    """Render the motion to an H.264 MP4 at ``fps`` (≤ the motion's; frames are picked, not blended), the camera
    following the root. With ``sim_qpos`` [k, 7 + d] (the executed states at the motion's first k frame times,
    :func:`br_sdk.evaluation.playback.physics_check`) the simulated robot is drawn solid and the motion as a
    translucent ghost; frames after the k-th show the last executed state. Returns the path."""
    import av

    check_robot(rm, emb)
    path = check_video_path(path)
    model = emb.model
    qpos = rm.qpos()
    shown = qpos
    if sim_qpos is not None:
        sim_qpos = np.asarray(sim_qpos, np.float64)
        if sim_qpos.ndim != 2 or sim_qpos.shape[1] != model.nq or not len(sim_qpos):
            raise PlaybackError(f"executed states have shape {list(sim_qpos.shape)}, not [k ≥ 1, {model.nq}]",
                                field="sim_qpos")
        shown = sim_qpos[np.minimum(np.arange(rm.num_frames), len(sim_qpos) - 1)]
    renderer = open_renderer(model, width, height)
    idx = _frame_indices(rm.num_frames, rm.fps, fps)
    data = mujoco.MjData(model)
    ghost = mujoco.MjData(model) if sim_qpos is not None else None
    opt, pert = mujoco.MjvOption(), mujoco.MjvPerturb()
    cam = _camera()
    look = shown[idx, :3].copy()
    look[:, 2] = 0.8 * float(emb.nominal_qpos()[2])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part.mp4")
    try:
        with av.open(str(tmp), "w") as container:  # streamed to disk: a long video does not sit in memory
            stream = _h264(container, min(float(fps), rm.fps), width, height)
            for k, t in enumerate(idx):
                data.qpos[:] = shown[t]
                mujoco.mj_forward(model, data)
                cam.lookat[:] = look[k]
                renderer.update_scene(data, camera=cam)
                if ghost is not None:
                    ghost.qpos[:] = qpos[t]
                    mujoco.mj_forward(model, ghost)
                    scene = renderer.scene
                    first = scene.ngeom
                    mujoco.mjv_addGeoms(model, ghost, opt, pert, mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
                    for g in range(first, scene.ngeom):
                        scene.geoms[g].rgba[:] = GHOST_RGBA
                for packet in stream.encode(av.VideoFrame.from_ndarray(renderer.render(), format="rgb24")):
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


def _h264(container, fps: float, width: int, height: int):
    """An H.264 video stream (MPEG-4 part 2 where the FFmpeg build lacks libx264) in an open PyAV container."""
    import av

    stream = container.add_stream("libx264" if "libx264" in av.codecs_available else "mpeg4", rate=round(fps))
    stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
    return stream


def _mp4_bytes(frames: list[np.ndarray], fps: float) -> bytes:
    """An MP4 (:func:`_h264`) of a few RGB frames [H, W, 3] uint8, in memory (short clips only)."""
    import av

    buf = io.BytesIO()
    with av.open(buf, "w", format="mp4") as container:
        stream = _h264(container, fps, frames[0].shape[1], frames[0].shape[0])
        for f in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return buf.getvalue()


def beside(human_kp: np.ndarray, robot_root: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The human's keypoints moved, frame by frame, so that its pelvis stands ``offset`` (m, horizontal) from the
    robot's root: the two stay side by side however far either walks.

    Args:
        human_kp: [T, 18, 3] m; robot_root: [T, 3] m; offset: [3] m (its z is ignored).

    Returns:
        float64 [T, 18, 3] m (heights unchanged).
    """
    kp = np.asarray(human_kp, np.float64).copy()
    shift = np.asarray(robot_root, np.float64)[:, :2] + np.asarray(offset, np.float64)[:2] - kp[:, 0, :2]
    kp[..., :2] += shift[:, None, :]
    return kp


def add_skeleton(scene: mujoco.MjvScene, keypoints: np.ndarray, rgba=HUMAN_RGBA, radius: float = 0.025) -> int:
    """Append the 18 keypoints (spheres) and the bones to their parents (capsules) of one frame to a MuJoCo scene.

    Args:
        scene: the renderer's scene after ``update_scene``.
        keypoints: [18, 3] m, world frame.

    Returns:
        The number of geoms added (fewer when the scene is full).
    """
    kp = np.asarray(keypoints, np.float64)
    rgba = np.asarray(rgba, np.float32)
    eye = np.eye(3).ravel()
    added = 0
    for j, parent in enumerate(PARENTS):
        for kind in ("joint", "bone"):
            if kind == "bone" and parent < 0:
                continue
            if scene.ngeom >= scene.maxgeom:
                return added
            g = scene.geoms[scene.ngeom]
            if kind == "joint":
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([1.4 * radius, 0, 0]), kp[j], eye, rgba)
            else:
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), eye, rgba)
                mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, radius, kp[parent], kp[j])
            scene.ngeom += 1
            added += 1
    return added


@dataclass
class RenderedClip:
    """What :func:`render_clip` wrote.

    Attributes:
        path: the clip (``.gif`` or ``.mp4``).
        poster: the PNG poster frame beside it (the clip's first frame).
        frames: frames in the clip; fps: its frame rate (frames per second).
    """

    path: Path
    poster: Path
    frames: int
    fps: float


def render_clip(robot_motion: RobotMotion, human_motion: HumanMotion | None, path: str | Path, *,
                emb: Embodiment | str | None = None, width: int = 320, height: int = 240, seconds: float = 4.0,
                start_s: float = 0.0, every: int = 2, gap: float = 0.9) -> RenderedClip:
    """A short rendered clip of the human skeleton beside the robot, for reports.

    The camera follows the midpoint of the robot's root and the human's pelvis; the human (:data:`HUMAN_RGBA`) stands
    ``gap`` metres to the robot's right in the image (:func:`beside`). Frames ``start_s`` … ``start_s + seconds``,
    every ``every``-th one, play at the motion's rate divided by ``every``.

    Args:
        robot_motion: the robot motion.
        human_motion: the human motion it came from, frame for frame (same frame count), or None for the robot alone.
        path: ``.gif`` (plays inline in Markdown) or ``.mp4``; the poster is written to ``path`` with ``.png``.
        emb: the robot (name or embodiment; default ``robot_motion.robot``).
        width, height: pixels.

    Returns:
        :class:`RenderedClip`.

    Raises:
        PlaybackError: a wrong file suffix or frame count, bad sizes, or no offscreen OpenGL (:data:`GL_FIX`).
    """
    path = Path(path)
    kind = path.suffix.lower()
    if kind not in (".gif", ".mp4"):
        raise PlaybackError("a rendered clip is a .gif or .mp4 file", file=path, field="path", fix="e.g. clip.gif")
    if width < 16 or height < 16 or every < 1 or not seconds > 0:
        raise PlaybackError(f"clip of {width}×{height} px, every {every} frame(s), {seconds:g} s", field="width",
                            fix="width, height ≥ 16, every ≥ 1, seconds > 0")
    emb = resolve_robot(emb or robot_motion.robot)
    check_robot(robot_motion, emb)
    if human_motion is not None and human_motion.num_frames != robot_motion.num_frames:
        raise PlaybackError(f"the human motion has {human_motion.num_frames} frames, the robot motion "
                            f"{robot_motion.num_frames}", field="human_motion",
                            fix="render a robot motion with the human motion it was retargeted from")
    n = robot_motion.num_frames
    first = min(n - 1, max(0, round(start_s * robot_motion.fps)))
    last = min(n, first + max(1, round(seconds * robot_motion.fps)))
    idx = np.arange(first, last, every)
    model = emb.model
    qpos = robot_motion.qpos()
    right = camera_right()
    human = None
    if human_motion is not None:
        human = beside(human_motion.keypoints[idx], qpos[idx, :3], gap * right)
    renderer = open_renderer(model, width, height, fast=True)
    data = mujoco.MjData(model)
    cam = _camera(CAMERA[0] + 0.5 * gap if human is not None else CAMERA[0])
    height_look = 0.8 * float(emb.nominal_qpos()[2])
    frames = []
    try:
        for k, t in enumerate(idx):
            data.qpos[:] = qpos[t]
            mujoco.mj_forward(model, data)
            look = qpos[t, :3] + (0.5 * gap * right if human is not None else 0.0)
            cam.lookat[:] = (look[0], look[1], height_look)
            renderer.update_scene(data, camera=cam)
            fast_scene(renderer.scene)
            if human is not None:
                add_skeleton(renderer.scene, human[k])
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    fps = robot_motion.fps / every
    poster = path.with_suffix(".png")
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(frames[0]).save(buf, format="PNG")
    atomic_write_bytes(poster, buf.getvalue())
    if kind == ".mp4":
        atomic_write_bytes(path, _mp4_bytes(frames, fps))
    else:
        buf = io.BytesIO()
        images = [Image.fromarray(f).quantize(colors=128) for f in frames]
        images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], loop=0, optimize=True,
                       duration=10 * round(100 / fps))  # GIF delays are whole 1/100 s
        atomic_write_bytes(path, buf.getvalue())
    return RenderedClip(path=path, poster=poster, frames=len(frames), fps=fps)
