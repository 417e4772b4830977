"""Differentiable FK: parity with MuJoCo's mj_kinematics (every robot) and gradients vs finite differences."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from minirobot import write_robot

from br_sdk.core.errors import AssetError
from br_sdk.core.paths import BUILTIN_EMBODIMENTS
from br_sdk.core.rotations import quat_to_matrix
from br_sdk.robots.embodiment import load_embodiment, mj_points, random_configurations
from br_sdk.solve import kernels

BUILTINS = sorted(p.parent.name for p in BUILTIN_EMBODIMENTS.glob("*/embodiment.yaml"))


def _parity(emb, n=32, seed=1) -> float:
    """Largest distance (m) of the torch FK (keypoints and soles) and the compiled keypoint FK from MuJoCo's."""
    qpos = random_configurations(emb, n, seed)
    pts = emb.keypoint_points() + emb.sole_points()
    data = mujoco.MjData(emb.model)
    ref = np.stack([mj_points(emb.model, qp, pts, data) for qp in qpos])
    t = torch.as_tensor(qpos, dtype=torch.float32)
    ours = torch.cat([emb.fk(t[:, :3], t[:, 3:7], t[:, 7:]), emb.fk.points(t[:, :3], t[:, 3:7], t[:, 7:], "soles")], 1)
    compiled = kernels.keypoints(emb.fk, qpos[:, :3], quat_to_matrix(t[:, 3:7]).numpy(), qpos[:, 7:])
    return max(float(np.abs(ours.detach().numpy() - ref).max()), float(np.abs(compiled - ref[:, :18]).max()))


def test_parity_on_the_mini_robot(tmp_path):
    emb = load_embodiment(write_robot(tmp_path / "mini"))
    assert _parity(emb) <= 1e-5


@pytest.mark.parametrize("name", BUILTINS)
def test_parity_on_builtin_robot(name):
    try:
        emb = load_embodiment(BUILTIN_EMBODIMENTS / name)
    except AssetError as e:
        pytest.skip(f"{name}: description not available here ({e.problem})")
    assert _parity(emb) <= 1e-5


def test_mj_points_matches_body_frames_by_hand(tmp_path):
    """Independent hand computation: at q = 0 the left knee keypoint sits 0.4 m below the hip, 0.1 m left."""
    emb = load_embodiment(write_robot(tmp_path / "mini"))
    qpos = np.concatenate([[0, 0, 1.0, 1, 0, 0, 0], np.zeros(emb.dof)])
    kp = emb.keypoints(qpos[:3], qpos[3:7], qpos[7:])
    np.testing.assert_allclose(kp[11], [0.0, 0.1, 1.0 - 0.05 - 0.4], atol=1e-6)
    np.testing.assert_allclose(kp[13], [0.15, 0.1, 1.0 - 0.85 - 0.06], atol=1e-6)


def test_gradients_match_finite_differences(tmp_path):
    emb = load_embodiment(write_robot(tmp_path / "mini"))
    fk = type(emb.fk)(emb.model, emb.root_body, emb.joint_names, emb.keypoint_points(), dtype=torch.float64)
    rng = np.random.default_rng(0)
    q = torch.tensor(rng.uniform(-0.5, 0.5, (2, emb.dof)), requires_grad=True)
    pos = torch.tensor(rng.normal(size=(2, 3)), requires_grad=True)
    rot6 = torch.tensor(rng.normal(size=(2, 6)), requires_grad=True)
    w = torch.tensor(rng.normal(size=(2, 18, 3)))

    def loss(q_, p_, r_):
        return (fk(p_, r_, q_) * w).sum()

    loss(q, pos, rot6).backward()
    eps = 1e-6
    for tensor, grad in ((q, q.grad), (pos, pos.grad), (rot6, rot6.grad)):
        flat = tensor.detach().clone().reshape(-1)
        for i in range(0, flat.numel(), 3):
            up, dn = flat.clone(), flat.clone()
            up[i] += eps
            dn[i] -= eps
            args = [q.detach(), pos.detach(), rot6.detach()]
            k = [t is tensor for t in (q, pos, rot6)].index(True)
            args[k] = up.reshape(tensor.shape)
            f_up = loss(*args)
            args[k] = dn.reshape(tensor.shape)
            f_dn = loss(*args)
            fd = float((f_up - f_dn) / (2 * eps))
            assert abs(fd - float(grad.reshape(-1)[i])) < 1e-5 * max(1.0, abs(fd))


