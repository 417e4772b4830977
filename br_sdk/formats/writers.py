"""Robot motion → the files the motion-tracking frameworks read (``br_sdk.export_motion``, ``br-sdk convert``).

Every format puts the joints in the robot description's order (``Embodiment.joint_names``, MuJoCo's ``qpos[7:]``)
but beyondmimic-npz (Isaac Lab's articulation order, as its tracker reads the columns by position).
The body rows follow the framework: the positional trackers (mjlab, BeyondMimic) get exactly their robot's bodies
in its order (:mod:`br_sdk.formats.bodies`), holosoma (which matches names) every body of the model. The conventions
of each format are in :data:`FORMATS` and ``docs/formats.md``. ``.npz`` files hold plain numeric arrays and
fixed-width unicode name arrays only (they load with ``numpy.load(..., allow_pickle=False)``); ``--to gmr`` is the
one pickle the SDK writes (GMR's own layout; the SDK never reads one). Every file is written atomically.
"""
from __future__ import annotations

import io
import pickle
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

import br_sdk.formats.bodies as B
from br_sdk.core.errors import BrSdkError, MotionError
from br_sdk.core.io import atomic_write_bytes, atomic_write_text
from br_sdk.core.motion_types import RobotMotion
from br_sdk.core.rotations import wxyz_to_xyzw
from br_sdk.formats.track import ReferenceTrack, converter_velocities, mujoco_qvel, reference_track
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_robot
from br_sdk.robots.registry import list_robots, resolve_robot

CONTROL_RATE_HZ = 50.0
"""Default rate of the tracker npz formats: their trackers advance one reference frame per 50 Hz control step."""


@dataclass(frozen=True)
class Plan:
    """What one export writes besides the track: the body rows and the velocity convention.

    Attributes:
        model: the robot's compiled MuJoCo model.
        body_ids: model body ids of the body rows, in file order (empty for formats without body arrays).
        body_names: their names.
        body_order: how they were chosen (``"depth-first"``, ``"breadth-first"``, ``"all"``, ``"given"``, ``""``).
        exact_velocities: holosoma-npz only: exact world velocities instead of its converter's conventions.
    """

    model: mujoco.MjModel
    body_ids: tuple[int, ...] = ()
    body_names: tuple[str, ...] = ()
    body_order: str = ""
    exact_velocities: bool = False
    joint_columns: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Format:
    """One export format.

    Attributes:
        name: the ``--to`` value.
        framework: who reads it.
        suffixes: allowed output suffixes (the first is the usual one).
        default_fps: the rate written when none is asked for; None = the motion's own rate.
        quaternion: ``"xyzw"`` or ``"wxyz"``.
        write: ``write(track, path, plan) -> None``.
        bodies: the body rows: an order of :data:`br_sdk.formats.bodies.ORDERS` (a positional tracker: its robot's
            articulated bodies), ``"all"`` (every model body, the world first) or ``"robot"`` (every body but the
            world, root first), both matched by name, or None (no body arrays).
        robots: for a positional tracker, the SDK robots whose framework robot the default body list is (the
            framework ships that robot); others need ``--bodies``. None: any robot.
        joints: ``"description"`` (the robot description's joint order) or an order of
            :data:`br_sdk.formats.bodies.ORDERS` (the framework's articulation lists joints with their links).
    """

    name: str
    framework: str
    suffixes: tuple[str, ...]
    default_fps: float | None
    quaternion: str
    write: Callable[[ReferenceTrack, Path, Plan], None]
    bodies: str | None = None
    robots: tuple[str, ...] | None = None
    joints: str = "description"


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


def write_csv(track: ReferenceTrack, path: Path, plan: Plan) -> None:
    """Headerless CSV, one row per frame: root x, y, z (m), root quaternion x, y, z, w, then the joints (rad)."""
    _rows_csv(path, np.concatenate([track.root_pos, wxyz_to_xyzw(track.root_quat), track.dof_pos], axis=1))


