"""Contact-aware refinement (br_sdk.retargeting.refinement): grounded contact feet, anchored support feet, legs only.

Foot heights and positions are checked with MuJoCo's own mj_kinematics, independently of the torch FK the
refinement uses."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

import br_sdk
from br_sdk.core.errors import BrSdkError, MotionError
from br_sdk.core.keypoints import KEYPOINT_INDEX
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.retargeting.refinement import RefineOptions, refine
from br_sdk.robots.embodiment import load_embodiment, mj_points

FPS = 30.0


@pytest.fixture
def mini(mini_spec):
    return load_embodiment(mini_spec)


def _standing(emb, n: int, lift: float = 0.0, drift: float = 0.0) -> RobotMotion:
    """The nominal pose for n frames, the root raised by ``lift`` m and moving along +x at ``drift`` m/s."""
    qpos = emb.nominal_qpos()
    pos = np.repeat(qpos[None, :3], n, 0)
    pos[:, 2] += lift
    pos[:, 0] += drift * np.arange(n) / FPS
    return RobotMotion(pos.astype(np.float32), np.repeat(qpos[None, 3:7], n, 0).astype(np.float32),
                       np.repeat(emb.nominal_dof()[None], n, 0).astype(np.float32), FPS, emb.joint_names, emb.name,
                       emb.spec_sha256)


def _human(emb, n: int, contacts: np.ndarray) -> HumanMotion:
    kp = np.repeat(emb.nominal_keypoints()[None], n, 0).astype(np.float32)
    return HumanMotion(kp, FPS, contacts=contacts)


def _mj(emb, rm: RobotMotion, points) -> np.ndarray:
    data = mujoco.MjData(emb.model)
    qpos = np.concatenate([rm.root_pos, rm.root_quat, rm.dof_pos], 1).astype(np.float64)
    return np.stack([mj_points(emb.model, qp, points, data) for qp in qpos])  # [T, P, 3]


def test_contact_feet_are_put_on_the_ground(mini):
    """A robot floating 5 cm above the ground while the left foot is in contact on frames 10-29 is lowered so
    that foot's lowest sole point is on the ground there (within 2 mm); before frame 10 the correction is held at
    its first value, so the whole clip comes down; the joints do not move (no support slide to fix)."""
    n = 40
    c = np.zeros((n, 2), bool)
    c[10:30, 0] = True
    start = _standing(mini, n, lift=0.05)
    out = refine(start, _human(mini, n, c), mini)
    nl, _ = mini.sole_counts
    soles = _mj(mini, out, mini.sole_points())
    low = soles[:, :nl, 2].min(-1)
    assert np.abs(low[12:28]).max() < 2e-3
    before = _mj(mini, start, mini.sole_points())[:, :nl, 2].min(-1)
    assert before.min() > 0.045
    np.testing.assert_allclose(out.root_pos[:, 2], start.root_pos[:, 2] - before, atol=2e-3)
    np.testing.assert_array_equal(out.extras["contacts"], c)
    assert br_sdk.evaluate(out, _human(mini, n, c), mini)["viol_pct"] == 0.0
    assert br_sdk.evaluate(start, _human(mini, n, c), mini)["viol_pct"] == 100.0


def test_a_drifting_root_is_moved_back_over_the_support_feet(mini):
    """Both feet in contact while the root drifts at 5 cm/s (slower than the support speed): the feet slide
    1.7 mm a frame; the root's horizontal correction alone stops them (MuJoCo FK), and no joint moves."""
    n = 60
    c = np.ones((n, 2), bool)
    start = _standing(mini, n, drift=0.05)
    out = refine(start, _human(mini, n, c), mini, RefineOptions(smoothing_s=0.0))
    assert out.extras["support"].all()
    assert _slide(mini, start) == pytest.approx(0.05 / FPS, rel=1e-3)
    assert _slide(mini, out) < 0.05 * _slide(mini, start)
    np.testing.assert_allclose(out.dof_pos, start.dof_pos, atol=1e-6)


