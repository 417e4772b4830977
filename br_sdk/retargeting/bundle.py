"""The decoder bundle file: its format, its integrity hash, reading and writing it, and where one may be installed.

A bundle is one safetensors file (docs/packaging.md). Its tensors are ``shared.*`` (encoder, temporal module, trunk,
root-translation branch) and, for a robot's decoder, ``head.*`` (the robot's orientation and DoF branches, μ_r and
its correction passes ``head.correctors.*``). Its metadata (strings) holds ``format``, ``config`` (model sizes and
``corrections``, JSON), ``meta`` (training data, metrics, versions, JSON) and, for a decoder, ``robot`` (a registry
name, :data:`~br_sdk.robots.spec.ROBOT_NAME`), ``spec_yaml`` and ``spec_sha256``, ``joint_names`` (JSON),
``model_xml`` (the mesh-free MJCF of the compiled model, :func:`br_sdk.robots.standalone.kinematic_mjcf`) and
``limits`` (velocity and effort, JSON); then ``contents`` and ``sha256``, the integrity hash over all of it
(:func:`contents_table`, :func:`integrity_sha256`). A *shared* bundle (``shared.safetensors``) has only ``shared.*``
and no robot keys: it is what adaptation starts from.

The hash detects corruption and edits; it is not a signature: whoever can write the file can write a matching hash.
Older formats (:data:`LEGACY_FORMATS`) are refused unless the caller allows them (``allow_legacy``).
"""
from __future__ import annotations

import hashlib
import json
import struct
import warnings
from pathlib import Path

import torch
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from br_sdk.core.errors import BrSdkError
from br_sdk.core.io import atomic_write_bytes
from br_sdk.nets.model import ModelConfig, RobotHead, SharedModel
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.spec import ROBOT_NAME
from br_sdk.robots.standalone import kinematic_mjcf, limits_doc

FORMAT = "br_sdk.decoder/3"
SHARED_FORMAT = "br_sdk.shared/3"
LEGACY_FORMATS = {"br_sdk.decoder/1": FORMAT, "br_sdk.shared/1": SHARED_FORMAT,
                  "br_sdk.decoder/2": FORMAT, "br_sdk.shared/2": SHARED_FORMAT}
"""Older formats, read only when allowed: {old format: the current one of that kind}. ``/1`` has no hash and no
kinematic model; ``/2`` hashes the tensors (``tensors_sha256``) and the model (``model_xml_sha256``) only."""
DECODER_FORMATS = frozenset({FORMAT} | {k for k, v in LEGACY_FORMATS.items() if v == FORMAT})
"""The formats of a robot's decoder (not a shared model), current and legacy."""
_LATER_KEYS = {"1": ("tensors_sha256", "model_xml", "model_xml_sha256", "limits", "contents", "sha256"),
               "2": ("contents", "sha256")}
"""Metadata keys that only formats after ``/N`` write: a file labelled ``/N`` that has one had its format edited."""
HASH_KEYS = ("contents", "sha256")
"""The metadata keys of the integrity hash itself (every other key is covered by it)."""
_FIX = ("the file is corrupted or was edited: download it again, or export it again from its source "
        "(br-sdk export NAME --out FILE)")


class DecoderError(BrSdkError):
    """A decoder bundle is missing, malformed, edited, or for another robot."""


def is_robot_name(name: object) -> bool:
    """Whether ``name`` is a robot name by the registry's rule (:data:`~br_sdk.robots.spec.ROBOT_NAME`)."""
    return isinstance(name, str) and bool(ROBOT_NAME.match(name))


def check_robot_name(name: object, file: str | Path | None = None, field: str = "robot") -> str:
    """``name`` when it is a registry robot name, else a :class:`DecoderError` naming ``file`` and ``field``: a
    name with a path separator, ``..`` or an absolute path would put files outside the registry."""
    if not is_robot_name(name):
        raise DecoderError(f"{name!r} is not a robot name (lowercase letters, digits and underscores, starting with "
                           "a letter)", file=file, field=field,
                           fix="use the decoder of a registered robot; a bundle's robot is a registry name, never a "
                               "path")
    return name


def inside(root: str | Path, path: str | Path, file: str | Path | None = None, field: str = "robot") -> Path:
    """``path`` resolved (symbolic links followed), refused unless it lies under ``root`` (resolved likewise)."""
    root, got = Path(root).resolve(), Path(path).resolve()
    if not got.is_relative_to(root):
        raise DecoderError(f"{path} resolves to {got}, outside the registry {root}", file=file, field=field,
                           fix=f"remove the link or folder that leads out of {root}")
    return got


_DTYPES = {torch.float64: "F64", torch.float32: "F32", torch.float16: "F16", torch.bfloat16: "BF16",
           torch.int64: "I64", torch.int32: "I32", torch.int16: "I16", torch.int8: "I8", torch.uint8: "U8",
           torch.bool: "BOOL"}


