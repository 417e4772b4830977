"""Body size from 18 keypoints, whatever the pose: link lengths and the standing height they imply (unit detection
of the loaders, metric scale of video)."""
from __future__ import annotations

import numpy as np

from br_sdk.core.keypoints import KEYPOINT_INDEX

SHOULDER_HEIGHT_RATIO = 0.761
"""(thigh + shank + hip-centre→shoulder-centre) / standing height: shoulder joint centre at ≈ 0.80 H minus the
ankle height ≈ 0.039 H (Winter, *Biomechanics and Motor Control of Human Movement*, segment proportions)."""


def link_length_medians(keypoints: np.ndarray) -> dict[str, float]:
    """Median over frames of the thigh, shank (mean of both sides) and trunk (hip centre → shoulder centre)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    k = KEYPOINT_INDEX

    def med(a: str, b: str) -> float:
        return float(np.median(np.linalg.norm(kp[:, k[a]] - kp[:, k[b]], axis=-1)))

    hips = 0.5 * (kp[:, k["left_hip"]] + kp[:, k["right_hip"]])
    shoulders = 0.5 * (kp[:, k["left_shoulder"]] + kp[:, k["right_shoulder"]])
    return {
        "thigh": 0.5 * (med("left_hip", "left_knee") + med("right_hip", "right_knee")),
        "shank": 0.5 * (med("left_knee", "left_ankle") + med("right_knee", "right_ankle")),
        "trunk": float(np.median(np.linalg.norm(shoulders - hips, axis=-1))),
    }


def estimate_standing_height(keypoints: np.ndarray) -> float:
    """Standing height (same units as ``keypoints`` [T, 18, 3]) from segment lengths, independent of pose:
    ``(thigh + shank + trunk) / SHOULDER_HEIGHT_RATIO``. About ±5 % for adults."""
    lengths = link_length_medians(keypoints)
    return (lengths["thigh"] + lengths["shank"] + lengths["trunk"]) / SHOULDER_HEIGHT_RATIO
