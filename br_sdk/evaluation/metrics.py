"""Evaluation metrics (docs/design.md §8, paper "Metrics"), as pure array functions.

Inputs are the robot's 18 FK keypoints ``x`` [T, 18, 3] and the robot-proportioned human targets ``y``
[T, 18, 3] (:func:`br_sdk.human.alignment.align_morphology`), both metres, world Z-up, ground z = 0, at ``fps``.
Outputs are in the paper's units (mm, deg, %, 10 m/s³). Every function returns a Python float; a metric with
nothing to measure (no contact frames, T too short) returns NaN.

Exec SR and Exec MAMPJPE (a tracker executing the motion in MuJoCo) come from :mod:`br_sdk.physics`.

The support-sole metrics (:func:`support_sole_metrics`) take the robot's sole contact points per foot instead: the
tilt of the sole plane from the floor and the horizontal speed of the sole centre, over the support schedule's frames.
"""
from __future__ import annotations

import math

import numpy as np

from br_sdk.core.geometry import kabsch
from br_sdk.core.keypoints import FEET, KEYPOINT_INDEX
from br_sdk.core.timeseries import window_starts
from br_sdk.human.contacts import detect_contacts

K = KEYPOINT_INDEX

TORSO_VECTOR = (K["pelvis"], K["torso"])
END_EFFECTOR_VECTORS: tuple[tuple[int, int], ...] = (
    (K["left_elbow"], K["left_hand"]), (K["right_elbow"], K["right_hand"]),
    (K["left_knee"], K["left_foot"]), (K["right_knee"], K["right_foot"]),
)
"""EDE vectors: elbow→hand and knee→foot on both sides."""

WINDOW = 200
"""Fail65/Fail100 window length (frames)."""

FLOAT_THRESHOLD = 0.03
PENETRATION_THRESHOLD = 0.01
"""Viol: a contact frame violates when the foot height is > 0.03 m (floating) or < −0.01 m (penetrating)."""


def _f(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float64)


