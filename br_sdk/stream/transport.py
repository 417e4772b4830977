"""A UDP transport for :mod:`br_sdk.stream`: one JSON message per datagram, one frame per message.

Human frame, client → server (``--listen udp://HOST:PORT``)::

    {"index": 17, "time": 0.5667, "keypoints": [[x, y, z], ... 18 rows]}     # metres, Z-up, docs/design.md §2 order
    {"index": 17, "time": 0.5667, "joints": [[x, y, z], ...]}               # with the server's --skeleton
    ... optional on every message: "stream": "ID" (default ""), "token": "SECRET" (required with --token)

``index`` counts frames from 0 (a frame whose index is lower than the next expected one is refused as late; a jump
forward holds the last frame for each missing index and is counted in ``held_frames``, up to ``max_gap`` missing
frames: a larger jump is refused, the stream unchanged); ``time`` is the sender's timestamp in seconds (any clock),
echoed back. ``{"type": "end"}`` ends the sender's stream: the frames still held back are sent, and the next frame
starts a new stream at index 0.

Streams are per sender: keyed by the sender's (host, port) and the message's ``stream`` id, so one sender's ``end``
never ends another's. At most ``max_sessions`` streams at once (a frame that would open one more is refused); a
stream without a message for ``session_timeout`` seconds is ended as by ``end`` (its held-back frames sent).

Robot frame, server → ``--send udp://HOST:PORT`` (else back to the sender of the human frame)::

    {"type": "robot_frame", "robot": "unitree_g1", "index": 13, "time": 0.4333, "input_time": 0.4333,
     "root_pos": [x, y, z], "root_quat": [w, x, y, z], "dof_pos": [...], "latency_ms": 2.1, "stream": ""}

``index`` is the human frame it belongs to (``lookahead`` frames before the newest), ``time`` = ``index / fps``,
``input_time`` the ``time`` the client sent with that frame, ``latency_ms`` the server's time from receiving the
newest frame to sending this one. A message the server cannot use gets
``{"type": "error", "index": 17 | null, "error": "one line"}`` back to its sender, and its stream is unchanged
(but for a failure inside the decoding pipeline, which is not expected: that stream is then ended without its
held-back frames and the error says so; the sender starts again at index 0).
``{"type": "hello"}`` is answered (to the sender) with ``{"type": "hello", "robot", "fps", "lookahead",
"joint_names", "max_gap", "max_sessions", "session_timeout"}``.

Each datagram is checked before anything else happens: at most :data:`MAX_MESSAGE_BYTES` bytes, UTF-8, JSON nested at
most :data:`MAX_JSON_DEPTH` deep, integers of at most :data:`MAX_INT_DIGITS` digits, no NaN/Infinity, and frame
coordinates finite in float32 and within ±:data:`br_sdk.stream.session.MAX_COORDINATE_M` (:func:`parse_message`).
"""
from __future__ import annotations

import hmac
import ipaddress
import json
import math
import os
import socket
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

import numpy as np

from br_sdk.core.errors import BrSdkError
from br_sdk.core.motion_types import RobotMotion
from br_sdk.robots.embodiment import Embodiment
from br_sdk.stream.session import RobotFrame, StreamError, StreamSession, check_coordinates

MAX_DATAGRAM = 65507
"""Bytes: the largest UDP payload over IPv4."""
MAX_MESSAGE_BYTES = 32768
"""Bytes: the largest message the server reads (a frame of 55 joints with 6 decimals is about 3 kB)."""
MAX_JSON_DEPTH = 8
"""Nesting of ``[`` and ``{`` a message may have (a frame has 3)."""
MAX_INT_DIGITS = 18
"""Digits of the largest integer a message may hold (an index, a time)."""
MAX_ROWS = 256
"""Rows (keypoints or joints) a frame may have."""
MAX_STREAM_ID = 64
"""Characters of a ``stream`` id."""
MAX_GAP_S = 1.0
"""Seconds: the default largest index jump, ``max_gap = ceil(MAX_GAP_S × fps)`` missing frames."""
MAX_SESSIONS = 8
"""Default number of streams the server keeps at once."""
SESSION_TIMEOUT_S = 10.0
"""Seconds without a message after which a stream is ended (default)."""
LATENCY_WINDOW = 10_000
"""Frames: the latency percentiles of :class:`ServerStats` are over the newest this many robot frames."""
TOKEN_ENV = "BR_SDK_STREAM_TOKEN"
"""Environment variable with the shared token (``--token`` wins)."""
_ERROR_CHARS = 300  # an error reply is never longer than this, whatever the message held


