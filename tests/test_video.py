"""Video → HumanMotion: the landmark mapping, the height scale, the image root translation, gaps, track switches and
the One-Euro filter on a synthetic landmark sequence made by hand (no pose model), then MediaPipe on the real videos
in ../shared/videos when both are there."""
from __future__ import annotations

import importlib.util
import math
import os

import numpy as np
import pytest

from br_sdk.core.keypoints import KEYPOINT_INDEX as K
from br_sdk.human.alignment import link_vectors
from br_sdk.human.generator import generate_clip
from br_sdk.human.measure import estimate_standing_height
from br_sdk.human.video import (
    _WORLD_TO_ZUP,
    NUM_LANDMARKS,
    TORSO_FRACTION,
    LiveKeypoints,
    OneEuro,
    keypoints_from_landmarks,
    landmarks_to_keypoints,
    longest_track,
)

W, H, FOV = 1280, 720, 60.0
F_PX = 0.5 * W / math.tan(math.radians(FOV) / 2)


def _synthetic(n: int = 45, size: float = 0.9, seed: int = 0):
    """A walking body (generator keypoints × ``size``) in camera axes, hip-centred world landmarks, and its image
    landmarks through a pinhole camera (level, at the hips' height): the body walks across and away from it."""
    clip = generate_clip("walk", seed=seed, duration=n / 30 + 0.1)
    kp = clip.keypoints[:n].astype(np.float64) * size
    zup_to_cam = _WORLD_TO_ZUP.T  # inverse rotation
    hips = 0.5 * (kp[:, K["left_hip"]] + kp[:, K["right_hip"]])
    body = (kp - hips[:, None]) @ zup_to_cam.T  # camera axes, hip-centred
    lm = np.zeros((n, NUM_LANDMARKS, 3))
    lm[:] = body[:, [K["torso"]]]  # landmarks the mapping ignores (face, thumbs, heels)
    direct = {11: "left_shoulder", 12: "right_shoulder", 13: "left_elbow", 14: "right_elbow", 15: "left_wrist",
              16: "right_wrist", 23: "left_hip", 24: "right_hip", 25: "left_knee", 26: "right_knee",
              27: "left_ankle", 28: "right_ankle", 31: "left_foot", 32: "right_foot"}
    for i, name in direct.items():
        lm[:, i] = body[:, K[name]]
    off = np.array([0.0, 0.0, 0.02])
    for pinky, index, name in ((17, 19, "left_hand"), (18, 20, "right_hand")):
        lm[:, pinky], lm[:, index] = body[:, K[name]] - off, body[:, K[name]] + off
    t = np.arange(n) / 30
    hip_cam = np.stack([-0.5 + 0.6 * t, np.zeros(n), 5.0 + 0.4 * t], 1)  # across, down, depth (m)
    pts = lm + hip_cam[:, None]
    image = np.stack([(F_PX * pts[..., 0] / pts[..., 2] + W / 2) / W, (F_PX * pts[..., 1] / pts[..., 2] + H / 2) / H],
                     -1)
    return kp, body, lm, image, hip_cam


def test_mapping_is_the_documented_one():
    _, body, lm, _, _ = _synthetic(5)
    got = landmarks_to_keypoints(lm)
    want = body @ _WORLD_TO_ZUP.T
    for name in K:
        if name == "torso":
            hips, sh = 0.5 * (want[:, K["left_hip"]] + want[:, K["right_hip"]]), 0.5 * (
                want[:, K["left_shoulder"]] + want[:, K["right_shoulder"]])
            np.testing.assert_allclose(got[:, K[name]], hips + TORSO_FRACTION * (sh - hips), atol=1e-9)
        elif name != "pelvis":
            np.testing.assert_allclose(got[:, K[name]], want[:, K[name]], atol=1e-9, err_msg=name)
    np.testing.assert_allclose(got[:, K["pelvis"]], 0.0, atol=1e-9)  # hip-centred
    assert np.allclose(got[..., 2].max(), body[..., 1].min() * -1)  # camera y down → z up


def test_scale_root_translation_and_gaps():
    n = 45
    _, _, lm, image, hip_cam = _synthetic(n)
    found = np.ones(n, bool)
    found[[0, 1, 20, 21, 22]] = False  # two leading frames and an interior gap
    lm[~found], image[~found] = np.nan, np.nan
    out, meta = keypoints_from_landmarks(lm, image, found, 30.0, W, H, height_m=1.80, fov_deg=FOV,
                                         filter_params=None)
    assert out.shape == (n - 2, 18, 3) and meta["first_frame"] == 2
    assert meta["no_person_frames"] == [0, 1, 20, 21, 22] and meta["filled_frames"] == 3
    assert estimate_standing_height(out) == pytest.approx(1.80, rel=1e-3)
    scale = 1.80 / estimate_standing_height(landmarks_to_keypoints(lm[found]))
    assert meta["scale"] == pytest.approx(scale, rel=1e-6)
    # root: across and depth relative to the first kept frame, scaled like the body (weak perspective: ~1 %)
    true = (hip_cam[2:] - hip_cam[2]) * scale
    hips = 0.5 * (out[:, K["left_hip"]] + out[:, K["right_hip"]])
    kept = np.flatnonzero(found[2:])
    np.testing.assert_allclose(hips[kept, 0] - hips[0, 0], true[kept, 0], atol=0.03)
    np.testing.assert_allclose(hips[kept, 1] - hips[0, 1], true[kept, 2], atol=0.06)
    # every frame stands on its lower foot; links are rigid
    np.testing.assert_allclose(out[:, [K["left_foot"], K["right_foot"]], 2].min(1), 0.0, atol=1e-6)
    lengths = np.linalg.norm(link_vectors(out), axis=-1)
    assert np.abs(lengths - np.median(lengths, 0)).max() < 1e-5


