"""A G1 squat and a 170° turn, and how to compare a tracker's reading of their export with MuJoCo FK of the
source motion (tests/test_formats_frameworks.py, tests/test_formats_mjlab.py)."""
from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

# mjlab 1.6.0: src/mjlab/asset_zoo/robots/unitree_g1/xmls/g1.xml, as Entity.body_names lists it (spec.bodies[1:])
MJLAB_G1_BODIES = (
    "pelvis", "left_hip_pitch_link", "left_hip_roll_link", "left_hip_yaw_link", "left_knee_link",
    "left_ankle_pitch_link", "left_ankle_roll_link", "right_hip_pitch_link", "right_hip_roll_link",
    "right_hip_yaw_link", "right_knee_link", "right_ankle_pitch_link", "right_ankle_roll_link", "waist_yaw_link",
    "waist_roll_link", "torso_link", "left_shoulder_pitch_link", "left_shoulder_roll_link", "left_shoulder_yaw_link",
    "left_elbow_link", "left_wrist_roll_link", "left_wrist_pitch_link", "left_wrist_yaw_link",
    "right_shoulder_pitch_link", "right_shoulder_roll_link", "right_shoulder_yaw_link", "right_elbow_link",
    "right_wrist_roll_link", "right_wrist_pitch_link", "right_wrist_yaw_link")
# Isaac Lab's articulation of G1 (fixed links merged), as BeyondMimic's robot has it
ISAACLAB_G1_BODIES = (
    "pelvis", "left_hip_pitch_link", "right_hip_pitch_link", "waist_yaw_link", "left_hip_roll_link",
    "right_hip_roll_link", "waist_roll_link", "left_hip_yaw_link", "right_hip_yaw_link", "torso_link",
    "left_knee_link", "right_knee_link", "left_shoulder_pitch_link", "right_shoulder_pitch_link",
    "left_ankle_pitch_link", "right_ankle_pitch_link", "left_shoulder_roll_link", "right_shoulder_roll_link",
    "left_ankle_roll_link", "right_ankle_roll_link", "left_shoulder_yaw_link", "right_shoulder_yaw_link",
    "left_elbow_link", "right_elbow_link", "left_wrist_roll_link", "right_wrist_roll_link", "left_wrist_pitch_link",
    "right_wrist_pitch_link", "left_wrist_yaw_link", "right_wrist_yaw_link")
# Isaac Lab's joint order of G1 (each joint with the link it moves, in the body order above)
ISAACLAB_G1_JOINTS = (
    "left_hip_pitch_joint", "right_hip_pitch_joint", "waist_yaw_joint", "left_hip_roll_joint", "right_hip_roll_joint",
    "waist_roll_joint", "left_hip_yaw_joint", "right_hip_yaw_joint", "waist_pitch_joint", "left_knee_joint",
    "right_knee_joint", "left_shoulder_pitch_joint", "right_shoulder_pitch_joint", "left_ankle_pitch_joint",
    "right_ankle_pitch_joint", "left_shoulder_roll_joint", "right_shoulder_roll_joint", "left_ankle_roll_joint",
    "right_ankle_roll_joint", "left_shoulder_yaw_joint", "right_shoulder_yaw_joint", "left_elbow_joint",
    "right_elbow_joint", "left_wrist_roll_joint", "right_wrist_roll_joint", "left_wrist_pitch_joint",
    "right_wrist_pitch_joint", "left_wrist_yaw_joint", "right_wrist_yaw_joint")
# the tracked bodies of both G1 tracking configs (mjlab tasks/tracking/config/g1/env_cfgs.py, BeyondMimic
# tasks/tracking/config/g1/flat_env_cfg.py), anchor torso_link
G1_TRACKED = (
    "pelvis", "left_hip_roll_link", "left_knee_link", "left_ankle_roll_link", "right_hip_roll_link", "right_knee_link",
    "right_ankle_roll_link", "torso_link", "left_shoulder_roll_link", "left_elbow_link", "left_wrist_yaw_link",
    "right_shoulder_roll_link", "right_elbow_link", "right_wrist_yaw_link")
