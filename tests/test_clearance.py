"""The clearance stage (br_sdk.retargeting.clearance) and the collision checks it shares with playback
(br_sdk.robots.collisions), on the mini humanoid: contacts counted by plain MuJoCo (mj_forward on the embodiment's own
model), keypoints by MuJoCo FK."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

import br_sdk
from br_sdk.core.errors import BrSdkError
from br_sdk.core.motion_types import RobotMotion
from br_sdk.evaluation.metrics import mampjpe_per_frame
from br_sdk.evaluation.playback import kinematic_checks
from br_sdk.retargeting.clearance import ClearanceOptions, clear
from br_sdk.robots.collisions import collision_checker
from br_sdk.robots.embodiment import mj_points

FPS = 30.0
T = 40


@pytest.fixture
def mini(mini_spec):
    return br_sdk.register_robot(mini_spec)


def _motion(emb, dof: np.ndarray, root_z: np.ndarray | None = None) -> RobotMotion:
    n = len(dof)
    qpos = emb.nominal_qpos()
    root = np.repeat(qpos[None, :3], n, 0)
    if root_z is not None:
        root[:, 2] = root_z
    return RobotMotion(root, np.repeat(qpos[None, 3:7], n, 0), dof, FPS, emb.joint_names, emb.name, emb.spec_sha256)


def _mj_depths(emb, rm: RobotMotion, excluded: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Independent count: the embodiment's own model, mj_forward, deepest ground and self contact per frame (body
    pairs the checker excludes by definition left out unless ``excluded`` is False)."""
    m, d = emb.model, mujoco.MjData(emb.model)
    skip = set(collision_checker(emb).excluded) if excluded else set()
    name = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g])  # noqa: E731
    ground, selfpen = np.zeros(rm.num_frames), np.zeros(rm.num_frames)
    for t, q in enumerate(rm.qpos()):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        for c in d.contact[:d.ncon]:
            if tuple(sorted((name(c.geom1), name(c.geom2)))) in skip:
                continue
            on_ground = m.geom_bodyid[c.geom1] == 0 or m.geom_bodyid[c.geom2] == 0
            arr = ground if on_ground else selfpen
            arr[t] = max(arr[t], -c.dist)
    return ground, selfpen


def _keypoints(emb, rm: RobotMotion) -> np.ndarray:
    return np.stack([mj_points(emb.model, q, emb.keypoint_points()) for q in rm.qpos()])


def _legs_crossing(emb) -> RobotMotion:
    """Still for 10 frames, then both hips roll inwards to 0.09 rad and back over 20 frames, then still: the feet
    and shanks pass through each other mid-clip."""
    dof = np.repeat(emb.nominal_dof()[None], T, 0)
    roll = 0.09 * np.sin(np.linspace(0, np.pi, 20)) ** 2
    dof[10:30, emb.joint_names.index("left_hip_roll")] = -roll
    dof[10:30, emb.joint_names.index("right_hip_roll")] = roll
    return _motion(emb, dof)


def test_a_motion_that_needs_nothing_is_returned_unchanged(mini):
    rm = _motion(mini, np.repeat(mini.nominal_dof()[None], T, 0))
    out = clear(rm, mini)
    np.testing.assert_array_equal(out.dof_pos, rm.dof_pos)
    np.testing.assert_array_equal(out.root_pos, rm.root_pos)
    assert not out.extras["clearance_fixed"].any() and not out.extras["clearance_lift"].any()


def test_limbs_are_pulled_apart_and_untouched_frames_stay_as_they_were(mini):
    rm = _legs_crossing(mini)
    _, before = _mj_depths(mini, rm)
    assert before.max() > 0.015  # the feet are well inside each other mid-clip
    out = clear(rm, mini)
    _, after = _mj_depths(mini, out)
    assert after.max() <= ClearanceOptions().fix_depth + 1e-4
    assert kinematic_checks(out, mini)["self_collision_frames"] == 0
    # frames far from any contact keep their joints exactly
    far = np.convolve(before > 1e-4, np.ones(17), "same") == 0  # ≥ 8 frames away (the smoothing reaches 6)
    assert far.any()
    np.testing.assert_array_equal(out.dof_pos[far], rm.dof_pos[far])
    # a keypoint moves by about the interpenetration removed (plus the 3 mm gap), times the lever of the foot
    # keypoints below the contact about the hip (< 2): centimetres, not a leg swung away
    moved = np.linalg.norm(_keypoints(mini, out) - _keypoints(mini, rm), axis=-1).max(-1)
    assert moved.max() < 2 * (before.max() + ClearanceOptions().separation)
    assert out.extras["clearance_fixed"].sum() >= (before > ClearanceOptions().fix_depth).sum()
    # no new limit violation
    lim = mini.limits
    assert (out.dof_pos >= lim.lower - 1e-6).all() and (out.dof_pos <= lim.upper + 1e-6).all()


