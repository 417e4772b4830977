"""Batched, differentiable forward kinematics of an embodiment, built from the compiled MuJoCo model.

The kinematic tree is read from the *compiled* MuJoCo model — the same numbers MuJoCo uses — so URDF, MJCF and
xacro descriptions share one path. Only the joints are nodes: a hinge or slide joint j of body b is the frame
``parent · C_j · M_j(q_j − ref_j)``, where C_j is constant (the body's pose in its parent and the joint's position
``jnt_pos``, composed once in float64) and M_j a rotation about (hinge) or a translation along (slide) the joint
axis; every body's frame is its nearest joint node times a constant. The joints are evaluated one tree level at a
time (a handful of tensor operations per level, Rodrigues' formula with precomputed constants; the batch is the
last, contiguous dimension, so each 3×3 product is nine elementwise multiply-adds instead of a batched matmul of
tiny matrices), and autograd differentiates the result: no per-frame loop and no transform of bodies without joints.

Shapes: ``q`` [..., d] (rad / m, the embodiment's DoF order), ``root_pos`` [..., 3] m, ``root_rot``
[..., 4] wxyz, [..., 6] 6D or [..., 3, 3]; results in metres, world frame.
"""
from __future__ import annotations

from collections.abc import Sequence
from itertools import groupby

import mujoco
import numpy as np
import torch

from br_sdk.core.geometry import skew
from br_sdk.core.rotations import as_matrix, wxyz_to_matrix


class _Tree:
    """The joint tree of the subtree at ``root_body``, as constants (float64 numpy).

    Node 0 is the root frame; node n ≥ 1 is a joint. For each node: ``parent``, ``level`` (root 0), the constant
    ``C`` = (R, t) from the parent node's frame to the joint frame before its motion, ``axis``, ``slide`` and
    ``ref``. ``body_frame[b]`` = (node, R, t): body b's frame in the frame of its nearest joint node.
    """

    def __init__(self, model: mujoco.MjModel, root_body: int) -> None:
        children: dict[int, list[int]] = {}
        for b in range(1, model.nbody):
            children.setdefault(int(model.body_parentid[b]), []).append(b)
        self.parent, self.level, self.C_R, self.C_t = [0], [0], [np.eye(3)], [np.zeros(3)]
        self.axis, self.slide, self.ref, self.joint = [np.zeros(3)], [False], [0.0], [-1]
        self.body_frame: dict[int, tuple[int, np.ndarray, np.ndarray]] = {root_body: (0, np.eye(3), np.zeros(3))}
        stack = list(reversed(children.get(root_body, [])))
        while stack:
            b = stack.pop()
            node, R, t = self.body_frame[int(model.body_parentid[b])]
            Rb = wxyz_to_matrix(model.body_quat[b])
            R, t = R @ Rb, R @ model.body_pos[b] + t  # body b in the frame of `node`
            for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
                kind = int(model.jnt_type[j])
                if kind not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
                    raise ValueError(f"joint {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)} of body "
                                     f"{name} is not a hinge or slide joint")
                p = np.asarray(model.jnt_pos[j], dtype=np.float64)
                self.parent.append(node)
                self.level.append(self.level[node] + 1)
                self.C_R.append(R)
                self.C_t.append(R @ p + t)
                self.axis.append(np.asarray(model.jnt_axis[j], dtype=np.float64))
                self.slide.append(kind == mujoco.mjtJoint.mjJNT_SLIDE)
                self.ref.append(float(model.qpos0[model.jnt_qposadr[j]]))
                self.joint.append(j)
                node, R, t = len(self.parent) - 1, np.eye(3), -p  # the body frame, seen from this joint
            self.body_frame[b] = (node, R, t)
            stack.extend(reversed(children.get(b, [])))


