"""The paper's target convention (``targets="paper"``): eq. 4 on the source joints as they are, from the source's
root joint; evaluate reports both conventions."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_or_skip

from br_sdk.core.errors import AssetError, BrSdkError, MotionError
from br_sdk.core.keypoints import KEYPOINT_INDEX as K
from br_sdk.core.keypoints import PARENTS
from br_sdk.core.motion_types import HumanMotion
from br_sdk.human.alignment import paper_keypoints, paper_targets

RNG = np.random.default_rng(7)


def _chain(lengths: np.ndarray, frames: int, root: np.ndarray) -> np.ndarray:
    """[T, 18, 3] keypoints with link j − 1 of exactly ``lengths[j − 1]`` m in random directions."""
    kp = np.zeros((frames, 18, 3))
    kp[:, 0] = root
    for j in range(1, 18):
        d = RNG.normal(size=(frames, 3))
        kp[:, j] = kp[:, PARENTS[j]] + lengths[j - 1] * d / np.linalg.norm(d, axis=-1, keepdims=True)
    return kp


def test_source_with_the_robots_proportions_is_its_own_target():
    lr = RNG.uniform(0.05, 0.4, 17)
    kp = _chain(lr, 5, RNG.normal(size=(5, 3)))
    np.testing.assert_allclose(paper_targets(kp, lr, scale_root=False), kp, atol=1e-6)
    # with a root joint: the chain hangs from the root, the pelvis keypoint (the hip midpoint) is elsewhere and
    # replaced by the root before scaling
    root = RNG.normal(size=(5, 3))
    src = _chain(lr, 5, root)
    kp = src.copy()
    kp[:, 0] = 0.5 * (kp[:, K["left_hip"]] + kp[:, K["right_hip"]])
    np.testing.assert_allclose(paper_targets(kp, lr, root, scale_root=False), src, atol=1e-5)


def test_eq4_on_a_two_link_chain_by_hand():
    """pelvis (root joint) → left_hip → left_knee, one frame, numbers by hand."""
    kp = np.zeros((1, 18, 3))
    kp[0, :, 2] = 1.0  # every other keypoint on the pelvis (links of zero length are only an error if scaled)
    kp[0, K["left_hip"]] = [0.0, 0.1, 1.0]
    kp[0, K["left_knee"]] = [0.0, 0.1, 0.6]
    root = np.array([[0.0, 0.0, 1.05]])  # the source's root joint, 5 cm above the hip midpoint
    lh = np.ones(17)
    lh[K["left_hip"] - 1] = np.hypot(0.1, 0.05)  # ‖hip − root‖
    lh[K["left_knee"] - 1] = 0.4
    lr = np.ones(17)
    lr[K["left_hip"] - 1] = np.hypot(0.1, 0.05) / 2  # half the human's
    lr[K["left_knee"] - 1] = 0.3
    y = paper_targets(kp, lr, root, human_lengths=lh, scale_root=False)[0]
    # y0 = a0 = root; y_hip = y0 + 0.5·(hip − root) = (0, 0.05, 1.025); y_knee = y_hip + 0.75·(0, 0, −0.4)
    np.testing.assert_allclose(y[0], [0.0, 0.0, 1.05], atol=1e-6)
    np.testing.assert_allclose(y[K["left_hip"]], [0.0, 0.05, 1.025], atol=1e-6)
    np.testing.assert_allclose(y[K["left_knee"]], [0.0, 0.05, 0.725], atol=1e-6)
    with pytest.raises(MotionError, match="root"):
        paper_keypoints(kp, np.zeros((2, 3)))


def test_scale_root_is_a_translation_per_frame():
    lr = RNG.uniform(0.05, 0.4, 17)
    kp = _chain(RNG.uniform(0.05, 0.4, 17), 6, RNG.normal(size=(6, 3)))
    a, b = paper_targets(kp, lr), paper_targets(kp, lr, scale_root=False)
    d = a - b
    np.testing.assert_allclose(d, np.broadcast_to(d[:, :1], d.shape), atol=1e-5)


def test_bvh_keeps_its_root_joint():
    """The loader keeps the BVH root joint (Hips) beside the hip-midpoint pelvis keypoint, through grounding and
    resampling: rigid with the hips, so its distance to the hip midpoint is the same in every frame."""
    import br_sdk

    path = shared_or_skip("motions", "bvh", "cmu_02_01.bvh")
    m = br_sdk.load_motion(path, fps=30)
    assert m.root is not None and m.root.shape == (m.num_frames, 3)
    gap = np.linalg.norm(m.root - m.keypoints[:, 0], axis=-1)
    assert gap.min() > 0.03 and np.ptp(gap) < 0.01


def _robot(name: str):
    from br_sdk.robots import registry

    try:
        return registry.get_robot(name)
    except (AssetError, BrSdkError) as e:  # assets or the robot missing on this machine
        pytest.skip(f"{name}: unavailable ({e})")


def test_evaluate_reports_both_conventions_and_they_differ_where_the_chest_sits_elsewhere():
    """A source whose chest joint sits higher than the robot's: the conformed targets move it to the robot's
    trunk fraction, the paper's keep it, so MAMPJPE and TDE differ; EDE (elbow→hand, knee→foot) is the same."""
    import br_sdk
    from br_sdk.retargeting.ik import ik_targets

    emb = _robot("unitree_g1")
    from test_ik import smooth_motion

    pos, quat, dof = smooth_motion(emb, 20, 30.0, seed=3)
    kp = emb.keypoints(pos, quat, dof).astype(np.float64)
    kp[:, K["torso"]] += 0.6 * (kp[:, [K["left_shoulder"], K["right_shoulder"]]].mean(1) - kp[:, K["torso"]])
    kp[:, K["torso"]] += [0.05, 0.0, 0.0]  # and in front of the trunk axis
    human = HumanMotion(kp, 30.0)
    rm = br_sdk.retarget(human, emb, method="ik")
    ev = br_sdk.evaluate(rm, human, emb)
    for k in ("mampjpe_mm", "mampjpe_paper_mm", "tde_deg", "tde_paper_deg", "ede_deg", "ede_paper_deg"):
        assert np.isfinite(ev[k]), k
    assert abs(ev["mampjpe_paper_mm"] - ev["mampjpe_mm"]) > 1.0
    assert abs(ev["tde_paper_deg"] - ev["tde_deg"]) > 0.5
    assert ev["ede_paper_deg"] == pytest.approx(ev["ede_deg"], abs=1e-6)
    # and the paper's MAMPJPE is by definition the one against the paper's targets
    from br_sdk.evaluation.metrics import mampjpe

    x = emb.keypoints(rm.root_pos, rm.root_quat, rm.dof_pos)
    assert ev["mampjpe_paper_mm"] == pytest.approx(mampjpe(x, ik_targets(human, emb, targets="paper")), rel=1e-9)


