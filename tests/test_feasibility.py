"""Dynamic feasibility (br_sdk.physics.feasibility) against independent computations: statics by hand, free fall,
MuJoCo's own inverse and forward dynamics; the contact schedule's rules on hand-made trajectories."""
from __future__ import annotations

import copy
import json

import mujoco
import numpy as np
import pytest
from conftest import robot_or_skip

import br_sdk
from br_sdk.core.motion_types import RobotMotion
from br_sdk.physics.contacts import CONTACT_HEIGHT_OFF, CONTACT_HEIGHT_ON, contact_schedule, schedule_from_points
from br_sdk.physics.feasibility import (
    MU_DEFAULT,
    derivatives,
    effort_limits,
    feasibility,
    friction_edges,
    inverse_dynamics,
    joint_classes,
    polygon_margin,
)

FPS = 30.0
G = 9.81


@pytest.fixture
def mini(mini_spec):
    return br_sdk.register_robot(mini_spec)


@pytest.fixture
def g1():
    return br_sdk.get_robot("unitree_g1")


def _hold(emb, n: int, *, dz: np.ndarray | float = 0.0, fps: float = FPS) -> RobotMotion:
    """The nominal pose for n frames, the root raised by dz (scalar or [n])."""
    q = emb.nominal_qpos()
    pos = np.repeat(q[None, :3], n, 0)
    pos[:, 2] += dz
    return RobotMotion(pos, np.repeat(q[None, 3:7], n, 0), np.repeat(emb.nominal_dof()[None], n, 0), fps,
                       emb.joint_names, emb.name, emb.spec_sha256)


def _weight(emb) -> float:
    return float(emb.model.body_subtreemass[emb.root_body]) * G


def _check_standing(emb) -> None:
    rep = feasibility(_hold(emb, 20), emb)
    assert rep.contacts.all()  # the nominal root height puts every sole point on z = 0
    total = rep.contact_forces.sum(1)  # [T, 3] N
    np.testing.assert_allclose(total[:, 2] / _weight(emb), 1.0, atol=0.01)
    assert np.abs(total[:, :2]).max() < 0.01 * _weight(emb)
    assert rep.residual_force.max() < 1e-3 and rep.residual_moment.max() < 1e-3
    assert rep.feasible, rep.reasons()
    assert (rep.cop_margin > 0).all()  # the weight falls inside the feet


def test_standing_still_is_carried_by_the_feet(mini, g1):
    for emb in (mini, g1):
        _check_standing(emb)


@pytest.mark.slow
@pytest.mark.parametrize("name", br_sdk.list_robots())
def test_every_robot_stands(name):
    _check_standing(robot_or_skip(name))


def test_floating_is_infeasible(mini):
    """Floated 10 cm for 0.5 s the feet carry nothing: the whole weight is residual on every frame."""
    rep = feasibility(_hold(mini, 15, dz=0.10), mini)
    assert not rep.contacts.any()
    np.testing.assert_allclose(rep.residual_force, 1.0, atol=1e-6)
    assert not rep.feasible
    # inside a standing clip (0.5 s standing, 0.5 s floated, 0.5 s standing): still a long run of bad frames
    dz = np.zeros(45)
    dz[15:30] = 0.10
    rep = feasibility(_hold(mini, 45, dz=dz), mini)
    start, n = rep.longest_bad_run()
    assert not rep.feasible and n >= 15 and start <= 15
    assert rep.residual_force[20:26].min() > 0.9 and rep.residual_force[:10].max() < 1e-3


def test_free_fall_needs_no_force_only_at_g(mini):
    """z(t) = z0 − a t²/2 far above the ground, joints still: with a = g no external force and no torque is needed;
    with a = g/2 half the weight is missing, with a = 0 (hovering) all of it."""
    t = np.arange(15) / FPS
    for a, expected in ((G, 0.0), (G / 2, 0.5), (0.0, 1.0)):
        rep = feasibility(_hold(mini, 15, dz=2.0 - 0.5 * a * t * t), mini)
        assert not rep.contacts.any()
        np.testing.assert_allclose(rep.residual_force, expected, atol=1e-3)
        if a == G:  # (otherwise the missing force, at the centre of mass, also has a moment about the root)
            assert rep.residual_moment.max() < 1e-6 and np.abs(rep.torques).max() < 1e-4  # float32 positions
    qpos = np.repeat(mini.nominal_qpos()[None], 15, 0)  # float64 (a RobotMotion rounds to float32)
    qpos[:, 2] += 2.0 - 0.5 * G * t * t
    _, qacc = derivatives(mini.model, qpos, FPS)
    np.testing.assert_allclose(qacc[:, 2], -G, atol=1e-6)  # the smoothing passes a parabola, ends included


