"""HumanML3D joint files and AMASS parameter files as human motion (``load_motion`` on ``.npy`` / AMASS ``.npz``).

The HumanML3D file is written the way HumanML3D's own pipeline writes AMASS joints (swap y and z, then negate x);
the AMASS file goes through a tiny synthetic SMPL-H-layout body model and is checked against forward kinematics of
that model written out by hand.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from br_sdk.core.errors import MotionError
from br_sdk.core.keypoints import KEYPOINT_INDEX as K
from br_sdk.human import load_motion
from br_sdk.human.generator import generate_clip
from br_sdk.human.npz import z_up_to_humanml3d

SMPL_OF_KEYPOINT = {"pelvis": 0, "torso": 9, "left_shoulder": 16, "left_elbow": 18, "left_wrist": 20,
                    "right_shoulder": 17, "right_elbow": 19, "right_wrist": 21, "left_hip": 1, "left_knee": 4,
                    "left_ankle": 7, "left_foot": 10, "right_hip": 2, "right_knee": 5, "right_ankle": 8,
                    "right_foot": 11}


def smpl22_from_keypoints(kp: np.ndarray) -> np.ndarray:
    """[T, 22, 3] SMPL body joints from 18 keypoints: the 16 that are SMPL joints as they are, the spine, neck,
    collars and head in between."""
    j = np.zeros((len(kp), 22, 3))
    for name, i in SMPL_OF_KEYPOINT.items():
        j[:, i] = kp[:, K[name]]
    pelvis, chest = kp[:, K["pelvis"]], kp[:, K["torso"]]
    j[:, 3] = pelvis + (chest - pelvis) / 3
    j[:, 6] = pelvis + 2 * (chest - pelvis) / 3
    neck = (kp[:, K["left_shoulder"]] + kp[:, K["right_shoulder"]]) / 2
    j[:, 12] = neck
    j[:, 13] = (neck + kp[:, K["left_shoulder"]]) / 2
    j[:, 14] = (neck + kp[:, K["right_shoulder"]]) / 2
    j[:, 15] = neck + 1.5 * (neck - chest)
    return j


def humanml3d_pipeline(amass_joints: np.ndarray) -> np.ndarray:
    """AMASS (Z-up) joints → HumanML3D's ``joints/`` frame, the two steps of its raw_pose_processing, written out."""
    swap = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    data = amass_joints @ swap
    data[..., 0] *= -1
    return data


@pytest.fixture(scope="module")
def clip():
    return generate_clip("walk_turn", seed=3, fps=20.0, duration=3.0)


def expected_keypoints(joints_zup: np.ndarray) -> np.ndarray:
    """The 18 keypoints of SMPL-22 joints by hand: pelvis at the hip midpoint, hands along the forearm by 0.35."""
    kp = np.zeros((len(joints_zup), 18, 3))
    for name, i in SMPL_OF_KEYPOINT.items():
        kp[:, K[name]] = joints_zup[:, i]
    kp[:, K["pelvis"]] = (joints_zup[:, 1] + joints_zup[:, 2]) / 2
    for side, w, e in (("left", 20, 18), ("right", 21, 19)):
        kp[:, K[f"{side}_hand"]] = joints_zup[:, w] + 0.35 * (joints_zup[:, w] - joints_zup[:, e])
    return kp


def test_humanml3d_npy_loads_to_the_source_keypoints(clip, tmp_path):
    joints = smpl22_from_keypoints(clip.keypoints.astype(np.float64))
    path = tmp_path / "000021.npy"
    np.save(path, humanml3d_pipeline(joints).astype(np.float32))
    m = load_motion(path, ground=False)
    assert m.fps == 20.0 and m.num_frames == clip.num_frames and m.meta["skeleton"] == "smpl22"
    np.testing.assert_allclose(m.keypoints, expected_keypoints(joints), atol=1e-5)
    body = [K[n] for n in SMPL_OF_KEYPOINT if n != "pelvis"]  # the generator's own keypoints, left still left
    np.testing.assert_allclose(m.keypoints[:, body], clip.keypoints[:, body], atol=1e-5)
    np.testing.assert_allclose(m.root, joints[:, 0], atol=1e-5)
    # our documented inverse writes the same file
    np.testing.assert_allclose(z_up_to_humanml3d(joints), humanml3d_pipeline(joints), atol=1e-12)


