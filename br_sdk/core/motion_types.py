"""The two motion data types that flow through the SDK (docs/design.md §1, §7).

- :class:`HumanMotion`: 18 keypoints [T, 18, 3] in metres, world Z-up, and a frame rate.
- :class:`RobotMotion`: root position [T, 3] m, root orientation [T, 4] wxyz, joint angles [T, d] rad.
"""
from __future__ import annotations

import io
import math
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from br_sdk.core.errors import MotionError
from br_sdk.core.io import atomic_write_bytes, open_npz

FPS_RANGE = (1.0, 1000.0)
"""Frame rates (frames per second) a human motion may have, as stored and as asked for: outside it a file is refused
before its frames are read (a rate of 1e-5 or 1e12 fps is a broken header, not a motion)."""

LIMIT_FPS = 30.0
"""The rate at which :data:`MAX_FRAMES` is counted as a duration."""

MAX_FRAMES = 216_000
"""Default upper bound on the frames of a human motion: 2 h at 30 fps. It bounds the frames a file holds, the frames
after resampling and (as ``max_frames / LIMIT_FPS`` seconds) the duration, and is checked from the file's header
before anything is allocated. ``max_frames=`` (CLI ``--max-frames``) raises it for longer takes."""


def check_motion_size(frames: int, fps: float, *, out_fps: float | None = None, max_frames: int | None = None,
                      file: str | Path | None = None, field: str = "frames", fps_field: str = "fps") -> int:
    """Refuse a motion of ``frames`` frames at ``fps`` before it is read or resampled.

    Checks ``fps`` (and ``out_fps`` when given) finite and within :data:`FPS_RANGE`, ``0 <= frames <= max_frames``,
    duration ``frames / fps <= max_frames / LIMIT_FPS`` seconds and the frames after resampling to ``out_fps``
    ``<= max_frames``.

    Args:
        frames: frame count the source declares (or holds).
        fps: its rate, frames per second.
        out_fps: the rate it will be resampled to, or None.
        max_frames: the bound (default :data:`MAX_FRAMES`).
        file, field, fps_field: named in the error.

    Returns:
        The number of frames after resampling.

    Raises:
        MotionError: naming the file, the field and the fix (``--max-frames N`` when the size is the problem).
    """
    limit = MAX_FRAMES if max_frames is None else max_frames
    if isinstance(limit, bool) or not isinstance(limit, int | np.integer) or limit < 1:
        raise MotionError(f"max_frames must be a positive integer, got {max_frames!r}", field="max_frames",
                          fix=f"e.g. max_frames={MAX_FRAMES} (CLI --max-frames {MAX_FRAMES})")
    lo, hi = FPS_RANGE
    for name, rate in ((fps_field, fps), ("fps", out_fps)):
        if rate is None:
            continue
        real = isinstance(rate, int | float | np.integer | np.floating) and not isinstance(rate, bool)
        if not (real and math.isfinite(rate) and lo <= rate <= hi):
            shown = f"{rate:g}" if real else repr(rate)
            raise MotionError(f"frame rate {shown} fps is outside {lo:g}-{hi:g} fps", file=file, field=name,
                              fix=f"give {lo:g}-{hi:g} frames per second (a BVH Frame Time of {1 / hi:g}-{1 / lo:g} s)")
    if isinstance(frames, bool) or not isinstance(frames, int | np.integer) or frames < 0:
        raise MotionError(f"frame count {frames!r} is not a non-negative integer", file=file, field=field,
                          fix="check the file is a complete export")
    frames = int(frames)
    if frames > limit:
        raise MotionError(f"{frames} frames exceed the limit of {limit}", file=file, field=field,
                          fix=f"pass --max-frames {frames} (max_frames={frames}) if the file is meant to be that "
                              "long, or trim it")
    duration = frames / fps
    if duration > limit / LIMIT_FPS:
        n = math.ceil(duration * LIMIT_FPS)
        raise MotionError(f"{_span(duration)} of motion exceed the limit of {_span(limit / LIMIT_FPS)} ({limit} frames "
                          f"at {LIMIT_FPS:g} fps)", file=file, field=fps_field,
                          fix=f"pass --max-frames {n} (max_frames={n}) if the file is meant to be that long, or check "
                              "its frame rate")
    n_out = frames
    if out_fps is not None and frames:
        n_out = math.floor((frames - 1) * out_fps / fps + 1e-9) + 1
        if n_out > limit:
            raise MotionError(f"resampling to {out_fps:g} fps makes {n_out} frames, over the limit of {limit}",
                              file=file, field="fps", fix=f"pass --max-frames {n_out} (max_frames={n_out}), or a "
                                                          "lower --fps")
    return n_out


def _span(seconds: float) -> str:
    """``5400.0`` → ``"1.5 h"``, ``2.0`` → ``"2 s"``."""
    return f"{seconds / 3600:.3g} h" if seconds >= 3600 else f"{seconds:.3g} s"