def test_forces_stay_in_the_friction_cone(g1):
    """On a retargeted walk (G1, IK), for μ = 0.8 and 0.3: normal forces ≥ 0, |f_t| ≤ μ f_n, none off contact."""
    from br_sdk.human.generator import generate_clip

    rm = br_sdk.retarget(generate_clip("walk", seed=3, duration=2.0), g1, method="ik")
    for mu in (MU_DEFAULT, 0.3):
        rep = feasibility(rm, g1, mu=mu)
        f = rep.contact_forces
        assert rep.contacts.any() and np.abs(f[~rep.contacts]).max() == 0.0
        fn, ft = f[..., 2], np.linalg.norm(f[..., :2], axis=-1)
        assert fn.min() >= -1e-9
        assert (ft <= mu * fn + 1e-6).all()
    assert np.all(np.abs(friction_edges(0.5)[:2]).sum(0) == 0.5)  # each edge on the cone's surface


def test_torques_match_mujoco_inverse_without_contacts(mini):
    """In the air the contact forces are known (none): the torques are mj_inverse's joint rows (computed here by
    MuJoCo on a copy of the model with contacts off) for a moving motion."""
    rm = _hold(mini, 30, dz=1.0)
    rng = np.random.default_rng(0)
    t = np.arange(30) / FPS
    rm.dof_pos[:] += 0.3 * np.sin(2 * np.pi * t[:, None] * rng.uniform(0.5, 1.5, mini.dof)).astype(np.float32)
    rep = feasibility(rm, mini)
    model = copy.deepcopy(mini.model)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_LIMIT
    data = mujoco.MjData(model)
    qvel, qacc = derivatives(model, rm.qpos(), FPS)
    for i in range(30):
        data.qpos[:], data.qvel[:], data.qacc[:] = rm.qpos()[i], qvel[i], qacc[i]
        mujoco.mj_inverse(model, data)
        np.testing.assert_allclose(rep.torques[i], data.qfrc_inverse[6:], atol=1e-9)
        assert rep.residual_force[i] == pytest.approx(np.linalg.norm(data.qfrc_inverse[:3]) / _weight(mini))


def test_standing_torques_by_hand(mini):
    """Mini humanoid standing: its link masses sit at their joints, so the feet carry half the weight each at the
    centre of mass's x, and hip pitch, knee and ankle each hold that half-weight on the lever x_com − x_joint
    (the joints are straight below the hips at x = 0)."""
    rep = feasibility(_hold(mini, 10), mini)
    data = mujoco.MjData(mini.model)
    data.qpos[:] = mini.nominal_qpos()
    mujoco.mj_forward(mini.model, data)
    x_com = float(data.subtree_com[mini.root_body, 0])
    assert abs(x_com) > 1e-3  # the bent elbows put the hands forward: a non-trivial case
    half = 0.5 * _weight(mini)
    for side in ("left", "right"):
        for j in ("hip_pitch", "knee", "ankle"):
            k = mini.joint_names.index(f"{side}_{j}")
            np.testing.assert_allclose(rep.torques[:, k], x_com * half, rtol=2e-3, err_msg=f"{side}_{j}")
    nl, _ = mini.sole_counts
    np.testing.assert_allclose(rep.contact_forces[:, :nl, 2].sum(1), half, rtol=1e-3)


def test_forward_dynamics_reproduces_the_motion(g1):
    """Independent check of the Jacobians and the free joint's body-frame rows: torques, contact forces (applied as
    external forces by mj_applyFT) and the residual root force, fed to MuJoCo's forward dynamics without contacts,
    give back the motion's own accelerations."""
    from br_sdk.human.generator import generate_clip

    rm = br_sdk.retarget(generate_clip("squat", seed=2, duration=1.5), g1, method="ik")
    rep = feasibility(rm, g1)
    model = copy.deepcopy(g1.model)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_LIMIT
    model.actuator_gainprm[:] = 0.0
    model.actuator_biasprm[:] = 0.0
    data = mujoco.MjData(model)
    qpos = rm.qpos()
    qvel, qacc = derivatives(model, qpos, rm.fps)
    qfrc = inverse_dynamics(g1, qpos, qvel, qacc)
    bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b, _ in g1.sole_points()]
    offsets = [np.asarray(o, float) for _, o in g1.sole_points()]
    for i in range(0, rm.num_frames, 5):
        data.qpos[:], data.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        applied = np.zeros(model.nv)
        for k, (b, off) in enumerate(zip(bodies, offsets, strict=True)):
            p = data.xpos[b] + data.xmat[b].reshape(3, 3) @ off
            mujoco.mj_applyFT(model, data, rep.contact_forces[i, k], np.zeros(3), p, b, applied)
        gen = applied.copy()
        applied[6:] += rep.torques[i]
        applied[:6] = qfrc[i, :6]  # the root rows as needed: contact part + residual
        data.qfrc_applied[:] = applied
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(data.qacc, qacc[i], atol=1e-6 * (1 + np.abs(qacc[i]).max()))
        r = qfrc[i, :6] - gen[:6]
        assert np.linalg.norm(r[:3]) / _weight(g1) == pytest.approx(rep.residual_force[i], abs=1e-9)


