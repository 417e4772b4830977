"""``br-sdk bench --stream``: per-frame latency of :mod:`br_sdk.stream` (push → robot frame), per lookahead, on a
generated motion (30 fps). Accuracy against offline decoding: ``benchmarks/bench_stream.py``."""
from __future__ import annotations

import numpy as np

from br_sdk.core.motion_types import HumanMotion
from br_sdk.human.generator import generate_clip
from br_sdk.retargeting.decoder import load_decoder
from br_sdk.robots.registry import resolve_robot
from br_sdk.stream.runner import WARMUP_FRAMES, PushTimer
from br_sdk.stream.session import StreamSession
from br_sdk.stream.session import open as open_stream


def stream_latency(session: StreamSession, keypoints: np.ndarray, warmup: int = WARMUP_FRAMES
                   ) -> tuple[list, np.ndarray, np.ndarray]:
    """Push every frame of ``keypoints`` [T, 18, 3] (m); (robot frames incl. the flushed ones, wall-clock and CPU
    (this thread) times in ms of the pushes after ``warmup`` that returned a frame: :class:`PushTimer`, the timer of
    ``br-sdk stream``)."""
    timer, frames = PushTimer(warmup), []
    for kp in keypoints:
        frames += timer.push(session, kp)
    return frames + session.flush(), np.asarray(timer.wall), np.asarray(timer.cpu)


def bench_stream(robot: str = "unitree_g1", lookaheads: tuple[int, ...] = (0, 4), seconds: float = 20.0,
                 seed: int = 3, precision: str = "auto") -> dict:
    """Latency p50/p99 (ms, wall clock and this thread's CPU time) per lookahead on one generated clip
    (``by_lookahead``; ``delay_ms`` = L / fps on top); ``stream_p50_ms`` / ``stream_p99_ms`` are the largest
    wall-clock ones over ``lookaheads`` (by default L = 0 and 4)."""
    emb = resolve_robot(robot)
    clip: HumanMotion = generate_clip("walk_turn", seed=seed, duration=seconds)
    dec = load_decoder(emb.name, emb, precision=precision)
    doc: dict = {"robot": emb.name, "frames": clip.num_frames, "fps": clip.fps, "precision": dec.active_precision,
                 "warmup_frames": WARMUP_FRAMES, "by_lookahead": {}}
    for L in lookaheads:
        _, t, c = stream_latency(open_stream(emb, fps=clip.fps, lookahead=L, decoder=dec), clip.keypoints)
        row = {"p50_ms": float(np.percentile(t, 50)), "p99_ms": float(np.percentile(t, 99)),
               "max_ms": float(t.max()), "cpu_p50_ms": float(np.percentile(c, 50)),
               "cpu_p99_ms": float(np.percentile(c, 99)), "delay_ms": 1e3 * L / clip.fps}
        doc["by_lookahead"][str(L)] = row
    doc["stream_p50_ms"] = max(r["p50_ms"] for r in doc["by_lookahead"].values())
    doc["stream_p99_ms"] = max(r["p99_ms"] for r in doc["by_lookahead"].values())
    return doc
