"""Closed-loop execution (br_sdk.physics.tracker): a torque-controlled robot in MuJoCo, no help at the root."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import robot_or_skip

import br_sdk
from br_sdk.core.motion_types import RobotMotion
from br_sdk.physics import tracker as trk


@pytest.fixture(scope="module")
def g1():
    return br_sdk.get_robot("unitree_g1")


def standing(emb, frames: int, fps: float = 30.0) -> RobotMotion:
    q = emb.nominal_qpos()
    return RobotMotion(root_pos=np.tile(q[:3], (frames, 1)), root_quat=np.tile(q[3:7], (frames, 1)),
                       dof_pos=np.tile(q[7:], (frames, 1)), fps=fps, joint_names=emb.joint_names, robot=emb.name)


def test_sim_model_is_torque_controlled(g1):
    """A ctrl of τ on a DoF is exactly τ of actuator force on that DoF, clamped at the effort limit; the root has
    no actuator."""
    m = trk.sim_model(g1, 500.0)
    assert m.opt.timestep == pytest.approx(0.002)
    d = mujoco.MjData(m)
    d.qpos[:] = g1.nominal_qpos()
    eff = trk.effort_limits(g1)
    ctrl = np.linspace(-0.5, 0.5, m.nu) * eff
    ctrl[0] = 3.0 * eff[0]  # beyond the limit: clamped
    d.ctrl[:] = ctrl
    mujoco.mj_forward(m, d)
    dofs = trk.actuator_dofs(m, g1)
    expect = ctrl.copy()
    expect[0] = eff[0]
    np.testing.assert_allclose(d.qfrc_actuator[dofs], expect, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(d.qfrc_actuator[:6], 0.0, atol=1e-12)
    with pytest.raises(trk.ExecutionError):
        trk.sim_model(g1, 100.0)


def test_standing_short(g1):
    res = trk.execute(standing(g1, 45), g1)
    assert res.success and res.failure is None and res.frames == 45
    assert res.qpos.shape == (45, 7 + g1.dof)
    assert res.mampjpe_mm < 10.0
    assert abs(res.qpos[-1, 2] - g1.nominal_qpos()[2]) < 0.03


@pytest.mark.parametrize("name", ["unitree_g1", "unitree_h1"])  # forces at the sole corners / at the sim's contacts
def test_qp_forces_of_standing_robot_carry_its_weight(name):
    """After a second of standing, the QP's contact forces sum to m·g (≤ 1 %), push only up and stay in the
    friction pyramid."""
    emb = br_sdk.get_robot(name)
    qp = trk.WholeBodyQP()
    res = trk.execute(standing(emb, 30), emb, tracker=qp)
    assert res.success
    assert qp.sim_contacts == (name == "unitree_h1")
    m = qp.model
    weight = float(m.body_subtreemass[qp.root]) * 9.81
    f = qp.last_forces
    assert f[:, 2].sum() == pytest.approx(weight, rel=0.01)
    # horizontally, the forces are the CoM's acceleration (Newton, by MuJoCo's CoM Jacobian on the QP's qacc)
    data = mujoco.MjData(m)
    data.qpos[:] = res.qpos[-1]
    mujoco.mj_kinematics(m, data)
    mujoco.mj_comPos(m, data)
    jc = np.zeros((3, m.nv))
    mujoco.mj_jacSubtreeCom(m, data, jc, qp.root)
    mass = float(m.body_subtreemass[qp.root])
    np.testing.assert_allclose(f[:, :2].sum(0), mass * (jc @ qp.last_qacc)[:2], atol=0.01 * weight)
    if name == "unitree_g1":  # on its four corner spheres G1 stands still (H1 rocks a little on its capsules)
        assert np.abs(f[:, :2].sum(0)).max() < 0.01 * weight
    assert (f[:, 2] >= -1e-9).all()
    assert (np.abs(f[:, :2]) <= trk.FRICTION * f[:, 2:3] + 1e-6).all()


def test_exec_mampjpe_is_the_sdks_mampjpe():
    """The tracker's per-frame aligned keypoint error equals br_sdk.evaluation.metrics' MAMPJPE."""
    from scipy.spatial.transform import Rotation

    from br_sdk.evaluation.metrics import mampjpe_per_frame
    rng = np.random.default_rng(3)
    y = rng.normal(size=(7, 18, 3))
    r = Rotation.random(7, random_state=4).as_matrix()
    x = np.einsum("tij,tkj->tki", r, y) + rng.normal(size=(7, 1, 3)) + 0.01 * rng.normal(size=(7, 18, 3))
    np.testing.assert_allclose(trk._kabsch_error(x, y), mampjpe_per_frame(x, y), rtol=1e-9)


def test_root_flying_away_fails_on_root_height(g1):
    """The reference root rises 1 m in 0.2 s from frame 20: the robot cannot follow, and the clip ends with
    root_height at the first frame whose reference is more than the tolerance above where the robot can be."""
    rm = standing(g1, 60)
    rise = np.clip((np.arange(60) - 20) / 6.0, 0.0, 1.0)  # 6 frames = 0.2 s at 30 fps
    rm.root_pos[:, 2] += rise
    res = trk.execute(rm, g1)
    assert not res.success
    assert res.failure["reason"] == "root_height"
    first = int(np.flatnonzero(rise > trk.ROOT_HEIGHT_TOL)[0])
    # the robot may rise a few cm towards its reference: one frame of slack
    assert first <= res.failure["frame"] <= first + 1
    assert res.frames == res.failure["frame"]
    assert res.failure["value"] > trk.ROOT_HEIGHT_TOL


def _quat_tilt(deg: float, yaw_deg: float = 0.0) -> np.ndarray:
    q, qy, out = np.empty(4), np.empty(4), np.empty(4)
    mujoco.mju_axisAngle2Quat(q, np.array([1.0, 0.0, 0.0]), np.radians(deg))
    mujoco.mju_axisAngle2Quat(qy, np.array([0.0, 0.0, 1.0]), np.radians(yaw_deg))
    mujoco.mju_mulQuat(out, qy, q)
    return out


def test_termination_thresholds_on_hand_made_states():
    up = np.array([1.0, 0.0, 0.0, 0.0])
    ee = np.zeros(4)
    ok = trk.check_termination(0.75, 0.75, up, up, ee, ee)
    assert ok is None
    assert trk.check_termination(0.75 - 0.24, 0.75, up, up, ee, ee) is None
    reason, value = trk.check_termination(0.75 - 0.26, 0.75, up, up, ee, ee)
    assert reason == "root_height" and value == pytest.approx(0.26)
    # gravity in the root frame: cos(tilt); 70° → 1 − 0.342 = 0.658 passes, 80° → 0.826 fails
    assert trk.check_termination(0.75, 0.75, _quat_tilt(70), up, ee, ee) is None
    reason, value = trk.check_termination(0.75, 0.75, _quat_tilt(80), up, ee, ee)
    assert reason == "root_orientation" and value == pytest.approx(1 - np.cos(np.radians(80)))
    # heading does not count
    assert trk.check_termination(0.75, 0.75, _quat_tilt(0, 170), up, ee, ee) is None
    # gravity_z is MuJoCo's rotation matrix entry (2, 2)
    for deg, yaw in ((10, 30), (95, -60), (170, 10)):
        r = np.empty(9)
        mujoco.mju_quat2Mat(r, _quat_tilt(deg, yaw))
        assert trk.gravity_z(_quat_tilt(deg, yaw)) == pytest.approx(r[8])
    high = ee.copy()
    high[2] = 0.3
    reason, value = trk.check_termination(0.75, 0.75, up, up, high, ee)
    assert reason == "end_effector_height" and value == pytest.approx(0.3)
    assert trk.check_termination(0.75, 0.75, up, up, ee + 0.2, ee) is None
    assert trk.check_termination(float("nan"), 0.75, up, up, ee, ee)[0] == "root_height"


def test_clip_starts_cover_the_motion():
    assert trk.clip_starts(300) == [0]
    assert trk.clip_starts(600) == [0]
    assert trk.clip_starts(1200) == [0, 600]
    assert trk.clip_starts(1300) == [0, 600, 700]


def test_rotation_error_matches_mujoco():
    rng = np.random.default_rng(0)
    for _ in range(5):
        qa, qb = rng.normal(size=4), rng.normal(size=4)
        qa, qb = qa / np.linalg.norm(qa), qb / np.linalg.norm(qb)
        ra, rb = np.empty(9), np.empty(9)
        mujoco.mju_quat2Mat(ra, qa)
        mujoco.mju_quat2Mat(rb, qb)
        e = trk.rotation_error(rb.reshape(3, 3), ra.reshape(3, 3))  # world-frame rotation taking a to b
        qe = np.empty(4)
        mujoco.mju_axisAngle2Quat(qe, e / np.linalg.norm(e), np.linalg.norm(e))
        back = np.empty(4)
        mujoco.mju_mulQuat(back, qe, qa)
        assert min(np.abs(back - qb).max(), np.abs(back + qb).max()) < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("name", br_sdk.list_robots())
def test_standing_20s_all_robots(name):
    emb = robot_or_skip(name)
    res = trk.execute(standing(emb, 600), emb)
    assert res.success, res.failure


def test_project_to_polygon_by_hand():
    from br_sdk.core.geometry import project_to_polygon
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(project_to_polygon(np.array([0.3, 0.6]), square, shrink=0.0), [0.3, 0.6])
    np.testing.assert_allclose(project_to_polygon(np.array([2.0, 0.5]), square, shrink=0.0), [1.0, 0.5])
    np.testing.assert_allclose(project_to_polygon(np.array([-1.0, -2.0]), square, shrink=0.0), [0.0, 0.0])
    # shrunk by half around the centre: [0.25, 0.75]²
    np.testing.assert_allclose(project_to_polygon(np.array([0.0, 0.5]), square, shrink=0.5), [0.25, 0.5])
    # two points: the segment
    np.testing.assert_allclose(project_to_polygon(np.array([0.5, 1.0]), square[:2], shrink=0.0), [0.5, 0.0])


def test_balanced_com_moves_a_static_com_over_its_foot():
    """A CoM held still beside the only stance foot has its ZMP (= the CoM, static) outside the foot; the plan moves
    it over the foot, and the plan's ZMP, by an independent finite difference, lies inside the foot."""
    from br_sdk.core.geometry import project_to_polygon
    from br_sdk.physics.tracker_balance import balanced_com
    t, fps = 90, 30.0
    foot = np.array([[-0.1, 0.05, 0.0], [0.1, 0.05, 0.0], [0.1, 0.15, 0.0], [-0.1, 0.15, 0.0]])
    soles = np.tile(foot, (t, 1, 1))
    com = np.tile([0.0, 0.0, 0.7], (t, 1))
    plan = balanced_com(com, soles, np.ones((t, 4), bool), fps)
    np.testing.assert_allclose(plan[:, 2], 0.7)
    acc = np.gradient(np.gradient(plan[:, :2], axis=0), axis=0) * fps * fps
    zmp = plan[:, :2] - 0.7 / 9.81 * acc
    for p in zmp[5:-5]:
        assert np.linalg.norm(project_to_polygon(p, foot[:, :2], shrink=0.0) - p) < 2e-3
    assert 0.05 < plan[t // 2, 1] < 0.15


def test_the_ankles_reach_is_its_torque_over_the_weight():
    """GR1-T1's ankle pitch (15 N·m in its description) holds the centre of pressure within 15 / (m·g) of the ankle
    along the foot; its roll within the roll's limit over m·g sideways; H1's ankle has no roll: no lateral bound."""
    gr1 = robot_or_skip("fourier_gr1t1")
    m = trk.sim_model(gr1)
    weight = float(m.body_subtreemass[1]) * 9.81
    eff = dict(zip(gr1.joint_names, trk.effort_limits(gr1), strict=True))
    assert eff["left_ankle_pitch_joint"] == pytest.approx(15.0)
    reach = trk.ankle_reach(gr1, m)
    np.testing.assert_allclose(reach[0], [15.0 / weight, eff["left_ankle_roll_joint"] / weight], rtol=1e-9)
    np.testing.assert_allclose(reach[1], [eff["right_ankle_pitch_joint"] / weight,
                                          eff["right_ankle_roll_joint"] / weight], rtol=1e-9)
    h1 = robot_or_skip("unitree_h1")
    r = trk.ankle_reach(h1, trk.sim_model(h1))
    assert np.isinf(r[:, 1]).all() and np.isfinite(r[:, 0]).all()


def test_ankle_reachable_soles_by_hand():
    """A foot at (1, 2, 0) turned 90° about z: its corners 0.1 m ahead/behind and 0.05 m aside come to 0.03 m
    ahead/behind (reach x = 0.03) and stay aside (reach y = 0.2); the other foot (infinite reach) is unchanged."""
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    local = np.array([[0.1, 0.05, -0.02], [0.1, -0.05, -0.02], [-0.1, 0.05, -0.02], [-0.1, -0.05, -0.02]])
    foot = np.array([1.0, 2.0, 0.0])
    left = foot + local @ rot.T
    right = np.array([[5.0, 5.0, 0.0]] * 4)
    soles = np.concatenate([left, right])[None]
    pos = np.stack([foot, np.zeros(3)])[None]
    rots = np.stack([rot, np.eye(3)])[None]
    reach = np.array([[0.03, 0.2], [np.inf, np.inf]])
    out = trk.ankle_reachable(soles, (4, 4), pos, rots, reach)[0]
    want = local.copy()
    want[:, 0] = np.clip(want[:, 0], -0.03, 0.03)
    np.testing.assert_allclose(out[:4], foot + want @ rot.T, atol=1e-12)
    np.testing.assert_array_equal(out[4:], right[0][None].repeat(4, 0))


def test_a_stance_foot_that_touches_nothing_comes_down(g1):
    """G1 held 2 mm above the floor: every sole corner is below ``settle_height`` (none counts as lifted) and below
    ``force_height`` (the QP may push there), but no geom of either foot touches the ground in the simulation, so
    the stance task drives each sole point down (its acceleration by MuJoCo's point Jacobian on the QP's qacc)
    instead of holding the feet in the air."""
    qp = trk.WholeBodyQP()
    m = trk.sim_model(g1)
    qp.reset(trk.make_reference(standing(g1, 10), g1, m))
    d = mujoco.MjData(m)
    d.qpos[:] = g1.nominal_qpos()
    d.qpos[2] += 0.002
    mujoco.mj_step1(m, d)
    assert qp.gains.settle_height > 0.002 and qp.gains.force_height > 0.002
    assert not qp._foot_contacts(d, 0, 99) and not qp._foot_contacts(d, 1, 99)
    qp.step(d)
    assert qp.stance == [True, True]
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for body, off in zip(qp.sole_body, qp.sole_off, strict=True):
        point = d.xpos[body] + d.xmat[body].reshape(3, 3) @ off
        assert 0.0 < point[2] < 0.003
        mujoco.mj_jac(m, d, jp, jr, point, int(body))
        assert (jp @ qp.last_qacc)[2] < -1.0  # m/s², with zero velocity: no J̇ q̇ term


def test_the_gains_follow_the_robot(g1):
    """G1 and H1 (other leg length, mass and contact model) get the rule of QPGains' docstring: per task
    kp = (n √(g / ℓ))², kd = 2 n √(g / ℓ) with ℓ the hips' height at the nominal pose (the spec's root height puts the
    lowest sole point on z = 0), force_reg = 0.1 / (m g)² with m the sum of the bodies' masses; given fields stay."""
    h1 = br_sdk.get_robot("unitree_h1")
    bands = {"root": trk.ROOT_BANDWIDTH, "com": trk.ROOT_BANDWIDTH, "foot": trk.FOOT_BANDWIDTH,
             "posture": trk.POSTURE_BANDWIDTH}
    got = {}
    for emb in (g1, h1):
        m = trk.sim_model(emb)
        d = mujoco.MjData(m)
        d.qpos[:] = emb.nominal_qpos()
        mujoco.mj_forward(m, d)
        hips = [d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b)] + d.xmat[mujoco.mj_name2id(
            m, mujoco.mjtObj.mjOBJ_BODY, b)].reshape(3, 3) @ np.asarray(o) for b, o in
            (emb.keypoint_points()[i] for i in (trk.KEYPOINT_INDEX["left_hip"], trk.KEYPOINT_INDEX["right_hip"]))]
        ell = float(np.mean([p[2] for p in hips]))
        assert trk.leg_length(emb) == pytest.approx(ell, abs=2e-3)
        qp = trk.WholeBodyQP(trk.QPGains(swing_w=50.0))
        qp.reset(trk.make_reference(standing(emb, 3), emb, m))
        g = qp.gains
        w = np.sqrt(9.81 / ell)
        for task, n in bands.items():
            assert getattr(g, f"{task}_kp") == pytest.approx((n * w) ** 2, rel=1e-2)
            assert getattr(g, f"{task}_kd") == pytest.approx(2.0 * n * w, rel=1e-2)
        assert g.force_reg == pytest.approx(0.1 / (float(m.body_mass.sum()) * 9.81) ** 2, rel=1e-3)
        assert g.settle_height == (trk.SETTLE_HEIGHT_SIM if qp.sim_contacts else trk.SETTLE_HEIGHT_CORNERS)
        assert g.swing_w == 50.0 and qp.given.root_kp is None
        got[emb.name] = (g, ell, qp.sim_contacts)
    (g_g1, l_g1, sim_g1), (g_h1, l_h1, sim_h1) = got["unitree_g1"], got["unitree_h1"]
    assert l_h1 > l_g1 + 0.1 and g_h1.root_kp == pytest.approx(g_g1.root_kp * l_g1 / l_h1, rel=1e-2)
    assert not sim_g1 and sim_h1 and g_h1.settle_height < g_g1.settle_height
    assert trk.QPGains(root_kp=50.0).for_robot(h1, sim_contacts=True).root_kp == 50.0