def parse_udp(url: str, field_name: str = "listen") -> tuple[str, int]:
    """``udp://HOST:PORT`` → (host, port); an error names ``field_name`` (the caller's parameter)."""
    u = urlparse(url)
    try:
        port = u.port
    except ValueError:
        port = None
    if u.scheme != "udp" or not u.hostname or port is None:
        raise BrSdkError(f"not a UDP address: {url!r}", field=field_name, fix="write udp://HOST:PORT, e.g. "
                         "udp://127.0.0.1:9870")
    return u.hostname, int(port)


def frame_message(frame: RobotFrame, robot: str, input_time: float | None = None,
                  latency_ms: float | None = None, stream: str | None = None) -> bytes:
    """A robot frame as one JSON datagram (module docstring); ``stream`` is added when given."""
    doc = {"type": "robot_frame", "robot": robot, **frame.to_dict(), "input_time": input_time,
           "latency_ms": latency_ms}
    if stream is not None:
        doc["stream"] = stream
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()


def human_message(index: int, keypoints: np.ndarray, t: float | None = None, key: str = "keypoints", *,
                  stream: str | None = None, token: str | None = None) -> bytes:
    """A human frame as one JSON datagram (module docstring); ``key="joints"`` for source joints."""
    doc = {"index": int(index), "time": float(index if t is None else t),
           key: np.asarray(keypoints, np.float64).round(6).tolist()}
    if stream is not None:
        doc["stream"] = stream
    if token is not None:
        doc["token"] = token
    return json.dumps(doc, separators=(",", ":")).encode()


# ------------------------------------------------------------------------------------------------ parsing
@dataclass(frozen=True)
class Message:
    """A checked client message.

    Attributes:
        kind: ``frame``, ``end`` or ``hello``.
        stream: the stream id ("" by default).
        index: the frame's index (frames only).
        time: the sender's timestamp (s), None when not sent.
        rows: float64 [N, 3] m, the frame's keypoints or joints (frames only).
    """

    kind: str
    stream: str = ""
    index: int | None = None
    time: float | None = None
    rows: np.ndarray | None = None


def _short(value: object) -> str:
    r = repr(value)
    return r if len(r) <= 40 else r[:37] + "..."


def _parse_int(s: str) -> int:
    if len(s.lstrip("-")) > MAX_INT_DIGITS:
        raise StreamError(f"an integer of {len(s.lstrip('-'))} digits (at most {MAX_INT_DIGITS})", field="message")
    return int(s)


def _parse_constant(s: str) -> float:
    raise StreamError(f"{s} is not a number JSON allows", field="message", fix="send finite numbers")


_NOT_BRACKETS = bytes(c for c in range(256) if c not in b"[]{}")


def _depth(data: bytes) -> int:
    """The deepest nesting of ``[``/``{`` in ``data`` (brackets inside strings counted too: an upper bound)."""
    brackets = data.translate(None, _NOT_BRACKETS)
    if len(brackets) > 512:
        b = np.frombuffer(brackets, np.uint8)
        return int(np.cumsum(np.where((b == 91) | (b == 123), 1, -1)).max(initial=0))
    depth = deepest = 0
    for c in brackets:
        depth += 1 if c in (91, 123) else -1
        deepest = max(deepest, depth)
    return deepest


def _number(value: object) -> bool:
    return type(value) is float or type(value) is int  # not bool


def _row(r: object) -> bool:
    return type(r) is list and len(r) == 3 and _number(r[0]) and _number(r[1]) and _number(r[2])


