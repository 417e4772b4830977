"""Small file helpers: atomic writes, so an interrupted job never leaves a half-written file."""
from __future__ import annotations

import math
import os
import tempfile
import zipfile
import zlib
from pathlib import Path

import numpy as np

from br_sdk.core.errors import MotionError


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def finite_or_none(v: object) -> object:
    """A JSON-ready copy of ``v``: every non-finite float (NaN, ±inf), numpy's included, becomes None, through dicts,
    lists and tuples (JSON has no NaN; a metric that could not be computed is null)."""
    if isinstance(v, dict):
        return {k: finite_or_none(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [finite_or_none(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):  # np.float64 is a float
        return None
    if hasattr(v, "dtype") and getattr(v, "ndim", None) == 0 and v.dtype.kind == "f" and not math.isfinite(float(v)):
        return None
    return v


def open_npz(path: Path, what: str, fix: str) -> np.lib.npyio.NpzFile:
    """``np.load(path, allow_pickle=False)`` of an ``.npz`` archive (use it in a ``with``): an unreadable, damaged or
    non-archive file (a bare ``.npy``) is a :class:`MotionError` "cannot read {what}" naming the file and ``fix``."""
    try:
        d = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        raise MotionError(f"cannot read {what} ({e})", file=path, fix=fix) from None
    if not hasattr(d, "files"):
        raise MotionError("not an npz archive", file=path, fix=fix)
    return d
