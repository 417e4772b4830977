"""Hardening of the UDP stream server (br_sdk.stream.transport): the datagram parser under fuzzing and against each
datagram that used to end the server, the session's checks before it changes, the server's bookkeeping (per-sender
streams, cap, idle expiry, index jumps, token, loopback warning, --out journal) on a socket on 127.0.0.1 with a
decoder-free session, and the real server in a child process through a mix of malformed and valid datagrams."""
from __future__ import annotations

import io
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import tracemalloc
from contextlib import contextmanager, redirect_stderr
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from br_sdk.core.errors import MotionError
from br_sdk.human.generator import generate_clip
from br_sdk.retargeting.decoder import load_decoder
from br_sdk.robots.registry import get_robot
from br_sdk.stream import RobotFrame, StreamError, transport
from br_sdk.stream import open as open_stream
from br_sdk.stream.session import MAX_COORDINATE_M
from br_sdk.stream.transport import (
    bind_udp,
    human_message,
    load_journal,
    parse_message,
    serve,
)

ROBOT = "unitree_g1"
TOKEN = "s3cret-token"
CLIP = generate_clip("walk_turn", seed=3, duration=1.0)
KP = CLIP.keypoints.astype(np.float64)


def _frame(index: int, kp: np.ndarray, **extra: object) -> bytes:
    doc = {"index": index, "keypoints": np.asarray(kp).tolist(), **extra}
    return json.dumps(doc).encode()


# The datagrams that used to end the server (or worse), each with a word of the error it must now get.
CASES = {
    "time 10**400": (b'{"index": 0, "time": 1' + b"0" * 400 + b', "keypoints": []}', "401 digits"),
    "5001-digit integer": (b'{"index": ' + b"9" * 5001 + b"}", "5001 digits"),
    "60000 [": (b"[" * 60000, "bytes"),
    "1000 [": (b"[" * 1000, "nested"),
    "float overflow": (b'{"index": 0, "time": 1e400, "keypoints": [[1, 2, 3]]}', "finite"),
    "overflow in a row": (b'{"index": 0, "keypoints": [[1e400, 2, 3]]}', "float32"),
    "NaN": (b'{"index": 0, "time": NaN, "keypoints": []}', "NaN"),
    "frame x1e300": (_frame(0, KP[0] * 1e300), "float32"),
    "frame x1e4": (_frame(0, KP[0] * 1e4), "from the origin"),
    "frame x1e39": (_frame(0, KP[0] * 1e39), "float32"),
    "not UTF-8": (b'{"index": 0, "\xff": 1}', "UTF-8"),
    "not an object": (b"[1, 2, 3]", "object"),
    "bool index": (_frame(0, KP[0]).replace(b'"index": 0', b'"index": true'), "index"),
    "ragged rows": (b'{"index": 0, "keypoints": [[1, 2, 3], [1, 2]]}', "rows of 3"),
    "strings as numbers": (b'{"index": 0, "keypoints": [["1", "2", "3"]]}', "rows of 3"),
    "both keys": (b'{"index": 0, "keypoints": [[1, 2, 3]], "joints": [[1, 2, 3]]}', "not both"),
    "long type": (json.dumps({"type": "x" * 20000}).encode(), "unknown message type"),
    "stream id": (json.dumps({"type": "end", "stream": {"a": 1}}).encode(), "stream id"),
}


def test_the_listed_frames_overflow_where_the_issue_says():
    """Independent of the SDK: ×1e300 is finite in float64 (the old check passed it), ×1e39 even in float64 but not
    in float32 (the dtype the pipeline computes in), and 5001 digits is beyond Python's int-string limit."""
    assert np.isfinite(KP[0] * 1e300).all() and np.isfinite(KP[0] * 1e39).all()
    with np.errstate(over="ignore"):
        assert not np.isfinite((KP[0] * 1e39).astype(np.float32)).all()
    assert sys.get_int_max_str_digits() < 5001


