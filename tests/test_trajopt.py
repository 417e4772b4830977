"""The dynamics stage (br_sdk.physics.pin_model, br_sdk.physics.trajopt) against MuJoCo, computed independently."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

import br_sdk
from br_sdk.core.errors import AssetError
from br_sdk.robots.embodiment import random_configurations

pin = pytest.importorskip("pinocchio", reason="the physics extra (pin) is not installed")
pytest.importorskip("crocoddyl", reason="the physics extra (crocoddyl) is not installed")

from br_sdk.physics.pin_model import (  # noqa: E402
    ROOT_JOINT,
    build_pin_robot,
    q_from_mujoco,
    q_to_mujoco,
    v_from_mujoco,
    v_to_mujoco,
    velocity_map,
)


def _robot(name: str):
    try:
        return br_sdk.get_robot(name)
    except AssetError as e:
        pytest.skip(f"{name}: description not available here ({e.problem})")


@pytest.mark.parametrize("name", br_sdk.list_robots())
def test_model_parity_with_mujoco(name):
    """FK of every body, the joint-space mass matrix (armature included), bias forces and the total mass equal
    MuJoCo's at random configurations and velocities, through the q / v conventions' converters."""
    emb = _robot(name)
    rob = build_pin_robot(emb)
    model, m = rob.model, emb.model
    assert model.names[1] == ROOT_JOINT and model.nq == m.nq and model.nv == m.nv
    assert rob.mass == pytest.approx(float(m.body_subtreemass[0]), rel=1e-6)
    data, d = model.createData(), mujoco.MjData(m)
    rng = np.random.default_rng(1)
    for qpos in random_configurations(emb, 3, seed=2):
        qvel = rng.normal(size=m.nv)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        q, v = q_from_mujoco(qpos), v_from_mujoco(qpos, qvel)
        np.testing.assert_allclose(q_to_mujoco(q), qpos, atol=1e-15)
        np.testing.assert_allclose(v_to_mujoco(qpos, v), qvel, atol=1e-12)
        pin.framesForwardKinematics(model, data, q)
        for b in range(1, m.nbody):
            fid = model.getFrameId(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b), pin.FrameType.BODY)
            np.testing.assert_allclose(data.oMf[fid].translation, d.xpos[b], atol=1e-9)
            np.testing.assert_allclose(data.oMf[fid].rotation, d.xmat[b].reshape(3, 3), atol=1e-9)
        t = velocity_map(qpos)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        mass = pin.crba(model, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        scale = np.abs(full).max()
        np.testing.assert_allclose(mass, t.T @ full @ t, atol=2e-4 * scale)
        # bias: MuJoCo's qacc = 0 is Pinocchio's a = T⁻¹(−Ṫ v): the root's linear rows gain −ω × v_local
        a = np.zeros(m.nv)
        a[:3] = -np.cross(v[3:6], v[:3])
        bias = pin.rnea(model, data, q, v, a)
        np.testing.assert_allclose(bias, t.T @ d.qfrc_bias, atol=2e-4 * max(1.0, np.abs(d.qfrc_bias).max()))
    np.testing.assert_allclose(model.armature, m.dof_armature)
    np.testing.assert_allclose(model.damping, m.dof_damping)


@pytest.mark.parametrize("name", br_sdk.list_robots())
def test_sole_frames_sit_on_the_contact_points(name):
    """Each sole frame's origin is the centre of its foot's contact points (MuJoCo FK of the spec's points), its
    z axis their plane's normal, pointing up at the nominal pose."""
    emb = _robot(name)
    rob = build_pin_robot(emb)
    qpos = emb.nominal_qpos()
    soles = emb.soles(qpos[None, :3], qpos[None, 3:7], qpos[None, 7:])[0].astype(np.float64)  # [P, 3]
    data = rob.model.createData()
    pin.framesForwardKinematics(rob.model, data, q_from_mujoco(qpos))
    n_left = emb.sole_counts[0]
    for sole, pts in zip(rob.soles, (soles[:n_left], soles[n_left:]), strict=True):
        frame = data.oMf[sole.frame]
        np.testing.assert_allclose(frame.translation, pts.mean(axis=0), atol=2e-4)  # float32 FK of the points
        assert frame.rotation[2, 2] > 0.9
        if len(pts) >= 3:
            np.testing.assert_allclose((pts - pts.mean(axis=0)) @ frame.rotation[:, 2], 0.0, atol=2e-3)
        world = frame.translation + sole.points @ frame.rotation.T
        np.testing.assert_allclose(world, pts, atol=2e-4)


# ------------------------------------------------------------------------------------------------ the stage
from br_sdk.core.motion_types import RobotMotion  # noqa: E402
from br_sdk.physics import trajopt  # noqa: E402

G1 = "unitree_g1"


def _standing(emb, seconds: float = 1.0, lift: float = 0.0, fps: float = 30.0) -> RobotMotion:
    q = emb.nominal_qpos()
    t = round(seconds * fps) + 1
    root = np.tile(q[:3], (t, 1))
    root[:, 2] += lift
    return RobotMotion(root, np.tile(q[3:7], (t, 1)), np.tile(q[7:], (t, 1)), fps, emb.joint_names, emb.name,
                       emb.spec_sha256)


@pytest.fixture(scope="module")
def g1():
    try:
        return br_sdk.get_robot(G1)
    except AssetError as e:
        pytest.skip(f"{G1}: description not available here ({e.problem})")


@pytest.fixture(scope="module")
def standing(g1):
    ref = _standing(g1)
    return ref, trajopt.optimise(ref, g1)


def test_standing_pose_stays_put_and_carries_its_weight(g1, standing):
    """A statically balanced pose comes back within 1 mm / 0.5°, both soles carrying the weight between them."""
    ref, res = standing
    assert res.ok, res.reason
    assert res.support.all()
    np.testing.assert_allclose(res.motion.root_pos, ref.root_pos, atol=1e-3)
    assert np.degrees(np.abs(res.motion.dof_pos - ref.dof_pos).max()) <= 0.5
    assert np.degrees(2 * np.arccos(np.clip(np.abs((res.motion.root_quat * ref.root_quat).sum(1)), 0, 1)).max()) <= 0.5
    weight = float(g1.model.body_subtreemass[0]) * 9.81
    np.testing.assert_allclose(res.wrench[..., 2].sum(1), weight, rtol=0.02)
    assert res.motion.joint_torque.shape == (ref.num_frames, g1.dof)
    assert res.motion.contact_force.shape == (ref.num_frames, 2, 6)
    assert res.limits.ok and res.limits.torque_ratio_max < 1
    assert res.deviation["keypoint_p90_mm"] <= 1.0 and res.deviation["root_max_m"] <= 1e-3


def test_floating_reference_comes_back_to_the_floor(g1):
    """A reference 10 cm above the floor: the output's soles stand on z = 0 (MuJoCo FK of the spec's points) and
    the ground carries the weight."""
    ref = _standing(g1, seconds=0.5, lift=0.10)
    res = trajopt.optimise(ref, g1)
    assert res.ok, res.reason
    assert res.floor == pytest.approx(0.10, abs=2e-3)
    m = res.motion
    soles = g1.soles(m.root_pos, m.root_quat, m.dof_pos)  # [T, P, 3]
    np.testing.assert_allclose(soles[..., 2], 0.0, atol=3e-3)
    weight = float(g1.model.body_subtreemass[0]) * 9.81
    np.testing.assert_allclose(res.wrench[..., 2].sum(1), weight, rtol=0.05)


def test_feet_stay_on_the_floor_on_a_robot_without_ankle_roll():
    """H1's legs have five joints, so its contacts are damped (``contact_damping``): standing 2 s, the supporting soles
    stay within 2 mm of the floor and the root within 5 mm of the reference (with the damping of before, 0.5 / m, and
    Baumgarte gains of 4 g / L, the robot sank 6.5 cm while the stage reported success)."""
    try:
        h1 = br_sdk.get_robot("unitree_h1")
    except AssetError as e:
        pytest.skip(f"unitree_h1: description not available here ({e.problem})")
    ref = _standing(h1, seconds=2.0)
    res = trajopt.optimise(ref, h1)
    assert res.ok, res.reason
    assert res.limits.support_height_max <= 2e-3
    np.testing.assert_allclose(res.motion.root_pos, ref.root_pos, atol=5e-3)


def test_inverse_dynamics_of_the_output_closes_without_help(g1, standing):
    """MuJoCo's inverse dynamics of the stored motion, torques and contact wrenches (contacts disabled) leaves no
    force or moment on the free joint, and the torques stay within the effort limits."""
    res = standing[1]
    check = trajopt.inverse_dynamics_check(g1, res).summary()
    assert check["residual_force_p95"] <= 0.05
    assert check["residual_moment_p95"] <= 0.05
    assert check["torque_ratio_max"] <= 1.0
    assert check["joint_residual_max"] <= 1e-3


def test_the_check_sees_a_wrong_wrench(g1, standing):
    """The check is not vacuous: half the vertical contact force missing shows as ~half the weight of residual."""
    res = standing[1]
    bad = trajopt.TrajoptResult(**{**res.__dict__, "wrench": res.wrench * np.array([1, 1, 0.5, 1, 1, 1])})
    check = trajopt.inverse_dynamics_check(g1, bad).summary()
    assert check["residual_force_p95"] == pytest.approx(0.5, abs=0.05)


def test_limit_barrier_costs_half_the_squared_excess_over_sigma(g1):
    """The joint-range and joint-speed barriers cost ½ (excess / σ)² (σ = sigma_limit, in rad and rad/s ·
    sqrt(L / g)), computed here by hand: crocoddyl's weighted barrier squares its weights, so a weight of 1/σ² would
    make it ½ (excess / σ²)² — 10⁴ times stiffer at σ = 0.01 rad, and ill-conditioned enough to stall box-FDDP."""
    import math

    ref = _standing(g1, seconds=0.1)
    opt = trajopt.TrajoptOptions()
    rob = build_pin_robot(g1)
    p = trajopt._prepare(ref, g1, rob, opt, 0.0, np.ones((ref.num_frames, 2), dtype=bool))
    model = trajopt._knot_model(p, 0, opt, False, 3)
    data = model.createData()
    nq, nv = rob.model.nq, rob.model.nv
    j = int(np.argmax(np.isfinite(g1.limits.upper) & (g1.limits.velocity > 0)))
    x = p.x_ref[0].copy()
    x[7 + j] = g1.limits.upper[j] + 0.02
    x[nq + 6 + j] = g1.limits.velocity[j] + 0.5
    model.calc(data, x, np.zeros(g1.dof))
    cost = data.differential.costs.costs.todict()["limits"].cost
    sigma_v = opt.sigma_limit * math.sqrt(rob.gravity / rob.leg_length)
    assert cost == pytest.approx(0.5 * (0.02 / opt.sigma_limit) ** 2 + 0.5 * (0.5 / sigma_v) ** 2, rel=1e-6)
    assert nv == 6 + g1.dof


def test_short_walk_is_dynamically_consistent(g1):
    """A generated 1.5 s walk retargeted by IK: every window solved, MuJoCo's inverse dynamics of the output within
    the stage's bounds (root force p95 ≤ 0.05 m·g, moment p95 ≤ 0.05 m·g·L, torque ÷ limit ≤ 1), feet alternating."""
    from br_sdk.human.generator import generate_clip

    ref = br_sdk.retarget(generate_clip("walk", seed=0, duration=1.5), g1, method="ik")
    # the solution is ~44 mm from this reference (keypoint p90) on an AVX2 machine, near the default gate of 50 mm;
    # this test judges the dynamics, so the gate is opened (test_a_solution_far_from_the_reference... judges it)
    res = trajopt.optimise(ref, g1, trajopt.TrajoptOptions(max_deviation_mm=1e3))
    assert res.ok, res.reason
    assert 0 < res.deviation["keypoint_p90_mm"] < 1e3
    assert (~res.support).any(axis=0).any(), "the walk has swing phases"
    check = trajopt.inverse_dynamics_check(g1, res).summary()
    assert check["residual_force_p95"] <= 0.05 and check["residual_moment_p95"] <= 0.05
    assert check["torque_ratio_max"] <= 1.0 + 1e-6
    assert res.limits.torque_ratio_max <= 1.0 + 1e-6
    assert res.limits.swing_depth_max <= 5e-3, "a swinging sole went below the floor"
    assert res.motion.extras["physics_ok"]


def test_failed_window_keeps_the_kinematic_reference(g1):
    """A solve that cannot close its gaps (one iteration, no rollout drift allowed) leaves the motion as it was,
    flagged."""
    ref = _standing(g1, seconds=0.3)
    ref.dof_pos[:, :] += 0.2 * np.sin(2 * np.pi * 3 * np.arange(ref.num_frames) / ref.fps)[:, None]
    opt = trajopt.TrajoptOptions(max_iters=1, retry_iters=0, gap_tol=1e-12, drift_tol=1e-12)
    res = trajopt.optimise(ref, g1, opt)
    assert not res.ok and "window at 0.00 s" in res.reason
    np.testing.assert_array_equal(res.motion.root_pos, ref.root_pos)
    np.testing.assert_array_equal(res.motion.dof_pos, ref.dof_pos)
    assert res.motion.joint_torque is None and not res.motion.extras["physics_ok"]
    assert res.summary()["ok"] is False


def test_a_solution_far_from_the_reference_keeps_the_reference(g1):
    """A solved clip whose output is farther from the reference than ``max_deviation_mm`` keeps the kinematic motion
    and says how far it was: standing with the arms swinging 0.3 rad at 1 Hz is solved a little off (the default
    keeps it), and refused at a threshold below that."""
    ref = _standing(g1, seconds=0.6)
    arms = [i for i, n in enumerate(g1.joint_names) if "shoulder" in n or "elbow" in n]
    ref.dof_pos[:, arms] += 0.3 * np.sin(2 * np.pi * np.arange(ref.num_frames) / ref.fps)[:, None]
    solved = trajopt.optimise(ref, g1)
    assert solved.ok, solved.reason
    off = solved.deviation["keypoint_p90_mm"]
    assert 0.2 < off < trajopt.TrajoptOptions().max_deviation_mm
    res = trajopt.optimise(ref, g1, trajopt.TrajoptOptions(max_deviation_mm=0.5 * off))
    assert not res.ok and "mm from the reference" in res.reason and "max_deviation_mm" in res.reason
    assert res.deviation == solved.deviation and res.limits is not None
    np.testing.assert_array_equal(res.motion.dof_pos, ref.dof_pos)
    assert res.motion.joint_torque is None and not res.motion.extras["physics_ok"]


def test_a_failing_window_gets_more_iterations_from_where_it_stopped(g1):
    """One iteration cannot track a 1 Hz, 0.05 rad sway of every joint (its rollout diverges): the window fails
    without retry iterations and is solved, gap-free, with them."""
    ref = _standing(g1, seconds=0.6)
    ref.dof_pos[:, :] += 0.05 * np.sin(2 * np.pi * np.arange(ref.num_frames) / ref.fps)[:, None]
    fails = trajopt.optimise(ref, g1, trajopt.TrajoptOptions(max_iters=1, retry_iters=0))
    assert not fails.ok and fails.windows[0]["iterations"] == 1
    # the legs sway under planted feet: no motion is near this reference, so only the retry is judged here
    res = trajopt.optimise(ref, g1, trajopt.TrajoptOptions(max_iters=1, retry_iters=40, max_deviation_mm=1e3))
    assert res.ok, res.reason
    assert 1 < res.windows[0]["iterations"] <= 41 and res.windows[0]["gap"] <= 1e-3
    assert trajopt.inverse_dynamics_check(g1, res).summary()["residual_force_p95"] <= 0.05


def test_robot_motion_file_keeps_torques_and_forces(tmp_path, g1):
    """joint_torque [T, d] and contact_force [T, 2, 6] are saved and loaded as fields (not extras); wrong shapes are
    refused naming the field."""
    from br_sdk.core.errors import MotionError

    ref = _standing(g1, seconds=0.1)
    t = ref.num_frames
    tau = np.arange(t * g1.dof, dtype=np.float32).reshape(t, g1.dof)
    force = np.ones((t, 2, 6), dtype=np.float32)
    m = RobotMotion(ref.root_pos, ref.root_quat, ref.dof_pos, ref.fps, ref.joint_names, ref.robot,
                    joint_torque=tau, contact_force=force)
    back = RobotMotion.load(m.save(tmp_path / "m.npz"))
    np.testing.assert_array_equal(back.joint_torque, tau)
    np.testing.assert_array_equal(back.contact_force, force)
    assert "joint_torque" not in back.extras
    assert RobotMotion.load(ref.save(tmp_path / "k.npz")).joint_torque is None
    with pytest.raises(MotionError, match="contact_force"):
        RobotMotion(ref.root_pos, ref.root_quat, ref.dof_pos, ref.fps, ref.joint_names, ref.robot,
                    contact_force=np.ones((t, 6)))


def test_retarget_physics_option_runs_the_stage_last(g1):
    """``br_sdk.retarget(..., physics=True)`` ends with the dynamics stage: torques and forces in the output."""
    from br_sdk.human.generator import generate_clip

    out = br_sdk.retarget(generate_clip("walk", seed=0, duration=0.5), g1, method="ik", physics=True)
    assert out.joint_torque is not None or not out.extras["physics_ok"]
    assert "physics_ok" in out.extras


def test_cli_retarget_physics_json(capsys, g1, tmp_path):
    """``br-sdk retarget --physics --json``: one JSON document with the stage's summary; the file has the torques
    and contact forces when it solved, and says whether it did."""
    import json

    from br_sdk.cli import main
    from br_sdk.human.generator import generate_clip
    from br_sdk.human.npz import save_motion_npz

    src = save_motion_npz(generate_clip("walk", seed=0, duration=0.5), tmp_path / "walk.npz")
    out = tmp_path / "x.npz"
    rc = main(["retarget", str(src), "--robot", G1, "--method", "ik", "--physics", "--out", str(out), "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    doc = json.loads(captured.out)
    ph = doc["physics"]
    assert {"ok", "reason", "windows", "limits", "seconds_per_motion_s", "threads", "max_iters"} <= set(ph)
    motion = RobotMotion.load(out)
    assert bool(motion.extras["physics_ok"]) == ph["ok"]
    assert (motion.joint_torque is not None) == ph["ok"]


def test_friction_figures_by_hand():
    """Ratio and absolute excess of the friction cone on hand-made wrenches (m·g = 100 N, μ = 0.5): a loaded sole at
    30 N tangential on 40 N normal (ratio 1.5, excess 10 N = 0.1 m·g), a nearly unloaded one at 0.5 N on 0.5 N
    (below 1 % of the weight: no ratio, excess 0.25 N), and a swing sole's wrench ignored."""
    from br_sdk.physics.trajopt import friction_figures

    w = np.zeros((2, 2, 6))
    w[0, 0, :3] = [18.0, 24.0, 40.0]  # |F_t| = 30
    w[1, 1, :3] = [0.5, 0.0, 0.5]
    w[1, 0, :3] = [500.0, 0.0, 1.0]  # not supporting
    support = np.array([[True, False], [False, True]])
    ratio, excess = friction_figures(w, support, 0.5, 100.0)
    assert ratio == pytest.approx(1.5)
    assert excess == pytest.approx(0.1)
    _, small = friction_figures(w[1:], support[1:], 0.5, 100.0)
    assert small == pytest.approx(0.0025)


def test_deviation_by_hand(g1):
    """The deviation figures of a motion against itself moved 2 cm up and with one joint turned: the root differs by
    0.02 m, the root-relative keypoint error is what that joint moves (computed here from the keypoints directly)."""
    ref = _standing(g1, seconds=0.2)
    moved = RobotMotion(ref.root_pos + np.float32([0, 0, 0.02]), ref.root_quat, ref.dof_pos.copy(), ref.fps,
                        ref.joint_names, ref.robot, ref.spec_sha256)
    elbow = next(i for i, n in enumerate(g1.joint_names) if "elbow" in n)
    moved.dof_pos[:, elbow] += 0.3
    dev = trajopt.deviation(moved, ref, g1)
    assert dev["root_max_m"] == pytest.approx(0.02, abs=1e-6)
    ka, kb = g1.keypoints(moved.root_pos, moved.root_quat, moved.dof_pos), g1.keypoints(ref.root_pos, ref.root_quat,
                                                                                      ref.dof_pos)
    by_hand = 1000.0 * np.linalg.norm((ka - ka[:, :1]) - (kb - kb[:, :1]), axis=-1).mean(-1)[0]
    assert by_hand > 5.0 and dev["keypoint_median_mm"] == pytest.approx(by_hand, abs=0.06)
