"""Self-contained decoder bundles: the content hash, the embedded kinematic model, the user registry of decoders.

A bundle exported from a registered robot decodes, in a process where the robot is not registered and its
description file is gone, to the registered decoder's output; one edited byte in its tensors is refused; a finished
``br-sdk adapt`` installs its decoder where ``load_decoder(name)`` and ``br-sdk retarget`` find it.
"""
from __future__ import annotations

import hashlib
import json
import os
import struct
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from safetensors import safe_open
from safetensors.torch import load_file
from safetensors.torch import save as st_save

import br_sdk
from br_sdk.cli import main
from br_sdk.core import paths
from br_sdk.core.errors import AssetError
from br_sdk.human.generator import generate_clip
from br_sdk.learn.export import export_bundle
from br_sdk.nets.model import ModelConfig, SharedModel
from br_sdk.retargeting.decoder import (
    DECODERS_DIR,
    FORMAT,
    DecoderError,
    bundle_path,
    install_decoder,
    load_decoder,
    new_head,
    read_bundle,
    save_bundle,
)
from br_sdk.robots.standalone import StandaloneEmbodiment

CFG = ModelConfig(hidden=32, head_hidden=32, dilations=(1, 2), corrections=1, canonical_body=True)


@pytest.fixture
def mini_bundle(mini_spec, tmp_path):
    emb = br_sdk.register_robot(mini_spec)
    torch.manual_seed(0)
    shared, head = SharedModel(CFG), new_head(CFG, emb)
    for p in [*shared.parameters(), *head.parameters()]:
        p.data.normal_(0, 0.05)
    return save_bundle(tmp_path / "made" / "mini.safetensors", CFG, shared, head, emb, {"note": "test"})


def _raw_integrity_sha256(path: Path) -> str:
    """The documented integrity hash, computed from the file's bytes alone (safetensors layout: 8-byte
    little-endian header length, JSON header, data): sha256 of the sorted, space-free JSON of {"metadata": {key:
    sha256 of its value} for every key but contents and sha256, "tensors": sha256 over name, dtype, shape, bytes}."""
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    data = raw[8 + n:]
    h = hashlib.sha256()
    for name in sorted(k for k in header if k != "__metadata__"):
        e = header[name]
        h.update(f"{name}\0{e['dtype']}\0{','.join(map(str, e['shape']))}\0".encode())
        h.update(data[e["data_offsets"][0]:e["data_offsets"][1]])
    md = header["__metadata__"]
    table = {"metadata": {k: hashlib.sha256(v.encode()).hexdigest() for k, v in md.items()
                          if k not in ("contents", "sha256")}, "tensors": h.hexdigest()}
    text = json.dumps(table, sort_keys=True, separators=(",", ":"))
    assert json.loads(md["contents"]) == table
    return hashlib.sha256(text.encode()).hexdigest()


def _tensor_byte_offset(path: Path) -> int:
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    return 8 + n + (len(raw) - 8 - n) // 2


def test_content_hash_is_the_documented_one_and_the_model_is_embedded(mini_bundle):
    _, md = read_bundle(mini_bundle)
    assert md["format"] == FORMAT
    assert md["sha256"] == _raw_integrity_sha256(mini_bundle)
    assert {"format", "robot", "config", "limits", "joint_names", "model_xml", "spec_yaml", "meta"} <= set(
        json.loads(md["contents"])["metadata"])
    assert "<mesh" not in md["model_xml"] and 'type="mesh"' not in md["model_xml"]
    assert len(json.loads(md["limits"])["velocity"]) == len(json.loads(md["joint_names"]))


