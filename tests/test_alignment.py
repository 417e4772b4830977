"""Morphology alignment (eq. 4) and Procrustes."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from br_sdk.core.errors import MotionError
from br_sdk.core.keypoints import KEYPOINT_INDEX, LINK_NAMES, PARENTS
from br_sdk.human.alignment import (
    Trunk,
    align_morphology,
    align_morphology_torch,
    conform_trunk,
    human_link_lengths,
    procrustes_align,
    procrustes_align_torch,
    robot_targets,
    trunk_axes,
    trunk_fraction,
)

finite = st.floats(-2, 2, allow_nan=False, width=64)
poses = arrays(np.float64, st.tuples(st.integers(1, 6), st.just(18), st.just(3)), elements=finite)
lengths = arrays(np.float64, (17,), elements=st.floats(0.05, 1.0))


def spread(kp: np.ndarray) -> np.ndarray:
    """Make random points a non-degenerate skeleton (no zero-length links)."""
    return kp + np.linspace(0, 1, 18)[None, :, None] * np.array([1.0, 0.7, 0.3])


def test_link_lengths_hand_computed() -> None:
    kp = np.zeros((3, 18, 3))
    for j in range(1, 18):
        kp[:, j] = kp[:, PARENTS[j]] + [0, 0, 0.1 * j]
    kp[1, 1] *= 2  # one outlier frame for the torso: median ignores it
    np.testing.assert_allclose(human_link_lengths(kp)[0], 0.1, rtol=1e-6)
    np.testing.assert_allclose(human_link_lengths(kp)[5], 0.6, rtol=1e-6)


@settings(max_examples=40, deadline=None)
@given(kp=poses)
def test_equal_lengths_is_identity(kp: np.ndarray) -> None:
    kp = spread(kp)
    lh = human_link_lengths(kp)
    np.testing.assert_allclose(align_morphology(kp, lh, lh), kp, atol=1e-5)


@settings(max_examples=40, deadline=None)
@given(kp=poses, lr=lengths)
def test_target_links_have_robot_lengths_and_human_directions(kp: np.ndarray, lr: np.ndarray) -> None:
    kp = spread(kp)
    lh = np.linalg.norm(kp[:, 1:] - kp[:, list(PARENTS[1:])], axis=-1)[0]
    y = align_morphology(kp[:1], lr, lh).astype(np.float64)
    vy = y[0, 1:] - y[0, list(PARENTS[1:])]
    va = kp[0, 1:] - kp[0, list(PARENTS[1:])]
    np.testing.assert_allclose(np.linalg.norm(vy, axis=-1), lr, rtol=1e-4, atol=1e-6)
    cos = (vy * va).sum(-1) / np.linalg.norm(vy, axis=-1) / np.linalg.norm(va, axis=-1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-4)
    np.testing.assert_allclose(y[0, 0], kp[0, 0], atol=1e-6)


def test_dict_lengths_and_errors() -> None:
    kp = spread(np.zeros((2, 18, 3)))
    lr = {n: 0.2 for n in LINK_NAMES}
    y = align_morphology(kp, lr)
    np.testing.assert_allclose(np.linalg.norm(y[:, 1:] - y[:, list(PARENTS[1:])], axis=-1), 0.2, rtol=1e-5)
    with pytest.raises(MotionError, match="missing"):
        align_morphology(kp, {"torso": 0.2})
    with pytest.raises(MotionError, match="zero length"):
        align_morphology(np.zeros((2, 18, 3)), lr)


def _standing(torso_up: float) -> np.ndarray:
    """A hand-built [18, 3] pose: pelvis at 1 m, shoulders 0.5 m above it (±0.2 m), torso ``torso_up`` m above the
    pelvis and 3 cm behind the trunk axis, arms and legs hanging."""
    k = KEYPOINT_INDEX
    kp = np.zeros((18, 3))
    kp[k["pelvis"]] = [0, 0, 1.0]
    kp[k["torso"]] = [-0.03, 0, 1.0 + torso_up]
    for side, s in (("left", 1), ("right", -1)):
        kp[k[f"{side}_shoulder"]] = [0, s * 0.2, 1.5]
        kp[k[f"{side}_elbow"]] = [0.02, s * 0.22, 1.22]
        kp[k[f"{side}_wrist"]] = [0.05, s * 0.22, 0.98]
        kp[k[f"{side}_hand"]] = [0.06, s * 0.22, 0.9]
        kp[k[f"{side}_hip"]] = [0, s * 0.1, 1.0]
        kp[k[f"{side}_knee"]] = [0.01, s * 0.1, 0.55]
        kp[k[f"{side}_ankle"]] = [0, s * 0.1, 0.1]
        kp[k[f"{side}_foot"]] = [0.15, s * 0.1, 0.02]
    return kp


def test_trunk_fraction_hand_computed() -> None:
    assert trunk_fraction(_standing(0.42)) == pytest.approx(0.42 / 0.5)  # the 3 cm offset is off the axis


def test_conform_trunk_gives_the_robot_trunk_and_keeps_the_rest() -> None:
    rng = np.random.default_rng(4)
    robot = _standing(0.3)
    robot[[2, 6], 2] += 0.05  # shoulders higher on the trunk than the human's
    # the torso 3 cm behind the trunk axis, as a hand-written spec may have it
    trunk = Trunk.from_keypoints(robot)
    r = Rotation.random(3, random_state=5).as_matrix()
    human = np.einsum("tij,nj->tni", r, _standing(0.43) + rng.normal(0, 0.01, (18, 3))) + rng.normal(size=(3, 1, 3))
    out = conform_trunk(human, trunk)
    # with the robot's link lengths, eq. 4 then gives exactly the robot's trunk: fraction and shoulder directions
    y = robot_targets(human, human_link_lengths(robot[None]), trunk=trunk, scale_root=False)
    assert [trunk_fraction(f) for f in y] == pytest.approx([trunk.fraction] * 3, abs=1e-5)
    np.testing.assert_allclose([Trunk.from_keypoints(f).shoulder_dirs for f in y], [trunk.shoulder_dirs] * 3,
                               atol=1e-5)
    frame = trunk_axes(human)  # shoulders are placed in the source's trunk frame
    arms = [[KEYPOINT_INDEX[f"{side}_{k}"] for k in ("shoulder", "elbow", "wrist", "hand")]
            for side in ("left", "right")]
    for arm, u in zip(arms, trunk.shoulder_dirs, strict=True):
        d = out[:, arm[0]] - out[:, 1]
        np.testing.assert_allclose(np.einsum("tij,ti->tj", frame, d / np.linalg.norm(d, axis=-1, keepdims=True)),
                                   np.broadcast_to(u, (3, 3)), atol=1e-9)
        np.testing.assert_allclose(np.diff(out[:, arm], axis=1), np.diff(human[:, arm], axis=1),
                                   atol=1e-12)  # arm links unchanged
    legs = [0, *range(10, 18)]
    np.testing.assert_array_equal(out[:, legs], human[:, legs])
    np.testing.assert_allclose([Trunk.from_keypoints(f).torso_offset for f in y], [trunk.torso_offset] * 3,
                               atol=1e-5)
    assert trunk.torso_offset == pytest.approx([-0.03 / 0.55, 0, 0])
    # a pose that already has the trunk, anywhere in the world, is left as it is
    placed = np.einsum("tij,nj->tni", r, robot) + 1.0
    np.testing.assert_allclose(conform_trunk(placed, trunk), placed, atol=1e-9)


def test_targets_do_not_depend_on_where_a_skeleton_puts_its_chest() -> None:
    """Two skeletons that differ only in their torso joint (CMU's Spine1 sits ~85 % up the trunk, SFU's ~57 %) get
    the same robot targets once they are given the robot's trunk; with eq. 4 alone the arms move."""
    kinds = sorted({n.replace("left_", "").replace("right_", "") for n in LINK_NAMES})
    lr = {n: 0.1 + 0.04 * kinds.index(n.replace("left_", "").replace("right_", "")) for n in LINK_NAMES}
    high, low = _standing(0.43)[None], _standing(0.28)[None]
    trunk = Trunk.from_keypoints(_standing(0.3))
    a = robot_targets(high, lr, trunk=trunk, scale_root=False)
    b = robot_targets(low, lr, trunk=trunk, scale_root=False)
    np.testing.assert_allclose(a, b, atol=1e-6)
    hand = KEYPOINT_INDEX["left_hand"]
    old_a, old_b = robot_targets(high, lr, scale_root=False), robot_targets(low, lr, scale_root=False)
    assert np.linalg.norm(old_a[0, hand] - old_b[0, hand]) > 0.05


