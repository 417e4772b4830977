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
  ``--json``: one summary document (frames, push latency p50/p99 in ms — without the first 30 pushes of a file
  longer than 60 frames —, ...).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from br_sdk.core.errors import BrSdkError


def add_stream_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("stream", help="streaming retargeting: a UDP server, or a file replayed frame by frame")
    p.add_argument("input", nargs="?", default=None,
                   help="human motion file (.bvh, .npz, .mp4 …) to stream; omit it with --listen")
    p.add_argument("--robot", required=True, help="robot name (br-sdk list)")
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
    p.set_defaults(func=cmd_stream)


class _Viewer:
    """A passive MuJoCo viewer that shows each robot frame (a no-op without a display)."""

    def __init__(self, emb: object, want: bool) -> None:
        self.handle = None
        if not want:
            return
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            print("warning: no display, --view ignored", file=sys.stderr)
            return
        import mujoco
        import mujoco.viewer

        self.mujoco = mujoco
        self.data = mujoco.MjData(emb.model)
        self.model = emb.model
        self.handle = mujoco.viewer.launch_passive(emb.model, self.data)

    def show(self, frame: object) -> None:
        if self.handle is None or not self.handle.is_running():
            return
        self.data.qpos[:3], self.data.qpos[3:7], self.data.qpos[7:] = frame.root_pos, frame.root_quat, frame.dof_pos
        self.mujoco.mj_forward(self.model, self.data)
        self.handle.sync()

    def close(self) -> None:
        if self.handle is not None:
            self.handle.close()


def _check_out(out: str | None) -> Path | None:
    if out is None:
        return None
    p = Path(out)
    if p.suffix.lower() != ".npz":
        raise BrSdkError("the output must be a .npz file", file=p, field="--out", fix="name it OUT.npz")
    if p.parent and not p.parent.exists():
        raise BrSdkError("the output directory does not exist", file=p.parent, field="--out")
    for journal in [p.with_suffix(".jsonl"), *p.parent.glob(f"{p.stem}.*.jsonl")]:
        if journal.exists():
            raise BrSdkError("a journal of an earlier stream is there", file=journal, field="--out",
                             fix="turn it into a motion with br_sdk.stream.transport.load_journal, or delete it")
    return p


def cmd_stream(args: argparse.Namespace) -> int:
    """Handler of ``br-sdk stream``."""
    from br_sdk.cli import emit_json
    from br_sdk.robots.registry import resolve_robot
    from br_sdk.stream import StreamOptions
    from br_sdk.stream import open as open_stream

    if sum(x is not None for x in (args.input, args.listen, args.camera)) != 1:
        raise BrSdkError("give a motion FILE, --camera N or --listen udp://HOST:PORT (one of them)", field="INPUT",
                         fix="br-sdk stream FILE --robot NAME, or br-sdk stream --robot NAME --listen udp://…")
    if args.lookahead < 0:
        raise BrSdkError(f"--lookahead must be ≥ 0, got {args.lookahead}", field="--lookahead")
    out = _check_out(args.out)
    emb = resolve_robot(args.robot)
    options = StreamOptions(ground=args.ground, clearance=args.clearance)
    viewer = _Viewer(emb, args.view)
    try:
        if args.listen is not None:
            doc = _serve(args, emb, options, out, viewer)
        elif args.camera is not None or args.live:
            doc = _live(args, emb, options, out, viewer, open_stream)
        else:
            doc = _replay(args, emb, options, out, viewer, open_stream)
    finally:
        viewer.close()
    if out is not None:
        doc["out"] = str(out) if out.exists() else None  # no file without a robot frame
    if args.json:
        emit_json(doc)
    else:
        print(f"{emb.name}: {doc['frames_out']} robot frames (lookahead {args.lookahead}), latency p50 "
              f"{doc['latency_p50_ms']:.2f} ms, p99 {doc['latency_p99_ms']:.2f} ms"
              + (f" → {out}" if out else ""))
    return 0


class _Output:
    """Where the robot frames of a file or camera stream go: the viewer, and with ``--out`` a
    :class:`br_sdk.stream.transport.MotionRecorder` (no list of frames is kept)."""

    def __init__(self, out: Path | None, emb: object, fps: float, viewer: _Viewer) -> None:
        from br_sdk.stream.transport import MotionRecorder

        self.viewer, self.count = viewer, 0
        self.recorder = MotionRecorder(out, emb, fps) if out is not None else None

    def add(self, frame: object) -> None:
        if self.recorder is not None:
            self.recorder.add(frame)
        self.viewer.show(frame)
        self.count += 1

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()


def _serve(args: argparse.Namespace, emb: object, options: object, out: Path | None, viewer: _Viewer) -> dict:
    from br_sdk.retargeting.decoder import load_decoder
    from br_sdk.stream import StreamSession
    from br_sdk.stream import transport as tr

    token = args.token if args.token is not None else os.environ.get(tr.TOKEN_ENV) or None
    if token is not None and not token:
        raise BrSdkError("the token is empty", field="--token", fix="give a non-empty secret, or leave it out")
    limits = {"max_sessions": tr.MAX_SESSIONS if args.max_sessions is None else args.max_sessions,
              "session_timeout": tr.SESSION_TIMEOUT_S if args.session_timeout is None else args.session_timeout,
              "max_gap_s": tr.MAX_GAP_S if args.max_gap is None else args.max_gap}
    if limits["max_sessions"] < 1 or not limits["session_timeout"] > 0 or not limits["max_gap_s"] >= 0:
        raise BrSdkError(f"out of range: {limits}", field="--max-sessions/--session-timeout/--max-gap",
                         fix="--max-sessions ≥ 1, --session-timeout > 0, --max-gap ≥ 0")
    decoder = load_decoder(emb.name, emb, precision=args.precision)

    def new_session() -> StreamSession:
        return StreamSession(decoder, args.fps, args.lookahead, skeleton=args.skeleton, options=options)

    stats = tr.serve(new_session, args.listen, args.send, max_frames=args.max_frames, idle_timeout=args.idle_timeout,
                     on_frame=viewer.show, token=token, out=out, **limits)
    return {"robot": emb.name, "listen": args.listen, "send": args.send, "lookahead": args.lookahead,
            "fps": args.fps, **limits, "token": token is not None, **stats.summary()}


