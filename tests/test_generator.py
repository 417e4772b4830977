"""The parametric human and the motion generator."""
from __future__ import annotations

import itertools
import json
from argparse import ArgumentParser
from pathlib import Path

import numpy as np
import pytest

from br_sdk.cli.human_commands import add_generate_parser
from br_sdk.core.keypoints import KEYPOINT_INDEX as K
from br_sdk.core.keypoints import PARENTS
from br_sdk.human.body import DOF_INDEX, JOINT_RANGES_DEG, Body, arm_ik, forward_kinematics, root_rotation
from br_sdk.human.generator import MOTION_KINDS, generate_clip, generate_motions, soft_clip
from br_sdk.human.loader import load_motion

CLIPS = {kind: generate_clip(kind, seed=7, duration=4.0) for kind in MOTION_KINDS}


def _interior_angle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    u, v = a - b, c - b
    cos = (u * v).sum(-1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def test_rest_pose_proportions() -> None:
    body = Body.from_height(1.75)
    kp, heels = forward_kinematics(body, np.zeros((1, 27)), np.array([[0, 0, 1.0]]), np.eye(3)[None])
    kp = kp[0]
    # hand-computed: hip joints level with the pelvis (it is their midpoint), 0.048 H to the side;
    # foot = ankle + (0.075 H, 0, -0.039 H); chest 0.20 H above the pelvis
    np.testing.assert_allclose(kp[K["left_hip"]], [0, 0.048 * 1.75, 1.0])
    np.testing.assert_allclose(kp[K["pelvis"]], (kp[K["left_hip"]] + kp[K["right_hip"]]) / 2)
    np.testing.assert_allclose(kp[K["torso"]], [0, 0, 1 + 0.20 * 1.75])
    np.testing.assert_allclose(kp[K["left_foot"]] - kp[K["left_ankle"]], [0.075 * 1.75, 0, -0.039 * 1.75])
    assert kp[K["left_shoulder"], 1] > 0 > kp[K["right_shoulder"], 1]  # +y is left
    np.testing.assert_allclose(heels[0, :, 2], kp[K["left_foot"], 2])  # flat feet


def test_joint_sign_conventions() -> None:
    body = Body.from_height(1.7)
    def fk(**deg: float) -> np.ndarray:
        a = np.zeros((1, 27))
        for k, v in deg.items():
            a[0, DOF_INDEX[k]] = np.radians(v)
        return forward_kinematics(body, a, np.zeros((1, 3)), np.eye(3)[None])[0][0]
    k = fk(l_hip_flex=90.0)
    assert k[K["left_knee"], 0] > 0.2  # thigh forward
    k = fk(l_shoulder_abd=90.0, r_shoulder_abd=90.0)
    assert k[K["left_elbow"], 1] > k[K["left_shoulder"], 1] + 0.2 and k[K["right_elbow"], 1] < -0.2  # outward
    k = fk(l_knee=90.0)
    assert k[K["left_ankle"], 0] < -0.3  # shank backward
    k = fk(l_elbow=90.0)
    assert k[K["left_wrist"], 0] > 0.2  # forearm forward
    k = fk(l_elbow=90.0, l_shoulder_rot=60.0)
    assert k[K["left_wrist"], 1] < k[K["left_elbow"], 1]  # internal rotation brings the hand to the midline


def test_arm_ik_reaches_targets() -> None:
    body = Body.from_height(1.8)
    rng = np.random.default_rng(0)
    for side in ("left", "right"):
        for _ in range(10):
            d = rng.normal(size=3)
            d = d / np.linalg.norm(d) * rng.uniform(0.3, 0.95) * (body.upper_arm + body.forearm)
            ang = arm_ik(body, d, side)
            a = np.zeros((1, 27))
            for k, v in ang.items():
                a[0, DOF_INDEX[k]] = np.radians(v)
            kp = forward_kinematics(body, a, np.zeros((1, 3)), np.eye(3)[None])[0][0]
            np.testing.assert_allclose(kp[K[f"{side}_wrist"]] - kp[K[f"{side}_shoulder"]], d, atol=1e-6)


@pytest.mark.parametrize("kind", list(MOTION_KINDS))
def test_clip_invariants(kind: str) -> None:
    m = CLIPS[kind]
    kp = m.keypoints.astype(np.float64)
    assert m.num_frames == 120 and m.fps == 30
    lengths = np.linalg.norm(kp[:, 1:] - kp[:, list(PARENTS[1:])], axis=-1)
    assert np.ptp(lengths, axis=0).max() < 1e-3  # segment lengths constant to 1 mm
    assert kp[..., 2].min() >= -0.01  # nothing goes more than 1 cm below the ground
    ang = m.meta["joint_angles_deg"]
    for name, (lo, hi) in JOINT_RANGES_DEG.items():
        assert lo <= ang[:, DOF_INDEX[name]].min() and ang[:, DOF_INDEX[name]].max() <= hi, name
    # knee / elbow flexion measured on the keypoints agrees with the stated ranges
    for side in ("left", "right"):
        knee = 180 - _interior_angle(kp[:, K[f"{side}_hip"]], kp[:, K[f"{side}_knee"]], kp[:, K[f"{side}_ankle"]])
        np.testing.assert_allclose(knee, ang[:, DOF_INDEX[f"{side[0]}_knee"]], atol=0.05)
        elbow = 180 - _interior_angle(kp[:, K[f"{side}_shoulder"]], kp[:, K[f"{side}_elbow"]],
                                      kp[:, K[f"{side}_wrist"]])
        np.testing.assert_allclose(elbow, ang[:, DOF_INDEX[f"{side[0]}_elbow"]], atol=0.05)
    # FK of the recorded angles and root reproduces the keypoints
    ypr = np.radians(m.meta["root_ypr_deg"].astype(np.float64))
    body = Body(**m.meta["body"])
    again, _ = forward_kinematics(body, np.radians(ang.astype(np.float64)), m.meta["root_pos"].astype(np.float64),
                                  root_rotation(ypr[:, 0], ypr[:, 1], ypr[:, 2]))
    np.testing.assert_allclose(again, kp, atol=1e-4)
    # contacts: a foot in contact is on the ground
    feet = kp[:, [K["left_foot"], K["right_foot"]], 2]
    assert m.contacts.any()
    assert (feet[m.contacts] < 0.05).all()


def test_walk_moves_forward_without_sliding() -> None:
    m = generate_clip("walk", seed=3, duration=8.0)
    kp = m.keypoints.astype(np.float64)
    assert np.linalg.norm(kp[-1, 0, :2] - kp[0, 0, :2]) > 2.0
    c = m.contacts
    step = np.linalg.norm(np.diff(kp[:, [K["left_foot"], K["right_foot"]], :2], axis=0), axis=-1)
    assert step[c[1:] & c[:-1]].mean() < 0.003  # < 3 mm/frame on contact frames
    assert (c[:, 0] & ~c[:, 1]).any() and (c[:, 1] & ~c[:, 0]).any()


def test_jump_has_a_flight_phase() -> None:
    m = generate_clip("jump", seed=2, duration=6.0)
    airborne = ~m.contacts.any(axis=1)
    assert airborne.any()
    assert m.keypoints[airborne][:, [K["left_foot"], K["right_foot"]], 2].min() > -1e-6


def test_crouch_and_climb_reach_deep_flexion() -> None:
    """Real mocap crouches, kneels and climbs: the library covers knees past 120° and hands overhead."""
    from br_sdk.human.body import DOF_INDEX

    crouch = np.concatenate([generate_clip("crouch", seed=s, duration=6.0).meta["joint_angles_deg"]
                             for s in range(4)])
    assert max(crouch[:, DOF_INDEX["l_knee"]].max(), crouch[:, DOF_INDEX["r_knee"]].max()) > 120
    assert crouch[:, DOF_INDEX["l_hip_flex"]].max() > 100
    climb = generate_clip("climb", seed=1, duration=8.0)
    kp = climb.keypoints
    overhead = kp[:, [K["left_hand"], K["right_hand"]], 2].max(1) > kp[:, [K["left_shoulder"]], 2][:, 0] + 0.3
    assert overhead.mean() > 0.2
    high_knee = kp[:, [K["left_knee"], K["right_knee"]], 2].max(1) > kp[:, 0, 2]
    assert high_knee.any()


def test_determinism_and_seed_dependence() -> None:
    a = generate_motions(0.5, seed=11)
    b = generate_motions(0.5, seed=11)
    c = generate_motions(0.5, seed=12)
    assert [m.name for m in a] == [m.name for m in b]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.keypoints, y.keypoints)
        np.testing.assert_array_equal(x.contacts, y.contacts)
    assert sum(m.num_frames for m in a) == 900
    assert not all(np.array_equal(x.keypoints, y.keypoints) for x, y in zip(a, c, strict=False))
    heights = [m.meta["body"]["height"] for m in generate_motions(3, seed=0)]
    assert min(heights) >= 1.45 and max(heights) <= 1.95 and np.ptp(heights) > 0.2