def mampjpe_per_frame(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Per-frame MAMPJPE, mm: ``e_t = 1000 · mean_j ‖φ_t(x_t)_j − y_{t,j}‖`` where φ_t is the rigid Procrustes
    (Kabsch, rotation + translation, no scale) alignment of the robot keypoints x_t onto y_t.

    Args:
        x, y: [T, 18, 3] metres.

    Returns:
        float64 [T] mm.
    """
    x, y = _f(x), _f(y)
    r, t = kabsch(x, y)
    xa = np.einsum("...ij,...nj->...ni", r, x) + t[..., None, :]
    return 1000.0 * np.linalg.norm(xa - y, axis=-1).mean(axis=-1)


def mampjpe(x: np.ndarray, y: np.ndarray) -> float:
    """Morphology-aligned MPJPE, mm: mean over frames of :func:`mampjpe_per_frame`. Lower is better."""
    e = mampjpe_per_frame(x, y)
    return float(e.mean()) if len(e) else math.nan


def rte(robot_root: np.ndarray, target_root: np.ndarray, *, align: str = "none") -> float:
    """Root trajectory error, mm: ``RTE = 1000 · mean_t ‖T(p_t) − p*_t‖``.

    br_sdk's robot motions live in the human motion's own world frame, so by default ``T`` is the identity
    (``align="none"``): a constant 1 cm offset of the root costs 10 mm. ``align="rigid"`` is the paper's protocol
    for estimates made in another world frame: ``T(p) = R p + τ``, the single rigid transform (Kabsch over all
    frames: rotation + translation, no scale, det +1) that best maps p onto p*, so a constant offset or a global
    rotation costs nothing while drift, wrong speed or a wrong path does.

    Args:
        robot_root, target_root: [T, 3] metres (by default the pelvis keypoints of x and y).
        align: ``"none"`` (default) or ``"rigid"``.
    """
    p = _f(robot_root)
    q = _f(target_root)
    if len(p) == 0:
        return math.nan
    if align == "rigid":
        r, t = kabsch(p, q)
        p = p @ r.T + t
    elif align != "none":
        raise ValueError(f"align must be 'rigid' or 'none', got {align!r}")
    return float(1000.0 * np.linalg.norm(p - q, axis=-1).mean())


def _angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    nu = np.linalg.norm(u, axis=-1)
    nv = np.linalg.norm(v, axis=-1)
    cos = (u * v).sum(-1) / np.maximum(nu * nv, 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def tde(x: np.ndarray, y: np.ndarray) -> float:
    """Torso direction error, deg: ``mean_t ∠(x_torso − x_pelvis, y_torso − y_pelvis)`` in the world frame (no
    alignment, so torso lean and heading errors count)."""
    a, b = TORSO_VECTOR
    x, y = _f(x), _f(y)
    e = _angle_deg(x[:, b] - x[:, a], y[:, b] - y[:, a])
    return float(e.mean()) if e.size else math.nan


def ede(x: np.ndarray, y: np.ndarray) -> float:
    """End-effector direction error, deg: mean over frames and the four :data:`END_EFFECTOR_VECTORS`
    (elbow→hand, knee→foot, both sides) of the angle between robot and target vectors, world frame."""
    x, y = _f(x), _f(y)
    e = np.stack([_angle_deg(x[:, b] - x[:, a], y[:, b] - y[:, a]) for a, b in END_EFFECTOR_VECTORS], axis=1)
    return float(e.mean()) if e.size else math.nan


def jitter(x: np.ndarray, fps: float) -> float:
    """Jitter, in units of 10 m/s³: ``mean_{t,j} ‖x_{t+3,j} − 3x_{t+2,j} + 3x_{t+1,j} − x_{t,j}‖ · fps³ / 10``
    (mean norm of the third finite difference, i.e. jerk). Needs T ≥ 4. Lower is smoother."""
    x = _f(x)
    if len(x) < 4:
        return math.nan
    d3 = x[3:] - 3 * x[2:-1] + 3 * x[1:-2] - x[:-3]
    return float(np.linalg.norm(d3, axis=-1).mean() * fps**3 / 10.0)


def accel_error(x: np.ndarray, y: np.ndarray) -> float:
    """Acceleration error, mm/frame²: ``1000 · mean_{t,j} ‖Δ²x_{t,j} − Δ²y_{t,j}‖`` with the second difference
    ``Δ²x_t = x_{t+1} − 2x_t + x_{t−1}`` (per frame, no fps scaling), world frame. Needs T ≥ 3."""
    x, y = _f(x), _f(y)
    if len(x) < 3:
        return math.nan
    ax = x[2:] - 2 * x[1:-1] + x[:-2]
    ay = y[2:] - 2 * y[1:-1] + y[:-2]
    return float(1000.0 * np.linalg.norm(ax - ay, axis=-1).mean())


def foot_sliding(foot_positions: np.ndarray, support: np.ndarray) -> float:
    """Foot sliding, mm/frame: ``1000 · mean ‖p^{xy}_{t+1,f} − p^{xy}_{t,f}‖`` over feet f and frames t where the
    foot is in support at both t and t+1.

    Args:
        foot_positions: [T, 2, 3] metres (left, right foot keypoints of the robot).
        support: bool [T, 2] support/contact frames (from the human reference).

    Returns:
        mm/frame, NaN when there is no pair of consecutive support frames.
    """
    p = _f(foot_positions)
    s = np.asarray(support, dtype=bool)
    if len(p) < 2:
        return math.nan
    step = np.linalg.norm(p[1:, :, :2] - p[:-1, :, :2], axis=-1)  # [T-1, 2]
    both = s[1:] & s[:-1]
    return float(1000.0 * step[both].mean()) if both.any() else math.nan


def violation_rate(foot_heights: np.ndarray, contacts: np.ndarray, *, float_threshold: float = FLOAT_THRESHOLD,
                   penetration_threshold: float = PENETRATION_THRESHOLD) -> float:
    """Contact violation rate, %: ``100 · #{(t, f) : c_{t,f} ∧ (h_{t,f} > float_threshold ∨ h_{t,f} <
    −penetration_threshold)} / #{(t, f) : c_{t,f}}``.

    Args:
        foot_heights: [T, 2] metres above the ground (robot foot keypoint z, or the lowest sole point).
        contacts: bool [T, 2].
        float_threshold: metres (default 0.03); penetration_threshold: metres (default 0.01).
    """
    h = _f(foot_heights)
    c = np.asarray(contacts, dtype=bool)
    if not c.any():
        return math.nan
    bad = (h > float_threshold) | (h < -penetration_threshold)
    return float(100.0 * bad[c].mean())


def fail_rate(per_frame_mampjpe: np.ndarray, threshold_mm: float, *, window: int = WINDOW,
              stride: int = WINDOW) -> float:
    """Fail_τ, %: ``100 · #{windows w : mean_{t∈w} e_t > τ} / #windows`` with e_t the per-frame MAMPJPE (mm),
    windows from :func:`br_sdk.core.timeseries.window_starts` (200 frames, stride 200 by default), τ = 65 or 100 mm
    in the paper."""
    e = _f(per_frame_mampjpe)
    starts = window_starts(len(e), window, stride)
    if not starts:
        return math.nan
    means = np.array([e[s:s + window].mean() for s in starts])
    return float(100.0 * (means > threshold_mm).mean())


def pose_errors(robot_keypoints: np.ndarray, target_keypoints: np.ndarray, suffix: str = "") -> dict[str, float]:
    """The target-dependent pose metrics alone: ``{"mampjpe{suffix}_mm", "tde{suffix}_deg", "ede{suffix}_deg"}``
    (:func:`mampjpe`, :func:`tde`, :func:`ede` of x and y, both [T, 18, 3] metres), e.g. against a second target
    convention."""
    x, y = _f(robot_keypoints), _f(target_keypoints)
    if x.shape != y.shape or x.ndim != 3 or x.shape[1:] != (18, 3):
        raise ValueError(f"robot and target keypoints must both be [T, 18, 3], got {x.shape} and {y.shape}")
    return {f"mampjpe{suffix}_mm": mampjpe(x, y), f"tde{suffix}_deg": tde(x, y), f"ede{suffix}_deg": ede(x, y)}


def compute_all(robot_keypoints: np.ndarray, target_keypoints: np.ndarray, fps: float,
                contacts: np.ndarray | None = None, root_pos: np.ndarray | None = None,
                target_root_pos: np.ndarray | None = None, foot_heights: np.ndarray | None = None,
                support: np.ndarray | None = None) -> dict[str, float]:
    """All metrics of docs/design.md §8 except Exec SR.

    Args:
        robot_keypoints: x [T, 18, 3] metres (robot FK keypoints).
        target_keypoints: y [T, 18, 3] metres (morphology-aligned human targets).
        fps: frames per second.
        contacts: bool [T, 2] human foot contacts; default: detected on y
            (:func:`br_sdk.human.contacts.detect_contacts`).
        root_pos: robot root trajectory [T, 3] for RTE; default: robot pelvis keypoint.
        target_root_pos: target root trajectory [T, 3]; default: y pelvis.
        foot_heights: [T, 2] robot foot heights for Viol; default: robot foot keypoint z.
        support: bool [T, 2] support frames for FS; default: ``contacts``.

    Returns:
        ``{"mampjpe_mm", "rte_mm", "tde_deg", "ede_deg", "jitter_10m_s3", "accel_mm_frame2", "fs_mm_frame",
        "viol_pct", "fail65_pct", "fail100_pct"}`` → float (NaN where undefined).
    """
    x = _f(robot_keypoints)
    y = _f(target_keypoints)
    if x.shape != y.shape or x.ndim != 3 or x.shape[1:] != (18, 3):
        raise ValueError(f"robot and target keypoints must both be [T, 18, 3], got {x.shape} and {y.shape}")
    if contacts is None:

        contacts = detect_contacts(y, fps)
    contacts = np.asarray(contacts, dtype=bool)
    support = contacts if support is None else np.asarray(support, dtype=bool)
    per_frame = mampjpe_per_frame(x, y)
    return {
        "mampjpe_mm": float(per_frame.mean()) if len(per_frame) else math.nan,
        "rte_mm": rte(x[:, 0] if root_pos is None else root_pos, y[:, 0] if target_root_pos is None
                      else target_root_pos),
        "tde_deg": tde(x, y),
        "ede_deg": ede(x, y),
        "jitter_10m_s3": jitter(x, fps),
        "accel_mm_frame2": accel_error(x, y),
        "fs_mm_frame": foot_sliding(x[:, list(FEET)], support),
        "viol_pct": violation_rate(x[:, list(FEET), 2] if foot_heights is None else foot_heights, contacts),
        "fail65_pct": fail_rate(per_frame, 65.0),
        "fail100_pct": fail_rate(per_frame, 100.0),
    }


TILT_THRESHOLD_DEG = 5.0
"""A support sole tilted more than this (deg) stands on an edge (``sole_tilt_over5_pct``)."""


def sole_tilt_deg(points: np.ndarray) -> np.ndarray:
    """Tilt of a sole, deg: the angle between the floor (z = 0) and the least-squares plane through the sole's
    contact points (the normal is the smallest singular vector of the centred points).

    Args:
        points: [T, P, 3] metres, P ≥ 3 not collinear.

    Returns:
        float64 [T] degrees in [0, 90].
    """
    p = _f(points)
    _, _, vt = np.linalg.svd(p - p.mean(axis=-2, keepdims=True))
    return np.degrees(np.arccos(np.clip(np.abs(vt[..., 2, 2]), 0.0, 1.0)))


def sole_speed(points: np.ndarray, support: np.ndarray, fps: float) -> np.ndarray:
    """Horizontal speeds (m/s) of a sole's centre (the mean of its contact points) between consecutive frames that
    are both support frames: ``‖c^{xy}_{t+1} − c^{xy}_t‖ · fps``.

    Args:
        points: [T, P, 3] metres; support: bool [T].

    Returns:
        float64 [n] m/s, one per pair of consecutive support frames.
    """
    c = _f(points).mean(axis=-2)[:, :2]
    s = np.asarray(support, bool)
    if len(c) < 2:
        return np.zeros(0)
    step = np.linalg.norm(c[1:] - c[:-1], axis=-1) * fps
    return step[s[1:] & s[:-1]]


def support_sole_metrics(left: np.ndarray, right: np.ndarray, support: np.ndarray, fps: float) -> dict[str, float]:
    """Whether the support feet stand flat and still: over the support frames of both feet (pooled).

    Args:
        left, right: [T, P, 3] metres, each foot's sole contact points (``Embodiment.soles``, split per foot).
        support: bool [T, 2] the support schedule (:func:`br_sdk.human.contacts.support_schedule`).
        fps: frames per second.

    Returns:
        ``{"sole_tilt_median_deg", "sole_tilt_p90_deg", "sole_tilt_over5_pct"}`` (:func:`sole_tilt_deg` on support
        frames: median, 90th percentile, % above :data:`TILT_THRESHOLD_DEG`) and ``{"sole_speed_median_m_s",
        "sole_speed_p90_m_s"}`` (:func:`sole_speed`); NaN where there is no support frame (pair).
    """
    s = np.asarray(support, bool)
    tilt = np.concatenate([sole_tilt_deg(p)[s[:, f]] for f, p in enumerate((left, right))])
    speed = np.concatenate([sole_speed(p, s[:, f], fps) for f, p in enumerate((left, right))])
    nan = math.nan
    return {
        "sole_tilt_median_deg": float(np.median(tilt)) if tilt.size else nan,
        "sole_tilt_p90_deg": float(np.percentile(tilt, 90)) if tilt.size else nan,
        "sole_tilt_over5_pct": float(100.0 * (tilt > TILT_THRESHOLD_DEG).mean()) if tilt.size else nan,
        "sole_speed_median_m_s": float(np.median(speed)) if speed.size else nan,
        "sole_speed_p90_m_s": float(np.percentile(speed, 90)) if speed.size else nan,
    }
