"""MuJoCo playback of a robot motion (``br-sdk playback``): kinematic checks and video.

Kinematic replay (:func:`kinematic_checks`), every frame ``qpos = [root_pos, root_quat, dof_pos]``:

- joint limits: frames where a DoF is outside the robot's limits by more than :data:`LIMIT_TOL` (rad or m);
- joint speed: frames where a DoF's central-difference speed exceeds its velocity limit (where the description
  gives one) by more than 1 %;
- ground penetration: frames where a geom of the robot is more than :data:`PENETRATION_TOL` below the ground
  (MuJoCo's contact distance against the ground plane after ``mj_forward``);
- self-collision: frames where two bodies of the robot that MuJoCo does not filter (not parent and child)
  interpenetrate by more than :data:`PENETRATION_TOL`; body pairs that already interpenetrate at the nominal
  standing pose (the description's own overlap, e.g. Atlas' pelvis inside its torso) are excluded and listed
  (``self_collision_excluded_pairs``; :mod:`br_sdk.robots.collisions`).

Physics (:func:`physics_check`, ``br-sdk playback --physics``): the dynamic-feasibility verdict of
:func:`br_sdk.physics.feasibility.feasibility` (can contact forces at the soles, within friction, explain the
motion, and within which torques) and, when the tracker is installed (:mod:`br_sdk.physics.tracker`), the closed-loop
execution of the motion in MuJoCo with real contacts and no help at the root. ``docs/physics.md`` has the method.
(The former root-assisted replay, which measured how much help a motion needs, is gone: the feasibility residual
measures that exactly, and the tracker says whether the motion runs without help.)

Video (:func:`render_video`, in :mod:`br_sdk.evaluation.render` with the other offscreen rendering and named here
too): ``mujoco.Renderer`` (needs EGL or OSMesa: the CLI sets ``MUJOCO_GL=egl`` when there is no display), a camera
that follows the root, H.264 MP4 through PyAV. Given the executed states (``sim_qpos``), the solid robot is the
simulated one and the reference is drawn over it as a translucent ghost (:data:`GHOST_RGBA`); after a failure the
simulated robot stays where it ended.
"""
from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from contextlib import nullcontext
from pathlib import Path

import numpy as np

from br_sdk.core.io import finite_or_none
from br_sdk.core.motion_types import RobotMotion
from br_sdk.core.progress import Phases, phase
from br_sdk.evaluation.render import GHOST_RGBA, PlaybackError, check_video_path, render_video
from br_sdk.physics.feasibility import MU_DEFAULT, feasibility
from br_sdk.physics.tracker import execute as tracker_execute
from br_sdk.robots.collisions import PENETRATION_TOL, collision_checker
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_robot
from br_sdk.robots.registry import resolve_robot

__all__ = ["GHOST_RGBA", "LIMIT_TOL", "PlaybackError", "check_video_path", "kinematic_checks", "physics_check",
           "playback", "render_video"]

LIMIT_TOL = 1e-4
"""rad (m for slides): a DoF beyond its limit by more than this is a violation."""


def _frames(mask: np.ndarray, limit: int = 20) -> list[int]:
    return [int(i) for i in np.flatnonzero(mask)[:limit]]


def kinematic_checks(rm: RobotMotion, emb: Embodiment) -> dict:
    """The kinematic replay's checks (module docstring) as one JSON-ready dict: per check the number of frames,
    the first frames (≤ 20) and what was violated."""
    check_robot(rm, emb)
    names = list(emb.joint_names)
    lim = emb.limits
    q = np.asarray(rm.dof_pos, np.float64)
    below = q < lim.lower - LIMIT_TOL
    above = q > lim.upper + LIMIT_TOL
    out_of_range = below | above
    speed = np.abs(np.gradient(q, axis=0)) * rm.fps if len(q) > 1 else np.zeros_like(q)
    vmax = np.where(np.isfinite(lim.velocity) & (lim.velocity > 0), lim.velocity, np.inf)
    too_fast = speed > 1.01 * vmax
    checker = collision_checker(emb)
    pen, selfpen, pairs = checker.depths(rm.qpos())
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
        "self_collision_excluded_pairs": [f"{a} / {b}" for a, b in checker.excluded],
    }


