"""A :class:`RobotModel`: a validated spec + its compiled MuJoCo model, without torch or the human stage.

``load_model`` is where a spec meets its description: every link the spec names must be a body of the compiled
model, the joints must form a tree of hinge and slide joints under the root, the nominal pose must use real joints
within their limits, and left keypoints must lie on the robot's left. Each failure is a :class:`SpecError` naming
the file, the field and the fix. :class:`~br_sdk.robots.embodiment.Embodiment` adds the differentiable keypoint FK
and the human targets to it; ``br-sdk show`` loads only this (it needs neither torch nor :mod:`br_sdk.human`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from br_sdk.core.errors import SpecError
from br_sdk.core.io import atomic_write_text
from br_sdk.core.keypoints import KEYPOINT_INDEX, KEYPOINTS, LINK_NAMES, PARENTS
from br_sdk.robots import assets
from br_sdk.robots.spec import EmbodimentSpec

SIDE_PAIRS = ("shoulder", "elbow", "wrist", "hand", "hip", "knee", "ankle", "foot")

@dataclass(frozen=True)
class JointLimits:
    """Per-DoF limits in the embodiment's joint order: position [d] (rad/m; ±inf when unlimited),
    velocity [d] (rad/s or m/s; nan when the description gives none), effort [d] (N·m or N; nan likewise)."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class RobotModel:
    """A registered humanoid's spec and compiled model, validated.

    Attributes:
        spec: the :class:`EmbodimentSpec`.
        model: compiled ``mujoco.MjModel`` (free joint ``qpos[0:7]`` on the root, ground plane, one position
            actuator per DoF).
        joint_names: the d DoF names, in ``qpos[7:]`` order.
    """

    def __init__(self, spec: EmbodimentSpec, *, spec_file: str | Path | None = None,
                 trust: bool | None = None) -> None:
        self.spec = spec
        self.spec_file = str(spec_file) if spec_file else None
        where = self.spec_file or spec.name
        self.description = assets.prepare_description(spec, spec_file=where, trust=trust)
        self.mjspec = assets.build_mjspec(spec, self.description, where=where)
        assets.add_position_actuators(self.mjspec, self._efforts())
        self._compile(where)

    def _compile(self, where: str) -> None:
        """Compile :attr:`mjspec`, read the joint order and validate links, joint tree, pose and sides."""
        self.model = assets.compile_spec(self.mjspec, where=where)
        m = self.model
        if m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
            raise SpecError("the first joint of the compiled model is not the free root joint", file=where,
                            field="root_link", fix="make the floating base the root link")
        self.root_body = int(m.jnt_bodyid[0])
        self.joint_names: tuple[str, ...] = tuple(
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(1, m.njnt))
        self._validate_links(where)
        self._check_tree()
        self._build_kinematics()
        self._validate_nominal(where)
        self._validate_sides(where)

    def _build_kinematics(self) -> None:
        """What a subclass builds on the validated tree before the pose checks (the torch FK of an Embodiment)."""

    # ------------------------------------------------------------------------------------------- basics
    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    @cached_property
    def spec_sha256(self) -> str:
        return self.spec.sha256()

    def keypoint_points(self) -> list[tuple[str, tuple[float, float, float]]]:
        return [(self.spec.keypoints[k].link, self.spec.keypoints[k].offset) for k in KEYPOINTS]

    def sole_points(self) -> list[tuple[str, tuple[float, float, float]]]:
        """Sole contact points, left foot's first: ``[(link, offset), ...]``."""
        feet = [self.spec.feet["left"], self.spec.feet["right"]]
        return [(foot.link, p) for foot in feet for p in foot.contact_points]

    @property
    def sole_counts(self) -> tuple[int, int]:
        return len(self.spec.feet["left"].contact_points), len(self.spec.feet["right"].contact_points)

    def _efforts(self) -> dict[str, float]:
        """Effort limits by joint name: the description's (URDF ``<limit effort>``, MJCF ``actuatorfrcrange``),
        then the spec's overrides."""
        eff = assets.description_limits(self.description, "effort")
        for j in self.mjspec.joints:
            if j.name not in eff and j.actfrclimited == mujoco.mjtLimited.mjLIMITED_TRUE:
                eff[j.name] = float(j.actfrcrange[1])
        for name, lim in self.spec.limits.items():
            if lim.effort:
                eff[name] = lim.effort
        return eff

    @cached_property
    def limits(self) -> JointLimits:
        m = self.model
        lo = np.full(self.dof, -np.inf)
        hi = np.full(self.dof, np.inf)
        for i in range(self.dof):
            if m.jnt_limited[i + 1]:
                lo[i], hi[i] = m.jnt_range[i + 1]
        vel_src = assets.description_limits(self.description, "velocity")
        eff_src = self._efforts()
        vel = np.array([self.spec.limits[n].velocity if n in self.spec.limits and self.spec.limits[n].velocity
                        else vel_src.get(n, np.nan) for n in self.joint_names], dtype=float)
        eff = np.array([eff_src.get(n, np.nan) for n in self.joint_names], dtype=float)
        return JointLimits(lo, hi, vel, eff)

    # ---------------------------------------------------------------------------------------- nominal
    def nominal_dof(self) -> np.ndarray:
        """[d] float64: the nominal joint angles (joints the spec does not list are at 0)."""
        return np.array([self.spec.nominal.joints.get(n, 0.0) for n in self.joint_names], dtype=np.float64)

    def nominal_qpos(self) -> np.ndarray:
        """[7 + d] float64: MuJoCo qpos of the nominal standing pose."""
        n = self.spec.nominal
        return np.concatenate([[0.0, 0.0, n.root_height], np.asarray(n.root_quat, float) / np.linalg.norm(
            n.root_quat), self.nominal_dof()])

    def nominal_data(self, model: mujoco.MjModel | None = None, *, forward: bool = False) -> mujoco.MjData:
        """A ``MjData`` of ``model`` (default: this robot's; any model with its qpos layout, e.g. the simulated
        robot) at the nominal pose, after ``mj_kinematics`` (``forward``: ``mj_forward``, which adds the CoM,
        contacts and the rest)."""
        model = self.model if model is None else model
        data = mujoco.MjData(model)
        data.qpos[:] = self.nominal_qpos()
        (mujoco.mj_forward if forward else mujoco.mj_kinematics)(model, data)
        return data

    def nominal_keypoints(self) -> np.ndarray:
        """[18, 3] keypoints at the nominal pose (float64 MuJoCo FK)."""
        return mj_points(self.model, self.nominal_qpos(), self.keypoint_points())

    def derived_scale_table(self) -> dict[str, float]:
        """ℓ^(r): length (m) of each link (π(j), j) at the nominal pose, keyed by the child keypoint j."""
        kp = self.nominal_keypoints()
        return {k: float(np.linalg.norm(kp[KEYPOINT_INDEX[k]] - kp[PARENTS[KEYPOINT_INDEX[k]]])) for k in LINK_NAMES}

    @cached_property
    def scale_table(self) -> dict[str, float]:
        """The stored scale table when the spec has one, else the derived one."""
        return dict(self.spec.scale_table) if self.spec.scale_table else self.derived_scale_table()

    def scale_vector(self) -> np.ndarray:
        """[17] float32 robot link lengths in :data:`~br_sdk.core.keypoints.LINK_NAMES` order."""
        return np.array([self.scale_table[k] for k in LINK_NAMES], dtype=np.float32)

    # -------------------------------------------------------------------------------------------- export
    def to_mjcf(self, path: str | Path) -> Path:
        """Write the compiled model as a standalone MJCF (absolute mesh paths) that ``MjModel.from_xml_path`` loads."""
        xml = self.mjspec.to_xml()
        return atomic_write_text(path, xml)

    # ------------------------------------------------------------------------------------------ validation
    def _validate_links(self, where: str) -> None:
        bodies = {mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, self.model.nbody)}
        hint = ", ".join(sorted(bodies)[:8]) + (", ..." if len(bodies) > 8 else "")
        for k in KEYPOINTS:
            link = self.spec.keypoints[k].link
            if link not in bodies:
                raise SpecError(f"unknown link {link!r}", file=where, field=f"keypoints.{k}.link",
                                fix=f"use a link of the description (e.g. {hint}; `br-sdk show` lists them)")
        for side, foot in self.spec.feet.items():
            if foot.link not in bodies:
                raise SpecError(f"unknown link {foot.link!r}", file=where, field=f"feet.{side}.link",
                                fix=f"use a link of the description (e.g. {hint})")
        for j in self.spec.nominal.joints:
            if j not in self.joint_names:
                raise SpecError(f"unknown joint {j!r}", file=where, field=f"nominal.joints.{j}",
                                fix="use a DoF joint name (excluded joints are welded at zero)")

    def _check_tree(self) -> None:
        """Every DoF joint is a hinge or slide joint of a body below the root (what the keypoint FK evaluates); the
        same errors, in the same order, as :class:`~br_sdk.robots.kinematics.KeypointFK` raises on such a model."""
        m = self.model
        below = [j for j in range(1, m.njnt) if _strictly_below(m, self.root_body, int(m.jnt_bodyid[j]))]
        for j in below:  # body ids are depth-first: the order in which the FK's tree meets the joints
            b = int(m.jnt_bodyid[j])
            if int(m.jnt_type[j]) not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
                raise ValueError(f"joint {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)} of body "
                                 f"{name} is not a hinge or slide joint")
        if len(below) != len(self.joint_names):
            missing = [n for j, n in enumerate(self.joint_names, start=1) if j not in below]
            raise ValueError(f"DoF names do not match the model's joints (missing {missing})")

    def _validate_nominal(self, where: str) -> None:
        q = self.nominal_dof()
        lim = self.limits
        for i, n in enumerate(self.joint_names):
            if not (lim.lower[i] - 1e-9 <= q[i] <= lim.upper[i] + 1e-9):
                raise SpecError(f"nominal angle {q[i]:.4f} is outside the limits [{lim.lower[i]:.4f}, "
                                f"{lim.upper[i]:.4f}]", file=where, field=f"nominal.joints.{n}",
                                fix="choose a standing angle within the joint's limits")

    def side_report(self) -> list[tuple[str, float, float]]:
        """For each left/right pair: (name, y_left, y_right) in the robot's heading frame at the nominal pose.

        The heading is taken from the robot itself (ankle → foot keypoints point forward); left = up × forward.
        """
        kp = self.nominal_keypoints()
        fwd = (kp[KEYPOINT_INDEX["left_foot"]] + kp[KEYPOINT_INDEX["right_foot"]]
               - kp[KEYPOINT_INDEX["left_ankle"]] - kp[KEYPOINT_INDEX["right_ankle"]])
        fwd[2] = 0.0
        if np.linalg.norm(fwd) < 1e-6:
            fwd = np.array([1.0, 0.0, 0.0])
        fwd /= np.linalg.norm(fwd)
        left = np.cross([0.0, 0.0, 1.0], fwd)
        centre = kp[KEYPOINT_INDEX["pelvis"]]
        out = []
        for part in SIDE_PAIRS:
            yl = float((kp[KEYPOINT_INDEX[f"left_{part}"]] - centre) @ left)
            yr = float((kp[KEYPOINT_INDEX[f"right_{part}"]] - centre) @ left)
            out.append((part, yl, yr))
        return out

    def _validate_sides(self, where: str) -> None:
        bad = [p for p, yl, yr in self.side_report() if not yl > yr]
        if len(bad) >= 2 or (bad and bad[0] in ("shoulder", "hip")):
            raise SpecError(f"left and right are swapped for {', '.join(bad)} (the left_* links lie on the robot's "
                            "right at the nominal pose)", file=where, field=f"keypoints.left_{bad[0]}.link",
                            fix="swap the left_* and right_* links in keypoints (and feet)")
        feet = mj_points(self.model, self.nominal_qpos(), self.sole_points())
        nl, _ = self.sole_counts
        kp = self.nominal_keypoints()
        left_axis = kp[KEYPOINT_INDEX["left_hip"]] - kp[KEYPOINT_INDEX["right_hip"]]
        if (feet[:nl].mean(0) - feet[nl:].mean(0)) @ left_axis <= 0:
            raise SpecError("the left foot lies on the robot's right", file=where, field="feet.left.link",
                            fix="swap feet.left and feet.right")