def write_tracking_npz(track: ReferenceTrack, path: Path, plan: Plan) -> None:
    """mjlab / BeyondMimic npz: ``fps`` [1]; ``joint_pos``, ``joint_vel`` [T, d] (the plan's joint order: the
    framework robot's); ``body_pos_w``, ``body_quat_w`` (wxyz), ``body_lin_vel_w`` (of the body frame origin),
    ``body_ang_vel_w`` [T, B, ·] of the plan's B bodies (the framework robot's bodies in its order), world frame;
    ``joint_names`` [d], ``body_names`` [B]; float32."""
    f = np.float32
    ids = plan.body_ids
    cols = list(plan.joint_columns) if plan.joint_columns is not None else list(range(len(track.joint_names)))
    _save_npz(path, {
        "fps": _fps_array(track.fps),
        "joint_pos": track.dof_pos[:, cols].astype(f), "joint_vel": track.dof_vel[:, cols].astype(f),
        "body_pos_w": B.select(track.body_pos, ids).astype(f), "body_quat_w": B.select(track.body_quat, ids).astype(f),
        "body_lin_vel_w": B.select(track.body_lin_vel, ids).astype(f),
        "body_ang_vel_w": B.select(track.body_ang_vel, ids).astype(f),
        "joint_names": _names([track.joint_names[c] for c in cols]), "body_names": _names(plan.body_names),
    })


def write_holosoma_npz(track: ReferenceTrack, path: Path, plan: Plan) -> None:
    """holosoma npz: ``fps`` [1]; ``joint_pos`` = the full qpos [T, 7 + d] (root position, root quaternion wxyz,
    joints); ``joint_vel`` [T, 6 + d]; ``body_pos_w``, ``body_quat_w``, ``body_lin_vel_w``, ``body_ang_vel_w`` of every
    body of the model including the world body (index 0); ``joint_names`` [d], ``body_names``; float64.

    Velocities, by default as holosoma's converter writes them (:func:`~br_sdk.formats.track.converter_velocities`):
    ``joint_vel`` = (root linear velocity, root angular velocity, both world frame, joint velocities), body angular
    velocities with ``R(q) ω`` for the root's ω and body linear velocities at the centres of mass. With
    ``plan.exact_velocities``: ``joint_vel`` is MuJoCo's qvel (the root's angular velocity in its own frame) and the
    body velocities are the exact world-frame ones of the body frames (origin velocity, SO(3) derivative).
    """
    if plan.exact_velocities:
        qvel, lin, ang = mujoco_qvel(track), track.body_lin_vel, track.body_ang_vel
    else:
        qvel = np.concatenate([track.root_lin_vel, track.root_ang_vel, track.dof_vel], axis=1)
        lin, ang = converter_velocities(plan.model, track)
    _save_npz(path, {
        "fps": _fps_array(track.fps),
        "joint_pos": track.qpos(), "joint_vel": qvel,
        "body_pos_w": track.body_pos, "body_quat_w": track.body_quat, "body_lin_vel_w": lin, "body_ang_vel_w": ang,
        "joint_names": _names(track.joint_names), "body_names": _names(track.body_names),
    })


def write_protomotions(track: ReferenceTrack, path: Path, plan: Plan) -> None:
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


def local_body_positions(track: ReferenceTrack) -> np.ndarray:
    """[T, nbody − 1, 3] m: every robot body's origin in the root frame, ``R_rootᵀ (x_b − p_root)`` (GMR's
    ``local_body_pos``: its FK with the root at the origin, unrotated), bodies in model order, the world left out."""
    rot = Rotation.from_quat(track.root_quat, scalar_first=True).inv().as_matrix()  # [T, 3, 3]
    return np.einsum("tij,tbj->tbi", rot, track.body_pos[:, 1:] - track.root_pos[:, None])


def _gmr_fields(track: ReferenceTrack) -> dict:
    return {"root_pos": track.root_pos, "root_rot": wxyz_to_xyzw(track.root_quat), "dof_pos": track.dof_pos,
            "local_body_pos": local_body_positions(track).astype(np.float32)}


def write_gmr(track: ReferenceTrack, path: Path, plan: Plan) -> None:
    """GMR's own robot-motion file, the pickle its ``load_robot_motion`` reads: a dict of ``fps`` (float),
    ``root_pos`` [T, 3], ``root_rot`` [T, 4] **xyzw**, ``dof_pos`` [T, d] (float64, as GMR's scripts save qpos),
    ``local_body_pos`` [T, B, 3] float32 (every body's origin in the root frame) and ``link_body_list`` (the B body
    names, list of str: the robot MJCF's bodies depth-first from the root, as GMR's ``KinematicsModel`` lists them).

    Only plain Python and numpy values go in (no SDK classes), so loading it needs nothing but numpy.
    """
    doc = {"fps": float(track.fps), **{k: np.ascontiguousarray(v) for k, v in _gmr_fields(track).items()},
           "link_body_list": [str(n) for n in track.body_names[1:]]}
    atomic_write_bytes(path, pickle.dumps(doc, protocol=4))


