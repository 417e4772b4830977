"""``br-sdk playback MOTION --robot NAME [--physics] [--video FILE.mp4] [--json]`` (docs/design.md §6): replay a robot
motion ``.npz`` in MuJoCo and report its kinematic checks (:func:`br_sdk.evaluation.playback.kinematic_checks`: joint
limits, joint speed, ground penetration, self-collision); ``--physics`` adds the dynamic-feasibility verdict and the
closed-loop execution in MuJoCo (:func:`br_sdk.evaluation.playback.physics_check`; ``docs/physics.md``); ``--video``
renders it (:func:`br_sdk.evaluation.playback.render_video`: with ``--physics``, the simulated robot and the motion
as a ghost).

``--json`` prints one document: the kinematic checks' keys and, with ``--physics``, ``feasible`` (bool),
``feasibility`` (``residual_force_p95`` as a fraction of m·g, ``torque_ratio_p95``, ... :meth:`FeasibilityReport.summary
<br_sdk.physics.feasibility.FeasibilityReport.summary>`), ``exec_success``, ``exec_frames``, ``exec_mampjpe_mm``,
``failure`` (null or ``{"reason", "frame", ...}``) and ``exec`` (the tracker's summary).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from br_sdk.cli import add_json_option, add_motion_argument


def add_playback_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("playback", help="replay a robot motion in MuJoCo: limit, speed, penetration and "
                                        "self-collision checks; --video renders an MP4")
    add_motion_argument(p)
    p.add_argument("--robot", required=True, help="the robot it was made for")
    p.add_argument("--physics", action="store_true",
                   help="also judge it physically: dynamic feasibility (contact forces, torques) and closed-loop "
                        "execution in MuJoCo with no help at the root")
    p.add_argument("--mu", type=float, default=0.8, help="--physics: sole-floor friction coefficient (default 0.8)")
    p.add_argument("--no-exec", action="store_true", help="--physics: the feasibility verdict only (no simulation)")
    p.add_argument("--video", type=Path, metavar="FILE.mp4", help="render the motion to this MP4")
    p.add_argument("--video-fps", type=float, default=30.0, help="video frame rate (default 30; ≤ the motion's)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    add_json_option(p)
    p.set_defaults(func=cmd_playback, flags={"path": "--video", "video": "--video", "mu": "--mu"})


def cmd_playback(args: argparse.Namespace) -> int:
    from br_sdk.cli import emit_json, progress_bar
    from br_sdk.evaluation.playback import playback

    doc = playback(args.motion, args.robot, physics=args.physics, mu=args.mu, execute=not args.no_exec,
                   video=args.video, width=args.width, height=args.height, video_fps=args.video_fps,
                   progress=lambda total, label: progress_bar(total, label, show=not args.json))
    if args.json:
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
    if "feasibility" in doc:
        _print_physics(doc)
    if "video" in doc:
        print(f"wrote {doc['video']}")
    return 0


def _print_physics(doc: dict) -> None:
    f = doc["feasibility"]

    def num(x: float | None, fmt: str) -> str:
        return "n/a" if x is None else format(x, fmt)

    print(f"feasibility: {'feasible' if doc['feasible'] else 'NOT feasible'}"
          + ("" if doc["feasible"] else f" ({'; '.join(f['reasons'])})"))
    print(f"  residual force  p50 {num(f['residual_force_p50'], '.3f')}  p95 {num(f['residual_force_p95'], '.3f')}  "
          f"max {num(f['residual_force_max'], '.2f')} × m·g")
    print(f"  residual moment p50 {num(f['residual_moment_p50'], '.3f')}  p95 {num(f['residual_moment_p95'], '.3f')}  "
          f"max {num(f['residual_moment_max'], '.2f')} × m·g·L")
    worst = f["worst_joints"][0] if f["worst_joints"] else None
    print(f"  torque / limit  p50 {num(f['torque_ratio_p50'], '.2f')}  p95 {num(f['torque_ratio_p95'], '.2f')}  "
          f"max {num(f['torque_ratio_max'], '.2f')}" + (f"  (worst: {worst['joint']})" if worst else ""))
    print(f"  friction use p95 {num(f['friction_use_p95'], '.2f')}, CoP margin p5 "
          f"{num(f['cop_margin_mm_p5'], '.0f')} mm, sliding stance frames {f['sliding_frames']}, "
          f"frames without contact {f['no_contact_frames']}")
    print(f"  bad frames {f['bad_frames']} of {f['frames']}, longest run {f['longest_bad_run_frames']} from frame "
          f"{f['longest_bad_run_start']}")
    if doc.get("exec_success") is None:
        print("execution: skipped (--no-exec)")
        return
    ex = doc.get("exec") or {}
    rtf = ex.get("realtime_factor")
    line = (f"execution: {'executed to the end' if doc['exec_success'] else 'FAILED'}, {doc['exec_frames']} frames, "
            f"Exec MAMPJPE {num(doc['exec_mampjpe_mm'], '.1f')} mm" + (f", {rtf:.2f}× real time" if rtf else ""))
    if doc["failure"]:
        line += f"; {doc['failure']['reason']} at frame {doc['failure']['frame']}"
    print(line)