def _dynamic(emb, frames: int, left_share: float) -> RobotMotion:
    """A standing motion carrying the dynamics stage's outputs: both feet supporting, ``left_share`` of the weight on
    the left foot, and the moments about each foot's centre (shared as the forces are, so both centres of pressure
    move alike) that put the wrenches' total centre of pressure under the CoM (static equilibrium, computed here by
    hand); zero torques and velocities."""
    ref = standing(emb, frames)
    root = int(emb.model.jnt_bodyid[0])
    weight = float(emb.model.body_subtreemass[root]) * 9.81
    d = mujoco.MjData(emb.model)
    d.qpos[:] = emb.nominal_qpos()
    mujoco.mj_kinematics(emb.model, d)
    mujoco.mj_comPos(emb.model, d)
    com = d.subtree_com[root]
    soles = emb.soles(ref.root_pos[:1], ref.root_quat[:1], ref.dof_pos[:1])[0].astype(np.float64)
    nl = emb.sole_counts[0]
    centres = np.stack([soles[:nl].mean(0), soles[nl:].mean(0)])
    forces = np.array([[0.0, 0.0, left_share * weight], [0.0, 0.0, (1.0 - left_share) * weight]])
    moment = -np.cross(centres - com, forces).sum(0)  # what the two moments must add up to
    wrench = np.zeros((frames, 2, 6), np.float32)
    wrench[:, :, :3] = forces
    wrench[:, :, 3:] = np.array([left_share, 1.0 - left_share])[:, None] * moment
    ref.contact_force = wrench
    ref.joint_torque = np.zeros((frames, emb.dof), np.float32)
    ref.extras = {"support": np.ones((frames, 2), bool), "physics_ok": np.array(True),
                  "qvel": np.zeros((frames, 6 + emb.dof), np.float32)}
    return ref