@dataclass
class HumanMotion:
    """Human motion as the 18 shared keypoints.

    Attributes:
        keypoints: float32 [T, 18, 3], metres, world frame Z-up, ground at z = 0 (real numbers: complex, boolean,
            text or object arrays are refused).
        fps: frames per second, within :data:`FPS_RANGE`.
        contacts: optional bool [T, 2] foot contact (left, right).
        name: a label (file stem, generator clip name, ...).
        meta: free-form provenance (source file, skeleton, units, filled frames, ...).
        root: optional float32 [T, 3] metres, same frame as ``keypoints``: the source skeleton's own pelvis/root
            joint (BVH ``Hips``, SMPL joint 0) where the pelvis keypoint is the hip midpoint; the paper's target
            convention reads it (:func:`br_sdk.human.alignment.paper_keypoints`). None when the source has no
            separate root joint (then the pelvis keypoint is the source's pelvis).
    """

    keypoints: np.ndarray
    fps: float
    contacts: np.ndarray | None = None
    name: str = "motion"
    meta: dict = field(default_factory=dict)
    root: np.ndarray | None = None

    def __post_init__(self) -> None:
        kind = np.asarray(self.keypoints).dtype.kind
        if kind not in "fiu":
            raise MotionError(f"keypoints must be real numbers, got dtype {np.asarray(self.keypoints).dtype}",
                              field="keypoints", fix="give float32 metres")
        self.keypoints = np.asarray(self.keypoints, dtype=np.float32)
        if self.keypoints.ndim != 3 or self.keypoints.shape[1:] != (18, 3):
            raise MotionError(f"keypoints must have shape [T, 18, 3], got {list(self.keypoints.shape)}",
                              field="keypoints", fix="map the skeleton to the 18 shared keypoints first")
        try:
            self.fps = float(self.fps)
        except (TypeError, ValueError):
            raise MotionError(f"fps must be a number, got {self.fps!r}", field="fps") from None
        lo, hi = FPS_RANGE
        if not lo <= self.fps <= hi:
            raise MotionError(f"fps must be within {lo:g}-{hi:g}, got {self.fps}", field="fps",
                              fix="frames per second, e.g. 30")
        if self.contacts is not None:
            self.contacts = np.asarray(self.contacts, dtype=bool)
            if self.contacts.shape != (len(self.keypoints), 2):
                raise MotionError(f"contacts must have shape [T, 2], got {list(self.contacts.shape)}",
                                  field="contacts")
        if self.root is not None:
            self.root = np.asarray(self.root, dtype=np.float32)
            if self.root.shape != (len(self.keypoints), 3):
                raise MotionError(f"root must have shape [T, 3], got {list(self.root.shape)}", field="root",
                                  fix="one source root position per keypoint frame, or None")

    @property
    def num_frames(self) -> int:
        return len(self.keypoints)

    @property
    def duration(self) -> float:
        """Seconds."""
        return self.num_frames / self.fps


OPTIONAL_ARRAYS = ("joint_torque", "contact_force")
"""The optional arrays of a robot motion file (docs/design.md §7), absent from kinematic motions."""
QUAT_NORM_TOL = 1e-3
"""A stored root quaternion whose norm differs from 1 by more than this is refused (float32 round-off is ~1e-7)."""


