"""Robot motion → the files the motion-tracking frameworks read (``br_sdk.export_motion``, ``br-sdk convert``).

Every format puts the joints in the robot description's order (``Embodiment.joint_names``, MuJoCo's ``qpos[7:]``)
and the bodies in the compiled MuJoCo model's order; the conventions of each are in :data:`FORMATS` and
``docs/formats.md``. ``.npz`` files hold plain numeric arrays and fixed-width unicode name arrays only (they load
with ``numpy.load(..., allow_pickle=False)``); every file is written atomically.
"""
from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from br_sdk.core.errors import BrSdkError, MotionError
from br_sdk.core.io import atomic_write_bytes, atomic_write_text
from br_sdk.core.motion_types import RobotMotion
from br_sdk.core.rotations import wxyz_to_xyzw
from br_sdk.formats.track import ReferenceTrack, reference_track
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_robot
from br_sdk.robots.registry import list_robots, resolve_robot

CONTROL_RATE_HZ = 50.0
"""Default rate of the tracker npz formats: their trackers advance one reference frame per 50 Hz control step."""


@dataclass(frozen=True)
class Format:
    """One export format.

    Attributes:
        name: the ``--to`` value.
        framework: who reads it.
        suffixes: allowed output suffixes (the first is the usual one).
        default_fps: the rate written when none is asked for; None = the motion's own rate.
        quaternion: ``"xyzw"`` or ``"wxyz"``.
        write: ``write(track, path) -> None``.
    """

    name: str
    framework: str
    suffixes: tuple[str, ...]
    default_fps: float | None
    quaternion: str
    write: Callable[[ReferenceTrack, Path], None]


def _names(names: tuple[str, ...] | list[str]) -> np.ndarray:
    """Fixed-width unicode array (never an object array)."""
    return np.array(list(names), dtype=np.str_)


def _fps_array(fps: float) -> np.ndarray:
    """``fps`` as the trackers' converters store it: shape (1,), an integer when the rate is whole."""
    return np.array([round(fps)], dtype=np.int64) if abs(fps - round(fps)) < 1e-9 else np.array([fps])


def _save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    for key, a in arrays.items():
        if a.dtype == object:  # never reached by the writers below; a guard against object arrays slipping in
            raise TypeError(f"{key} is an object array")
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def _rows_csv(path: Path, rows: np.ndarray) -> None:
    buf = io.StringIO()
    np.savetxt(buf, rows, delimiter=",", fmt="%.9g")
    atomic_write_text(path, buf.getvalue())


def write_csv(track: ReferenceTrack, path: Path) -> None:
    """Headerless CSV, one row per frame: root x, y, z (m), root quaternion x, y, z, w, then the joints (rad)."""
    _rows_csv(path, np.concatenate([track.root_pos, wxyz_to_xyzw(track.root_quat), track.dof_pos], axis=1))


def write_tracking_npz(track: ReferenceTrack, path: Path) -> None:
    """mjlab / BeyondMimic npz: ``fps`` [1]; ``joint_pos``, ``joint_vel`` [T, d]; ``body_pos_w``, ``body_quat_w``
    (wxyz), ``body_lin_vel_w``, ``body_ang_vel_w`` [T, B, ·] of the robot's bodies (the world body left out, body 0 =
    the root), world frame; ``joint_names`` [d], ``body_names`` [B]; float32."""
    f = np.float32
    _save_npz(path, {
        "fps": _fps_array(track.fps),
        "joint_pos": track.dof_pos.astype(f), "joint_vel": track.dof_vel.astype(f),
        "body_pos_w": track.body_pos[:, 1:].astype(f), "body_quat_w": track.body_quat[:, 1:].astype(f),
        "body_lin_vel_w": track.body_lin_vel[:, 1:].astype(f), "body_ang_vel_w": track.body_ang_vel[:, 1:].astype(f),
        "joint_names": _names(track.joint_names), "body_names": _names(track.body_names[1:]),
    })


def write_holosoma_npz(track: ReferenceTrack, path: Path) -> None:
    """holosoma npz: ``fps`` [1]; ``joint_pos`` = the full qpos [T, 7 + d] (root position, root quaternion wxyz,
    joints); ``joint_vel`` [T, 6 + d] = root linear velocity, root angular velocity (both world frame, as holosoma's
    converter writes them), joint velocities; ``body_pos_w``, ``body_quat_w``, ``body_lin_vel_w``, ``body_ang_vel_w``
    of every body of the model including the world body (index 0); ``joint_names`` [d], ``body_names``; float64."""
    _save_npz(path, {
        "fps": _fps_array(track.fps),
        "joint_pos": track.qpos(),
        "joint_vel": np.concatenate([track.root_lin_vel, track.root_ang_vel, track.dof_vel], axis=1),
        "body_pos_w": track.body_pos, "body_quat_w": track.body_quat,
        "body_lin_vel_w": track.body_lin_vel, "body_ang_vel_w": track.body_ang_vel,
        "joint_names": _names(track.joint_names), "body_names": _names(track.body_names),
    })