@pytest.mark.parametrize("name", list(CASES))
def test_each_listed_datagram_is_one_sdk_error(name):
    data, words = CASES[name]
    with pytest.raises(StreamError, match=words) as e:
        parse_message(data)
    assert len(e.value.line()) < 400 and "\n" not in e.value.line()


def test_a_valid_message_parses_to_its_numbers_and_the_token_is_checked():
    m = parse_message(human_message(7, KP[3], t=1.25, stream="cam", token=TOKEN), token=TOKEN)
    assert (m.kind, m.stream, m.index, m.time) == ("frame", "cam", 7, 1.25)
    np.testing.assert_array_equal(m.rows, KP[3].round(6))
    for bad in (human_message(7, KP[3]), human_message(7, KP[3], token=TOKEN + "x"), b'{"type": "hello"}'):
        with pytest.raises(StreamError, match="token"):
            parse_message(bad, token=TOKEN)
    assert parse_message(b'{"type": "hello", "token": "s3cret-token"}', token=TOKEN).kind == "hello"
    with pytest.raises(StreamError, match="token"):
        parse_message(b'{"type": "hello", "token": "\\ud800"}', token=TOKEN)  # a lone surrogate
    assert parse_message(b'{"type": "end", "stream": 3}').stream == "3"
    big = _frame(0, np.full((18, 3), MAX_COORDINATE_M * 1.001))
    with pytest.raises(StreamError, match="from the origin"):
        parse_message(big)
    assert parse_message(_frame(0, np.full((18, 3), -MAX_COORDINATE_M))).rows.min() == -MAX_COORDINATE_M


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4), max_leaves=12)
_number = st.floats() | st.integers(min_value=-10**30, max_value=10**30) | _json
_frames = st.fixed_dictionaries(
    {"index": st.integers(-3, 10**25) | _json,
     "keypoints": st.lists(st.lists(_number, max_size=4), max_size=24) | _json},
    optional={"time": _number, "type": st.sampled_from(["frame", "end", "hello", "x"]) | _json, "stream": _json,
              "token": st.sampled_from([TOKEN, "", "nope"]) | _json})
_valid = human_message(3, KP[0], t=0.1, token=TOKEN)
_mutated = st.tuples(st.integers(0, len(_valid)), st.integers(0, 8), st.binary(max_size=6)).map(
    lambda m: _valid[:m[0]] + m[2] + _valid[m[0] + m[1]:])
_datagrams = (st.binary(max_size=300) | _json.map(lambda v: json.dumps(v).encode())
              | _frames.map(lambda v: json.dumps(v).encode()) | _mutated)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_datagrams, st.sampled_from([None, TOKEN]))
def test_fuzzed_datagrams_give_a_checked_message_or_an_sdk_error(data, token):
    try:
        m = parse_message(data, token=token)
    except StreamError as e:
        assert "\n" not in e.line()
        return
    assert m.kind in ("frame", "end", "hello") and isinstance(m.stream, str)
    if m.kind == "frame":
        assert isinstance(m.index, int) and m.index >= 0 and m.rows.ndim == 2 and m.rows.shape[1] == 3
        assert np.isfinite(m.rows.astype(np.float32)).all() and np.abs(m.rows).max() <= MAX_COORDINATE_M
        assert m.time is None or math.isfinite(m.time)


# ------------------------------------------------------------------------------------------------ the session
@pytest.fixture(scope="module")
def g1():
    return get_robot(ROBOT)


@pytest.fixture(scope="module")
def decoder(g1):
    return load_decoder(ROBOT, g1, precision="float32", keyframe_steps=0)


