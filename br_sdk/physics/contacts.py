"""The contact schedule of a robot motion: which sole points stand on the ground in each frame.

The candidates are the spec's sole points (``feet.<side>.contact_points``: the corners of each foot's collision
footprint, left foot's first, then the right's; :meth:`br_sdk.robots.embodiment.Embodiment.soles`). The ground is
the plane z = 0. A point becomes active when it is both near the ground and slow:

- on:  height ``z < CONTACT_HEIGHT_ON`` and speed ``< CONTACT_SPEED_ON``;
- stays on (hysteresis) while ``z < CONTACT_HEIGHT_OFF`` and speed ``< CONTACT_SPEED_OFF``;
- runs of activity shorter than :data:`CONTACT_MIN_S` are dropped (a single low, slow frame of a swinging foot is
  not a step), except at the clip's first and last frames (the run may go on outside the clip).

Speeds are 3-D, by central difference over about 1/30 s (:func:`br_sdk.human.contacts.point_speed`), so a heel
that is still coming down fast is not yet a support. Each point has its own state: a foot rolling onto its toes keeps
its front corners and loses its heel corners.

Why these values (calibrated on generated walks, squats and reaches retargeted to G1 by IK and by the decoder):
stance soles sit within ±1 cm of z = 0 (IK keeps them at −8 to +5 mm; the decoder's by the same margin), and their
speed is below 0.05 m/s in three quarters of the stance frames and below 0.2 m/s in 90 %; swing feet rise 5–8 cm and
move at 0.5–3 m/s. 2 cm / 0.3 m/s separates the two with room for the retargeter's errors; the release values
(3.5 cm, 0.6 m/s) keep a planted foot on through the few-mm, few-cm/s wobble of a decoded stance. A point *below*
the ground counts as near (penetration is the kinematic checks' business, ``br-sdk playback``).
"""
from __future__ import annotations

import numpy as np

from br_sdk.core.motion_types import RobotMotion
from br_sdk.human.contacts import point_speed, runs
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_robot

CONTACT_HEIGHT_ON = 0.02
"""m: a sole point lower than this above the ground (z = 0) may become a contact."""
CONTACT_HEIGHT_OFF = 0.035
"""m: an active contact is released when its point rises above this."""
CONTACT_SPEED_ON = 0.3
"""m/s: a sole point slower than this may become a contact."""
CONTACT_SPEED_OFF = 0.6
"""m/s: an active contact is released when its point moves faster than this."""
CONTACT_MIN_S = 0.05
"""s: contact runs shorter than this are dropped (at 30 fps: runs of one frame)."""


def sole_trajectories(robot_motion: RobotMotion, emb: Embodiment) -> np.ndarray:
    """float64 [T, P, 3]: world positions (m) of the sole points over the motion (left foot's points first)."""
    check_robot(robot_motion, emb)
    return emb.soles(robot_motion.root_pos, robot_motion.root_quat, robot_motion.dof_pos).astype(np.float64)


def schedule_from_points(points: np.ndarray, fps: float, *, height_on: float = CONTACT_HEIGHT_ON,
                         height_off: float = CONTACT_HEIGHT_OFF, speed_on: float = CONTACT_SPEED_ON,
                         speed_off: float = CONTACT_SPEED_OFF, min_s: float = CONTACT_MIN_S) -> np.ndarray:
    """The rules of the module docstring on given point trajectories.

    Args:
        points: [T, P, 3] m, world, ground at z = 0.
        fps: frames per second.

    Returns:
        bool [T, P].
    """
    pts = np.asarray(points, dtype=np.float64)
    t, p = pts.shape[:2]
    out = np.zeros((t, p), dtype=bool)
    if t == 0:
        return out
    z = pts[..., 2]
    speed = point_speed(pts, fps) if t > 1 else np.zeros((t, p))
    on = (z < height_on) & (speed < speed_on)
    keep = (z < height_off) & (speed < speed_off)
    state = np.zeros(p, dtype=bool)
    for i in range(t):
        state = on[i] | (state & keep[i])
        out[i] = state
    min_frames = max(1, round(min_s * fps))
    if min_frames > 1:
        for k in range(p):
            for s, e in runs(out[:, k]):
                if e - s < min_frames and s > 0 and e < t:  # a run cut by the clip's ends may be longer
                    out[s:e, k] = False
    return out


def contact_schedule(robot_motion: RobotMotion, emb: Embodiment, **thresholds: float) -> np.ndarray:
    """Which sole points are on the ground, frame by frame.

    Args:
        robot_motion: the motion (its ``joint_names`` those of ``emb``).
        emb: the robot.
        **thresholds: overrides of :func:`schedule_from_points`'s ``height_on``, ``height_off``, ``speed_on``,
            ``speed_off``, ``min_s``.

    Returns:
        bool [T, P] over the points of :meth:`Embodiment.soles` (left foot's ``sole_counts[0]`` first).
    """
    return schedule_from_points(sole_trajectories(robot_motion, emb), robot_motion.fps, **thresholds)


def foot_contacts(schedule: np.ndarray, emb: Embodiment) -> np.ndarray:
    """bool [T, 2] (left, right): a foot is in contact when any of its sole points is."""
    nl, _ = emb.sole_counts
    return np.stack([schedule[:, :nl].any(1), schedule[:, nl:].any(1)], axis=1)
