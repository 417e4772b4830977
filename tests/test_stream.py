"""br_sdk.stream: the streamed decoder against offline decoding of the same clip, the latency contract, bad frames,
and the UDP server and a client in two processes on 127.0.0.1."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from br_sdk.human.generator import generate_clip
from br_sdk.human.loader import resample
from br_sdk.human.npz import joints_to_keypoints
from br_sdk.human.skeletons import JOINT_SKELETONS
from br_sdk.retargeting.decoder import load_decoder
from br_sdk.robots.registry import get_robot
from br_sdk.stream import StreamError, StreamOptions, frames_to_motion
from br_sdk.stream import open as open_stream
from br_sdk.stream.transport import human_message

ROBOT = "unitree_g1"


@pytest.fixture(scope="module")
def g1():
    return get_robot(ROBOT)


@pytest.fixture(scope="module")
def exact_decoder(g1):
    """float32 (no bfloat16 rounding) and no Gauss-Newton stage: the network alone, which streaming reproduces."""
    return load_decoder(ROBOT, g1, precision="float32", keyframe_steps=0)


@pytest.fixture(scope="module")
def clip():
    return generate_clip("walk_turn", seed=3, duration=1.4)


def _stream(session, keypoints):
    frames = []
    for kp in keypoints:
        frames += session.push(kp)
    return frames + session.flush()


def test_stream_with_full_context_equals_offline_network(g1, exact_decoder, clip):
    """With lookahead = the temporal module's future span and the clip's statistics, every streamed frame is the
    offline network's output for that frame (predict without smoothing), computed over the whole clip at once."""
    past, future = exact_decoder.temporal_span
    assert (past, future) == (7, 7)  # kernel 3, dilations 1, 2, 4, centred
    pos, quat, q = exact_decoder.predict(clip.keypoints, clip.fps, smooth=0.0)
    s = open_stream(g1, fps=clip.fps, lookahead=future, decoder=exact_decoder, calibration=clip.keypoints,
                    options=StreamOptions(smoothing=0.0))
    rm = frames_to_motion(_stream(s, clip.keypoints), g1, clip.fps)
    assert rm.num_frames == clip.num_frames
    np.testing.assert_allclose(rm.dof_pos, q, atol=5e-4)
    np.testing.assert_allclose(rm.root_pos, pos, atol=5e-5)
    np.testing.assert_allclose(np.abs((rm.root_quat * quat).sum(1)), 1.0, atol=1e-5)
    # with less lookahead the newest frames are padded as at a clip's end: close, not equal
    s0 = open_stream(g1, fps=clip.fps, lookahead=0, decoder=exact_decoder, calibration=clip.keypoints)
    d0 = np.abs(frames_to_motion(_stream(s0, clip.keypoints), g1, clip.fps).dof_pos - q).max()
    assert 1e-3 < d0 < 0.5


def test_stream_resamples_in_and_out(g1, exact_decoder):
    """A 60 fps stream is resampled to the model's 30 fps on the way in (as Decoder.decode does) and back by a
    Catmull-Rom cubic through the model frames: equal to predict on the model frames and to that cubic, computed
    here from predict's frames, in between; close to decode's natural spline."""
    clip60 = generate_clip("arm_swings", seed=2, duration=1.0, fps=60.0)
    kp30 = resample(clip60.keypoints, 60.0, 30.0)[0].astype(np.float32)
    _, _, q = exact_decoder.predict(kp30, 30.0, smooth=0.0)
    s = open_stream(g1, fps=60.0, lookahead=20, decoder=exact_decoder, calibration=kp30,
                    options=StreamOptions(smoothing=0.0))
    rm = frames_to_motion(_stream(s, clip60.keypoints), g1, 60.0)
    assert rm.num_frames == clip60.num_frames
    np.testing.assert_allclose(rm.dof_pos[::2], q[:len(rm.dof_pos[::2])], atol=5e-4)
    k = np.arange(len(q) - 1)
    p0, p1, p2, p3 = (q[np.clip(k + d, 0, len(q) - 1)] for d in (-1, 0, 1, 2))
    mid = 0.5 * (2 * p1 + 0.5 * (p2 - p0) + 0.25 * (2 * p0 - 5 * p1 + 4 * p2 - p3) + 0.125 * (3 * (p1 - p2) + p3 - p0))
    lo, hi = (b.numpy() for b in g1.clamp_bounds())
    np.testing.assert_allclose(rm.dof_pos[1::2][:len(mid)], np.clip(mid, lo, hi), atol=5e-4)
    assert np.abs(rm.dof_pos - exact_decoder.decode(clip60).dof_pos).max() < 0.05