def write_gmr_npz(track: ReferenceTrack, path: Path, plan: Plan) -> None:
    """GMR's fields without pickle: ``fps`` (scalar), ``root_pos`` [T, 3], ``root_rot`` [T, 4] xyzw, ``dof_pos``
    [T, d], ``local_body_pos`` [T, B, 3] (float32), ``link_body_list`` [B] and ``joint_names`` [d]."""
    _save_npz(path, {
        "fps": np.float64(track.fps), **{k: v.astype(np.float32) for k, v in _gmr_fields(track).items()},
        "link_body_list": _names(track.body_names[1:]), "joint_names": _names(track.joint_names),
    })


FORMATS: dict[str, Format] = {f.name: f for f in (
    Format("csv", "BeyondMimic / mjlab csv_to_npz, Unitree LAFAN1-retargeting CSV", (".csv",), None, "xyzw",
           write_csv),
    Format("mjlab-npz", "mjlab motion tracking", (".npz",), CONTROL_RATE_HZ, "wxyz", write_tracking_npz,
           bodies="depth-first", robots=("unitree_g1",)),
    Format("beyondmimic-npz", "BeyondMimic (whole_body_tracking)", (".npz",), CONTROL_RATE_HZ, "wxyz",
           write_tracking_npz, bodies="breadth-first", robots=("unitree_g1",), joints="breadth-first"),
    Format("holosoma-npz", "holosoma whole-body tracking", (".npz",), CONTROL_RATE_HZ, "wxyz", write_holosoma_npz,
           bodies="all"),
    Format("protomotions", "ProtoMotions converters (npz or csv in)", (".npz", ".csv"), None, "wxyz",
           write_protomotions),
    Format("gmr", "GMR robot motion (its pickle)", (".pkl",), None, "xyzw", write_gmr, bodies="robot"),
    Format("gmr-npz", "GMR robot motion fields, pickle-free", (".npz",), None, "xyzw", write_gmr_npz,
           bodies="robot"),
)}
"""The ``--to`` formats, in the order the docs list them."""


def _load_robot_motion(robot_motion: RobotMotion | str | Path) -> RobotMotion:
    if isinstance(robot_motion, RobotMotion):
        return robot_motion
    path = Path(robot_motion)
    if not path.is_file():
        raise MotionError("no such file", file=path, fix="give a robot motion .npz (br-sdk retarget --out)")
    return RobotMotion.load(path)


def plan_export(spec: Format, emb: Embodiment, bodies: str | Sequence[str] | None = None,
                exact_velocities: bool = False) -> Plan:
    """The body rows and velocity convention of one export (module docstring; ``docs/formats.md``).

    Raises:
        BrSdkError: ``bodies`` for a format without positional body rows, a body list naming bodies the robot
            lacks, a positional format for a robot its framework does not ship (without ``bodies``), or
            ``exact_velocities`` for a format other than holosoma-npz.
    """
    if exact_velocities and spec.name != "holosoma-npz":
        raise BrSdkError(f"applies to holosoma-npz only, not {spec.name}", field="exact_velocities",
                         fix=f"drop it: {spec.name} velocities are the exact world-frame ones already")
    m = emb.model
    if spec.bodies not in B.ORDERS:
        if bodies is not None:
            what = "has no body rows" if spec.bodies is None else "matches bodies by name and gets every body"
            raise BrSdkError(f"{spec.name} {what}; a body list is for mjlab-npz and beyondmimic-npz",
                             field="bodies", fix="leave the body list out")
        if spec.bodies in ("all", "robot"):  # every body, with or without the world
            ids = tuple(range(0 if spec.bodies == "all" else 1, m.nbody))
            return Plan(m, ids, tuple(B.body_names(emb, ids)), spec.bodies, exact_velocities)
        return Plan(m, exact_velocities=exact_velocities)
    if bodies is None and spec.robots is not None and emb.name not in spec.robots:
        raise BrSdkError(f"{spec.framework.split(' ')[0]} ships no {emb.name} robot (it has "
                         f"{', '.join(spec.robots)}), and its tracker reads body rows by its robot's order",
                         field="bodies", fix="give your robot config's body names in order, or 'articulated' if it is "
                         "this description with fixed links merged")
    if bodies is None or (isinstance(bodies, str) and bodies == B.ARTICULATED):
        ids, order = tuple(B.articulated_order(emb, spec.bodies)), spec.bodies
    else:
        ids, order = tuple(B.requested_bodies(emb, bodies)), "given"
    cols = None if spec.joints == "description" else tuple(B.joint_order(emb, spec.joints))
    return Plan(m, ids, tuple(B.body_names(emb, ids)), order, exact_velocities, cols)