def physics_check(rm: RobotMotion, emb: Embodiment, *, mu: float = MU_DEFAULT, execute: bool = True,
                  progress: Callable[[int], None] | None = None) -> tuple[dict, np.ndarray | None]:
    """Feasibility and (with ``execute``) closed-loop execution of a robot motion.

    Returns:
        ``(doc, executed qpos [frames, 7 + d] or None)``; ``doc`` has ``feasible`` (bool), ``feasibility``
        (:meth:`FeasibilityReport.summary`: ``residual_force_p95`` as a fraction of m·g, ``torque_ratio_p95``, ...),
        ``exec_success`` (bool, None without execution), ``exec_frames``, ``exec_mampjpe_mm``, ``failure`` (None or
        ``{"reason", "frame", ...}``) and ``exec`` (the tracker's summary, real-time factor included).
    """
    check_robot(rm, emb)
    rep = feasibility(rm, emb, mu=mu)
    doc: dict = {"feasible": rep.feasible, "feasibility": rep.summary(), "exec_success": None, "exec_frames": None,
                 "exec_mampjpe_mm": None, "failure": None}
    if not execute:
        doc["exec"] = "skipped"
        return doc, None
    res = tracker_execute(rm, emb, contacts=rep.contacts, progress=progress)
    summary = res.to_dict() if hasattr(res, "to_dict") else {}
    mpj = float(res.mampjpe_mm)
    doc |= {"exec_success": bool(res.success), "exec_frames": int(res.frames),
            "exec_mampjpe_mm": finite_or_none(mpj), "failure": res.failure, "exec": finite_or_none(summary)}
    return doc, np.asarray(res.qpos)


def playback(motion: str | Path | RobotMotion, robot: Embodiment | str, *, physics: bool = False,
             mu: float = MU_DEFAULT, execute: bool = True, video: str | Path | None = None, width: int = 640,
             height: int = 480, video_fps: float = 30.0, progress: Phases | None = None) -> dict:
    """``br-sdk playback``: the kinematic checks of a robot motion, with ``physics`` its feasibility and (with
    ``execute``) its closed-loop execution (:func:`physics_check`), with ``video`` an MP4 of it (:func:`render_video`;
    with the executed states when executed).

    Args:
        motion: a robot motion ``.npz`` or a :class:`RobotMotion`.
        robot: its robot (name or embodiment); a motion made for another spec of it is warned about.
        mu: friction coefficient of the feasibility verdict, > 0.
        width, height: video pixels, ≥ 16; video_fps: > 0 (≤ the motion's rate).
        progress: one phase each for the execution and the rendering (:data:`br_sdk.core.progress.Phases`).

    Returns:
        ``{"motion", "robot"}`` + :func:`kinematic_checks` + :func:`physics_check`'s document (with ``physics``) +
        ``"video"`` (its path, with ``video``) + ``"seconds"``.
    """
    if video is not None:
        check_video_path(video)
        if width < 16 or height < 16 or not video_fps > 0:
            raise PlaybackError(f"video size {width}×{height} at {video_fps:g} fps", field="video",
                                fix="width and height ≥ 16, video_fps > 0")
    if not mu > 0:
        raise PlaybackError(f"friction coefficient {mu:g}", field="mu", fix="give μ > 0 (default 0.8)")
    emb = resolve_robot(robot)
    rm = motion if isinstance(motion, RobotMotion) else RobotMotion.load(motion)
    check_robot(rm, emb)
    if rm.spec_sha256 and rm.spec_sha256 != emb.spec_sha256:
        warnings.warn(f"{motion if not isinstance(motion, RobotMotion) else 'the motion'}: made for spec "
                      f"{rm.spec_sha256[:12]} of {emb.name}, the registered one is {emb.spec_sha256[:12]}; retarget "
                      "it again if the robot changed", stacklevel=2)

    t = time.perf_counter()
    doc = {"motion": str(motion) if not isinstance(motion, RobotMotion) else None, "robot": emb.name}
    doc |= kinematic_checks(rm, emb)
    sim_qpos = None
    if physics:
        with (phase(progress, rm.num_frames, "execute") if execute else nullcontext(None)) as step:
            phys, sim_qpos = physics_check(rm, emb, mu=mu, execute=execute, progress=step)
        doc |= phys
    if video is not None:
        n = int(rm.num_frames * min(1.0, video_fps / rm.fps)) + 1
        with phase(progress, n, f"render {Path(video).name}") as step:
            doc["video"] = str(render_video(rm, emb, video, width=width, height=height, fps=video_fps, progress=step,
                                            sim_qpos=sim_qpos))
    doc["seconds"] = round(time.perf_counter() - t, 2)
    return doc
