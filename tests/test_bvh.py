"""BVH parser, skeleton maps, units, axes, grounding and contacts."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from br_sdk.core.errors import MotionError
from br_sdk.core.keypoints import KEYPOINT_INDEX as K
from br_sdk.human.bvh import bvh_positions, parse_bvh
from br_sdk.human.loader import estimate_standing_height, load_motion, resample
from br_sdk.human.skeletons import detect_bvh_skeleton, normalize_joint_name

SHARED = Path(__file__).resolve().parents[2] / "shared"
BVH_DIR = SHARED / "motions" / "bvh"
needs_shared = pytest.mark.skipif(not BVH_DIR.is_dir(), reason=f"test data not found at {BVH_DIR}")

# A tiny Mixamo-style skeleton, in cm, Y-up, facing +z: x is the character's left.
LEG = """
JOINT mixamorig:{S}UpLeg
{{ OFFSET {X} -5 0
  CHANNELS 3 Zrotation Xrotation Yrotation
  JOINT mixamorig:{S}Leg
  {{ OFFSET 0 -42 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT mixamorig:{S}Foot
    {{ OFFSET 0 -42 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT mixamorig:{S}ToeBase
      {{ OFFSET 0 -7 12
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site {{ OFFSET 0 0 5 }}
      }}
    }}
  }}
}}"""
ARM = """
JOINT mixamorig:{S}Shoulder
{{ OFFSET {X1} 10 0
  CHANNELS 3 Zrotation Xrotation Yrotation
  JOINT mixamorig:{S}Arm
  {{ OFFSET {X2} 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT mixamorig:{S}ForeArm
    {{ OFFSET {X3} 0 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT mixamorig:{S}Hand
      {{ OFFSET {X4} 0 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT mixamorig:{S}HandIndex1
        {{ OFFSET {X5} 0 0
          CHANNELS 3 Zrotation Xrotation Yrotation
          End Site {{ OFFSET 3 0 0 }}
        }}
      }}
    }}
  }}
}}"""


def mixamo_text(frames: list[list[float]], frame_time: float = 1 / 30) -> str:
    arms = "".join(ARM.format(S=s, X1=g * 5, X2=g * 12, X3=g * 28, X4=g * 25, X5=g * 9)
                   for s, g in (("Left", 1), ("Right", -1)))
    legs = "".join(LEG.format(S=s, X=g * 9) for s, g in (("Left", 1), ("Right", -1)))
    spine = f"""
