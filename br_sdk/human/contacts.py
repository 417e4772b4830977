"""Foot contacts from kinematics, for sources that do not label them.

A foot (left, right) is in contact with the ground (z = 0) when one of its two points — the foot keypoint
(toe base / ball of the foot) or the ankle keypoint — is both low and slow:

- foot point: height ``z_foot < height_threshold`` (default 0.05 m above the ground);
- ankle point: ``z_ankle - ankle_floor < height_threshold``, where ``ankle_floor`` is the 5th percentile of that
  ankle's height over the clip (the ankle's height when the foot is flat) — this catches heel strikes;
- and that point's speed (3D, central difference over about 1/30 s) is below ``speed_threshold``
  (default 0.30 m/s).

Hysteresis: once on, a contact stays on while a point stays within ``height_threshold + release_height``
(default +0.02 m) and ``release_speed_factor × speed_threshold`` (default ×1.5). Then gaps shorter than
``min_duration / 2`` are closed and contact runs shorter than ``min_duration`` (default 0.08 s) are dropped.

The ground is assumed flat at z = 0: feet resting on a raised surface are not reported as in contact.

:func:`support_schedule` turns contacts into support — a foot in contact *and* not sliding (its horizontal speed
below a threshold, with hysteresis) — debounced so that every phase inside the clip lasts at least 0.1 s. It is
the one schedule the planted-feet stage, refinement and the metrics share.
"""
from __future__ import annotations

import numpy as np

from br_sdk.core.keypoints import ANKLE_KEYPOINTS, FEET, FOOT_KEYPOINTS
from br_sdk.core.motion_types import HumanMotion

SUPPORT_SPEED = 0.2
"""τ_v (m/s): the horizontal foot speed below which a foot in contact supports the body."""
MIN_PHASE_S = 0.1
"""Shortest support or swing phase (s) of :func:`support_schedule` inside a clip."""


def point_speed(points: np.ndarray, fps: float) -> np.ndarray:
    """Speed of a trajectory.

    Args:
        points: [T, ..., 3] metres.
        fps: frames per second.

    Returns:
        [T, ...] m/s: central difference over ``k = max(1, round(fps / 60))`` frames on each side (about 1/30 s),
        one-sided at the ends; zeros for T < 2.
    """
    t = len(points)
    if t < 2:
        return np.zeros(points.shape[:-1], dtype=np.float64)
    k = max(1, round(fps / 60.0))
    idx = np.arange(t)
    hi = np.minimum(idx + k, t - 1)
    lo = np.maximum(idx - k, 0)
    disp = points[hi] - points[lo]
    dt = (hi - lo)[(...,) + (None,) * (points.ndim - 2)] / fps
    return np.linalg.norm(disp, axis=-1) / dt


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) runs of True."""
    padded = np.concatenate([[False], mask, [False]])
    d = np.diff(padded.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def clean_runs(mask: np.ndarray, min_frames: int) -> np.ndarray:
    """Close False gaps shorter than ``min_frames // 2`` (inside the clip), then drop True runs shorter than
    ``min_frames``. [T] bool → [T] bool."""
    return _close_then_drop(mask, min_frames // 2, min_frames)


def _close_then_drop(mask: np.ndarray, gap: int, min_frames: int) -> np.ndarray:
    """[T] bool: False gaps shorter than ``gap`` between two True runs closed, then True runs shorter than
    ``min_frames`` dropped."""
    out = np.asarray(mask, bool).copy()
    for s, e in runs(~out):
        if s > 0 and e < len(out) and e - s < gap:
            out[s:e] = True
    for s, e in runs(out):
        if e - s < min_frames:
            out[s:e] = False
    return out


def detect_contacts(keypoints: np.ndarray, fps: float, *, height_threshold: float = 0.05,
                    speed_threshold: float = 0.30, release_height: float = 0.02,
                    release_speed_factor: float = 1.5, min_duration: float = 0.08) -> np.ndarray:
    """Foot contacts from the 18 keypoints (rules in the module docstring).

    Args:
        keypoints: [T, 18, 3] metres, Z-up, ground at z = 0.
        fps: frames per second.
        height_threshold: metres above the ground (foot point) or above the ankle's floor height (ankle point).
        speed_threshold: m/s.
        release_height: metres added to ``height_threshold`` while a contact is on.
        release_speed_factor: multiplies ``speed_threshold`` while a contact is on.
        min_duration: seconds; shorter contacts are dropped.

    Returns:
        bool [T, 2]: (left, right).
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    t = len(kp)
    out = np.zeros((t, 2), dtype=bool)
    if t == 0:
        return out
    min_frames = max(1, round(min_duration * fps))
    for s, side in enumerate(("left", "right")):
        pts = kp[:, [FOOT_KEYPOINTS[side], ANKLE_KEYPOINTS[side]], :]  # [T, 2, 3]
        heights = pts[..., 2].copy()
        heights[:, 1] -= np.percentile(heights[:, 1], 5)
        speed = point_speed(pts, fps)
        on = ((heights < height_threshold) & (speed < speed_threshold)).any(axis=1)
        keep = ((heights < height_threshold + release_height)
                & (speed < release_speed_factor * speed_threshold)).any(axis=1)
        out[:, s] = clean_runs(_hysteresis(on, keep), min_frames)
    return out


