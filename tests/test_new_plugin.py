"""`br-sdk new-plugin`: a pip-installable package that ships robots, seen by `br-sdk list` in a new process."""
from __future__ import annotations

import json
import os
import subprocess
import sys

from minirobot import write_robot

from br_sdk.cli import main


def test_new_plugin_package_installs_and_its_robot_is_listed(tmp_path, capsys, isolated_home):
    robot = write_robot(tmp_path / "robots" / "plugin_mini", name="plugin_mini").parent
    assert main(["new-plugin", "acme-robots", "--out", str(tmp_path / "pkgs"), "--robot", str(robot), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    pkg = tmp_path / "pkgs" / "acme-robots"
    assert doc["package"] == str(pkg)
    assert {"pyproject.toml", "README.md", "acme_robots/__init__.py",
            "acme_robots/embodiments/plugin_mini/embodiment.yaml"} <= set(doc["files"])
    assert '[project.entry-points."br_sdk.embodiments"]' in (pkg / "pyproject.toml").read_text()
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--no-index", "--target", str(target), str(pkg)], check=True, capture_output=True, text=True,
                   cwd=tmp_path)
    env = {**os.environ, "BR_SDK_HOME": str(isolated_home), "PYTHONPATH": str(target)}
    r = subprocess.run([sys.executable, "-m", "br_sdk.cli", "list", "--json"], capture_output=True, text=True,
                       env=env, check=True, cwd=tmp_path)
    rows = {row["name"]: row for row in json.loads(r.stdout)["robots"]}
    assert rows["plugin_mini"]["origin"] == "plugin:acme-robots"
    assert rows["plugin_mini"]["spec"].startswith(str(target))
    r = subprocess.run([sys.executable, "-m", "br_sdk.cli", "check", "plugin_mini", "--json"], capture_output=True,
                       text=True, env=env, cwd=tmp_path)
    assert json.loads(r.stdout)["robots"]["plugin_mini"]["checks"][0]["ok"], r.stdout  # it compiles from there


def test_new_plugin_refuses_a_non_empty_folder(tmp_path, capsys):
    (tmp_path / "acme" / "x").mkdir(parents=True)
    assert main(["new-plugin", "acme", "--out", str(tmp_path)]) == 2
    assert "not empty" in capsys.readouterr().err
