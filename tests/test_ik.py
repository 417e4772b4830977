"""IK retargeting (retargeting.ik, br_sdk.retarget, evaluation.scores): round trips, MuJoCo replay, limits, caps."""
from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from br_sdk.core.errors import AssetError, BrSdkError
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.core.paths import BUILTIN_EMBODIMENTS
from br_sdk.evaluation import robot_checks as checks
from br_sdk.retargeting import ik
from br_sdk.retargeting.polish import polish
from br_sdk.robots.embodiment import random_configurations

BUILTIN = tuple(sorted(p.parent.name for p in BUILTIN_EMBODIMENTS.glob("*/embodiment.yaml")))


@pytest.fixture
def mini(mini_spec):
    from br_sdk.robots.embodiment import load_embodiment

    return load_embodiment(mini_spec)


def smooth_motion(emb, n: int, fps: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth in-limit robot motion starting at the nominal pose: root_pos [n,3], root_quat [n,4], dof [n,d].

    Each joint moves on the segment from the nominal angle towards a random in-limit angle (so it stays within
    the limits), at 0.2–0.8 Hz; the root walks forward while turning."""
    rng = np.random.default_rng(seed)
    u = random_configurations(emb, 1, seed)[0, 7:]
    nom = emb.nominal_dof()
    t = np.arange(n) / fps
    alpha = 0.25 * (1 - np.cos(2 * np.pi * rng.uniform(0.2, 0.8, emb.dof) * t[:, None]))
    dof = nom + alpha * (u - nom)
    yaw = 0.3 * t
    quat = np.stack([np.cos(yaw / 2), 0 * t, 0 * t, np.sin(yaw / 2)], axis=1)
    pos = np.stack([0.3 * t, 0.1 * t, emb.nominal_qpos()[2] + 0.02 * np.sin(t)], axis=1)
    return pos, quat, dof


def mj_keypoints(model: mujoco.MjModel, qpos: np.ndarray, points) -> np.ndarray:
    """[T, 18, 3] keypoints by MuJoCo's mj_kinematics (independent of the IK's own FK bookkeeping)."""
    data = mujoco.MjData(model)
    out = np.empty((len(qpos), len(points), 3))
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b, _ in points]
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for i, (b, (_, off)) in enumerate(zip(ids, points, strict=True)):
            out[t, i] = data.xpos[b] + data.xmat[b].reshape(3, 3) @ np.asarray(off)
    return out


# ------------------------------------------------------------------------------------------- round trips
def test_round_trip_mini(mini):
    pos, quat, dof = smooth_motion(mini, 90, 30.0)
    kp = mini.keypoints(pos, quat, dof)
    res = ik.solve_keypoints(mini, kp, 30.0)
    err = np.linalg.norm(mj_keypoints(mini.model, res.motion.qpos(), mini.keypoint_points()) - kp, axis=-1)
    assert err.mean() < 0.002
    assert res.residual_m.mean() < 0.002
    assert not res.hit_cap.any()
    # the solution is a valid configuration: joints within limits, unit quaternions
    lo, hi = mini.limits.lower, mini.limits.upper
    assert (res.motion.dof_pos >= lo - 1e-5).all() and (res.motion.dof_pos <= hi + 1e-5).all()
    np.testing.assert_allclose(np.linalg.norm(res.motion.root_quat, axis=1), 1.0, atol=1e-5)


@pytest.mark.parametrize("name", BUILTIN)
def test_round_trip_and_reachability_builtin(name, monkeypatch):
    """Each built-in robot: IK recovers the FK keypoints of a 1 s motion within 2 mm mean, and the reachability
    check passes. Robots whose assets are unavailable here are skipped."""
    from br_sdk.robots import registry

    if name not in registry.list_robots():
        pytest.skip(f"{name} is not registered here")
    try:
        emb = registry.get_robot(name)
    except AssetError as e:
        pytest.skip(f"{name}: assets unavailable ({e.line()})")
    pos, quat, dof = smooth_motion(emb, 30, 30.0, seed=1)
    kp = emb.keypoints(pos, quat, dof)
    res = ik.solve_keypoints(emb, kp, 30.0)
    err = np.linalg.norm(mj_keypoints(emb.model, res.motion.qpos(), emb.keypoint_points()) - kp, axis=-1)
    assert err.mean() < 0.002, f"{name}: mean keypoint error {err.mean() * 1000:.2f} mm"
    check = checks.check_reachability(emb)
    assert check.ok, check.detail
    assert check.value <= ik.REACHABILITY_TOL_M


def test_reachability_detects_unreachable_targets(mini):
    """The statistic is real: the robot's own FK keypoints are recovered, while a hand target 1 m beyond the
    arm's reach (the rest of the body held by its targets) stays far off."""
    errs = ik.reachability_errors(mini, n=4)
    assert errs.mean(axis=0).max() <= ik.REACHABILITY_TOL_M
    q = mini.nominal_qpos()
    y = mini.nominal_keypoints()
    y[ik.K["left_hand"]] += [0.0, 1.0, 0.0]
    res = ik.solve_keypoints(mini, y[None], 30.0, q_init=q)
    assert np.linalg.norm(res.keypoints[0, ik.K["left_hand"]] - y[ik.K["left_hand"]]) > 0.3


