"""A UDP transport for :mod:`br_sdk.stream`: one JSON message per datagram, one frame per message.

Human frame, client → server (``--listen udp://HOST:PORT``)::

    {"index": 17, "time": 0.5667, "keypoints": [[x, y, z], ... 18 rows]}     # metres, Z-up, docs/design.md §2 order
    {"index": 17, "time": 0.5667, "joints": [[x, y, z], ...]}               # with the server's --skeleton

``index`` counts frames from 0 (a frame whose index is lower than the next expected one is refused as late; a jump
forward holds the last frame for each missing index and is counted in ``held_frames``); ``time`` is the sender's
timestamp in seconds (any clock), echoed back. ``{"type": "end"}`` ends the stream: the frames still held back
are sent, and the next frame starts a new session at index 0.

Robot frame, server → ``--send udp://HOST:PORT`` (else back to the sender of the human frame)::

    {"type": "robot_frame", "robot": "unitree_g1", "index": 13, "time": 0.4333, "input_time": 0.4333,
     "root_pos": [x, y, z], "root_quat": [w, x, y, z], "dof_pos": [...], "latency_ms": 2.1}

``index`` is the human frame it belongs to (``lookahead`` frames before the newest), ``time`` = ``index / fps``,
``input_time`` the ``time`` the client sent with that frame, ``latency_ms`` the server's time from receiving the
newest frame to sending this one. A message the server cannot use gets
``{"type": "error", "index": 17 | null, "error": "one line"}`` back to its sender, and the session continues.
``{"type": "hello"}`` is answered (to the sender) with ``{"type": "hello", "robot", "fps", "lookahead",
"joint_names"}``.
"""
from __future__ import annotations

import json
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from urllib.parse import urlparse

import numpy as np

from br_sdk.core.errors import BrSdkError
from br_sdk.stream.session import RobotFrame, StreamError, StreamSession

MAX_DATAGRAM = 65507
"""Bytes: the largest UDP payload over IPv4."""


def parse_udp(url: str, field_name: str = "--listen") -> tuple[str, int]:
    """``udp://HOST:PORT`` → (host, port)."""
    u = urlparse(url)
    if u.scheme != "udp" or not u.hostname or u.port is None:
        raise BrSdkError(f"not a UDP address: {url!r}", field=field_name, fix="write udp://HOST:PORT, e.g. "
                         "udp://127.0.0.1:9870")
    return u.hostname, int(u.port)


def frame_message(frame: RobotFrame, robot: str, input_time: float | None = None,
                  latency_ms: float | None = None) -> bytes:
    """A robot frame as one JSON datagram (module docstring)."""
    doc = {"type": "robot_frame", "robot": robot, **frame.to_dict(), "input_time": input_time,
           "latency_ms": latency_ms}
    return json.dumps(doc, separators=(",", ":")).encode()


def human_message(index: int, keypoints: np.ndarray, t: float | None = None, key: str = "keypoints") -> bytes:
    """A human frame as one JSON datagram (module docstring); ``key="joints"`` for source joints."""
    doc = {"index": int(index), "time": float(index if t is None else t),
           key: np.asarray(keypoints, np.float64).round(6).tolist()}
    return json.dumps(doc, separators=(",", ":")).encode()