def test_refused_frames_leave_the_session_unchanged(g1, decoder):
    """A first frame ×1e300, ×1e39 or with coinciding keypoints is refused before the session changes: flush after
    it returns nothing (it raised KeyError), and the frames after it come out as from a session that never saw it."""
    collapsed = KP[0].copy()
    collapsed[4] = collapsed[3]  # the left wrist on the elbow: a link of zero length
    for bad in (KP[0] * 1e300, KP[0] * 1e39, collapsed, np.zeros((18, 3))):
        s = open_stream(g1, lookahead=2, decoder=decoder)
        with pytest.raises(StreamError):
            s.push(bad)
        assert s.frames_in == 0 and s.flush() == []
    s, ref = open_stream(g1, lookahead=2, decoder=decoder), open_stream(g1, lookahead=2, decoder=decoder)
    got, want = [], []
    for i in range(6):
        for bad in (KP[i] * 1e300, KP[i] * 1e39, collapsed):
            with pytest.raises(StreamError):
                s.push(bad)
        got += s.push(KP[i])
        want += ref.push(KP[i])
    got, want = got + s.flush(), want + ref.flush()
    assert [f.index for f in got] == list(range(6))
    np.testing.assert_array_equal(np.stack([f.dof_pos for f in got]), np.stack([f.dof_pos for f in want]))


def test_a_failure_inside_the_pipeline_closes_the_session(g1, decoder):
    s = open_stream(g1, lookahead=2, decoder=decoder)
    s.push(KP[0])

    def fail(kp: np.ndarray) -> np.ndarray:
        raise MotionError("planted", field="test")

    s._targets.push = fail
    with pytest.raises(StreamError, match="closed"):
        s.push(KP[1])
    assert s.closed and s.flush() == []


# ------------------------------------------------------------------------------ the server, decoder-free session
class _StubSession:
    """The part of StreamSession the server uses, without a decoder (L = 0): input frame i gives robot frame i with
    dof_pos = (x of its first keypoint, i), so a test knows which input each robot frame came from."""

    robot = SimpleNamespace(name="stub", joint_names=("a", "b"), spec_sha256="0" * 64)

    def __init__(self) -> None:
        self.fps, self.lookahead, self.closed, self.n, self.last_frame = 30.0, 0, False, 0, None

    def check_frame(self, rows: np.ndarray) -> np.ndarray:
        if rows.shape != (18, 3):
            raise StreamError(f"a frame must have shape [18, 3], got {list(rows.shape)}", field="frame")
        return rows

    def push_keypoints(self, kp: np.ndarray) -> list[RobotFrame]:
        self.last_frame, i = kp, self.n
        self.n += 1
        return [RobotFrame(i, i / self.fps, np.zeros(3, np.float32), np.array([1, 0, 0, 0], np.float32),
                           np.array([kp[0, 0], i], np.float32))]

    def flush(self) -> list[RobotFrame]:
        self.closed = True
        return []


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Client:
    """A UDP client on 127.0.0.1; :meth:`sync` sends a hello and returns every message before its answer."""

    def __init__(self, port: int, token: str | None = None) -> None:
        self.addr, self.token = ("127.0.0.1", port), token
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(10.0)

    def send(self, data: bytes | dict) -> None:
        if isinstance(data, dict):
            data = json.dumps({**data, **({"token": self.token} if self.token else {})}).encode()
        self.sock.sendto(data, self.addr)

    def frame(self, index: int, kp: np.ndarray, stream: str | None = None) -> None:
        self.sock.sendto(human_message(index, kp, stream=stream, token=self.token), self.addr)

    def sync(self) -> list[dict]:
        self.send({"type": "hello"})
        got = []
        while (m := json.loads(self.sock.recv(65536)))["type"] != "hello":
            got.append(m)
        return got

    def close(self) -> None:
        self.sock.close()


@contextmanager
def _stub_server(**kw: object):
    port, result = _free_port(), {}
    kw.setdefault("idle_timeout", 0.4)
    th = threading.Thread(target=lambda: result.update(stats=serve(_StubSession, f"udp://127.0.0.1:{port}", **kw)),
                          daemon=True)
    th.start()
    c = _Client(port, kw.get("token"))
    c.sock.settimeout(0.2)
    for _ in range(50):
        try:
            c.sync()
            break
        except TimeoutError:
            continue
    c.sock.settimeout(10.0)
    c.close()
    yield port, result
    th.join(timeout=30)
    assert "stats" in result, "the server did not stop"


