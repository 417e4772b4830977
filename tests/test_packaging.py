"""Packaging: the package data (built-in embodiments, shipped decoders, templates) is found through
``importlib.resources``, and a wheel built from this checkout carries all of it, plus ``py.typed``.

The full check — build the sdist and the wheel, install the wheel in a fresh venv, use it from outside the
checkout — is in ``.ci/run`` (it needs the package index); here (``-m slow``) the wheel is built without isolation
or dependencies and its file list is compared with the repository's folders.
"""
from __future__ import annotations

import importlib.resources
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from br_sdk.core import paths

REPO = Path(__file__).resolve().parents[1]
DATA = ("embodiments", "registry", "templates")


def _files(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts}


def test_package_data_is_found_through_importlib_resources():
    root = importlib.resources.files("br_sdk") / "data"
    assert root == paths.DATA_DIR
    assert tuple(root / d for d in DATA) == (paths.BUILTIN_EMBODIMENTS, paths.REGISTRY_DIR, paths.TEMPLATES_DIR)
    assert len(list(paths.BUILTIN_EMBODIMENTS.glob("*/embodiment.yaml"))) >= 8
    assert (paths.REGISTRY_DIR / "decoders" / "unitree_g1" / "decoder.safetensors").is_file()
    assert (paths.TEMPLATES_DIR / "jobs" / "adapt.yaml").is_file()


def test_in_the_repository_the_data_links_to_the_top_level_folders():
    """The top-level folders stay the source of truth: br_sdk/data/* are relative links to them."""
    for d in DATA:
        link = REPO / "br_sdk" / "data" / d
        assert link.is_symlink() and Path(link.readlink()) == Path("..") / ".." / d
        assert link.resolve() == (REPO / d).resolve()


def test_pyproject_declares_the_data_and_py_typed():
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())
    declared = cfg["tool"]["setuptools"]["package-data"]["br_sdk"]
    assert {f"data/{d}/**/*" for d in DATA} <= set(declared)
    assert "py.typed" in declared and (REPO / "br_sdk" / "py.typed").is_file()
    assert any(r.startswith("build") for r in cfg["project"]["optional-dependencies"]["dev"])


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built from a copy of this checkout (its links kept), without isolation or dependencies."""
    pytest.importorskip("setuptools")
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    for name in ("br_sdk", *DATA):
        shutil.copytree(REPO / name, src / name, symlinks=True, ignore=shutil.ignore_patterns("__pycache__"))
    out = tmp_path_factory.mktemp("dist")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet",
                        "--wheel-dir", str(out), str(src)], capture_output=True, text=True, timeout=300)
    if r.returncode != 0 and "No module named" in r.stderr:
        pytest.skip(f"cannot build a wheel here without isolation: {r.stderr.strip().splitlines()[-1]}")
    assert r.returncode == 0, r.stderr
    return next(out.glob("br_sdk-*.whl"))


@pytest.mark.slow  # ~10-20 s to build; .ci/run builds and installs the real wheel
def test_wheel_carries_every_data_file_and_py_typed(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for d in DATA:
        want = {f"br_sdk/data/{d}/{f}" for f in _files(REPO / d)}
        assert want <= names, sorted(want - names)[:5]
    assert "br_sdk/py.typed" in names
    assert not [n for n in names if n.split("/")[0] in DATA], "data outside the package"
    entry = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    assert "br-sdk = br_sdk.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()
