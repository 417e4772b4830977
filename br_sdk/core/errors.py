"""Errors that users see: one line naming the file, the field and the fix."""
from __future__ import annotations

import importlib
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType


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


def require_module(name: str, error: BrSdkError) -> ModuleType:
    """The module ``name`` (an optional dependency), or ``error`` raised (naming the extra that installs it) when it
    cannot be imported."""
    try:
        return importlib.import_module(name)
    except ImportError:
        raise error from None


def check_positive(options: object, names: Iterable[str], error: type[BrSdkError] = BrSdkError) -> None:
    """Refuse the first of the attributes ``names`` of ``options`` that is not > 0 (NaN included):
    ``error("NAME must be > 0, got VALUE", field=NAME)``."""
    for name in names:
        if not getattr(options, name) > 0:
            raise error(f"{name} must be > 0, got {getattr(options, name)}", field=name)


def check_nonnegative(options: object, names: Iterable[str], error: type[BrSdkError] = BrSdkError) -> None:
    """Refuse the first of the attributes ``names`` of ``options`` that is not ≥ 0 (NaN included):
    ``error("NAME must be ≥ 0, got VALUE", field=NAME)``."""
    for name in names:
        if not getattr(options, name) >= 0:
            raise error(f"{name} must be ≥ 0, got {getattr(options, name)}", field=name)