def parse_message(data: bytes, token: str | None = None) -> Message:
    """One datagram → a checked :class:`Message`, or StreamError (nothing else) naming what is wrong.

    Checks, in order: size (:data:`MAX_MESSAGE_BYTES`), nesting (:data:`MAX_JSON_DEPTH`), UTF-8, JSON with integers
    of at most :data:`MAX_INT_DIGITS` digits and no NaN/Infinity, a JSON object, the ``token`` (when the server has
    one; compared in constant time), ``type``, ``stream`` and, for a frame, an integer ``index`` ≥ 0, a finite or
    null ``time`` and ``keypoints`` (or ``joints``): 1 to :data:`MAX_ROWS` rows of 3 numbers, finite in float32 and
    within ±:data:`~br_sdk.stream.session.MAX_COORDINATE_M` m. (A float that overflows, ``1e400``, is inf: refused
    where it is used, ignored elsewhere.)
    """
    if len(data) > MAX_MESSAGE_BYTES:
        raise StreamError(f"a message of {len(data)} bytes (at most {MAX_MESSAGE_BYTES})", field="message")
    if _depth(data) > MAX_JSON_DEPTH:
        raise StreamError(f"JSON nested deeper than {MAX_JSON_DEPTH}", field="message")
    try:
        msg = json.loads(data.decode("utf-8"), parse_int=_parse_int, parse_constant=_parse_constant)
    except UnicodeDecodeError:
        raise StreamError("not UTF-8", field="message") from None
    except (ValueError, RecursionError, OverflowError) as e:  # JSONDecodeError is a ValueError
        raise StreamError(f"not JSON ({e.__class__.__name__})", field="message") from None
    if not isinstance(msg, dict):
        raise StreamError("a message must be a JSON object", field="message")
    if token is not None:
        got = msg.get("token")
        if not isinstance(got, str) or not hmac.compare_digest(got.encode("utf-8", "surrogatepass"), token.encode()):
            raise StreamError("missing or wrong token", field="token", fix="send the server's token in 'token'")
    kind = msg.get("type", "frame")
    if kind not in ("frame", "end", "hello"):
        raise StreamError(f"unknown message type {_short(kind)}", field="type", fix="frame, end or hello")
    stream = msg.get("stream", "")
    if isinstance(stream, int) and not isinstance(stream, bool):
        stream = str(stream)
    if not isinstance(stream, str) or len(stream) > MAX_STREAM_ID:
        raise StreamError(f"a stream id must be a string of at most {MAX_STREAM_ID} characters", field="stream")
    if kind != "frame":
        return Message(kind, stream)
    index = msg.get("index")
    if not isinstance(index, int) or isinstance(index, bool) or index < 0:
        raise StreamError("a frame needs an integer index ≥ 0", field="index")
    try:
        return _frame(msg, stream, index)
    except StreamError as e:
        e.index = index  # the error reply names the frame
        raise


def _frame(msg: dict, stream: str, index: int) -> Message:
    t = msg.get("time")
    if t is not None and not (_number(t) and math.isfinite(t)):
        raise StreamError("time must be a finite number (s) or null", field="time")
    if "joints" in msg and "keypoints" in msg:
        raise StreamError("a frame has 'keypoints' or 'joints', not both", field="keypoints")
    key = "joints" if "joints" in msg else "keypoints"
    rows = msg.get(key)
    if rows is None:
        raise StreamError("a frame needs 'keypoints' (or 'joints')", field="keypoints")
    if (not isinstance(rows, list) or not 1 <= len(rows) <= MAX_ROWS
            or not all(_row(r) for r in rows)):
        raise StreamError(f"{key} must be 1 to {MAX_ROWS} rows of 3 numbers (m)", field=key)
    a = check_coordinates(np.array(rows, np.float64), key)
    return Message("frame", stream, index, None if t is None else float(t), a)