def test_clips_keep_the_per_frame_arrays(g1):
    """execute_clips cuts a dynamic reference's torques, wrenches and per-frame extras with its frames (before, a
    clip lost them and a dynamic reference ran as a kinematic one)."""
    ref = _dynamic(g1, 40, 0.7)
    ref.contact_force[:, 0, 2] = np.arange(40)
    part = trk._slice(ref, 10, 25)
    assert part.num_frames == 15 and trk.is_dynamic(part)
    np.testing.assert_array_equal(part.contact_force[:, 0, 2], np.arange(10, 25))
    assert part.joint_torque.shape == (15, g1.dof) and part.extras["qvel"].shape == (15, 6 + g1.dof)
    assert part.extras["support"].shape == (15, 2) and bool(part.extras["physics_ok"])


def test_a_dynamic_reference_follows_the_stages_support(g1):
    """The tracker's schedule of a dynamic reference is its support (every sole point of a supporting foot); a failed
    solve (physics_ok False) is a kinematic reference again."""
    ref = _dynamic(g1, 30, 0.5)
    ref.extras["support"][10:20, 1] = False
    sched = trk.reference_schedule(ref, g1)
    nl = g1.sole_counts[0]
    assert sched[:, :nl].all() and not sched[10:20, nl:].any() and sched[:10, nl:].all()
    ref.extras["physics_ok"] = np.array(False)
    assert not trk.is_dynamic(ref)
    from br_sdk.physics.contacts import contact_schedule
    np.testing.assert_array_equal(trk.reference_schedule(ref, g1), contact_schedule(ref, g1))


def test_the_qp_shares_the_load_as_the_reference_wrench_says(g1):
    """Standing on both feet, the split of the weight between them is free for the QP's tasks; with the reference's
    wrenches weighed in (``wrench_w``), a reference that puts 60 % on the left foot gets about that, and without
    them (``wrench_w = 0``) the QP's own split stays near half (60 %: further, G1's narrow soles cannot hold the
    moments that such a split needs with the CoM between the feet)."""
    shares = {}
    for w in (0.0, trk.QPGains().wrench_w):  # none, the default
        qp = trk.WholeBodyQP(trk.QPGains(wrench_w=w))
        res = trk.execute(_dynamic(g1, 15, 0.6), g1, tracker=qp)
        assert res.success
        fz = qp.last_forces[:, 2]
        shares[w] = fz[:g1.sole_counts[0]].sum() / fz.sum()
    assert shares[trk.QPGains().wrench_w] == pytest.approx(0.6, abs=0.03)
    assert abs(shares[0.0] - 0.5) < 0.03