ANCHOR = "torso_link"
POS_TOL = 1e-3  # m
ANG_TOL = 0.1  # degrees
TURN_DEG = 170.0


def turned(human, degrees: float):
    """The clip with its yaw scaled so that the whole turn is ``degrees``: every frame's keypoints rotated about
    the vertical through the generator's root by the extra yaw."""
    yaw = np.radians(np.asarray(human.meta["root_ypr_deg"], dtype=np.float64)[:, 0])
    extra = (yaw - yaw[0]) * (np.radians(degrees) / (yaw[-1] - yaw[0]) - 1.0)
    root = np.asarray(human.meta["root_pos"], dtype=np.float64)
    rot = Rotation.from_euler("z", extra[:, None]).as_matrix()  # [T, 3, 3]
    k = np.asarray(human.keypoints, dtype=np.float64)
    centre = np.concatenate([root[:, :2], np.zeros((len(root), 1))], axis=1)[:, None]
    human.keypoints = (np.einsum("tij,tkj->tki", rot, k - centre) + centre).astype(np.float32)
    return human


def make_g1_motions(home: Path) -> tuple[dict, object]:
    """({"squat": robot motion, "turn": robot motion}, the G1 embodiment): a squat and a 170° turn from the
    generator, decoded by the shipped G1 decoder (the G1 compiled under ``home``)."""
    import br_sdk
    from br_sdk.human.generator import generate_clip
    from br_sdk.robots import registry

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("BR_SDK_HOME", str(home))
        emb = registry.get_robot("unitree_g1")
        dec = br_sdk.load_decoder("unitree_g1", robot=emb)
        squat = dec.decode(generate_clip("squat", seed=0, duration=4.0))
        turn = dec.decode(turned(generate_clip("turn_in_place", seed=1, duration=4.0), TURN_DEG))
    return {"squat": squat, "turn": turn}, emb


def robot_yaw_turn(motion) -> float:
    """Degrees the robot's root turned about z over the motion."""
    yaw = Rotation.from_quat(motion.root_quat, scalar_first=True).as_euler("ZYX")[:, 0]
    return float(np.degrees(np.unwrap(yaw)[-1] - np.unwrap(yaw)[0]))


def source_fk(emb, motion, names) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo FK (``mj_kinematics``) of the source frames: positions [T, n, 3] and rotations [T, n] of ``names``."""
    m = emb.model
    data = mujoco.MjData(m)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
    pos, quat = [], []
    for p, q, d in zip(motion.root_pos, motion.root_quat, motion.dof_pos, strict=True):
        data.qpos[:] = np.concatenate([p, q / np.linalg.norm(q), d])
        mujoco.mj_kinematics(m, data)
        pos.append(data.xpos[ids].copy())
        quat.append(data.xquat[ids].copy())
    return np.array(pos), np.array(quat)


def coincident(motion, fps_out: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    """(output rows, source rows) at the times both rates sample: 30 → 50 Hz: every 5th output, every 3rd source."""
    step_in = round(motion.fps / np.gcd(round(motion.fps), round(fps_out)))
    step_out = round(fps_out / np.gcd(round(motion.fps), round(fps_out)))
    src = np.arange(0, motion.num_frames, step_in)
    return src // step_in * step_out, src


def assert_poses(pos, quat_wxyz, ref_pos, ref_quat_wxyz, names, what: str) -> None:
    """Every body within POS_TOL / ANG_TOL of the reference; the message names the worst body."""
    err = np.linalg.norm(pos - ref_pos, axis=-1).max(axis=0)
    r = Rotation.from_quat(quat_wxyz.reshape(-1, 4), scalar_first=True)
    r_ref = Rotation.from_quat(ref_quat_wxyz.reshape(-1, 4), scalar_first=True)
    ang = np.degrees((r * r_ref.inv()).magnitude()).reshape(quat_wxyz.shape[:2]).max(axis=0)
    worst_p, worst_a = int(np.argmax(err)), int(np.argmax(ang))
    assert err.max() < POS_TOL, f"{what}: {names[worst_p]} is {err.max() * 1000:.2f} mm off"
    assert ang.max() < ANG_TOL, f"{what}: {names[worst_a]} is {ang.max():.3f}° off"