def test_humanml3d_npy_grounding_and_rate(clip, tmp_path):
    joints = smpl22_from_keypoints(clip.keypoints.astype(np.float64))
    joints[..., 2] += 0.4  # HumanML3D puts its floor at the lowest joint, not under the soles
    path = tmp_path / "m.npy"
    np.save(path, z_up_to_humanml3d(joints))
    m = load_motion(path)  # grounded by default, like any joints file
    feet = m.keypoints[:, [K["left_foot"], K["right_foot"]], 2].min(axis=1)
    assert np.percentile(feet, 1) == pytest.approx(0.0, abs=0.02)
    assert load_motion(path, fps=30.0).fps == 30.0  # a file without a rate: fps= is its rate
    assert load_motion(path, fps=30.0).num_frames == clip.num_frames


def test_smpl22_npz_is_in_humanml3d_frame_by_default(clip, tmp_path):
    joints = smpl22_from_keypoints(clip.keypoints.astype(np.float64))
    p = tmp_path / "gen.npz"
    np.savez(p, joints=z_up_to_humanml3d(joints), skeleton="smpl22", fps=20.0)
    m = load_motion(p, ground=False)
    assert m.meta["up"] == "humanml3d"
    np.testing.assert_allclose(m.keypoints, expected_keypoints(joints), atol=1e-5)
    p2 = tmp_path / "zup.npz"
    np.savez(p2, joints=joints, skeleton="smpl22", fps=20.0, up="z")
    np.testing.assert_allclose(load_motion(p2, ground=False).keypoints, m.keypoints, atol=1e-5)


def test_humanml3d_bad_files(tmp_path):
    feats = tmp_path / "feats.npy"
    np.save(feats, np.zeros((40, 263), np.float32))
    with pytest.raises(MotionError, match="263-dim motion feature"):
        load_motion(feats)
    pickled = tmp_path / "results.npy"
    np.save(pickled, np.array({"motion": np.zeros((1, 22, 3, 40))}, dtype=object), allow_pickle=True)
    with pytest.raises(MotionError, match="pickled"):
        load_motion(pickled)
    wrong = tmp_path / "wrong.npy"
    np.save(wrong, np.zeros((40, 24, 3)))
    with pytest.raises(MotionError, match=r"\[T, 22, 3\]"):
        load_motion(wrong)


# ------------------------------------------------------------------------------------------------------ AMASS
SMPLH_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
for _wrist in (20, 21):  # 15 finger joints per hand: index, middle, pinky, ring, thumb × 3
    for _finger in range(5):
        _base = len(SMPLH_PARENTS)
        SMPLH_PARENTS += [_wrist, _base, _base + 1]

REST = {  # SMPL's canonical frame (Y-up, facing +z, the body's left at +x), metres from the pelvis
    0: (0, 0, 0), 1: (0.09, -0.08, 0), 2: (-0.09, -0.08, 0), 3: (0, 0.1, 0), 4: (0.1, -0.48, 0), 5: (-0.1, -0.48, 0),
    6: (0, 0.22, 0), 7: (0.1, -0.88, -0.02), 8: (-0.1, -0.88, -0.02), 9: (0, 0.28, 0), 10: (0.1, -0.94, 0.12),
    11: (-0.1, -0.94, 0.12), 12: (0, 0.5, 0), 13: (0.07, 0.45, 0), 14: (-0.07, 0.45, 0), 15: (0, 0.6, 0.02),
    16: (0.17, 0.44, 0), 17: (-0.17, 0.44, 0), 18: (0.45, 0.44, 0), 19: (-0.45, 0.44, 0), 20: (0.7, 0.44, 0),
    21: (-0.7, 0.44, 0),
}


SMPLX_PARENTS = [*SMPLH_PARENTS[:22], 15, 15, 15]  # + jaw, left eye, right eye on the head
for _wrist in (20, 21):
    for _finger in range(5):
        _base = len(SMPLX_PARENTS)
        SMPLX_PARENTS += [_wrist, _base, _base + 1]


def synthetic_smplx(path, seed=0):
    """A tiny SMPL-X-layout model file: 55 joints, 90 vertices, 400 shape+expression directions (as the real files),
    landmarks on a few faces."""
    rng = np.random.default_rng(seed)
    nj, nv = 55, 90
    rest = np.zeros((nj, 3))
    for i in range(nj):
        p = SMPLX_PARENTS[i]
        rest[i] = REST[i] if i in REST else rest[p] + (np.sign(rest[p, 0]) * 0.03, -0.01 * (i % 3), 0.02)
    v = np.concatenate([rest, rng.normal(scale=0.2, size=(nv - nj, 3))])
    jreg = np.zeros((nj, nv))
    jreg[np.arange(nj), np.arange(nj)] = 1.0
    weights = np.zeros((nv, nj))
    weights[np.arange(nv), np.arange(nv) % nj] = 1.0
    model = {"v_template": v, "J_regressor": jreg, "shapedirs": rng.normal(scale=0.01, size=(nv, 3, 400)),
             "posedirs": rng.normal(scale=0.001, size=(nv, 3, 9 * (nj - 1))), "weights": weights,
             "kintree_table": np.array([[4294967295, *SMPLX_PARENTS[1:]], list(range(nj))], dtype=np.int64),
             "f": rng.integers(0, nv, size=(40, 3)).astype(np.int32),
             "lmk_faces_idx": np.arange(5, dtype=np.int64), "lmk_bary_coords": np.full((5, 3), 1 / 3),
             "hands_componentsl": np.eye(45), "hands_componentsr": np.eye(45),
             "hands_meanl": np.zeros(45), "hands_meanr": np.zeros(45)}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **model)
    return model


