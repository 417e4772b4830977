"""``br-sdk stream``: streaming retargeting (:mod:`br_sdk.stream`).

- ``stream --robot NAME --listen udp://HOST:PORT [--send udp://HOST:PORT]``: a UDP server, one JSON message per
  frame in and out (format in :mod:`br_sdk.stream.transport`); bad messages get an error reply and the stream goes
  on. Stops after ``--max-frames``, ``--idle-timeout`` seconds without a message, or Ctrl-C.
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
    p.add_argument("--out", default=None, help="also save the robot motion (.npz, docs/design.md §7)")
    p.add_argument("--view", action="store_true", help="show the robot in a MuJoCo viewer (needs a display)")
    p.add_argument("--max-frames", type=int, default=None,
                   help="--listen: stop after this many human frames; FILE: the most frames it may hold or be "
                        "resampled to (default 216000: 2 h at 30 fps)")
    p.add_argument("--idle-timeout", type=float, default=None, metavar="S",
                   help="--listen: stop after S seconds without a message")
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
    return p


def cmd_stream(args: argparse.Namespace) -> int:
    """Handler of ``br-sdk stream``."""
    from br_sdk.cli import emit_json
    from br_sdk.robots.registry import resolve_robot
    from br_sdk.stream import StreamOptions, frames_to_motion
    from br_sdk.stream import open as open_stream

    if sum(x is not None for x in (args.input, args.listen, args.camera)) != 1:
        raise BrSdkError("give a motion FILE, --camera N or --listen udp://HOST:PORT (one of them)", field="INPUT",
                         fix="br-sdk stream FILE --robot NAME, or br-sdk stream --robot NAME --listen udp://…")
    if args.lookahead < 0:
        raise BrSdkError(f"--lookahead must be ≥ 0, got {args.lookahead}", field="--lookahead")
    out = _check_out(args.out)
    emb = resolve_robot(args.robot)
    options = StreamOptions(ground=args.ground, clearance=args.clearance)
    frames: list = []
    viewer = _Viewer(emb, args.view)
    try:
        if args.listen is not None:
            doc = _serve(args, emb, options, frames, viewer)
            fps = args.fps
        elif args.camera is not None or args.live:
            doc, fps = _live(args, emb, options, frames, viewer, open_stream)
        else:
            doc, fps = _replay(args, emb, options, frames, viewer, open_stream)
    finally:
        viewer.close()
    if out is not None:
        frames_to_motion(frames, emb, fps).save(out)
        doc["out"] = str(out)
    if args.json:
        emit_json(doc)
    else:
        print(f"{emb.name}: {doc['frames_out']} robot frames (lookahead {args.lookahead}), latency p50 "
              f"{doc['latency_p50_ms']:.2f} ms, p99 {doc['latency_p99_ms']:.2f} ms"
              + (f" → {out}" if out else ""))
    return 0


def _serve(args: argparse.Namespace, emb: object, options: object, frames: list, viewer: _Viewer) -> dict:
    from br_sdk.retargeting.decoder import load_decoder
    from br_sdk.stream import StreamSession
    from br_sdk.stream.transport import serve

    decoder = load_decoder(emb.name, emb, precision=args.precision)

    def new_session() -> StreamSession:
        return StreamSession(decoder, args.fps, args.lookahead, skeleton=args.skeleton, options=options)

    new_session()  # check the settings before listening

    def keep(fr: object) -> None:
        frames.append(fr)
        viewer.show(fr)

    stats = serve(new_session, args.listen, args.send, max_frames=args.max_frames, idle_timeout=args.idle_timeout,
                  on_frame=keep)
    return {"robot": emb.name, "listen": args.listen, "send": args.send, "lookahead": args.lookahead,
            "fps": args.fps, **stats.summary()}


def _replay(args: argparse.Namespace, emb: object, options: object, frames: list, viewer: _Viewer,
            open_stream: object) -> tuple[dict, float]:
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
    start = time.perf_counter()

    def emit(out: list, t0: float) -> None:
        for fr in out:
            if sock is not None:
                sock.sendto(frame_message(fr, emb.name, fr.time, round((time.perf_counter() - t0) * 1e3, 3)), dest)
            frames.append(fr)
            viewer.show(fr)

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
    if sock is not None:
        sock.close()
    lat = np.asarray(latency[30:] if len(latency) > 60 else latency)  # warm: the first calls compile and fill caches
    doc = {"robot": emb.name, "input": str(path), "fps": motion.fps, "lookahead": args.lookahead,
           "realtime": bool(args.realtime), "frames_in": motion.num_frames, "frames_out": len(frames),
           "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99)),
           "stream_s": wall, "load_s": load_s, "frames_per_s": motion.num_frames / max(wall, 1e-9)}
    if late:
        doc["schedule_lag_p99_ms"] = float(np.percentile(late, 99))
    if motion.meta.get("format") == "video":
        doc["video"] = {k: motion.meta[k] for k in ("frames", "first_frame", "filled_frames", "scale")}
        doc["video"]["no_person_frames"] = len(motion.meta["no_person_frames"])
    return doc, motion.fps


def _live(args: argparse.Namespace, emb: object, options: object, frames: list, viewer: _Viewer,
          open_stream: object) -> tuple[dict, float]:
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
                frames.append(fr)
                viewer.show(fr)
    finally:
        vp.close()
    frames.extend(session.flush())
    wall = time.perf_counter() - start
    lat = np.asarray((latency[30:] if len(latency) > 60 else latency) or [0.0])
    doc = {"robot": emb.name, "input": str(source), "fps": vp.fps, "lookahead": args.lookahead,
           "video_frames": n, "no_person_frames": live.no_person, "track_restarts": live.restarts,
           "frames_in": session.frames_in, "frames_out": len(frames),
           "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99)),
           "frames_per_s": n / max(wall, 1e-9)}
    return doc, vp.fps
