"""Motion .npz files: keypoints and joints layouts, NaN policy, round trips."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from br_sdk.core.errors import MotionError
from br_sdk.core.keypoints import KEYPOINT_INDEX as K
from br_sdk.core.motion_types import HumanMotion
from br_sdk.human.generator import generate_clip
from br_sdk.human.loader import load_motion
from br_sdk.human.npz import joints_to_keypoints, save_motion_npz
from br_sdk.human.skeletons import JOINT_SKELETONS


def smpl_like(t: int = 20) -> np.ndarray:
    """SMPL-24 joints, Z-up, y forward; x is the subject's right (right-handed: left = z × y = -x)."""
    j = np.zeros((t, 24, 3))
    base = {0: (0, 0, 0.95), 1: (-0.08, 0, 0.87), 2: (0.08, 0, 0.87), 4: (-0.09, 0, 0.48), 5: (0.09, 0, 0.48),
            7: (-0.09, -0.02, 0.08), 8: (0.09, -0.02, 0.08), 10: (-0.1, 0.1, 0.02), 11: (0.1, 0.1, 0.02),
            3: (0, 0, 1.05), 6: (0, 0, 1.18), 9: (0, 0.02, 1.25), 12: (0, 0, 1.45), 15: (0, 0, 1.55),
            13: (-0.07, 0, 1.38), 14: (0.07, 0, 1.38), 16: (-0.18, 0, 1.38), 17: (0.18, 0, 1.38),
            18: (-0.45, 0, 1.38), 19: (0.45, 0, 1.38), 20: (-0.7, 0, 1.38), 21: (0.7, 0, 1.38),
            22: (-0.78, 0, 1.38), 23: (0.78, 0, 1.38)}
    for i, p in base.items():
        j[:, i] = p
    j[:, :, 1] += np.linspace(0, 1, t)[:, None]
    return j


POSE = generate_clip("walk", seed=0, duration=0.2).keypoints[0]
"""One standing-height body [18, 3] m: keypoint files must imply a plausible body size (loader.BODY_HEIGHT_M)."""


