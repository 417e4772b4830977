"""Running a stream end to end (``br-sdk stream``): a motion file replayed frame by frame, a camera (or a video read
as one) through MediaPipe Pose, or the UDP server of :mod:`br_sdk.stream.transport` — :func:`run_stream`.

The file and camera forms share one loop (:func:`_pump`): frames pushed at the source's own rate (``realtime``,
files only: a camera keeps its own) or as fast as they go, each robot frame sent over UDP (``send``), recorded
(``out``, :class:`~br_sdk.stream.transport.MotionRecorder`) and shown (``view``). Push latency is timed by
:class:`PushTimer`, the same timer ``br-sdk bench --stream`` uses (:mod:`br_sdk.stream.bench`): the first
:data:`WARMUP_FRAMES` pushes are not counted (they compile and fill caches).
"""
from __future__ import annotations

import os
import socket
import time
import warnings
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np

from br_sdk.core.errors import BrSdkError, MotionError
from br_sdk.human.loader import VIDEO_EXTENSIONS, load_human_motion
from br_sdk.human.video import DEFAULT_HEIGHT_M, LiveKeypoints, VideoPose, load_video
from br_sdk.retargeting.decoder import load_decoder
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.registry import resolve_robot
from br_sdk.stream import transport as tr
from br_sdk.stream.session import RobotFrame, StreamOptions, StreamSession
from br_sdk.stream.session import open as open_stream

WARMUP_FRAMES = 30
"""Pushes not timed at the start of each session (the first calls compile and fill caches)."""


