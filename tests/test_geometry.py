"""core.geometry against hand-computed cases and independent computations (scipy rotations, np.cross)."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from br_sdk.core.geometry import GRAVITY, cart_table_zmp, kabsch, kabsch_torch, project_to_polygon, skew


def test_kabsch_recovers_a_known_rigid_transform():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, 18, 3))
    r = Rotation.random(5, random_state=1).as_matrix()
    t = rng.normal(size=(5, 3))
    y = np.einsum("fij,fnj->fni", r, x) + t[:, None]
    r_est, t_est = kabsch(x, y)
    np.testing.assert_allclose(r_est, r, atol=1e-10)
    np.testing.assert_allclose(t_est, t, atol=1e-10)
    mirrored = x * np.array([-1.0, 1.0, 1.0])  # a reflection is never returned: det R = +1
    assert np.allclose(np.linalg.det(kabsch(x, mirrored)[0]), 1.0)


def test_kabsch_torch_matches_numpy():
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(2, 4, 18, 3))
    r_np, _ = kabsch(x, y)
    r_t = kabsch_torch(torch.tensor(x), torch.tensor(y)).numpy()
    np.testing.assert_allclose(r_t, r_np, atol=1e-9)


def test_skew_is_the_cross_product():
    a, b = np.random.default_rng(3).normal(size=(2, 3))
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-12)


def test_cart_table_zmp_by_hand():
    com = np.array([[0.1, 0.0, 0.8], [0.0, 0.0, 0.8]])
    acc = np.array([[1.0, -2.0, 0.0], [0.0, 0.0, -2 * GRAVITY]])  # the second: faster than free fall, floored
    p, k = cart_table_zmp(com, acc)
    assert k[0] == pytest.approx(0.8 / GRAVITY)
    np.testing.assert_allclose(p[0], [0.1 - 0.8 / GRAVITY, 2 * 0.8 / GRAVITY])
    assert k[1] == pytest.approx(0.8 / (0.1 * GRAVITY))


def test_project_to_polygon_by_hand():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(project_to_polygon([0.3, 0.6], square), [0.3, 0.6])
    np.testing.assert_allclose(project_to_polygon([2.0, 0.5], square), [1.0, 0.5])
    np.testing.assert_allclose(project_to_polygon([-1.0, -2.0], square), [0.0, 0.0])
    np.testing.assert_allclose(project_to_polygon([2.0, 0.5], square, margin=0.1), [0.9, 0.5])
    np.testing.assert_allclose(project_to_polygon([2.0, 2.0], square, margin=0.1), [0.9, 0.9])
    np.testing.assert_allclose(project_to_polygon([0.0, 0.5], square, shrink=0.5), [0.25, 0.5])
    np.testing.assert_allclose(project_to_polygon([0.5, 1.0], square[:2]), [0.5, 0.0])  # a segment
    np.testing.assert_allclose(project_to_polygon([3.0, 1.0], square[:1]), [0.0, 0.0])  # a point
    np.testing.assert_allclose(project_to_polygon([9.0, 9.0], square, margin=0.6), [0.5, 0.5])  # swallowed


def test_quaternion_continuity_per_series_by_loop():
    """core.rotations.continuous_quaternions on [T, 4] and [T, B, 4] equals a frame-by-frame loop, the rotations
    unchanged (q and −q)."""
    from br_sdk.core.rotations import continuous_quaternions

    rng = np.random.default_rng(0)
    q = rng.normal(size=(40, 3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    want = q.copy()
    want[0] *= np.where(want[0, :, :1] < 0, -1.0, 1.0)
    for t in range(1, len(want)):
        for b in range(3):
            if want[t, b] @ want[t - 1, b] < 0:
                want[t, b] *= -1.0
    np.testing.assert_array_equal(continuous_quaternions(q, first_w_positive=True), want)
    one = continuous_quaternions(q[:, 1])
    assert (np.einsum("ti,ti->t", one[1:], one[:-1]) >= 0).all() and np.array_equal(one[0], q[0, 1])
    np.testing.assert_allclose(np.abs(np.einsum("ti,ti->t", one, q[:, 1])), 1.0, atol=1e-12)


def test_rotation_vector_is_the_log_map():
    """core.geometry.rotation_vector against scipy, small angles, near π and the identity."""
    from br_sdk.core.geometry import rotation_vector

    rots = Rotation.random(50, random_state=4)
    for r in rots:
        np.testing.assert_allclose(rotation_vector(r.as_matrix()), r.as_rotvec(), atol=1e-9)
    for v in ([1e-8, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, np.pi - 1e-9, 0.0], [np.pi / np.sqrt(2), np.pi / np.sqrt(2), 0]):
        got = rotation_vector(Rotation.from_rotvec(v).as_matrix())
        np.testing.assert_allclose(Rotation.from_rotvec(got).as_matrix(), Rotation.from_rotvec(v).as_matrix(),
                                   atol=1e-7)
