"""`br-sdk new-robot`: a checked spec from a description; compared with the hand-written built-in specs."""
from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED
from minirobot import spec_dict, urdf_text

import br_sdk
from br_sdk.cli import main
from br_sdk.core.keypoints import KEYPOINTS
from br_sdk.core.paths import BUILTIN_EMBODIMENTS
from br_sdk.robots.autospec import PartialHumanoidError, propose
from br_sdk.robots.embodiment import load_embodiment, mj_points
from br_sdk.robots.spec import EmbodimentSpec

ARMS = ("shoulder", "elbow", "wrist", "hand")
LEGS = ("hip", "knee", "ankle", "foot")


def _trimmed(words: tuple[str, ...]) -> str:
    """The mini robot's URDF without the links and joints whose names contain any of ``words``."""
    root = ET.fromstring(urdf_text())
    for el in list(root):
        if any(w in el.get("name", "") for w in words):
            root.remove(el)
    return ET.tostring(root, encoding="unicode")


def _write(tmp_path: Path, text: str, name: str = "robot.urdf") -> Path:
    p = tmp_path / "desc" / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


def test_new_robot_on_the_mini_humanoid_passes_checks_and_registers(tmp_path, capsys):
    urdf = _write(tmp_path, urdf_text())
    rc = main(["new-robot", str(urdf), "--name", "mini_auto", "--out", str(tmp_path / "out"), "--json", "--register"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc["ok"] and doc["registered"], doc["checks"]
    assert doc["facing"] == "+x" and doc["dof"] == 15  # all of the mini robot's joints lie on its limbs
    want = spec_dict()["keypoints"]
    got = br_sdk.get_robot("mini_auto").spec.keypoints
    same = [k for k in KEYPOINTS if got[k].link == want[k]["link"]]
    assert len(same) >= 16, set(KEYPOINTS) - set(same)
    # every guess is reported, with a confidence, and the YAML carries a comment for each keypoint
    fields = {g["field"] for g in doc["guesses"]}
    assert {f"keypoints.{k}" for k in KEYPOINTS} <= fields
    assert all(g["confidence"] in ("high", "medium", "low") for g in doc["guesses"])
    text = (tmp_path / "out" / "embodiment.yaml").read_text()
    assert text.count("[confidence: ") >= 18 + 2 and "scale_table:" in text
    assert not any(p.name != "robot.urdf" for p in urdf.parent.iterdir())  # nothing written next to the description


def test_mini_keypoints_match_the_hand_placed_ones(tmp_path):
    """Independent placement: the mini robot's keypoints are known by construction (minirobot.spec_dict)."""
    urdf = _write(tmp_path, urdf_text())
    prop = propose(str(urdf), "mini_auto")
    emb = load_embodiment(prop.spec.with_base_dir(None))
    want = [(v["link"], tuple(v["offset"])) for v in (spec_dict()["keypoints"][k] for k in KEYPOINTS)]
    a = mj_points(emb.model, emb.nominal_qpos(), want)
    b = emb.nominal_keypoints()
    d = np.linalg.norm(a - b, axis=1)
    idx = {k: i for i, k in enumerate(KEYPOINTS)}
    # the mini spec's torso point is arbitrary (not the 2/3 rule); every other keypoint lands within 1 cm
    assert max(d[i] for k, i in idx.items() if k != "torso") < 0.01, d


def test_a_robot_facing_y_gets_a_yaw_root_quat(tmp_path, capsys):
    text = urdf_text().replace(
        '<robot name="mini">',
        '<robot name="mini"><link name="base"/><joint name="turn" type="fixed"><parent link="base"/>'
        '<child link="pelvis"/><origin xyz="0 0 0" rpy="0 0 1.5707963"/></joint>')
    urdf = _write(tmp_path, text)
    rc = main(["new-robot", str(urdf), "--name", "mini_turned", "--out", str(tmp_path / "out"), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc["facing"] == "+y", doc
    spec = load_embodiment(tmp_path / "out").spec
    assert abs(spec.nominal.root_quat[3]) == pytest.approx(np.sin(np.pi / 4), abs=1e-4)
    assert spec.keypoints["left_hip"].link == "left_thigh"  # left is still the robot's own left


@pytest.mark.parametrize(("words", "missing"), [
    (("upper_arm", "forearm", "wrist", "hand", "shoulder", "elbow"), ARMS),
    (("hip", "thigh", "shank", "foot", "knee", "ankle"), LEGS),
])
def test_partial_robots_say_which_keypoints_cannot_be_placed(tmp_path, capsys, words, missing):
    urdf = _write(tmp_path, _trimmed(words))
    with pytest.raises(PartialHumanoidError) as e:
        propose(str(urdf), "partial")
    assert set(e.value.missing) == {f"{s}_{p}" for s in ("left", "right") for p in missing}
    assert main(["new-robot", str(urdf), "--name", "partial", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "keypoints" in err[0] and "fix:" in err[0] and str(urdf) in err[0]
    assert ("no arm pair" if missing == ARMS else "no leg pair") in err[0]
    assert not (tmp_path / "o").exists()


def test_bad_source_is_one_line(tmp_path, capsys):
    assert main(["new-robot", str(tmp_path / "nope.urdf"), "--name", "x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0]


# ------------------------------------------------------------------------------------ the eight built-ins
BUILTINS = tuple(sorted(p.parent.name for p in BUILTIN_EMBODIMENTS.glob("*/embodiment.yaml")))
GIT_SOURCED = {n for n in BUILTINS
               if EmbodimentSpec.from_yaml(BUILTIN_EMBODIMENTS / n / "embodiment.yaml").source.kind == "git"}
"""The built-ins whose description is fetched from a pinned git repository (offline: ../shared/robots)."""


def compare_with_builtin(name: str) -> dict:
    """new-robot on a built-in's own description vs its hand-written spec.

    Both keypoint maps are evaluated by MuJoCo FK at the hand-written spec's nominal pose (so only placement
    differs). Returns links matched (of 18), max/mean keypoint distance (m) and the check results.
    """
    hw = br_sdk.get_robot(name)
    src = hw.spec.source
    arg = f"package:{src.package}:{src.path}" if src.kind == "package" else str(hw.description.original)
    prop = propose(arg, f"{name}_auto")
    mine = [(prop.spec.keypoints[k].link, prop.spec.keypoints[k].offset) for k in KEYPOINTS]
    d = np.linalg.norm(mj_points(hw.model, hw.nominal_qpos(), mine) - hw.nominal_keypoints(), axis=1)
    links = sum(prop.spec.keypoints[k].link == hw.spec.keypoints[k].link for k in KEYPOINTS)
    from br_sdk.evaluation.robot_checks import run_checks

    results = run_checks(load_embodiment(prop.spec))
    return {"links": links, "max": float(d.max()), "mean": float(d.mean()),
            "failed": [r.name for r in results if not r.ok]}


def _need_assets(name: str, monkeypatch) -> None:
    if name in GIT_SOURCED:
        if not (SHARED / "robots").is_dir():
            pytest.skip("../shared/robots is absent (offline copies of the git-sourced robots)")
        monkeypatch.setenv("BR_SDK_ASSET_PATH", str(SHARED / "robots"))


@pytest.mark.parametrize("name", [pytest.param(n, marks=() if n == "booster_t1" else pytest.mark.slow)
                                  for n in BUILTINS])
def test_new_robot_reproduces_the_hand_written_spec(name, monkeypatch):
    _need_assets(name, monkeypatch)
    r = compare_with_builtin(name)
    assert r["links"] >= 16 and r["max"] <= 0.03, r
    assert not r["failed"], r