def _replay(args: argparse.Namespace, emb: object, options: object, out_path: Path | None, viewer: _Viewer,
            open_stream: object) -> dict:
    import socket

    import numpy as np

    from br_sdk.human.loader import VIDEO_EXTENSIONS, load_human_motion
    from br_sdk.human.video import load_video
    from br_sdk.stream.transport import frame_message, parse_udp

    path = Path(args.input)
    if not path.exists():
        raise BrSdkError("no such file", file=path, field="INPUT", fix="give a .bvh / .npz / video file")
    t_load = time.perf_counter()
    if path.suffix.lower() in VIDEO_EXTENSIONS:
        motion = load_video(path, height=args.height)
    else:
        motion = load_human_motion(path, max_frames=args.max_frames)
    load_s = time.perf_counter() - t_load
    session = open_stream(emb, fps=motion.fps, lookahead=args.lookahead, options=options, precision=args.precision)
    sock = dest = None
    if args.send:
        dest = parse_udp(args.send, "--send")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    latency, late = [], []
    output = _Output(out_path, emb, motion.fps, viewer)
    start = time.perf_counter()

    def emit(out: list, t0: float) -> None:
        for fr in out:
            if sock is not None:
                sock.sendto(frame_message(fr, emb.name, fr.time, round((time.perf_counter() - t0) * 1e3, 3)), dest)
            output.add(fr)

    for i, kp in enumerate(motion.keypoints):
        if args.realtime:
            due = start + i / motion.fps
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            late.append(max(0.0, time.perf_counter() - due) * 1e3)
        t0 = time.perf_counter()
        out = session.push(kp)
        latency.append((time.perf_counter() - t0) * 1e3)
        emit(out, t0)
    emit(session.flush(), time.perf_counter())
    wall = time.perf_counter() - start
    output.close()
    if sock is not None:
        sock.close()
    lat = np.asarray(latency[30:] if len(latency) > 60 else latency)  # warm: the first calls compile and fill caches
    doc = {"robot": emb.name, "input": str(path), "fps": motion.fps, "lookahead": args.lookahead,
           "realtime": bool(args.realtime), "frames_in": motion.num_frames, "frames_out": output.count,
           "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99)),
           "stream_s": wall, "load_s": load_s, "frames_per_s": motion.num_frames / max(wall, 1e-9)}
    if late:
        doc["schedule_lag_p99_ms"] = float(np.percentile(late, 99))
    if motion.meta.get("format") == "video":
        doc["video"] = {k: motion.meta[k] for k in ("frames", "first_frame", "filled_frames", "scale")}
        doc["video"]["no_person_frames"] = len(motion.meta["no_person_frames"])
    return doc


def _live(args: argparse.Namespace, emb: object, options: object, out_path: Path | None, viewer: _Viewer,
          open_stream: object) -> dict:
    """A camera (or a video file read as one): pose, keypoints and the stream, frame by frame."""
    import numpy as np

    from br_sdk.human.loader import VIDEO_EXTENSIONS
    from br_sdk.human.video import LiveKeypoints, VideoPose

    source: int | Path = args.camera if args.camera is not None else Path(args.input)
    if isinstance(source, Path) and (not source.exists() or source.suffix.lower() not in VIDEO_EXTENSIONS):
        raise BrSdkError("--live reads a video file", file=source, field="INPUT",
                         fix=f"give a video ({', '.join(VIDEO_EXTENSIONS)}) or --camera N")
    vp = VideoPose(source)
    live = LiveKeypoints(vp.fps, vp.width, vp.height, height_m=args.height)
    session = open_stream(emb, fps=vp.fps, lookahead=args.lookahead, options=options, precision=args.precision)
    latency, n = [], 0
    output = _Output(out_path, emb, vp.fps, viewer)
    start = time.perf_counter()
    try:
        for i, world, image in vp.landmarks(args.max_frames):
            n += 1
            if args.realtime and isinstance(source, Path):
                wait = start + i / vp.fps - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
            kp = live(world, image)
            if kp is None:
                continue
            t0 = time.perf_counter()
            out = session.push(kp)
            latency.append((time.perf_counter() - t0) * 1e3)
            for fr in out:
                output.add(fr)
    finally:
        vp.close()
    for fr in session.flush():
        output.add(fr)
    output.close()
    wall = time.perf_counter() - start
    lat = np.asarray((latency[30:] if len(latency) > 60 else latency) or [0.0])
    doc = {"robot": emb.name, "input": str(source), "fps": vp.fps, "lookahead": args.lookahead,
           "video_frames": n, "no_person_frames": live.no_person, "track_restarts": live.restarts,
           "frames_in": session.frames_in, "frames_out": output.count,
           "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99)),
           "frames_per_s": n / max(wall, 1e-9)}
    return doc