def test_bundle_decodes_without_the_robot_or_its_description(mini_bundle, mini_spec, tmp_path):
    """Exported, then loaded in a fresh process with an empty BR_SDK_HOME and the URDF removed: same output."""
    out = export_bundle(load_decoder(mini_bundle, precision="float32"), tmp_path / "export" / "mini.safetensors")
    clip = generate_clip("wave", seed=1, duration=2.0)
    want = load_decoder(mini_bundle, precision="float32").decode(clip)
    urdf = Path(yaml.safe_load(mini_spec.read_text())["source"]["file"])
    urdf = urdf if urdf.is_absolute() else mini_spec.parent / urdf
    urdf.rename(urdf.with_suffix(".gone"))
    empty = tmp_path / "empty_home"
    empty.mkdir()
    script = f"""
import numpy as np, br_sdk
from br_sdk.human.generator import generate_clip
assert "mini_humanoid" not in br_sdk.list_robots()
dec = br_sdk.load_decoder({str(out)!r}, precision="float32")
rm = dec.decode(generate_clip("wave", seed=1, duration=2.0))
np.savez({str(tmp_path / "got.npz")!r}, root_pos=rm.root_pos, root_quat=rm.root_quat, dof_pos=rm.dof_pos,
         kind=type(dec.robot).__name__, spec=rm.spec_sha256)
"""
    env = {**os.environ, "BR_SDK_HOME": str(empty), "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    got = np.load(tmp_path / "got.npz")
    assert str(got["kind"]) == StandaloneEmbodiment.__name__ and str(got["spec"]) == want.spec_sha256
    np.testing.assert_allclose(got["dof_pos"], want.dof_pos, atol=1e-5)
    np.testing.assert_allclose(got["root_pos"], want.root_pos, atol=1e-5)
    np.testing.assert_allclose(got["root_quat"], want.root_quat, atol=1e-5)
    assert not list(empty.rglob("*.safetensors"))


def test_a_registered_robot_without_its_description_decodes_from_the_bundle(mini_bundle, mini_spec):
    from br_sdk.robots import registry

    want = load_decoder(mini_bundle, precision="float32")
    assert not isinstance(want.robot, StandaloneEmbodiment)
    urdf = Path(yaml.safe_load((paths.user_embodiments() / "mini_humanoid" / "embodiment.yaml").read_text())[
        "source"]["file"])
    urdf.unlink()
    registry._CACHE.clear()
    with pytest.raises(AssetError):
        br_sdk.get_robot("mini_humanoid")
    got = load_decoder(mini_bundle, precision="float32")
    assert isinstance(got.robot, StandaloneEmbodiment) and got.robot.spec_sha256 == want.robot.spec_sha256
    clip = generate_clip("reach", seed=3, duration=1.5)
    np.testing.assert_allclose(got.decode(clip).dof_pos, want.decode(clip).dof_pos, atol=1e-5)


def test_an_edited_byte_or_model_is_refused(mini_bundle, tmp_path):
    raw = bytearray(mini_bundle.read_bytes())
    raw[_tensor_byte_offset(mini_bundle)] ^= 0x01
    bad = tmp_path / "edited.safetensors"
    bad.write_bytes(bytes(raw))
    with pytest.raises(DecoderError, match="integrity hash mismatch") as e:
        load_decoder(bad)
    assert str(bad) in e.value.line() and e.value.field == "tensors" and "export it again" in e.value.line()
    tensors = load_file(mini_bundle)
    with safe_open(str(mini_bundle), framework="pt") as f:
        md = f.metadata()
    (tmp_path / "model.safetensors").write_bytes(st_save(tensors, metadata=md | {
        "model_xml": md["model_xml"].replace('name="left_knee"', 'name="left_knee" damping="1"', 1)}))
    with pytest.raises(DecoderError, match="integrity hash mismatch") as e:
        load_decoder(tmp_path / "model.safetensors")
    assert e.value.field == "model_xml"
    (tmp_path / "nohash.safetensors").write_bytes(st_save(tensors, metadata={
        k: v for k, v in md.items() if k != "sha256"}))
    with pytest.raises(DecoderError, match="without its integrity hash"):
        load_decoder(tmp_path / "nohash.safetensors")


def test_first_format_bundle_loads_only_when_allowed_and_export_upgrades_it(mini_bundle, tmp_path):
    tensors = load_file(mini_bundle)
    with safe_open(str(mini_bundle), framework="pt") as f:
        md = f.metadata()
    old_md = {k: v for k, v in md.items() if k not in ("contents", "sha256", "model_xml", "limits")}
    old = tmp_path / "old.safetensors"
    old.write_bytes(st_save(tensors, metadata=old_md | {"format": "br_sdk.decoder/1"}))
    with pytest.raises(DecoderError, match="older format") as e:
        load_decoder(old, precision="float32")
    assert e.value.field == "format" and "--allow-legacy" in e.value.line()
    with pytest.warns(UserWarning, match="legacy formats were allowed"):
        dec = load_decoder(old, precision="float32", allow_legacy=True)
    assert main(["export", str(old), "--allow-legacy", "--out", str(tmp_path / "new.safetensors"), "--json"]) == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        new = load_decoder(tmp_path / "new.safetensors", precision="float32")
    again = load_file(tmp_path / "new.safetensors")
    assert again.keys() == tensors.keys() and all(torch.equal(again[k], tensors[k]) for k in tensors)
    clip = generate_clip("walk", seed=2, duration=1.5)
    np.testing.assert_array_equal(dec.decode(clip).dof_pos, new.decode(clip).dof_pos)
    # a current bundle is exported byte for byte
    assert main(["export", str(tmp_path / "new.safetensors"), "--out", str(tmp_path / "copy.safetensors")]) == 0
    assert (tmp_path / "copy.safetensors").read_bytes() == (tmp_path / "new.safetensors").read_bytes()


def test_names_look_in_the_user_registry_first_and_never_in_the_working_directory(tmp_path, monkeypatch):
    shipped = DECODERS_DIR / "unitree_g1" / "decoder.safetensors"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "unitree_g1").mkdir()
    (tmp_path / "unitree_g1" / "decoder.safetensors").write_bytes(b"not a bundle")
    assert bundle_path("unitree_g1") == shipped
    assert bundle_path("./unitree_g1") == Path("unitree_g1") / "decoder.safetensors"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        installed = install_decoder(shipped, "unitree_g1")
    assert installed == paths.user_decoders() / "unitree_g1" / "decoder.safetensors"
    assert bundle_path("unitree_g1") == installed
    assert installed.read_bytes() == shipped.read_bytes()
    with pytest.raises(DecoderError, match="not a decoder of 'unitree_h1'"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        install_decoder(shipped, "unitree_h1")


TINY_ADAPT = {
    "kind": "adapt", "robot": "mini_humanoid", "seed": 3, "corrections": 1, "out": "runs/adapt_mini_humanoid",
    "data": {"generated_minutes": 0.3, "robot_space_minutes": 0.15, "heldout_minutes": 0.1},
    "train": {"steps": 4, "batch": 4, "window": 8, "checkpoint_every": 4, "threads": 1, "warmup": 2},
}


def test_adapt_installs_its_decoder_and_retarget_uses_it(mini_spec, tmp_path, monkeypatch, capsys):
    br_sdk.register_robot(mini_spec)
    monkeypatch.chdir(tmp_path)
    torch.manual_seed(1)
    shared = save_bundle(tmp_path / "shared.safetensors", CFG, SharedModel(CFG), None, None, {})
    job = tmp_path / "adapt.yaml"
    job.write_text(yaml.safe_dump(TINY_ADAPT | {"init": str(shared)}))
    with pytest.raises(DecoderError, match="adapt one: br-sdk adapt mini_humanoid"):
        load_decoder("mini_humanoid")
    assert main(["adapt", "mini_humanoid", "--job", str(job), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    run = tmp_path / "runs" / "adapt_mini_humanoid"
    installed = paths.user_decoders() / "mini_humanoid" / "decoder.safetensors"
    assert Path(doc["installed"]) == installed
    assert installed.read_bytes() == (run / "decoder.safetensors").read_bytes()
    assert (installed.parent / "metrics.json").is_file()

    src = tmp_path / "wave.npz"
    from br_sdk.human.npz import save_motion_npz

    save_motion_npz(generate_clip("wave", seed=4, duration=2.0), src)
    want = load_decoder(run / "decoder.safetensors", precision="float32").decode(br_sdk.load_motion(src),
                                                                               plant_feet=False).dof_pos
    assert main(["retarget", str(src), "--robot", "mini_humanoid", "--precision", "float32", "--out",
                 str(tmp_path / "a.npz"), "--json", "--no-clearance",
                 "--no-plant-feet"]) == 0
    capsys.readouterr()
    np.testing.assert_array_equal(br_sdk.RobotMotion.load(tmp_path / "a.npz").dof_pos, want)

    installed.unlink()  # not installed: the message names the run directory, --decoder uses it
    with pytest.raises(DecoderError, match=r"\./runs/adapt_mini_humanoid/") as e:
        load_decoder("mini_humanoid")
    assert "--decoder runs/adapt_mini_humanoid/decoder.safetensors" in e.value.line()
    assert main(["retarget", str(src), "--robot", "mini_humanoid", "--decoder", "runs/adapt_mini_humanoid",
                 "--precision", "float32", "--out", str(tmp_path / "b.npz"), "--json", "--no-clearance",
                 "--no-plant-feet"]) == 0
    capsys.readouterr()
    np.testing.assert_array_equal(br_sdk.RobotMotion.load(tmp_path / "b.npz").dof_pos, want)
    assert main(["install-decoder", str(run / "decoder.safetensors"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["installed"] == str(installed)
    assert load_decoder("mini_humanoid").path == installed
