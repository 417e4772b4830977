"""What keeps the planted-feet stage fast: a leg's solve on its chain alone (checked against the full-body solve and
MuJoCo's FK), no solve where a foot is already planted, and a solve that stops a frame at convergence."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

import br_sdk
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.core.rotations import wxyz_to_matrix
from br_sdk.retargeting import planted
from br_sdk.solve import kernels
from br_sdk.solve.weights import Weights

FPS = 30.0


@pytest.fixture(scope="module")
def g1():
    return br_sdk.get_robot("unitree_g1")


def _leg_case(emb, frames: int = 6):
    """Left foot: the full tree solving for its contact points, the joints that move them (by MuJoCo's body tree),
    a start (the nominal pose, the leg bent by hand) and targets (the contact points at other, known leg angles)."""
    m, fk = emb.model, emb.fk
    nl, _ = emb.sole_counts
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, emb.spec.feet["left"].link)
    ancestors, b = set(), body
    while b > 0:
        ancestors.add(b)
        b = int(m.body_parentid[b])
    moving = np.array([int(m.jnt_bodyid[m.joint(name).id]) in ancestors for name in emb.joint_names])
    full = kernels.Tree.of(fk).with_points(fk._soles_nodes.numpy()[:nl], fk._soles_offsets.numpy()[:nl],
                                           np.tile(moving, (nl, 1)))
    q0 = emb.nominal_qpos()
    pos = np.tile(q0[:3], (frames, 1))
    rot = wxyz_to_matrix(np.tile(q0[3:7], (frames, 1)))
    rng = np.random.default_rng(4)
    start = np.tile(emb.nominal_dof(), (frames, 1))
    start[:, moving] += rng.uniform(-0.15, 0.15, (frames, moving.sum()))
    want = start.copy()
    want[:, moving] += rng.uniform(-0.1, 0.1, (frames, moving.sum()))
    goal = kernels.keypoints(fk, pos, rot, want, tree=full)
    return full, moving, pos, rot, start, want, goal


def _mj_points(emb, pos, rot_wxyz, q, side="left"):
    """World contact points [B, P, 3] of one foot by mj_kinematics."""
    m = emb.model
    d = mujoco.MjData(m)
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, emb.spec.feet[side].link)
    pts = np.asarray(emb.spec.feet[side].contact_points, float)
    out = []
    for p, r, qq in zip(pos, rot_wxyz, q, strict=True):
        d.qpos[:] = np.r_[p, r, qq]
        mujoco.mj_kinematics(m, d)
        out.append(d.xpos[body] + pts @ d.xmat[body].reshape(3, 3).T)
    return np.array(out)


def test_the_leg_chain_solve_matches_the_full_body_solve(g1):
    full, moving, pos, rot, start, want, goal = _leg_case(g1)
    cut, dofs = full.chain()
    # the chain is the leg: the joints between the root and the sole link, nothing else
    assert np.array_equal(dofs, np.flatnonzero(moving)) and len(dofs) == 6
    base = Weights.of(g1)
    w = Weights(np.ones(len(full.kp_node)), 0.0, base.q_nom, base.lo, base.hi)
    free = np.r_[np.zeros(6, bool), moving]
    q_full = kernels.gauss_newton(g1.fk, pos, rot, start, goal, 8, w, free, tree=full)[2]
    wc = Weights(w.w, 0.0, base.q_nom[dofs], base.lo[dofs], base.hi[dofs])
    leg_free = np.r_[free[:6], moving[dofs]]
    q_leg = kernels.gauss_newton(g1.fk, pos, rot, start[:, dofs], goal, 8, wc, leg_free, tree=cut)[2]
    np.testing.assert_allclose(q_leg, q_full[:, dofs], atol=1e-6)
    np.testing.assert_array_equal(np.delete(q_full, dofs, 1), np.delete(start, dofs, 1))  # the rest is fixed
    # the chain's FK is the whole robot's (MuJoCo's, the leg's angles put back into the full pose) ...
    q = start.copy()
    q[:, dofs] = q_leg
    quat = np.tile(g1.nominal_qpos()[3:7], (len(q), 1))
    np.testing.assert_allclose(kernels.keypoints(g1.fk, pos, rot, q_leg, tree=cut), _mj_points(g1, pos, quat, q),
                               atol=1e-8)
    # ... and the chain solve, run on, recovers the angles that made the targets
    q_far = kernels.gauss_newton(g1.fk, pos, rot, start[:, dofs], goal, 150, wc, leg_free, tree=cut)[2]
    np.testing.assert_allclose(q_far, want[:, dofs], atol=1e-5)


def test_frames_that_stop_at_convergence_end_where_they_would_alone(g1):
    """A batch whose frames converge at different steps (started at, near and far from the solution): each frame's
    result is the one it gets solved alone (the stopped frames' bookkeeping), and within the stop's tolerance of
    running every step."""
    full, _, pos, rot, start, want, goal = _leg_case(g1, frames=8)
    cut, dofs = full.chain()
    base = Weights.of(g1)
    w = Weights(np.ones(len(cut.kp_node)), 0.0, base.q_nom[dofs], base.lo[dofs], base.hi[dofs])
    free = np.r_[np.zeros(6, bool), np.ones(len(dofs), bool)]
    q = start[:, dofs].copy()
    q[:3] = want[:3, dofs] + np.array([[0.0], [1e-4], [1e-2]])  # at, near and close to the solution
    every = kernels.gauss_newton(g1.fk, pos, rot, q, goal, 150, w, free, tree=cut)[2]
    stopped = kernels.gauss_newton(g1.fk, pos, rot, q, goal, 150, w, free, tree=cut, tol=1e-8)[2]
    alone = np.concatenate([kernels.gauss_newton(g1.fk, pos[b:b + 1], rot[b:b + 1], q[b:b + 1], goal[b:b + 1], 150,
                                                 w, free, tree=cut, tol=1e-8)[2] for b in range(len(q))])
    np.testing.assert_array_equal(stopped, alone)
    np.testing.assert_allclose(stopped, every, atol=1e-6)
    np.testing.assert_allclose(stopped, want[:, dofs], atol=1e-5)


def _standing(emb, frames: int, tilted: slice | None = None) -> tuple[RobotMotion, HumanMotion]:
    """The nominal pose held for ``frames`` frames (soles flat on the floor), the left ankle pitched 6° on
    ``tilted``; the human is the robot's own keypoints."""
    q0 = emb.nominal_qpos()
    q = np.tile(emb.nominal_dof(), (frames, 1)).astype(np.float32)
    if tilted is not None:
        q[tilted, list(emb.joint_names).index("left_ankle_pitch_joint")] += np.radians(6.0)
    rm = RobotMotion(np.tile(q0[:3], (frames, 1)).astype(np.float32),
                     np.tile(q0[3:7], (frames, 1)).astype(np.float32), q, FPS, emb.joint_names, emb.name,
                     emb.spec_sha256)
    kp = emb.keypoints(rm.root_pos, rm.root_quat, rm.dof_pos).astype(np.float32)
    return rm, HumanMotion(kp, FPS)


def _count_solved(monkeypatch) -> list[int]:
    """Frames handed to each leg solve (every Gauss-Newton call of the stage)."""
    calls: list[int] = []
    real = kernels.gauss_newton

    def counting(fk, root_pos, *args, **kw):
        calls.append(len(root_pos))
        return real(fk, root_pos, *args, **kw)

    monkeypatch.setattr(kernels, "gauss_newton", counting)
    return calls


def test_feet_already_planted_are_not_solved_again(g1, monkeypatch):
    calls = _count_solved(monkeypatch)
    support = np.ones((40, 2), bool)
    rm, human = _standing(g1, 40)
    out = planted.plant_feet(rm, human, g1, support=support)
    assert sum(calls) == 0  # flat, on the floor, where they stand: nothing to solve
    np.testing.assert_allclose(out.dof_pos, rm.dof_pos, atol=1e-6)
    # a left sole pitched on ten frames: those ten are solved (once: the first start lands), nothing else
    rm, human = _standing(g1, 40, tilted=slice(10, 20))
    once = planted.plant_feet(rm, human, g1, support=support)
    assert sum(calls) == 10
    calls.clear()
    planted.plant_feet(once, human, g1, support=support)  # its output is planted already
    assert sum(calls) == 0
    soles = g1.soles(once.root_pos, once.root_quat, once.dof_pos)
    nl, _ = g1.sole_counts
    assert np.abs(soles[:, :nl, 2]).max() < 1e-3  # the solved frames are flat on the floor again


def test_sole_poses_are_the_least_squares_fit_of_the_contact_points(g1):
    """The sole frame read off FK contact points (weighted sums, no SVD) equals a Kabsch fit of the spec's points,
    on random poses and root orientations."""
    from br_sdk.core.geometry import kabsch

    rng = np.random.default_rng(1)
    n = 20
    q = np.tile(g1.nominal_dof(), (n, 1)) + rng.normal(0, 0.3, (n, g1.dof))
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    pos = rng.normal(0, 1.0, (n, 3))
    for sole in planted.soles(g1):
        world = planted._points(g1, sole, pos, wxyz_to_matrix(quat), q)
        R, c = planted.sole_poses(g1, world, sole)
        r, t = kabsch(np.broadcast_to(sole.points, world.shape), world)
        np.testing.assert_allclose(R, r @ sole.basis, atol=1e-9)
        np.testing.assert_allclose(c, np.einsum("tij,j->ti", r, sole.centre) + t, atol=1e-9)
        np.testing.assert_allclose(np.einsum("tij,tkj->tik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
