"""Collisions of a robot's own geometry in a kinematic motion: geoms in the ground, limbs in each other.

MuJoCo's own collision detection (``mj_kinematics`` + ``mj_collision``) on the robot's collision geoms, frame by
frame, with ``qpos = [root_pos, root_quat, dof_pos]``:

- **ground**: a contact of a robot geom with the ground plane (world body); its depth is ``−dist`` (m);
- **self**: a contact between two robot bodies that MuJoCo does not filter (not parent and child, compatible
  ``contype``/``conaffinity``), *except* body pairs that already interpenetrate at the nominal standing pose
  (:func:`nominal_self_contacts`): that overlap is a property of the description (e.g. Atlas' pelvis mesh inside its
  torso mesh), present in every pose, and no motion can remove it; nor body pairs with only geometry-less links
  between them (:func:`adjacent_pairs`: a pelvis and a thigh joined through a hip-roll link meet at the joint).
  Those pairs are excluded and listed, so a report can name them.

:class:`CollisionChecker` holds the model with those exclusions; :func:`collision_checker` caches one per
embodiment. Used by ``br-sdk playback``'s checks (:mod:`br_sdk.evaluation.playback`) and by the clearance stage
that removes collisions from retargeted motions (:mod:`br_sdk.retargeting.clearance`).
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import mujoco
import numba as nb
import numpy as np
import torch
from scipy.spatial import ConvexHull, QhullError

from br_sdk.core.rotations import wxyz_to_matrix
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.kinematics import KeypointFK

PENETRATION_TOL = 0.01
"""m: geoms interpenetrating (with the ground or each other) by more than this are reported."""

NOMINAL_OVERLAP = 0.001
"""m: body pairs interpenetrating deeper than this at the nominal pose are the description's own overlap (pairs that
merely touch there, like a hand resting on a thigh, stay checked)."""

NEAR_MARGIN = 0.005
"""m: the checking model reports pairs closer than this too (``geom_margin``), so that a correction can keep a
separated pair separated; depths count only interpenetration."""

FK_BATCH_FROM = 32
"""Frames from which :class:`CollisionChecker` computes geom poses by batched FK rather than frame by frame."""

_CHECKERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def nominal_self_contacts(emb: Embodiment) -> list[tuple[str, str]]:
    """Pairs of the robot's bodies (names, sorted) whose collision geoms interpenetrate by more than
    :data:`NOMINAL_OVERLAP` at the nominal standing pose: a property of the description, not of a motion."""
    m = emb.model
    d = emb.nominal_data(m, forward=True)
    pairs = set()
    for c in d.contact[:d.ncon]:
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        if b1 and b2 and c.dist < -NOMINAL_OVERLAP:
            pairs.add(tuple(sorted(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in (b1, b2))))
    return sorted(pairs)


def adjacent_pairs(emb: Embodiment) -> list[tuple[str, str]]:
    """Body pairs (names, sorted) that are adjacent once bodies without collision geometry are skipped: a body and
    its nearest ancestor that has collision geometry, when that is not its parent (MuJoCo filters parent and child
    itself). Between them sit only geometry-less links (e.g. a hip-roll link between the pelvis and the thigh), so
    their geoms meet at the joint by construction."""
    m = emb.model
    has_geom = np.zeros(m.nbody, bool)
    for g in range(m.ngeom):
        if m.geom_contype[g] or m.geom_conaffinity[g]:
            has_geom[m.geom_bodyid[g]] = True
    name = lambda b: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)  # noqa: E731
    pairs = set()
    for b in range(1, m.nbody):
        if not has_geom[b]:
            continue
        a = int(m.body_parentid[b])
        while a > 0 and not has_geom[a]:
            a = int(m.body_parentid[a])
        if a > 0 and a != m.body_parentid[b]:
            pairs.add(tuple(sorted((name(a), name(b)))))
    return sorted(pairs)


@dataclass(frozen=True)
class Contacts:
    """Contacts at one pose: geom ids [n] (``geom1``, ``geom2``), depth [n] (m, > 0 = interpenetrating), point
    [n, 3] (world, m) and normal [n, 3] (unit, from ``geom1`` towards ``geom2``)."""

    geom1: np.ndarray
    geom2: np.ndarray
    depth: np.ndarray
    pos: np.ndarray
    normal: np.ndarray

    def __len__(self) -> int:
        return len(self.depth)


class CollisionChecker:
    """Collision checks of an embodiment's motions, vectorised over frames where that is exact.

    - **Ground** (:meth:`depths`): each robot collision geom's lowest point, from its world pose (batched FK,
      float32: 0.1 µm at a metre) and its shape: sphere, capsule, cylinder, box and ellipsoid in closed form, a mesh
      as the lowest vertex of its convex hull (MuJoCo collides a mesh as its hull); only on the frames where the
      geom's bounding sphere (``geom_rbound``) reaches below the floor. Other geom types fall back to the bounding
      sphere (conservative).
    - **Self** (:meth:`depths`): MuJoCo's ``mj_collision`` on a checking model without the floor, on the frames
      where the bounding capsules (:func:`bounding_capsule`) of at least one candidate pair overlap (a pair MuJoCo
      would test: different weld bodies, not parent and child, compatible ``contype``/``conaffinity``, not
      excluded).

    Attributes:
        model: the checking model: the embodiment's, recompiled with ``<exclude>`` for :attr:`excluded` and the
            floor's collisions off (``geom_margin`` 0: interpenetration only, what :meth:`depths` counts).
        near_model: the same with ``geom_margin`` :data:`NEAR_MARGIN` and the floor's collisions on, for
            :meth:`near_contacts` (twice the cost of a check, so only where a correction needs the pairs that are
            close).
        excluded: the body-name pairs of :func:`nominal_self_contacts` and :func:`adjacent_pairs`.
        geoms: [G] ids of the robot's collision geoms (the columns of :meth:`check`'s ground depths).
    """

    def __init__(self, emb: Embodiment) -> None:
        self.excluded = sorted(set(nominal_self_contacts(emb)) | set(adjacent_pairs(emb)))
        ms = emb.mjspec.copy()
        for a, b in self.excluded:
            ex = ms.add_exclude()
            ex.bodyname1, ex.bodyname2 = a, b
        self.model = m = ms.compile()
        world = m.geom_bodyid == 0
        m.geom_contype[world] = 0
        m.geom_conaffinity[world] = 0
        m.geom_margin[:] = 0.0
        self.data = mujoco.MjData(m)
        self.near_model = ms.compile()
        self.near_model.geom_margin[:] = NEAR_MARGIN
        self.near_data = mujoco.MjData(self.near_model)
        self._body_names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m.nbody)]
        self.geoms = g = np.flatnonzero(~world & ((m.geom_contype != 0) | (m.geom_conaffinity != 0)))
        frames = [(self._body_names[m.geom_bodyid[i]], wxyz_to_matrix(m.geom_quat[i]), m.geom_pos[i]) for i in g]
        self._fk = KeypointFK(m, emb.root_body, emb.joint_names, emb.keypoint_points(), dtype=torch.float32,
                              frame_sets={"geoms": frames})
        self._rbound = m.geom_rbound[g].copy()
        self._hulls = {k: _hull(m, int(m.geom_dataid[i])) for k, i in enumerate(g)
                       if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_MESH}
        self._pairs = _candidate_pairs(m, g, self.excluded)
        caps = [bounding_capsule(m, int(i), self._hulls.get(k)) for k, i in enumerate(g)]
        self._cap_a, self._cap_b = (np.array([c[n] for c in caps], np.float64).reshape(-1, 3) for n in (0, 1))
        self._cap_r = np.array([c[2] for c in caps], np.float64)

    def _poses(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions [T, G, 3] and rotations [T, G, 3, 3] of the robot's collision geoms: MuJoCo's own
        ``mj_kinematics`` for a few frames (a stream's one), the batched FK for more (its per-call cost is that of
        ~:data:`FK_BATCH_FROM` MuJoCo calls)."""
        if len(qpos) < FK_BATCH_FROM:
            d, g = self.data, self.geoms
            pos, rot = np.empty((len(qpos), len(g), 3)), np.empty((len(qpos), len(g), 3, 3))
            for t, qp in enumerate(qpos):
                d.qpos[:] = qp
                mujoco.mj_kinematics(self.model, d)
                pos[t], rot[t] = d.geom_xpos[g], d.geom_xmat[g].reshape(-1, 3, 3)
            return pos, rot
        q = torch.as_tensor(qpos, dtype=torch.float32)
        with torch.no_grad():
            pos, rot = self._fk.frames(q[:, :3], q[:, 3:7], q[:, 7:], "geoms")
        return pos.numpy().astype(np.float64), rot.numpy().astype(np.float64)

    def _lowest(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """[T, G] height (m) of each collision geom's lowest point (+inf where its bounding sphere stays above
        z = 0)."""
        m = self.model
        reach = pos[..., 2] - self._rbound  # [T, G]
        lowest = np.full(reach.shape, np.inf)
        for k in np.flatnonzero((reach < 0).any(0)):
            rows = reach[:, k] < 0
            z, r3, size = pos[rows, k, 2], rot[rows, k, 2, :], m.geom_size[self.geoms[k]]
            kind = m.geom_type[self.geoms[k]]
            if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
                low = z - size[0]
            elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
                low = z - np.abs(r3[:, 2]) * size[1] - size[0]
            elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
                low = z - np.abs(r3[:, 2]) * size[1] - size[0] * np.sqrt(np.clip(1 - r3[:, 2] ** 2, 0, None))
            elif kind == mujoco.mjtGeom.mjGEOM_BOX:
                low = z - np.abs(r3) @ size
            elif kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
                low = z - np.linalg.norm(r3 * size, axis=1)
            elif k in self._hulls:
                low = z + (r3 @ self._hulls[k].T).min(1)
            else:
                low = reach[rows, k]
            lowest[rows, k] = low
        return lowest

    @staticmethod
    def _collide(m: mujoco.MjModel, d: mujoco.MjData, qpos: np.ndarray) -> None:
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)

    def geom_frames(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the collision geoms sit in the FK's node frames: (node [G] of :attr:`fk`, rotation [G, 3, 3],
        offset [G, 3] m), for a caller that computes geom poses with its own FK of the same tree
        (:meth:`check`'s ``poses``)."""
        fk = self._fk
        return (fk._geoms_frame_nodes.numpy().copy(), fk._geoms_frame_rot.double().numpy().copy(),
                fk._geoms_frame_off.double().numpy().copy())

    @property
    def fk(self) -> KeypointFK:
        """The checking model's :class:`KeypointFK` (float32, frame set ``"geoms"``)."""
        return self._fk

    def depths(self, qpos: np.ndarray, poses: tuple[np.ndarray, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray, dict[tuple[str, str], int]]:
        """Per frame, the deepest ground penetration and the deepest self-interpenetration.

        Args:
            qpos: [T, 7 + d] MuJoCo qpos per frame.
            poses: the geoms' world positions [T, G, 3] (m) and rotations [T, G, 3, 3] at ``qpos`` when the caller
                has them (:meth:`geom_frames`); None = computed here.

        Returns:
            ``(ground [T], self [T], pairs)``: depths in m (0 where nothing touches), and for each body pair (names,
            sorted) the number of frames it interpenetrates by more than :data:`PENETRATION_TOL`.
        """
        by_geom, selfpen, pairs = self.check(qpos, poses)
        return by_geom.max(1, initial=0.0), selfpen, pairs

    def check(self, qpos: np.ndarray, poses: tuple[np.ndarray, np.ndarray] | None = None, *, name_pairs: bool = True
              ) -> tuple[np.ndarray, np.ndarray, dict[tuple[str, str], int]]:
        """:meth:`depths` with the ground per geom (:attr:`geoms`): ``(ground [T, G], self [T], pairs)`` from one
        pass of geom poses (``poses``, as in :meth:`depths`). ``name_pairs`` False: ``pairs`` is left empty (a caller
        that needs only the depths skips naming each frame's pairs)."""
        m, d = self.model, self.data
        qpos = np.asarray(qpos, np.float64).reshape(-1, m.nq)
        pos, rot = self._poses(qpos) if poses is None else poses
        ground = np.maximum(-self._lowest(pos, rot), 0.0)
        selfpen = np.zeros(len(qpos))
        pairs: dict[tuple[str, str], int] = {}
        for t in self.candidate_frames(pos, rot):
            self._collide(m, d, qpos[t])
            self._count(t, selfpen, pairs if name_pairs else None)
        return ground, selfpen, pairs

    def _count(self, t: int, selfpen: np.ndarray, pairs: dict[tuple[str, str], int] | None) -> None:
        """Frame t's deepest self-interpenetration and (unless ``pairs`` is None) its body pairs deeper than
        :data:`PENETRATION_TOL`, from the contacts :attr:`data` holds."""
        m, d = self.model, self.data
        if d.ncon:
            dist = d.contact.dist[:d.ncon]
            selfpen[t] = max(0.0, -float(dist.min()))
            if pairs is None:
                return
            b1 = m.geom_bodyid[d.contact.geom1[:d.ncon]]
            b2 = m.geom_bodyid[d.contact.geom2[:d.ncon]]
            seen = {tuple(sorted((self._body_names[b1[c]], self._body_names[b2[c]])))
                    for c in np.flatnonzero(dist < -PENETRATION_TOL)}
            for key in seen:
                pairs[key] = pairs.get(key, 0) + 1

    def candidate_frames(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """Indices of the frames where the bounding capsules (:func:`bounding_capsule`) of some candidate pair
        overlap (the only frames where MuJoCo can find a self-contact), from the geom poses ``pos`` [T, G, 3] (m)
        and rotations ``rot`` [T, G, 3, 3]; one compiled pass that stops at a frame's first overlapping pair."""
        if not len(self._pairs):
            return np.zeros(0, np.int64)
        hit = _capsules_overlap(np.ascontiguousarray(pos, np.float64), np.ascontiguousarray(rot, np.float64),
                                self._cap_a, self._cap_b, self._cap_r, self._pairs)
        return np.flatnonzero(hit)

    def near_contacts(self, qpos: np.ndarray) -> Contacts:
        """Every contact of the robot with itself or the floor closer than :data:`NEAR_MARGIN` (depth ≥
        −NEAR_MARGIN; floor contacts have ``geom1`` or ``geom2`` on the world body) at one ``qpos`` [7 + d];
        :attr:`near_data` is left at that pose (``mj_kinematics`` done), for Jacobians."""
        d = self.near_data
        self._collide(self.near_model, d, qpos)
        n, c = d.ncon, d.contact
        return Contacts(c.geom1[:n].copy(), c.geom2[:n].copy(), -c.dist[:n], c.pos[:n].copy(),
                        c.frame[:n, :3].copy())


def _hull(m: mujoco.MjModel, mesh: int) -> np.ndarray:
    """[n, 3] vertices (geom frame) of a mesh's convex hull."""
    v = np.asarray(m.mesh_vert[m.mesh_vertadr[mesh]:m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]], np.float64)
    try:
        return v[ConvexHull(v).vertices]
    except QhullError:  # flat or degenerate: every vertex
        return v


def _segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distances (m) [...] between the segments p1–q1 and p2–q2 (end points [..., 3]): the closest points'
    parameters of the infinite lines, clamped to the segments in the standard order."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.maximum((d1 * d1).sum(-1), 1e-18)
    e = np.maximum((d2 * d2).sum(-1), 1e-18)
    b, c, f = (d1 * d2).sum(-1), (d1 * r).sum(-1), (d2 * r).sum(-1)
    den = a * e - b * b
    s = np.where(den > 1e-18, np.clip((b * f - c * e) / np.maximum(den, 1e-18), 0, 1), 0.0)
    u = (b * s + f) / e
    s = np.where(u < 0, np.clip(-c / a, 0, 1), np.where(u > 1, np.clip((b - c) / a, 0, 1), s))
    u = np.clip(u, 0, 1)
    return np.linalg.norm(p1 + s[..., None] * d1 - p2 - u[..., None] * d2, axis=-1)


def bounding_capsule(m: mujoco.MjModel, geom: int, hull: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule that contains collision geom ``geom`` (as MuJoCo collides it): its segment's ends [3], [3] (m,
    geom frame) and radius (m). Sphere, capsule and cylinder: their own axis and radius; box and ellipsoid: the
    longest axis, with the other two half-sizes' norm (box) or the larger of them (ellipsoid) as the radius; mesh:
    the principal axis of its convex hull's vertices ``hull`` [n, 3], spanning their projections, with the largest
    vertex distance as the radius (the capsule is convex, so holding the vertices it holds the hull); any other
    type: the bounding sphere (``geom_rbound``)."""
    kind, size = m.geom_type[geom], np.asarray(m.geom_size[geom], np.float64)
    zero = np.zeros(3)
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return zero, zero, float(size[0])
    if kind in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
        return np.array([0.0, 0.0, -size[1]]), np.array([0.0, 0.0, size[1]]), float(size[0])
    if kind in (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
        k = int(np.argmax(size))
        rest = np.delete(size, k)
        axis = np.zeros(3)
        axis[k] = size[k]
        r = float(np.linalg.norm(rest) if kind == mujoco.mjtGeom.mjGEOM_BOX else rest.max())
        return -axis, axis, r
    if kind == mujoco.mjtGeom.mjGEOM_MESH and hull is not None and len(hull) > 1:
        c = hull.mean(0)
        u = np.linalg.svd(hull - c, full_matrices=False)[2][0]
        s = (hull - c) @ u
        a, b = c + s.min() * u, c + s.max() * u
        r = float(_segment_distance(np.repeat(a[None], len(hull), 0), np.repeat(b[None], len(hull), 0),
                                    hull, hull).max())
        return a, b, r
    return zero, zero, float(m.geom_rbound[geom])


@nb.njit(cache=True, error_model="numpy")
def _capsules_overlap(pos: np.ndarray, rot: np.ndarray, cap_a: np.ndarray, cap_b: np.ndarray, cap_r: np.ndarray,
                      pairs: np.ndarray) -> np.ndarray:
    """bool [T]: some pair's capsules overlap on the frame (segment distance < the radii's sum). pos [T, G, 3],
    rot [T, G, 3, 3] the geoms' world poses; cap_a, cap_b [G, 3] segment ends (geom frames), cap_r [G];
    pairs [P, 2] geom indices."""
    T, G = pos.shape[0], pos.shape[1]
    wa, wb = np.empty((G, 3)), np.empty((G, 3))
    out = np.zeros(T, np.bool_)
    last = -1
    for t in range(T):
        for g in range(G):
            for i in range(3):
                wa[g, i] = pos[t, g, i] + rot[t, g, i, 0] * cap_a[g, 0] + rot[t, g, i, 1] * cap_a[g, 1] \
                    + rot[t, g, i, 2] * cap_a[g, 2]
                wb[g, i] = pos[t, g, i] + rot[t, g, i, 0] * cap_b[g, 0] + rot[t, g, i, 1] * cap_b[g, 1] \
                    + rot[t, g, i, 2] * cap_b[g, 2]
        if last >= 0 and _pair_overlaps(wa, wb, cap_r, pairs[last]):  # motion is coherent: last frame's pair first
            out[t] = True
            continue
        for p in range(pairs.shape[0]):
            if p != last and _pair_overlaps(wa, wb, cap_r, pairs[p]):
                out[t] = True
                last = p
                break
    return out


@nb.njit(cache=True, error_model="numpy")
def _pair_overlaps(wa: np.ndarray, wb: np.ndarray, cap_r: np.ndarray, pair: np.ndarray) -> bool:
    """Whether the capsules of geoms ``pair`` [2] (segment ends wa, wb [G, 3], radii cap_r [G]) overlap."""
    i, j = pair[0], pair[1]
    reach = cap_r[i] + cap_r[j]
    return _segment_distance2(wa[i], wb[i], wa[j], wb[j]) < reach * reach


@nb.njit(cache=True, error_model="numpy")
def _segment_distance2(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> float:
    """Squared distance (m²) between segments p1–q1 and p2–q2 ([3] each): :func:`_segment_distance`'s clamping,
    in scalars (no temporaries)."""
    d1x, d1y, d1z = q1[0] - p1[0], q1[1] - p1[1], q1[2] - p1[2]
    d2x, d2y, d2z = q2[0] - p2[0], q2[1] - p2[1], q2[2] - p2[2]
    rx, ry, rz = p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2]
    a = max(d1x * d1x + d1y * d1y + d1z * d1z, 1e-18)
    e = max(d2x * d2x + d2y * d2y + d2z * d2z, 1e-18)
    b = d1x * d2x + d1y * d2y + d1z * d2z
    c = d1x * rx + d1y * ry + d1z * rz
    f = d2x * rx + d2y * ry + d2z * rz
    den = a * e - b * b
    s = min(max((b * f - c * e) / den, 0.0), 1.0) if den > 1e-18 else 0.0
    u = (b * s + f) / e
    if u < 0:
        s, u = min(max(-c / a, 0.0), 1.0), 0.0
    elif u > 1:
        s, u = min(max((b - c) / a, 0.0), 1.0), 1.0
    gx, gy, gz = rx + s * d1x - u * d2x, ry + s * d1y - u * d2y, rz + s * d1z - u * d2z
    return gx * gx + gy * gy + gz * gz


def _candidate_pairs(m: mujoco.MjModel, geoms: np.ndarray, excluded: list[tuple[str, str]]) -> np.ndarray:
    """[P, 2] index pairs into ``geoms`` that MuJoCo's collision filter lets through (a superset is harmless)."""
    ex = {tuple(sorted((mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, a),
                        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b)))) for a, b in excluded}
    weld = m.body_weldid
    parent_filter = not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    out = []
    for a in range(len(geoms)):
        for b in range(a + 1, len(geoms)):
            g1, g2 = geoms[a], geoms[b]
            b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
            w1, w2 = weld[b1], weld[b2]
            if w1 == w2 or tuple(sorted((b1, b2))) in ex:
                continue
            if parent_filter and (w1 == weld[m.body_parentid[w2]] or w2 == weld[m.body_parentid[w1]]):
                continue
            if not (m.geom_contype[g1] & m.geom_conaffinity[g2] or m.geom_contype[g2] & m.geom_conaffinity[g1]):
                continue
            out.append((a, b))
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def collision_checker(emb: Embodiment) -> CollisionChecker:
    """The embodiment's :class:`CollisionChecker` (built once per embodiment)."""
    if emb not in _CHECKERS:
        _CHECKERS[emb] = CollisionChecker(emb)
    return _CHECKERS[emb]