@pytest.mark.parametrize("lookahead", [0, 3])
def test_each_frame_comes_back_exactly_lookahead_frames_late(g1, exact_decoder, clip, lookahead):
    s = open_stream(g1, fps=clip.fps, lookahead=lookahead, decoder=exact_decoder)
    for n, kp in enumerate(clip.keypoints[:12]):
        out = s.push(kp)
        if n < lookahead:
            assert out == []
        else:
            assert [f.index for f in out] == [n - lookahead]
            assert out[0].time == pytest.approx((n - lookahead) / clip.fps)
            assert out[0].dof_pos.shape == (g1.dof,) and out[0].root_quat.shape == (4,)
            assert np.linalg.norm(out[0].root_quat) == pytest.approx(1.0, abs=1e-5)
    assert [f.index for f in s.flush()] == list(range(12 - lookahead, 12))
    with pytest.raises(StreamError):
        s.push(clip.keypoints[0])


def test_bad_frames_are_refused_and_the_session_goes_on(g1, exact_decoder, clip):
    s = open_stream(g1, fps=30, lookahead=1, decoder=exact_decoder)
    ref = open_stream(g1, fps=30, lookahead=1, decoder=exact_decoder)
    bad = clip.keypoints[1].copy()
    bad[3, 0] = np.nan
    got = s.push(clip.keypoints[0]) + ref.push(clip.keypoints[0])
    for frame in (bad, np.zeros((17, 3)), "x", [[1, 2]]):
        with pytest.raises(StreamError):
            s.push(frame)
    for options in (StreamOptions(smoothing=-1.0), StreamOptions(stats_frames=0), StreamOptions(threads=0)):
        with pytest.raises(StreamError, match="options"):
            open_stream(g1, decoder=exact_decoder, options=options)
    with pytest.raises(StreamError, match="lookahead"):
        open_stream(g1, lookahead=-1, decoder=exact_decoder)
    assert s.frames_in == 1
    a, b = s.push(clip.keypoints[1]), ref.push(clip.keypoints[1])
    assert got == [] and a[0].index == b[0].index == 0
    np.testing.assert_array_equal(a[0].dof_pos, b[0].dof_pos)


