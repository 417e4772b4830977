"""MuJoCo playback (br_sdk.evaluation.playback, ``br-sdk playback``): kinematic checks on hand-made motions, the
physics verdict, video files."""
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


def test_physics_check_standing_and_floating(mini):
    """``--physics``: standing at the nominal pose is feasible (the feet carry the weight) and executed to
    the end; the same pose 10 cm above the ground is infeasible (the whole weight is
    residual)."""
    from br_sdk.evaluation.playback import physics_check

    doc, sim = physics_check(_standing(mini, 15), mini)
    assert doc["feasible"] and doc["feasibility"]["residual_force_p95"] < 1e-3
    assert doc["feasibility"]["torque_ratio_p95"] < 1.0
    assert doc["exec_success"] and doc["exec_frames"] == 15 and doc["failure"] is None
    assert sim.shape == (15, mini.model.nq) and doc["exec_mampjpe_mm"] < 20
    lifted = _standing(mini, 15)
    lifted.root_pos[:, 2] += 0.1
    doc, sim = physics_check(lifted, mini, execute=False)
    assert not doc["feasible"] and doc["feasibility"]["residual_force_p95"] == pytest.approx(1.0, abs=1e-3)
    assert sim is None and doc["exec_success"] is None and doc["exec"] == "skipped"
    json.dumps(doc, allow_nan=False)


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


def test_video_with_a_ghost(mini, tmp_path):
    """With executed states the simulated robot is drawn solid and the reference as a translucent ghost: where the
    two differ (the simulated robot held 20 cm to the side) the picture differs from the plain replay; executed
    states of the wrong width are refused."""
    import av

    rm = _standing(mini, 6)
    sim = rm.qpos()[:3].copy()
    sim[:, 1] += 0.2
    try:
        plain = render_video(rm, mini, tmp_path / "a.mp4", width=64, height=48)
    except PlaybackError as e:
        pytest.skip(f"no offscreen OpenGL here: {e}")
    ghost = render_video(rm, mini, tmp_path / "b.mp4", width=64, height=48, sim_qpos=sim)

    def frames(p):
        with av.open(str(p)) as c:
            return [f.to_ndarray(format="rgb24").astype(float) for f in c.decode(video=0)]

    a, b = frames(plain), frames(ghost)
    assert len(a) == len(b) == 6
    assert np.abs(a[-1] - b[-1]).mean() > 1.0  # after the executed 3 frames the last state is held
    with pytest.raises(PlaybackError, match="executed states"):
        render_video(rm, mini, tmp_path / "c.mp4", width=64, height=48, sim_qpos=sim[:, :5])


def test_cli_json_and_errors(mini, tmp_path, capsys):
    path = _standing(mini, 12).save(tmp_path / "m.npz")
    assert main(["playback", str(path), "--robot", mini.name, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["robot"] == mini.name and doc["frames"] == 12 and doc["penetration_frames"] == 0
    assert main(["playback", str(path), "--robot", mini.name, "--physics", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["feasible"] is True and doc["feasibility"]["residual_force_p95"] < 0.01
    from br_sdk.evaluation.playback import physics_check

    want, _ = physics_check(_standing(mini, 12), mini)  # the library on the same motion: what the CLI must print
    for key in ("torque_ratio_p95", "residual_moment_p95", "friction_use_p95", "longest_bad_run_frames"):
        assert doc["feasibility"][key] == pytest.approx(want["feasibility"][key], rel=1e-6, abs=1e-9), key
    assert doc["exec_success"] is True and doc["exec_frames"] == 12 and doc["failure"] is None
    assert doc["exec_mampjpe_mm"] == pytest.approx(want["exec_mampjpe_mm"], rel=1e-6, abs=1e-9)
    assert main(["playback", str(path), "--robot", mini.name, "--physics", "--no-exec"]) == 0
    out = capsys.readouterr().out
    assert "feasibility: feasible" in out and "skipped" in out
    assert main(["playback", str(path), "--robot", mini.name, "--physics", "--mu", "0"]) == 2
    assert "--mu" in capsys.readouterr().err
    assert main(["playback", str(path), "--robot", "unitree_g1"]) == 2
    assert "not 'unitree_g1'" in capsys.readouterr().err
    assert main(["playback", str(path), "--robot", mini.name, "--video", str(tmp_path / "v.mp4"), "--width", "8"]) == 2
    err = capsys.readouterr().err
    assert "--video" in err and "8×480" in err and not (tmp_path / "v.mp4").exists()


def test_playback_is_one_library_call(mini, tmp_path):
    """``br_sdk.evaluation.playback.playback`` does what the command does: checks, physics, errors naming its
    parameters (the CLI maps them to flags)."""
    from br_sdk.evaluation.playback import PlaybackError, playback

    rm = _standing(mini, 12)
    doc = playback(rm.save(tmp_path / "m.npz"), mini.name, physics=True, execute=False)
    assert doc["frames"] == 12 and doc["feasible"] is True and doc["exec_success"] is None
    assert doc["motion"].endswith("m.npz") and doc["robot"] == mini.name
    with pytest.raises(PlaybackError) as e:
        playback(rm, mini, physics=True, mu=-1.0)
    assert e.value.field == "mu"
    with pytest.raises(PlaybackError) as e:
        playback(rm, mini, video=tmp_path / "v.mp4", video_fps=0.0)
    assert e.value.field == "video"
