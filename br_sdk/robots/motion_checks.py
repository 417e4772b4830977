"""A robot motion against its robot: FK keypoints, foot heights, and the checks that it belongs to that robot
(and to the human motion it came from). Shared by refinement, evaluation and playback."""
from __future__ import annotations

import numpy as np

from br_sdk.core.errors import MotionError
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.robots.embodiment import Embodiment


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
