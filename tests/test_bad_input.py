"""Bad input: each case exits non-zero with one line naming the file, the field and the fix,
and leaves nothing registered."""
from __future__ import annotations

import subprocess
import sys

import pytest
import yaml
from minirobot import spec_dict, urdf_text, write_robot


def register(path, env_home) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "br_sdk.cli", "register", str(path)], capture_output=True, text=True,
                          env=_env(env_home), timeout=300)


def _env(home):
    import os

    return {**os.environ, "BR_SDK_HOME": str(home)}


def assert_clean_failure(r: subprocess.CompletedProcess, home, *must_contain: str) -> str:
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1, r.stderr
    line = lines[0]
    assert "Traceback" not in r.stderr
    assert "fix:" in line, line
    for s in must_contain:
        assert s in line, f"{s!r} not in {line!r}"
    registered = list((home / "embodiments").glob("*/embodiment.yaml")) if (home / "embodiments").exists() else []
    assert registered == [], "a failed registration left files behind"
    return line


def test_malformed_xml(tmp_path, isolated_home):
    p = write_robot(tmp_path / "r", urdf=urdf_text()[:-40])
    assert_clean_failure(register(p, isolated_home), isolated_home, "mini.urdf", "malformed XML")


def test_missing_collision_mesh(tmp_path, isolated_home):
    p = write_robot(tmp_path / "r", urdf=urdf_text(foot_mesh="meshes/left_foot.stl"))
    assert_clean_failure(register(p, isolated_home), isolated_home, "mini.urdf", "left_foot", "collision mesh")


def test_missing_visual_mesh_is_dropped_with_a_warning(tmp_path, isolated_home):
    p = write_robot(tmp_path / "r", urdf=urdf_text(visual_mesh="meshes/missing_visual.stl"))
    r = register(p, isolated_home)
    assert r.returncode == 0, r.stderr
    assert "visual mesh meshes/missing_visual.stl not found" in r.stderr
    assert (isolated_home / "embodiments" / "mini_humanoid" / "embodiment.yaml").is_file()


def test_unknown_keypoint_link(tmp_path, isolated_home):
    spec = spec_dict()
    spec["keypoints"]["left_hand"]["link"] = "left_paw"
    p = write_robot(tmp_path / "r", spec=spec)
    assert_clean_failure(register(p, isolated_home), isolated_home, "embodiment.yaml", "keypoints.left_hand.link",
                         "left_paw")


def test_seventeen_keypoints(tmp_path, isolated_home):
    spec = spec_dict()
    del spec["keypoints"]["right_foot"]
    p = write_robot(tmp_path / "r", spec=spec)
    assert_clean_failure(register(p, isolated_home), isolated_home, "embodiment.yaml", "keypoints", "right_foot")


def test_limits_lower_above_upper(tmp_path, isolated_home):
    spec = spec_dict()
    spec["limits"] = {"left_knee": {"lower": 1.0, "upper": 0.0}}
    p = write_robot(tmp_path / "r", spec=spec)
    assert_clean_failure(register(p, isolated_home), isolated_home, "embodiment.yaml", "limits.left_knee", "swap")


def test_left_right_swapped(tmp_path, isolated_home):
    spec = spec_dict()
    kp = spec["keypoints"]
    for k in list(kp):
        if k.startswith("left_"):
            r = "right_" + k[5:]
            kp[k], kp[r] = kp[r], kp[k]
    p = write_robot(tmp_path / "r", spec=spec)
    assert_clean_failure(register(p, isolated_home), isolated_home, "embodiment.yaml", "keypoints.left_", "swapped")


def test_duplicate_name(tmp_path, isolated_home):
    p = write_robot(tmp_path / "a")
    assert register(p, isolated_home).returncode == 0
    q = write_robot(tmp_path / "b")
    r = register(q, isolated_home)
    assert r.returncode != 0
    line = r.stderr.strip().splitlines()[-1]
    assert "already registered" in line and ": name:" in line and "overwrite" in line
    # the first registration is untouched
    kept = yaml.safe_load((isolated_home / "embodiments" / "mini_humanoid" / "embodiment.yaml").read_text())
    assert kept["source"]["file"] == str((tmp_path / "a" / "mini.urdf").resolve())


def test_unreachable_git_source_offline(tmp_path, isolated_home):
    spec = spec_dict()
    spec["source"] = {"git": "https://invalid.invalid/nobody/robot.git", "commit": "0" * 40, "path": "robot.urdf",
                      "mirror": "robot/robot.urdf"}
    p = write_robot(tmp_path / "r", spec=spec)
    line = assert_clean_failure(register(p, isolated_home), isolated_home, "embodiment.yaml", "source.git",
                                "https://invalid.invalid/nobody/robot.git")
    assert "BR_SDK_ASSET_PATH" in line and "robot/robot.urdf" in line


@pytest.mark.parametrize("bad", ["not: [valid", "- a list"])
def test_not_a_spec(tmp_path, isolated_home, bad):
    p = tmp_path / "embodiment.yaml"
    p.write_text(bad)
    assert_clean_failure(register(p, isolated_home), isolated_home, "embodiment.yaml")