@dataclass
class RobotMotion:
    """A robot motion (docs/design.md §7) that MuJoCo replays as is: qpos = [root_pos, root_quat, dof_pos].

    Attributes:
        root_pos: float32 [T, 3] metres, world frame.
        root_quat: float32 [T, 4] unit quaternions, wxyz.
        dof_pos: float32 [T, d] joint positions (rad / m) in ``joint_names`` order.
        fps: frames per second.
        joint_names: the d joint names (the spec's DoF order).
        robot: the embodiment name.
        spec_sha256: hash of the spec the motion was made for.
        extras: further per-motion arrays saved with it (stage outputs: contacts, qvel, ...).
        joint_torque: optional float32 [T, d] N·m (N for slides): the joint torques that produce the motion (the
            dynamics stage, ``br-sdk retarget --physics``); None for a kinematic motion.
        contact_force: optional float32 [T, 2, 6]: per foot (left, right) the ground's wrench on the sole, world
            frame: force (N), then moment (N·m) about the sole frame's origin (the centre of the foot's contact
            points); zeros for a foot in the air; None for a kinematic motion.
    """

    root_pos: np.ndarray
    root_quat: np.ndarray
    dof_pos: np.ndarray
    fps: float
    joint_names: tuple[str, ...]
    robot: str
    spec_sha256: str = ""
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    joint_torque: np.ndarray | None = None
    contact_force: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.root_pos = np.asarray(self.root_pos, dtype=np.float32)
        self.root_quat = np.asarray(self.root_quat, dtype=np.float32)
        self.dof_pos = np.asarray(self.dof_pos, dtype=np.float32)
        self.joint_names = tuple(str(j) for j in self.joint_names)
        t = len(self.root_pos)
        if self.root_pos.shape != (t, 3) or self.root_quat.shape != (t, 4) or self.dof_pos.shape != (
                t, len(self.joint_names)):
            raise MotionError(
                f"shapes root_pos {list(self.root_pos.shape)}, root_quat {list(self.root_quat.shape)}, dof_pos "
                f"{list(self.dof_pos.shape)} do not match [T,3], [T,4], [T,{len(self.joint_names)}]",
                field="root_pos/root_quat/dof_pos",
                fix="one row per frame in each, dof_pos with one column per joint_names entry; retarget again")
        for name in ("root_pos", "root_quat", "dof_pos"):
            bad = np.flatnonzero(~np.isfinite(getattr(self, name)).all(axis=1))
            if len(bad):
                raise MotionError(f"{len(bad)} frames with NaN or inf values (first: frame {bad[0]})", field=name,
                                  fix="retarget the motion again, or drop those frames")
        norm = np.linalg.norm(self.root_quat, axis=1)
        bad = np.flatnonzero(np.abs(norm - 1.0) > QUAT_NORM_TOL)
        if len(bad):
            raise MotionError(f"{len(bad)} root quaternions are not unit length (frame {bad[0]}: norm "
                              f"{norm[bad[0]]:.3g})", field="root_quat",
                              fix="store unit quaternions, w x y z (normalise them; a zero quaternion is no rotation)")
        for name, shape in (("joint_torque", (t, len(self.joint_names))), ("contact_force", (t, 2, 6))):
            value = getattr(self, name)
            if value is None:
                continue
            value = np.asarray(value, dtype=np.float32)
            if value.shape != shape:
                raise MotionError(f"{name} has shape {list(value.shape)}, not {list(shape)}", field=name,
                                  fix="one row per frame (or drop the array: it is optional)")
            if not np.isfinite(value).all():
                raise MotionError(f"{name} has NaN or inf values", field=name, fix="run the dynamics stage again")
            setattr(self, name, value)

    @property
    def num_frames(self) -> int:
        return len(self.root_pos)

    def qpos(self) -> np.ndarray:
        """float64 [T, 7 + d]: MuJoCo qpos rows (free joint first)."""
        return np.concatenate([self.root_pos, self.root_quat, self.dof_pos], axis=1).astype(np.float64)

    def save(self, path: str | Path) -> Path:
        """Write the robot motion ``.npz`` of docs/design.md §7 atomically."""
        buf = io.BytesIO()
        arrays: dict[str, Any] = {  # every value an array (never an object array: no pickle)
            "root_pos": self.root_pos, "root_quat": self.root_quat, "dof_pos": self.dof_pos,
            "fps": np.float64(self.fps), "joint_names": np.array(self.joint_names, dtype=str),
            "robot": np.array(self.robot), "spec_sha256": np.array(self.spec_sha256),
            **{k: np.asarray(v) for k, v in self.extras.items()},
            **{k: v for k in OPTIONAL_ARRAYS if (v := getattr(self, k)) is not None}}
        np.savez(buf, **arrays)
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> RobotMotion:
        """Read a robot motion ``.npz`` (:meth:`save`); a damaged or foreign file is a MotionError, never another
        exception."""
        path = Path(path)
        damaged = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)
        d = open_npz(path, "robot motion", "a robot motion .npz as br-sdk retarget writes it; retarget again")
        with d:
            need = ("root_pos", "root_quat", "dof_pos", "fps", "joint_names", "robot")
            missing = [k for k in need if k not in d.files]
            if missing:
                raise MotionError("missing " + ", ".join(missing), file=path, field=missing[0],
                                  fix="a robot motion npz has root_pos, root_quat, dof_pos, fps, joint_names, robot")
            core = set(need) | {"spec_sha256", *OPTIONAL_ARRAYS}
            try:
                return cls(root_pos=d["root_pos"], root_quat=d["root_quat"], dof_pos=d["dof_pos"],
                           fps=float(d["fps"]), joint_names=tuple(d["joint_names"].tolist()), robot=str(d["robot"]),
                           spec_sha256=str(d["spec_sha256"]) if "spec_sha256" in d.files else "",
                           extras={k: d[k] for k in d.files if k not in core},
                           **{k: d[k] for k in OPTIONAL_ARRAYS if k in d.files})
            except MotionError as e:
                raise MotionError(e.problem, file=path, field=e.field, fix=e.fix) from None
            except (*damaged, TypeError) as e:
                raise MotionError(f"damaged or malformed robot motion ({e})", file=path,
                                  fix="a robot motion .npz as br-sdk retarget writes it; retarget again") from None