def test_a_sunken_stretch_is_lifted_smoothly_by_its_depth(mini):
    """Frames 35-44 of 80 are 3 cm too low: the root comes up by 3 cm there (± 1 mm allowed), the ends (beyond the
    envelope's reach, 18 frames at 30 fps) stay, MAMPJPE of the keypoints against the unsunk motion is unchanged
    (only the root moves), and the lift has no step."""
    n = 80
    z = np.full(n, mini.nominal_qpos()[2])
    sunk = z.copy()
    sunk[35:45] -= 0.03
    dof = np.repeat(mini.nominal_dof()[None], n, 0)
    rm = _motion(mini, dof, sunk)
    ground, _ = _mj_depths(mini, rm)
    assert ground[35:45].min() > 0.025
    out = clear(rm, mini)
    ground_after, _ = _mj_depths(mini, out)
    assert ground_after.max() <= ClearanceOptions().allowed_depth + 1e-4
    lift = out.extras["clearance_lift"]
    np.testing.assert_allclose(out.root_pos[:, 2] - rm.root_pos[:, 2], lift, atol=1e-6)
    assert np.all(lift[35:45] >= 0.03 - ClearanceOptions().allowed_depth - 1e-4)
    assert lift[:15].max() == 0 and lift[-15:].max() == 0
    assert np.abs(np.diff(lift)).max() < 0.01  # a ramp, not a 3 cm step
    ref = _motion(mini, dof, z)
    e = mampjpe_per_frame(_keypoints(mini, out), _keypoints(mini, ref))
    assert e.max() < 1e-3  # mm: the pose is the same, only higher


def test_one_leg_in_the_floor_is_lifted_by_its_joints_not_the_root(mini):
    """The left ankle pitches the toe 2-3 cm into the floor while the right foot stands on it: the root stays (the
    standing foot is not lifted off the floor), the left leg's joints bring the toe up."""
    n = 30
    dof = np.repeat(mini.nominal_dof()[None], n, 0)
    j = mini.joint_names.index("left_ankle")
    dof[:, j] = 0.25 * np.sin(np.linspace(0, np.pi, n)) ** 2
    rm = _motion(mini, dof)
    ground, _ = _mj_depths(mini, rm)
    assert ground.max() > 0.02
    out = clear(rm, mini)
    after, _ = _mj_depths(mini, out)
    assert after.max() <= ClearanceOptions().fix_depth + 1e-4
    assert out.extras["clearance_lift"].max() < 1e-3  # the root stays (within the allowed 1 mm)
    moved = np.abs(out.dof_pos - rm.dof_pos).max(0)
    left_leg = [i for i, name in enumerate(mini.joint_names) if name.startswith("left_") and
                any(k in name for k in ("hip", "knee", "ankle"))]
    assert moved[left_leg].max() > 0.05 and np.delete(moved, left_leg).max() < 0.01
    right_sole = _keypoints(mini, out)[:, br_sdk.KEYPOINTS.index("right_foot"), 2]
    np.testing.assert_allclose(right_sole, _keypoints(mini, rm)[:, br_sdk.KEYPOINTS.index("right_foot"), 2],
                               atol=2e-3)


def test_the_pipeline_applies_it_by_default_and_reports_it(mini):
    from br_sdk.human.generator import generate_clip
    from br_sdk.retargeting.pipeline import Retargeter, RetargetOptions

    human = generate_clip("walk", seed=0, duration=2.0)
    out, summary = Retargeter(mini, RetargetOptions(method="ik")).run(human)
    assert {"clearance_fixed_frames", "clearance_lift_max_mm", "clearance_s"} <= set(summary)
    checks = kinematic_checks(out, mini)
    assert checks["penetration_frames"] == 0 and checks["self_collision_frames"] == 0
    raw, summary_raw = Retargeter(mini, RetargetOptions(method="ik", clearance=False)).run(human)
    assert "clearance_s" not in summary_raw and "clearance_lift" not in raw.extras


def test_nominal_overlaps_are_excluded_and_named():
    """Atlas' pelvis mesh sits inside its torso mesh at the nominal pose: a description property, excluded."""
    from conftest import robot_or_skip

    emb = robot_or_skip("atlas")
    checker = collision_checker(emb)
    assert ("mtorso", "pelvis") in checker.excluded
    qpos = emb.nominal_qpos()
    rm = RobotMotion(qpos[None, :3].repeat(3, 0), qpos[None, 3:7].repeat(3, 0), emb.nominal_dof()[None].repeat(3, 0),
                     FPS, emb.joint_names, emb.name, emb.spec_sha256)
    doc = kinematic_checks(rm, emb)
    assert doc["self_collision_frames"] == 0
    assert "mtorso / pelvis" in doc["self_collision_excluded_pairs"]
    _, selfpen = _mj_depths(emb, rm, excluded=False)  # the plain model does see the overlap
    assert selfpen.min() > 0.01


