"""The tracker exports read the way each framework reads them (docs/formats.md, "Bodies the trackers index").

For a G1 squat and a 170° turn (generator + the shipped decoder), each file is read with the framework's own
loading steps and every tracked body must be within 1 mm / 0.1° of MuJoCo FK of the source motion, body by body.

- mjlab (1.6.0, ``tasks/tracking/mdp/commands.py``): ``MotionLoader`` reads ``body_pos_w[:, body_indexes]`` with
  ``body_indexes = robot.find_bodies(cfg.body_names, preserve_order=True)`` in its own G1 (``Entity.body_names``),
  re-implemented here with that body list; tests/test_formats_mjlab.py runs mjlab's own code on the same files.
- BeyondMimic (HybridRobotics/whole_body_tracking 627cb2d, ``tasks/tracking/mdp/commands.py``): ``MotionLoader``
  reads ``body_pos_w[:, body_indexes]`` with ``body_indexes = robot.find_bodies(cfg.body_names)`` in the Isaac Lab
  articulation. Re-implemented with that articulation's body list; what this cannot see: PhysX's own ordering
  (taken from published Isaac Lab body lists of G1: breadth-first, children by name) and the USD's frames.
- holosoma (amazon-far/holosoma bc6c95d, ``convert_data_format_mj.py`` / ``wbt.py``): bodies by name, the first 7
  / 6 columns of ``joint_pos`` / ``joint_vel`` dropped; velocities as its converter makes them.
- GMR (YanjieZe/GMR, ``general_motion_retargeting/data_loader.py::load_robot_motion``): ``pickle.load``, then
  ``root_rot[:, [3, 0, 1, 2]]``; ``local_body_pos`` checked against its ``KinematicsModel`` FK semantics (root at
  the origin, unrotated). What this cannot see: GMR's own G1 XML (its joint and body lists).
"""
from __future__ import annotations

import pickle

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from trackerdata import (
    ANCHOR,
    G1_TRACKED,
    ISAACLAB_G1_BODIES,
    ISAACLAB_G1_JOINTS,
    MJLAB_G1_BODIES,
    POS_TOL,
    TURN_DEG,
    assert_poses,
    coincident,
    make_g1_motions,
    robot_yaw_turn,
    source_fk,
)

from br_sdk.formats import export_motion


@pytest.fixture(scope="module")
def g1_motions(tmp_path_factory):
    return make_g1_motions(tmp_path_factory.mktemp("home"))


def test_the_turn_turns_170_degrees(g1_motions):
    motions, _ = g1_motions
    assert abs(abs(robot_yaw_turn(motions["turn"])) - TURN_DEG) < 10.0
    assert abs(robot_yaw_turn(motions["squat"])) < 30.0


@pytest.mark.parametrize("name", ["squat", "turn"])
@pytest.mark.parametrize("fmt, framework_bodies, framework_joints", [
    ("mjlab-npz", MJLAB_G1_BODIES, None), ("beyondmimic-npz", ISAACLAB_G1_BODIES, ISAACLAB_G1_JOINTS)])
def test_positional_trackers_read_the_tracked_bodies(g1_motions, tmp_path, name, fmt, framework_bodies,
                                                     framework_joints):
    """The framework's reading: indexes of its tracked names in its own robot's body list, into the file's rows;
    the file's body_names are never looked at (only checked afterwards, for the user's sake)."""
    motions, emb = g1_motions
    motion = motions[name]
    data = np.load(export_motion(motion, emb, fmt, tmp_path / "m.npz"))  # the trackers' np.load
    idx = [framework_bodies.index(n) for n in G1_TRACKED]
    rows, src = coincident(motion)
    pos, quat = data["body_pos_w"][rows][:, idx], data["body_quat_w"][rows][:, idx]
    ref_pos, ref_quat = source_fk(emb, motion, G1_TRACKED)
    assert_poses(pos, quat, ref_pos[src], ref_quat[src], G1_TRACKED, f"{fmt} {name}")
    anchor = G1_TRACKED.index(ANCHOR)  # motion_anchor_body_index = cfg.body_names.index(anchor_body_name)
    assert_poses(pos[:, anchor:anchor + 1], quat[:, anchor:anchor + 1], ref_pos[src][:, anchor:anchor + 1],
                 ref_quat[src][:, anchor:anchor + 1], [ANCHOR], f"{fmt} {name} anchor")
    assert data["body_pos_w"].shape[1] == len(framework_bodies)
    assert tuple(data["body_names"].tolist()) == framework_bodies
    joints = framework_joints or emb.joint_names  # mjlab's G1 joint order is ours (tests/test_formats_mjlab.py)
    assert tuple(data["joint_names"].tolist()) == tuple(joints)
    cols = [emb.joint_names.index(j) for j in joints]  # the framework's joint columns, by position
    np.testing.assert_allclose(data["joint_pos"][rows], motion.dof_pos[src][:, cols], atol=1e-6)