# -------------------------------------------------------------------------------------------- replay
def test_npz_replays_in_mujoco(mini, tmp_path):
    """Save → load the docs/design.md §7 npz, set qpos = concat in the robot's exported MJCF, mj_kinematics: the
    keypoints are the IK's."""
    pos, quat, dof = smooth_motion(mini, 40, 30.0, seed=3)
    res = ik.solve_keypoints(mini, mini.keypoints(pos, quat, dof), 30.0)
    path = res.motion.save(tmp_path / "m.npz")
    with np.load(path, allow_pickle=False) as d:
        assert {"root_pos", "root_quat", "dof_pos", "fps", "joint_names", "robot", "spec_sha256"} <= set(d.files)
        assert d["root_quat"].shape == (40, 4) and d["dof_pos"].shape == (40, mini.dof)
        assert str(d["robot"]) == mini.name and str(d["spec_sha256"]) == mini.spec_sha256
        assert tuple(d["joint_names"].tolist()) == mini.joint_names
        qpos = np.concatenate([d["root_pos"], d["root_quat"], d["dof_pos"]], axis=1).astype(np.float64)
    model = mujoco.MjModel.from_xml_path(str(mini.to_mjcf(tmp_path / "mini.xml")))
    names = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(1, model.njnt))
    assert names == mini.joint_names and model.nq == qpos.shape[1]
    replay = mj_keypoints(model, qpos, mini.keypoint_points())
    np.testing.assert_allclose(replay, res.keypoints, atol=2e-5)
    loaded = RobotMotion.load(path)
    assert loaded.extras["ik_hit_cap"].shape == (40,)


