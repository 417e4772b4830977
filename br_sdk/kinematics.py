"""Batched, differentiable forward kinematics of an embodiment (pytorch-kinematics).

The kinematic chain is built from the *compiled* MuJoCo model — the same numbers MuJoCo uses — so URDF,
MJCF and xacro descriptions share one path (pytorch-kinematics' own MJCF parser does not support
MuJoCo 4). A MuJoCo body with a joint at ``jnt_pos`` p becomes two pytorch-kinematics frames:
``T(body_pos, body_quat) · T(p) · R(axis, q − ref)`` and then ``T(−p)``; several joints in one body chain
the same way, in MuJoCo's order.

Shapes: ``q`` [..., d] (rad / m, the embodiment's DoF order), ``root_pos`` [..., 3] m, ``root_rot``
[..., 4] wxyz, [..., 6] 6D or [..., 3, 3]; results in metres, world frame.
"""
from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
import pytorch_kinematics as pk
import torch

from br_sdk.rotations import as_matrix


def _transform(pos: np.ndarray, quat: np.ndarray | None = None) -> pk.Transform3d:
    kw = {"pos": torch.tensor(np.asarray(pos, dtype=np.float64))}
    if quat is not None:
        kw["rot"] = torch.tensor(np.asarray(quat, dtype=np.float64))
    return pk.Transform3d(dtype=torch.float64, **kw)


def chain_from_mjmodel(model: mujoco.MjModel, root_body: int) -> tuple[pk.Chain, dict[str, float]]:
    """A pytorch-kinematics chain of the subtree at ``root_body`` (its frame = the root frame).

    Returns the chain (float64) and ``{joint name: reference angle}`` (MuJoCo's ``qpos0``).
    """
    children: dict[int, list[int]] = {}
    for b in range(1, model.nbody):
        children.setdefault(int(model.body_parentid[b]), []).append(b)
    refs: dict[str, float] = {}

    def frames_of(b: int) -> pk.Frame:
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
        offset = _transform(model.body_pos[b], model.body_quat[b])
        head: pk.Frame | None = None
        tail: pk.Frame | None = None
        prev_back = None
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            jname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            jtype = {mujoco.mjtJoint.mjJNT_HINGE: "revolute", mujoco.mjtJoint.mjJNT_SLIDE: "prismatic"}.get(
                int(model.jnt_type[j]))
            if jtype is None:
                raise ValueError(f"joint {jname} of body {name} is not a hinge or slide joint")
            p = model.jnt_pos[j]
            jo = _transform(p)
            jo = (prev_back.compose(jo) if prev_back is not None else offset.compose(jo))
            f = pk.Frame(f"{name}::{jname}", link=pk.Link(f"{name}::{jname}"),
                         joint=pk.Joint(jname, offset=jo, joint_type=jtype, axis=model.jnt_axis[j].tolist(),
                                        dtype=torch.float64))
            refs[jname] = float(model.qpos0[model.jnt_qposadr[j]])
            if tail is None:
                head = f
            else:
                tail.children = [f]
            tail = f
            prev_back = _transform(-p)
        body_offset = prev_back if prev_back is not None else offset
        body = pk.Frame(name, link=pk.Link(name), joint=pk.Joint(f"{name}::fixed", offset=body_offset,
                                                                      dtype=torch.float64))
        body.children = [frames_of(c) for c in children.get(b, [])]
        if tail is None:
            return body
        tail.children = [body]
        return head

    root_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, root_body)
    root = pk.Frame(root_name, link=pk.Link(root_name), joint=pk.Joint(f"{root_name}::root", dtype=torch.float64))
    root.children = [frames_of(c) for c in children.get(root_body, [])]
    chain = pk.Chain(root, dtype=torch.float64)
    return chain, refs