def test_a_robot_pose_is_its_own_target(mini_spec) -> None:
    """Keypoints of the robot itself (nominal pose, many frames) are reachable exactly: targets = keypoints."""
    from br_sdk.robots.embodiment import load_embodiment

    emb = load_embodiment(mini_spec)
    assert emb.trunk.fraction == pytest.approx(0.8)  # mini robot: pelvis −0.05, torso 0.35, shoulders 0.45 m
    kp = np.repeat(emb.nominal_keypoints()[None], 5, axis=0)
    np.testing.assert_allclose(emb.targets(kp), kp, atol=2e-4)


@settings(max_examples=40, deadline=None)
@given(x=poses, y_noise=arrays(np.float64, (18, 3), elements=finite),
       quat=arrays(np.float64, (4,), elements=st.floats(-1, 1)), shift=arrays(np.float64, (3,), elements=finite))
def test_procrustes_error_invariant_to_rigid_motion_of_x(x: np.ndarray, y_noise: np.ndarray, quat: np.ndarray,
                                                         shift: np.ndarray) -> None:
    if np.linalg.norm(quat) < 1e-3:
        quat = np.array([0.0, 0.0, 0.0, 1.0])
    x = spread(x)
    y = x + 0.1 * y_noise
    r = Rotation.from_quat(quat).as_matrix()
    moved = x @ r.T + shift
    e1 = np.linalg.norm(procrustes_align(x, y) - y, axis=-1).mean(-1)
    e2 = np.linalg.norm(procrustes_align(moved, y) - y, axis=-1).mean(-1)
    np.testing.assert_allclose(e1, e2, atol=1e-4)