def _plain_position_ik(emb, y: np.ndarray) -> np.ndarray:
    """A plain per-frame position IK written from the paper's formulas, independent of br_sdk's solvers:
    least squares (scipy) over root position, root rotation vector and joints within their limits of
    Σ_j ‖FK_j(q) − y_j‖² by MuJoCo's own kinematics, warm-started frame to frame. Returns x [T, 18, 3]."""
    import mujoco
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    from br_sdk.core.geometry import kabsch
    from br_sdk.robots.embodiment import mj_points

    m, d, pts = emb.model, mujoco.MjData(emb.model), emb.keypoint_points()
    lo = np.where(np.isfinite(emb.limits.lower), emb.limits.lower, -np.pi)
    hi = np.where(np.isfinite(emb.limits.upper), emb.limits.upper, np.pi)
    nq = emb.nominal_qpos()
    r, t = kabsch(mj_points(m, nq, pts), y[0])
    rot0 = r @ Rotation.from_quat(nq[3:7], scalar_first=True).as_matrix()
    z = np.r_[r @ nq[:3] + t, Rotation.from_matrix(rot0).as_rotvec(), nq[7:]]
    blo, bhi = np.r_[np.full(6, -np.inf), lo], np.r_[np.full(6, np.inf), hi]

    def qpos(z):
        return np.r_[z[:3], Rotation.from_rotvec(z[3:6]).as_quat(scalar_first=True), z[6:]]

    out = []
    for i in range(len(y)):
        res = least_squares(lambda z, i=i: (mj_points(m, qpos(z), pts, d) - y[i]).ravel(),
                            np.clip(z, blo + 1e-9, bhi - 1e-9), bounds=(blo, bhi), max_nfev=200 if i == 0 else 60)
        z = res.x
        out.append(mj_points(m, qpos(z), pts, d))
    return np.array(out)