@pytest.mark.parametrize("field,value", [("fix_depth", -1.0), ("iters", 0), ("rounds", 0), ("stride", 0),
                                         ("allowed_depth", 0.01)])
def test_bad_options_are_refused_by_name(mini, field, value):
    with pytest.raises(BrSdkError, match=field):
        clear(_motion(mini, np.repeat(mini.nominal_dof()[None], 3, 0)), mini, ClearanceOptions(**{field: value}))


def test_the_vectorised_checks_equal_mujoco_on_g1():
    """G1 (meshes, spheres, cylinders; no excluded pair): the closed-form / hull ground depths and the prefiltered self
    check equal plain MuJoCo contacts frame by frame (2 s of a generated reach, IK, no clearance)."""
    from br_sdk.human.generator import generate_clip

    emb = br_sdk.get_robot("unitree_g1")  # from a PyPI package: needs nothing beside the checkout
    checker = collision_checker(emb)
    assert checker.excluded == []
    rm = br_sdk.retarget(generate_clip("reach", seed=2, duration=2.0), emb, method="ik", clearance=False)
    rm.root_pos[:, 2] -= 0.02  # some frames in the ground as well
    ground, selfpen, _ = checker.depths(rm.qpos())
    want_ground, want_self = _mj_depths(emb, rm)
    assert want_ground.max() > 0.01 and want_self.max() > 0.005  # both checks have something to find
    np.testing.assert_allclose(ground, want_ground, atol=1e-6)
    np.testing.assert_allclose(selfpen, want_self, atol=1e-9)
    # a few frames at a time (a stream's case) take MuJoCo's own kinematics instead of the batched FK: same answer
    few = checker.depths(rm.qpos()[:5])
    np.testing.assert_allclose(few[0], ground[:5], atol=1e-6)
    np.testing.assert_allclose(few[1], selfpen[:5], atol=1e-9)


def test_the_broad_phase_keeps_every_frame_mujoco_finds_a_self_contact_on():
    """Random G1 poses (many contacts): every frame where plain MuJoCo finds a self-contact is one the checker's
    broad phase hands to MuJoCo, and the checker's depths equal MuJoCo's there."""
    emb = br_sdk.get_robot("unitree_g1")
    checker = collision_checker(emb)
    m, d = checker.model, mujoco.MjData(checker.model)
    rng = np.random.default_rng(1)
    qpos = np.repeat(emb.nominal_qpos()[None], 60, 0)
    qpos[:, 7:] += rng.normal(0.0, 0.5, (60, emb.dof))
    touching = set()
    for t, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if d.ncon:
            touching.add(t)
    pos, rot = checker._poses(qpos)
    assert len(touching) > 20
    assert set(checker.candidate_frames(pos, rot)) >= touching


def _surface_points(m: mujoco.MjModel, g: int, hull: np.ndarray | None) -> np.ndarray:
    """Points on geom g's surface (geom frame), computed apart from the capsule fit: a mesh's hull vertices, a
    box's corners, and for the round shapes points spread over their surface."""
    size = m.geom_size[g]
    kind = m.geom_type[g]
    rng = np.random.default_rng(g)
    u = rng.normal(size=(400, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        return hull
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return np.array(np.meshgrid(*[[-s, s] for s in size])).reshape(3, -1).T
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return size[0] * u
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return size[:3] * u
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return size[0] * u + np.sign(u[:, 2:3]) * np.array([0.0, 0.0, size[1]])
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:  # rims and side
        ang = rng.uniform(0, 2 * np.pi, 400)
        return np.c_[size[0] * np.cos(ang), size[0] * np.sin(ang), rng.uniform(-size[1], size[1], 400)]
    return np.zeros((0, 3))


@pytest.mark.parametrize("robot", ["unitree_g1", "unitree_h1", "booster_t1"])
def test_each_bounding_capsule_holds_its_geom(robot):
    """The broad phase's capsules contain their geoms: every surface point within the radius of the segment (and a
    primitive's capsule no larger than its bounding sphere)."""
    from br_sdk.robots.collisions import _segment_distance, bounding_capsule

    emb = br_sdk.get_robot(robot)
    checker = collision_checker(emb)
    m = checker.model
    for k, g in enumerate(checker.geoms):
        a, b, r = bounding_capsule(m, int(g), checker._hulls.get(k))
        pts = _surface_points(m, int(g), checker._hulls.get(k))
        if len(pts):
            d = _segment_distance(np.repeat(a[None], len(pts), 0), np.repeat(b[None], len(pts), 0), pts, pts)
            assert d.max() <= r + 1e-9, (robot, k)
        assert r <= m.geom_rbound[g] * 1.0001 + 1e-9 or m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
