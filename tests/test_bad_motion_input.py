"""Bad motion input through the CLI, each case in a new process as a user runs it: exit status 2, one line on
stderr naming the file, the field and the fix, no traceback, and no output file left behind. A single pose is
not bad input: it retargets."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from br_sdk.core.motion_types import RobotMotion
from br_sdk.human.generator import generate_clip


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "br_sdk.cli", *args], capture_output=True, text=True, timeout=300,
                          env=os.environ.copy())


def _assert_one_line_error(r: subprocess.CompletedProcess, out: Path | None, *must_contain: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("error: ") and "fix:" in lines[0], lines[0]
    for s in must_contain:
        assert s in lines[0], f"{s!r} not in {lines[0]!r}"
    if out is not None:
        assert not out.exists(), f"{out} was written although the command failed"
    return lines[0]


@pytest.fixture(scope="module")
def walk():
    return generate_clip("walk", seed=2, duration=1.0)


@pytest.fixture(scope="module")
def g1_motion(tmp_path_factory, walk) -> RobotMotion:
    import br_sdk

    return br_sdk.retarget(walk, "unitree_g1", method="ik")


def _retarget(inp: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    return _cli("retarget", str(inp), "--robot", "unitree_g1", "--method", "ik", "--out", str(out), *extra)


def test_keypoints_in_millimetres_are_refused_with_the_units_fix(tmp_path, walk):
    src = tmp_path / "walk_mm.npz"
    np.savez(src, keypoints=walk.keypoints * 1000.0, fps=walk.fps)
    out = tmp_path / "g1.npz"
    line = _assert_one_line_error(_retarget(src, out), out, str(src), "keypoints", "mm", "--units mm")
    assert "m tall" in line
    r = _retarget(src, out, "--units", "mm")  # the fix it names works
    assert r.returncode == 0, r.stderr
    assert RobotMotion.load(out).num_frames == walk.num_frames


@pytest.mark.parametrize("case", ["seventeen_keypoints", "nan_frames", "no_fps"])
def test_malformed_keypoint_files(tmp_path, walk, case):
    src = tmp_path / f"{case}.npz"
    kp = walk.keypoints.copy()
    if case == "seventeen_keypoints":
        np.savez(src, keypoints=kp[:, :17], fps=walk.fps)
    elif case == "nan_frames":
        kp[5:8, 3] = np.nan
        np.savez(src, keypoints=kp, fps=walk.fps)
    else:
        np.savez(src, keypoints=kp)
    out = tmp_path / "g1.npz"
    _assert_one_line_error(_retarget(src, out), out, str(src))


@pytest.mark.parametrize("case", ["zero_quaternion", "nan_quaternion", "nan_joint", "wrong_joint_count"])
def test_malformed_robot_motions_are_refused_by_playback(tmp_path, g1_motion, case):
    d = {k: np.asarray(v).copy() for k, v in np.load(_save(g1_motion, tmp_path / "ok.npz")).items()}
    field = {"zero_quaternion": "root_quat", "nan_quaternion": "root_quat", "nan_joint": "dof_pos",
             "wrong_joint_count": "dof_pos"}[case]
    if case == "zero_quaternion":
        d["root_quat"][3] = 0.0
    elif case == "nan_quaternion":
        d["root_quat"][4, 2] = np.nan
    elif case == "nan_joint":
        d["dof_pos"][2, 5] = np.nan
    else:
        d["dof_pos"] = d["dof_pos"][:, :-1]
    bad = tmp_path / f"{case}.npz"
    np.savez(bad, **d)
    video = tmp_path / "v.mp4"
    _assert_one_line_error(_cli("playback", str(bad), "--robot", "unitree_g1", "--video", str(video)), video,
                           str(bad), field)


def _save(m: RobotMotion, path: Path) -> Path:
    m.save(path)
    return path


def test_unknown_robot_and_missing_output_folder(tmp_path, walk):
    src = tmp_path / "walk.npz"
    np.savez(src, keypoints=walk.keypoints, fps=walk.fps)
    r = _cli("retarget", str(src), "--robot", "no_such_robot", "--out", str(tmp_path / "x.npz"))
    _assert_one_line_error(r, tmp_path / "x.npz", "no_such_robot")
    out = tmp_path / "missing" / "g1.npz"
    _assert_one_line_error(_retarget(src, out), out, "--out")


@pytest.mark.parametrize("method", ["decoder", "ik"])
def test_a_single_pose_retargets(tmp_path, walk, method):
    """One frame (a pose, not a motion) is retargeted to one robot frame near the same pose of a longer clip."""
    src = tmp_path / "pose.npz"
    np.savez(src, keypoints=walk.keypoints[10:11], fps=walk.fps)
    out = tmp_path / "pose_g1.npz"
    r = _cli("retarget", str(src), "--robot", "unitree_g1", "--method", method, "--out", str(out))
    assert r.returncode == 0, r.stderr
    one = RobotMotion.load(out)
    assert one.num_frames == 1 and one.fps == walk.fps
    import br_sdk

    emb = br_sdk.get_robot("unitree_g1")
    got = emb.keypoints(one.root_pos, one.root_quat, one.dof_pos)[0]
    target = br_sdk.retarget(walk, emb, method="ik")
    want = emb.keypoints(target.root_pos, target.root_quat, target.dof_pos)[10]
    d = got - want
    d[:, :2] -= d[:, :2].mean(axis=0)  # in context, the root follows the clip's path scaled to the robot: up to a shift
    assert np.linalg.norm(d, axis=-1).mean() < 0.03  # within a few cm of the same pose solved in context