def test_ik_in_paper_mode_is_as_good_as_a_plain_position_ik_on_the_papers_targets():
    """``retarget --method ik --targets paper`` scored by paper-mode evaluate: ≤ 1.05 × the plain IK's MAMPJPE."""
    import br_sdk
    from br_sdk.evaluation.metrics import mampjpe
    from br_sdk.retargeting.ik import ik_targets

    emb = _robot("unitree_g1")
    human = br_sdk.load_motion(shared_or_skip("motions", "bvh", "cmu_02_01.bvh"), fps=10)
    ours = br_sdk.evaluate(br_sdk.retarget(human, emb, method="ik", targets="paper", plant_feet=False), human, emb)
    y = ik_targets(human, emb, targets="paper")
    plain = mampjpe(_plain_position_ik(emb, y), y)
    assert ours["mampjpe_paper_mm"] <= 1.05 * plain, (ours["mampjpe_paper_mm"], plain)
    conformed = br_sdk.evaluate(br_sdk.retarget(human, emb, method="ik", plant_feet=False), human, emb)
    assert ours["mampjpe_paper_mm"] < conformed["mampjpe_paper_mm"]  # aiming at the paper's targets pays off


def test_training_table_and_ik_labels_follow_the_jobs_targets(mini_spec):
    """``data.targets: paper`` in a job: the training table's targets are the paper's (with the source root); a
    decoder bundle whose job does not say is a conformed one."""
    import br_sdk
    from br_sdk.human.generator import generate_clip
    from br_sdk.learn.data import build_table
    from br_sdk.learn.jobs import DataSpec

    emb = br_sdk.register_robot(mini_spec)
    g = generate_clip("walk", seed=1, fps=30.0, duration=1.0)
    m = HumanMotion(g.keypoints, g.fps, root=g.keypoints[:, 0] + [0.0, 0.0, 0.05])
    paper = build_table(emb, [m], 30.0, targets="paper")
    np.testing.assert_allclose(paper.y.numpy(), emb.targets(m.keypoints, convention="paper", root=m.root), atol=1e-6)
    conformed = build_table(emb, [m], 30.0)
    assert np.abs(paper.y.numpy() - conformed.y.numpy()).max() > 0.01
    assert DataSpec().targets == "conformed"
    with pytest.raises(ValueError):
        DataSpec(targets="smpl")


def test_a_single_pose_is_decoded_for_the_targets_asked(tmp_path, capsys):
    """`br-sdk retarget ONE_FRAME.npz --targets paper` decodes the pose held still with the paper's targets (the
    held pose keeps the source root, which the paper's targets use): the same joints as decoding that held motion
    with ``targets="paper"``, and not the conformed targets' joints."""
    import br_sdk
    from br_sdk.cli import main
    from br_sdk.human.generator import generate_clip
    from br_sdk.human.npz import save_motion_npz
    from br_sdk.retargeting.decoder import SINGLE_POSE_FRAMES, load_decoder

    clip = generate_clip("reach", seed=4, duration=1.0)
    pose = HumanMotion(clip.keypoints[10:11], clip.fps, root=clip.keypoints[10:11, K["pelvis"]] + [0.0, 0.03, 0.05])
    src = save_motion_npz(pose, tmp_path / "pose.npz")
    out = {}
    for t in ("paper", "conformed"):
        assert main(["retarget", str(src), "--robot", "unitree_g1", "--targets", t, "--precision", "float32",
                     "--no-clearance", "--out", str(tmp_path / f"{t}.npz")]) == 0
        out[t] = br_sdk.RobotMotion.load(tmp_path / f"{t}.npz").dof_pos
    capsys.readouterr()
    dec = load_decoder("unitree_g1", precision="float32")
    loaded = br_sdk.load_motion(src)
    held = HumanMotion(np.repeat(loaded.keypoints, SINGLE_POSE_FRAMES, 0), dec.cfg.fps,
                       contacts=None if loaded.contacts is None else np.repeat(loaded.contacts, SINGLE_POSE_FRAMES, 0),
                       root=None if loaded.root is None else np.repeat(loaded.root, SINGLE_POSE_FRAMES, 0))
    np.testing.assert_allclose(out["paper"], dec.decode(held, targets="paper").dof_pos[:1], atol=1e-6)
    assert np.abs(out["paper"] - out["conformed"]).max() > 1e-3
