"""Skeleton maps: which source joint gives each of the 18 shared keypoints.

Keypoint semantics (the same for every source):

- pelvis: the midpoint of the two hip joint centres (:func:`pelvis_at_hip_centre`; a skeleton's root joint
  usually sits several cm above it, while a robot's pelvis keypoint is placed between its hips);
- torso: the upper-spine (chest) point (SMPL spine3, CMU/SFU Spine1, Mixamo/LAFAN1 Spine2);
- shoulders: the shoulder (upper-arm) joint centres (SMPL 16/17, BVH ``LeftArm``); elbows; wrists;
- hand: a point beyond the wrist — SMPL 22/23, else the index-finger base (CMU ``LeftHandIndex1``, Mixamo
  ``LeftHandIndex1``), else the hand's end site, else the wrist extended along the forearm by 35 % of its length;
- hips: hip joint centres; knees; ankles: ankle joint centres; foot: toe base / ball of the foot.

BVH maps (:data:`BVH_SKELETONS`) are matched on normalised joint names: the namespace before ``:`` is dropped
(``mixamorig:Hips`` → ``hips``), a leading ``mixamorig`` is dropped, then lower case without ``_``/space/``.``.
An end site of joint J is called ``J/end``. Joint-array layouts for ``.npz`` files are in
:data:`JOINT_SKELETONS`.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from br_sdk.core.errors import MotionError
from br_sdk.core.keypoints import KEYPOINT_INDEX, KEYPOINTS

EXTRAPOLATE = "<extrapolate>"
"""Candidate meaning: hand = wrist + HAND_EXTRAPOLATION × (wrist − elbow)."""

HAND_EXTRAPOLATION = 0.35


def normalize_joint_name(name: str) -> str:
    """``mixamorig:LeftArm`` → ``leftarm``; ``L_Wrist_End`` → ``lwristend``; ``Head/end`` → ``head/end``."""
    base, slash, tail = name.partition("/")
    base = base.rsplit(":", 1)[-1]
    base = re.sub(r"[\s_.\-]", "", base).lower()
    if base.startswith("mixamorig") and len(base) > len("mixamorig"):
        base = re.sub(r"^mixamorig\d*", "", base)
    return base + slash + tail


@dataclass(frozen=True)
class SkeletonMap:
    """How one BVH skeleton family maps onto the 18 keypoints.

    Attributes:
        name: id used in ``load_motion(..., skeleton=NAME)`` and in ``motion.meta["skeleton"]``.
        description: who produces this skeleton.
        signature: normalised joint names that identify the family (all must be present).
        candidates: keypoint name → normalised joint names, first present wins; ``EXTRAPOLATE`` as last resort.
    """

    name: str
    description: str
    signature: tuple[str, ...]
    candidates: dict[str, tuple[str, ...]]


def _sided(spec: dict[str, tuple[str, ...]]) -> dict[str, tuple[str, ...]]:
    """Expand ``{"shoulder": ("{s}arm",)}`` into left/right entries (``{s}`` → left/right, ``{c}`` → l/r)."""
    out: dict[str, tuple[str, ...]] = {}
    for key, cands in spec.items():
        if key in ("pelvis", "torso"):
            out[key] = cands
            continue
        for side in ("left", "right"):
            out[f"{side}_{key}"] = tuple(c.format(s=side, c=side[0]) for c in cands)
    return {k: out[k] for k in KEYPOINTS}


_COMMON_LIMBS = {
    "shoulder": ("{s}arm",), "elbow": ("{s}forearm",), "wrist": ("{s}hand",),
    "hip": ("{s}upleg",), "knee": ("{s}leg",), "ankle": ("{s}foot",),
}

BVH_SKELETONS: dict[str, SkeletonMap] = {
    "cmu": SkeletonMap(
        "cmu", "CMU Graphics Lab mocap BVH conversions (31 joints)",
        ("lhipjoint", "lowerback", "spine1", "lefthand"),
        _sided({"pelvis": ("hips",), "torso": ("spine1",), **_COMMON_LIMBS,
                "hand": ("{s}handindex1", "{s}fingerbase", "{s}hand/end", EXTRAPOLATE),
                "foot": ("{s}toebase",)})),
    "sfu": SkeletonMap(
        "sfu", "SFU Motion Capture Database BVH (25 joints)",
        ("lwristend", "spine1", "lefttoebase"),
        _sided({"pelvis": ("hips",), "torso": ("spine1",), **_COMMON_LIMBS,
                "hand": ("{c}wristend", "{s}hand/end", EXTRAPOLATE), "foot": ("{s}toebase",)})),
    "lafan1": SkeletonMap(
        "lafan1", "Ubisoft La Forge LAFAN1 (22 joints)",
        ("lefttoe", "spine2", "lefthand"),
        _sided({"pelvis": ("hips",), "torso": ("spine2",), **_COMMON_LIMBS,
                "hand": ("{s}hand/end", EXTRAPOLATE), "foot": ("{s}toe", "{s}toebase")})),
    "mixamo": SkeletonMap(
        "mixamo", "Mixamo-style rigs (mixamorig: prefix optional)",
        ("spine2", "lefttoebase", "lefthand"),
        _sided({"pelvis": ("hips",), "torso": ("spine2",), **_COMMON_LIMBS,
                "hand": ("{s}handindex1", "{s}handmiddle1", "{s}hand/end", EXTRAPOLATE),
                "foot": ("{s}toebase",)})),
    "generic": SkeletonMap(
        "generic", "any skeleton with common joint names (Hips/Pelvis, Spine*, LeftArm/LeftUpperArm, ...)",
        (),
        _sided({"pelvis": ("hips", "pelvis", "hip", "root"),
                "torso": ("spine2", "chest", "upperchest", "spine1", "spine3", "spine"),
                "shoulder": ("{s}arm", "{s}upperarm", "{c}shoulder", "{s}shoulder"),
                "elbow": ("{s}forearm", "{s}lowerarm", "{c}elbow", "{s}elbow"),
                "wrist": ("{s}hand", "{c}wrist", "{s}wrist", "{c}hand"),
                "hand": ("{s}handindex1", "{s}handmiddle1", "{s}hand/end", "{c}hand/end", EXTRAPOLATE),
                "hip": ("{s}upleg", "{s}upperleg", "{s}thigh", "{c}hip", "{s}hip"),
                "knee": ("{s}leg", "{s}lowerleg", "{s}shin", "{c}knee", "{s}knee"),
                "ankle": ("{s}foot", "{c}ankle", "{s}ankle", "{c}foot"),
                "foot": ("{s}toebase", "{s}toe", "{s}toes", "{c}toe", "{s}ball", "{s}foot/end")})),
}
"""Known BVH skeleton families, tried in this order by :func:`detect_bvh_skeleton` (``generic`` last)."""

HEAD_CANDIDATES = ("head/end", "head", "headend", "headtop")


def detect_bvh_skeleton(joint_names: list[str]) -> SkeletonMap:
    """The first family whose signature joints are all present, else ``generic``."""
    names = {normalize_joint_name(n) for n in joint_names}
    for sk in BVH_SKELETONS.values():
        if sk.signature and set(sk.signature) <= names:
            return sk
    return BVH_SKELETONS["generic"]


def resolve_bvh_map(joint_names: list[str], skeleton: SkeletonMap, *, file: str | None = None) -> list[int | str]:
    """For each of the 18 keypoints, the index of its joint in ``joint_names``, or ``EXTRAPOLATE``.

    Raises:
        MotionError: a keypoint has no matching joint (names the keypoint and the known skeletons).
    """
    index = {}
    for i, n in enumerate(joint_names):
        index.setdefault(normalize_joint_name(n), i)
    out: list[int | str] = []
    missing = []
    for kp in KEYPOINTS:
        found: int | str | None = None
        for cand in skeleton.candidates[kp]:
            if cand == EXTRAPOLATE:
                found = EXTRAPOLATE
                break
            if cand in index:
                found = index[cand]
                break
        if found is None:
            missing.append(kp)
        out.append(found if found is not None else -1)
    if missing:
        raise MotionError(
            f"skeleton '{skeleton.name}' has no joint for {', '.join(missing)} "
            f"(tried {', '.join(skeleton.candidates[missing[0]])})", file=file, field="HIERARCHY",
            fix=f"pass skeleton= one of {', '.join(BVH_SKELETONS)}, or rename the joints")
    return out


def pelvis_at_hip_centre(kp: np.ndarray) -> np.ndarray:
    """[..., 18, 3] keypoints with the pelvis moved to the midpoint of the hip keypoints (in place; returned)."""
    kp[..., KEYPOINT_INDEX["pelvis"], :] = 0.5 * (kp[..., KEYPOINT_INDEX["left_hip"], :]
                                                  + kp[..., KEYPOINT_INDEX["right_hip"], :])
    return kp


def extrapolate_hand(kp: np.ndarray, side: str) -> np.ndarray:
    """[..., 3] hand point beyond the wrist of ``side`` ("left"/"right") of [..., 18, 3] keypoints:
    wrist + HAND_EXTRAPOLATION × (wrist − elbow)."""
    wrist = kp[..., KEYPOINT_INDEX[f"{side}_wrist"], :]
    elbow = kp[..., KEYPOINT_INDEX[f"{side}_elbow"], :]
    return wrist + HAND_EXTRAPOLATION * (wrist - elbow)


def apply_bvh_map(positions: np.ndarray, mapping: list[int | str]) -> np.ndarray:
    """[F, J, 3] joint positions → [F, 18, 3] keypoints using a resolved map."""
    kp = np.zeros((positions.shape[0], len(KEYPOINTS), 3), dtype=positions.dtype)
    for k, src in enumerate(mapping):
        if src != EXTRAPOLATE:
            kp[:, k] = positions[:, int(src)]
    for k, src in enumerate(mapping):
        if src == EXTRAPOLATE:
            side = KEYPOINTS[k].split("_")[0]
            wrist = kp[:, KEYPOINT_INDEX[f"{side}_wrist"]]
            elbow = kp[:, KEYPOINT_INDEX[f"{side}_elbow"]]
            kp[:, k] = wrist + HAND_EXTRAPOLATION * (wrist - elbow)
    return pelvis_at_hip_centre(kp)


# --- joint arrays (npz) --------------------------------------------------------------------------------------

_SMPL_BODY = {
    "pelvis": 0, "torso": 9,
    "left_shoulder": 16, "left_elbow": 18, "left_wrist": 20,
    "right_shoulder": 17, "right_elbow": 19, "right_wrist": 21,
    "left_hip": 1, "left_knee": 4, "left_ankle": 7, "left_foot": 10,
    "right_hip": 2, "right_knee": 5, "right_ankle": 8, "right_foot": 11,
}


HAND_FROM_FOREARM = -1
"""A :class:`JointSkeleton` index meaning: no hand joint; hand = wrist + HAND_EXTRAPOLATION × (wrist − elbow)."""


def _joint_map(hand_left: int, hand_right: int) -> tuple[int, ...]:
    full = {**_SMPL_BODY, "left_hand": hand_left, "right_hand": hand_right}
    return tuple(full[k] for k in KEYPOINTS)


@dataclass(frozen=True)
class JointSkeleton:
    """A joint-array layout: ``num_joints`` and the joint index of each of the 18 keypoints
    (:data:`HAND_FROM_FOREARM` for a hand the layout does not have)."""

    name: str
    num_joints: int
    indices: tuple[int, ...]
    description: str


JOINT_SKELETONS: dict[str, JointSkeleton] = {
    "smpl22": JointSkeleton("smpl22", 22, _joint_map(HAND_FROM_FOREARM, HAND_FROM_FOREARM),
                            "SMPL's first 22 (body) joints, as HumanML3D and text-to-motion models write them; "
                            "no hand joint: hand = wrist extended along the forearm"),
    "smpl24": JointSkeleton("smpl24", 24, _joint_map(22, 23),
                            "SMPL's 24 joints; hand = SMPL 22/23"),
    "smplh52": JointSkeleton("smplh52", 52, _joint_map(22, 37),
                             "SMPL-H: 22 body joints, 15 left + 15 right finger joints "
                             "(index/middle/pinky/ring/thumb x3); hand = index-finger base (22 / 37)"),
    "smplx55": JointSkeleton("smplx55", 55, _joint_map(25, 40),
                             "SMPL-X: 22 body joints, jaw, left eye, right eye, 15 left + 15 right finger joints; "
                             "hand = index-finger base (25 / 40)"),
}
"""Known ``skeleton`` values of a joints ``.npz`` (docs/design.md §7)."""
