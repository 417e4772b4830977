"""Progress callbacks the library's long calls take (the CLI passes its tqdm bars; other callers, anything alike)."""
from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext

Progress = Callable[[int], None]
"""Called with the number of frames (or clips) just done."""

Phases = Callable[[int, str], AbstractContextManager[Progress | None]]
"""A progress factory for a call with several long phases: called as ``phases(total, label)`` around each phase
(retargeting, execution, rendering), it yields that phase's :data:`Progress` callback (or None)."""


def phase(phases: Phases | None, total: int, label: str) -> AbstractContextManager[Progress | None]:
    """The context of one phase of ``total`` steps named ``label``: ``phases``' when given, else one yielding None."""
    return phases(total, label) if phases is not None else nullcontext(None)