def mj_points(model: mujoco.MjModel, qpos: np.ndarray, points: list[tuple[str, tuple[float, float, float]]],
              data: mujoco.MjData | None = None) -> np.ndarray:
    """[N, 3] world positions (float64) of ``(link, offset)`` points by MuJoCo's own ``mj_kinematics``."""
    d = data or mujoco.MjData(model)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(model, d)
    out = np.empty((len(points), 3))
    for i, (link, off) in enumerate(points):
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link)
        out[i] = d.xpos[b] + d.xmat[b].reshape(3, 3) @ np.asarray(off, float)
    return out


def _strictly_below(model: mujoco.MjModel, root: int, b: int) -> bool:
    """Whether body ``b`` is a descendant of body ``root`` (not ``root`` itself)."""
    while b > 0:
        b = int(model.body_parentid[b])
        if b == root:
            return True
    return False


def read_spec(spec_or_path: EmbodimentSpec | str | Path) -> tuple[EmbodimentSpec, Path | None]:
    """(the spec, its file or None) of a spec object or an ``embodiment.yaml`` path (or its folder)."""
    if isinstance(spec_or_path, EmbodimentSpec):
        return spec_or_path, None
    p = Path(spec_or_path)
    if p.is_dir():
        p = p / "embodiment.yaml"
    return EmbodimentSpec.from_yaml(p), p


def load_model(spec_or_path: EmbodimentSpec | str | Path, *, trust: bool | None = None) -> RobotModel:
    """Load and validate a robot's compiled model from a spec object or an ``embodiment.yaml`` path (or its folder):
    the checks of :func:`~br_sdk.robots.embodiment.load_embodiment`, without its FK (torch) and human targets."""
    spec, file = read_spec(spec_or_path)
    return RobotModel(spec, spec_file=file, trust=trust)
