"""An :class:`Embodiment`: a validated spec + its compiled MuJoCo model + differentiable keypoint FK.

``load_embodiment`` is where a spec meets its description: every link the spec names must be a body of
the compiled model, the nominal pose must use real joints within their limits, and left keypoints must
lie on the robot's left. Each failure is a :class:`SpecError` naming the file, the field and the fix.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np
import torch

from br_sdk.core.errors import SpecError
from br_sdk.core.io import atomic_write_text
from br_sdk.core.keypoints import KEYPOINT_INDEX, KEYPOINTS, LINK_NAMES, PARENTS
from br_sdk.human.alignment import Trunk, check_convention, paper_targets, robot_targets
from br_sdk.robots import assets
from br_sdk.robots.kinematics import KeypointFK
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


class Embodiment:
    """A registered humanoid.

    Attributes:
        spec: the :class:`EmbodimentSpec`.
        model: compiled ``mujoco.MjModel`` (free joint ``qpos[0:7]`` on the root, ground plane, one position
            actuator per DoF).
        joint_names: the d DoF names, in ``qpos[7:]`` order.
        fk: :class:`~br_sdk.robots.kinematics.KeypointFK` (float32): keypoints and sole contact points.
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
        """Compile :attr:`mjspec`, read the joint order, build the keypoint FK and validate links, pose and sides."""
        self.model = assets.compile_spec(self.mjspec, where=where)
        m = self.model
        if m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
            raise SpecError("the first joint of the compiled model is not the free root joint", file=where,
                            field="root_link", fix="make the floating base the root link")
        self.root_body = int(m.jnt_bodyid[0])
        self.joint_names: tuple[str, ...] = tuple(
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(1, m.njnt))
        self._validate_links(where)
        self.fk = KeypointFK(m, self.root_body, self.joint_names, self.keypoint_points(),
                             {"soles": self.sole_points()})
        self._validate_nominal(where)
        self._validate_sides(where)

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

    def clamp_bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """float32 [d] (lower, upper) position limits for clamping in torch, ±1e6 where a joint is unlimited."""
        lim = self.limits
        return (torch.tensor(np.where(np.isfinite(lim.lower), lim.lower, -1e6), dtype=torch.float32),
                torch.tensor(np.where(np.isfinite(lim.upper), lim.upper, 1e6), dtype=torch.float32))

    # ---------------------------------------------------------------------------------------- nominal
    def nominal_dof(self) -> np.ndarray:
        """[d] float64: the nominal joint angles (joints the spec does not list are at 0)."""
        return np.array([self.spec.nominal.joints.get(n, 0.0) for n in self.joint_names], dtype=np.float64)

    def nominal_qpos(self) -> np.ndarray:
        """[7 + d] float64: MuJoCo qpos of the nominal standing pose."""
        n = self.spec.nominal
        return np.concatenate([[0.0, 0.0, n.root_height], np.asarray(n.root_quat, float) / np.linalg.norm(
            n.root_quat), self.nominal_dof()])

    def keypoints(self, root_pos: np.ndarray, root_quat: np.ndarray, dof_pos: np.ndarray) -> np.ndarray:
        """Numpy convenience: [..., 18, 3] keypoints (m) for root_pos [..., 3], root_quat [..., 4] wxyz and
        dof_pos [..., d]."""
        with torch.no_grad():
            out = self.fk(torch.as_tensor(np.asarray(root_pos, np.float32)),
                          torch.as_tensor(np.asarray(root_quat, np.float32)),
                          torch.as_tensor(np.asarray(dof_pos, np.float32)))
        return out.numpy()

    def soles(self, root_pos: np.ndarray, root_quat: np.ndarray, dof_pos: np.ndarray) -> np.ndarray:
        """[..., P, 3] sole contact points (left foot's first, then the right's), metres, world."""
        with torch.no_grad():
            out = self.fk.points(torch.as_tensor(np.asarray(root_pos, np.float32)),
                                 torch.as_tensor(np.asarray(root_quat, np.float32)),
                                 torch.as_tensor(np.asarray(dof_pos, np.float32)), "soles")
        return out.numpy()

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

    @cached_property
    def trunk(self) -> Trunk:
        """The rigid trunk of the nominal pose (:class:`br_sdk.human.alignment.Trunk`: torso keypoint's fraction of the
        pelvis → shoulder-midpoint axis, 2/3 for auto-generated specs, and the shoulder directions)."""
        return Trunk.from_keypoints(self.nominal_keypoints())

    def targets(self, keypoints: np.ndarray, *, scale_root: bool = True, convention: str = "conformed",
                root: np.ndarray | None = None) -> np.ndarray:
        """Robot-proportioned targets of human keypoints [T, 18, 3] m for this robot, float32 [T, 18, 3] m.

        ``convention="conformed"`` (default): :func:`br_sdk.human.alignment.robot_targets` with this robot's link
        lengths and trunk (``root`` unused). ``"paper"``: :func:`br_sdk.human.alignment.paper_targets` (eq. 4 on the
        source joints as they are; ``root`` [T, 3] m is the source's root joint, :attr:`HumanMotion.root`).
        """
        if check_convention(convention) == "paper":
            return paper_targets(keypoints, self.scale_vector(), root, scale_root=scale_root)
        return robot_targets(keypoints, self.scale_vector(), scale_root=scale_root, trunk=self.trunk)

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
        feet = self.soles(self.nominal_qpos()[:3], self.nominal_qpos()[3:7], self.nominal_dof())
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


def random_configurations(emb: Embodiment, n: int, seed: int = 0) -> np.ndarray:
    """[n, 7 + d] qpos: random root pose (position in [−1, 1]³ m) and joint angles uniform within limits
    (unlimited joints in [−π, π])."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(emb.limits.lower), emb.limits.lower, -np.pi)
    hi = np.where(np.isfinite(emb.limits.upper), emb.limits.upper, np.pi)
    q = rng.uniform(lo, hi, size=(n, emb.dof))
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    pos = rng.uniform(-1, 1, size=(n, 3))
    return np.concatenate([pos, quat, q], axis=1)


def load_embodiment(spec_or_path: EmbodimentSpec | str | Path, *, trust: bool | None = None) -> Embodiment:
    """Load and validate an embodiment from a spec object or an ``embodiment.yaml`` path (or its folder).

    ``trust=True`` lets a xacro description run code (``$(eval ...)``, builtins from ``${...}``); by default
    such constructs are refused (:func:`br_sdk.robots.assets.expand_xacro`).
    """
    if isinstance(spec_or_path, EmbodimentSpec):
        return Embodiment(spec_or_path, trust=trust)
    p = Path(spec_or_path)
    if p.is_dir():
        p = p / "embodiment.yaml"
    return Embodiment(EmbodimentSpec.from_yaml(p), spec_file=p, trust=trust)
