"""``br-sdk convert ROBOT_MOTION.npz --to FORMAT --out FILE [--robot NAME] [--fps F] [--json]``: a robot motion in the
file format of a motion-tracking framework (:mod:`br_sdk.formats`; conventions in ``docs/formats.md``)."""
from __future__ import annotations

import argparse
from pathlib import Path

FORMAT_NAMES = ("csv", "mjlab-npz", "beyondmimic-npz", "holosoma-npz", "protomotions", "gmr")
"""The ``--to`` choices (kept here so ``br-sdk --help`` does not import the formats package)."""


def add_convert_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("convert", help="write a robot motion in a tracking framework's format "
                                       f"({', '.join(FORMAT_NAMES)})")
    p.add_argument("motion", type=Path, help="robot motion .npz (br-sdk retarget --out)")
    p.add_argument("--to", required=True, metavar="FORMAT", help=f"one of {', '.join(FORMAT_NAMES)}")
    p.add_argument("--out", required=True, type=Path, help="file to write (.csv or .npz, as the format says)")
    p.add_argument("--robot", default=None, help="the robot (default: the motion's 'robot' field)")
    p.add_argument("--fps", type=float, default=None,
                   help="output rate (default: 50 for the *-npz tracker formats, the motion's own rate otherwise)")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=cmd_convert)


def cmd_convert(args: argparse.Namespace) -> int:
    from br_sdk.core.errors import BrSdkError
    from br_sdk.formats import FORMATS, export_track

    if args.to not in FORMATS:
        raise BrSdkError(f"unknown format {args.to!r}", field="--to", fix=f"use one of {', '.join(FORMATS)}")
    path, track = export_track(args.motion, args.robot, args.to, args.out, fps=args.fps)
    fmt = FORMATS[args.to]
    doc = {"motion": str(args.motion), "format": fmt.name, "out": str(path), "frames": track.num_frames,
           "fps": track.fps, "quaternion": fmt.quaternion, "joints": len(track.joint_names),
           "joint_names": list(track.joint_names)}
    if args.json:
        from br_sdk.cli import emit_json

        emit_json(doc)
        return 0
    print(f"{path}: {fmt.name} ({fmt.framework}), {track.num_frames} frames at {track.fps:g} fps, "
          f"{len(track.joint_names)} joints, quaternions {fmt.quaternion}")
    return 0
