"""Registry: built-ins, user registrations seen by a new process, duplicates, the generated index."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import yaml
from minirobot import write_robot

import br_sdk
from br_sdk.core.errors import RegistryError
from br_sdk.core.paths import BUILTIN_EMBODIMENTS
from br_sdk.robots import registry

BUILTIN = tuple(sorted(p.parent.name for p in BUILTIN_EMBODIMENTS.glob("*/embodiment.yaml")))


def test_the_eight_builtins_are_listed():
    assert len(BUILTIN) == 8 and set(BUILTIN) <= set(br_sdk.list_robots())  # an empty folder glob cannot pass


def test_g1_has_29_dof():
    assert br_sdk.get_robot("unitree_g1").dof == 29


def test_registered_robot_is_listed_by_a_new_process(mini_spec, isolated_home):
    emb = br_sdk.register_robot(mini_spec)
    assert emb.dof == 15
    r = subprocess.run([sys.executable, "-m", "br_sdk.cli", "list", "--json"], capture_output=True, text=True,
                       env={**os.environ, "BR_SDK_HOME": str(isolated_home)}, check=True)
    rows = {row["name"]: row for row in json.loads(r.stdout)["robots"]}
    assert rows["mini_humanoid"]["origin"] == "user"
    # the stored spec points at the description by absolute path, so it works from anywhere
    stored = yaml.safe_load((isolated_home / "embodiments" / "mini_humanoid" / "embodiment.yaml").read_text())
    assert os.path.isabs(stored["source"]["file"])


def test_duplicates_need_overwrite(tmp_path, mini_spec):
    br_sdk.register_robot(mini_spec)
    with pytest.raises(RegistryError, match="already registered"):
        br_sdk.register_robot(mini_spec)
    spec = yaml.safe_load(mini_spec.read_text())
    spec["display_name"] = "Mini v2"
    other = write_robot(tmp_path / "v2", spec=spec)
    assert br_sdk.register_robot(other, overwrite=True).spec.display_name == "Mini v2"
    assert br_sdk.get_robot("mini_humanoid").spec.display_name == "Mini v2"


def test_builtin_name_is_a_duplicate(tmp_path):
    p = write_robot(tmp_path / "g1", name="unitree_g1")
    with pytest.raises(RegistryError, match="builtin"):
        br_sdk.register_robot(p)


def test_unknown_robot_lists_the_known_ones():
    with pytest.raises(RegistryError, match="unitree_g1"):
        br_sdk.get_robot("no_such_robot")


def test_index_is_generated_and_current():
    """registry/index.yaml equals what the SDK generates (DoF compared where the assets resolve here)."""
    stored = yaml.safe_load(registry.INDEX_FILE.read_text())
    fresh = registry.build_index()
    assert set(stored["robots"]) == set(fresh["robots"]) >= set(BUILTIN)
    for name, row in fresh["robots"].items():
        want = dict(stored["robots"][name])
        if row["dof"] is None:
            want["dof"] = None
        assert row == want, f"{name}: run `br-sdk index --write`"


def test_spec_hash_identifies_the_spec():
    emb = br_sdk.get_robot("unitree_g1")
    stored = yaml.safe_load(registry.INDEX_FILE.read_text())
    assert stored["robots"]["unitree_g1"]["spec_sha256"] == emb.spec_sha256


def test_plugin_entry_point_is_discovered_by_a_new_process(tmp_path, isolated_home):
    """A distribution on sys.path declaring `br_sdk.embodiments` contributes its robots (what pip install makes)."""
    site = tmp_path / "site"
    pkg = site / "mini_robots"
    write_robot(pkg / "mini_plugin_bot", name="mini_plugin_bot")
    (pkg / "__init__.py").write_text(
        "from pathlib import Path\n\ndef embodiments():\n    return [Path(__file__).parent]\n")
    info = site / "mini_robots-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mini-robots\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[br_sdk.embodiments]\nmini = mini_robots:embodiments\n")
    env = {**os.environ, "BR_SDK_HOME": str(isolated_home), "PYTHONPATH": str(site)}
    r = subprocess.run([sys.executable, "-m", "br_sdk.cli", "list", "--json"], capture_output=True, text=True,
                       env=env, check=True)
    rows = {row["name"]: row for row in json.loads(r.stdout)["robots"]}
    assert rows["mini_plugin_bot"]["origin"] == "plugin:mini-robots"
    r = subprocess.run([sys.executable, "-m", "br_sdk.cli", "show", "mini_plugin_bot", "--json"],
                       capture_output=True, text=True, env=env, check=True)
    assert json.loads(r.stdout)["dof"] == 15
