"""CLI contract for robots: list/show/check --json give one JSON document; --mjcf loads standalone."""
from __future__ import annotations

import json

import mujoco
import pytest

import br_sdk
from br_sdk.cli import main
from br_sdk.core.keypoints import KEYPOINTS


def run_json(capsys, *argv) -> tuple[int, dict]:
    rc = main(list(argv))
    out = capsys.readouterr().out
    return rc, json.loads(out)


def test_list_json(capsys):
    rc, doc = run_json(capsys, "list", "--json")
    assert rc == 0 and "unitree_g1" in {r["name"] for r in doc["robots"]}


def test_show_json_has_the_contract_fields(capsys):
    rc, doc = run_json(capsys, "show", "unitree_g1", "--json")
    assert rc == 0
    assert doc["dof"] == 29 == len(doc["joints"])
    assert set(doc["keypoints"]) == set(KEYPOINTS)
    assert all(len(v["offset"]) == 3 for v in doc["keypoints"].values())
    assert len(doc["spec_sha256"]) == 64 and doc["scale_table_source"] == "stored"


@pytest.mark.parametrize("name", ["unitree_g1", "booster_t1"])  # a URDF and an MJCF source
def test_mjcf_export_loads_standalone(tmp_path, capsys, name):
    out = tmp_path / "elsewhere" / f"{name}.xml"
    assert main(["show", name, "--json", "--mjcf", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    joints = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(1, m.njnt)]
    assert joints == [j["name"] for j in doc["joints"]]
    bodies = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m.nbody)}
    assert {v["link"] for v in doc["keypoints"].values()} | {f["link"] for f in doc["feet"].values()} <= bodies
    assert m.nu == len(joints)  # one position actuator per DoF


def test_check_json_is_one_document(capsys, mini_spec):
    from br_sdk import register_robot

    register_robot(mini_spec)
    rc, doc = run_json(capsys, "check", "mini_humanoid", "--json")
    assert rc == 0 and doc["ok"]
    names = {c["name"] for c in doc["robots"]["mini_humanoid"]["checks"]}
    assert {"compiles", "fk_parity", "keypoints_distinct", "left_right_sides", "nominal_within_limits",
            "soles_on_ground", "scale_table"} <= names


@pytest.mark.parametrize("name", br_sdk.list_robots())
def test_check_passes_on_every_registered_robot(capsys, name):
    """`br-sdk check NAME --json` on every robot the registry lists: compiles, FK parity with MuJoCo, sides, nominal
    pose, soles, scale table, IK reach — one JSON document whose `ok` is the conjunction of its checks."""
    from br_sdk.core.errors import AssetError

    try:
        br_sdk.get_robot(name)
    except AssetError as e:
        pytest.skip(f"{name}: assets unavailable here ({e.line()})")
    rc, doc = run_json(capsys, "check", name, "--json")
    checks = doc["robots"][name]["checks"]
    failed = [c["name"] for c in checks if not c["ok"]]
    assert rc == 0 and doc["ok"] and not failed, f"{name}: failed checks {failed}"
    assert {"compiles", "fk_parity", "reachability"} <= {c["name"] for c in checks}


def test_check_reports_scale_drift(capsys, tmp_path):
    from minirobot import spec_dict, write_robot

    from br_sdk import register_robot
    from br_sdk.core.keypoints import LINK_NAMES

    spec = spec_dict()
    spec["scale_table"] = {k: 0.3 for k in LINK_NAMES}
    register_robot(write_robot(tmp_path / "m", spec=spec))
    rc, doc = run_json(capsys, "check", "mini_humanoid", "--json")
    assert rc == 1 and not doc["ok"]
    bad = [c for c in doc["robots"]["mini_humanoid"]["checks"] if not c["ok"]]
    assert [c["name"] for c in bad] == ["scale_table"]
    # torso is 0.4 m by construction: |0.3 - 0.4| is among the drifts, the worst is the hand (|0.3 - 0.08|)
    assert bad[0]["value"] == pytest.approx(0.22, abs=1e-6)


def test_unknown_robot_is_one_line(capsys):
    assert main(["show", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown robot 'nope'" in err[0] and "fix:" in err[0]