# --------------------------------------------------------------------------------------- limits and caps
def test_velocity_limits_respected_frame_to_frame(mini):
    """Targets that flip the arms between straight down and forward every 5 frames ask for more than the
    spec's 10 rad/s; the IK moves each joint at most v_max/fps per frame and the limit actually binds."""
    assert np.isfinite(mini.limits.velocity).all()
    nom = mini.nominal_qpos()
    up = nom.copy()
    for side in ("left", "right"):
        up[7 + mini.joint_names.index(f"{side}_shoulder_pitch")] = -1.4
        up[7 + mini.joint_names.index(f"{side}_elbow")] = -1.5
    poses = [nom if (t // 5) % 2 == 0 else up for t in range(30)]
    kp = np.stack([mini.keypoints(q[:3], q[3:7], q[7:]) for q in poses])
    fps = 30.0
    res = ik.solve_keypoints(mini, kp, fps)
    step = np.abs(np.diff(res.motion.dof_pos.astype(np.float64), axis=0))
    vmax = mini.limits.velocity / fps
    assert (step <= vmax + 1e-5).all()
    assert step.max() > 0.9 * vmax.max()  # the limit was active
    free = ik.solve_keypoints(mini, kp, fps, options=replace(ik.IKOptions(), velocity_limits=False))
    assert np.abs(np.diff(free.motion.dof_pos, axis=0)).max() > 1.5 * vmax.max()


def test_cap_hit_frames_are_reported(mini, tmp_path):
    pos, quat, dof = smooth_motion(mini, 30, 30.0, seed=2)
    kp = mini.keypoints(pos, quat, dof)
    kp[10:] += np.linspace(0, 0.3, 18)[:, None]  # distorted body: unreachable, still improving after 1 iteration
    res = ik.solve_keypoints(mini, kp, 30.0, options=replace(ik.IKOptions(), max_iters=1, first_frame_iters=1))
    assert res.hit_cap.sum() > 0
    assert (res.iterations[res.hit_cap] == 1).all()
    s = res.summary()
    assert s["cap_hit_frames"] == int(res.hit_cap.sum())
    assert s["cap_hit_frame_indices"] == np.flatnonzero(res.hit_cap).tolist()
    assert RobotMotion.load(res.motion.save(tmp_path / "c.npz")).extras["ik_hit_cap"].sum() == res.hit_cap.sum()
    relaxed = ik.solve_keypoints(mini, mini.keypoints(pos, quat, dof), 30.0)
    assert relaxed.hit_cap.sum() == 0


def test_targets_validated(mini):
    with pytest.raises(BrSdkError, match="shape"):
        ik.solve_keypoints(mini, np.zeros((5, 17, 3)), 30.0)
    bad = np.zeros((2, 18, 3))
    bad[1, 3, 0] = np.nan
    with pytest.raises(BrSdkError, match="NaN"):
        ik.solve_keypoints(mini, bad, 30.0)


def test_limb_collision_pairs_of_the_mini_robot(mini):
    """The pairs collision avoidance keeps apart exist and name bodies on both sides (what the option does is tested
    on G1 below: fewer interpenetrating frames, counted by MuJoCo)."""
    pairs = ik.limb_collision_pairs(mini)
    assert pairs and all(a and b for a, b in pairs)


# ------------------------------------------------------------------------------------ retarget / evaluate

def test_collision_avoidance_keeps_hands_out_of_the_legs_on_g1():
    """A generated reach whose hands pass the hips: with collision avoidance G1's IK has fewer frames with limbs
    interpenetrating > 1 cm, counted independently by MuJoCo's contacts (playback's kinematic checks)."""
    from dataclasses import replace

    import br_sdk
    from br_sdk.core.motion_types import HumanMotion
    from br_sdk.evaluation.playback import kinematic_checks
    from br_sdk.human.generator import generate_clip

    g1 = br_sdk.get_robot("unitree_g1")
    clip = generate_clip("reach", seed=0, duration=10.0)
    part = HumanMotion(clip.keypoints[30:60], clip.fps)  # the hands pass the hips here
    plain = ik.retarget_ik(part, g1).motion
    avoid = ik.retarget_ik(part, g1, options=replace(ik.IKOptions(), collision_avoidance=True)).motion
    before, after = kinematic_checks(plain, g1), kinematic_checks(avoid, g1)
    assert before["self_collision_frames"] >= 5
    assert after["self_collision_frames"] <= before["self_collision_frames"] // 3

def human_from_robot(emb, n: int = 60, fps: float = 30.0, seed: int = 0) -> tuple[HumanMotion, np.ndarray]:
    pos, quat, dof = smooth_motion(emb, n, fps, seed)
    kp = emb.keypoints(pos, quat, dof)
    return HumanMotion(keypoints=kp, fps=fps), np.concatenate([pos, quat, dof], axis=1)


def test_ik_targets_follow_eq4_and_scale_the_root(mini):
    """Targets keep eq. 4's link vectors (lengths ℓ^(r), directions of the human) and put the pelvis on the
    human's trajectory scaled by the leg-length ratio; the feet keep the human's ground height."""
    from br_sdk.core.keypoints import PARENTS
    from br_sdk.human.alignment import link_vectors

    human, _ = human_from_robot(mini)
    big = HumanMotion(keypoints=human.keypoints * 1.5, fps=human.fps)  # a human 1.5× the robot's size
    y = ik.ik_targets(big, mini)
    lv_y, lv_a = link_vectors(y), link_vectors(big.keypoints.astype(np.float64))
    np.testing.assert_allclose(np.linalg.norm(lv_y, axis=-1), np.broadcast_to(mini.scale_vector(), lv_y.shape[:2]),
                               atol=1e-4)
    cos = (lv_y * lv_a).sum(-1) / np.linalg.norm(lv_y, axis=-1) / np.linalg.norm(lv_a, axis=-1)
    assert cos.min() > 1 - 1e-6
    assert PARENTS[0] == -1
    pel = big.keypoints[:, 0].astype(np.float64)
    travel_y = y[:, 0, :2] - y[0, 0, :2]
    np.testing.assert_allclose(travel_y, (pel[:, :2] - pel[0, :2]) / 1.5, atol=1e-4)
    feet = [ik.K["left_foot"], ik.K["right_foot"]]
    np.testing.assert_allclose(np.median(y[:, feet, 2].min(-1)), np.median(big.keypoints[:, feet, 2].min(-1)),
                               atol=1e-5)


def test_retarget_and_evaluate_api(mini):
    import br_sdk

    human, qpos = human_from_robot(mini, n=45)
    rm = br_sdk.retarget(human, mini, method="ik", clearance=False, plant_feet=False)  # the IK's own output
    assert isinstance(rm, RobotMotion) and rm.num_frames == 45 and rm.fps == 30.0
    assert rm.joint_names == mini.joint_names and rm.robot == mini.name
    m = br_sdk.evaluate(rm, human, mini)
    assert m["mampjpe_mm"] < 2.0 and m["fail65_pct"] == 0.0 and m["fail100_pct"] == 0.0
    # the ground truth motion itself scores ~0 (the human *is* this robot: eq. 4 and root scaling are identity)
    truth = RobotMotion(qpos[:, :3], qpos[:, 3:7], qpos[:, 7:], 30.0, mini.joint_names, mini.name)
    mt = br_sdk.evaluate(truth, human, mini)
    assert mt["mampjpe_mm"] < 0.01 and mt["rte_mm"] < 0.01 and mt["accel_mm_frame2"] < 0.01
    with pytest.raises(BrSdkError, match=r"no decoder for 'mini_humanoid'.*br-sdk adapt mini_humanoid"):
        br_sdk.retarget(human, mini, method="decoder")
    with pytest.raises(BrSdkError, match="unknown method"):
        br_sdk.retarget(human, mini, method="magic")
    short = HumanMotion(keypoints=human.keypoints[:10], fps=30.0)
    with pytest.raises(BrSdkError, match="frames"):
        br_sdk.evaluate(rm, short, mini)


def test_polish_closes_the_gap_from_a_poor_warm_start(mini):
    """From a perturbed start, batched Gauss-Newton steps bring the keypoints (MuJoCo FK) close to the targets;
    more steps do better, joints stay within their limits, and no frame ends worse than it started."""
    pos, quat, dof = smooth_motion(mini, 60, 30.0, seed=2)
    kp = mini.keypoints(pos, quat, dof)
    rng = np.random.default_rng(0)
    slow = np.sin(np.arange(len(dof)) / 30.0 * 2.0)[:, None]  # a smooth error, like a decoder's
    start = RobotMotion(pos + 0.02 * slow * rng.normal(size=3), quat,
                        dof + 0.15 * rng.normal(size=dof.shape[1]) * (0.5 + 0.5 * slow), 30.0,
                        mini.joint_names, mini.name, mini.spec_sha256)
    pts = mini.keypoint_points()

    def err(m: RobotMotion) -> float:
        qpos = np.concatenate([m.root_pos, m.root_quat, m.dof_pos], 1)
        return float(np.linalg.norm(mj_keypoints(mini.model, qpos, pts) - kp, axis=-1).mean())

    e0 = err(start)
    one, many = polish(start, kp, mini, 1), polish(start, kp, mini, 10)
    assert err(one) < 0.7 * e0
    assert err(many) <= err(one) + 1e-9
    assert err(many) < 0.005
    lim = mini.limits
    assert (many.dof_pos >= lim.lower - 1e-6).all() and (many.dof_pos <= lim.upper + 1e-6).all()
    # a start that is already exact is kept as it is
    exact = RobotMotion(pos, quat, dof, 30.0, mini.joint_names, mini.name, mini.spec_sha256)
    again = polish(exact, kp, mini, 3)
    assert err(again) < 1e-4
    with pytest.raises(BrSdkError, match="shape"):
        polish(start, kp[:10], mini, 2)


def test_polish_above_a_threshold_works_on_the_missed_frames_only(mini):
    """frames_above selects the frames whose keypoints (MuJoCo FK) miss the targets beyond the threshold after
    removing their mean offset (a pure shift selects nothing), grown by DILATE_S; polish with that mask
    improves them and leaves frames beyond the smoothing's reach exactly as they were."""
    from br_sdk.retargeting.pipeline import retarget
    from br_sdk.retargeting.polish import DILATE_S, frames_above

    pos, quat, dof = smooth_motion(mini, 90, 30.0, seed=4)
    kp = mini.keypoints(pos, quat, dof)
    bent = dof.copy()
    bent[40:50] += 0.3  # ten frames with every joint 0.3 rad off
    start = RobotMotion(pos, quat, bent, 30.0, mini.joint_names, mini.name, mini.spec_sha256)
    pts = mini.keypoint_points()
    qpos = np.concatenate([pos, quat, bent], 1)
    x = mj_keypoints(mini.model, qpos, pts)
    r = x - kp
    miss = 1000 * np.linalg.norm(r - r.mean(1, keepdims=True), axis=-1).mean(-1)  # mm, independent of the FK used
    tau = 0.5 * miss[40:50].min()
    assert miss[:40].max() < 1e-3 and miss[50:].max() < 1e-3 and tau > 5
    sel = frames_above(start, kp, mini, tau)
    k = round(DILATE_S * 30)
    np.testing.assert_array_equal(np.flatnonzero(sel), np.arange(40 - k, 50 + k))
    shifted = kp + np.array([0.3, -0.2, 0.1])
    assert not frames_above(RobotMotion(pos, quat, dof, 30.0, mini.joint_names, mini.name, mini.spec_sha256),
                            shifted, mini, 1.0).any()
    out = polish(start, kp, mini, 5, frames=sel)
    np.testing.assert_array_equal(out.extras["polish_solved"], sel)
    np.testing.assert_array_equal(polish(start, kp, mini, 5, above_mm=tau).dof_pos, out.dof_pos)
    far = np.r_[0:30, 60:90]
    np.testing.assert_allclose(out.dof_pos[far], bent[far], atol=1e-6)
    np.testing.assert_allclose(out.root_pos[far], pos[far], atol=1e-6)
    got = mj_keypoints(mini.model, np.concatenate([out.root_pos, out.root_quat, out.dof_pos], 1), pts)
    assert np.linalg.norm(got - kp, axis=-1).mean(-1)[42:48].max() < 0.2 * miss[42:48].min() / 1000
    with pytest.raises(BrSdkError, match="frames"):
        polish(start, kp, mini, 2, frames=sel[:10])
    with pytest.raises(BrSdkError, match="polish_above_mm"):
        retarget(HumanMotion(kp.astype(np.float32), 30.0), mini, method="ik", polish_above_mm=30)


def test_keyframe_polish_solves_keyframes_and_interpolates_between(mini):
    """keyframe_polish: every ``every``-th frame (and the last) is exactly kernels.gauss_newton's result for that
    frame; between keyframes the joint, root-position and root-rotation (rotation vector) corrections follow a natural
    cubic spline through the keyframes' (scipy's, here); every=1 equals kernels.gauss_newton on all frames; the
    keypoints (MuJoCo FK) end closer to the targets than the start."""
    import torch
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation

    from br_sdk.core.rotations import quat_to_matrix
    from br_sdk.retargeting.polish import keyframe_polish
    from br_sdk.solve import kernels
    from br_sdk.solve.weights import Weights

    def gauss_newton(p, r, qq, yy, emb, iters, wts):  # the kernel on torch tensors, float32 out
        out = kernels.gauss_newton(emb.fk, p.numpy(), r.numpy(), qq.numpy(), yy.numpy(), iters, wts)
        return (*(torch.from_numpy(v).float() for v in out[:3]), out[3])

    pos, quat, dof = smooth_motion(mini, 23, 30.0, seed=5)
    kp = mini.keypoints(pos, quat, dof)
    slow = np.sin(np.arange(23) / 30.0 * 3.0)[:, None]
    bent = dof + 0.2 * slow  # a slowly changing error, like a decoder's
    p0 = torch.tensor(pos + 0.01 * slow, dtype=torch.float32)
    r0 = quat_to_matrix(torch.tensor(quat, dtype=torch.float32))
    q0 = torch.tensor(bent, dtype=torch.float32)
    y = torch.tensor(kp, dtype=torch.float32)
    w = Weights.of(mini)
    p, r, q = keyframe_polish(p0, r0, q0, y, mini, 2, 4, w)
    keys = [0, 4, 8, 12, 16, 20, 22]
    pk, rk, qk, _ = gauss_newton(p0[keys], r0[keys], q0[keys], y[keys], mini, 2, w)
    torch.testing.assert_close(q[keys], qk, atol=1e-6, rtol=0)
    torch.testing.assert_close(p[keys], pk, atol=1e-6, rtol=0)
    torch.testing.assert_close(r[keys], rk, atol=1e-5, rtol=0)
    lo, hi = w.lo, w.hi
    dq = CubicSpline(keys, (qk - q0[keys]).numpy(), axis=0, bc_type="natural")
    dp = CubicSpline(keys, (pk - p0[keys]).numpy(), axis=0, bc_type="natural")
    dw = CubicSpline(keys, np.stack([Rotation.from_matrix((rk[i] @ r0[k].T).double().numpy()).as_rotvec()
                                     for i, k in enumerate(keys)]), axis=0, bc_type="natural")
    for t in (1, 6, 13, 21):
        np.testing.assert_allclose(q[t].numpy(), np.clip(bent[t] + dq(t), lo, hi), atol=1e-5)
        np.testing.assert_allclose(p[t].numpy(), pos[t] + 0.01 * slow[t] + dp(t), atol=1e-5)
        want_r = Rotation.from_rotvec(dw(t)).as_matrix() @ r0[t].double().numpy()
        np.testing.assert_allclose(r[t].double().numpy(), want_r, atol=1e-5)
    every = keyframe_polish(p0, r0, q0, y, mini, 2, 1, w)
    torch.testing.assert_close(every[2], gauss_newton(p0, r0, q0, y, mini, 2, w)[2], atol=1e-6, rtol=0)
    pts = mini.keypoint_points()

    def err(pp: torch.Tensor, rr: torch.Tensor, qq: torch.Tensor) -> float:
        wxyz = Rotation.from_matrix(rr.double().numpy()).as_quat()[:, [3, 0, 1, 2]]
        qpos = np.concatenate([pp.numpy(), wxyz, qq.numpy()], 1)
        return float(np.linalg.norm(mj_keypoints(mini.model, qpos, pts) - kp, axis=-1).mean())

    assert err(p, r, q) < 0.3 * err(p0, r0, q0)


def test_backward_repair_removes_a_branch_jump_at_a_straight_elbow():
    """Atlas stands with straight elbows whose twist (``arm_ely``) sits at a joint limit: the keypoints leave the twist
    free, the forward pass keeps the nominal 0, and when the squat's arms bend it jumps ~1.5 rad at the speed
    limit. Re-solved backwards from the jump, the arms take the bent branch from the first frame: no frame moves a
    joint at its speed limit, and the keypoints are no further off. Without the repair the jump is there (the test
    can fail)."""
    import br_sdk
    from br_sdk.human.generator import generate_clip

    try:
        atlas = br_sdk.get_robot("atlas")
    except AssetError as e:
        pytest.skip(f"atlas: description not available here ({e.problem})")
    clip = generate_clip("squat", seed=1, duration=3.0)
    y = ik.ik_targets(clip, atlas)
    solver = ik.IKSolver(atlas)
    without = ik.solve_keypoints(atlas, y, clip.fps, options=replace(ik.IKOptions(), backward_repair=0.0))
    assert ik.saturated_runs(solver, without.motion.qpos(), clip.fps), "the forward pass jumps"
    res = ik.solve_keypoints(atlas, y, clip.fps)
    assert ik.saturated_runs(solver, res.motion.qpos(), clip.fps) == []
    step = np.abs(np.diff(res.motion.dof_pos, axis=0)) * clip.fps
    assert (step <= atlas.limits.velocity * (1 + 1e-6)).all()
    assert res.residual_m.mean() <= without.residual_m.mean() + 1e-4
    ely = atlas.joint_names.index("l_arm_ely")
    assert res.motion.dof_pos[0, ely] > 1.0 and without.motion.dof_pos[0, ely] < 0.1


def test_saturated_runs_by_hand(mini):
    """Runs of frames that move a joint at ≥ 98 % of its speed limit, as (frame before, last frame)."""
    solver = ik.IKSolver(mini)
    j = int(np.flatnonzero(solver.has_velocity)[0])
    fps = 30.0
    q = np.tile(mini.nominal_qpos(), (8, 1))
    step = solver.velocity[j] / fps
    q[3:6, 7 + j] = q[2, 7 + j] + step * np.arange(1, 4)  # frames 3, 4, 5 move at the limit
    q[6:, 7 + j] = q[5, 7 + j] + 0.5 * step  # frame 6 at half of it
    assert ik.saturated_runs(solver, q, fps) == [(2, 5)]
