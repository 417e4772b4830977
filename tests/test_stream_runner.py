"""br_sdk.stream.runner: a motion file streamed end to end (what ``br-sdk stream FILE`` runs) against an in-process
session of the same clip, the push timer's warm-up, and the errors that name run_stream's parameters while the CLI's
line names its flags."""
from __future__ import annotations

import json
import socket

import numpy as np
import pytest

from br_sdk.core.errors import BrSdkError
from br_sdk.core.motion_types import RobotMotion
from br_sdk.human.generator import generate_clip
from br_sdk.stream import open as open_stream
from br_sdk.stream.runner import WARMUP_FRAMES, PushTimer, run_stream

ROBOT = "unitree_g1"


@pytest.fixture(scope="module")
def clip_file(tmp_path_factory):
    clip = generate_clip("walk", seed=1, duration=1.2)
    path = tmp_path_factory.mktemp("clip") / "walk.npz"
    np.savez(path, keypoints=clip.keypoints, fps=np.float64(clip.fps))
    return clip, path


def test_a_file_streamed_is_the_sessions_frames_sent_and_saved(clip_file, tmp_path):
    clip, path = clip_file
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    out = tmp_path / "robot.npz"
    try:
        doc = run_stream(ROBOT, path, lookahead=2, send=f"udp://127.0.0.1:{rx.getsockname()[1]}", out=out,
                         precision="float32")
        sent = [json.loads(rx.recv(65507)) for _ in range(doc["frames_out"])]
    finally:
        rx.close()
    session = open_stream(ROBOT, fps=clip.fps, lookahead=2, precision="float32")
    ref = [f for kp in clip.keypoints for f in session.push(kp)] + session.flush()
    assert doc["frames_in"] == clip.num_frames == doc["frames_out"] == len(ref) and doc["out"] == str(out)
    saved = RobotMotion.load(out)
    np.testing.assert_allclose(saved.dof_pos, np.stack([f.dof_pos for f in ref]), atol=1e-5)
    assert [m["index"] for m in sent] == list(range(clip.num_frames))
    np.testing.assert_allclose(np.array([m["dof_pos"] for m in sent]), saved.dof_pos, atol=1e-5)
    assert 0 < doc["latency_p50_ms"] <= doc["latency_p99_ms"]


class _Delayed:
    """A session whose push returns one frame from push ``lag`` on (as a lookahead of ``lag`` does)."""

    def __init__(self, lag: int) -> None:
        self.lag, self.n = lag, 0

    def push(self, kp):
        self.n += 1
        return [self.n] if self.n > self.lag else []


def test_push_timer_counts_the_pushes_after_the_warm_up_that_returned_a_frame():
    timer = PushTimer()
    session = _Delayed(lag=4)
    frames = [f for _ in range(WARMUP_FRAMES + 10) for f in timer.push(session, None)]
    assert len(frames) == WARMUP_FRAMES + 6 and len(timer.wall) == len(timer.cpu) == 10
    short = PushTimer()  # too short for the warm-up: the pushes that returned a frame
    session = _Delayed(lag=4)
    for _ in range(10):
        short.push(session, None)
    assert short.wall == [] and short.percentiles()[1] >= short.percentiles()[0] >= 0


@pytest.mark.parametrize("kwargs, field, flag", [
    ({"lookahead": -1}, "lookahead", "--lookahead"),
    ({"out": "robot.csv"}, "out", "--out"),
    ({"send": "tcp://127.0.0.1:9"}, "send", "--send"),
])
def test_errors_name_the_parameter_and_the_cli_names_the_flag(clip_file, tmp_path, capsys, kwargs, field, flag):
    from br_sdk.cli import main

    _, path = clip_file
    with pytest.raises(BrSdkError) as e:
        run_stream(ROBOT, path, **{k: str(tmp_path / v) if k == "out" else v for k, v in kwargs.items()})
    assert e.value.field == field
    cli = {"lookahead": ["--lookahead", "-1"], "out": ["--out", str(tmp_path / "robot.csv")],
           "send": ["--send", "tcp://127.0.0.1:9"]}[field]
    assert main(["stream", str(path), "--robot", ROBOT, *cli]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert f" {flag}: " in err or err.startswith(f"error: {flag}: ")


def test_no_source_names_the_cli_input(capsys):
    from br_sdk.cli import main

    with pytest.raises(BrSdkError) as e:
        run_stream(ROBOT)
    assert e.value.field == "source"
    assert main(["stream", "--robot", ROBOT]) == 2
    assert capsys.readouterr().err.startswith("error: INPUT: give a motion file")