def tensors_sha256(tensors: dict[str, torch.Tensor]) -> str:
    """The digest of a bundle's tensors: sha256 over, for each tensor in name order, ``name``, NUL, its safetensors
    dtype (``F32``, ...), NUL, its shape (comma-separated), NUL, then its bytes (little-endian, row-major, as the
    file stores them)."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        h.update(f"{name}\0{_DTYPES[t.dtype]}\0{','.join(map(str, t.shape))}\0".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def contents_table(tensors: dict[str, torch.Tensor], md: dict[str, str]) -> dict:
    """What the integrity hash covers: ``{"metadata": {key: sha256 of its UTF-8 value}, "tensors":
    tensors_sha256}`` for every metadata key but :data:`HASH_KEYS` — format, robot, config, limits, joint names,
    spec, model and meta alike, so an edit of any of them, or a key added or removed, changes it."""
    return {"metadata": {k: hashlib.sha256(v.encode()).hexdigest() for k, v in md.items() if k not in HASH_KEYS},
            "tensors": tensors_sha256(tensors)}


def canonical_json(doc: dict) -> str:
    """The one serialisation of a JSON document that is hashed: sorted keys, no spaces, ASCII."""
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def integrity_sha256(table: dict) -> str:
    """The bundle's integrity hash: sha256 of :func:`canonical_json` of its :func:`contents_table`."""
    return hashlib.sha256(canonical_json(table).encode()).hexdigest()


def write_bundle(path: str | Path, tensors: dict[str, torch.Tensor], md: dict[str, str]) -> Path:
    """Write tensors and metadata as a bundle of the current format, atomically, with ``contents`` and ``sha256``
    (any previous hash keys of ``md`` are replaced; ``/2``'s ``tensors_sha256`` and ``model_xml_sha256`` are
    dropped: the one hash covers what they did)."""
    md = {k: v for k, v in md.items() if k not in (*HASH_KEYS, "tensors_sha256", "model_xml_sha256")}
    if md.get("format") not in (FORMAT, SHARED_FORMAT):
        raise DecoderError(f"cannot write a bundle of format {md.get('format')!r}", field="format",
                           fix=f"write {FORMAT} or {SHARED_FORMAT}")
    if md["format"] == FORMAT:
        check_robot_name(md.get("robot"), path)
    table = contents_table(tensors, md)
    md |= {"contents": canonical_json(table), "sha256": integrity_sha256(table)}
    return atomic_write_bytes(path, st_save(tensors, metadata=md))


def _prefixed(module: torch.nn.Module, prefix: str) -> dict[str, torch.Tensor]:
    return {f"{prefix}.{k}": v.detach().contiguous().clone() for k, v in module.state_dict().items()}


def save_bundle(path: str | Path, cfg: ModelConfig, shared: SharedModel, head: RobotHead | None,
                emb: Embodiment | None, meta: dict) -> Path:
    """Write a decoder bundle (or, with ``head=None``, a shared bundle) atomically, in the current format: with its
    integrity hash and, for a decoder, the robot's spec and mesh-free kinematic model."""
    tensors = _prefixed(shared, "shared")
    md = {"format": SHARED_FORMAT if head is None else FORMAT, "config": json.dumps(cfg.to_dict()),
          "meta": json.dumps(meta, default=str)}
    if head is not None:
        tensors |= _prefixed(head, "head")
        md |= {"robot": emb.name, "spec_sha256": emb.spec_sha256, "spec_yaml": emb.spec.to_yaml(),
               "joint_names": json.dumps(list(emb.joint_names)), "model_xml": kinematic_mjcf(emb),
               "limits": json.dumps(limits_doc(emb))}
    return write_bundle(path, tensors, md)


def _check_legacy(path: Path, fmt: str, md: dict[str, str], tensors: dict[str, torch.Tensor]) -> None:
    """An allowed legacy file: refused when it carries keys only later formats write (its ``format`` was edited),
    or, for ``/2``, when its tensors or model do not match their hashes; else a warning that it is checked less."""
    version = fmt.rsplit("/", 1)[1]
    later = [k for k in _LATER_KEYS[version] if k in md]
    if later:
        raise DecoderError(f"labelled {fmt} but carries {', '.join(later)}, which only later formats write: its "
                           "format was edited", file=path, field="format", fix=_FIX)
    if version == "2":
        if "tensors_sha256" not in md:
            raise DecoderError(f"a {fmt} bundle without its tensors' hash", file=path, field="tensors_sha256",
                               fix=_FIX)
        got = tensors_sha256(tensors)
        if got != md["tensors_sha256"]:
            raise DecoderError(f"the tensors do not match the bundle's hash (sha256 {got[:12]}, recorded "
                               f"{md['tensors_sha256'][:12]})", file=path, field="tensors_sha256", fix=_FIX)
        if "model_xml" in md and hashlib.sha256(md["model_xml"].encode()).hexdigest() != md.get("model_xml_sha256"):
            raise DecoderError("the embedded kinematic model does not match its hash", file=path,
                               field="model_xml_sha256", fix=_FIX)
    covered = "its tensors and model only" if version == "2" else "nothing (no hash)"
    warnings.warn(f"{path}: a {fmt} bundle, read because legacy formats were allowed; its hash covers {covered}, so "
                  f"edits elsewhere cannot be detected. Re-write it in the current format only if you trust its "
                  f"source: br-sdk export {path} --allow-legacy --out NEW.safetensors", stacklevel=3)


