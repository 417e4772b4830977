"""IK throughput: frames/s of per-frame mink IK (br_sdk.retargeting.ik) on a generated motion, one process.

    python benchmarks/bench_ik.py [--robot unitree_g1] [--minutes 1.0] [--fps 30] [--seed 0]

Prints one JSON document: frames, seconds, frames/s, IK residual (mm), iterations/frame, frames that hit the
iteration cap, and the MAMPJPE/Fail65/Fail100/Jitter/Accel of the result (br_sdk.evaluate). Each generated clip
is solved on its own (cold start on its first frame), as `br-sdk retarget` would.
"""
from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="unitree_g1")
    ap.add_argument("--minutes", type=float, default=1.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import mink  # noqa: F401  (import cost outside the timing)

    from br_sdk.evaluation.scores import evaluate
    from br_sdk.human.generator import generate_motions
    from br_sdk.retargeting import ik
    from br_sdk.robots.registry import get_robot

    emb = get_robot(args.robot)
    clips = generate_motions(args.minutes, seed=args.seed, fps=args.fps)
    solver = ik.IKSolver(emb)
    frames, seconds, capped, iters, resid, metrics = 0, 0.0, 0, [], [], []
    for clip in clips:
        t0 = time.perf_counter()
        res = ik.solve_keypoints(emb, ik.ik_targets(clip, emb), clip.fps, solver=solver)
        seconds += time.perf_counter() - t0
        frames += clip.num_frames
        capped += int(res.hit_cap.sum())
        iters.append(res.iterations)
        resid.append(res.residual_m)
        metrics.append((clip.num_frames, evaluate(res.motion, clip, emb)))
    keys = ("mampjpe_mm", "fail65_pct", "fail100_pct", "jitter_10m_s3", "accel_mm_frame2")
    w = np.array([n for n, _ in metrics], dtype=float)
    print(json.dumps({
        "robot": emb.name, "clips": len(clips), "frames": frames, "fps": args.fps, "seconds": round(seconds, 3),
        "frames_per_s": round(frames / seconds, 1), "solver": solver.solver,
        "iterations_mean": float(np.concatenate(iters).mean()), "cap_hit_frames": capped,
        "ik_residual_mm_mean": float(1000 * np.concatenate(resid).mean()),
        "metrics_frame_weighted": {k: float(np.average([m[k] for _, m in metrics], weights=w)) for k in keys},
        "cpu": platform.processor() or platform.machine(), "python": platform.python_version(),
    }, indent=2))


if __name__ == "__main__":
    main()
