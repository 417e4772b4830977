"""Hardened decoder bundles, through the CLI in new processes: a bundle's robot must be a registry name, the
integrity hash covers every metadata field the loader uses, legacy formats load only when allowed, and export never
re-hashes a file that fails its check.

Every case starts from a shipped bundle and edits it the way a tamperer (or a corrupted download) would; a refused
case must exit 2 with one line naming the field and leave no new file anywhere under its folder. The CLI runs are
forked, one new process per case, from a process that imported the SDK once, so the file costs one start-up.
"""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file
from safetensors.torch import save as st_save

from br_sdk.core import paths
from br_sdk.retargeting.bundle import FORMAT, DecoderError, read_bundle, write_bundle
from br_sdk.retargeting.decoder import DECODERS_DIR, install_decoder, installed_decoder

BASE = DECODERS_DIR / "unitree_g1" / "distilled" / "decoder.safetensors"
ROOT = Path(__file__).resolve().parents[1]


def _metadata(path: Path) -> dict[str, str]:
    with safe_open(str(path), framework="pt") as f:
        return dict(f.metadata())


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _rehashed(md: dict[str, str]) -> dict[str, str]:
    """``md`` with a valid integrity hash for the base bundle's tensors, computed here from the documented
    definition (tests/test_bundle.py checks the tensors' digest against the raw file): what a tamperer who read
    the docs writes, so only the checks beyond the hash can refuse it."""
    table = {"metadata": {k: _sha(v) for k, v in md.items() if k not in ("contents", "sha256")},
             "tensors": json.loads(_metadata(BASE)["contents"])["tensors"]}
    text = json.dumps(table, sort_keys=True, separators=(",", ":"))
    return md | {"contents": text, "sha256": _sha(text)}


def _files(root: Path) -> set[Path]:
    """Every file under ``root``, not following links (the shared mesh cache is one)."""
    return {Path(d) / f for d, _, fs in os.walk(root) for f in fs}


def _edit_config(md: dict[str, str]) -> dict[str, str]:
    cfg = json.loads(md["config"])
    assert cfg["fps"] == 30
    return md | {"config": json.dumps(cfg | {"fps": 60})}


def _edit_limits(md: dict[str, str]) -> dict[str, str]:
    lim = json.loads(md["limits"])
    lim["velocity"] = [None if v is None else 10 * v for v in lim["velocity"]]
    return md | {"limits": json.dumps(lim)}


def _edit_joint_names(md: dict[str, str]) -> dict[str, str]:
    names = json.loads(md["joint_names"])
    return md | {"joint_names": json.dumps([names[1], names[0], *names[2:]])}


