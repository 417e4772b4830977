"""``br-sdk view MOTION|DIR [--robot NAME] [--human FILE] [--executed FILE] [--physics] [--port P] [--host H]``
(docs/viewer.md): a local web viewer of a robot motion beside its human motion, with a timeline and per-frame traces;
for a folder run (``manifest.jsonl``), its clip list. Serves until Ctrl-C (:class:`br_sdk.view.server.Viewer`)."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from br_sdk.core.errors import BrSdkError


def add_view_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="a local web viewer: robot meshes, the human keypoints, a timeline and traces; "
                                    "a folder run's clip list")
    p.add_argument("motion", type=Path, metavar="MOTION|DIR",
                   help="a robot motion .npz, a human motion (retargeted first, needs --robot), or a folder run's "
                        "output folder / manifest.jsonl")
    p.add_argument("--robot", help="the robot (default: the one the motion file names)")
    p.add_argument("--human", type=Path, help="the human motion the robot motion came from (default: human.npz "
                                              "beside it when its frames match)")
    p.add_argument("--executed", type=Path, help="an executed motion of the same robot, drawn as a ghost")
    p.add_argument("--physics", action="store_true",
                   help="run the feasibility check and the closed-loop execution on open (residual trace, ghost)")
    p.add_argument("--frame", type=int, default=0, help="frame to open at (default 0)")
    p.add_argument("--host", default="127.0.0.1", help="interface to serve on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080, help="TCP port (default 8080; 0 picks a free one)")
    p.set_defaults(func=cmd_view, flags={"executed": "--executed"})  # prepare's parameter


def cmd_view(args: argparse.Namespace) -> int:
    from br_sdk.core.motion_types import RobotMotion
    from br_sdk.human.loader import load_motion
    from br_sdk.robots.registry import resolve_robot
    from br_sdk.view.manifest import MANIFEST, ViewerError
    from br_sdk.view.server import Viewer, prepare, require_viser

    require_viser()  # before any work: the one line naming the extra

    src: Path = args.motion
    if not src.exists():
        raise ViewerError("no such file or folder", file=src, field="MOTION",
                          fix="a robot motion .npz, a human motion, or a folder run's output folder")
    if not 0 <= args.port <= 65535:
        raise BrSdkError(f"port {args.port}", field="--port", fix="0-65535 (0: a free port)")
    folder = src.is_dir() or src.name == MANIFEST
    clip = None
    if not folder:
        try:
            rm = RobotMotion.load(src)
            human = None
        except BrSdkError:  # not a robot motion: a human motion to retarget
            if not args.robot:
                raise ViewerError("not a robot motion; to view a human motion, name the robot", file=src,
                                  field="--robot", fix="e.g. --robot unitree_g1") from None
            from br_sdk.retargeting.pipeline import Retargeter, RetargetOptions

            human = load_motion(src)
            print(f"retargeting {src.name} to {args.robot} ...")
            rm, _ = Retargeter(resolve_robot(args.robot), RetargetOptions()).run(human)
        emb = resolve_robot(args.robot or rm.robot)
        if args.human is not None:
            human = load_motion(args.human)
        elif human is None and (src.parent / "human.npz").is_file() and src.name != "human.npz":
            guess = load_motion(src.parent / "human.npz")
            human = guess if guess.num_frames == rm.num_frames else None
        executed = RobotMotion.load(args.executed) if args.executed is not None else None
        clip = prepare(rm, emb, human, executed=executed, title=src.name)
    viewer = Viewer(host=args.host, port=args.port)
    try:
        if folder:
            n = viewer.open_folder(src.parent if src.name == MANIFEST else src)
            print(f"{n} clips from {src}")
        else:
            viewer.show(clip, frame=args.frame)
            if args.physics:
                viewer.run_physics()
        print(f"viewer on {viewer.url} (Ctrl-C to stop)", flush=True)
        while True:
            time.sleep(3600)
    finally:
        viewer.close()