def test_streams_are_per_sender_and_another_sender_cannot_end_yours():
    with _stub_server() as (port, result):
        a, b = _Client(port), _Client(port)
        for i in range(3):
            a.frame(i, KP[i])
            b.frame(i, KP[i] + 1.0)
        b.send({"type": "end", "stream": ""})  # ends b's stream, not a's
        b.send({"type": "end", "stream": ""})  # nothing left to end from b
        ga, gb = a.sync(), b.sync()
        assert [m["dof_pos"][1] for m in ga] == [0, 1, 2] and [m["dof_pos"][1] for m in gb[:3]] == [0, 1, 2]
        assert len(gb) == 4 and gb[3]["type"] == "error" and "no open stream" in gb[3]["error"]
        a.frame(3, KP[3])  # a's stream goes on where it was; b starts again at 0
        b.frame(0, KP[0] + 1.0)
        assert [(m["index"], m["dof_pos"][1]) for m in a.sync()] == [(3, 3)]
        assert [(m["index"], m["dof_pos"][1]) for m in b.sync()] == [(0, 0)]
        a.frame(0, KP[0], stream="second")  # another stream id of the same sender: a stream of its own
        assert [m["index"] for m in a.sync()] == [0]
        a.close()
        b.close()
    assert result["stats"].streams == 4


def test_session_cap_and_idle_expiry():
    with _stub_server(max_sessions=2, session_timeout=0.5, idle_timeout=1.5) as (port, result):
        c = [_Client(port) for _ in range(3)]
        c[0].frame(0, KP[0])
        c[1].frame(0, KP[0])
        c[2].frame(0, KP[0])
        assert c[0].sync()[0]["type"] == "robot_frame" and c[1].sync()[0]["type"] == "robot_frame"
        err = c[2].sync()
        assert len(err) == 1 and err[0]["type"] == "error" and "2 streams are open" in err[0]["error"]
        time.sleep(0.9)  # both streams idle for longer than the timeout: ended
        c[2].frame(0, KP[0])
        assert [m["type"] for m in c[2].sync()] == ["robot_frame"]
        c[0].frame(1, KP[1])  # its stream expired: index 1 is a jump from 0 in a new stream (held frame 0 first)
        assert [m["index"] for m in c[0].sync()] == [0, 1]
        for x in c:
            x.close()
    s = result["stats"]
    assert s.expired == 2 + 2 and s.streams == 4  # the two idle ones, then the two still open at the end


def test_index_jumps_are_bounded():
    """max_gap = ceil(0.5 s × 30 fps) = 15: a jump of 15 missing frames emits 15 held frames and the new one; a
    jump of 16 is refused with nothing emitted, and the stream goes on."""
    with _stub_server(max_gap_s=0.5) as (port, _):
        c = _Client(port)
        c.frame(0, KP[0])
        c.frame(16, KP[1])
        got = c.sync()
        assert [m["index"] for m in got] == list(range(17))
        assert [m["dof_pos"][0] for m in got[1:16]] == pytest.approx([KP[0, 0, 0]] * 15)  # the last frame held
        c.frame(17 + 16, KP[2])
        c.frame(10**7, KP[2])
        got = c.sync()
        assert [m["type"] for m in got] == ["error", "error"] and got[1]["index"] == 10**7
        assert "jumps" in got[0]["error"] and "at most 15" in got[0]["error"]
        c.frame(17, KP[3])
        assert [m["index"] for m in c.sync()] == [17]
        c.close()


