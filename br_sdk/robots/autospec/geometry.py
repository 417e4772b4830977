"""Geometry and tree helpers for the auto-spec: a compiled robot at its zero pose, seen as a kinematic tree.

Everything here is in the *canonical* frame: world Z up, the root body at the origin, rotated about Z by the
root orientation under study (identity until the robot's facing is known). Lengths in metres.
"""
from __future__ import annotations

from collections.abc import Callable
from functools import cached_property

import mujoco
import numpy as np

from br_sdk.core.geometry import rotation_vector

_DIRS = np.array([[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if (x, y, z) != (0, 0, 0)],
                 float)
_DIRS /= np.linalg.norm(_DIRS, axis=1, keepdims=True)
_CIRCLE = np.array([[np.cos(a), np.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)])
MAX_MESH_POINTS = 3000
IMMOBILE_RANGE = 0.01
"""A limited joint whose range is narrower than this (rad or m) cannot move: it is treated as fixed."""


def geom_local_points(model: mujoco.MjModel, g: int) -> np.ndarray:
    """[N, 3] surface sample of geom ``g`` in its own frame (mesh vertices, box corners, ...); empty for planes."""
    t = int(model.geom_type[g])
    s = model.geom_size[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_MESH:
        mid = model.geom_dataid[g]
        adr, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        v = np.asarray(model.mesh_vert[adr:adr + n], float)
        return v[:: max(1, n // MAX_MESH_POINTS)]
    if t == G.mjGEOM_BOX:
        return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * s
    if t == G.mjGEOM_SPHERE:
        return _DIRS * s[0]
    if t == G.mjGEOM_ELLIPSOID:
        return _DIRS * s
    if t in (G.mjGEOM_CAPSULE, G.mjGEOM_CYLINDER):
        r, h = s[0], s[1]
        pts = [_CIRCLE * r + [0, 0, z] for z in (-h, h)]
        if t == G.mjGEOM_CAPSULE:
            pts.append(np.array([[0, 0, -h - r], [0, 0, h + r]]))
        return np.concatenate(pts)
    return np.zeros((0, 3))


class ZeroPose:
    """A compiled model (free root joint first) posed at joint angles 0, root at the origin with ``root_quat``.

    Attributes (canonical frame, metres): ``xpos`` [nbody, 3], ``xmat`` [nbody, 3, 3], joint anchors ``anchor``
    [njnt, 3] and unit axes ``axis`` [njnt, 3].
    """

    def __init__(self, model: mujoco.MjModel, root_quat: np.ndarray | None = None) -> None:
        self.m = model
        self.d = mujoco.MjData(model)
        self.root_quat = np.array([1.0, 0, 0, 0]) if root_quat is None else np.asarray(root_quat, float)
        self.d.qpos[:] = 0.0
        self.d.qpos[3:7] = self.root_quat
        mujoco.mj_kinematics(model, self.d)
        self.xpos = self.d.xpos.copy()
        self.xmat = self.d.xmat.reshape(-1, 3, 3).copy()
        self.anchor = self.d.xanchor.copy()
        self.axis = self.d.xaxis.copy()
        self.parent = model.body_parentid.copy()
        self.children: list[list[int]] = [[] for _ in range(model.nbody)]
        for b in range(1, model.nbody):
            self.children[self.parent[b]].append(b)

    # ----------------------------------------------------------------------------------------------- names
    def body_name(self, b: int) -> str:
        return mujoco.mj_id2name(self.m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"

    def joint_name(self, j: int) -> str:
        return mujoco.mj_id2name(self.m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"

    def body_id(self, name: str) -> int:
        return mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, name)

    # ----------------------------------------------------------------------------------------------- joints
    def is_movable(self, j: int) -> bool:
        """A hinge or slide joint that can move (a limited range narrower than IMMOBILE_RANGE counts as fixed)."""
        m = self.m
        if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            return False
        lo, hi = m.jnt_range[j]
        return not (m.jnt_limited[j] and hi - lo < IMMOBILE_RANGE)

    def body_joints(self, b: int) -> list[int]:
        """Movable joints of body ``b`` (they move it relative to its parent)."""
        adr, n = self.m.body_jntadr[b], self.m.body_jntnum[b]
        return [j for j in range(adr, adr + n) if adr >= 0 and self.is_movable(j)]

    def limits(self, j: int) -> tuple[float, float]:
        if self.m.jnt_limited[j]:
            return float(self.m.jnt_range[j][0]), float(self.m.jnt_range[j][1])
        return -np.pi, np.pi

    # ------------------------------------------------------------------------------------------------- tree
    def path(self, b: int, top: int = 0) -> list[int]:
        """Bodies from ``top`` (exclusive) down to ``b`` (inclusive); ``top`` must be an ancestor (0 = world)."""
        out = []
        while b != top and b > 0:
            out.append(b)
            b = self.parent[b]
        return out[::-1]

    def ancestors(self, b: int) -> list[int]:
        """``b`` and its ancestors up to the world body (0), deepest first."""
        out = [b]
        while b > 0:
            b = self.parent[b]
            out.append(b)
        return out

    def lca(self, a: int, b: int) -> int:
        anc = set(self.ancestors(a))
        return next(x for x in self.ancestors(b) if x in anc)

    def subtree(self, b: int) -> list[int]:
        """``b`` and all its descendants."""
        return self._descendants(b, lambda c: True)

    def segment(self, b: int) -> list[int]:
        """``b`` and the descendants rigidly attached to it (no movable joint in between)."""
        return self._descendants(b, lambda c: not self.body_joints(c))

    def _descendants(self, b: int, follow: Callable[[int], bool]) -> list[int]:
        """``b`` and the descendants reached from it through the child bodies ``follow`` accepts (depth first)."""
        out, stack = [], [b]
        while stack:
            x = stack.pop()
            out.append(x)
            stack += [c for c in self.children[x] if follow(c)]
        return out

    def segment_head(self, b: int) -> int:
        """The body that moves ``b``: walk up while the body has no movable joint (stops below the world)."""
        while self.parent[b] > 0 and not self.body_joints(b):
            b = self.parent[b]
        return b

    def movable_count(self, bodies: list[int]) -> int:
        return sum(len(self.body_joints(b)) for b in bodies)

    def path_length(self, top: int, b: int) -> float:
        """Sum of body-origin distances along the path ``top`` → ``b`` (m)."""
        chain = [top, *self.path(b, top)]
        return float(sum(np.linalg.norm(self.xpos[chain[i + 1]] - self.xpos[chain[i]]) for i in range(len(chain) - 1)))

    def leaves(self) -> list[int]:
        return [b for b in range(1, self.m.nbody) if not self.children[b]]

    # --------------------------------------------------------------------------------------------- geometry
    @cached_property
    def _geom_world(self) -> list[np.ndarray]:
        m, d = self.m, self.d
        out = []
        for g in range(m.ngeom):
            loc = geom_local_points(m, g)
            out.append(d.geom_xpos[g] + loc @ d.geom_xmat[g].reshape(3, 3).T if len(loc) else loc)
        return out

    def geom_points(self, g: int) -> np.ndarray:
        """[N, 3] canonical-frame surface sample of geom ``g``."""
        return self._geom_world[g]

    def is_collision(self, g: int) -> bool:
        return bool(self.m.geom_contype[g] or self.m.geom_conaffinity[g])

    def points(self, bodies: list[int] | int, kind: str = "any") -> np.ndarray:
        """[N, 3] geometry points of ``bodies``; ``kind`` ``collision``, ``visual`` or ``any``.

        ``collision`` falls back to every geom when the bodies have no collision geometry.
        """
        bodies = [bodies] if isinstance(bodies, int | np.integer) else list(bodies)
        sel = set(bodies)
        flat = (int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_HFIELD))
        geoms = [g for g in range(self.m.ngeom)
                 if self.m.geom_bodyid[g] in sel and int(self.m.geom_type[g]) not in flat]
        if kind == "collision" and any(self.is_collision(g) for g in geoms):
            geoms = [g for g in geoms if self.is_collision(g)]
        elif kind == "visual" and any(not self.is_collision(g) for g in geoms):
            geoms = [g for g in geoms if not self.is_collision(g)]
        pts = [self._geom_world[g] for g in geoms]
        return np.concatenate(pts) if pts else np.zeros((0, 3))

    def has_collision(self, bodies: list[int]) -> bool:
        sel = set(bodies)
        return any(self.m.geom_bodyid[g] in sel and self.is_collision(g) for g in range(self.m.ngeom))

    def all_points(self) -> np.ndarray:
        return self.points(list(range(1, self.m.nbody)))

    def to_local(self, b: int, p: np.ndarray) -> np.ndarray:
        """Canonical-frame point ``p`` [3] as an offset [3] in body ``b``'s frame."""
        return self.xmat[b].T @ (np.asarray(p, float) - self.xpos[b])


def closest_point_on_line(p1: np.ndarray, a1: np.ndarray, p2: np.ndarray, a2: np.ndarray) -> np.ndarray:
    """The point on line (p1, a1) closest to line (p2, a2); ``p1`` when the lines are parallel."""
    w = p1 - p2
    b = a1 @ a2
    den = 1.0 - b * b
    if den < 1e-6:
        return p1.copy()
    s = (b * (a2 @ w) - (a1 @ w)) / den
    return p1 + s * a1


def yaw_quat(angle: float) -> np.ndarray:
    """[4] wxyz quaternion of a rotation by ``angle`` (rad) about +Z."""
    return np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])


def rotvec_error(r0: np.ndarray, r: np.ndarray) -> np.ndarray:
    """[3] rotation vector (rad) of ``r0ᵀ r`` (3×3 matrices)."""
    return rotation_vector(r0.T @ r)
