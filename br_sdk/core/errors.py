"""Errors that users see: one line naming the file, the field and the fix."""
from __future__ import annotations

from pathlib import Path


class BrSdkError(Exception):
    """A user-facing error. ``str(err)`` is one line: ``FILE: FIELD: PROBLEM (fix: FIX)``."""

    def __init__(self, problem: str, *, file: str | Path | None = None, field: str | None = None,
                 fix: str | None = None) -> None:
        self.problem = problem
        self.file = str(file) if file is not None else None
        self.field = field
        self.fix = fix
        super().__init__(self.line())

    def line(self) -> str:
        parts = [p for p in (self.file, self.field) if p]
        head = ": ".join(parts)
        text = f"{head}: {self.problem}" if head else self.problem
        if self.fix:
            text += f" (fix: {self.fix})"
        return " ".join(text.split())


class SpecError(BrSdkError):
    """An embodiment spec is invalid or inconsistent with its robot description."""


class AssetError(BrSdkError):
    """A robot description or one of its meshes cannot be found, fetched or compiled."""


class RegistryError(BrSdkError):
    """A registry operation failed (unknown robot, duplicate name, ...)."""


class MotionError(BrSdkError):
    """A motion file is malformed (shape, NaNs, unknown skeleton, ...)."""
