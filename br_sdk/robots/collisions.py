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
import numpy as np

from br_sdk.robots.embodiment import Embodiment

PENETRATION_TOL = 0.01
"""m: geoms interpenetrating (with the ground or each other) by more than this are reported."""

NOMINAL_OVERLAP = 0.001
"""m: body pairs interpenetrating deeper than this at the nominal pose are the description's own overlap (pairs that
merely touch there, like a hand resting on a thigh, stay checked)."""

NEAR_MARGIN = 0.005
"""m: the checking model reports pairs closer than this too (``geom_margin``), so that a correction can keep a
separated pair separated; depths count only interpenetration."""

_CHECKERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def nominal_self_contacts(emb: Embodiment) -> list[tuple[str, str]]:
    """Pairs of the robot's bodies (names, sorted) whose collision geoms interpenetrate by more than
    :data:`NOMINAL_OVERLAP` at the nominal standing pose: a property of the description, not of a motion."""
    m = emb.model
    d = mujoco.MjData(m)
    d.qpos[:] = emb.nominal_qpos()
    mujoco.mj_forward(m, d)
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
class Contact:
    """One interpenetration: geom ids, depth (m, > 0 = interpenetrating), point (world, m) and the contact normal
    (unit, from ``geom1`` towards ``geom2``)."""

    geom1: int
    geom2: int
    depth: float
    pos: np.ndarray
    normal: np.ndarray


class CollisionChecker:
    """MuJoCo collision detection on an embodiment's model with the nominal-pose overlaps excluded.

    Attributes:
        model: the checking model: the embodiment's, recompiled with ``<exclude>`` for :attr:`excluded` and
            ``geom_margin`` :data:`NEAR_MARGIN`.
        excluded: the body-name pairs of :func:`nominal_self_contacts` and :func:`adjacent_pairs`.
    """

    def __init__(self, emb: Embodiment) -> None:
        self.excluded = sorted(set(nominal_self_contacts(emb)) | set(adjacent_pairs(emb)))
        ms = emb.mjspec.copy()
        for a, b in self.excluded:
            ex = ms.add_exclude()
            ex.bodyname1, ex.bodyname2 = a, b
        self.model = ms.compile()
        self.model.geom_margin[:] = NEAR_MARGIN
        self.data = mujoco.MjData(self.model)
        self._body_names = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b)
                            for b in range(self.model.nbody)]

    def _collide(self, qpos: np.ndarray) -> None:
        d = self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)

    def depths(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[tuple[str, str], int]]:
        """Per frame, the deepest ground penetration and the deepest self-interpenetration.

        Args:
            qpos: [T, 7 + d] MuJoCo qpos per frame.

        Returns:
            ``(ground [T], self [T], pairs)``: depths in m (0 where nothing touches), and for each body pair (names,
            sorted) the number of frames it interpenetrates by more than :data:`PENETRATION_TOL`.
        """
        m, d = self.model, self.data
        qpos = np.asarray(qpos, np.float64)
        ground, selfpen = np.zeros(len(qpos)), np.zeros(len(qpos))
        pairs: dict[tuple[str, str], int] = {}
        for t, qp in enumerate(qpos):
            self._collide(qp)
            if not d.ncon:
                continue
            dist = d.contact.dist[:d.ncon]
            b1 = m.geom_bodyid[d.contact.geom1[:d.ncon]]
            b2 = m.geom_bodyid[d.contact.geom2[:d.ncon]]
            on_ground = (b1 == 0) | (b2 == 0)
            if on_ground.any():
                ground[t] = max(0.0, -float(dist[on_ground].min()))
            if (~on_ground).any():
                selfpen[t] = max(0.0, -float(dist[~on_ground].min()))
                seen = set()
                for i in np.flatnonzero(~on_ground & (dist < -PENETRATION_TOL)):
                    key = tuple(sorted((self._body_names[b1[i]], self._body_names[b2[i]])))
                    seen.add(key)
                for key in seen:
                    pairs[key] = pairs.get(key, 0) + 1
        return ground, selfpen, pairs

    def self_contacts(self, qpos: np.ndarray, min_depth: float = 0.0) -> list[Contact]:
        """The self-contacts (no ground contact) deeper than ``min_depth`` (m; negative: pairs apart by less than
        −min_depth, down to −:data:`NEAR_MARGIN`) at one ``qpos`` [7 + d]; the checker's data is left at that pose
        (``mj_kinematics`` done), for Jacobians."""
        self._collide(qpos)
        m, d = self.model, self.data
        out = []
        for c in d.contact[:d.ncon]:
            if m.geom_bodyid[c.geom1] == 0 or m.geom_bodyid[c.geom2] == 0 or -c.dist <= min_depth:
                continue
            out.append(Contact(int(c.geom1), int(c.geom2), -float(c.dist), c.pos.copy(), c.frame[:3].copy()))
        return out


def collision_checker(emb: Embodiment) -> CollisionChecker:
    """The embodiment's :class:`CollisionChecker` (built once per embodiment)."""
    if emb not in _CHECKERS:
        _CHECKERS[emb] = CollisionChecker(emb)
    return _CHECKERS[emb]
