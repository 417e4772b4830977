"""``br-sdk``: the command line (docs/design.md §6).

Each command module defines ``add_*_parser(subparsers)`` functions that register a sub-command with
``set_defaults(func=handler)``; ``handler(args) -> int``. Commands that report take ``--json`` and then
print exactly one JSON document on stdout. A :class:`~br_sdk.core.errors.BrSdkError` becomes one line on
stderr and exit status 2 (a traceback only with ``--debug``).

Library errors name the API parameter (``field="fmt"``); a command maps its library call's parameters to its flags
with ``set_defaults(flags={"fmt": "--to", ...})``, and :func:`error_line` applies that map where the error is
printed, so the line names the flag the user typed.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

# MuJoCo picks its OpenGL backend when it is imported: without a display, offscreen EGL (playback --video)
if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")

from br_sdk.core.errors import BrSdkError

COMMAND_MODULES = ("br_sdk.cli.robots", "br_sdk.cli.human_commands", "br_sdk.cli.retarget_commands",
                   "br_sdk.cli.new_robot_commands", "br_sdk.cli.model_commands", "br_sdk.cli.playback_commands",
                   "br_sdk.cli.format_commands", "br_sdk.cli.stream_commands", "br_sdk.cli.view_commands")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="br-sdk", description="Human motion to motion for any humanoid robot.")
    ap.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for mod_name in COMMAND_MODULES:
        mod = importlib.import_module(mod_name)
        for attr in sorted(dir(mod)):
            if attr.startswith("add_") and attr.endswith("_parser"):
                getattr(mod, attr)(sub)
    return ap


def add_robot_option(p: argparse.ArgumentParser) -> None:
    """``--robot NAME`` (required): the registered robot a command works for."""
    p.add_argument("--robot", required=True, help="robot name (br-sdk list)")


def add_motion_argument(p: argparse.ArgumentParser) -> None:
    """``MOTION``: the robot motion ``.npz`` a command reads (a Path)."""
    p.add_argument("motion", type=Path, help="robot motion .npz (br-sdk retarget --out)")


def add_trust_option(p: argparse.ArgumentParser) -> None:
    """``--trust``: run a xacro description's code (the commands that compile a robot description)."""
    p.add_argument("--trust", action="store_true",
                   help="xacro is code; --trust runs it ($(eval ...), builtins in ${...}, includes anywhere)")


def add_json_option(p: argparse.ArgumentParser) -> None:
    """``--json``: the command prints one JSON document on stdout (:func:`emit_json`) instead of its text."""
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")


def emit_json(doc: object) -> None:
    """Print one JSON document on stdout (a non-finite float, which JSON cannot carry, as null)."""
    from br_sdk.core.io import finite_or_none

    json.dump(finite_or_none(doc), sys.stdout, indent=2, default=_jsonable)
    sys.stdout.write("\n")


def _jsonable(o: object) -> object:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


@contextmanager
def progress_bar(total: int, desc: str, *, show: bool = True, unit: str = "frame",
                 smoothing: float = 0.3) -> Iterator[Callable[[int], object] | None]:
    """A tqdm bar on stderr while the block runs, when ``show`` and stderr is a terminal: yields its ``update`` (the
    ``progress`` callback of the library call; None without a bar) and closes the bar when the block ends.

    Args:
        total: the bar's full count (``unit`` s: frames, clips).
        desc: the text before the bar.
        show: False for no bar (e.g. with ``--json``).
        smoothing: tqdm's rate smoothing (0: the mean rate, 1: the latest).
    """
    if not (show and sys.stderr.isatty()):
        yield None
        return
    from tqdm import tqdm

    bar = tqdm(total=total, unit=unit, file=sys.stderr, desc=desc, smoothing=smoothing)
    try:
        yield bar.update
    finally:
        bar.close()


def error_line(err: BrSdkError, flags: Mapping[str, str] | None = None, own_files: tuple = ()) -> str:
    """The one line of ``err`` for the terminal: its field, when it is a parameter of the command's library call
    (a key of ``flags``), named as the command's flag (the value). An error in one of ``own_files`` (a job file the
    command was given) keeps its field: that names the file's own field (``device:`` in a job file)."""
    if err.file is not None and any(Path(err.file).resolve() == Path(f).resolve() for f in own_files):
        return err.line()
    if flags and err.field in flags:
        return BrSdkError(err.problem, file=err.file, field=flags[err.field], fix=err.fix).line()
    return err.line()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = build_parser()
    args = ap.parse_args(argv)
    warnings.simplefilter("default")
    warnings.formatwarning = lambda msg, cat, *a, **k: f"warning: {msg}\n"
    try:
        return int(args.func(args) or 0)
    except BrSdkError as e:
        if args.debug:
            raise
        own = tuple(f for f in (getattr(args, "job", None),) if f is not None)
        print(f"error: {error_line(e, getattr(args, 'flags', None), own)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `br-sdk list | head`: the reader left; not an error of ours
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