def _hysteresis(on: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """bool [T]: a latch that turns on at a frame where ``on`` holds and stays on while ``keep`` holds.

    Args:
        on: bool [T], the frames that switch it on.
        keep: bool [T], the frames that keep it on once on (usually a looser test than ``on``).
    """
    state = False
    out = np.zeros(len(on), dtype=bool)
    for i in range(len(on)):
        state = bool(on[i] or (state and keep[i]))
        out[i] = state
    return out


def debounce(mask: np.ndarray, min_frames: int) -> np.ndarray:
    """[T] bool with no phase inside the clip shorter than ``min_frames``: False gaps shorter than that between two
    True runs are closed first, then True runs shorter than that are dropped (which only lengthens the gaps). The
    first and last phase may be shorter: the clip cuts them."""
    return _close_then_drop(mask, min_frames, min_frames)


def support_schedule(motion: HumanMotion, keypoints: np.ndarray | None = None, *,
                     support_speed: float = SUPPORT_SPEED, release_speed_factor: float = 1.5,
                     min_phase_s: float = MIN_PHASE_S) -> np.ndarray:
    """Support frames of each foot: in contact and not sliding, debounced.

    Contacts are ``motion.contacts`` when the source labels them, else :func:`detect_contacts` on ``keypoints``.
    A foot in contact supports while the horizontal speed of its foot keypoint (:func:`point_speed`) is below
    ``support_speed``; once on, it stays on while the speed stays below ``release_speed_factor × support_speed``
    (hysteresis: a foot rolling over its toes does not flicker). Then :func:`debounce` with ``min_phase_s``.

    Args:
        motion: the human motion (its ``contacts`` and ``fps``).
        keypoints: [T, 18, 3] metres, Z-up, ground at z = 0, on which contacts and speeds are measured: the
            robot-proportioned targets (:func:`br_sdk.retargeting.ik.ik_targets`) when a robot is involved;
            default ``motion.keypoints``.
        support_speed: m/s.
        release_speed_factor: multiplies ``support_speed`` while a foot supports.
        min_phase_s: seconds.

    Returns:
        bool [T, 2] (left, right).
    """
    kp = np.asarray(motion.keypoints if keypoints is None else keypoints, np.float64)
    fps = motion.fps
    contacts = motion.contacts
    contacts = detect_contacts(kp, fps) if contacts is None else np.asarray(contacts, bool)
    speed = point_speed(kp[:, list(FEET)] * np.array([1.0, 1.0, 0.0]), fps)  # [T, 2] horizontal
    min_frames = max(1, round(min_phase_s * fps))
    out = np.zeros(contacts.shape, bool)
    for f in range(contacts.shape[1]):
        on = contacts[:, f] & (speed[:, f] < support_speed)
        keep = contacts[:, f] & (speed[:, f] < release_speed_factor * support_speed)
        out[:, f] = debounce(_hysteresis(on, keep), min_frames)
    return out


OFF_FLOOR_HEIGHT = 0.10
"""m: both feet higher than this above the clip's floor count as off the floor (:func:`off_floor_seconds`)."""
OFF_FLOOR_MAX_S = 0.5
"""s: a human off the floor for longer than this at a stretch relies on support other than the floor (a jump's
flight is shorter): hanging, climbing, sitting or lying on a prop. Such clips are left out of Exec SR."""


def off_floor_stretches(keypoints: np.ndarray, fps: float, *, height: float = OFF_FLOOR_HEIGHT) -> np.ndarray:
    """[T] s: per frame, the length of the stretch it belongs to during which every foot and ankle keypoint is more
    than ``height`` above the motion's floor (the 5th percentile of the lowest of them over the motion); 0 on the
    frames where one of them is lower.

    Args:
        keypoints: [T, 18, 3] metres, Z-up.
        fps: frames per second.
        height: m.
    """
    kp = np.asarray(keypoints, np.float64)
    low = kp[:, list(FEET) + list(ANKLE_KEYPOINTS.values()), 2].min(axis=1)
    out = np.zeros(len(kp))
    for a, b in runs(low - np.percentile(low, 5.0) > height):
        out[a:b] = (b - a) / float(fps)
    return out


def off_floor_seconds(keypoints: np.ndarray, fps: float, *, height: float = OFF_FLOOR_HEIGHT) -> float:
    """The longest stretch (s) of :func:`off_floor_stretches` (every foot and ankle keypoint more than ``height``
    above the floor; keypoints [T, 18, 3] m, Z-up)."""
    return float(off_floor_stretches(keypoints, fps, height=height).max(initial=0.0))


def relies_on_other_support(keypoints: np.ndarray, fps: float, *, max_s: float = OFF_FLOOR_MAX_S,
                            frames: slice | None = None) -> bool:
    """Does the human hold itself off the floor for longer than ``max_s`` (:func:`off_floor_seconds`)? The rule
    by which execution benchmarks leave a clip out (docs/execution.md, "Protocol and termination").

    ``frames``: the clip, when ``keypoints`` is the whole motion it was cut from. The stretches are measured over the
    whole motion, so a clip that starts while its human hangs (a stretch that began before the clip) is told by the
    stretch's whole length, not by the part inside the clip."""
    stretch = off_floor_stretches(keypoints, fps)
    return bool(stretch[frames if frames is not None else slice(None)].max(initial=0.0) > max_s)