@pytest.mark.parametrize("exact", [False, True])
def test_holosoma_reads_bodies_by_name_with_its_converters_velocities(g1_motions, tmp_path, exact):
    motions, emb = g1_motions
    motion = motions["turn"]
    data = np.load(export_motion(motion, emb, "holosoma-npz", tmp_path / "m.npz", exact_velocities=exact))
    names = data["body_names"].tolist()
    idx = [names.index(n) for n in G1_TRACKED]  # by name
    rows, src = coincident(motion)
    ref_pos, ref_quat = source_fk(emb, motion, G1_TRACKED)
    assert_poses(data["body_pos_w"][rows][:, idx], data["body_quat_w"][rows][:, idx], ref_pos[src], ref_quat[src],
                 G1_TRACKED, "holosoma-npz")
    np.testing.assert_allclose(data["joint_pos"][rows, 7:], motion.dof_pos[src], atol=1e-6)  # wbt drops 7 columns

    # the root's angular velocity, by hand: world-frame SO(3) central differences of the file's root orientation
    dt = 1 / 50.0
    q = data["joint_pos"][:, 3:7]
    r = Rotation.from_quat(q, scalar_first=True)
    w = (r[2:] * r[:-2].inv()).as_rotvec() / (2 * dt)
    pelvis = names.index("pelvis")
    got_w = data["body_ang_vel_w"][1:-1, pelvis]
    if exact:  # the true world ω; joint_vel is MuJoCo's qvel (the root's ω in its own frame)
        np.testing.assert_allclose(got_w, w, atol=1e-6)
        np.testing.assert_allclose(data["joint_vel"][1:-1, 3:6], r[1:-1].inv().apply(w), atol=1e-6)
        np.testing.assert_allclose(data["body_lin_vel_w"][1:-1, pelvis],
                                   (data["body_pos_w"][2:, pelvis] - data["body_pos_w"][:-2, pelvis]) / (2 * dt),
                                   atol=1e-6)
    else:  # holosoma's converter: world ω put in MuJoCo's body-frame slot, so the body reports R(q) ω, at its COM
        np.testing.assert_allclose(data["joint_vel"][1:-1, 3:6], w, atol=1e-6)
        np.testing.assert_allclose(got_w, r[1:-1].apply(w), atol=1e-6)
        v = (data["joint_pos"][2:, :3] - data["joint_pos"][:-2, :3]) / (2 * dt)
        m, d = emb.model, mujoco.MjData(emb.model)
        com = []
        for qp in data["joint_pos"][1:-1]:
            d.qpos[:] = qp
            mujoco.mj_kinematics(m, d)
            com.append(d.xipos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pelvis")] - qp[:3])
        np.testing.assert_allclose(data["body_lin_vel_w"][1:-1, pelvis], v + np.cross(r[1:-1].apply(w), com),
                                   atol=1e-6)


ALLOWED_PICKLE_GLOBALS = {("numpy._core.multiarray", "_reconstruct"), ("numpy", "ndarray"), ("numpy", "dtype"),
                          ("numpy.core.multiarray", "_reconstruct")}


class OnlyNumpy(pickle.Unpickler):
    """Refuses any global but numpy's array reconstruction: what the file may ask of its reader."""

    def find_class(self, module: str, name: str):
        assert (module, name) in ALLOWED_PICKLE_GLOBALS, f"the pickle imports {module}.{name}"
        return super().find_class(module, name)


@pytest.mark.parametrize("name", ["squat", "turn"])
def test_gmr_loads_its_own_pickle(g1_motions, tmp_path, name):
    """GMR's load_robot_motion steps on ``--to gmr``: pickle.load, root_rot xyzw → wxyz; local_body_pos as GMR's
    KinematicsModel FK makes it (root at the origin, unrotated), bodies by link_body_list."""
    motions, emb = g1_motions
    motion = motions[name]
    path = export_motion(motion, emb, "gmr", tmp_path / "m.pkl")
    with open(path, "rb") as f:  # GMR's loader unpickles it (data_loader.py); here only numpy arrays, floats and
        motion_data = OnlyNumpy(f).load()  # lists of str may come out of it
    motion_fps = motion_data["fps"]
    root_pos = motion_data["root_pos"]
    root_rot = motion_data["root_rot"][:, [3, 0, 1, 2]]  # from xyzw to wxyz
    dof_pos = motion_data["dof_pos"]
    local_body_pos = motion_data["local_body_pos"]
    link_body_list = motion_data["link_body_list"]
    assert isinstance(motion_fps, float) and motion_fps == motion.fps
    assert isinstance(link_body_list, list) and all(type(n) is str for n in link_body_list)
    np.testing.assert_allclose(root_pos, motion.root_pos, atol=1e-6)
    sign = np.sign(np.sum(root_rot * motion.root_quat, axis=1, keepdims=True))
    np.testing.assert_allclose(root_rot * sign, motion.root_quat / np.linalg.norm(motion.root_quat, axis=1,
                                                                                      keepdims=True), atol=1e-6)
    np.testing.assert_allclose(dof_pos, motion.dof_pos, atol=1e-6)
    # world body positions back from GMR's local ones: root_pos + R(root_rot) local
    idx = [link_body_list.index(n) for n in G1_TRACKED]
    rot = Rotation.from_quat(root_rot, scalar_first=True).as_matrix()
    world = root_pos[:, None] + np.einsum("tij,tbj->tbi", rot, local_body_pos[:, idx])
    ref_pos, _ = source_fk(emb, motion, G1_TRACKED)
    assert np.linalg.norm(world - ref_pos, axis=-1).max() < POS_TOL
    assert link_body_list[0] == "pelvis" and len(link_body_list) == emb.model.nbody - 1