def synthetic_smplh(folder, gender="male", seed=0):
    """A tiny SMPL-H-layout model ``folder/smplh/<gender>/model.npz``: 52 joints, 80 vertices, each joint regressed
    from one vertex, random shape directions (so betas move the joints)."""
    rng = np.random.default_rng(seed)
    nj, nv = 52, 80
    rest = np.zeros((nj, 3))
    for i in range(nj):
        if i in REST:
            rest[i] = REST[i]
        else:  # fingers: 3 cm steps outward from the wrist
            p = SMPLH_PARENTS[i]
            rest[i] = rest[p] + (np.sign(rest[p, 0]) * 0.03, -0.005 * (i % 3), 0.01 * ((i - 22) % 15 // 3 - 2))
    v = np.concatenate([rest, rng.normal(scale=0.2, size=(nv - nj, 3))])
    jreg = np.zeros((nj, nv))
    jreg[np.arange(nj), np.arange(nj)] = 1.0
    weights = np.zeros((nv, nj))
    weights[np.arange(nv), np.arange(nv) % nj] = 1.0
    kintree = np.array([[4294967295, *SMPLH_PARENTS[1:]], list(range(nj))], dtype=np.int64)
    model = {"v_template": v, "J_regressor": jreg, "shapedirs": rng.normal(scale=0.01, size=(nv, 3, 16)),
             "posedirs": rng.normal(scale=0.001, size=(nv, 3, 9 * (nj - 1))), "weights": weights,
             "kintree_table": kintree, "f": rng.integers(0, nv, size=(40, 3)).astype(np.int32)}
    out = folder / "smplh" / gender / "model.npz"
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out, **model)
    return model


def rodrigues(w: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(w)
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx


def fk_by_hand(model, poses, betas, trans, parents=SMPLH_PARENTS) -> np.ndarray:
    """[T, J, 3]: the skeleton of ``model`` with shape ``betas`` posed by axis-angle ``poses`` [T, 3 J], + trans."""
    nj = len(parents)
    shaped = model["v_template"] + model["shapedirs"][:, :, :len(betas)] @ betas
    rest = model["J_regressor"] @ shaped
    out = np.zeros((len(poses), nj, 3))
    for t in range(len(poses)):
        rots, pos = [None] * nj, np.zeros((nj, 3))
        for i in range(nj):
            r = rodrigues(poses[t, 3 * i:3 * i + 3])
            p = parents[i]
            if p < 0:
                rots[i], pos[i] = r, rest[i]
            else:
                rots[i] = rots[p] @ r
                pos[i] = pos[p] + rots[p] @ (rest[i] - rest[p])
        out[t] = pos + trans[t]
    return out


def amass_file(path, n=12, seed=1, gender="male"):
    rng = np.random.default_rng(seed)
    poses = rng.normal(scale=0.15, size=(n, 156))
    poses[:, :3] = [np.pi / 2, 0, 0]  # SMPL's Y-up body stood up in AMASS's Z-up world
    poses[:, :3] += rng.normal(scale=0.05, size=(n, 3))
    trans = np.c_[np.linspace(0, 0.5, n), np.zeros(n), np.full(n, 0.95)]
    betas = rng.normal(size=16)
    np.savez(path, poses=poses, betas=betas, trans=trans, mocap_framerate=np.float64(120.0), gender=np.array(gender),
             dmpls=np.zeros((n, 8)))
    return poses, betas, trans


@pytest.fixture
def body_models(tmp_path):
    pytest.importorskip("smplx", reason="AMASS input needs the optional smplx package (pip install br-sdk[amass])")
    root = tmp_path / "body_models"
    return root, synthetic_smplh(root)


def test_amass_through_a_synthetic_smplh_model(body_models, tmp_path, capsys):
    root, model = body_models
    poses, betas, trans = amass_file(tmp_path / "walk_poses.npz")
    m = load_motion(tmp_path / "walk_poses.npz", body_model=root, ground=False)
    assert m.fps == 120.0 and m.meta["skeleton"] == "smplh52" and m.meta["gender"] == "male"
    joints = fk_by_hand(model, poses, betas, trans)
    kp = m.keypoints.astype(np.float64)
    for name in ("torso", "left_knee", "right_ankle", "left_wrist", "right_shoulder", "left_foot"):
        np.testing.assert_allclose(kp[:, K[name]], joints[:, SMPL_OF_KEYPOINT[name]], atol=1e-5)
    np.testing.assert_allclose(kp[:, K["left_hand"]], joints[:, 22], atol=1e-5)  # left index-finger base
    np.testing.assert_allclose(kp[:, K["right_hand"]], joints[:, 37], atol=1e-5)
    np.testing.assert_allclose(kp[:, K["pelvis"]], (joints[:, 1] + joints[:, 2]) / 2, atol=1e-5)
    np.testing.assert_allclose(m.root, joints[:, 0], atol=1e-5)
    assert kp[:, K["torso"], 2].mean() > kp[:, K["left_knee"], 2].mean() + 0.3  # standing up in Z-up
    assert capsys.readouterr().out == ""  # nothing on stdout (it may carry a --json document)


def test_amass_smplx_through_a_synthetic_model(tmp_path):
    pytest.importorskip("smplx", reason="AMASS input needs the optional smplx package (pip install br-sdk[amass])")
    model = synthetic_smplx(tmp_path / "models" / "smplx" / "SMPLX_NEUTRAL.npz")
    rng = np.random.default_rng(4)
    n = 8
    poses = rng.normal(scale=0.15, size=(n, 165))
    poses[:, :3] = [np.pi / 2, 0.1, 0]
    trans = np.c_[np.zeros(n), np.linspace(0, 0.3, n), np.full(n, 0.9)]
    betas = rng.normal(size=16)
    np.savez(tmp_path / "clip_stageii.npz", poses=poses, betas=betas, trans=trans,
             mocap_frame_rate=np.float64(60.0), gender=np.array("neutral"), surface_model_type=np.array("smplx"))
    m = load_motion(tmp_path / "clip_stageii.npz", body_model=tmp_path / "models", ground=False)
    assert m.fps == 60.0 and m.meta["skeleton"] == "smplx55"
    joints = fk_by_hand(model, poses, betas, trans, parents=SMPLX_PARENTS)
    for name in ("torso", "left_elbow", "right_knee", "left_foot"):
        np.testing.assert_allclose(m.keypoints[:, K[name]], joints[:, SMPL_OF_KEYPOINT[name]], atol=1e-5)
    np.testing.assert_allclose(m.keypoints[:, K["left_hand"]], joints[:, 25], atol=1e-5)
    np.testing.assert_allclose(m.keypoints[:, K["right_hand"]], joints[:, 40], atol=1e-5)


def test_amass_body_model_from_the_environment(body_models, tmp_path, monkeypatch):
    root, _ = body_models
    amass_file(tmp_path / "a.npz")
    monkeypatch.setenv("BR_SDK_BODY_MODELS", str(root))
    m = load_motion(tmp_path / "a.npz")  # grounded by default
    assert m.num_frames == 12
    assert m.keypoints[:, [K["left_foot"], K["right_foot"]], 2].min() == pytest.approx(0, abs=0.03)


def test_amass_without_a_body_model_says_where_to_get_it(tmp_path, monkeypatch):
    monkeypatch.delenv("BR_SDK_BODY_MODELS", raising=False)
    amass_file(tmp_path / "a.npz")
    with pytest.raises(MotionError, match=r"mano\.is\.tue\.mpg\.de.*--body-model DIR"):
        load_motion(tmp_path / "a.npz")
    with pytest.raises(MotionError, match="no SMPLH male body model"):
        load_motion(tmp_path / "a.npz", body_model=tmp_path / "empty")


def test_amass_pickled_model_is_refused(body_models, tmp_path):
    """A .pkl body model is never unpickled (it could run code): refused, naming the file, with the .npz files as
    the fix."""
    import pickle

    pkl_root = tmp_path / "pkl_models"
    (pkl_root / "smplh").mkdir(parents=True)
    marker = tmp_path / "ran"
    with open(pkl_root / "smplh" / "SMPLH_MALE.pkl", "wb") as f:
        pickle.dump(_Touch(str(marker)), f)  # would create `marker` if it were ever unpickled
    amass_file(tmp_path / "a.npz")
    with pytest.raises(MotionError, match=r"SMPLH_MALE\.pkl is a pickle.*fix: use the model's \.npz files"):
        load_motion(tmp_path / "a.npz", body_model=pkl_root)
    assert not marker.exists()


class _Touch:
    """Unpickling this creates a file: the test's proof that nothing was unpickled."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_amass_object_arrays_in_a_model_are_refused(body_models, tmp_path):
    _, model = body_models
    bad = tmp_path / "bad"
    (bad / "smplh" / "male").mkdir(parents=True)
    np.savez(bad / "smplh" / "male" / "model.npz", **model, extra=np.array([{"x": 1}], dtype=object))
    amass_file(tmp_path / "a.npz")
    with pytest.raises(MotionError, match="pickled objects"):
        load_motion(tmp_path / "a.npz", body_model=bad)


def test_retarget_folder_picks_up_humanml3d_npy(clip, tmp_path, capsys):
    import json

    from br_sdk.cli import main
    from br_sdk.core.motion_types import RobotMotion

    src = tmp_path / "generated"
    src.mkdir()
    short = clip.keypoints[:30].astype(np.float64)
    np.save(src / "sample_00.npy", z_up_to_humanml3d(smpl22_from_keypoints(short)))
    assert main(["retarget", str(src), "--robot", "unitree_g1", "--out", str(tmp_path / "out"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["written"] == 1 and doc["failed"] == []
    robot = RobotMotion.load(tmp_path / "out" / "sample_00.npz")
    assert robot.num_frames == 30 and robot.fps == 20.0


def test_cli_retarget_amass_with_body_model(body_models, tmp_path, capsys, monkeypatch):
    import json

    from br_sdk.cli import main

    root, _ = body_models
    monkeypatch.setenv("BR_SDK_BODY_MODELS", str(tmp_path / "elsewhere"))  # --body-model wins; restored afterwards
    amass_file(tmp_path / "a.npz", n=24)
    out = tmp_path / "g1.npz"
    assert main(["retarget", str(tmp_path / "a.npz"), "--robot", "unitree_g1", "--body-model", str(root),
                 "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)  # exactly one JSON document: nothing else on stdout
    assert doc["frames"] == 24 and out.exists()
    assert os.environ["BR_SDK_BODY_MODELS"] == str(tmp_path / "elsewhere")  # passed as a parameter, env untouched


def test_cli_retarget_fps_is_the_rate_of_a_npy(clip, tmp_path, capsys):
    import json

    from br_sdk.cli import main

    path = tmp_path / "sample.npy"
    np.save(path, z_up_to_humanml3d(smpl22_from_keypoints(clip.keypoints[:24].astype(np.float64))))
    assert main(["retarget", str(path), "--robot", "unitree_g1", "--fps", "30", "--out", str(tmp_path / "o.npz"),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["frames"] == 24 and doc["fps"] == 30.0


def test_a_folder_of_amass_files_takes_the_body_model_as_a_parameter(body_models, tmp_path, monkeypatch):
    """``run_folder(body_model=...)`` loads AMASS inputs through that folder in this process and in workers, without
    ``$BR_SDK_BODY_MODELS``; the folder is part of the run record, so another folder redoes the clip."""
    import br_sdk
    from br_sdk.core.motion_types import RobotMotion
    from br_sdk.datasets.engine import run_folder

    root, _ = body_models
    monkeypatch.delenv("BR_SDK_BODY_MODELS", raising=False)
    src = tmp_path / "in"
    src.mkdir()
    amass_file(src / "a_poses.npz")
    expected = load_motion(src / "a_poses.npz", body_model=root)
    doc = run_folder(src, tmp_path / "out", "unitree_g1", br_sdk.RetargetOptions(method="ik"), body_model=root,
                     metrics=False, report=False)
    assert doc["written"] == 1 and not doc["failed"], doc["failed"]
    assert "BR_SDK_BODY_MODELS" not in os.environ
    out = RobotMotion.load(tmp_path / "out" / "a_poses.npz")
    assert out.num_frames == expected.num_frames
    again = run_folder(src, tmp_path / "out", "unitree_g1", br_sdk.RetargetOptions(method="ik"), body_model=root,
                       metrics=False, report=False)
    assert again["skipped"] == 1
    other = tmp_path / "other_models"
    other.symlink_to(root, target_is_directory=True)
    redo = run_folder(src, tmp_path / "out", "unitree_g1", br_sdk.RetargetOptions(method="ik"), body_model=other,
                      metrics=False, report=False)
    assert redo["written"] == 1
