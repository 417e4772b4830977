"""Physics-stage throughput on one robot: feasibility frames/s and the tracker's real-time factor, in one run.

    python benchmarks/bench_physics.py [--robot unitree_g1] [--seconds 20] [--exec-seconds 10] [--repeats 3] [--json]

Motions: generated walking, turning, squatting and reaching clips (``br_sdk.human.generator``, seed 0, 30 fps),
retargeted by IK (timed outside the benchmark). Feasibility (:func:`br_sdk.physics.feasibility.feasibility`) is
timed warm (one untimed call first: numba compiles its polygon code on first use) as the best of ``--repeats``
passes over all clips, contact schedule included. The tracker (:func:`br_sdk.physics.tracker.execute`, when
installed) executes the first ``--exec-seconds`` of each clip once; its real-time factor is simulated seconds per
wall-clock second of the simulation loop (> 1: faster than real time), summed over the clips. Clips that fail end
early and count with the time they ran.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import time

KINDS = ("walk", "walk_turn", "squat", "reach")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="unitree_g1")
    ap.add_argument("--seconds", type=float, default=20.0, help="length of each generated clip (s)")
    ap.add_argument("--exec-seconds", type=float, default=10.0, help="seconds of each clip the tracker executes")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true", help="one JSON document (default: a short table)")
    args = ap.parse_args()

    import br_sdk
    from br_sdk.core.motion_types import RobotMotion
    from br_sdk.human.generator import generate_clip
    from br_sdk.physics.feasibility import feasibility
    from br_sdk.robots.registry import get_robot

    emb = get_robot(args.robot)
    motions = [br_sdk.retarget(generate_clip(k, seed=0, duration=args.seconds), emb, method="ik") for k in KINDS]
    frames = sum(m.num_frames for m in motions)
    feasibility(motions[0], emb)  # warm-up
    best = float("inf")
    reports = []
    for _ in range(max(1, args.repeats)):
        t0 = time.perf_counter()
        reports = [feasibility(m, emb) for m in motions]
        best = min(best, time.perf_counter() - t0)
    doc: dict = {
        "robot": emb.name, "clips": list(KINDS), "clip_seconds": args.seconds, "frames": frames,
        "feasibility_seconds": round(best, 4), "feasibility_frames_per_s": round(frames / best, 1),
        "feasible": {k: r.feasible for k, r in zip(KINDS, reports, strict=True)},
    }
    try:
        tracker = importlib.import_module("br_sdk.physics.tracker")
    except ModuleNotFoundError:
        tracker = None
    if tracker is not None and hasattr(tracker, "execute"):
        sim, wall, per = 0.0, 0.0, {}
        for k, m in zip(KINDS, motions, strict=True):
            n = min(m.num_frames, max(2, round(args.exec_seconds * m.fps)))
            part = RobotMotion(m.root_pos[:n], m.root_quat[:n], m.dof_pos[:n], m.fps, m.joint_names, m.robot,
                               m.spec_sha256)
            res = tracker.execute(part, emb)
            sim += res.sim_seconds
            wall += res.wall_seconds
            per[k] = {"success": res.success, "frames": res.frames, "realtime_factor": round(res.realtime_factor, 3)}
        doc |= {"tracker_sim_seconds": round(sim, 3), "tracker_wall_seconds": round(wall, 3),
                "tracker_realtime_factor": round(sim / wall, 3) if wall > 0 else None, "tracker_clips": per}
    else:
        doc["tracker_realtime_factor"] = None
    doc |= {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "python": platform.python_version()}
    if args.json:
        print(json.dumps(doc, indent=2))
        return
    print(f"{emb.name}: feasibility {doc['feasibility_frames_per_s']:.0f} frames/s ({frames} frames, best of "
          f"{args.repeats})")
    if doc["tracker_realtime_factor"] is not None:
        print(f"tracker: {doc['tracker_realtime_factor']:.2f}× real time ({doc['tracker_sim_seconds']:.1f} s simulated "
              f"in {doc['tracker_wall_seconds']:.1f} s)")
    else:
        print("tracker: not installed")


if __name__ == "__main__":
    main()
