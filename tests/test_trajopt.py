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
