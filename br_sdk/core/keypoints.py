"""The 18 shared keypoints, their kinematic tree and the directed semantic links (docs/design.md §2).

Everything that talks about human or robot keypoints indexes them in this fixed order.
"""
from __future__ import annotations

KEYPOINTS: tuple[str, ...] = (
    "pelvis", "torso",
    "left_shoulder", "left_elbow", "left_wrist", "left_hand",
    "right_shoulder", "right_elbow", "right_wrist", "right_hand",
    "left_hip", "left_knee", "left_ankle", "left_foot",
    "right_hip", "right_knee", "right_ankle", "right_foot",
)
"""Keypoint names in the contract order (index = position in every [.., 18, 3] array)."""

KEYPOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(KEYPOINTS)}

PARENT_NAMES: dict[str, str | None] = {
    "pelvis": None, "torso": "pelvis",
    "left_shoulder": "torso", "left_elbow": "left_shoulder", "left_wrist": "left_elbow", "left_hand": "left_wrist",
    "right_shoulder": "torso", "right_elbow": "right_shoulder", "right_wrist": "right_elbow",
    "right_hand": "right_wrist",
    "left_hip": "pelvis", "left_knee": "left_hip", "left_ankle": "left_knee", "left_foot": "left_ankle",
    "right_hip": "pelvis", "right_knee": "right_hip", "right_ankle": "right_knee", "right_foot": "right_ankle",
}
"""π(j): the parent keypoint of each keypoint; the pelvis is the root."""

PARENTS: tuple[int, ...] = tuple(-1 if PARENT_NAMES[k] is None else KEYPOINT_INDEX[PARENT_NAMES[k]] for k in KEYPOINTS)
"""π(j) as indices, -1 for the pelvis. Parents always come before children."""

LINK_NAMES: tuple[str, ...] = KEYPOINTS[1:]
"""Links (π(j), j) are named after their child keypoint j; the scale table is keyed by these names."""

DIRECTED_LINKS: tuple[tuple[int, int], ...] = tuple(
    (KEYPOINT_INDEX[a], KEYPOINT_INDEX[b])
    for a, b in (
        ("pelvis", "torso"),
        ("left_shoulder", "left_elbow"), ("right_shoulder", "right_elbow"),      # upper arms
        ("left_elbow", "left_wrist"), ("right_elbow", "right_wrist"),            # forearms
        ("left_hip", "left_knee"), ("right_hip", "right_knee"),                  # thighs
        ("left_knee", "left_ankle"), ("right_knee", "right_ankle"),              # shanks
    )
)
"""The set 𝒟 of directed semantic links used by L_dir: (from, to) keypoint indices."""

SIDES: tuple[str, str] = ("left", "right")

MIRROR: tuple[int, ...] = tuple(
    KEYPOINT_INDEX[k.replace("left_", "@").replace("right_", "left_").replace("@", "right_")] for k in KEYPOINTS
)
"""Index of the left/right mirror of each keypoint (pelvis and torso map to themselves)."""

FOOT_KEYPOINTS: dict[str, int] = {"left": KEYPOINT_INDEX["left_foot"], "right": KEYPOINT_INDEX["right_foot"]}
ANKLE_KEYPOINTS: dict[str, int] = {"left": KEYPOINT_INDEX["left_ankle"], "right": KEYPOINT_INDEX["right_ankle"]}

END_EFFECTORS: tuple[int, ...] = (KEYPOINT_INDEX["left_hand"], KEYPOINT_INDEX["right_hand"],
                                  KEYPOINT_INDEX["left_foot"], KEYPOINT_INDEX["right_foot"])
"""Keypoints weighted as end effectors by IK and the Gauss-Newton solves (hands: manipulation; feet: contact)."""

FEET: tuple[int, int] = (KEYPOINT_INDEX["left_foot"], KEYPOINT_INDEX["right_foot"])
"""The foot keypoints, left then right (foot sliding, contacts, refinement)."""