# ------------------------------------------------------------------------------------------------ output
class MotionRecorder:
    """The robot frames of one stream, kept on disk as they are sent: ``OUT.jsonl`` (beside ``OUT.npz``), one JSON
    line a frame, flushed after each (synced to the disk at most a second apart), and at :meth:`close` the robot
    motion ``OUT.npz`` (docs/design.md §7) written atomically from it, the journal then removed.

    Journal format: a first line ``{"type": "header", "robot", "fps", "joint_names", "spec_sha256"}``, then one line
    per robot frame ``{"index", "time", "root_pos", "root_quat", "dof_pos"}`` (:meth:`RobotFrame.to_dict`). After a
    crash it holds every frame sent (a last, partial line is skipped): :func:`load_journal` reads it.
    """

    def __init__(self, npz: str | Path, robot: Embodiment, fps: float) -> None:
        self.npz = Path(npz)
        self.journal = self.npz.with_suffix(".jsonl")
        self.robot, self.fps = robot, float(fps)
        try:
            self._f = open(self.journal, "x", encoding="utf-8")  # noqa: SIM115 (kept open for the stream's life)
        except FileExistsError:
            raise StreamError("a journal of an earlier stream is there", file=self.journal, field="out",
                              fix="turn it into a motion with br_sdk.stream.transport.load_journal, or delete "
                              "it") from None
        except OSError as e:
            raise StreamError(f"cannot write the journal ({e.strerror})", file=self.journal, field="out") from None
        header = {"type": "header", "robot": robot.name, "fps": self.fps, "joint_names": list(robot.joint_names),
                  "spec_sha256": robot.spec_sha256}
        self.frames = 0
        self._synced = time.monotonic()
        self._write(json.dumps(header, separators=(",", ":")))

    def _write(self, line: str) -> None:
        self._f.write(line + "\n")
        self._f.flush()
        if time.monotonic() - self._synced >= 1.0:
            os.fsync(self._f.fileno())
            self._synced = time.monotonic()

    def add(self, frame: RobotFrame) -> None:
        """Append one robot frame (flushed)."""
        self._write(json.dumps(frame.to_dict(), separators=(",", ":"), allow_nan=False))
        self.frames += 1

    def close(self) -> Path | None:
        """Write ``OUT.npz`` from the journal and remove the journal; None (and no file) without frames."""
        if self._f.closed:
            return None
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()
        if self.frames == 0:
            self.journal.unlink(missing_ok=True)
            return None
        load_journal(self.journal).save(self.npz)
        self.journal.unlink(missing_ok=True)
        return self.npz


def load_journal(path: str | Path) -> RobotMotion:
    """A stream journal (:class:`MotionRecorder`) → :class:`~br_sdk.core.motion_types.RobotMotion`; a last line cut
    short by a crash is skipped. StreamError for a file that is not a journal."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as f:
            count = sum(1 for _ in f) - 1  # frames, read into arrays made once (a journal can be long)
            f.seek(0)
            try:
                head = json.loads(f.readline())
            except ValueError:
                head = None
            if not isinstance(head, dict) or head.get("type") != "header" or not isinstance(
                    head.get("joint_names"), list):
                raise StreamError("not a stream journal (no header line)", file=path, field="journal",
                                  fix="give the OUT.jsonl a br-sdk stream --out wrote")
            d = len(head["joint_names"])
            qpos = np.zeros((max(count, 0), 7 + d), np.float32)
            n = 0
            for number, line in enumerate(f, start=2):
                try:
                    fr = json.loads(line)
                    row = np.concatenate([np.asarray(fr[k], np.float32).reshape(-1)
                                          for k in ("root_pos", "root_quat", "dof_pos")])
                    if row.shape != (7 + d,):
                        raise ValueError
                except (ValueError, KeyError, TypeError):
                    if number == count + 1:  # the last line, cut short by a crash
                        break
                    raise StreamError(f"line {number} is not a robot frame", file=path, field="journal") from None
                qpos[n] = row
                n += 1
    except (OSError, UnicodeDecodeError) as e:
        raise StreamError(f"cannot read the journal ({e.__class__.__name__})", file=path, field="journal") from None
    if n == 0:
        raise StreamError("the journal holds no robot frame", file=path, field="journal")
    qpos = qpos[:n]
    return RobotMotion(qpos[:, :3], qpos[:, 3:7], qpos[:, 7:], float(head["fps"]), head["joint_names"],
                       head["robot"], str(head.get("spec_sha256", "")))


def stream_out_path(out: Path, number: int) -> Path:
    """``--out`` of the server's ``number``-th stream (0-based): ``OUT.npz``, then ``OUT.1.npz``, ``OUT.2.npz``…"""
    return out if number == 0 else out.with_name(f"{out.stem}.{number}{out.suffix}")