def test_source_joints_with_a_skeleton(g1, exact_decoder):
    """smpl24 joints pushed with skeleton='smpl24' give the same robot frames as their 18 keypoints."""
    n = JOINT_SKELETONS["smpl24"].num_joints
    rng = np.random.default_rng(0)
    clip = generate_clip("squat", seed=1, duration=0.5)
    joints = np.zeros((clip.num_frames, n, 3))
    joints[:] = rng.normal(0, 0.3, (n, 3))  # joints the 18 keypoints do not use stay put
    idx = list(JOINT_SKELETONS["smpl24"].indices)
    joints[:, idx] = clip.keypoints
    kp = joints_to_keypoints(joints, "smpl24")
    a = _stream(open_stream(g1, lookahead=2, decoder=exact_decoder, skeleton="smpl24"), joints)
    b = _stream(open_stream(g1, lookahead=2, decoder=exact_decoder), kp)
    np.testing.assert_array_equal(np.stack([f.dof_pos for f in a]), np.stack([f.dof_pos for f in b]))


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_udp_server_and_client_in_two_processes(g1, clip, tmp_path):
    """`br-sdk stream --listen` in a child process; this process sends a hello, one bad message and 24 frames, and
    gets an error reply and 24 robot frames equal to an in-process session's."""
    listen, back = _free_port(), _free_port()
    n, lookahead = 24, 2
    out = tmp_path / "udp.npz"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    server = subprocess.Popen(
        [sys.executable, "-m", "br_sdk.cli", "stream", "--robot", ROBOT, "--listen", f"udp://127.0.0.1:{listen}",
         "--send", f"udp://127.0.0.1:{back}", "--lookahead", str(lookahead), "--max-frames", str(n),
         "--idle-timeout", "30", "--precision", "float32", "--out", str(out), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", back))
    sock.settimeout(0.5)
    try:
        deadline = time.monotonic() + 60
        hello = None
        while hello is None and time.monotonic() < deadline and server.poll() is None:
            sock.sendto(b'{"type": "hello"}', ("127.0.0.1", listen))
            try:
                hello = json.loads(sock.recv(65507))
            except TimeoutError:
                continue
        assert hello is not None, server.stderr.read() if server.poll() is not None else "no hello from the server"
        assert hello["robot"] == ROBOT and hello["lookahead"] == lookahead and len(hello["joint_names"]) == g1.dof
        sock.sendto(b'{"index": 0, "keypoints": [[1, 2, 3]]}', ("127.0.0.1", listen))
        err = json.loads(sock.recv(65507))
        assert err["type"] == "error" and err["index"] == 0 and "18, 3" in err["error"]
        received = []
        for i in range(n):
            sock.sendto(human_message(i, clip.keypoints[i], t=100.0 + i), ("127.0.0.1", listen))
        sock.settimeout(5.0)
        while len(received) < n:
            received.append(json.loads(sock.recv(65507)))
        rc = server.wait(timeout=30)
    finally:
        sock.close()
        if server.poll() is None:
            server.kill()
    stdout = server.stdout.read()
    assert rc == 0, server.stderr.read()
    summary = json.loads(stdout)
    assert summary["frames_in"] == n and summary["frames_out"] == n and summary["errors"] == 1
    assert [m["index"] for m in received] == list(range(n))
    assert all(m["type"] == "robot_frame" and m["input_time"] == pytest.approx(100.0 + m["index"]) for m in received)
    ref = _stream(open_stream(g1, fps=30, lookahead=lookahead, precision="float32"), clip.keypoints[:n])
    np.testing.assert_allclose(np.array([m["dof_pos"] for m in received]), np.stack([f.dof_pos for f in ref]),
                               atol=1e-4)
    saved = np.load(out)
    assert saved["dof_pos"].shape == (n, g1.dof)


def test_causal_ground_correction_puts_contact_feet_on_the_floor(g1, exact_decoder):
    """A human floating 3 cm above the floor: without the correction the robot's contact soles float with it; with
    StreamOptions(ground=True) they come down to the floor (checked on the robot's own FK sole points)."""
    clip = generate_clip("walk", seed=4, duration=2.2)
    kp = clip.keypoints + np.array([0.0, 0.0, 0.03], np.float32)
    lowest = []
    for ground in (False, True):
        s = open_stream(g1, lookahead=2, decoder=exact_decoder, options=StreamOptions(ground=ground))
        rm = frames_to_motion(_stream(s, kp), g1, clip.fps)
        soles = g1.soles(rm.root_pos, rm.root_quat, rm.dof_pos)[..., 2]
        ns = g1.sole_counts[0]
        low = np.minimum(soles[:, :ns].min(1), soles[:, ns:].min(1))[20:]  # after the filter settled
        lowest.append(np.median(low))
    assert lowest[0] > 0.02  # floating
    assert abs(lowest[1]) < 0.4 * lowest[0]


def test_output_smoothing_matches_offline_smoothing_at_full_context(g1, exact_decoder, clip):
    """With smoothing on, every frame is the Gaussian (σ, nearest at the ends) of the network's frames: equal to
    predict with the same σ when each frame is first computed with its full future (lookahead ≥ span + radius), and
    smoother than without smoothing."""
    sigma = 0.6
    future = exact_decoder.temporal_span[1]
    pos, _, q = exact_decoder.predict(clip.keypoints, clip.fps, smooth=sigma)
    s = open_stream(g1, lookahead=future + 3, decoder=exact_decoder, calibration=clip.keypoints,
                    options=StreamOptions(smoothing=sigma))
    rm = frames_to_motion(_stream(s, clip.keypoints), g1, clip.fps)
    np.testing.assert_allclose(rm.dof_pos, q, atol=5e-4)
    np.testing.assert_allclose(rm.root_pos, pos, atol=5e-5)
    from br_sdk.evaluation.scores import evaluate

    raw = open_stream(g1, lookahead=4, decoder=exact_decoder, options=StreamOptions(smoothing=0.0))
    smooth = open_stream(g1, lookahead=4, decoder=exact_decoder)
    assert smooth.sigma > 0 and open_stream(g1, lookahead=0, decoder=exact_decoder).sigma == 0
    jitter = [evaluate(frames_to_motion(_stream(x, clip.keypoints), g1, 30), clip, g1)["jitter_10m_s3"]
              for x in (raw, smooth)]
    assert jitter[1] < 0.93 * jitter[0]


def test_causal_clearance_keeps_limbs_apart_and_above_the_floor(g1, exact_decoder):
    """G1's hands sit in its hips on a generated reach and its feet 2 cm under the floor when the human is lowered:
    with StreamOptions(clearance=True) every streamed frame passes playback's checks, and the frames that needed
    nothing are the plain stream's."""
    from br_sdk.evaluation.playback import kinematic_checks

    clip = generate_clip("reach", seed=2, duration=2.0)
    kp = clip.keypoints - np.array([0.0, 0.0, 0.02], np.float32)
    out = {}
    for clearance in (False, True):
        s = open_stream(g1, lookahead=2, decoder=exact_decoder, options=StreamOptions(clearance=clearance))
        out[clearance] = frames_to_motion(_stream(s, kp), g1, clip.fps)
    before, after = kinematic_checks(out[False], g1), kinematic_checks(out[True], g1)
    assert before["penetration_frames"] + before["self_collision_frames"] > 10
    assert after["penetration_frames"] == 0 and after["self_collision_frames"] == 0
    same = np.abs(out[True].dof_pos - out[False].dof_pos).max(1) == 0
    assert same.any()
