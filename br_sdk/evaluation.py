"""``br_sdk.evaluate``: the metrics of DESIGN §8 for a robot motion against the human motion it came from.

The robot's FK keypoints x [T, 18, 3] are compared with the robot-proportioned targets y of the human motion
(:func:`br_sdk.ik.ik_targets`: the source given the robot's trunk geometry, paper eq. 4, the pelvis trajectory
scaled to the robot's leg length — the same targets the IK oracle solves for) by
:func:`br_sdk.metrics.compute_all`. Contacts are the human's (``motion.contacts``; detected on y when absent); foot
heights for Viol are the robot's lowest sole contact point per foot.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from br_sdk.embodiment import Embodiment
from br_sdk.errors import MotionError
from br_sdk.motion_types import HumanMotion, RobotMotion
from br_sdk.retargeting import load_human_motion, resolve_robot

METRIC_UNITS: dict[str, str] = {
    "mampjpe_mm": "mm", "rte_mm": "mm", "tde_deg": "deg", "ede_deg": "deg", "jitter_10m_s3": "10 m/s³",
    "accel_mm_frame2": "mm/frame²", "fs_mm_frame": "mm/frame", "viol_pct": "%", "fail65_pct": "%",
    "fail100_pct": "%",
}


def robot_keypoints(robot_motion: RobotMotion, emb: Embodiment) -> np.ndarray:
    """float64 [T, 18, 3] FK keypoints (m) of a robot motion (torch FK of the embodiment)."""
    return emb.keypoints(robot_motion.root_pos, robot_motion.root_quat, robot_motion.dof_pos).astype(np.float64)


def foot_heights(robot_motion: RobotMotion, emb: Embodiment) -> np.ndarray:
    """float64 [T, 2] height (m) of the lowest sole contact point of the left and right foot."""
    soles = emb.soles(robot_motion.root_pos, robot_motion.root_quat, robot_motion.dof_pos).astype(np.float64)
    nl, _ = emb.sole_counts
    return np.stack([soles[:, :nl, 2].min(-1), soles[:, nl:, 2].min(-1)], axis=1)


def check_robot(robot_motion: RobotMotion, emb: Embodiment) -> None:
    """Refuse a robot motion made for another robot or DoF order than ``emb``, naming the field."""
    if robot_motion.robot and robot_motion.robot != emb.name:
        raise MotionError(f"robot motion is for {robot_motion.robot!r}, not {emb.name!r}", field="robot",
                          fix=f"use --robot {robot_motion.robot}")
    if tuple(robot_motion.joint_names) != tuple(emb.joint_names):
        raise MotionError("joint_names do not match the robot's DoF order", field="joint_names",
                          fix="retarget the motion again for this robot")


def check_match(robot_motion: RobotMotion, motion: HumanMotion, emb: Embodiment) -> None:
    """Refuse a robot motion that is not for ``emb`` (:func:`check_robot`) or not frame for frame the human
    ``motion`` (frame count, rate), naming the field."""
    check_robot(robot_motion, emb)
    if robot_motion.num_frames != motion.num_frames:
        raise MotionError(f"robot motion has {robot_motion.num_frames} frames, the human motion "
                          f"{motion.num_frames}", field="root_pos", fix="evaluate against the motion it came from")
    if abs(robot_motion.fps - motion.fps) > 1e-3 * motion.fps:
        raise MotionError(f"robot motion is at {robot_motion.fps:g} fps, the human motion at {motion.fps:g}",
                          field="fps", fix="evaluate against the motion it came from (same frame rate)")


def evaluate(robot_motion: RobotMotion | str | Path, motion: HumanMotion | str | Path,
             robot: Embodiment | str) -> dict[str, float]:
    """Metrics of a robot motion against the human motion it was made from.

    Args:
        robot_motion: RobotMotion or path to its ``.npz`` (DESIGN §7).
        motion: HumanMotion or path (``.bvh`` / ``.npz``); same frames and fps as the robot motion.
        robot: robot name or Embodiment.

    Returns:
        :func:`br_sdk.metrics.compute_all`'s dict (keys in :data:`METRIC_UNITS`; NaN where undefined).
    """
    from br_sdk import metrics
    from br_sdk.ik import ik_targets

    emb = resolve_robot(robot)
    rm = robot_motion if isinstance(robot_motion, RobotMotion) else RobotMotion.load(robot_motion)
    human = load_human_motion(motion)
    check_match(rm, human, emb)
    x = robot_keypoints(rm, emb)
    y = ik_targets(human, emb)
    return metrics.compute_all(x, y, human.fps, contacts=human.contacts, foot_heights=foot_heights(rm, emb))


def evaluate_decoder(decoder, motions: list[HumanMotion]) -> dict[str, float]:
    """Frame-weighted mean of :func:`evaluate` over ``motions``, each decoded by ``decoder`` at its own rate."""
    rows = [evaluate(decoder.decode(m), m, decoder.robot) for m in motions]
    w = np.asarray([m.num_frames for m in motions], float)
    keys = rows[0].keys() if rows else []
    return {k: float(np.nansum([r[k] * wi for r, wi in zip(rows, w, strict=True)]) / w.sum()) for k in keys}
