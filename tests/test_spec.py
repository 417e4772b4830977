"""The embodiment spec: YAML round trip, hash stability, schema, and field validation."""
from __future__ import annotations

import copy
import json
import subprocess
import sys

import pytest
from minirobot import spec_dict

from br_sdk.core.errors import SpecError
from br_sdk.robots.spec import EmbodimentSpec


def test_yaml_round_trip_is_lossless(tmp_path):
    spec = EmbodimentSpec.from_dict(spec_dict())
    path = spec.save(tmp_path / "embodiment.yaml")
    again = EmbodimentSpec.from_yaml(path)
    assert again.to_dict() == spec.to_dict()
    assert again.sha256() == spec.sha256()
    assert again.base_dir == tmp_path.resolve()


def test_hash_changes_with_content_not_key_order():
    a = spec_dict()
    b = dict(reversed(list(copy.deepcopy(a).items())))
    assert EmbodimentSpec.from_dict(a).sha256() == EmbodimentSpec.from_dict(b).sha256()
    a["nominal"]["root_height"] += 0.001
    assert EmbodimentSpec.from_dict(a).sha256() != EmbodimentSpec.from_dict(b).sha256()


def test_keypoints_are_kept_in_contract_order():
    d = spec_dict()
    d["keypoints"] = dict(reversed(list(d["keypoints"].items())))
    from br_sdk.core.keypoints import KEYPOINTS

    assert tuple(EmbodimentSpec.from_dict(d).keypoints) == KEYPOINTS


@pytest.mark.parametrize(("mutate", "field"), [
    (lambda d: d.update(name="Mini Robot"), "name"),
    (lambda d: d["source"].update(package="x"), "source"),
    (lambda d: d["source"].update(file="robot.sdf"), "source"),
    (lambda d: d.update(feet={"left": d["feet"]["left"]}), "feet"),
    (lambda d: d["feet"]["left"].update(contact_points=[]), "feet.left.contact_points"),
    (lambda d: d.update(colour="red"), "colour"),
    (lambda d: d.update(scale_table={"torso": 0.3}), "scale_table"),
    (lambda d: d["nominal"].update(root_height=-1), "nominal.root_height"),
])
def test_field_errors_name_the_field(mutate, field):
    d = spec_dict()
    mutate(d)
    with pytest.raises(SpecError) as e:
        EmbodimentSpec.from_dict(d, file="robot.yaml")
    assert e.value.field == field
    assert str(e.value).startswith(f"robot.yaml: {field}:")
    assert "fix:" in str(e.value)


def test_git_source_needs_a_pinned_commit():
    d = spec_dict()
    d["source"] = {"git": "https://example.com/r.git", "path": "r.urdf"}
    with pytest.raises(SpecError, match="commit"):
        EmbodimentSpec.from_dict(d)


@pytest.mark.parametrize("key, value", [("path", "../../etc/passwd"), ("mirror", "a/../../b.urdf"),
                                        ("path", "/abs/r.urdf")])
def test_source_paths_stay_inside_their_root(key, value):
    d = spec_dict()
    d["source"] = {"git": "https://example.com/r.git", "commit": "0" * 40, "path": "r.urdf"} | {key: value}
    with pytest.raises(SpecError, match=key):
        EmbodimentSpec.from_dict(d)
    d["source"][key] = "robots/r.urdf"
    assert EmbodimentSpec.from_dict(d).source.kind == "git"


def test_schema_command_prints_the_json_schema():
    r = subprocess.run([sys.executable, "-m", "br_sdk.cli", "schema"], capture_output=True, text=True, check=True)
    doc = json.loads(r.stdout)
    assert doc["title"] == "EmbodimentSpec"
    assert {"name", "source", "keypoints", "feet", "nominal"} <= set(doc["required"])