class PushTimer:
    """Pushes frames into a session and times each: wall clock (ms) and this thread's CPU time (ms).

    ``wall`` / ``cpu`` hold the pushes after the first ``warmup`` that returned a robot frame (on a busy machine the
    wall-clock time includes the waits for a core; the thread's CPU time does not). A stream too short to have any
    such push is summarised by all the pushes that returned a frame (:meth:`percentiles`).
    """

    def __init__(self, warmup: int = WARMUP_FRAMES) -> None:
        self.warmup = int(warmup)
        self.pushes = 0
        self.wall: list[float] = []
        self.cpu: list[float] = []
        self._early: list[float] = []

    def push(self, session: StreamSession, frame: np.ndarray) -> list[RobotFrame]:
        """``session.push(frame)``, timed; returns its robot frames."""
        c0, t0 = time.thread_time(), time.perf_counter()
        out = session.push(frame)
        dt, dc = (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3
        if out:
            if self.pushes >= self.warmup:
                self.wall.append(dt)
                self.cpu.append(dc)
            else:
                self._early.append(dt)
        self.pushes += 1
        return out

    def percentiles(self) -> tuple[float, float]:
        """(p50, p99) wall-clock ms of the timed pushes (0, 0 without a push that returned a frame)."""
        lat = self.wall or self._early or [0.0]
        return float(np.percentile(lat, 50)), float(np.percentile(lat, 99))


class RobotViewer:
    """A passive MuJoCo viewer showing each robot frame; a no-op when not wanted or without a display (a warning
    then)."""

    def __init__(self, emb: Embodiment, want: bool) -> None:
        self.handle = None
        if not want:
            return
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            warnings.warn("no display: the viewer is not shown", stacklevel=2)
            return
        import mujoco  # a display is there: the interactive viewer (not needed otherwise)
        import mujoco.viewer

        self.mujoco = mujoco
        self.model = emb.model
        self.data = mujoco.MjData(emb.model)
        self.handle = mujoco.viewer.launch_passive(emb.model, self.data)

    def show(self, frame: RobotFrame) -> None:
        """Show one robot frame (qpos = root position, root quaternion wxyz, joint angles)."""
        if self.handle is None or not self.handle.is_running():
            return
        self.data.qpos[:3], self.data.qpos[3:7], self.data.qpos[7:] = frame.root_pos, frame.root_quat, frame.dof_pos
        self.mujoco.mj_forward(self.model, self.data)
        self.handle.sync()

    def close(self) -> None:
        if self.handle is not None:
            self.handle.close()


def check_out(out: str | Path | None) -> Path | None:
    """``out`` as a Path after checking it can take a stream's robot motion: a ``.npz`` in an existing folder, no
    journal of an earlier stream beside it (:class:`~br_sdk.stream.transport.MotionRecorder`)."""
    if out is None:
        return None
    p = Path(out)
    if p.suffix.lower() != ".npz":
        raise BrSdkError("the output must be a .npz file", file=p, field="out", fix="name it OUT.npz")
    if p.parent and not p.parent.exists():
        raise BrSdkError("the output directory does not exist", file=p.parent, field="out")
    for journal in [p.with_suffix(".jsonl"), *p.parent.glob(f"{p.stem}.*.jsonl")]:
        if journal.exists():
            raise BrSdkError("a journal of an earlier stream is there", file=journal, field="out",
                             fix="turn it into a motion with br_sdk.stream.transport.load_journal, or delete it")
    return p


class _Sink:
    """Where the robot frames of a file or camera stream go: UDP (``send``), the recorder (``out``) and the viewer;
    no list of frames is kept."""

    def __init__(self, emb: Embodiment, fps: float, send: str | None, out: Path | None,
                 on_frame: Callable[[RobotFrame], None]) -> None:
        self.emb, self.on_frame, self.count = emb, on_frame, 0
        self.dest = tr.parse_udp(send, "send") if send else None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if self.dest else None
        self.recorder = tr.MotionRecorder(out, emb, fps) if out is not None else None

    def add(self, frames: list[RobotFrame], t0: float) -> None:
        """Send, record and show ``frames``, those of a push that started at ``t0`` (perf_counter s)."""
        for fr in frames:
            if self.sock is not None:
                latency_ms = round((time.perf_counter() - t0) * 1e3, 3)
                self.sock.sendto(tr.frame_message(fr, self.emb.name, fr.time, latency_ms), self.dest)
            if self.recorder is not None:
                self.recorder.add(fr)
            self.on_frame(fr)
            self.count += 1

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
        if self.sock is not None:
            self.sock.close()


def _pump(session: StreamSession, frames: Iterable[tuple[int, np.ndarray | None]], sink: _Sink, fps: float,
          realtime: bool) -> tuple[PushTimer, float, list[float]]:
    """The stream loop: each (input index, keypoints [18, 3] m or None = no person) pushed, at ``index / fps`` after
    the start with ``realtime``; the session flushed at the end. Returns (timer, wall seconds, lag of each push
    behind its due time in ms with ``realtime``)."""
    timer, late = PushTimer(), []
    start = time.perf_counter()
    for i, kp in frames:
        if realtime:
            due = start + i / fps
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            late.append(max(0.0, time.perf_counter() - due) * 1e3)
        if kp is None:
            continue
        t0 = time.perf_counter()
        sink.add(timer.push(session, kp), t0)
    sink.add(session.flush(), time.perf_counter())
    return timer, time.perf_counter() - start, late


def _latency(timer: PushTimer) -> dict:
    p50, p99 = timer.percentiles()
    return {"latency_p50_ms": p50, "latency_p99_ms": p99}


def _replay(emb: Embodiment, path: Path, sink_args: dict, *, lookahead: int, realtime: bool, height: float,
            max_frames: int | None, options: StreamOptions, precision: str) -> dict:
    if not path.exists():
        raise BrSdkError("no such file", file=path, field="source", fix="give a .bvh / .npz / video file")
    t_load = time.perf_counter()
    if path.suffix.lower() in VIDEO_EXTENSIONS:
        motion = load_video(path, height=height)
    else:
        motion = load_human_motion(path, max_frames=max_frames)
    load_s = time.perf_counter() - t_load
    session = open_stream(emb, fps=motion.fps, lookahead=lookahead, options=options, precision=precision)
    sink = _Sink(emb, motion.fps, **sink_args)
    try:
        timer, wall, late = _pump(session, enumerate(motion.keypoints), sink, motion.fps, realtime)
    finally:
        sink.close()
    doc = {"robot": emb.name, "input": str(path), "fps": motion.fps, "lookahead": lookahead,
           "realtime": bool(realtime), "frames_in": motion.num_frames, "frames_out": sink.count, **_latency(timer),
           "stream_s": wall, "load_s": load_s, "frames_per_s": motion.num_frames / max(wall, 1e-9)}
    if late:
        doc["schedule_lag_p99_ms"] = float(np.percentile(late, 99))
    if motion.meta.get("format") == "video":
        doc["video"] = {k: motion.meta[k] for k in ("frames", "first_frame", "filled_frames", "scale")}
        doc["video"]["no_person_frames"] = len(motion.meta["no_person_frames"])
    return doc


def _live(emb: Embodiment, source: int | Path, sink_args: dict, *, lookahead: int, realtime: bool, height: float,
          max_frames: int | None, options: StreamOptions, precision: str) -> dict:
    """A camera (or a video file read as one): pose, keypoints and the stream, frame by frame."""
    if isinstance(source, Path) and (not source.exists() or source.suffix.lower() not in VIDEO_EXTENSIONS):
        raise BrSdkError("live reads a video file", file=source, field="source",
                         fix=f"give a video ({', '.join(VIDEO_EXTENSIONS)}) or a camera index")
    vp = VideoPose(source)
    try:
        try:
            live = LiveKeypoints(vp.fps, vp.width, vp.height, height_m=height)
        except MotionError as e:  # named as this function's parameter
            raise MotionError(e.problem, field="height" if e.field == "height_m" else e.field, fix=e.fix) from None
        session = open_stream(emb, fps=vp.fps, lookahead=lookahead, options=options, precision=precision)
        sink = _Sink(emb, vp.fps, **sink_args)
        read = [0]

        def keypoints() -> Iterator[tuple[int, np.ndarray | None]]:
            for i, world, image in vp.landmarks(max_frames):
                read[0] += 1
                yield i, live(world, image)

        try:  # a camera keeps its own rate
            timer, wall, _ = _pump(session, keypoints(), sink, vp.fps, realtime and isinstance(source, Path))
        finally:
            sink.close()
    finally:
        vp.close()
    return {"robot": emb.name, "input": str(source), "fps": vp.fps, "lookahead": lookahead,
            "video_frames": read[0], "no_person_frames": live.no_person, "track_restarts": live.restarts,
            "frames_in": session.frames_in, "frames_out": sink.count, **_latency(timer),
            "frames_per_s": read[0] / max(wall, 1e-9)}


def _serve(emb: Embodiment, listen: str, send: str | None, out: Path | None, on_frame: Callable, *, fps: float,
           lookahead: int, skeleton: str | None, max_frames: int | None, idle_timeout: float | None,
           token: str | None, max_sessions: int | None, session_timeout: float | None, max_gap: float | None,
           options: StreamOptions, precision: str) -> dict:
    token = token if token is not None else os.environ.get(tr.TOKEN_ENV) or None
    if token is not None and not token:
        raise BrSdkError("the token is empty", field="token", fix="give a non-empty secret, or leave it out")
    limits = {"max_sessions": tr.MAX_SESSIONS if max_sessions is None else max_sessions,
              "session_timeout": tr.SESSION_TIMEOUT_S if session_timeout is None else session_timeout,
              "max_gap_s": tr.MAX_GAP_S if max_gap is None else max_gap}
    if limits["max_sessions"] < 1:
        raise BrSdkError(f"at least 1 stream, got {limits['max_sessions']}", field="max_sessions")
    if not limits["session_timeout"] > 0:
        raise BrSdkError(f"must be > 0 s, got {limits['session_timeout']}", field="session_timeout")
    if not limits["max_gap_s"] >= 0:
        raise BrSdkError(f"must be ≥ 0 s, got {limits['max_gap_s']}", field="max_gap")
    decoder = load_decoder(emb.name, emb, precision=precision)

    def new_session() -> StreamSession:
        return StreamSession(decoder, fps, lookahead, skeleton=skeleton, options=options)

    stats = tr.serve(new_session, listen, send, max_frames=max_frames, idle_timeout=idle_timeout,
                     on_frame=on_frame, token=token, out=out, **limits)
    return {"robot": emb.name, "listen": listen, "send": send, "lookahead": lookahead, "fps": fps, **limits,
            "token": token is not None, **stats.summary()}


def run_stream(robot: Embodiment | str, source: str | Path | None = None, *, listen: str | None = None,
               camera: int | None = None, live: bool = False, send: str | None = None, lookahead: int = 4,
               fps: float = 30.0, skeleton: str | None = None, realtime: bool = False,
               height: float = DEFAULT_HEIGHT_M, options: StreamOptions | None = None, out: str | Path | None = None,
               view: bool = False, on_frame: Callable[[RobotFrame], None] | None = None,
               max_frames: int | None = None, idle_timeout: float | None = None, token: str | None = None,
               max_sessions: int | None = None, session_timeout: float | None = None, max_gap: float | None = None,
               precision: str = "auto") -> dict:
    """Stream one source through :class:`~br_sdk.stream.session.StreamSession` to the end and summarise it.

    Exactly one of ``source`` (a motion file: ``.bvh``, ``.npz`` or a video, loaded whole; with ``live`` a video
    read frame by frame as a camera would be), ``camera`` (a camera index: MediaPipe Pose frame by frame, frames
    without a person skipped and counted) or ``listen`` (``udp://HOST:PORT``: :func:`br_sdk.stream.transport.serve`).

    Args:
        robot: robot name or Embodiment (its installed or shipped decoder runs).
        send: ``udp://HOST:PORT`` the robot frames go to (the server's default: back to each sender; a file or a
            camera: not sent).
        lookahead: input frames of delay (≥ 0).
        fps: ``listen`` only: the incoming frames' rate (a file or a camera has its own).
        skeleton: ``listen`` only: frames carry ``joints`` of this skeleton.
        realtime: a file (or a video with ``live``): push at its own rate (``index / fps`` s after the start), else as
            fast as it goes.
        height: a video's person's height (m).
        options: :class:`~br_sdk.stream.session.StreamOptions`.
        out: ``OUT.npz``: the robot motion recorded (:func:`check_out`; the server: stream n > 0 in ``OUT.n.npz``).
        view: show the robot in a MuJoCo viewer (when a display exists); ``on_frame``: also called per robot frame.
        max_frames: ``listen``: stop after this many human frames; a file: the most frames it may hold; a camera:
            the most frames read.
        idle_timeout, token, max_sessions, session_timeout, max_gap: ``listen`` only (:func:`~br_sdk.stream.transport
            .serve`; ``token`` None = ``$BR_SDK_STREAM_TOKEN`` when set; the limits None = the transport's defaults,
            ``max_gap`` in seconds).
        precision: of the decoder's networks.

    Returns:
        JSON-ready summary: robot, input (or listen/send), fps, lookahead, frames_in, frames_out, push latency
        ``latency_p50_ms`` / ``latency_p99_ms`` (:class:`PushTimer`), the form's own counts, and with ``out`` the
        written ``out`` (None without a robot frame).
    """
    if sum(x is not None for x in (source, listen, camera)) != 1:
        raise BrSdkError("give a motion file, a camera or a UDP address to listen on (one of them)", field="source",
                         fix="source=FILE, camera=N or listen='udp://HOST:PORT' (br-sdk stream FILE, --camera N or "
                             "--listen udp://…)")
    if lookahead < 0:
        raise BrSdkError(f"lookahead must be ≥ 0, got {lookahead}", field="lookahead")
    out_path = check_out(out)
    if send is not None:
        tr.parse_udp(send, "send")  # before the robot and its decoder load
    emb = resolve_robot(robot)
    options = options or StreamOptions()
    viewer = RobotViewer(emb, view)

    def show(frame: RobotFrame) -> None:
        viewer.show(frame)
        if on_frame is not None:
            on_frame(frame)

    try:
        if listen is not None:
            doc = _serve(emb, listen, send, out_path, show, fps=fps, lookahead=lookahead, skeleton=skeleton,
                         max_frames=max_frames, idle_timeout=idle_timeout, token=token, max_sessions=max_sessions,
                         session_timeout=session_timeout, max_gap=max_gap, options=options, precision=precision)
        else:
            sink_args = {"send": send, "out": out_path, "on_frame": show}
            common = {"lookahead": lookahead, "realtime": realtime, "height": height, "max_frames": max_frames,
                      "options": options, "precision": precision}
            if camera is not None or live:
                doc = _live(emb, camera if camera is not None else Path(source), sink_args, **common)
            else:
                doc = _replay(emb, Path(source), sink_args, **common)
    finally:
        viewer.close()
    if out_path is not None:
        doc["out"] = str(out_path) if out_path.exists() else None  # no file without a robot frame
    return doc