def test_token_is_required_on_every_message():
    with _stub_server(token=TOKEN) as (port, result):
        bad = _Client(port)
        for msg in (human_message(0, KP[0]), human_message(0, KP[0], token="wrong"), b'{"type": "hello"}',
                    b'{"type": "end"}'):
            bad.sock.sendto(msg, bad.addr)
            assert "token" in json.loads(bad.sock.recv(65536))["error"]
        good = _Client(port, TOKEN)
        good.frame(0, KP[0])
        assert [m["type"] for m in good.sync()] == ["robot_frame"]
        bad.close()
        good.close()
    assert result["stats"].frames_in == 1


def test_binding_outside_loopback_warns_on_one_line():
    for host, warns in (("127.0.0.1", False), ("0.0.0.0", True)):
        err = io.StringIO()
        with redirect_stderr(err):
            sock = bind_udp(f"udp://{host}:0")
        sock.close()  # nothing is sent or received
        lines = err.getvalue().splitlines()
        assert (len(lines) == 1 and "outside loopback" in lines[0] and "--token" in lines[0]) if warns else not lines


def test_out_is_journaled_as_sent_and_the_npz_written_at_the_end(tmp_path):
    """While the stream runs, OUT.jsonl holds every robot frame sent so far (what a crash leaves); at its end OUT.npz
    holds them and the journal is gone; a second stream goes to OUT.1.npz."""
    out = tmp_path / "stub.npz"
    with _stub_server(out=out) as (port, result):
        c = _Client(port)
        for i in range(5):
            c.frame(i, KP[i])
        sent = c.sync()
        journal = load_journal(tmp_path / "stub.jsonl")
        np.testing.assert_array_equal(journal.dof_pos, np.array([m["dof_pos"] for m in sent], np.float32))
        with open(tmp_path / "stub.jsonl", "a") as f:
            f.write('{"index": 5, "root_pos": [0, 0')  # a line cut short by a crash is skipped
        assert load_journal(tmp_path / "stub.jsonl").num_frames == 5
        c.send({"type": "end"})
        c.frame(0, KP[0])
        c.sync()
        c.close()
    saved = np.load(out)
    np.testing.assert_array_equal(saved["dof_pos"], journal.dof_pos)
    assert saved["robot"] == "stub" and float(saved["fps"]) == 30.0
    assert np.load(tmp_path / "stub.1.npz")["dof_pos"].shape == (1, 2)
    assert not list(tmp_path.glob("*.jsonl"))
    assert result["stats"].outputs == [str(out), str(tmp_path / "stub.1.npz")]


def test_the_server_keeps_no_robot_frames_without_out(monkeypatch):
    """Python heap after 200 and after 500 more robot frames (the latency window, bounded, made 100 frames here):
    the same within 50 kB (a list of the robot frames would grow by more than 0.3 kB a frame)."""
    monkeypatch.setattr(transport, "LATENCY_WINDOW", 100)
    with _stub_server() as (port, _):
        c = _Client(port)
        c.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        tracemalloc.start()
        try:
            sizes, n = [], 0
            for block in (200, 700):
                while n < block:
                    for _ in range(100):
                        c.frame(n, KP[n % len(KP)])
                        n += 1
                    assert len(c.sync()) == 100
                sizes.append(tracemalloc.get_traced_memory()[0])
        finally:
            tracemalloc.stop()
        c.close()
    assert sizes[1] - sizes[0] < 50_000, sizes


# ---------------------------------------------------------------------------------- the real server, a child process
def _rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


@contextmanager
def _real_server(tmp_path, *extra: str):
    """`br-sdk stream --listen` on 127.0.0.1 in a child process (token, L = 2, float32), ready for messages."""
    port = _free_port()
    log = open(tmp_path / "server.log", "w")  # noqa: SIM115 (a file, not a pipe: a full pipe would block it)
    proc = subprocess.Popen(
        [sys.executable, "-m", "br_sdk.cli", "stream", "--robot", ROBOT, "--listen", f"udp://127.0.0.1:{port}",
         "--lookahead", "2", "--precision", "float32", "--idle-timeout", "60", "--max-gap", "0.5", "--json", *extra],
        stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ, BR_SDK_STREAM_TOKEN=TOKEN))
    c = _Client(port, TOKEN)
    c.sock.settimeout(0.5)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                c.sync()
                break
            except TimeoutError:
                continue
        assert proc.poll() is None, (tmp_path / "server.log").read_text()
        c.sock.settimeout(20.0)
        yield proc, c
    finally:
        c.close()
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=30)
        log.close()