@dataclass
class ServerStats:
    """What :func:`serve` did: message counts and the per-frame processing time (push → sent, ms)."""

    received: int = 0
    frames_in: int = 0
    frames_out: int = 0
    errors: int = 0
    held_frames: int = 0
    streams: int = 0
    latency_ms: list[float] = field(default_factory=list)

    def summary(self) -> dict:
        lat = np.asarray(self.latency_ms) if self.latency_ms else np.zeros(1)
        return {"received": self.received, "frames_in": self.frames_in, "frames_out": self.frames_out,
                "errors": self.errors, "held_frames": self.held_frames, "streams": self.streams,
                "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99))}


def serve(new_session: Callable[[], StreamSession], listen: str, send: str | None = None, *,
          max_frames: int | None = None, idle_timeout: float | None = None,
          on_frame: Callable[[RobotFrame], None] | None = None) -> ServerStats:
    """Receive human frames on ``listen``, push them into a session, send robot frames to ``send``.

    Stops after ``max_frames`` human frames (their remaining robot frames flushed and sent), after ``idle_timeout``
    seconds without a message, or on KeyboardInterrupt.
    """
    host, port = parse_udp(listen, "--listen")
    dest = parse_udp(send, "--send") if send else None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as e:
        raise BrSdkError(f"cannot listen on {listen} ({e.strerror})", field="--listen",
                         fix="pick a free port or an address of this machine") from None
    sock.settimeout(0.2)
    stats = ServerStats()
    session: StreamSession | None = None
    times: dict[int, float] = {}
    expected = 0
    last_message = time.monotonic()
    last_addr = (host, port)

    def reply(doc: dict, addr: tuple[str, int]) -> None:
        sock.sendto(json.dumps(doc, separators=(",", ":")).encode(), addr)

    def out(frames: list[RobotFrame], t_recv: float, addr: tuple[str, int]) -> None:
        for fr in frames:
            lat = (time.perf_counter() - t_recv) * 1e3
            sock.sendto(frame_message(fr, session.robot.name, times.pop(fr.index, None), round(lat, 3)),
                        dest or addr)
            stats.frames_out += 1
            stats.latency_ms.append(lat)
            if on_frame:
                on_frame(fr)

    try:
        while max_frames is None or stats.frames_in < max_frames:
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except TimeoutError:
                if idle_timeout is not None and time.monotonic() - last_message > idle_timeout:
                    break
                continue
            t_recv = time.perf_counter()
            last_message = time.monotonic()
            last_addr = addr
            stats.received += 1
            index = None
            try:
                try:
                    msg = json.loads(data)
                except (UnicodeDecodeError, json.JSONDecodeError) as e:
                    raise StreamError(f"not JSON ({e.__class__.__name__})", field="message") from None
                if not isinstance(msg, dict):
                    raise StreamError("a message must be a JSON object", field="message")
                kind = msg.get("type", "frame")
                if kind == "hello":
                    s = session or new_session()
                    session = s
                    reply({"type": "hello", "robot": s.robot.name, "fps": s.fps, "lookahead": s.lookahead,
                           "joint_names": list(s.robot.joint_names)}, addr)
                    continue
                if kind == "end":
                    if session is not None:
                        out(session.flush(), t_recv, addr)
                    session, expected = None, 0
                    continue
                if kind != "frame":
                    raise StreamError(f"unknown message type {kind!r}", field="type", fix="frame, end or hello")
                index = msg.get("index")
                if not isinstance(index, int) or isinstance(index, bool) or index < 0:
                    raise StreamError("a frame needs an integer index ≥ 0", field="index")
                key = "joints" if "joints" in msg else "keypoints"
                if key not in msg:
                    raise StreamError("a frame needs 'keypoints' (or 'joints')", field="keypoints")
                if session is None:
                    session = new_session()
                    stats.streams += 1
                    expected = 0
                if index < expected:
                    raise StreamError(f"late frame {index} (expected {expected})", field="index",
                                      fix="send frames in order; a late frame is dropped")
                frame = session.check_frame(msg[key])  # checked before anything is held for missing frames
                for missing in range(expected, index):  # lost datagrams: hold the last frame
                    held = session.last_frame
                    out(session.push_keypoints(frame if held is None else held), t_recv, addr)
                    stats.held_frames += 1
                    times[missing] = None
                t = msg.get("time")
                times[index] = float(t) if isinstance(t, int | float) else None
                frames = session.push_keypoints(frame)
                expected = index + 1
                stats.frames_in += 1
                out(frames, t_recv, addr)
            except BrSdkError as e:
                stats.errors += 1
                reply({"type": "error", "index": index, "error": e.line()}, addr)
        if session is not None and not session.closed:
            out(session.flush(), time.perf_counter(), last_addr)
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()
    return stats
