"""``br-sdk export``: the decoder bundle as a portable file, and its network as ONNX (onnxruntime vs torch)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import br_sdk
from br_sdk.cli import main
from br_sdk.human.generator import generate_clip
from br_sdk.learn.export import ExportError, export_bundle, export_onnx, network_inputs
from br_sdk.nets.model import ModelConfig, SharedModel
from br_sdk.retargeting.decoder import Decoder, load_decoder, new_head, save_bundle


@pytest.fixture
def mini_bundle(mini_spec, tmp_path):
    emb = br_sdk.register_robot(mini_spec)
    cfg = ModelConfig(hidden=32, head_hidden=32, dilations=(1, 2), corrections=1, canonical_body=True)
    torch.manual_seed(0)
    shared, head = SharedModel(cfg), new_head(cfg, emb)
    for p in [*shared.parameters(), *head.parameters()]:
        p.data.normal_(0, 0.05)
    return save_bundle(tmp_path / "mini.safetensors", cfg, shared, head, emb, {"note": "test"})


def test_bundle_copy_loads_and_decodes_identically(mini_bundle, tmp_path):
    dec = load_decoder(mini_bundle, precision="float32")
    out = export_bundle(dec, tmp_path / "copy" / "mini_decoder.safetensors")
    again = load_decoder(out, precision="float32")
    clip = generate_clip("wave", seed=1, duration=2.0)
    np.testing.assert_array_equal(dec.decode(clip).dof_pos, again.decode(clip).dof_pos)
    with pytest.raises(ExportError, match="safetensors"):
        export_bundle(dec, tmp_path / "x.pt")
    with pytest.raises(ExportError, match="not loaded from a bundle"):
        export_bundle(Decoder(dec.cfg, dec.shared, dec.head, dec.robot, {}), tmp_path / "y.safetensors")


def test_onnx_network_matches_the_torch_network(mini_bundle, tmp_path):
    """The ONNX graph (traced on a 3 s walk) run by onnxruntime on a 5 s wave of another length gives the torch
    network's output (Decoder.predict without the keyframe stage or smoothing) to 1e-4; its metadata names the
    robot and the joint order."""
    pytest.importorskip("onnxscript", reason="ONNX export needs onnxscript (pip install 'br-sdk[onnx]')")
    ort = pytest.importorskip("onnxruntime")
    import onnx

    dec = load_decoder(mini_bundle, precision="float32", keyframe_steps=0)
    walk = generate_clip("walk", seed=0, duration=3.0).keypoints
    doc = export_onnx(dec, tmp_path / "mini.onnx", walk)
    assert doc["max_abs_diff"] < 1e-4
    wave = generate_clip("wave", seed=1, duration=5.0).keypoints
    pos, _, q = ort.InferenceSession(doc["onnx"]).run(None, network_inputs(dec, wave))
    pos_torch, _, q_torch = dec.predict(wave, dec.cfg.fps, smooth=0)
    assert q.shape == (1, len(wave), dec.robot.dof)
    np.testing.assert_allclose(q[0], q_torch, atol=1e-4)
    np.testing.assert_allclose(pos[0], pos_torch, atol=1e-4)
    meta = {p.key: p.value for p in onnx.load(doc["onnx"]).metadata_props}
    assert meta["robot"] == dec.robot.name and json.loads(meta["joint_names"]) == list(dec.robot.joint_names)
    with pytest.raises(ExportError, match="onnx"):
        export_onnx(dec, tmp_path / "x.bin", walk)


def test_cli_export_writes_the_shipped_bundle(tmp_path, capsys):
    from br_sdk.retargeting.decoder import bundle_path

    out = tmp_path / "g1.safetensors"
    assert main(["export", "unitree_g1", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "bundle" and doc["bytes"] == out.stat().st_size
    assert out.read_bytes() == bundle_path("unitree_g1").read_bytes()
    assert main(["export", "unitree_g1", "--out", str(tmp_path / "g1.bin")]) == 2
    assert "--out" in capsys.readouterr().err
