"""The compiled Gauss-Newton step against the same equations solved by hand in numpy.

kernels.jacobian itself is checked against MuJoCo finite differences (test_kinematics); here one step of
kernels.gauss_newton must equal (Jᵀ W J + w_post² I_q + λ diag(Jᵀ W J) + ε I) Δ = Jᵀ W (y − x) + w_post² (q_nom − q)
solved with numpy, with a joint held at its limit, a frozen set of unknowns, and a start that cannot improve."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from minirobot import write_robot
from scipy.spatial.transform import Rotation

from br_sdk.robots.embodiment import load_embodiment
from br_sdk.solve import kernels
from br_sdk.solve.weights import EPS, MARQUARDT, Weights

W_POST = 0.1


@pytest.fixture(scope="module")
def mini(tmp_path_factory):
    return load_embodiment(write_robot(tmp_path_factory.mktemp("mini") / "mini"))


def _by_hand(emb, pos, rot, q, y, w, free=None):
    """One step solved with numpy from kernels.jacobian; joints pushed through a limit held and solved again."""
    lo, hi = (v.numpy().astype(np.float64) for v in emb.clamp_bounds())
    x, J = kernels.jacobian(emb.fk, pos[None], rot[None], q[None])
    J = J[0].reshape(54, -1)
    Wr = np.repeat(w, 3)
    A = J.T @ (Wr[:, None] * J)
    g = J.T @ (Wr * (y - x[0]).reshape(-1))
    post = np.r_[np.zeros(6), np.full(emb.dof, W_POST**2)]
    g[6:] += W_POST**2 * (emb.nominal_dof() - q)
    A = A + np.diag(post + MARQUARDT * np.diag(A) + EPS)
    keep = np.ones(6 + emb.dof, bool) if free is None else free.copy()

    def solve(mask):
        step = np.zeros_like(g)
        step[mask] = np.linalg.solve(A[np.ix_(mask, mask)], g[mask])
        return step

    step = solve(keep)
    out = np.r_[np.zeros(6, bool), ((q + step[6:] < lo) & (step[6:] < 0)) | ((q + step[6:] > hi) & (step[6:] > 0))]
    if out.any():
        step = solve(keep & ~out)
    new_rot = Rotation.from_rotvec(step[3:6]).as_matrix() @ rot
    return pos + step[:3], new_rot, np.clip(q + step[6:], lo, hi), out


def _weights(emb):
    from br_sdk.retargeting.ik import IKOptions

    wts = Weights.of(emb, IKOptions(posture_weight=W_POST))
    return wts.w, wts


def test_one_step_equals_the_normal_equations_solved_by_hand(mini):
    rng = np.random.default_rng(3)
    w, wts = _weights(mini)
    lo, hi = (v.numpy() for v in mini.clamp_bounds())
    q_true = rng.uniform(np.maximum(lo, -1), np.minimum(hi, 1))
    pos_true, rot_true = np.array([0.1, -0.2, 0.9]), Rotation.from_rotvec([0.1, 0.2, -0.3]).as_matrix()
    y = kernels.keypoints(mini.fk, pos_true[None], rot_true[None], q_true[None])[0]
    q0 = np.clip(q_true + rng.normal(scale=0.2, size=mini.dof), lo, hi)
    pos0, rot0 = pos_true + np.array([0.03, 0.0, -0.02]), Rotation.from_rotvec([0.0, 0.1, 0.0]).as_matrix() @ rot_true
    cases = [(y, None), (y, np.r_[np.zeros(6, bool), np.ones(mini.dof, bool)])]  # all free; the root frozen
    for target, free in cases:
        exp = _by_hand(mini, pos0, rot0, q0, target, w, free)
        got = kernels.gauss_newton(mini.fk, pos0[None], rot0[None], q0[None], target[None], 1, wts, free)
        for e, g_ in zip(exp[:3], got[:3], strict=False):
            np.testing.assert_allclose(g_[0], e, atol=1e-9)
        assert not got[3][0]
        if free is not None:
            np.testing.assert_array_equal(got[0][0], pos0)
            np.testing.assert_array_equal(got[1][0], rot0)


def test_a_limit_pushing_step_is_solved_again_without_the_held_joint(mini):
    """A target only reachable past a joint's limit: the by-hand step holds that joint, and so does the kernel."""
    w, wts = _weights(mini)
    lo, hi = (v.numpy().astype(np.float64) for v in mini.clamp_bounds())
    q0 = mini.nominal_dof().copy()
    j = int(np.argmax(hi - lo < 10))  # a limited joint
    q0[j] = hi[j]
    beyond = q0.copy()
    beyond[j] = hi[j] + 0.5
    pos0, rot0 = np.array([0.0, 0.0, 0.9]), np.eye(3)
    y = kernels.keypoints(mini.fk, pos0[None], rot0[None], beyond[None])[0]
    exp = _by_hand(mini, pos0, rot0, q0, y, w)
    assert exp[3][6 + j], "the test's target must push the joint through its limit"
    got = kernels.gauss_newton(mini.fk, pos0[None], rot0[None], q0[None], y[None], 1, wts)
    np.testing.assert_allclose(got[2][0], exp[2], atol=1e-9)
    assert got[2][0, j] == hi[j]