def _mix(n: int, every: int) -> list[tuple[str, bytes]]:
    """n datagrams, every ``every``-th a valid frame of stream "mix" (an own `end` now and then), the rest the listed
    cases and other malformed ones, in a fixed order: (what, bytes)."""
    rng = np.random.default_rng(0)
    token = b'{"token": "%s", ' % TOKEN.encode()
    bad = [token + v[0][1:] if v[0].startswith(b"{") else v[0] for v in CASES.values()]
    out, index = [], 0
    for i in range(n):
        if i % every == 0:
            out.append(("frame", human_message(index, KP[index % len(KP)], stream="mix", token=TOKEN)))
            index += 1
        elif i % 1000 == 525:
            out.append(("end", json.dumps({"type": "end", "stream": "mix", "token": TOKEN}).encode()))
            index = 0
        elif i % 7 == 0:
            out.append(("bad", rng.bytes(int(rng.integers(1, 200)))))
        elif i % 11 == 0:  # late, or too far ahead
            j = index - 1 if (i % 2 and index) else index + 10**7
            out.append(("bad", human_message(j, KP[0], stream="mix", token=TOKEN)))
        elif i % 13 == 0:  # no token
            out.append(("bad", human_message(index, KP[0], stream="mix")))
        else:
            out.append(("bad", bad[i % len(bad)]))
    return out