def write_protomotions(track: ReferenceTrack, path: Path) -> None:
    """What ProtoMotions' converters read. ``.npz``: ``base_frame_pos`` [T, 3], ``base_frame_wxyz`` [T, 4],
    ``joint_angles`` [T, d] (float32), plus ``fps`` and ``joint_names``. ``.csv``: headerless rows of root position,
    root quaternion w, x, y, z, joints."""
    if path.suffix.lower() == ".csv":
        _rows_csv(path, track.qpos())
        return
    _save_npz(path, {
        "base_frame_pos": track.root_pos.astype(np.float32), "base_frame_wxyz": track.root_quat.astype(np.float32),
        "joint_angles": track.dof_pos.astype(np.float32), "fps": np.float64(track.fps),
        "joint_names": _names(track.joint_names),
    })


def write_gmr(track: ReferenceTrack, path: Path) -> None:
    """GMR's fields as an npz: ``fps`` (scalar), ``root_pos`` [T, 3], ``root_rot`` [T, 4] xyzw, ``dof_pos`` [T, d]
    (float32), plus ``joint_names``."""
    _save_npz(path, {
        "fps": np.float64(track.fps), "root_pos": track.root_pos.astype(np.float32),
        "root_rot": wxyz_to_xyzw(track.root_quat).astype(np.float32), "dof_pos": track.dof_pos.astype(np.float32),
        "joint_names": _names(track.joint_names),
    })


FORMATS: dict[str, Format] = {f.name: f for f in (
    Format("csv", "BeyondMimic / mjlab csv_to_npz, Unitree LAFAN1-retargeting CSV", (".csv",), None, "xyzw",
           write_csv),
    Format("mjlab-npz", "mjlab motion tracking", (".npz",), CONTROL_RATE_HZ, "wxyz", write_tracking_npz),
    Format("beyondmimic-npz", "BeyondMimic (whole_body_tracking)", (".npz",), CONTROL_RATE_HZ, "wxyz",
           write_tracking_npz),
    Format("holosoma-npz", "holosoma whole-body tracking", (".npz",), CONTROL_RATE_HZ, "wxyz", write_holosoma_npz),
    Format("protomotions", "ProtoMotions converters (npz or csv in)", (".npz", ".csv"), None, "wxyz",
           write_protomotions),
    Format("gmr", "GMR robot motion fields", (".npz",), None, "xyzw", write_gmr),
)}
"""The ``--to`` formats, in the order the docs list them."""


def _load_robot_motion(robot_motion: RobotMotion | str | Path) -> RobotMotion:
    if isinstance(robot_motion, RobotMotion):
        return robot_motion
    path = Path(robot_motion)
    if not path.is_file():
        raise MotionError("no such file", file=path, fix="give a robot motion .npz (br-sdk retarget --out)")
    return RobotMotion.load(path)


def export_track(robot_motion: RobotMotion | str | Path, robot: Embodiment | str | None, fmt: str,
                 path: str | Path, fps: float | None = None) -> tuple[Path, ReferenceTrack]:
    """:func:`export_motion`, also returning the :class:`ReferenceTrack` that was written."""
    if fmt not in FORMATS:
        raise BrSdkError(f"unknown format {fmt!r}", field="--to", fix=f"use one of {', '.join(FORMATS)}")
    spec = FORMATS[fmt]
    path = Path(path)
    if path.suffix.lower() not in spec.suffixes:
        raise BrSdkError(f"{fmt} is written as {' or '.join(spec.suffixes)}, not {path.suffix or '(no suffix)'}",
                         file=path, field="--out", fix=f"name it {path.stem}{spec.suffixes[0]}")
    motion = _load_robot_motion(robot_motion)
    if robot is None:
        if not motion.robot:
            raise MotionError("the robot motion does not say which robot it is for", field="robot",
                              fix="pass --robot NAME")
        robot = motion.robot
    if isinstance(robot, str) and motion.robot and motion.robot != robot and robot in list_robots():  # refused
        # before compiling the robot (an unknown name is left to resolve_robot, which says so)
        raise MotionError(f"robot motion is for {motion.robot!r}, not {robot!r}", field="robot",
                          fix=f"use --robot {motion.robot}")
    emb = resolve_robot(robot)
    check_robot(motion, emb)
    track = reference_track(motion, emb, fps if fps is not None else spec.default_fps)
    spec.write(track, path)
    return path, track


def export_motion(robot_motion: RobotMotion | str | Path, robot: Embodiment | str | None, fmt: str,
                  path: str | Path, fps: float | None = None) -> Path:
    """Write a robot motion in a tracking framework's format.

    Args:
        robot_motion: a :class:`RobotMotion` or the path of a robot motion ``.npz``.
        robot: the robot (name or Embodiment); None = the motion's ``robot`` field.
        fmt: one of :data:`FORMATS` (``csv``, ``mjlab-npz``, ``beyondmimic-npz``, ``holosoma-npz``, ``protomotions``,
            ``gmr``).
        path: output file (``.csv`` or ``.npz`` as the format says).
        fps: output rate (resampled); default 50 Hz for the tracker npz formats, the motion's own rate otherwise.

    Returns:
        The written path.

    Raises:
        BrSdkError: unknown format, wrong suffix, a motion made for another robot or joint order, bad ``fps``.
    """
    return export_track(robot_motion, robot, fmt, path, fps)[0]