GROUND_DIRECTIONS = np.array([(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)
                              if (x, y, z) != (0, 0, 0)], np.float64)
"""The 26 directions (geom frame) whose extreme hull vertices stand for a mesh in :func:`contact_proxies`' ground
points (the lowest point of a convex hull is always one of its vertices; these cover every orientation coarsely)."""

SOLE_AXIS = 0.1
"""m: the second point of a sole's normal axis in :func:`contact_proxies` (the sole centre and this far along the
sole plane's normal, in the foot link's frame)."""


@dataclass(frozen=True)
class ContactProxies:
    """Points fixed to a robot's links whose FK gives, differentiably, what the clearance stage checks and what the
    planted-feet stage holds, for training terms (:func:`br_sdk.nets.losses.contact_losses`).

    Attributes:
        points: [(link, offset m)], K points in link frames: one FK point set.
        ground: int [G, V] rows of ``points`` per collision geom (padded by repeating a row): the geom's lowest
            point is their lowest minus ``ground_radius`` [G] (m).
        capsules: int [G, 2] rows of ``points``: each geom's fitted capsule segment; ``capsule_radius`` [G] (m).
        pairs: int [P, 2] geom indices (into G) of the pairs the clearance stage checks, less those whose fitted
            capsules already overlap at the nominal pose (a property of the fit, not of a motion).
        sole_axis: int [2, 2] rows (left, right foot): the sole centre and :data:`SOLE_AXIS` along its normal.
        soles: int [2, C] rows: each foot's contact points (the spec's sole corners).
    """

    points: list[tuple[str, tuple[float, float, float]]]
    ground: np.ndarray
    ground_radius: np.ndarray
    capsules: np.ndarray
    capsule_radius: np.ndarray
    pairs: np.ndarray
    sole_axis: np.ndarray
    soles: np.ndarray


