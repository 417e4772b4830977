"""Small file helpers: atomic writes, so an interrupted job never leaves a half-written file."""
from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path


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