def test_keypoints_npz_returned_unchanged(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    kp = (POSE + 0.02 * rng.normal(size=(40, 18, 3))).astype(np.float32)
    p = tmp_path / "kp.npz"
    np.savez(p, keypoints=kp, fps=np.float64(30.0))
    m = load_motion(p)
    assert m.fps == 30.0 and m.contacts.shape == (40, 2)
    np.testing.assert_array_equal(m.keypoints, kp)


def test_nan_frames_rejected_then_filled(tmp_path: Path) -> None:
    kp = np.repeat(POSE[None], 10, axis=0)
    kp[:, :, 0] += np.arange(10)[:, None]
    kp[3, 4, 0] = np.nan
    kp[4, 2, 1] = np.inf
    p = tmp_path / "bad.npz"
    np.savez(p, keypoints=kp, fps=30.0)
    with pytest.raises(MotionError) as e:
        load_motion(p)
    assert "2 of 10 frames" in str(e.value) and str(p) in str(e.value)
    m = load_motion(p, fill_gaps=True)
    assert m.meta["filled_frames"] == 2
    assert m.keypoints[3, 4, 0] == pytest.approx(POSE[4, 0] + 3.0)
    assert m.keypoints[4, 2, 1] == pytest.approx(POSE[2, 1])


@pytest.mark.parametrize("skeleton", list(JOINT_SKELETONS))
def test_joint_layouts_map_to_keypoints(skeleton: str) -> None:
    sk = JOINT_SKELETONS[skeleton]
    j = np.arange(4 * sk.num_joints * 3, dtype=float).reshape(4, sk.num_joints, 3)
    kp = joints_to_keypoints(j, skeleton)
    assert kp.shape == (4, 18, 3)
    np.testing.assert_array_equal(kp[:, K["torso"]], j[:, 9])
    np.testing.assert_array_equal(kp[:, K["pelvis"]], (j[:, 1] + j[:, 2]) / 2)
    np.testing.assert_array_equal(kp[:, K["left_foot"]], j[:, 10])
    if skeleton == "smpl22":  # no hand joint: the wrist extended along the forearm
        np.testing.assert_allclose(kp[:, K["left_hand"]], j[:, 20] + 0.35 * (j[:, 20] - j[:, 18]))
        np.testing.assert_allclose(kp[:, K["right_hand"]], j[:, 21] + 0.35 * (j[:, 21] - j[:, 19]))
        return
    hand = {"smpl24": 22, "smplh52": 22, "smplx55": 25}[skeleton]
    np.testing.assert_array_equal(kp[:, K["left_hand"]], j[:, hand])
    np.testing.assert_array_equal(kp[:, K["right_hand"]], j[:, {"smpl24": 23, "smplh52": 37, "smplx55": 40}[skeleton]])


def test_joints_npz_z_up_and_y_up(tmp_path: Path) -> None:
    j = smpl_like()
    p = tmp_path / "amass.npz"
    np.savez(p, joints=j, skeleton="smpl24", mocap_framerate=60.0)
    m = load_motion(p)
    assert m.fps == 60.0 and m.meta["up"] == "z"
    np.testing.assert_allclose(m.keypoints[:, K["left_foot"], 2], 0.0, atol=1e-6)  # grounded
    # the pelvis keypoint is the midpoint of the hips, not SMPL's root joint
    np.testing.assert_allclose(m.keypoints[:, K["left_hip"]] - m.keypoints[:, K["pelvis"]],
                               (j[:, 1] - j[:, 2]) / 2, atol=1e-6)
    # the same motion stored Y-up: (x, y, z)_zup = (x, -z, y)_yup  ⇔  yup = (x, z, -y)
    yup = np.stack([j[..., 0], j[..., 2], -j[..., 1]], axis=-1)
    p2 = tmp_path / "yup.npz"
    np.savez(p2, joints=yup, skeleton="smpl24", fps=60.0, up="y")
    np.testing.assert_allclose(load_motion(p2).keypoints, m.keypoints, atol=1e-6)
    np.testing.assert_allclose(load_motion(p2, up="y").keypoints, m.keypoints, atol=1e-6)


def test_bad_npz_inputs(tmp_path: Path) -> None:
    j = smpl_like()
    cases = {
        "skel.npz": dict(joints=j, skeleton="smpl99", fps=30.0),
        "shape.npz": dict(joints=j[:, :22], skeleton="smpl24", fps=30.0),
        "nofps.npz": dict(keypoints=np.zeros((5, 18, 3))),
        "contacts.npz": dict(keypoints=np.zeros((5, 18, 3)), fps=30.0, contacts=np.zeros((4, 2), bool)),
        "units.npz": dict(joints=j * 1000, skeleton="smpl24", fps=30.0),
        "empty.npz": dict(other=np.zeros(3)),
    }
    for name, arrays_ in cases.items():
        p = tmp_path / name
        np.savez(p, **arrays_)
        with pytest.raises(MotionError) as e:
            load_motion(p)
        assert str(p) in str(e.value)
    with pytest.raises(MotionError, match="smpl24, smplh52, smplx55"):
        load_motion(tmp_path / "skel.npz")
    assert load_motion(tmp_path / "units.npz", units="mm").keypoints.shape == (20, 18, 3)
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(MotionError, match="unsupported"):
        load_motion(tmp_path / "x.txt")
    (tmp_path / "pickle.npz").write_bytes(b"not a zip")
    with pytest.raises(MotionError):
        load_motion(tmp_path / "pickle.npz")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(noise=arrays(np.float32, st.tuples(st.integers(1, 30), st.just(18), st.just(3)),
                    elements=st.floats(-0.0625, 0.0625, width=32)),
       fps=st.floats(1.0, 240.0), with_contacts=st.booleans(), data=st.data())
def test_save_load_round_trip(tmp_path: Path, noise: np.ndarray, fps: float, with_contacts: bool,
                              data: st.DataObject) -> None:
    kp = (POSE + noise).astype(np.float32)
    contacts = data.draw(arrays(bool, (len(kp), 2))) if with_contacts else None
    m = HumanMotion(keypoints=kp, fps=fps, contacts=contacts, name="clip")
    p = save_motion_npz(m, tmp_path / "rt.npz")
    back = load_motion(p, units="m")
    np.testing.assert_array_equal(back.keypoints, kp)
    assert back.fps == fps
    if with_contacts:
        np.testing.assert_array_equal(back.contacts, contacts)
    with np.load(p, allow_pickle=False) as d:
        assert str(d["name"]) == "clip"