def test_soft_clip_is_inside_and_identity_in_the_middle() -> None:
    x = np.linspace(-300, 300, 2001)
    y = soft_clip(x, -50.0, 100.0)
    assert (y > -50).all() and (y < 100).all()
    mid = (x > -35) & (x < 85)
    np.testing.assert_allclose(y[mid], x[mid])
    assert (np.diff(y) >= 0).all()


def test_generate_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ap = ArgumentParser()
    add_generate_parser(ap.add_subparsers())
    args = ap.parse_args(["generate", "--out", str(tmp_path / "lib"), "--minutes", "0.4", "--seed", "5", "--json"])
    assert args.func(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["frames"] == 720 and doc["clips"] == len(doc["files"])
    m = load_motion(tmp_path / "lib" / doc["files"][0])
    assert m.fps == 30 and m.contacts is not None and m.meta["contacts"] == "file"
    assert json.loads((tmp_path / "lib" / "manifest.json").read_text())["seed"] == 5


# Winter's segment mass fractions on the keypoint segments (child keypoint), head above the shoulders
_MASS = {"torso": 0.497, "left_elbow": 0.028, "left_wrist": 0.016, "left_hand": 0.006, "right_elbow": 0.028,
         "right_wrist": 0.016, "right_hand": 0.006, "left_knee": 0.100, "left_ankle": 0.0465, "left_foot": 0.0145,
         "right_knee": 0.100, "right_ankle": 0.0465, "right_foot": 0.0145}


def _gait(m) -> dict[str, float]:
    """Gait figures over the steady part (2 s in from each end), from the keypoints, the contact labels and the
    body's FK of the recorded angles (heel points)."""
    kp = m.keypoints.astype(np.float64)
    c = np.asarray(m.contacts, bool)
    fps, n = m.fps, len(kp)
    lo, hi = round(2 * fps), n - round(2 * fps)
    com = np.zeros((n, 3))
    for name, w in _MASS.items():
        com += w * 0.5 * (kp[:, K[name]] + kp[:, PARENTS[K[name]]])
    sh = 0.5 * (kp[:, K["left_shoulder"]] + kp[:, K["right_shoulder"]])
    com = (com + 0.081 * (1.5 * sh - 0.5 * kp[:, K["torso"]])) / (sum(_MASS.values()) + 0.081)
    onsets = [i for i in range(lo, hi) if c[i, 0] and not c[i - 1, 0]]
    speed = np.linalg.norm(np.gradient(com[:, :2], axis=0), axis=1) * fps
    ripple = max(speed[a:b].max() / speed[a:b].min() - 1 for a, b in itertools.pairwise(onsets))
    period = round(np.median(np.diff(onsets)))
    pel = kp[:, K["pelvis"], :2]
    kern = np.ones(period) / period  # the stride-averaged path and its normal
    path = np.stack([np.convolve(np.pad(pel[:, i], period, mode="edge"), kern, "same")[period:-period]
                     for i in range(2)], 1)
    tan = np.gradient(path, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    lateral = ((pel - path) * np.stack([-tan[:, 1], tan[:, 0]], 1)).sum(1)
    sway = np.median([0.5 * np.ptp(lateral[a:b]) for a, b in itertools.pairwise(onsets)])
    ypr = np.radians(m.meta["root_ypr_deg"].astype(np.float64))
    _, heels = forward_kinematics(Body(**m.meta["body"]), np.radians(m.meta["joint_angles_deg"].astype(np.float64)),
                                  m.meta["root_pos"].astype(np.float64), root_rotation(*ypr.T))
    slips = []
    for s, side in enumerate(("left", "right")):
        pts = np.stack([kp[:, K[f"{side}_foot"]], heels[:, s]], 1)
        low = pts[..., 2].argmin(1)
        on = np.flatnonzero(c[lo:hi - 1, s] & c[lo + 1:hi, s]) + lo
        slips.append(np.linalg.norm(pts[on + 1, low[on], :2] - pts[on, low[on], :2], axis=1) * fps)
    both = c[lo:hi, 0] & c[lo:hi, 1]
    return {"double_support": both.mean(), "ripple": ripple, "sway": sway, "slip": np.concatenate(slips).mean(),
            "cycles": len(onsets) - 1, "cadence": 2 * fps / period}


@pytest.mark.parametrize("kind", ["walk", "walk_turn"])
@pytest.mark.parametrize("seed", [1, 4])
def test_generated_walk_is_a_human_gait(kind: str, seed: int) -> None:
    """Double support 10-30 % of the time, the CoM's speed within 25 % over each cycle, sway towards the stance
    foot, stance feet that stay put, a human cadence."""
    g = _gait(generate_clip(kind, seed=seed, duration=12.0))
    assert g["cycles"] >= 5
    assert 0.10 <= g["double_support"] <= 0.30, g
    assert g["ripple"] < 0.25, g
    assert g["sway"] > 0.01, g
    assert g["slip"] < 0.01, g
    assert 1.6 <= g["cadence"] <= 2.1, g


def test_a_short_walk_is_in_stride() -> None:
    """A walk shorter than WALK_MIN_S is the middle of a longer one: both feet swing within its first two seconds,
    and the support feet stay put."""
    from br_sdk.human.generator import WALK_MIN_S

    m = generate_clip("walk", seed=0, duration=1.5)
    assert m.num_frames / m.fps < WALK_MIN_S
    assert (~m.contacts).any(axis=0).all()
    feet = m.keypoints[:, [K["left_foot"], K["right_foot"]], :2].astype(np.float64)
    both = m.contacts[1:] & m.contacts[:-1]
    heels_down = np.diff(feet, axis=0)[both]  # a toe in the heel rocker moves, a flat or toe-rocking foot does not
    assert np.median(np.linalg.norm(heels_down, axis=-1)) < 1e-4


def test_leg_ik_inverts_the_body_fk() -> None:
    """Random leg poses (walking's ranges: the foot never along the hip→ankle line, where the knee's axis is
    undefined) through the body's FK: the ankle and the sole frame (heel → toe, sole → ankle) handed to the walk's
    leg IK give angles whose FK puts knee, ankle, toe and heel back where they were."""
    from br_sdk.human.generator import _leg_ik

    rng = np.random.default_rng(0)
    body = Body.from_height(1.7)
    n = 200
    ang = np.zeros((n, 27))
    for p in ("l", "r"):
        for name, (lo, hi) in {"hip_flex": (-15, 60), "hip_abd": (-15, 25), "hip_rot": (-25, 25), "knee": (5, 90),
                               "ankle_dorsi": (-35, 25), "ankle_inv": (-15, 20)}.items():  # walking's ranges
            ang[:, DOF_INDEX[f"{p}_{name}"]] = rng.uniform(lo, hi, n)
    rot = root_rotation(rng.uniform(-3, 3, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-0.2, 0.2, n))
    root = rng.normal(size=(n, 3))
    kp, heels = forward_kinematics(body, np.radians(ang), root, rot)
    again = ang.copy()
    for s, (side, p) in enumerate((("left", "l"), ("right", "r"))):
        an, toe, heel = kp[:, K[f"{side}_ankle"]], kp[:, K[f"{side}_foot"]], heels[:, s]
        x = (toe - heel) / np.linalg.norm(toe - heel, axis=1, keepdims=True)
        sole = heel + (body.heel_back / (body.heel_back + body.foot_forward)) * (toe - heel)
        z = (an - sole) / np.linalg.norm(an - sole, axis=1, keepdims=True)
        r_foot = np.stack([x, np.cross(z, x), z], axis=2)
        legs = _leg_ik(body, side, kp[:, K[f"{side}_hip"]], rot, an, r_foot)
        for i, name in enumerate(("hip_flex", "hip_abd", "hip_rot", "knee", "ankle_dorsi", "ankle_inv")):
            again[:, DOF_INDEX[f"{p}_{name}"]] = legs[:, i]
    kp2, heels2 = forward_kinematics(body, np.radians(again), root, rot)
    legs_kp = [K[f"{s}_{j}"] for s in ("left", "right") for j in ("knee", "ankle", "foot")]
    np.testing.assert_allclose(kp2[:, legs_kp], kp[:, legs_kp], atol=1e-6)
    np.testing.assert_allclose(heels2, heels, atol=1e-6)