def _rotvec(w: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(w).as_matrix()


def _slide_waist_urdf() -> str:
    """The mini robot with its waist a prismatic joint (a lift along z) instead of a yaw hinge."""
    from minirobot import urdf_text

    text = urdf_text()
    old = '<joint name="waist_yaw" type="revolute">'
    assert old in text
    text = text.replace(old, '<joint name="waist_yaw" type="prismatic">')
    return text.replace('<axis xyz="0 0 1"/><limit lower="-1.5" upper="1.5"', '<axis xyz="0 0 1"/><limit lower="-0.1" '
                        'upper="0.1"', 1)


def test_parity_with_a_slide_joint(tmp_path):
    """The torch FK and the compiled keypoint FK (frames innermost, slide travel from numpy) against MuJoCo on the
    mini robot with a prismatic waist."""
    emb = load_embodiment(write_robot(tmp_path / "mini", urdf=_slide_waist_urdf()))
    assert _parity(emb) <= 1e-5


@pytest.mark.parametrize("name", ["mini", "mini_slide", "unitree_g1"])
def test_analytic_jacobian_matches_mujoco_finite_differences(tmp_path, name):
    """kernels.jacobian (root translation, world rotation, DoF columns; hinge and slide joints) against central
    differences of MuJoCo's own mj_kinematics, at random in-limit configurations."""
    if name == "mini":
        emb = load_embodiment(write_robot(tmp_path / "mini"))
    elif name == "mini_slide":
        emb = load_embodiment(write_robot(tmp_path / "mini", urdf=_slide_waist_urdf()))
        assert emb.model.jnt_type[emb.model.joint("waist_yaw").id] == mujoco.mjtJoint.mjJNT_SLIDE
    else:
        try:
            emb = load_embodiment(BUILTIN_EMBODIMENTS / name)
        except AssetError as e:
            pytest.skip(f"{name}: description not available here ({e.problem})")
    fk = type(emb.fk)(emb.model, emb.root_body, emb.joint_names, emb.keypoint_points(), dtype=torch.float64)
    qpos = random_configurations(emb, 3, seed=4)
    rot = quat_to_matrix(torch.as_tensor(qpos[:, 3:7])).numpy()
    x, J = kernels.jacobian(fk, qpos[:, :3], rot, qpos[:, 7:])
    pts = emb.keypoint_points()
    data = mujoco.MjData(emb.model)

    def f(qp: np.ndarray) -> np.ndarray:
        return mj_points(emb.model, qp, pts, data)

    eps = 1e-6
    for b, qp in enumerate(qpos):
        np.testing.assert_allclose(x[b], f(qp), atol=1e-9)
        num = np.empty((18, 3, 6 + emb.dof))
        for i in range(3):
            up, dn = qp.copy(), qp.copy()
            up[i] += eps
            dn[i] -= eps
            num[..., i] = (f(up) - f(dn)) / (2 * eps)
        quat = np.array([*qp[4:7], qp[3]])  # scipy is xyzw
        from scipy.spatial.transform import Rotation

        base = Rotation.from_quat(quat).as_matrix()
        for i in range(3):
            w = np.zeros(3)
            w[i] = eps
            rows = []
            for sgn in (1, -1):
                r = Rotation.from_matrix(_rotvec(sgn * w) @ base).as_quat()
                q2 = qp.copy()
                q2[3:7] = [r[3], r[0], r[1], r[2]]
                rows.append(f(q2))
            num[..., 3 + i] = (rows[0] - rows[1]) / (2 * eps)
        for j in range(emb.dof):
            up, dn = qp.copy(), qp.copy()
            up[7 + j] += eps
            dn[7 + j] -= eps
            num[..., 6 + j] = (f(up) - f(dn)) / (2 * eps)
        np.testing.assert_allclose(J[b], num, atol=1e-6)


def test_batched_leading_dimensions(tmp_path):
    emb = load_embodiment(write_robot(tmp_path / "mini"))
    q = torch.zeros(4, 5, emb.dof)
    out = emb.fk(torch.zeros(4, 5, 3), torch.tensor([1.0, 0, 0, 0]).expand(4, 5, 4), q)
    assert out.shape == (4, 5, 18, 3)
