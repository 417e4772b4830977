"""Where the SDK keeps things: ``BR_SDK_HOME`` (user registry, caches) and ``BR_SDK_ASSET_PATH``."""
from __future__ import annotations

import os
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
REPO_ROOT = PACKAGE_ROOT.parent
BUILTIN_EMBODIMENTS = REPO_ROOT / "embodiments"
REGISTRY_DIR = REPO_ROOT / "registry"
TEMPLATES_DIR = REPO_ROOT / "templates"


def home() -> Path:
    """``$BR_SDK_HOME`` (default ``~/.br_sdk``): user-registered robots live in ``home()/embodiments``."""
    return Path(os.environ.get("BR_SDK_HOME", Path.home() / ".br_sdk")).expanduser()


def user_embodiments() -> Path:
    return home() / "embodiments"


def cache_dir(*parts: str) -> Path:
    """A folder under ``$BR_SDK_HOME/cache`` (converted meshes, normalised URDFs, git checkouts)."""
    p = home().joinpath("cache", *parts)
    p.mkdir(parents=True, exist_ok=True)
    return p


def asset_path() -> list[Path]:
    """Folders listed in ``$BR_SDK_ASSET_PATH`` (``os.pathsep``-separated) that exist."""
    raw = os.environ.get("BR_SDK_ASSET_PATH", "")
    return [Path(p).expanduser() for p in raw.split(os.pathsep) if p and Path(p).expanduser().is_dir()]
