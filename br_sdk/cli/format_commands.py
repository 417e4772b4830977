"""``br-sdk convert ROBOT_MOTION.npz --to FORMAT --out FILE [--robot NAME] [--fps F] [--bodies FILE|LIST]
[--exact-velocities] [--json]``: a robot motion in the file format of a motion-tracking framework
(:mod:`br_sdk.formats`; conventions in ``docs/formats.md``)."""
from __future__ import annotations

import argparse
from pathlib import Path

from br_sdk.cli import add_json_option, add_motion_argument

FORMAT_NAMES = ("csv", "mjlab-npz", "beyondmimic-npz", "holosoma-npz", "protomotions", "gmr", "gmr-npz")
"""The ``--to`` choices (kept here so ``br-sdk --help`` does not import the formats package)."""
CONVERT_FLAGS = {"fmt": "--to", "path": "--out", "fps": "--fps", "bodies": "--bodies",
                 "exact_velocities": "--exact-velocities"}
"""Parameters of :func:`br_sdk.formats.export_track` → the flags of ``br-sdk convert`` (for its error lines)."""


def add_convert_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("convert", help="write a robot motion in a tracking framework's format "
                                       f"({', '.join(FORMAT_NAMES)})")
    add_motion_argument(p)
    p.add_argument("--to", required=True, metavar="FORMAT", help=f"one of {', '.join(FORMAT_NAMES)}")
    p.add_argument("--out", required=True, type=Path, help="file to write (.csv, .npz or .pkl, as the format says)")
    p.add_argument("--robot", default=None, help="the robot (default: the motion's 'robot' field)")
    p.add_argument("--fps", type=float, default=None,
                   help="output rate (default: 50 for the *-npz tracker formats, the motion's own rate otherwise)")
    p.add_argument("--bodies", default=None, metavar="FILE|LIST",
                   help="mjlab-npz / beyondmimic-npz: the framework robot's body names in its order (comma "
                        "separated, or a file: one per line, or a YAML/JSON list), or 'articulated' (this robot's "
                        "articulated bodies in the framework's order); default: that, for robots the framework ships")
    p.add_argument("--exact-velocities", action="store_true",
                   help="holosoma-npz: exact world-frame body velocities and MuJoCo's qvel instead of holosoma's "
                        "converter conventions (docs/formats.md)")
    add_json_option(p)
    p.set_defaults(func=cmd_convert, flags=CONVERT_FLAGS)


def cmd_convert(args: argparse.Namespace) -> int:
    from br_sdk.formats import export_track

    done = export_track(args.motion, args.robot, args.to, args.out, fps=args.fps, bodies=args.bodies,
                        exact_velocities=args.exact_velocities)
    fmt, track, plan = done.format, done.track, done.plan
    cols = plan.joint_columns if plan.joint_columns is not None else range(len(track.joint_names))
    doc = {"motion": str(args.motion), "format": fmt.name, "out": str(done.path), "frames": track.num_frames,
           "fps": track.fps, "quaternion": fmt.quaternion, "joints": len(track.joint_names),
           "joint_order": fmt.joints, "joint_names": [track.joint_names[c] for c in cols],
           "bodies": len(plan.body_names), "body_order": plan.body_order, "body_names": list(plan.body_names)}
    if fmt.name == "holosoma-npz":
        doc["velocities"] = "exact" if plan.exact_velocities else "holosoma-converter"
    if args.json:
        from br_sdk.cli import emit_json

        emit_json(doc)
        return 0
    bodies = f", {len(plan.body_names)} bodies ({plan.body_order})" if plan.body_names else ""
    print(f"{done.path}: {fmt.name} ({fmt.framework}), {track.num_frames} frames at {track.fps:g} fps, "
          f"{len(track.joint_names)} joints{bodies}, quaternions {fmt.quaternion}")
    return 0
