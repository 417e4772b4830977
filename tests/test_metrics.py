"""Metrics against hand-computed cases."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from br_sdk.core.keypoints import KEYPOINT_INDEX as K
from br_sdk.evaluation import metrics


def skeleton(t: int = 50) -> np.ndarray:
    rng = np.random.default_rng(0)
    kp = rng.normal(size=(1, 18, 3)) * 0.3 + np.array([0, 0, 1.0])
    kp = np.repeat(kp, t, axis=0)
    kp[..., 0] += np.linspace(0, 2, t)[:, None]  # walks 2 m along x
    return kp


def test_identical_motion_scores_zero() -> None:
    y = skeleton()
    out = metrics.compute_all(y, y, 30.0, contacts=np.ones((50, 2), bool))
    for key in ("mampjpe_mm", "rte_mm", "tde_deg", "ede_deg", "accel_mm_frame2", "fail65_pct", "fail100_pct",
                "jitter_10m_s3"):
        assert out[key] == pytest.approx(0.0, abs=1e-6), key
    # FS looks at the robot alone: its feet move 2 m over 49 frame steps while "in support"
    assert out["fs_mm_frame"] == pytest.approx(2000.0 / 49)
    assert set(out) == {"mampjpe_mm", "rte_mm", "tde_deg", "ede_deg", "jitter_10m_s3", "accel_mm_frame2",
                        "fs_mm_frame", "viol_pct", "fail65_pct", "fail100_pct"}


def test_constant_shift() -> None:
    y = skeleton()
    x = y + np.array([0.01, 0.0, 0.0])
    assert metrics.mampjpe(x, y) == pytest.approx(0.0, abs=1e-6)
    # RTE in the shared world frame: a constant 1 cm offset is 10 mm; the paper's rigid alignment makes it free
    assert metrics.rte(x[:, 0], y[:, 0]) == pytest.approx(10.0)
    assert metrics.rte(x[:, 0], y[:, 0], align="rigid") == pytest.approx(0.0, abs=1e-6)


def test_rte_hand_computed_drift() -> None:
    target = np.array([[-1.0, 0, 0], [0, 0, 0], [1.0, 0, 0]])
    robot = 2 * target  # went twice as far: rigid alignment cannot fix the scale → errors 1, 0, 1 m
    assert metrics.rte(robot, target, align="rigid") == pytest.approx(2000.0 / 3)
    r = Rotation.from_euler("z", 40, degrees=True).as_matrix()
    assert metrics.rte(robot @ r.T + 5.0, target, align="rigid") == pytest.approx(2000.0 / 3)


def test_mampjpe_known_error_and_rotation_invariance() -> None:
    y = skeleton(3)
    x = y.copy()
    x[:, K["left_hand"]] += np.array([0.0, 0.0, 0.018])
    e = metrics.mampjpe(x, y)
    # the alignment minimises the squared error, so mean error ≤ RMS ≤ unaligned RMS = 18 mm / √18
    assert 0 < e <= 18.0 / math.sqrt(18) + 1e-6
    r = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    assert metrics.mampjpe(x @ r.T + 3.0, y) == pytest.approx(e, abs=1e-3)
    assert metrics.tde(x @ r.T, y) > 5  # world-frame directions do see the rotation


def test_direction_errors() -> None:
    y = skeleton(4)
    x = y.copy()
    # rotate the torso vector by 90° about the pelvis
    v = y[:, K["torso"]] - y[:, K["pelvis"]]
    w = np.cross(v, [0, 0, 1.0])
    w *= (np.linalg.norm(v, axis=1) / np.linalg.norm(w, axis=1))[:, None]
    x[:, K["torso"]] = x[:, K["pelvis"]] + w
    assert metrics.tde(x, y) == pytest.approx(90.0, abs=1e-6)
    x = y.copy()
    x[:, K["left_hand"]] = 2 * x[:, K["left_elbow"]] - x[:, K["left_hand"]]  # reversed: 180° on one of 4 vectors
    assert metrics.ede(x, y) == pytest.approx(45.0, abs=1e-6)


def test_jitter_of_a_cubic() -> None:
    fps = 30.0
    t = np.arange(20) / fps
    x = np.zeros((20, 18, 3))
    x[..., 2] = (2.0 * t**3)[:, None]  # third derivative 12 m/s³ → jitter 1.2 (units of 10 m/s³)
    assert metrics.jitter(x, fps) == pytest.approx(1.2, rel=1e-6)
    x[..., 0] = (0.5 * t**2)[:, None]  # a quadratic adds no jerk
    assert metrics.jitter(x, fps) == pytest.approx(1.2, rel=1e-6)


def test_accel_error() -> None:
    y = np.zeros((10, 18, 3))
    x = np.zeros((10, 18, 3))
    x[..., 0] = 0.5 * 0.004 * np.arange(10)[:, None] ** 2  # 4 mm/frame² everywhere
    assert metrics.accel_error(x, y) == pytest.approx(4.0)


def test_foot_sliding_one_mm_per_frame() -> None:
    t = 30
    feet = np.zeros((t, 2, 3))
    feet[:, 0, 0] = 0.001 * np.arange(t)  # left foot slides 1 mm a frame
    feet[:, 1, 1] = 0.05 * np.arange(t)  # right foot swings, never in support
    support = np.zeros((t, 2), bool)
    support[:, 0] = True
    assert metrics.foot_sliding(feet, support) == pytest.approx(1.0)
    x = np.zeros((t, 18, 3))
    x[:, K["left_foot"]] = feet[:, 0]
    x[:, K["right_foot"]] = feet[:, 1]
    assert metrics.compute_all(x, x, 30.0, contacts=support)["fs_mm_frame"] == pytest.approx(1.0)
    assert math.isnan(metrics.foot_sliding(feet, np.zeros((t, 2), bool)))


def test_violation_rate() -> None:
    h = np.array([[0.0, 0.0], [0.05, 0.0], [-0.02, 0.2], [0.02, 0.0]])
    c = np.array([[True, True], [True, True], [True, False], [True, False]])
    # contact entries: 6; violations: (1, left) floating 5 cm, (2, left) penetrating 2 cm → 2/6
    assert metrics.violation_rate(h, c) == pytest.approx(100 * 2 / 6)


def test_fail_windows() -> None:
    from br_sdk.core.timeseries import window_starts

    assert window_starts(150, metrics.WINDOW) == [0]
    assert window_starts(400, metrics.WINDOW) == [0, 200]
    assert window_starts(450, metrics.WINDOW) == [0, 200, 250]
    assert window_starts(0, 200) == [] and window_starts(450, 200, 100) == [0, 100, 200, 250]
    e = np.concatenate([np.full(200, 50.0), np.full(200, 80.0), np.full(200, 120.0)])
    assert metrics.fail_rate(e, 65) == pytest.approx(100 * 2 / 3)
    assert metrics.fail_rate(e, 100) == pytest.approx(100 / 3)
    assert metrics.fail_rate(np.full(120, 70.0), 65) == 100.0