class KeypointFK(torch.nn.Module):
    """FK of named points fixed to links: the 18 keypoints and any extra point sets (e.g. sole contacts).

    Args:
        model: the compiled MuJoCo model (free joint on ``root_body``).
        root_body: body id of the floating base.
        dof_names: the d DoF joint names, in the order of ``q``.
        keypoints: ``[(link, offset[3]), ...]`` for the 18 keypoints, in contract order.
        point_sets: extra named sets ``{name: [(link, offset[3]), ...]}``.
        frame_sets: named sets of frames fixed to links ``{name: [(link, rotation[3, 3], offset[3]), ...]}`` (the
            frame's pose in the link frame), for :meth:`frames` (e.g. the collision geoms).
    """

    def __init__(self, model: mujoco.MjModel, root_body: int, dof_names: Sequence[str],
                 keypoints: Sequence[tuple[str, Sequence[float]]],
                 point_sets: dict[str, Sequence[tuple[str, Sequence[float]]]] | None = None,
                 dtype: torch.dtype = torch.float32,
                 frame_sets: dict[str, Sequence[tuple[str, np.ndarray, Sequence[float]]]] | None = None) -> None:
        super().__init__()
        tree = _Tree(model, root_body)
        jname = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j): n for n, j in enumerate(tree.joint) if j >= 0}
        missing = [n for n in dof_names if n not in jname]
        if missing or len(jname) != len(dof_names):
            raise ValueError(f"DoF names do not match the model's joints (missing {missing})")
        self.dof_names = tuple(dof_names)
        self._dtype = dtype

        def buf(name: str, value, kind=dtype) -> None:
            self.register_buffer(name, torch.tensor(np.asarray(value), dtype=kind), persistent=False)

        # nodes sorted by level (a node's parent is always on the level before); node n ≥ 1 reads q[:, _node_dof[n-1]]
        order = sorted(range(1, len(tree.parent)), key=lambda n: tree.level[n])  # stable: keeps tree order
        new = {0: 0, **{n: i + 1 for i, n in enumerate(order)}}
        self._levels: list[tuple[int, int]] = []  # (first, end) node of each level, in the sorted numbering
        for _, group in groupby(order, key=lambda n: tree.level[n]):
            a = self._levels[-1][1] if self._levels else 1
            self._levels.append((a, a + len(list(group))))
        first = [0] + [a for a, _ in self._levels]  # first node of level 0 (the root), 1, 2, ...
        dof_of = {jname[name]: k for k, name in enumerate(dof_names)}
        buf("_node_dof", [dof_of[n] for n in order], torch.long)
        buf("_parent", [new[tree.parent[n]] - first[tree.level[n] - 1] for n in order], torch.long)  # in its level
        buf("_ref", [tree.ref[n] for n in order])
        K = [skew(tree.axis[n]) for n in order]
        buf("_A0", [tree.C_R[n] for n in order])  # R_local = A0 + sin θ A1 + (1 − cos θ) A2 for a hinge
        buf("_A1", [tree.C_R[n] @ k for n, k in zip(order, K, strict=True)])
        buf("_A2", [tree.C_R[n] @ k @ k for n, k in zip(order, K, strict=True)])
        buf("_Ct", [tree.C_t[n] for n in order])
        buf("_Ca", [tree.C_R[n] @ tree.axis[n] for n in order])  # a slide's direction in the parent node's frame
        buf("_axis", [tree.axis[n] for n in order])
        buf("_hinge", [0.0 if tree.slide[n] else 1.0 for n in order])
        buf("_dof_node", [new[jname[n]] for n in dof_names], torch.long)  # each DoF's node (for jacobian)
        body_id = {}
        for name, pts in {"keypoints": keypoints, **(point_sets or {})}.items():
            nodes, offs = [], []
            for link, off in pts:
                b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link)
                if b < 0 or b not in tree.body_frame:
                    raise KeyError(link)
                body_id[link] = b
                node, R, t = tree.body_frame[b]
                nodes.append(new[node])
                offs.append(R @ np.asarray(off, dtype=np.float64) + t)
            buf(f"_{name}_nodes", nodes, torch.long)
            buf(f"_{name}_offsets", offs)
        for name, frames in (frame_sets or {}).items():
            nodes, rots, offs = [], [], []
            for link, rot, off in frames:
                b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link)
                if b < 0 or b not in tree.body_frame:
                    raise KeyError(link)
                node, R, t = tree.body_frame[b]
                nodes.append(new[node])
                rots.append(R @ np.asarray(rot, dtype=np.float64))
                offs.append(R @ np.asarray(off, dtype=np.float64) + t)
            buf(f"_{name}_frame_nodes", nodes, torch.long)
            buf(f"_{name}_frame_rot", np.reshape(rots, (-1, 3, 3)))
            buf(f"_{name}_frame_off", np.reshape(offs, (-1, 3)))
        kp_bodies = [body_id[link] for link, _ in keypoints]
        pairs = [(k, i) for i, n in enumerate(dof_names) for k, kb in enumerate(kp_bodies)
                 if _is_ancestor(model, int(model.jnt_bodyid[tree.joint[jname[n]]]), kb)]
        moves = np.zeros((len(keypoints), len(dof_names), 1))
        for k, j in pairs:
            moves[k, j] = 1.0
        buf("_moves", moves)  # [18, d, 1]: 1 where DoF j moves keypoint k

    @property
    def dof(self) -> int:
        return len(self.dof_names)

    def dof_moving(self, keypoints: Sequence[int]) -> torch.Tensor:
        """bool [d]: the DoF that move any of these keypoints (indices into the 18)."""
        return self._moves[list(keypoints), :, 0].any(0)

    def node_poses(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every joint node's pose in the root frame for ``q`` [B, d], batch last: (R [N, 3, 3, B], t [N, 3, B]);
        node 0 is the root frame itself. With the batch as the contiguous last dimension, each level's 3×3
        products are a few elementwise multiply-adds, several times faster than batched matmuls of tiny matrices."""
        th = q.transpose(0, 1)[self._node_dof] - self._ref[:, None]  # [N-1, B]
        h = self._hinge[:, None]
        s, c1 = (torch.sin(th) * h)[:, None, None], ((1 - torch.cos(th)) * h)[:, None, None]
        R_loc = self._A0[..., None] + s * self._A1[..., None] + c1 * self._A2[..., None]  # [N-1, 3, 3, B]
        t_loc = self._Ct[..., None] + self._Ca[..., None] * (th * (1 - h))[:, None]  # [N-1, 3, B]
        B = q.shape[0]
        Rs = [torch.eye(3, dtype=q.dtype, device=q.device)[None, :, :, None].expand(1, 3, 3, B)]
        ts = [q.new_zeros(1, 3, B)]
        for a, b in self._levels:  # nodes a..b-1 form one level; their parents are on the level before
            par = self._parent[a - 1:b - 1]
            Rp, tp = Rs[-1][par], ts[-1][par]
            Rs.append(_matmul(Rp, R_loc[a - 1:b - 1]))
            ts.append(_matvec(Rp, t_loc[a - 1:b - 1]) + tp)
        return torch.cat(Rs), torch.cat(ts)

    def _local_points(self, q: torch.Tensor, which: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(points [B, K, 3] in the root frame, and :meth:`node_poses`' R, t)."""
        R, t = self.node_poses(q)
        nodes = getattr(self, f"_{which}_nodes")
        offsets = getattr(self, f"_{which}_offsets")  # [K, 3]
        local = _matvec(R[nodes], offsets[..., None].expand(-1, -1, q.shape[0])) + t[nodes]  # [K, 3, B]
        return local.permute(2, 0, 1), R, t

    def points(self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor,
               which: str = "keypoints") -> torch.Tensor:
        """[..., N, 3] world positions of a point set for ``q`` [..., d] and root pose [..., 3] / rotation."""
        lead = q.shape[:-1]
        q2 = q.reshape(-1, q.shape[-1]).to(self._dtype)
        rot = as_matrix(root_rot.to(self._dtype)).reshape(-1, 3, 3)
        pos = root_pos.to(self._dtype).reshape(-1, 3)
        local, _, _ = self._local_points(q2, which)
        world = torch.einsum("bij,bnj->bni", rot, local) + pos[:, None, :]
        return world.reshape(*lead, -1, 3)

    def frames(self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor, which: str
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """World poses of a frame set (``frame_sets``) for ``q`` [B, d] and the root pose [B, 3] / rotation:
        (positions [B, K, 3], rotation matrices [B, K, 3, 3])."""
        q2 = q.reshape(-1, q.shape[-1]).to(self._dtype)
        rot = as_matrix(root_rot.to(self._dtype)).reshape(-1, 3, 3)
        pos = root_pos.to(self._dtype).reshape(-1, 3)
        R, t = self.node_poses(q2)
        nodes = getattr(self, f"_{which}_frame_nodes")
        B = q2.shape[0]
        Rn = R[nodes]  # [K, 3, 3, B]
        local_R = _matmul(Rn, getattr(self, f"_{which}_frame_rot")[..., None].expand(-1, -1, -1, B))
        local_t = _matvec(Rn, getattr(self, f"_{which}_frame_off")[..., None].expand(-1, -1, B)) + t[nodes]
        world_R = rot[:, None] @ local_R.permute(3, 0, 1, 2)  # [B, K, 3, 3]
        world_t = (rot[:, None] @ local_t.permute(2, 0, 1)[..., None])[..., 0] + pos[:, None, :]
        return world_t, world_R

    def forward(self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """The 18 keypoints [..., 18, 3] (m, world)."""
        return self.points(root_pos, root_rot, q, "keypoints")


def _matmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Batch-last 3×3 products: a, b [n, 3, 3, B] → a @ b per (n, B)."""
    return a[:, :, 0:1] * b[:, None, 0] + a[:, :, 1:2] * b[:, None, 1] + a[:, :, 2:3] * b[:, None, 2]


def _matvec(a: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Batch-last matrix-vector products: a [n, 3, 3, B], v [n, 3, B] → a v [n, 3, B]."""
    return a[:, :, 0] * v[:, None, 0] + a[:, :, 1] * v[:, None, 1] + a[:, :, 2] * v[:, None, 2]


def _is_ancestor(model: mujoco.MjModel, a: int, b: int) -> bool:
    """Whether body ``a`` is ``b`` or one of its ancestors."""
    while b > 0:
        if b == a:
            return True
        b = int(model.body_parentid[b])
    return a == b