def _fitted_capsule(v: np.ndarray) -> tuple[np.ndarray, float]:
    """A capsule fitted (not bounding) to points v [n, 3] on a shape's surface: the principal axis, the median
    distance from it as the radius, the segment over the axial extent less the radius at each end."""
    centre = v.mean(0)
    axis = np.linalg.svd(v - centre, full_matrices=False)[2][0]
    a = (v - centre) @ axis
    radius = float(np.median(np.sqrt(np.maximum(((v - centre) ** 2).sum(1) - a ** 2, 0.0))))
    lo, hi = a.min() + radius, a.max() - radius
    if lo > hi:
        lo = hi = 0.5 * (lo + hi)
    return np.stack([centre + lo * axis, centre + hi * axis]), radius


def contact_proxies(emb: Embodiment) -> ContactProxies:
    """The :class:`ContactProxies` of an embodiment (its :class:`CollisionChecker`'s geoms and pairs, the spec's
    soles). Ground points per geom type: a sphere's centre (its radius apart), a capsule's segment ends, a
    cylinder's two rims (8 points each), a box's corners, a mesh's hull vertices extreme along
    :data:`GROUND_DIRECTIONS`, an ellipsoid's six axis ends, other types the centre and the bounding radius."""
    checker = collision_checker(emb)
    m = checker.model
    points: list[tuple[str, tuple[float, float, float]]] = []
    ground, ground_r, caps, cap_r = [], [], [], []
    for k, g in enumerate(checker.geoms):
        body = int(m.geom_bodyid[g])
        low, r = _ground_points(checker, k, g)
        ground.append(_add_points(m, points, body, np.asarray(low, np.float64), g))
        ground_r.append(r)
        seg, radius = _geom_capsule(checker, k, g, low)
        caps.append(_add_points(m, points, body, seg, g))
        cap_r.append(radius)
    width = max(len(rows) for rows in ground)
    ground_idx = np.array([rows + [rows[0]] * (width - len(rows)) for rows in ground], np.int64)
    caps_idx = np.array(caps, np.int64)
    d = emb.nominal_data(m)
    keep = _separated_pairs(checker, d, points, caps_idx, cap_r)
    axis_rows, sole_rows = _sole_rows(emb, m, d, points)
    return ContactProxies(points, ground_idx, np.array(ground_r), caps_idx, np.array(cap_r),
                          np.array(keep, np.int64).reshape(-1, 2), np.array(axis_rows, np.int64),
                          np.array(sole_rows, np.int64))