def _survive(proc: subprocess.Popen, c: _Client, n: int, every: int = 50) -> tuple[int, int]:
    """Send the mix in lock step (a bad datagram: its one error reply read; a valid one: a hello after it, so that
    nothing is dropped for a full buffer), another sender's `end` every 50; (RSS after the first 100, RSS at the
    end) in kB."""
    other = _Client(c.addr[1], TOKEN)
    for i in range(12):  # warm up (the first pushes allocate ~10 MB of caches once), then the mix
        c.frame(i, KP[i], stream="warm")
    c.send({"type": "end", "stream": "warm"})
    assert len(c.sync()) == 12
    rss, frames, expected_frames, ends = [], 0, 0, 0
    for i, (what, data) in enumerate(_mix(n, every)):
        c.sock.sendto(data, c.addr)
        if what == "bad":
            m = json.loads(c.sock.recv(65536))
            assert m["type"] == "error", m
        else:
            robot = c.sync()
            assert all(m["type"] == "robot_frame" and np.isfinite(m["dof_pos"]).all()
                       and np.isfinite(m["root_pos"]).all() for m in robot), robot
            frames += len(robot)
            expected_frames += what == "frame"
            ends += what == "end"
        if i % 50 == 49:
            other.send({"type": "end", "stream": "mix"})  # another sender cannot end the stream
            assert "no open stream" in json.loads(other.sock.recv(65536))["error"]
        if i == 99:
            rss.append(_rss_kb(proc.pid))
    c.send({"type": "end", "stream": "mix"})
    frames += len(c.sync())
    other.close()
    assert frames == expected_frames and ends == n // 1000  # every valid frame came back once, no held frame
    assert proc.poll() is None
    rss.append(_rss_kb(proc.pid))
    return rss[0], rss[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """One real server for the tests below, with --out (the last test kills it)."""
    tmp = tmp_path_factory.mktemp("server")
    with _real_server(tmp, "--out", str(tmp / "g1.npz")) as (proc, c):
        yield proc, c, tmp


def test_real_server_bad_first_frame_then_end_and_float32_overflow(server, g1):
    """The issue's sequence: a first frame ×1e300, then `end` (it raised KeyError), then frames ×1e39 between good
    ones (it sent robot frames of NaN joints): error replies, and the robot frames are those of an in-process
    session that saw only the good frames."""
    proc, c, _ = server
    c.sock.sendto(_frame(0, KP[0] * 1e300, token=TOKEN), c.addr)
    c.send({"type": "end"})
    got = c.sync()
    assert [m["type"] for m in got] == ["error", "error"] and "float32" in got[0]["error"]
    received = []
    for i in range(8):
        c.sock.sendto(_frame(i, KP[i] * 1e39, token=TOKEN), c.addr)
        c.frame(i, KP[i])
        received += c.sync()
    c.send({"type": "end"})
    received += c.sync()
    assert [m["type"] for m in received].count("error") == 8
    robot = [m for m in received if m["type"] == "robot_frame"]
    assert [m["index"] for m in robot] == list(range(8))
    ref = open_stream(g1, lookahead=2, precision="float32")
    want = [f for i in range(8) for f in ref.push(KP[i].round(6))] + ref.flush()
    np.testing.assert_allclose(np.array([m["dof_pos"] for m in robot]), np.stack([f.dof_pos for f in want]),
                               atol=1e-4)
    assert proc.poll() is None


def test_real_server_survives_a_malformed_mix_and_its_memory_stays(server):
    """2000 datagrams (10 000 in the slow test below), every 50th a valid frame, the rest the listed cases (huge
    numbers, deep nesting, ×1e300 and ×1e39 frames, an index jump of 10⁷, another sender's end, no token, ...) and
    random bytes: each bad one gets one error reply, every valid frame comes back once as a finite robot frame, and
    the server's RSS grows by less than 20 MB after the first 100."""
    proc, c, _ = server
    rss_100, rss_end = _survive(proc, c, 2000)
    print(f"server RSS after 100 datagrams {rss_100} kB, after 2000 {rss_end} kB")
    assert rss_end - rss_100 < 20 * 1024, (rss_100, rss_end)


@pytest.mark.slow
def test_real_server_survives_10000_datagrams(tmp_path):
    with _real_server(tmp_path) as (proc, c):
        rss_100, rss_end = _survive(proc, c, 10_000)
    print(f"server RSS after 100 datagrams {rss_100} kB, after 10 000 {rss_end} kB")
    assert rss_end - rss_100 < 20 * 1024, (rss_100, rss_end)


def test_real_server_killed_leaves_the_frames_it_sent(server, g1):
    """--out: kill -9 the server mid-stream; the stream's journal holds every robot frame it sent, as sent (the
    streams ended before are in their .npz files)."""
    proc, c, tmp = server
    for i in range(10):
        c.frame(i, KP[i], stream="crash")
    sent = [m for m in c.sync() if m["type"] == "robot_frame"]
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert len(sent) == 8
    journals = list(tmp.glob("g1*.jsonl"))
    assert len(journals) == 1 and not journals[0].with_suffix(".npz").exists()
    motion = load_journal(journals[0])
    assert motion.robot == ROBOT and motion.joint_names == tuple(g1.joint_names) and motion.fps == 30.0
    np.testing.assert_array_equal(motion.dof_pos, np.array([m["dof_pos"] for m in sent], np.float32))
    np.testing.assert_array_equal(motion.root_quat, np.array([m["root_quat"] for m in sent], np.float32))
    done = sorted(tmp.glob("g1*.npz"))
    assert done and all(np.load(p)["dof_pos"].shape[1] == g1.dof for p in done)


def test_cli_help_states_the_server_defaults():
    """--help names the defaults without importing the stream package; they are transport's."""
    import argparse

    from br_sdk.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help for a in sub.choices["stream"]._actions}
    assert f"(default {transport.MAX_SESSIONS})" in helps["max_sessions"]
    assert f"(default {transport.SESSION_TIMEOUT_S:g})" in helps["session_timeout"]
    assert f"(default {transport.MAX_GAP_S:g})" in helps["max_gap"]
    assert transport.TOKEN_ENV in helps["token"]