def _check_integrity(path: Path, fmt: str, md: dict[str, str], tensors: dict[str, torch.Tensor]) -> None:
    """A current-format file: its contents table recomputed and compared with the stored one (naming the fields
    that differ), and the stored table with the stored hash."""
    missing = [k for k in HASH_KEYS if k not in md]
    if missing:
        raise DecoderError(f"a {fmt} bundle without its integrity hash", file=path, field=missing[0], fix=_FIX)
    try:
        stored = json.loads(md["contents"])
        stored_md, stored_t = dict(stored["metadata"]), stored["tensors"]
    except (ValueError, KeyError, TypeError):
        raise DecoderError("the contents table is not the JSON the format defines", file=path, field="contents",
                           fix=_FIX) from None
    got = contents_table(tensors, md)
    fields = sorted(k for k in set(got["metadata"]) | set(stored_md) if got["metadata"].get(k) != stored_md.get(k))
    if got["tensors"] != stored_t:
        fields.append("tensors")
    if fields:
        raise DecoderError(f"changed since the bundle was written (integrity hash mismatch): {', '.join(fields)}",
                           file=path, field=fields[0], fix=_FIX)
    if integrity_sha256(stored) != md["sha256"]:
        raise DecoderError("the contents table does not match the integrity hash", file=path, field="sha256",
                           fix=_FIX)


def read_bundle(path: str | Path, allow_legacy: bool = False) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """A bundle's tensors and metadata, checked: a decoder's ``robot`` is a registry name (:func:`check_robot_name`)
    and the integrity hash matches everything else (:func:`contents_table`).

    Raises :class:`DecoderError` for a file that is not a bundle, of an unknown format, whose robot is not a name,
    or whose contents do not match their hash (naming the fields that changed: a corrupted or edited file). A
    legacy-format file (:data:`LEGACY_FORMATS`) is refused unless ``allow_legacy``; allowed, a ``/2`` file's own
    hashes are checked, and it loads with a warning.
    """
    path = Path(path)
    if not path.is_file():
        raise DecoderError("no such decoder bundle", file=path, fix="give a .safetensors bundle or a robot name")
    return check_bundle_bytes(path.read_bytes(), path, allow_legacy)


def _parse(raw: bytes, path: Path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Tensors and metadata of a safetensors file's bytes (8-byte little-endian header length, JSON header with
    ``__metadata__``, data)."""
    try:
        (n,) = struct.unpack("<Q", raw[:8])
        md = json.loads(raw[8:8 + n]).get("__metadata__") or {}
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in md.items()):
            raise ValueError("metadata values must be strings")
        return st_load(raw), md
    except Exception as e:
        raise DecoderError(f"not a safetensors decoder bundle ({e})", file=path,
                           fix="re-export the decoder (br-sdk adapt) or download it again") from None


def check_bundle_bytes(raw: bytes, path: str | Path, allow_legacy: bool = False
                       ) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """:func:`read_bundle` on a file's bytes already read (``path`` names it in errors): what is then installed or
    exported is exactly what was checked."""
    path = Path(path)
    tensors, md = _parse(raw, path)
    fmt = md.get("format")
    if fmt in LEGACY_FORMATS and not allow_legacy:
        fix = ("if you trust its source, allow it (--allow-legacy, allow_legacy=True) and re-write it: br-sdk export "
               "FILE --allow-legacy --out NEW.safetensors") if fmt in DECODER_FORMATS else (
               "use a shared model of this version (the shipped one, or br-sdk pretrain); if you trust this one's "
               "source, load_shared(FILE, allow_legacy=True) reads it")
        raise DecoderError(f"a {fmt} bundle: an older format, whose contents a hash does not all cover", file=path,
                           field="format", fix=fix)
    if fmt not in LEGACY_FORMATS and fmt not in (FORMAT, SHARED_FORMAT):
        raise DecoderError(f"unknown bundle format {fmt!r}", file=path, field="format",
                           fix=f"expected {FORMAT} (a newer br_sdk may read it: pip install -U br-sdk)")
    if fmt in DECODER_FORMATS:
        check_robot_name(md.get("robot"), path)
    if fmt in LEGACY_FORMATS:
        _check_legacy(path, fmt, md, tensors)
    else:
        _check_integrity(path, fmt, md, tensors)
    return tensors, md