def _add_points(m: mujoco.MjModel, points: list[tuple[str, tuple[float, float, float]]], body: int,
                local: np.ndarray, geom: int | None = None) -> list[int]:
    """Append points ``local`` [n, 3] (m, in geom ``geom``'s frame, or body ``body``'s) to ``points`` as (link,
    offset in the body frame); returns their rows."""
    if geom is not None:
        local = local @ wxyz_to_matrix(m.geom_quat[geom]).T + m.geom_pos[geom]
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body)
    rows = list(range(len(points), len(points) + len(local)))
    points.extend((name, tuple(float(c) for c in p)) for p in local)
    return rows


def _ground_points(checker: CollisionChecker, k: int, g: int) -> tuple[np.ndarray, float]:
    """The ground points [n, 3] (m, geom frame) of the checker's ``k``-th geom (model geom ``g``) and the radius
    (m) its lowest point lies below the lowest of them (see :func:`contact_proxies`)."""
    m = checker.model
    kind, size = m.geom_type[g], m.geom_size[g]
    r = 0.0
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        low, r = np.zeros((1, 3)), float(size[0])
    elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        low, r = np.array([[0, 0, -size[1]], [0, 0, size[1]]]), float(size[0])
    elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        ring = np.linspace(0, 2 * np.pi, 8, endpoint=False)
        rim = np.c_[size[0] * np.cos(ring), size[0] * np.sin(ring), np.zeros(8)]
        up = np.array([0.0, 0.0, size[1]])
        low = np.r_[rim - up, rim + up]
    elif kind == mujoco.mjtGeom.mjGEOM_BOX:
        low = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size
    elif kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        low = np.r_[np.diag(size), -np.diag(size)]
    elif k in checker._hulls:
        hull = checker._hulls[k]
        low = hull[np.unique((hull @ GROUND_DIRECTIONS.T).argmax(0))]
    else:
        low, r = np.zeros((1, 3)), float(m.geom_rbound[g])
    return low, r