class KeypointFK(torch.nn.Module):
    """FK of named points fixed to links: the 18 keypoints and any extra point sets (e.g. sole contacts).

    Args:
        model: the compiled MuJoCo model (free joint on ``root_body``).
        root_body: body id of the floating base.
        dof_names: the d DoF joint names, in the order of ``q``.
        keypoints: ``[(link, offset[3]), ...]`` for the 18 keypoints, in contract order.
        point_sets: extra named sets ``{name: [(link, offset[3]), ...]}``.
    """

    def __init__(self, model: mujoco.MjModel, root_body: int, dof_names: Sequence[str],
                 keypoints: Sequence[tuple[str, Sequence[float]]],
                 point_sets: dict[str, Sequence[tuple[str, Sequence[float]]]] | None = None,
                 dtype: torch.dtype = torch.float32) -> None:
        super().__init__()
        chain, refs = chain_from_mjmodel(model, root_body)
        self.chain = chain.to(dtype=dtype)
        pk_names = self.chain.get_joint_parameter_names()
        missing = [n for n in dof_names if n not in pk_names]
        if missing or len(pk_names) != len(dof_names):
            raise ValueError(f"DoF names do not match the chain's joints (missing {missing})")
        self.dof_names = tuple(dof_names)
        self.register_buffer("_perm", torch.tensor([list(dof_names).index(n) for n in pk_names]), persistent=False)
        self.register_buffer("_ref", torch.tensor([refs[n] for n in pk_names], dtype=dtype), persistent=False)
        # row of forward_kinematics_tensor's output for each frame name
        self._frame_order = {name: int(i) for i, name in self.chain.idx_to_frame.items()}
        for name, pts in {"keypoints": keypoints, **(point_sets or {})}.items():
            links = []
            for link, _ in pts:
                if link not in self._frame_order:
                    raise KeyError(link)
                links.append(self._frame_order[link])
            self.register_buffer(f"_{name}_frames", torch.tensor(links, dtype=torch.long), persistent=False)
            self.register_buffer(f"_{name}_offsets", torch.tensor([list(o) for _, o in pts], dtype=dtype),
                                 persistent=False)
        self._dtype = dtype
        # for jacobian(): each DoF's joint frame, axis, kind, and which keypoints it moves (MuJoCo's body tree)
        kp_bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link) for link, _ in keypoints]
        frames, axes, slide, moves = [], [], [], []
        for name in self.dof_names:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            b = int(model.jnt_bodyid[j])
            frames.append(self._frame_order[f"{mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)}::{name}"])
            axes.append(model.jnt_axis[j].tolist())
            slide.append(int(model.jnt_type[j]) == mujoco.mjtJoint.mjJNT_SLIDE)
            moves.append([_is_ancestor(model, b, kb) for kb in kp_bodies])
        self.register_buffer("_dof_frames", torch.tensor(frames, dtype=torch.long), persistent=False)
        self.register_buffer("_dof_axes", torch.tensor(axes, dtype=dtype), persistent=False)
        self.register_buffer("_dof_slide", torch.tensor(slide, dtype=torch.bool), persistent=False)
        pairs = [(k, j) for j, row in enumerate(moves) for k, m in enumerate(row) if m]  # (keypoint, DoF) it moves
        self.register_buffer("_pair_kp", torch.tensor([k for k, _ in pairs], dtype=torch.long), persistent=False)
        self.register_buffer("_pair_dof", torch.tensor([j for _, j in pairs], dtype=torch.long), persistent=False)

    @property
    def dof(self) -> int:
        return len(self.dof_names)

    def link_poses(self, q: torch.Tensor) -> torch.Tensor:
        """[F, B, 4, 4]: every frame's pose in the root frame, for ``q`` [B, d]."""
        th = q[:, self._perm] - self._ref
        return self.chain.forward_kinematics_tensor(th)

    def points(self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor,
               which: str = "keypoints") -> torch.Tensor:
        """[..., N, 3] world positions of a point set for ``q`` [..., d] and root pose [..., 3] / rotation."""
        lead = q.shape[:-1]
        q2 = q.reshape(-1, q.shape[-1]).to(self._dtype)
        rot = as_matrix(root_rot.to(self._dtype)).reshape(-1, 3, 3)
        pos = root_pos.to(self._dtype).reshape(-1, 3)
        poses = self.link_poses(q2)  # [F, B, 4, 4]
        frames = getattr(self, f"_{which}_frames")
        offsets = getattr(self, f"_{which}_offsets")
        sel = poses[frames]  # [N, B, 4, 4]
        local = torch.einsum("nbij,nj->bni", sel[..., :3, :3], offsets) + sel[..., :3, 3].transpose(0, 1)
        world = torch.einsum("bij,bnj->bni", rot, local) + pos[:, None, :]
        return world.reshape(*lead, -1, 3)

    def forward(self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """The 18 keypoints [..., 18, 3] (m, world)."""
        return self.points(root_pos, root_rot, q, "keypoints")

    def jacobian(self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """Keypoints and their analytic Jacobian from one FK pass, for B frames.

        Columns: root translation (3, world), root rotation (3, a small world-frame rotation ω about the root
        origin, ``R ← exp([ω]×) R``), then the d DoF. A hinge's column is ``a × (x − p)`` (world axis a, pivot p)
        for the keypoints it moves, a slide's is ``a``.

        Args:
            root_pos: [B, 3] m; root_rot: [B, 3, 3] (or wxyz / 6D); q: [B, d].

        Returns:
            (x [B, 18, 3] m, J [B, 18, 3, 6 + d]).
        """
        q = q.to(self._dtype)
        rot = as_matrix(root_rot.to(self._dtype)).reshape(-1, 3, 3)
        pos = root_pos.to(self._dtype).reshape(-1, 3)
        poses = self.link_poses(q)  # [F, B, 4, 4]
        sel = poses[self._keypoints_frames]
        local = torch.einsum("nbij,nj->bni", sel[..., :3, :3], self._keypoints_offsets) \
            + sel[..., :3, 3].transpose(0, 1)
        x = torch.einsum("bij,bnj->bni", rot, local) + pos[:, None, :]  # [B, 18, 3]
        jf = poses[self._dof_frames]  # [d, B, 4, 4]
        axis = torch.einsum("bij,dbjk,dk->bdi", rot, jf[..., :3, :3], self._dof_axes)  # [B, d, 3] world axes
        pivot = torch.einsum("bij,dbj->bdi", rot, jf[..., :3, 3]) + pos[:, None, :]  # [B, d, 3]
        k, j = self._pair_kp, self._pair_dof  # only the (keypoint, DoF) pairs where the DoF moves the keypoint
        a = axis[:, j]  # [B, P, 3]
        hinge = torch.cross(a, x[:, k] - pivot[:, j], dim=-1)
        B = x.shape[0]
        cols = x.new_zeros(B, 18, self.dof, 3)
        cols[:, k, j] = torch.where(self._dof_slide[j][None, :, None], a, hinge)
        eye = torch.eye(3, dtype=x.dtype).expand(B, 18, 3, 3)
        r = x - pos[:, None, :]
        skew = torch.zeros(B, 18, 3, 3, dtype=x.dtype)  # d(ω × r)/dω = −[r]×
        skew[..., 0, 1], skew[..., 0, 2], skew[..., 1, 2] = r[..., 2], -r[..., 1], r[..., 0]
        skew[..., 1, 0], skew[..., 2, 0], skew[..., 2, 1] = -r[..., 2], r[..., 1], -r[..., 0]
        J = torch.cat([eye, skew, cols.transpose(-1, -2)], dim=-1)
        return x, J


def _is_ancestor(model: mujoco.MjModel, a: int, b: int) -> bool:
    """Whether body ``a`` is ``b`` or one of its ancestors."""
    while b > 0:
        if b == a:
            return True
        b = int(model.body_parentid[b])
    return a == b