JOINT mixamorig:Spine
{{ OFFSET 0 10 0
  CHANNELS 3 Zrotation Xrotation Yrotation
  JOINT mixamorig:Spine1
  {{ OFFSET 0 12 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT mixamorig:Spine2
    {{ OFFSET 0 12 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      {arms}
      JOINT mixamorig:Neck
      {{ OFFSET 0 14 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT mixamorig:Head
        {{ OFFSET 0 10 0
          CHANNELS 3 Zrotation Xrotation Yrotation
          End Site {{ OFFSET 0 18 0 }}
        }}
      }}
    }}
  }}
}}"""
    head = ("HIERARCHY\nROOT mixamorig:Hips\n{ OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition "
            f"Zrotation Xrotation Yrotation\n{legs}\n{spine}\n}}\n")
    rows = "\n".join(" ".join(f"{v:g}" for v in r) for r in frames)
    return f"{head}MOTION\nFrames: {len(frames)}\nFrame Time: {frame_time}\n{rows}\n"


NCHAN = 6 + 3 * (4 * 2 + 5 * 2 + 3 + 2)  # root + legs + arms + spine + neck/head


def test_parser_counts_and_rest_pose_positions(tmp_path: Path) -> None:
    f = tmp_path / "m.bvh"
    f.write_text(mixamo_text([[0, 100, 0] + [0] * (NCHAN - 3)]))
    data = parse_bvh(f)
    assert data.motion.shape == (1, NCHAN)
    assert data.fps == pytest.approx(30.0)
    pos = bvh_positions(data)[0]
    idx = {n: i for i, n in enumerate(data.names)}
    # left foot = hips + (9, -5, 0) + (0, -42, 0) + (0, -42, 0)
    np.testing.assert_allclose(pos[idx["mixamorig:LeftFoot"]], [9, 100 - 89, 0])
    np.testing.assert_allclose(pos[idx["mixamorig:LeftToeBase/end"]], [9, 4, 17])


def test_rotation_order_is_intrinsic_in_listed_order(tmp_path: Path) -> None:
    # Spine rotated Zrotation=90 then Xrotation=90 (listed order): R = Rz(90) Rx(90); Spine1 offset (0, 12, 0)
    # → Rz(90) Rx(90) (0, 12, 0) = Rz(90) (0, 0, 12) = (0, 0, 12).
    row = [0, 100, 0] + [0] * (NCHAN - 3)
    data = parse_bvh("x", text=mixamo_text([row]))
    spine_col = next(j.channel_start for j in data.joints if j.name == "mixamorig:Spine")
    row[spine_col:spine_col + 3] = [90, 90, 0]
    data = parse_bvh("x", text=mixamo_text([row]))
    pos = bvh_positions(data)[0]
    idx = {n: i for i, n in enumerate(data.names)}
    np.testing.assert_allclose(pos[idx["mixamorig:Spine1"]] - pos[idx["mixamorig:Spine"]], [0, 0, 12], atol=1e-9)


def test_malformed_files_raise_one_line_motion_errors(tmp_path: Path) -> None:
    good = mixamo_text([[0, 100, 0] + [0] * (NCHAN - 3)])
    cases = {"nomotion.bvh": good.split("MOTION")[0], "short.bvh": good.replace("Frames: 1", "Frames: 3"),
             "row.bvh": good.rstrip() + " 7\n", "chan.bvh": good.replace("Zrotation Xrotation Yrotation", "Wrot", 1)}
    for name, text in cases.items():
        f = tmp_path / name
        f.write_text(text)
        with pytest.raises(MotionError) as e:
            load_motion(f)
        assert str(f) in str(e.value) and "\n" not in str(e.value)


def test_mixamo_loads_in_cm_z_up_left_on_left(tmp_path: Path) -> None:
    frames = [[0, 100, 3.0 * i] + [0] * (NCHAN - 3) for i in range(40)]  # walking forward (+z) 3 cm a frame
    f = tmp_path / "walk.bvh"
    f.write_text(mixamo_text(frames))
    m = load_motion(f)
    assert m.meta["skeleton"] == "mixamo"
    assert m.meta["units"] == "cm"
    kp = m.keypoints
    # thigh 42 cm → 0.42 m exactly
    np.testing.assert_allclose(np.linalg.norm(kp[:, K["left_knee"]] - kp[:, K["left_hip"]], axis=1), 0.42, atol=1e-5)
    # Y-up +z forward becomes Z-up -y forward; up is z; left is +x = z × forward
    fwd = kp[-1, 0] - kp[0, 0]
    assert fwd[1] < -1.0 and abs(fwd[0]) < 1e-6
    left = np.cross([0, 0, 1], fwd / np.linalg.norm(fwd))
    assert ((kp[:, K["left_hip"]] - kp[:, K["right_hip"]]) @ left > 0).all()
    assert ((kp[:, K["left_hand"]] - kp[:, K["right_hand"]]) @ left > 0).all()
    # grounded: toe base (7 cm below the ankle) at z = 0, head above the pelvis
    np.testing.assert_allclose(kp[:, K["left_foot"], 2], 0.0, atol=1e-6)
    assert (kp[:, K["torso"], 2] > kp[:, K["pelvis"], 2]).all()
    # resample to 10 fps and override units
    m10 = load_motion(f, fps=10)
    assert m10.fps == 10 and m10.num_frames == 14
    np.testing.assert_allclose(m10.keypoints[1], kp[3], atol=1e-5)
    big = load_motion(f, units=0.012)  # 175 units × 0.012 m: a 2.1 m person
    assert big.meta["unit_scale"] == 0.012
    with pytest.raises(MotionError, match="--units cm"):  # 175 inches is no person's height
        load_motion(f, units="inch")


def test_resample_linear_exact() -> None:
    t = np.arange(7, dtype=float)
    kp = np.zeros((7, 18, 3))
    kp[..., 0] = t[:, None]
    out, _ = resample(kp, 30.0, 45.0)
    np.testing.assert_allclose(out[:, 0, 0], np.arange(10) * 30 / 45)


def test_name_normalisation_and_detection() -> None:
    assert normalize_joint_name("mixamorig:LeftHandIndex1") == "lefthandindex1"
    assert normalize_joint_name("L_Wrist_End") == "lwristend"
    lafan = ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe", "Spine", "Spine1", "Spine2", "LeftHand"]
    assert detect_bvh_skeleton(lafan).name == "lafan1"
    assert detect_bvh_skeleton(["Hips", "LHipJoint", "LowerBack", "Spine1", "LeftHand"]).name == "cmu"


@needs_shared
@pytest.mark.parametrize("name,skeleton,units", [("cmu_02_01", "cmu", "cmu"), ("cmu_01_14", "cmu", "cmu"),
                                                 ("sfu_0005_walking001", "sfu", "inch")])
def test_shared_bvh_files(name: str, skeleton: str, units: str) -> None:
    m = load_motion(BVH_DIR / f"{name}.bvh")
    assert m.meta["skeleton"] == skeleton and m.meta["units"] == units
    assert m.keypoints.shape[1:] == (18, 3) and np.isfinite(m.keypoints).all()
    assert 1.5 <= estimate_standing_height(m.keypoints) <= 1.9
    c = m.contacts
    assert c.any(axis=0).all()
    foot_z = m.keypoints[:, [K["left_foot"], K["right_foot"]], 2]
    within = np.abs(foot_z[c]) <= 0.03
    assert within.mean() >= 0.95, within.mean()
    # upright: shoulders above hips above knees above ankles on average
    z = m.keypoints[..., 2].mean(axis=0)
    assert z[K["left_shoulder"]] > z[K["left_hip"]] > z[K["left_knee"]] > z[K["left_ankle"]]


@needs_shared
@pytest.mark.parametrize("name", ["cmu_02_01", "sfu_0005_walking001"])
def test_shared_walks_keep_left_on_the_left(name: str) -> None:
    kp = load_motion(BVH_DIR / f"{name}.bvh").keypoints
    fwd = kp[-1, 0] - kp[0, 0]
    fwd[2] = 0
    left = np.cross([0, 0, 1], fwd / np.linalg.norm(fwd))
    for a, b in (("left_hip", "right_hip"), ("left_shoulder", "right_shoulder"), ("left_foot", "right_foot")):
        assert ((kp[:, K[a]] - kp[:, K[b]]) @ left).mean() > 0.05
    # toes point forward: (foot - ankle) · fwd > 0 on average
    toe = kp[:, K["left_foot"]] - kp[:, K["left_ankle"]]
    assert (toe @ (fwd / np.linalg.norm(fwd))).mean() > 0.03


@needs_shared
def test_cmu_walk_contacts_alternate() -> None:
    m = load_motion(BVH_DIR / "cmu_02_01.bvh", fps=30)
    assert m.fps == 30 and m.num_frames == pytest.approx(343 / 4, abs=1)
    c = m.contacts
    assert (c[:, 0] != c[:, 1]).any() and (c.any(axis=1)).mean() > 0.9  # a walk always has a foot down