def _geom_capsule(checker: CollisionChecker, k: int, g: int, low: np.ndarray) -> tuple[np.ndarray, float]:
    """The capsule of the checker's ``k``-th geom (model geom ``g``): segment ends [2, 3] (m, geom frame) and radius
    (m). Spheres, capsules and cylinders: their own axis and radius; boxes and meshes: one fitted to their corners
    ``low`` or hull; others: the centre and the bounding radius."""
    m = checker.model
    kind, size = m.geom_type[g], m.geom_size[g]
    if kind in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
        half = 0.0 if kind == mujoco.mjtGeom.mjGEOM_SPHERE else float(size[1])
        return np.array([[0.0, 0.0, -half], [0.0, 0.0, half]]), float(size[0])
    if kind == mujoco.mjtGeom.mjGEOM_BOX or k in checker._hulls:
        return _fitted_capsule(np.asarray(checker._hulls.get(k, low)))
    return np.zeros((2, 3)), float(m.geom_rbound[g])


def _separated_pairs(checker: CollisionChecker, d: mujoco.MjData, points: list[tuple[str, tuple[float, float, float]]],
                     caps_idx: np.ndarray, cap_r: list[float]) -> np.ndarray:
    """The checker's pairs [P, 2] (geom indices) less those whose fitted capsules (rows ``caps_idx`` [G, 2] of
    ``points``, radii ``cap_r`` [G] m) overlap at the pose of ``d`` (the nominal pose, kinematics done)."""
    m = checker.model
    world = np.array([d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)]
                      + d.xmat[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)].reshape(3, 3) @ off
                      for link, off in points])
    i, j = checker._pairs.T
    gap = _segment_distance(world[caps_idx[i, 0]], world[caps_idx[i, 1]], world[caps_idx[j, 0]],
                            world[caps_idx[j, 1]]) - np.take(cap_r, i) - np.take(cap_r, j)
    return checker._pairs[gap > 0]


def _sole_rows(emb: Embodiment, m: mujoco.MjModel, d: mujoco.MjData,
               points: list[tuple[str, tuple[float, float, float]]]) -> tuple[list[list[int]], list[list[int]]]:
    """Per foot (left, right), rows appended to ``points``: the sole centre and :data:`SOLE_AXIS` m along the
    normal of the spec's contact points' plane (up at the pose of ``d``), and the contact points themselves."""
    counts = emb.sole_counts
    spec_points = emb.sole_points()
    axis_rows, sole_rows = [], []
    for a, b in ((0, counts[0]), (counts[0], counts[0] + counts[1])):
        link = spec_points[a][0]
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)
        pts = np.array([off for _, off in spec_points[a:b]], np.float64)
        centre = pts.mean(0)
        n = np.linalg.svd(pts - centre)[2][2]
        if (d.xmat[body].reshape(3, 3) @ n)[2] < 0:
            n = -n
        axis_rows.append(_add_points(m, points, body, np.stack([centre, centre + SOLE_AXIS * n])))
        sole_rows.append(_add_points(m, points, body, pts))
    return axis_rows, sole_rows