def test_procrustes_recovers_a_known_transform_and_never_reflects() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(5, 18, 3))
    r = Rotation.random(5, random_state=2).as_matrix()
    y = np.einsum("tij,tnj->tni", r, x) + rng.normal(size=(5, 1, 3))
    np.testing.assert_allclose(procrustes_align(x, y), y, atol=1e-5)
    mirrored = x * np.array([-1.0, 1.0, 1.0])  # a reflection cannot be undone by a rotation
    out = procrustes_align(mirrored, x).astype(np.float64)
    assert np.linalg.norm(out - x, axis=-1).mean() > 0.1
    # the alignment is a proper rigid motion: pairwise distances kept
    d0 = np.linalg.norm(mirrored[:, :, None] - mirrored[:, None], axis=-1)
    d1 = np.linalg.norm(out[:, :, None] - out[:, None], axis=-1)
    np.testing.assert_allclose(d0, d1, atol=1e-4)


def test_torch_versions_match_numpy_and_are_differentiable() -> None:
    rng = np.random.default_rng(3)
    kp = spread(rng.normal(size=(4, 18, 3)) * 0.1)
    lr = rng.uniform(0.1, 0.5, 17)
    y_np = align_morphology(kp, lr)
    a = torch.tensor(kp, requires_grad=True)
    y_t = align_morphology_torch(a, torch.tensor(lr))
    np.testing.assert_allclose(y_t.detach().numpy(), y_np, atol=1e-5)
    x = torch.tensor(rng.normal(size=(4, 18, 3)), requires_grad=True)
    out = procrustes_align_torch(x, y_t)
    np.testing.assert_allclose(out.detach().numpy(), procrustes_align(x.detach().numpy(), y_np), atol=1e-4)
    loss = (out - y_t).abs().mean()
    loss.backward()
    assert x.grad is not None and torch.isfinite(x.grad).all() and a.grad is not None
    # gradient check on a small double-precision case
    xs = torch.tensor(rng.normal(size=(1, 5, 3)), requires_grad=True)
    ys = torch.tensor(rng.normal(size=(1, 5, 3)))
    assert torch.autograd.gradcheck(lambda t: procrustes_align_torch(t, ys), (xs,))


def test_numpy_api_does_not_import_torch() -> None:
    code = "import sys, br_sdk.human.alignment, br_sdk.evaluation.metrics; sys.exit(int('torch' in sys.modules))"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_own_lengths_give_the_motion_back_and_a_gap_reaches_only_its_descendants():
    """align_morphology with the subject's own link lengths returns the motion (any leading dims); a NaN keypoint
    spoils only the links it ends and starts, so only it and the keypoints below it in the tree (right elbow →
    wrist, hand) come out NaN."""
    from br_sdk.human.alignment import align_morphology, human_link_lengths

    rng = np.random.default_rng(3)
    a = rng.normal(size=(2, 4, 18, 3))
    lengths = rng.uniform(0.1, 0.5, 17)
    np.testing.assert_allclose(align_morphology(a, lengths, lengths), a, atol=1e-6)
    b = a[0].copy()
    b[1, KEYPOINT_INDEX["right_elbow"]] = np.nan
    lh = human_link_lengths(b)
    assert np.isfinite(lh).all()
    bad = np.isnan(align_morphology(b, lh, lh)).any(-1)
    want = {KEYPOINT_INDEX[k] for k in ("right_elbow", "right_wrist", "right_hand")}
    assert set(np.flatnonzero(bad[1])) == want and not bad[[0, 2, 3]].any()