# ------------------------------------------------------------------------------------------------ server
@dataclass
class ServerStats:
    """What :func:`serve` did: message counts and the per-frame processing time (push → sent, ms) of the newest
    :data:`LATENCY_WINDOW` robot frames."""

    received: int = 0
    frames_in: int = 0
    frames_out: int = 0
    errors: int = 0
    held_frames: int = 0
    streams: int = 0
    expired: int = 0
    send_errors: int = 0
    outputs: list[str] = field(default_factory=list)
    latency_ms: deque = field(default_factory=lambda: deque(maxlen=LATENCY_WINDOW))

    def summary(self) -> dict:
        lat = np.asarray(self.latency_ms) if self.latency_ms else np.zeros(1)
        return {"received": self.received, "frames_in": self.frames_in, "frames_out": self.frames_out,
                "errors": self.errors, "held_frames": self.held_frames, "streams": self.streams,
                "expired": self.expired, "send_errors": self.send_errors, "outputs": self.outputs,
                "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99))}


@dataclass
class _Stream:
    session: StreamSession
    number: int
    sid: str
    addr: tuple[str, int]
    last_seen: float
    expected: int = 0
    times: dict = field(default_factory=dict)  # index → the sender's time, until its robot frame is sent
    recorder: MotionRecorder | None = None


def bind_udp(listen: str, token: str | None = None) -> socket.socket:
    """A UDP socket bound to ``listen`` (``udp://HOST:PORT``); one warning line on stderr when the address is not a
    loopback one (other machines can then send to it)."""
    host, port = parse_udp(listen, "listen")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except (OSError, OverflowError) as e:
        sock.close()
        raise BrSdkError(f"cannot listen on {listen} ({getattr(e, 'strerror', None) or e})", field="listen",
                         fix="pick a free port or an address of this machine") from None
    addr = sock.getsockname()[0]
    if not ipaddress.ip_address(addr).is_loopback:
        print(f"warning: listening on {addr}:{sock.getsockname()[1]}, outside loopback: other machines can send "
              "frames" + ("" if token else f" (set --token or {TOKEN_ENV})"), file=sys.stderr)
    return sock


_Key = tuple[str, int, str]
"""A stream's key: the sender's (host, port) and the message's ``stream`` id."""


class _Server:
    """The state and the steps of :func:`serve`: one datagram at a time, read, checked, routed to its sender's
    stream, answered; idle streams expired; everything closed at the end.

    Attributes:
        new_session: makes a session (once for ``proto``, then once per stream).
        proto: the first session: its robot, fps and lookahead are what ``hello`` reports, and it checks frames
            before a stream is opened or anything is held for them.
        streams: the open streams, by :data:`_Key`.
        out: ``OUT.npz`` of the recorded streams (each with its journal ``OUT.jsonl``), None when nothing is kept.
        token: the shared secret every message must carry, None for none.
        max_sessions: streams kept at once.
        session_timeout: seconds without a message after which a stream is ended.
        max_gap_s: the largest index jump (s); ``max_gap`` the same in frames, ``ceil(max_gap_s × fps)``.
        dest: where robot frames go, None for back to each stream's sender.
        sock: the bound UDP socket (a 0.2 s receive timeout, so idle streams expire on time).
        stats: the counts :func:`serve` returns.
        last_message: :func:`time.monotonic` (s) of the newest datagram.
    """

    def __init__(self, new_session: Callable[[], StreamSession], listen: str, send: str | None, *,
                 on_frame: Callable[[RobotFrame], None] | None, token: str | None, max_sessions: int,
                 session_timeout: float, max_gap_s: float, out: str | Path | None) -> None:
        """Check the limits, make the first session, bind ``listen`` (arguments as in :func:`serve`)."""
        if max_sessions < 1 or not session_timeout > 0 or not max_gap_s >= 0:
            raise BrSdkError("max_sessions ≥ 1, session_timeout > 0 and max_gap_s ≥ 0 are needed", field="serve")
        self.new_session = new_session
        self.on_frame = on_frame
        self.token = token
        self.max_sessions, self.session_timeout, self.max_gap_s = max_sessions, session_timeout, max_gap_s
        self.proto = new_session()
        self.max_gap = math.ceil(max_gap_s * self.proto.fps - 1e-9)
        self.dest = parse_udp(send, "--send") if send else None
        self.out = Path(out) if out is not None else None
        self.sock = bind_udp(listen, token)
        self.sock.settimeout(0.2)
        self.stats = ServerStats()
        self.streams: dict[_Key, _Stream] = {}
        self.last_message = time.monotonic()

    # -------------------------------------------------------------------------------------------- the loop
    def run(self, max_frames: int | None, idle_timeout: float | None) -> ServerStats:
        """Serve until ``max_frames`` human frames (then every stream ended, its rest sent), ``idle_timeout`` s
        without a message or KeyboardInterrupt; then :meth:`close`."""
        try:
            while max_frames is None or self.stats.frames_in < max_frames:
                try:
                    data, addr = self.sock.recvfrom(MAX_MESSAGE_BYTES + 1)
                except TimeoutError:
                    if self._idle(idle_timeout):
                        break
                    continue
                except OSError:  # e.g. an ICMP error reported on the socket
                    continue
                self.handle(data, addr)
            for key in list(self.streams):
                self._end(key, time.perf_counter())
        except KeyboardInterrupt:
            pass
        finally:
            self.close()
        return self.stats

    def _idle(self, idle_timeout: float | None) -> bool:
        """No datagram for the socket's timeout: expire idle streams; True when the server has had no message for
        ``idle_timeout`` s."""
        now = time.monotonic()
        self._expire(now)
        return idle_timeout is not None and now - self.last_message > idle_timeout

    def handle(self, data: bytes, addr: tuple[str, int]) -> None:
        """One datagram from ``addr``: parse and authenticate it (:func:`parse_message`), then answer ``hello``, end
        a stream or push a frame. A message the server cannot use gets an error reply (module docstring)."""
        t_recv = time.perf_counter()
        self.last_message = now = time.monotonic()
        self._expire(now)
        self.stats.received += 1
        msg: Message | None = None
        key: _Key | None = None
        try:
            msg = parse_message(data, self.token)
            if msg.kind == "hello":
                self._reply(self._hello(), addr)
                return
            key = (addr[0], addr[1], msg.stream)
            if msg.kind == "end":
                self._end_stream(key, msg.stream, t_recv)
            else:
                self._push(msg, key, addr, now, t_recv)
        except BrSdkError as e:
            self._refuse(e, msg, key, addr, t_recv)
        except Exception as e:  # a defect, not the sender's fault: that stream ends, the server goes on
            self._fail(e, msg, key, addr, t_recv)

    # -------------------------------------------------------------------------------------------- messages
    def _hello(self) -> dict:
        """The answer to ``hello``: the robot, its settings and the server's limits."""
        proto = self.proto
        return {"type": "hello", "robot": proto.robot.name, "fps": proto.fps, "lookahead": proto.lookahead,
                "joint_names": list(proto.robot.joint_names), "max_gap": self.max_gap,
                "max_sessions": self.max_sessions, "session_timeout": self.session_timeout}

    def _end_stream(self, key: _Key, sid: str, t_recv: float) -> None:
        """``end`` from the stream's own sender: its held-back frames sent, the stream closed."""
        if key not in self.streams:
            raise StreamError(f"no open stream {sid!r} from this address", field="stream",
                              fix="end only a stream this address sent frames to")
        self._end(key, t_recv)

    def _push(self, msg: Message, key: _Key, addr: tuple[str, int], now: float, t_recv: float) -> None:
        """A frame into its stream (opened on its first frame): the index checked against the next expected one,
        a missing index held with the last frame, the robot frames that come out sent."""
        index, st = msg.index, self.streams.get(key)
        assert index is not None and msg.rows is not None  # parse_message gives both to every frame
        expected = st.expected if st is not None else 0
        if index < expected:
            raise StreamError(f"late frame {index} (expected {expected})", field="index",
                              fix="send frames in order; a late frame is dropped")
        if index - expected > self.max_gap:
            raise StreamError(f"frame {index} jumps {index - expected} frames ahead (at most {self.max_gap}: "
                              f"{self.max_gap_s:g} s)", field="index",
                              fix="send {\"type\": \"end\"} and start again at index 0")
        frame = self.proto.check_frame(msg.rows)  # before anything is held for missing frames or opened
        if st is None:
            st = self._open(key, msg.stream, addr, now)
        st.last_seen = now
        session = st.session
        for missing in range(expected, index):  # lost datagrams: hold the last frame
            held = session.last_frame
            st.times[missing] = None
            self._emit(st, session.push_keypoints(frame if held is None else held), t_recv)
            self.stats.held_frames += 1
        st.times[index] = msg.time
        frames = session.push_keypoints(frame)
        st.expected = index + 1
        self.stats.frames_in += 1
        self._emit(st, frames, t_recv)

    def _refuse(self, e: BrSdkError, msg: Message | None, key: _Key | None, addr: tuple[str, int],
                t_recv: float) -> None:
        """The error reply to a message the server cannot use; a stream whose pipeline failed is ended."""
        self.stats.errors += 1
        index = getattr(e, "index", msg.index if msg is not None else None)
        line = e.line()
        st = self.streams.get(key) if key is not None else None
        if key is not None and st is not None and st.session.closed:  # failed inside the pipeline
            self._end(key, t_recv, send_rest=False)
            line += "; the stream was ended: start again at index 0"
        self._reply({"type": "error", "index": index, "error": line[:_ERROR_CHARS]}, addr)

    def _fail(self, e: Exception, msg: Message | None, key: _Key | None, addr: tuple[str, int],
              t_recv: float) -> None:
        """A defect while handling a message: logged, the sender's stream ended without its rest, an error
        reply."""
        self.stats.errors += 1
        self._log(f"error: stream from {addr[0]}:{addr[1]}: {e.__class__.__name__}: {e}")
        if key is not None and key in self.streams:
            self._end(key, t_recv, send_rest=False)
        self._reply({"type": "error", "index": msg.index if msg is not None else None, "error": "internal error "
                     f"({e.__class__.__name__}); the stream was ended: start again at index 0"}, addr)

    # -------------------------------------------------------------------------------------------- streams
    def _open(self, key: _Key, sid: str, addr: tuple[str, int], now: float) -> _Stream:
        """A new stream for ``key`` (refused past ``max_sessions``), with its recorder when ``out`` is set."""
        if len(self.streams) >= self.max_sessions:
            raise StreamError(f"{self.max_sessions} streams are open", field="stream",
                              fix=f"end one, or wait {self.session_timeout:g} s for an idle one to expire")
        number = self.stats.streams
        session = self.new_session()
        rec = (MotionRecorder(stream_out_path(self.out, number), self.proto.robot, self.proto.fps)
               if self.out is not None else None)
        st = _Stream(session, number, sid, addr, now, recorder=rec)
        self.streams[key] = st
        self.stats.streams += 1
        return st

    def _end(self, key: _Key, t: float, send_rest: bool = True) -> None:
        """Close the stream ``key``: its held-back frames sent (unless ``send_rest`` is False or its session
        failed), its recorder closed (``OUT.npz`` written); ``t`` is :func:`time.perf_counter` (s) for the
        latency of those frames."""
        st = self.streams.pop(key)
        try:
            if send_rest and not st.session.closed:
                self._emit(st, st.session.flush(), t)
        finally:
            self._close_recorder(st)

    def _expire(self, now: float) -> None:
        """End every stream without a message for more than ``session_timeout`` s before ``now``
        (:func:`time.monotonic`, s)."""
        for key in [k for k, s in self.streams.items() if now - s.last_seen > self.session_timeout]:
            self.stats.expired += 1
            try:
                self._end(key, time.perf_counter())
            except Exception as e:  # a defect: that stream's rest is lost, the server goes on
                self._log(f"error: ending stream {key!r}: {e.__class__.__name__}: {e}")

    def _close_recorder(self, st: _Stream) -> None:
        """Write the stream's ``OUT.npz`` (when it recorded any frame) and list it in the stats."""
        if st.recorder is not None and (path := st.recorder.close()) is not None:
            self.stats.outputs.append(str(path))

    # -------------------------------------------------------------------------------------------- output
    def _emit(self, st: _Stream, frames: list[RobotFrame], t_recv: float) -> None:
        """Send robot frames of ``st`` (recorded first), with their latency from ``t_recv``
        (:func:`time.perf_counter`, s) in ms."""
        for fr in frames:
            lat = (time.perf_counter() - t_recv) * 1e3
            payload = frame_message(fr, st.session.robot.name, st.times.pop(fr.index, None), round(lat, 3), st.sid)
            if st.recorder is not None:
                st.recorder.add(fr)
            self._sendto(payload, self.dest or st.addr)
            self.stats.frames_out += 1
            self.stats.latency_ms.append(lat)
            if self.on_frame:
                self.on_frame(fr)

    def _reply(self, doc: dict, addr: tuple[str, int]) -> None:
        """``doc`` as one JSON datagram to ``addr``."""
        self._sendto(json.dumps(doc, separators=(",", ":")).encode(), addr)

    def _sendto(self, payload: bytes, addr: tuple[str, int]) -> None:
        """One datagram; a failed send is counted, never raised."""
        try:
            self.sock.sendto(payload, addr)
        except OSError:
            self.stats.send_errors += 1

    @staticmethod
    def _log(line: str) -> None:
        """One line on stderr, at most ``_ERROR_CHARS`` characters, non-ASCII escaped."""
        print(line[:_ERROR_CHARS].encode("ascii", "backslashreplace").decode(), file=sys.stderr)

    def close(self) -> None:
        """Shut down: every open stream's recorder closed (what was sent is on disk; nothing more is sent), the
        socket closed."""
        for key in list(self.streams):
            self._close_recorder(self.streams.pop(key))
        self.sock.close()


def serve(new_session: Callable[[], StreamSession], listen: str, send: str | None = None, *,
          max_frames: int | None = None, idle_timeout: float | None = None,
          on_frame: Callable[[RobotFrame], None] | None = None, token: str | None = None,
          max_sessions: int = MAX_SESSIONS, session_timeout: float = SESSION_TIMEOUT_S, max_gap_s: float = MAX_GAP_S,
          out: str | Path | None = None) -> ServerStats:
    """Receive human frames on ``listen``, push them into the sender's session, send robot frames to ``send``
    (module docstring for the messages, the per-sender streams and the limits).

    Args:
        new_session: makes a session (called once at the start for the settings ``hello`` reports, then once per
            stream).
        max_frames: stop after this many human frames (all streams; their remaining robot frames flushed, sent).
        idle_timeout: stop after this many seconds without a message.
        on_frame: called with each robot frame sent.
        token: a shared secret every message must carry in ``token``.
        max_sessions: streams kept at once.
        session_timeout: seconds without a message after which a stream is ended.
        max_gap_s: the largest index jump, in seconds of frames (``ceil(max_gap_s × fps)`` missing frames held).
        out: ``OUT.npz``: each stream's robot frames recorded (:class:`MotionRecorder`; stream n > 0 in
            :func:`stream_out_path`). Without it no robot frame is kept.

    Stops on those, or on KeyboardInterrupt.
    """
    server = _Server(new_session, listen, send, on_frame=on_frame, token=token, max_sessions=max_sessions,
                     session_timeout=session_timeout, max_gap_s=max_gap_s, out=out)
    return server.run(max_frames, idle_timeout)