def _old_layout(md: dict[str, str], tensors: dict[str, torch.Tensor]) -> dict[str, str]:
    """The br_sdk.decoder/2 layout: tensors' and model's own hashes, no integrity hash over the rest."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].contiguous()
        assert t.dtype == torch.float32
        h.update(f"{name}\0F32\0{','.join(map(str, t.shape))}\0".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    old = {k: v for k, v in md.items() if k not in ("contents", "sha256")}
    return old | {"format": "br_sdk.decoder/2", "tensors_sha256": h.hexdigest(),
                  "model_xml_sha256": _sha(md["model_xml"])}


# case: (how to make the input's metadata, CLI arguments after the input file, expected exit, field in the line)
CASES = {
    "robot_dotdot": (lambda md, t, c: _rehashed(md | {"robot": "../../x"}), ["install-decoder"], 2, "robot"),
    "robot_absolute": (lambda md, t, c: _rehashed(md | {"robot": str(c / "abs_target")}), ["install-decoder"], 2,
                       "robot"),
    "config_fps": (lambda md, t, c: _edit_config(md), ["install-decoder"], 2, "config"),
    "limits": (lambda md, t, c: _edit_limits(md), ["install-decoder"], 2, "limits"),
    "joint_names": (lambda md, t, c: _edit_joint_names(md), ["install-decoder"], 2, "joint_names"),
    "format_legacy": (lambda md, t, c: md | {"format": "br_sdk.decoder/1"}, ["install-decoder"], 2, "format"),
    "format_legacy_allowed": (lambda md, t, c: md | {"format": "br_sdk.decoder/1"},
                              ["install-decoder", "--allow-legacy"], 2, "format"),
    "export_format_edited": (lambda md, t, c: md | {"format": "br_sdk.decoder/1"},
                             ["export", "--allow-legacy", "--out", "OUT"], 2, "format"),
    "export_config_edited": (lambda md, t, c: _edit_config(md), ["export", "--out", "OUT"], 2, "config"),
    "export_legacy_refused": (lambda md, t, c: _old_layout(md, t), ["export", "--out", "OUT"], 2, "format"),
    "export_legacy_allowed": (lambda md, t, c: _old_layout(md, t), ["export", "--allow-legacy", "--out", "OUT",
                                                                     "--json"], 0, None),
}


DRIVER = """
import json, os, runpy, sys
import br_sdk.cli, br_sdk.learn.export, br_sdk.retargeting.decoder  # what every case imports: once, before forking
cases = json.loads(open(sys.argv[1]).read())
codes = {}
for c in cases:
    pid = os.fork()
    if pid == 0:  # a new process per case, running the CLI's own entry point
        os.environ["BR_SDK_HOME"] = c["home"]
        os.chdir(c["cwd"])
        for fd, name in ((1, "stdout"), (2, "stderr")):
            os.dup2(os.open(c[name], os.O_WRONLY | os.O_CREAT | os.O_TRUNC), fd)
        sys.argv = ["br-sdk", *c["argv"]]
        try:
            runpy.run_module("br_sdk.cli", run_name="__main__")
            code = 0
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
        except BaseException:
            import traceback
            traceback.print_exc()
            code = 99
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    codes[c["name"]] = os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
open(sys.argv[2], "w").write(json.dumps(codes))
"""


def _prepare(case: str, root: Path, cache: Path) -> dict:
    """The case's folder (its input bundle beside a run's job.yaml, an empty user registry) and its CLI call."""
    make, args, _, _ = CASES[case]
    folder = root / case
    home = folder / "home" / "a" / "b"  # robot "../../x" would land in home/a/x
    (folder / "in").mkdir(parents=True)
    home.mkdir(parents=True)
    (home / "cache").symlink_to(cache, target_is_directory=True)
    tensors, md = load_file(BASE), _metadata(BASE)
    src = folder / "in" / "decoder.safetensors"
    src.write_bytes(st_save(tensors, metadata=make(md, tensors, folder)))
    (folder / "in" / "job.yaml").write_text("kind: distill\n")  # a run's file that install copies beside
    out = folder / "out" / "exported.safetensors"
    argv = [args[0], str(src), *[str(out) if a == "OUT" else a for a in args[1:]]]
    return {"name": case, "home": str(home), "cwd": str(folder), "argv": argv, "stdout": str(root / f"{case}.out"),
            "stderr": str(root / f"{case}.err"), "folder": folder, "out": out, "tensors": tensors}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, dict]:
    """Every case's CLI call, each in a new process (forked from one that imported the SDK once): exit status,
    stdout, stderr, and the files that appeared in its folder."""
    root = tmp_path_factory.mktemp("hardening")
    cache = Path(os.environ.get("BR_SDK_TEST_CACHE", tmp_path_factory.getbasetemp() / "shared_cache"))
    cache.mkdir(parents=True, exist_ok=True)
    cases = [_prepare(c, root, cache) for c in CASES]
    before = {c["name"]: _files(c["folder"]) for c in cases}
    (root / "cases.json").write_text(json.dumps([{k: c[k] for k in ("name", "home", "cwd", "argv", "stdout",
                                                                      "stderr")} for c in cases]))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-c", DRIVER, str(root / "cases.json"), str(root / "codes.json")], env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    codes = json.loads((root / "codes.json").read_text())
    return {c["name"]: {"rc": codes[c["name"]], "stdout": Path(c["stdout"]).read_text(),
                        "stderr": Path(c["stderr"]).read_text(), "new": sorted(_files(c["folder"]) - before[c["name"]]),
                        "out": c["out"], "tensors": c["tensors"]} for c in cases}


@pytest.mark.parametrize("case", [c for c, v in CASES.items() if v[2] == 2])
def test_a_refused_bundle_exits_2_with_one_line_naming_the_field_and_writes_nothing(runs, case):
    r, field = runs[case], CASES[case][3]
    assert r["rc"] == 2, r["stderr"]
    lines = r["stderr"].strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r["stderr"]
    assert f": {field}: " in lines[0], lines[0]
    assert r["new"] == [], r["new"]


def test_an_edit_of_a_legacy_label_onto_a_current_file_is_named_as_such(runs):
    line = runs["format_legacy_allowed"]["stderr"]
    assert "format was edited" in line and "contents, sha256" in line


def test_allow_legacy_exports_a_real_old_layout_file_in_the_current_format(runs):
    r = runs["export_legacy_allowed"]
    assert r["rc"] == 0, r["stderr"]
    assert json.loads(r["stdout"])["robot"] == "unitree_g1"
    tensors, md = read_bundle(r["out"])  # current format: no allow_legacy needed, hash intact
    assert md["format"] == FORMAT and "tensors_sha256" not in md
    assert tensors.keys() == r["tensors"].keys() and all(torch.equal(tensors[k], r["tensors"][k]) for k in tensors)
    assert json.loads(md["config"]) == json.loads(_metadata(BASE)["config"])
    assert "--allow-legacy" in runs["export_legacy_refused"]["stderr"]  # the refusal names the way out


# ---------------------------------------------------------------------------------------------- in process
@pytest.mark.parametrize("name", ["../x", "a/b", "/tmp/x", "Unitree", "g1\n", ""])
def test_install_paths_take_registry_names_only(name):
    with pytest.raises(DecoderError) as e:
        installed_decoder(name)
    assert e.value.field == "name"


def test_an_install_through_a_link_out_of_the_registry_is_refused(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    paths.user_decoders().mkdir(parents=True)
    (paths.user_decoders() / "unitree_g1").symlink_to(outside, target_is_directory=True)
    with pytest.raises(DecoderError, match="outside the registry"):
        install_decoder(BASE, "unitree_g1", "distilled")
    assert list(outside.iterdir()) == []


def test_writing_a_bundle_refuses_a_robot_that_is_not_a_name(tmp_path):
    tensors, md = load_file(BASE), _metadata(BASE)
    with pytest.raises(DecoderError) as e:
        write_bundle(tmp_path / "x.safetensors", tensors, md | {"robot": "../x"})
    assert e.value.field == "robot" and not (tmp_path / "x.safetensors").exists()


def test_a_legacy_file_with_edited_tensors_is_refused_even_when_allowed(tmp_path):
    tensors, md = load_file(BASE), _metadata(BASE)
    old = _old_layout(md, tensors)
    name = sorted(tensors)[0]
    tensors[name] = tensors[name] + 1e-3
    bad = tmp_path / "old.safetensors"
    bad.write_bytes(st_save(tensors, metadata=old))
    with pytest.raises(DecoderError) as e, warnings.catch_warnings():
        warnings.simplefilter("error")  # refused before any "loaded anyway" warning
        read_bundle(bad, allow_legacy=True)
    assert e.value.field == "tensors_sha256"
