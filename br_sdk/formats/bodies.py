"""Which bodies a tracker export holds, and in which order: the trackers that index bodies by position.

mjlab and BeyondMimic never read a motion file's ``body_names``: they resolve their tracked body names to indexes
in **their own** robot's body list and read ``body_pos_w[:, index]``. A file is read right only when its body rows
are exactly that robot's bodies in that robot's order. Both frameworks build their robot with the description's
fixed-joint links merged into their parent (mjlab's G1 MJCF has no fixed links; Isaac Lab's URDF importer merges
them, ``merge_fixed_joints`` defaults to true), so their lists hold the **articulated bodies**: the root and every
link a joint of the description moves. Merging a fixed link leaves the frames of the others unchanged, so each
articulated body's pose is the SDK model's pose of the same body.

The orders (docs/formats.md, "Bodies the trackers index"):

- ``depth-first`` (mjlab): the MJCF's body order, depth-first pre-order (``Entity.body_names`` is
  ``spec.bodies[1:]``), which is MuJoCo's body order of the same tree;
- ``breadth-first`` (Isaac Lab, BeyondMimic): level by level from the root, a parent's children in name order, as
  the PhysX articulation lists its links.

:func:`export_bodies` picks the rows of a :class:`~br_sdk.formats.track.ReferenceTrack` (model body ids) for a
format, the robot and an optional user list (``--bodies``).
"""
from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np
import yaml

from br_sdk.core.errors import BrSdkError
from br_sdk.robots.embodiment import Embodiment

ORDERS = ("depth-first", "breadth-first")
"""The body orders :func:`articulated_order` knows."""

ARTICULATED = "articulated"
"""``--bodies articulated``: the format's default order for any robot (the framework's robot built from the same
description, fixed links merged)."""


def moving_bodies(emb: Embodiment) -> set[int]:
    """Model body ids of the root and of every body a joint of the **description** moves.

    Joints the SDK welds (``joints.exclude``: heads, fingers) still count: a framework's importer keeps them. The
    welded joints are found in the description itself (MuJoCo's parse, no compile), the others in the model.
    """
    m = emb.model
    ids = {emb.root_body} | {int(b) for b in range(1, m.nbody) if m.body_jntnum[b] > 0}
    welded = set(emb.spec.joints.exclude)
    if emb.spec.joints.include is not None or welded:
        spec = mujoco.MjSpec.from_file(str(emb.description.path))
        for j in spec.joints:
            if j.type == mujoco.mjtJoint.mjJNT_FREE or not j.parent.name:
                continue
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, j.parent.name)
            if b > 0:
                ids.add(int(b))
    return ids


def _merged_parent(m: mujoco.MjModel, keep: set[int], b: int) -> int:
    """Nearest ancestor of body ``b`` in ``keep`` (-1 for none): its parent once the others are merged away."""
    p = int(m.body_parentid[b])
    while p > 0 and p not in keep:
        p = int(m.body_parentid[p])
    return p if p in keep else -1


def articulated_order(emb: Embodiment, order: str) -> list[int]:
    """Model body ids of the articulated bodies (:func:`moving_bodies`) in ``order`` (one of :data:`ORDERS`)."""
    m = emb.model
    keep = moving_bodies(emb)
    if order == "depth-first":  # MuJoCo's body ids are the tree's depth-first pre-order; merging keeps it
        return sorted(keep)
    if order != "breadth-first":
        raise ValueError(f"unknown body order {order!r}")
    name = lambda b: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or ""  # noqa: E731
    children: dict[int, list[int]] = {b: [] for b in keep}
    roots = []
    for b in sorted(keep):
        p = _merged_parent(m, keep, b)
        (children[p] if p >= 0 else roots).append(b)
    out, queue = [], sorted(roots, key=name)
    while queue:
        b = queue.pop(0)
        out.append(b)
        queue.extend(sorted(children[b], key=name))
    return out


def joint_order(emb: Embodiment, order: str) -> list[int]:
    """Columns of ``emb.joint_names`` in the order a framework's articulation lists its joints: each DoF joint at its
    body's place in :func:`articulated_order` (Isaac Lab lists a joint with the link it moves; ``depth-first`` is
    the description's own order). Joints of one body keep the model's order."""
    m = emb.model
    rank = {b: i for i, b in enumerate(articulated_order(emb, order))}
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in emb.joint_names]
    return sorted(range(len(jid)), key=lambda c: (rank[int(m.jnt_bodyid[jid[c]])], c))


def parse_body_list(value: str | Sequence[str]) -> tuple[list[str], str | None]:
    """Body names from ``--bodies``: a sequence of names, a comma/space separated list, or a file.

    A file (an existing path) holds names separated by commas, spaces or newlines (``#`` starts a comment), or, for
    ``.yaml`` / ``.yml`` / ``.json``, a list of strings. Returns (names, the file or None).
    """
    if not isinstance(value, str):
        return [str(v) for v in value], None
    path = Path(value)
    try:
        is_file = path.is_file()
    except OSError:  # a long list is no file name
        is_file = False
    if not is_file:
        return [v for v in re.split(r"[,\s]+", value) if v], None
    text = path.read_text(errors="replace")
    if path.suffix.lower() in (".yaml", ".yml", ".json"):
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise BrSdkError(f"not YAML/JSON ({str(e).splitlines()[0]})", file=path, field="bodies",
                             fix="write a list of body names") from None
        if not (isinstance(doc, list) and all(isinstance(v, str) for v in doc)):
            raise BrSdkError("not a list of body names", file=path, field="bodies",
                             fix="write a list of strings, e.g. [pelvis, torso_link]")
        return list(doc), str(path)
    lines = [ln.split("#", 1)[0] for ln in text.splitlines()]
    return [v for v in re.split(r"[,\s]+", " ".join(lines)) if v], str(path)


def requested_bodies(emb: Embodiment, value: str | Sequence[str]) -> list[int]:
    """Model body ids of a user's body list, in its order.

    Raises:
        BrSdkError: an empty list, a repeated name, the world body, or a name the robot's model does not have.
    """
    names, file = parse_body_list(value)
    m = emb.model
    if not names:
        raise BrSdkError("the body list is empty", file=file, field="bodies",
                         fix="give the framework robot's body names (its robot config's body list)")
    seen = [n for i, n in enumerate(names) if n in names[:i]]
    if seen:
        raise BrSdkError(f"body {seen[0]!r} is listed twice", file=file, field="bodies",
                         fix="list each body once, in the framework robot's order")
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
    missing = [n for n, b in zip(names, ids, strict=True) if b <= 0]
    if missing:
        have = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, m.nbody)]
        more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        raise BrSdkError(f"{emb.name} has no bod{'y' if len(missing) == 1 else 'ies'} "
                         f"{', '.join(repr(n) for n in missing[:3])}{more}", file=file, field="bodies",
                         fix=f"use the robot's body names ({', '.join(have[:6])}, ...: br-sdk show {emb.name})")
    return [int(b) for b in ids]


def body_names(emb: Embodiment, ids: Sequence[int]) -> list[str]:
    """Names of model body ids."""
    return [mujoco.mj_id2name(emb.model, mujoco.mjtObj.mjOBJ_BODY, int(b)) or f"body{b}" for b in ids]


def select(a: np.ndarray, ids: Sequence[int]) -> np.ndarray:
    """Rows ``ids`` of the body axis (axis 1) of a [T, nbody, ...] array."""
    return a[:, np.asarray(ids, dtype=int)]
