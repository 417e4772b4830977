"""Decoders for other projects (``br-sdk export``): the bundle itself, or its network as ONNX.

- :func:`export_bundle`: the robot's decoder bundle as one self-contained safetensors file (spec and its hash,
  weights, the mesh-free kinematic model, metadata, and the integrity hash over all of them): it loads anywhere with
  ``br_sdk.load_decoder(path)``, where the robot is not registered or its description files are absent, and a
  corrupted or edited file is refused (:func:`br_sdk.retargeting.bundle.read_bundle`). A file that fails its check
  is never re-hashed: export refuses it as loading does.
- :func:`export_onnx`: the network of the decoder (shared model, the robot's head and its learned correction passes,
  which evaluate the robot's FK) as one ONNX file, for runtimes without torch. Its inputs are the model-rate
  (30 fps) preprocessed observations that :meth:`br_sdk.retargeting.decoder.Decoder.predict` computes —
  ``features`` [1, T, F], ``targets`` [1, T, 18, 3], ``heading`` and ``body`` [1, T, 3, 3]
  (:meth:`br_sdk.retargeting.decoder.Decoder.observations`) — and its outputs ``root_pos`` [1, T, 3] m, ``root_rot``
  [1, T, 3, 3] and ``dof_pos`` [1, T, d] rad (within the limits). The Gauss-Newton keyframe stage and the output
  smoothing are not in the graph (run :func:`br_sdk.retargeting.polish.keyframe_polish` after it for the shipped
  accuracy). The file's metadata names the robot, its spec hash, the joint order, the model rate and these conventions.
"""
from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path

import numpy as np
import torch

from br_sdk.core.errors import BrSdkError
from br_sdk.core.io import atomic_write_bytes
from br_sdk.human.generator import generate_clip
from br_sdk.nets.model import decode_robot
from br_sdk.retargeting.bundle import FORMAT, check_bundle_bytes, save_bundle
from br_sdk.retargeting.decoder import Decoder, load_decoder

LEGACY_WARNING = ".*read because legacy formats were allowed"
"""The warning a legacy bundle's load gives (it says to export it: what :func:`export_decoder` does)."""


class ExportError(BrSdkError):
    """A decoder cannot be exported (missing optional packages, wrong file name, ...)."""


def export_decoder(robot: str | Path, out: str | Path, *, onnx: bool = False, variant: str = "full",
                   allow_legacy: bool = False) -> dict:
    """Write a robot's decoder for another project (``br-sdk export``): its bundle (:func:`export_bundle`) or, with
    ``onnx``, its network (:func:`export_onnx`, traced and checked on a generated 3 s walk at the model's rate).

    Args:
        robot: a robot name (its installed or shipped decoder, ``variant`` ``full`` or ``distilled``) or a decoder
            bundle path.
        out: ``FILE.safetensors``, or with ``onnx`` ``FILE.onnx``.
        allow_legacy: accept a bundle of an older format and write it in the current one.

    Returns:
        ``{"robot", "kind": "bundle" | "onnx", "bundle" | "onnx", "bytes"}`` (ONNX: with ``max_abs_diff``,
        onnxruntime against torch).
    """
    out = Path(out)
    with warnings.catch_warnings():  # a legacy bundle's warning says to export it: what this does
        warnings.filterwarnings("ignore", message=LEGACY_WARNING)
        dec = load_decoder(robot, precision="float32", variant=variant, allow_legacy=allow_legacy)
        if onnx:
            sample = generate_clip("walk", seed=0, fps=dec.cfg.fps, duration=3.0).keypoints
            doc = {"robot": dec.robot.name, "kind": "onnx"} | export_onnx(dec, out, sample)
        else:
            doc = {"robot": dec.robot.name, "kind": "bundle",
                   "bundle": str(export_bundle(dec, out, allow_legacy=allow_legacy))}
    doc["bytes"] = out.stat().st_size
    return doc


def export_bundle(decoder: Decoder, out: str | Path, allow_legacy: bool = False) -> Path:
    """Write the decoder's bundle to ``out`` (``.safetensors``), atomically, in the current format.

    The decoder's file is checked again first (:func:`~br_sdk.retargeting.bundle.read_bundle`): one that fails its
    check (edited or corrupted since, or edited to a legacy format) raises and nothing is written, so export never
    re-hashes a tampered file. A bundle in the current format is copied byte for byte; one of a legacy format,
    only with ``allow_legacy``, is written anew from the loaded decoder (same tensors and metadata, plus the model
    of the robot it was loaded with and the integrity hash).
    """
    out = Path(out)
    if out.suffix != ".safetensors":
        raise ExportError("a decoder bundle is a .safetensors file", file=out, field="out",
                          fix="name it e.g. my_robot_decoder.safetensors (an ONNX network goes to FILE.onnx)")
    if decoder.path is None:
        raise ExportError("this decoder was not loaded from a bundle", field="decoder",
                          fix="load it with br_sdk.load_decoder")
    path = Path(decoder.path)
    if not path.is_file():
        raise ExportError("the decoder's bundle is gone", file=path, fix="load the decoder again")
    raw = path.read_bytes()
    _, md = check_bundle_bytes(raw, path, allow_legacy)
    if md["format"] == FORMAT:
        return atomic_write_bytes(out, raw)
    return save_bundle(out, decoder.cfg, decoder.shared, decoder.head, decoder.robot, decoder.meta)


