"""``br-sdk stream``: streaming retargeting (:mod:`br_sdk.stream`).

- ``stream --robot NAME --listen udp://HOST:PORT [--send udp://HOST:PORT]``: a UDP server, one JSON message per
  frame in and out (format in :mod:`br_sdk.stream.transport`); bad messages get an error reply and the stream goes
  on; one stream per sender (``--max-sessions``, ``--session-timeout``), index jumps up to ``--max-gap`` seconds,
  an optional shared ``--token`` (or ``$BR_SDK_STREAM_TOKEN``). Stops after ``--max-frames``, ``--idle-timeout``
  seconds without a message, or Ctrl-C.
- ``stream FILE --robot NAME [--realtime] [--send udp://…] [--out ROBOT.npz]``: a motion file (``.bvh``, ``.npz``,
  or a video, through :func:`br_sdk.human.video.load_video` with ``--height``) pushed frame by frame, at its own rate
  with ``--realtime``, else as fast as it goes.
- ``stream --camera N --robot NAME`` (or ``stream VIDEO --live``): MediaPipe Pose frame by frame
  (:class:`br_sdk.human.video.LiveKeypoints`), frames without a person skipped and counted.
- ``--lookahead L`` (input frames, default 4), ``--view``: a MuJoCo viewer of the robot when a display exists,
  ``--json``: one summary document (frames, push latency p50/p99 in ms of the pushes that returned a frame, without
  the first 30: br_sdk.stream.runner.PushTimer, ...).
"""
from __future__ import annotations

import argparse

from br_sdk.cli import add_robot_option


def add_stream_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("stream", help="streaming retargeting: a UDP server, or a file replayed frame by frame")
    p.add_argument("input", nargs="?", default=None,
                   help="human motion file (.bvh, .npz, .mp4 …) to stream; omit it with --listen")
    add_robot_option(p)
    p.add_argument("--listen", default=None, metavar="udp://HOST:PORT", help="receive human frames here (JSON)")
    p.add_argument("--send", default=None, metavar="udp://HOST:PORT",
                   help="send robot frames here (default: back to the sender; with a file: not sent)")
    p.add_argument("--lookahead", type=int, default=4, metavar="L",
                   help="input frames of delay (default 4; 0 = none; 7 model frames give offline accuracy)")
    p.add_argument("--fps", type=float, default=30.0, help="--listen: frame rate of the incoming frames (default 30)")
    p.add_argument("--skeleton", default=None, help="--listen: frames carry 'joints' of this skeleton (smpl24, …)")
    p.add_argument("--realtime", action="store_true", help="FILE: push frames at the file's own rate")
    p.add_argument("--camera", type=int, default=None, metavar="N",
                   help="stream from camera N (MediaPipe Pose frame by frame, br_sdk.human.video.LiveKeypoints)")
    p.add_argument("--live", action="store_true",
                   help="VIDEO file: read it frame by frame as a camera would be (causal), not the whole clip first")
    p.add_argument("--height", type=float, default=1.70, help="video: the person's height in metres (default 1.70)")
    p.add_argument("--ground", action="store_true", help="causal root-height correction from foot contacts")
    p.add_argument("--clearance", action="store_true",
                   help="each robot frame with its limbs apart and every geom above the floor (docs/clearance.md)")
    p.add_argument("--out", default=None,
                   help="also save the robot motion (.npz, docs/design.md §7; OUT.jsonl holds the frames sent until "
                        "the end; --listen: stream n > 0 in OUT.n.npz)")
    p.add_argument("--view", action="store_true", help="show the robot in a MuJoCo viewer (needs a display)")
    p.add_argument("--max-frames", type=int, default=None,
                   help="--listen: stop after this many human frames; FILE: the most frames it may hold or be "
                        "resampled to (default 216000: 2 h at 30 fps)")
    p.add_argument("--idle-timeout", type=float, default=None, metavar="S",
                   help="--listen: stop after S seconds without a message")
    # defaults: br_sdk.stream.transport (imported by the handler only, so that --help stays fast)
    p.add_argument("--token", default=None,
                   help="--listen: a shared secret every message must carry in 'token' (default: "
                        "$BR_SDK_STREAM_TOKEN when set, else none)")
    p.add_argument("--max-sessions", type=int, default=None, metavar="N",
                   help="--listen: streams (one per sender address and stream id) kept at once (default 8)")
    p.add_argument("--session-timeout", type=float, default=None, metavar="S",
                   help="--listen: end a stream after S seconds without a message (default 10)")
    p.add_argument("--max-gap", type=float, default=None, metavar="S",
                   help="--listen: the largest index jump, in seconds of frames (default 1); a larger one is refused")
    p.add_argument("--precision", choices=("auto", "float32", "bfloat16"), default="auto",
                   help="of the decoder's networks")
    p.add_argument("--json", action="store_true", help="print one JSON summary document on stdout")
    p.set_defaults(func=cmd_stream, flags=STREAM_FLAGS)


STREAM_FLAGS = {"source": "INPUT", "listen": "--listen", "send": "--send", "lookahead": "--lookahead",
                "out": "--out", "height": "--height", "token": "--token", "max_sessions": "--max-sessions",
                "session_timeout": "--session-timeout", "max_gap": "--max-gap"}
"""Parameters of :func:`br_sdk.stream.runner.run_stream` → the flags of ``br-sdk stream`` (for its error lines)."""


def cmd_stream(args: argparse.Namespace) -> int:
    """Handler of ``br-sdk stream``: :func:`br_sdk.stream.runner.run_stream`, then its summary."""
    from br_sdk.cli import emit_json
    from br_sdk.stream import StreamOptions
    from br_sdk.stream.runner import run_stream

    doc = run_stream(args.robot, args.input, listen=args.listen, camera=args.camera, live=args.live, send=args.send,
                     lookahead=args.lookahead, fps=args.fps, skeleton=args.skeleton, realtime=args.realtime,
                     height=args.height, options=StreamOptions(ground=args.ground, clearance=args.clearance),
                     out=args.out, view=args.view, max_frames=args.max_frames, idle_timeout=args.idle_timeout,
                     token=args.token, max_sessions=args.max_sessions, session_timeout=args.session_timeout,
                     max_gap=args.max_gap, precision=args.precision)
    if args.json:
        emit_json(doc)
    else:
        print(f"{doc['robot']}: {doc['frames_out']} robot frames (lookahead {args.lookahead}), latency p50 "
              f"{doc['latency_p50_ms']:.2f} ms, p99 {doc['latency_p99_ms']:.2f} ms"
              + (f" → {doc['out']}" if doc.get("out") else ""))
    return 0
