"""``br-sdk playback MOTION --robot NAME [--physics] [--video FILE.mp4] [--json]`` (DESIGN §6): replay a robot motion
``.npz`` in MuJoCo and report its kinematic checks (:func:`br_sdk.evaluation.playback.kinematic_checks`: joint limits, joint
speed, ground penetration, self-collision); ``--physics`` adds a simulated replay with root assistance
(:func:`br_sdk.evaluation.playback.physics_replay`: how much help the motion needs); ``--video`` renders it
(:func:`br_sdk.evaluation.playback.render_video`).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from br_sdk.core.errors import BrSdkError


def add_playback_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("playback", help="replay a robot motion in MuJoCo: limit, speed, penetration and "
                                        "self-collision checks; --video renders an MP4")
    p.add_argument("motion", type=Path, help="robot motion .npz (br-sdk retarget --out)")
    p.add_argument("--robot", required=True, help="the robot it was made for")
    p.add_argument("--physics", action="store_true",
                   help="also simulate it (joints tracked, root assisted) and report the assistance it needs")
    p.add_argument("--video", type=Path, metavar="FILE.mp4", help="render the motion to this MP4")
    p.add_argument("--video-fps", type=float, default=30.0, help="video frame rate (default 30; ≤ the motion's)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=cmd_playback)


def cmd_playback(args: argparse.Namespace) -> int:
    from br_sdk.core.motion_types import RobotMotion
    from br_sdk.evaluation.playback import check_video_path, kinematic_checks, physics_replay, render_video
    from br_sdk.robots.motion_checks import check_robot
    from br_sdk.robots.registry import resolve_robot

    if args.video is not None:
        check_video_path(args.video)
    if args.video is not None and (args.width < 16 or args.height < 16 or args.video_fps <= 0):
        raise BrSdkError(f"video size {args.width}×{args.height} at {args.video_fps:g} fps", field="--video",
                         fix="--width and --height ≥ 16, --video-fps > 0")
    emb = resolve_robot(args.robot)
    motion = RobotMotion.load(args.motion)
    check_robot(motion, emb)
    if motion.spec_sha256 and motion.spec_sha256 != emb.spec_sha256:
        import warnings

        warnings.warn(f"{args.motion}: made for spec {motion.spec_sha256[:12]} of {emb.name}, the registered one is "
                      f"{emb.spec_sha256[:12]}; retarget it again if the robot changed", stacklevel=1)
    t = time.perf_counter()
    doc = {"motion": str(args.motion), "robot": emb.name} | kinematic_checks(motion, emb)
    if args.physics:
        doc["physics"] = physics_replay(motion, emb)
    if args.video is not None:
        bar = None
        if not args.json and sys.stderr.isatty():
            from tqdm import tqdm

            n = int(motion.num_frames * min(1.0, args.video_fps / motion.fps)) + 1
            bar = tqdm(total=n, unit="frame", file=sys.stderr, desc=f"render {args.video.name}")
        try:
            doc["video"] = str(render_video(motion, emb, args.video, width=args.width, height=args.height,
                                            fps=args.video_fps, progress=bar.update if bar else None))
        finally:
            if bar is not None:
                bar.close()
    doc["seconds"] = round(time.perf_counter() - t, 2)
    if args.json:
        from br_sdk.cli import emit_json

        emit_json(doc)
        return 0
    print(f"{doc['robot']}: {doc['frames']} frames at {doc['fps']:g} fps")
    for key, what in (("limit", "outside the joint limits"), ("speed", "over a joint velocity limit"),
                      ("penetration", "with a geom > 1 cm into the ground"),
                      ("self_collision", "with limbs interpenetrating > 1 cm")):
        n = doc[f"{key}_frames"]
        first = doc[f"{key}_first_frames"]
        more = f" (first: {', '.join(map(str, first[:10]))}{', ...' if n > 10 else ''})" if n else ""
        print(f"frames {what}: {n}{more}")
    if doc["limit_joints"]:
        print(f"  joints: {', '.join(doc['limit_joints'])}")
    if doc["speed_joints"]:
        print(f"  joints: {', '.join(doc['speed_joints'])}")
    if doc["self_collision_pairs"]:
        print(f"  pairs: {'; '.join(doc['self_collision_pairs'])}")
    if "physics" in doc:
        ph = doc["physics"]
        print(f"physics replay: root assistance {100 * ph['assist_force_mean']:.0f} % of the weight on average "
              f"({100 * ph['assist_force_p95']:.0f} % at the 95th percentile), keypoints "
              f"{ph['keypoint_drift_mm']:.0f} mm from the kinematic motion, joints {ph['joint_error_deg']:.1f}° off")
    if "video" in doc:
        print(f"wrote {doc['video']}")
    return 0
