"""MuJoCo playback (br_sdk.evaluation.playback, ``br-sdk playback``): kinematic checks on hand-made motions, video files."""
from __future__ import annotations

import json

import numpy as np
import pytest

import br_sdk
from br_sdk.cli import main
from br_sdk.core.motion_types import RobotMotion
from br_sdk.evaluation.playback import PlaybackError, kinematic_checks, render_video

FPS = 30.0


@pytest.fixture
def mini(mini_spec):
    return br_sdk.register_robot(mini_spec)


def _standing(emb, n: int) -> RobotMotion:
    qpos = emb.nominal_qpos()
    return RobotMotion(np.repeat(qpos[None, :3], n, 0).astype(np.float32),
                       np.repeat(qpos[None, 3:7], n, 0).astype(np.float32),
                       np.repeat(emb.nominal_dof()[None], n, 0).astype(np.float32), FPS, emb.joint_names, emb.name,
                       emb.spec_sha256)


def test_the_nominal_pose_passes_every_check(mini):
    doc = kinematic_checks(_standing(mini, 10), mini)
    assert doc["frames"] == 10
    for key in ("limit", "speed", "penetration", "self_collision"):
        assert doc[f"{key}_frames"] == 0, key
    assert doc["penetration_max_mm"] < 1.0  # the nominal root height puts the soles on the ground


def test_limits_speed_and_penetration_are_found_where_they_are(mini):
    """A knee 0.2 rad past its upper limit on frames 5-7 (limit frames 5, 6, 7; the jumps in and out exceed its
    10 rad/s velocity limit at 30 fps), and the whole robot 5 cm into the ground from frame 12 on (the box feet
    5 cm deep: MuJoCo's contact distance)."""
    n = 20
    rm = _standing(mini, n)
    j = list(mini.joint_names).index("left_knee")
    rm.dof_pos[5:8, j] = mini.limits.upper[j] + 0.2
    rm.root_pos[12:, 2] -= 0.05
    doc = kinematic_checks(rm, mini)
    assert doc["limit_frames"] == 3 and doc["limit_first_frames"] == [5, 6, 7]
    assert doc["limit_joints"] == ["left_knee"] and doc["limit_max_excess"] == pytest.approx(0.2, abs=1e-5)
    assert doc["speed_joints"] == ["left_knee"] and set(doc["speed_first_frames"]) <= {4, 5, 7, 8}
    assert doc["penetration_first_frames"][0] == 12 and doc["penetration_frames"] == n - 12
    assert doc["penetration_max_mm"] == pytest.approx(50.0, abs=2.0)


def test_physics_assistance_is_zero_standing_and_the_weight_floating(mini):
    """Standing at the nominal pose the feet carry the robot: the root assistance is a few % of its weight; the same
    pose 10 cm above the ground needs all of it (1.0 ± 0.05 of the weight on average), and the joints track."""
    from br_sdk.evaluation.playback import physics_replay

    stand = physics_replay(_standing(mini, 45), mini)
    lifted = _standing(mini, 45)
    lifted.root_pos[:, 2] += 0.1
    floating = physics_replay(lifted, mini)
    assert stand["assist_force_mean"] < 0.1 and stand["keypoint_drift_mm"] < 10
    assert floating["assist_force_mean"] == pytest.approx(1.0, abs=0.05)
    assert floating["joint_error_deg"] < 1.0


def test_video_has_one_frame_per_output_frame(mini, tmp_path):
    """45 motion frames at 30 fps rendered at 15 fps: 23 frames of the asked size in the MP4 (decoded with PyAV)."""
    import av

    try:
        path = render_video(_standing(mini, 45), mini, tmp_path / "v.mp4", width=96, height=64, fps=15.0)
    except PlaybackError as e:
        pytest.skip(f"no offscreen OpenGL here: {e}")
    with av.open(str(path)) as c:
        frames = list(c.decode(video=0))
    assert len(frames) == 23 and (frames[0].width, frames[0].height) == (96, 64)
    assert frames[0].to_ndarray(format="rgb24").std() > 1.0  # not a blank image
    assert not list(tmp_path.glob("*.part*"))
    with pytest.raises(PlaybackError, match="mp4"):
        render_video(_standing(mini, 5), mini, tmp_path / "v.avi")


def test_cli_json_and_errors(mini, tmp_path, capsys):
    path = _standing(mini, 12).save(tmp_path / "m.npz")
    assert main(["playback", str(path), "--robot", mini.name, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["robot"] == mini.name and doc["frames"] == 12 and doc["penetration_frames"] == 0
    assert main(["playback", str(path), "--robot", mini.name, "--physics", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["physics"]["assist_force_mean"] < 0.2
    assert main(["playback", str(path), "--robot", "unitree_g1"]) == 2
    assert "not 'unitree_g1'" in capsys.readouterr().err