def test_a_start_that_cannot_improve_is_kept(mini):
    """At the exact solution with the posture term pulling away, a step cannot lower the weighted keypoint error:
    the frame keeps its start, bit for bit, and reports it."""
    _, wts = _weights(mini)
    q = mini.nominal_dof() + 0.3
    pos, rot = np.array([0.0, 0.0, 0.9]), np.eye(3)
    y = kernels.keypoints(mini.fk, pos[None], rot[None], q[None])
    got = kernels.gauss_newton(mini.fk, pos[None], rot[None], q[None], y, 2, wts)
    assert got[3][0]
    np.testing.assert_array_equal(got[2][0], q)
    np.testing.assert_array_equal(got[0][0], pos)


def test_compiled_fk_is_called_like_the_torch_module(mini):
    """kernels.CompiledFK keeps leading dimensions and agrees with the torch FK to float32 precision."""
    rng = np.random.default_rng(0)
    q = torch.tensor(rng.uniform(-0.3, 0.3, (2, 5, mini.dof)), dtype=torch.float32)
    pos = torch.tensor(rng.normal(size=(2, 5, 3)), dtype=torch.float32)
    rot = torch.tensor(Rotation.random(10, random_state=2).as_matrix().reshape(2, 5, 3, 3), dtype=torch.float32)
    got = kernels.CompiledFK(mini.fk)(pos, rot, q)
    assert got.shape == (2, 5, 18, 3) and got.dtype == torch.float32
    torch.testing.assert_close(got, mini.fk(pos, rot, q), atol=2e-6, rtol=0)


def test_elimination_order_keeps_the_normal_matrix_inside_its_envelope(mini):
    """Tree.perm / Tree.first: in the permuted Jᵀ J (random configurations, every keypoint), no row has a non-zero
    left of its envelope's first column, so the envelope Cholesky drops nothing; perm is a permutation and the root
    comes last."""
    from br_sdk.robots.embodiment import random_configurations

    tree = kernels.Tree.of(mini.fk)
    n = 6 + mini.dof
    assert sorted(tree.perm) == list(range(n)) and list(tree.perm[-6:]) == list(range(6))
    qpos = random_configurations(mini, 8, seed=1)
    rot = Rotation.from_quat(qpos[:, [4, 5, 6, 3]]).as_matrix()
    _, J = kernels.jacobian(mini.fk, qpos[:, :3], rot, qpos[:, 7:])
    pattern = np.zeros((n, n), bool)
    for Jb in J.reshape(len(qpos), 54, n):
        pattern |= np.abs(Jb.T @ Jb) > 1e-12
    P = pattern[np.ix_(tree.perm, tree.perm)]
    for i in range(n):
        assert not P[i, :tree.first[i]].any(), f"row {i} has entries left of column {tree.first[i]}"
    assert tree.first[:-6].max() > 0  # the envelope is narrower than the full matrix
