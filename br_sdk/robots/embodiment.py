"""An :class:`Embodiment`: a validated robot model (:class:`~br_sdk.robots.model.RobotModel`: spec + compiled MuJoCo
model) + differentiable keypoint FK + the targets a robot's proportions make of a human motion.

``load_embodiment`` is where a spec meets its description (:mod:`br_sdk.robots.model` holds the checks: links,
joint tree, nominal pose, sides); each failure is a :class:`SpecError` naming the file, the field and the fix.
"""
from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from br_sdk.human.alignment import Trunk, check_convention, paper_targets, robot_targets
from br_sdk.robots.kinematics import KeypointFK
from br_sdk.robots.model import SIDE_PAIRS as SIDE_PAIRS
from br_sdk.robots.model import JointLimits as JointLimits
from br_sdk.robots.model import RobotModel, read_spec
from br_sdk.robots.model import mj_points as mj_points
from br_sdk.robots.spec import EmbodimentSpec


class Embodiment(RobotModel):
    """A registered humanoid: its :class:`~br_sdk.robots.model.RobotModel` and the torch FK.

    Attributes:
        spec, model, joint_names: those of :class:`~br_sdk.robots.model.RobotModel` (the :class:`EmbodimentSpec`,
            the compiled ``mujoco.MjModel``, the d DoF names in ``qpos[7:]`` order).
        fk: :class:`~br_sdk.robots.kinematics.KeypointFK` (float32): keypoints and sole contact points.
    """

    def _build_kinematics(self) -> None:
        """The keypoint FK (keypoints and the ``soles`` point set) on the validated joint tree."""
        self.fk = KeypointFK(self.model, self.root_body, self.joint_names, self.keypoint_points(),
                             {"soles": self.sole_points()})

    def clamp_bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """float32 [d] (lower, upper) position limits for clamping in torch, ±1e6 where a joint is unlimited."""
        lim = self.limits
        return (torch.tensor(np.where(np.isfinite(lim.lower), lim.lower, -1e6), dtype=torch.float32),
                torch.tensor(np.where(np.isfinite(lim.upper), lim.upper, 1e6), dtype=torch.float32))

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
    spec, file = read_spec(spec_or_path)
    return Embodiment(spec, spec_file=file, trust=trust)