def test_a_walk_at_four_times_speed_exceeds_the_torque_limits(g1):
    from br_sdk.human.generator import generate_clip

    rm = br_sdk.retarget(generate_clip("walk", seed=1, duration=3.0), g1, method="ik")
    normal = feasibility(rm, g1)
    fast = feasibility(RobotMotion(rm.root_pos, rm.root_quat, rm.dof_pos, 4 * rm.fps, rm.joint_names, rm.robot,
                                   rm.spec_sha256), g1)
    assert fast.summary()["torque_ratio_p95"] > 2.0 > normal.summary()["torque_ratio_p95"]
    assert not fast.feasible and any("torque ratio" in r for r in fast.reasons())
    assert fast.worst_joints(1)[0]["frames_over"] > 0


def test_summary_is_strict_json(mini):
    doc = feasibility(_hold(mini, 15, dz=0.1), mini).summary()
    text = json.dumps(doc, allow_nan=False)
    back = json.loads(text)
    assert back["feasible"] is False and back["residual_force_p95"] == pytest.approx(1.0)
    assert back["cop_margin_mm_p50"] is None  # no contact, no support polygon
    for key in ("residual_force_p50", "residual_moment_p95", "torque_ratio_p95", "friction_use_p95",
                "longest_bad_run_frames", "sliding_frames", "thresholds", "worst_joints"):
        assert key in back


def test_contact_schedule_rules():
    """One point: lowered to 1 cm (on), raised to 3 cm (stays on: below the release height), 5 cm (off), back to
    3 cm (stays off: above the on height), then swept fast along the ground (off)."""
    z = np.array([0.10] * 5 + [0.01] * 10 + [0.03] * 10 + [0.05] * 5 + [0.03] * 5 + [0.0] * 10)
    x = np.zeros_like(z)
    x[-5:] = np.arange(1, 6) * 0.1  # 3 m/s at 30 fps
    pts = np.stack([x, np.zeros_like(z), z], 1)[:, None]
    assert CONTACT_HEIGHT_ON < 0.03 < CONTACT_HEIGHT_OFF < 0.05
    on = schedule_from_points(pts, FPS)[:, 0]
    assert not on[:5].any() and on[6:14].all() and on[16:24].all()
    assert not on[26:30].any() and not on[31:35].any()
    assert on[36:39].all() and not on[-4:].any()


def test_contact_schedule_of_a_robot(mini):
    rm = _hold(mini, 10)
    rm.root_pos[5:, 2] += 0.1
    c = contact_schedule(rm, mini)
    assert c.shape == (10, sum(mini.sole_counts)) and c[:4].all() and not c[6:].any()
    # a one-frame touch inside the clip is dropped, one at the clip's end is kept (it may go on)
    x = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.3, 0.2, 0.1, 0.1])  # on the ground, fast but for frames 4 and 8
    on = schedule_from_points(np.stack([x, np.zeros(9), np.zeros(9)], 1)[:, None], FPS)[:, 0]
    assert on.tolist() == [False] * 8 + [True]


def test_a_single_frame(mini):
    rep = feasibility(_hold(mini, 1), mini)
    assert rep.feasible and rep.contacts.all() and rep.residual_force[0] < 1e-3


def test_effort_defaults_by_limb(g1):
    """G1's description has every limit; without them the defaults follow the limb (legs > trunk > arms)."""
    eff, defaulted = effort_limits(g1)
    assert not defaulted.any() and np.allclose(eff, g1.limits.effort)
    cls = joint_classes(g1)
    names = dict(zip(g1.joint_names, cls, strict=True))
    assert names["left_knee_joint"] == "leg" and names["waist_yaw_joint"] == "torso"
    assert names["left_elbow_joint"] == "arm"


def test_polygon_margin():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]])
    assert polygon_margin(square, np.array([0.5, 0.4])) == pytest.approx(0.4)
    assert polygon_margin(square, np.array([2.0, 0.5])) == pytest.approx(-1.0)
    assert polygon_margin(square, np.array([2.0, 2.0])) == pytest.approx(-np.sqrt(2))
    seg = np.array([[0.0, 0.0], [1.0, 0.0]])
    assert polygon_margin(seg, np.array([0.5, 0.0])) == pytest.approx(0.0)
    assert polygon_margin(seg, np.array([0.5, 0.2])) == pytest.approx(-0.2)
    assert polygon_margin(seg[:1], np.array([0.0, 0.3])) == pytest.approx(-0.3)


def test_evaluate_exec_reports_exec_sr(mini, tmp_path, capsys):
    """``br-sdk evaluate --exec``: Exec SR and Exec MAMPJPE over the input's clips (one clip here), in one JSON
    document."""
    from br_sdk.cli import main

    rm = _hold(mini, 30)
    kp = mini.keypoints(rm.root_pos, rm.root_quat, rm.dof_pos).astype(np.float32)
    np.savez(tmp_path / "human.npz", keypoints=kp, fps=np.float64(FPS))
    assert main(["evaluate", str(tmp_path / "human.npz"), "--robot", mini.name, "--method", "ik", "--exec",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert 0.0 <= doc["exec_sr_pct"] <= 100.0 and len(doc["exec_clips"]) == 1
    assert doc["exec_sr_pct"] == 100.0 and doc["exec_mampjpe_mm"] < 50  # standing still executes
    assert "mampjpe_mm" in doc["metrics"]