class _Network(torch.nn.Module):
    """The decoder's network on preprocessed inputs (module docstring)."""

    def __init__(self, decoder: Decoder) -> None:
        super().__init__()
        self.shared, self.head, self.fk = decoder.shared, decoder.head, decoder.robot.fk
        lo, hi = decoder.robot.clamp_bounds()
        self.register_buffer("lo", lo.float())
        self.register_buffer("hi", hi.float())

    def forward(self, features: torch.Tensor, targets: torch.Tensor, heading: torch.Tensor, body: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        h, dp = self.shared(features)
        pos, rot, q = decode_robot(self.head, h, dp, targets, heading, body, self.fk, self.lo, self.hi)
        return pos, rot, torch.maximum(torch.minimum(q, self.hi), self.lo)


def network_inputs(decoder: Decoder, keypoints: np.ndarray) -> dict[str, np.ndarray]:
    """The ONNX graph's inputs for keypoints [T, 18, 3] at the model's rate (float32, batch of one)."""
    feats, H, B, y = decoder.observations(keypoints, decoder.cfg.fps)
    return {k: v[None].numpy().astype(np.float32) for k, v in
            (("features", feats), ("targets", y), ("heading", H), ("body", B))}


def export_onnx(decoder: Decoder, out: str | Path, keypoints: np.ndarray) -> dict:
    """Write the decoder's network as ONNX (one file, weights inline) and check it against torch.

    Args:
        decoder: a loaded decoder (its precision is ignored: the graph is float32).
        out: ``.onnx`` path.
        keypoints: [T, 18, 3] a sample motion at the model's rate, to trace the graph and to compare with.

    Returns:
        ``{"onnx": path, "max_abs_diff": float | None}``: the largest difference between onnxruntime's and
        torch's outputs on the sample (None when onnxruntime is not installed).
    """
    out = Path(out)
    if out.suffix != ".onnx":
        raise ExportError("an ONNX export is a .onnx file", file=out, field="out", fix="name it e.g. decoder.onnx")
    try:
        import onnx
        import onnxscript  # noqa: F401 - torch.onnx's exporter needs it
    except ModuleNotFoundError as e:
        raise ExportError(f"ONNX export needs the {e.name} package", field="onnx",
                          fix="pip install 'br-sdk[onnx]'") from None
    net = _Network(decoder).eval()
    inputs = network_inputs(decoder, keypoints)
    args = tuple(torch.as_tensor(inputs[k]) for k in ("features", "targets", "heading", "body"))
    T = torch.export.Dim("T", min=2)
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # the exporter's notes on optional packages are not the user's concern
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = [r.numpy() for r in net(*args)]
        program = torch.onnx.export(net, args, dynamo=True, input_names=list(inputs),
                                    output_names=["root_pos", "root_rot", "dof_pos"],
                                    dynamic_shapes={"features": {1: T}, "targets": {1: T}, "heading": {1: T},
                                                    "body": {1: T}}, verbose=False)
    quiet.setLevel(level)
    model = program.model_proto
    emb = decoder.robot
    meta = {"robot": emb.name, "spec_sha256": emb.spec_sha256, "joint_names": json.dumps(list(emb.joint_names)),
            "fps": str(decoder.cfg.fps), "canonical_body": str(decoder.cfg.canonical_body),
            "inputs": "features [1,T,F] = br_sdk.nets.features.canonicalise(model_input(keypoints)); "
                      "targets [1,T,18,3] = Embodiment.targets(keypoints); heading, body [1,T,3,3] from canonicalise; "
                      "keypoints at fps",
            "outputs": "root_pos [1,T,3] m, root_rot [1,T,3,3], dof_pos [1,T,d] rad in joint_names order",
            "not_included": "br_sdk.retargeting.polish.keyframe_polish (the shipped decoder's last stage), "
                            "output smoothing"}
    for k, v in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    atomic_write_bytes(out, model.SerializeToString())
    onnx.checker.check_model(str(out))
    diff = None
    try:
        import onnxruntime as ort
    except ModuleNotFoundError:
        ort = None
    if ort is not None:
        sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
        got = sess.run(None, inputs)
        diff = float(max(np.abs(a - b).max() for a, b in zip(got, reference, strict=True)))
    return {"onnx": str(out), "max_abs_diff": diff}