def test_feet_sliding_apart_are_held_by_the_legs_only(mini):
    """The hips roll open while both feet are in contact, so the feet slide apart (the root correction, their
    mean, is zero): the lower-body IK holds them (several times less sliding, MuJoCo FK) and only DoF that move
    an ankle or foot keypoint and not the torso change, within their limits."""
    n = 60
    c = np.ones((n, 2), bool)
    start = _standing(mini, n)
    names = list(mini.joint_names)
    roll = 0.004 * np.arange(n)
    start.dof_pos[:, names.index("left_hip_roll")] += roll
    start.dof_pos[:, names.index("right_hip_roll")] -= roll
    out = refine(start, _human(mini, n, c), mini, RefineOptions(smoothing_s=0.0))
    assert out.extras["support"].all()
    assert _slide(mini, out) < 0.25 * _slide(mini, start)
    legs = (mini.fk.dof_moving([KEYPOINT_INDEX[k] for k in ("left_ankle", "left_foot", "right_ankle", "right_foot")])
            & ~mini.fk.dof_moving([KEYPOINT_INDEX["torso"]])).numpy()
    assert legs.any() and not legs.all()
    moved = np.abs(out.dof_pos - start.dof_pos).max(0) > 1e-6
    assert moved.any() and not (moved & ~legs).any()
    lim = mini.limits
    assert (out.dof_pos >= lim.lower - 1e-6).all() and (out.dof_pos <= lim.upper + 1e-6).all()


def _slide(emb, rm: RobotMotion) -> float:
    """Mean horizontal displacement per frame (m) of the two foot keypoints, by MuJoCo FK."""
    feet = [(emb.spec.keypoints[k].link, tuple(emb.spec.keypoints[k].offset)) for k in ("left_foot", "right_foot")]
    p = _mj(emb, rm, feet)[:, :, :2]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=-1).mean())


def test_without_contacts_nothing_changes_and_bad_input_is_refused(mini):
    n = 20
    start = _standing(mini, n, lift=0.1)
    out = refine(start, _human(mini, n, np.zeros((n, 2), bool)), mini)
    np.testing.assert_array_equal(out.root_pos, start.root_pos)
    np.testing.assert_array_equal(out.dof_pos, start.dof_pos)
    with pytest.raises(MotionError, match="frames"):
        refine(start, _human(mini, n + 1, np.zeros((n + 1, 2), bool)), mini)
    with pytest.raises(BrSdkError, match="refine"):
        refine(start, _human(mini, n, np.zeros((n, 2), bool)), mini, RefineOptions(support_speed=0.0))


def test_retarget_with_refine_grounds_the_feet(mini):
    """``br_sdk.retarget(..., refine=True)`` (IK here) returns the refined motion: Viol does not rise and the
    contacts it used are in the extras."""
    from br_sdk.human.generator import generate_clip

    human = generate_clip("walk", seed=1, duration=2.0)
    plain = br_sdk.retarget(human, mini, method="ik", clearance=False, plant_feet=False)
    refined = br_sdk.retarget(human, mini, method="ik", refine=True, clearance=False, plant_feet=False)
    assert refined.extras["contacts"].shape == (human.num_frames, 2)
    a, b = br_sdk.evaluate(plain, human, mini), br_sdk.evaluate(refined, human, mini)
    assert b["viol_pct"] <= a["viol_pct"] + 1e-9
    assert b["fs_mm_frame"] < a["fs_mm_frame"]


def test_level_feet_turns_pitched_support_feet_flat_onto_the_floor(mini):
    """Both ankles pitched 0.2 rad (toes down) while both feet support: with level_feet the sole links come back to
    their level nominal orientation (MuJoCo FK, within 1°) and the lowest sole point is on the floor (2 mm); without
    it they stay pitched."""
    n = 30
    start = _standing(mini, n)
    dof = start.dof_pos.copy()
    for side in ("left", "right"):
        dof[:, mini.joint_names.index(f"{side}_ankle")] = 0.2
    start = RobotMotion(start.root_pos, start.root_quat, dof, FPS, mini.joint_names, mini.name, mini.spec_sha256)
    human = _human(mini, n, np.ones((n, 2), bool))
    m, d = mini.model, mujoco.MjData(mini.model)
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, mini.spec.feet[s].link) for s in ("left", "right")]

    def tilt(rm):
        out = []
        for qp in np.concatenate([rm.root_pos, rm.root_quat, rm.dof_pos], 1).astype(np.float64):
            d.qpos[:] = qp
            mujoco.mj_kinematics(m, d)
            out.append([np.degrees(np.arccos(np.clip(d.xmat[b].reshape(3, 3)[2, 2], -1, 1))) for b in feet])
        return np.array(out)

    plain = refine(start, human, mini)
    level = refine(start, human, mini, RefineOptions(level_feet=True))
    assert tilt(plain).min() > 8.0
    assert tilt(level).max() < 1.0
    soles = _mj(mini, level, mini.sole_points())[..., 2]
    assert np.abs(soles.min(1)).max() < 2e-3