def test_no_person_anywhere_is_an_error():
    _, _, lm, image, _ = _synthetic(4)
    with pytest.raises(Exception, match="no person"):
        keypoints_from_landmarks(lm, image, np.zeros(4, bool), 30.0, W, H)


def test_a_jump_of_the_hip_in_the_image_is_another_person():
    _, _, _, image, _ = _synthetic(30)
    image[18:] += np.array([0.4, 0.1])  # MediaPipe switched to someone else at frame 18
    keep, other = longest_track(image, np.ones(30, bool))
    assert keep[:18].all() and not keep[18:].any() and other[18:].all()


def test_one_euro_filter():
    """First steps by hand, and it smooths noise at rest more than it lags a fast move."""
    f = OneEuro(30.0, min_cutoff=1.0, beta=0.0, d_cutoff=1.0)
    assert f(np.array([0.0]))[0] == 0.0
    a = 1 / (1 + 30 / (2 * math.pi * 1.0))
    assert f(np.array([1.0]))[0] == pytest.approx(a)
    rng = np.random.default_rng(0)
    noisy = rng.normal(0, 0.01, (300, 3))
    g = OneEuro(30.0, min_cutoff=1.5, beta=0.5)
    out = np.stack([g(x) for x in noisy])
    assert out[30:].std() < 0.4 * noisy.std()
    ramp = np.linspace(0, 3, 90)[:, None]  # 1 m/s
    lag_fast = [OneEuro(30.0, 1.5, 5.0), OneEuro(30.0, 1.5, 0.0)]
    lags = [abs(np.stack([h(x) for x in ramp])[-1, 0] - 3.0) for h in lag_fast]
    assert lags[0] < 0.5 * lags[1]  # beta opens the cut-off with speed


def test_live_keypoints_frame_by_frame_follow_the_clip_version():
    """LiveKeypoints (causal: running scale and lengths, filters as frames come) ends up where the whole-clip
    version is; a frame without a person gives None, a jump of the hip in the image restarts the estimate."""
    n = 45
    _, _, lm, image, _ = _synthetic(n)
    clip, _ = keypoints_from_landmarks(lm, image, np.ones(n, bool), 30.0, W, H, height_m=1.8, fov_deg=FOV)
    live = LiveKeypoints(30.0, W, H, height_m=1.8, fov_deg=FOV, stats_frames=n)
    out = np.stack([live(lm[i], image[i]) for i in range(n)])
    assert np.abs(out[-10:] - clip[-10:]).max() < 0.02  # 2 cm, once the running scale has the whole clip
    assert estimate_standing_height(out[-1:]) == pytest.approx(1.8, rel=0.02)
    np.testing.assert_allclose(out[:, [K["left_foot"], K["right_foot"]], 2].min(1), 0.0, atol=1e-5)
    assert live(None, None) is None and live.no_person == 1
    live(lm[0], image[0] + 0.5)
    assert live.restarts == 1


# ---------------------------------------------------------------------------------------- real videos
def _video_or_skip(name: str):
    from conftest import shared_or_skip

    if importlib.util.find_spec("mediapipe") is None or importlib.util.find_spec("cv2") is None:
        if os.environ.get("CI") == "true":  # .ci/run installs MediaPipe: there a missing extra is a failure
            pytest.fail("mediapipe is not installed in CI (.ci/run installs it without its pins, docs/live.md)")
        pytest.skip('mediapipe is not installed (pip install "br-sdk[video]")')
    return shared_or_skip("videos", name)


def test_mediapipe_on_a_real_video_clip():
    from br_sdk.human.video import load_video

    path = _video_or_skip("pose2sim_cam01.mp4")
    m = load_video(path, height=1.75, max_frames=24)
    assert m.fps == pytest.approx(60.0) and m.meta["frames"] == 24
    assert m.num_frames == 24 - len(m.meta["no_person_frames"]) + m.meta["filled_frames"]
    assert estimate_standing_height(m.keypoints) == pytest.approx(1.75, rel=0.01)
    lengths = np.linalg.norm(link_vectors(m.keypoints), axis=-1)
    mad = np.median(np.abs(lengths - np.median(lengths, 0)), 0) / np.median(lengths, 0)
    assert mad.max() < 0.05
    assert np.isfinite(m.keypoints).all()


@pytest.mark.slow
def test_retarget_a_video_end_to_end(tmp_path):
    """`br-sdk retarget VIDEO` → one robot frame per kept video frame, and playback's kinematic checks."""
    import json
    import subprocess
    import sys

    path = _video_or_skip("pose2sim_cam01.mp4")
    out = tmp_path / "g1.npz"
    r = subprocess.run([sys.executable, "-m", "br_sdk.cli", "retarget", str(path), "--robot", "unitree_g1", "--refine",
                        "--out", str(out), "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["frames"] == 100
    p = subprocess.run([sys.executable, "-m", "br_sdk.cli", "playback", str(out), "--robot", "unitree_g1", "--json"],
                       capture_output=True, text=True, timeout=600)
    doc = json.loads(p.stdout)
    assert doc["limit_frames"] == 0 and doc["penetration_frames"] == 0 and doc["self_collision_frames"] == 0
