"""The two motion data types that flow through the SDK (docs/design.md §1, §7).

- :class:`HumanMotion`: 18 keypoints [T, 18, 3] in metres, world Z-up, and a frame rate.
- :class:`RobotMotion`: root position [T, 3] m, root orientation [T, 4] wxyz, joint angles [T, d] rad.
"""
from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from br_sdk.core.errors import MotionError
from br_sdk.core.io import atomic_write_bytes


@dataclass
class HumanMotion:
    """Human motion as the 18 shared keypoints.

    Attributes:
        keypoints: float32 [T, 18, 3], metres, world frame Z-up, ground at z = 0.
        fps: frames per second.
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
        self.keypoints = np.asarray(self.keypoints, dtype=np.float32)
        if self.keypoints.ndim != 3 or self.keypoints.shape[1:] != (18, 3):
            raise MotionError(f"keypoints must have shape [T, 18, 3], got {list(self.keypoints.shape)}",
                              field="keypoints", fix="map the skeleton to the 18 shared keypoints first")
        self.fps = float(self.fps)
        if not self.fps > 0:
            raise MotionError(f"fps must be positive, got {self.fps}", field="fps")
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
        np.savez(buf, root_pos=self.root_pos, root_quat=self.root_quat, dof_pos=self.dof_pos,
                 fps=np.float64(self.fps), joint_names=np.array(self.joint_names, dtype=str),
                 robot=np.array(self.robot), spec_sha256=np.array(self.spec_sha256),
                 **{k: np.asarray(v) for k, v in self.extras.items()},
                 **{k: v for k in OPTIONAL_ARRAYS if (v := getattr(self, k)) is not None})
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> RobotMotion:
        path = Path(path)
        try:
            d = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise MotionError(f"cannot read robot motion ({e})", file=path) from None
        need = ("root_pos", "root_quat", "dof_pos", "fps", "joint_names", "robot")
        missing = [k for k in need if k not in d.files]
        if missing:
            raise MotionError("missing " + ", ".join(missing), file=path, field=missing[0],
                              fix="a robot motion npz has root_pos, root_quat, dof_pos, fps, joint_names, robot")
        core = set(need) | {"spec_sha256", *OPTIONAL_ARRAYS}
        try:
            return cls(root_pos=d["root_pos"], root_quat=d["root_quat"], dof_pos=d["dof_pos"], fps=float(d["fps"]),
                       joint_names=tuple(d["joint_names"].tolist()), robot=str(d["robot"]),
                       spec_sha256=str(d["spec_sha256"]) if "spec_sha256" in d.files else "",
                       extras={k: d[k] for k in d.files if k not in core},
                       **{k: d[k] for k in OPTIONAL_ARRAYS if k in d.files})
        except MotionError as e:
            raise MotionError(e.problem, file=path, field=e.field, fix=e.fix) from None