@dataclass(frozen=True)
class Exported:
    """What :func:`export_track` wrote: ``path``, the ``format``, the written ``track`` and its ``plan``."""

    path: Path
    format: Format
    track: ReferenceTrack
    plan: Plan


def export_track(robot_motion: RobotMotion | str | Path, robot: Embodiment | str | None, fmt: str,
                 path: str | Path, fps: float | None = None, *, bodies: str | Sequence[str] | None = None,
                 exact_velocities: bool = False) -> Exported:
    """:func:`export_motion`, returning what was written (:class:`Exported`)."""
    if fmt not in FORMATS:
        raise BrSdkError(f"unknown format {fmt!r}", field="fmt", fix=f"use one of {', '.join(FORMATS)}")
    spec = FORMATS[fmt]
    path = Path(path)
    if path.suffix.lower() not in spec.suffixes:
        raise BrSdkError(f"{fmt} is written as {' or '.join(spec.suffixes)}, not {path.suffix or '(no suffix)'}",
                         file=path, field="path", fix=f"name it {path.stem}{spec.suffixes[0]}")
    motion = _load_robot_motion(robot_motion)
    if robot is None:
        if not motion.robot:
            raise MotionError("the robot motion does not say which robot it is for", field="robot",
                              fix="give the robot it is for")
        robot = motion.robot
    if isinstance(robot, str) and motion.robot and motion.robot != robot and robot in list_robots():  # refused
        # before compiling the robot (an unknown name is left to resolve_robot, which says so)
        raise MotionError(f"robot motion is for {motion.robot!r}, not {robot!r}", field="robot",
                          fix=f"give {motion.robot!r} as the robot")
    emb = resolve_robot(robot)
    check_robot(motion, emb)
    plan = plan_export(spec, emb, bodies, exact_velocities)
    track = reference_track(motion, emb, fps if fps is not None else spec.default_fps)
    spec.write(track, path, plan)
    return Exported(path, spec, track, plan)


def export_motion(robot_motion: RobotMotion | str | Path, robot: Embodiment | str | None, fmt: str,
                  path: str | Path, fps: float | None = None, *, bodies: str | Sequence[str] | None = None,
                  exact_velocities: bool = False) -> Path:
    """Write a robot motion in a tracking framework's format.

    Args:
        robot_motion: a :class:`RobotMotion` or the path of a robot motion ``.npz``.
        robot: the robot (name or Embodiment); None = the motion's ``robot`` field.
        fmt: one of :data:`FORMATS` (``csv``, ``mjlab-npz``, ``beyondmimic-npz``, ``holosoma-npz``, ``protomotions``,
            ``gmr``, ``gmr-npz``).
        path: output file (``.csv``, ``.npz`` or ``.pkl`` as the format says).
        fps: output rate (resampled); default 50 Hz for the tracker npz formats, the motion's own rate otherwise.
        bodies: mjlab-npz / beyondmimic-npz: the framework robot's body names in its order (a list, a comma
            separated string or a file), or ``"articulated"``; default: the robot's articulated bodies in the
            framework's order (for the robots the framework ships).
        exact_velocities: holosoma-npz: exact world-frame velocities instead of holosoma's converter conventions.

    Returns:
        The written path.

    Raises:
        BrSdkError: unknown format, wrong suffix, a motion made for another robot or joint order, bad ``fps``, a
            body list naming bodies the robot lacks, a positional format for a robot its framework does not ship.
    """
    return export_track(robot_motion, robot, fmt, path, fps, bodies=bodies, exact_velocities=exact_velocities).path
