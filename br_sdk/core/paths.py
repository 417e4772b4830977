"""Where the SDK keeps things: its package data, ``BR_SDK_HOME`` (user registry, caches) and ``BR_SDK_ASSET_PATH``.

Package data — the built-in embodiments, the shipped decoders and the templates — is found through
:mod:`importlib.resources` as ``br_sdk/data/{embodiments,registry,templates}``, whatever way the package was
installed. In the repository these three are links to the top-level ``embodiments/``, ``registry/`` and
``templates/`` folders (the source of truth); a wheel or an sdist carries them as plain files
(``docs/packaging.md``). The data is read in place, so it must lie on a file system (not in a zip archive).

The user's own things live under :func:`home`: registered robots in ``embodiments/<name>/``, installed decoders
in ``decoders/<name>/decoder.safetensors`` (where ``br-sdk adapt`` puts them), caches in ``cache/``.
"""
from __future__ import annotations

import importlib.resources
import os
from pathlib import Path


def _data_dir() -> Path:
    root = importlib.resources.files("br_sdk") / "data"
    if not isinstance(root, Path):  # e.g. a zip import: the registry reads folders in place
        raise RuntimeError(f"br_sdk's package data is not on a file system ({root}); install br_sdk unzipped")
    return root


DATA_DIR = _data_dir()
"""``br_sdk/data``: the package data (built-in embodiments, shipped decoders, templates)."""
BUILTIN_EMBODIMENTS = DATA_DIR / "embodiments"
REGISTRY_DIR = DATA_DIR / "registry"
TEMPLATES_DIR = DATA_DIR / "templates"


def home() -> Path:
    """``$BR_SDK_HOME`` (default ``~/.br_sdk``): user-registered robots live in ``home()/embodiments``."""
    return Path(os.environ.get("BR_SDK_HOME", Path.home() / ".br_sdk")).expanduser()


def user_embodiments() -> Path:
    return home() / "embodiments"


def user_decoders() -> Path:
    """``home()/decoders``: the user registry of decoders, ``<name>/decoder.safetensors`` per robot."""
    return home() / "decoders"


def cache_dir(*parts: str) -> Path:
    """A folder under ``$BR_SDK_HOME/cache`` (converted meshes, normalised URDFs, git checkouts)."""
    p = home().joinpath("cache", *parts)
    p.mkdir(parents=True, exist_ok=True)
    return p


def asset_path() -> list[Path]:
    """Folders listed in ``$BR_SDK_ASSET_PATH`` (``os.pathsep``-separated) that exist."""
    raw = os.environ.get("BR_SDK_ASSET_PATH", "")
    return [Path(p).expanduser() for p in raw.split(os.pathsep) if p and Path(p).expanduser().is_dir()]
