"""Exec SR, Exec MAMPJPE and the feasibility percentiles per robot and method (issue table of docs/execution.md).

    python benchmarks/bench_exec.py [--robots NAME ...] [--methods ik decoder decoder+refine ...] [--bvh DIR]
                                    [--seed 1] [--out F.json]

Motions: generated walk and walk_turn (20 s), squat and reach (12 s) (``generate_clip(kind, seed)``, 30 fps) and
every BVH file in ``--bvh`` (default ``../shared/motions/bvh``). Each is retargeted by ``br_sdk.retarget`` as a user
calls it (clearance and planted feet on; a method is ``ik`` or ``decoder`` with ``+refine``, ``+balance``,
``+noplant``, ``+physics`` as wanted: benchmarks/_motions.py), then ``br_sdk.physics.feasibility`` (residual
force / moment and torque ratio p95) and
``br_sdk.physics.tracker.execute_clips`` (600-frame clips; per clip success, frames executed, failure) run on it.
Prints one Markdown table per robot (motions × methods) and the Exec SR over all clips per robot and method; writes
every row to ``--out``. Slow: about a minute per robot and method on a 2-core CPU.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

KINDS = {"walk": 20.0, "walk_turn": 20.0, "squat": 12.0, "reach": 12.0}


def main() -> int:
    import numpy as np
    from _motions import SHARED_BVH, bvh_motions, method_options

    import br_sdk
    from br_sdk.human.generator import generate_clip
    from br_sdk.physics.feasibility import feasibility
    from br_sdk.physics.tracker import execute_clips
    from br_sdk.retargeting.pipeline import Retargeter

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="*")
    ap.add_argument("--methods", nargs="*", default=["ik", "decoder", "decoder+refine"])
    ap.add_argument("--bvh", type=Path, default=SHARED_BVH)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    motions = {k: generate_clip(k, seed=args.seed, duration=s) for k, s in KINDS.items()} | bvh_motions(args.bvh)
    rows = []
    for robot in args.robots or br_sdk.list_robots():
        emb = br_sdk.get_robot(robot)
        for method in args.methods:
            rt = Retargeter(emb, method_options(method))
            for name, motion in motions.items():
                rm, _ = rt.run(motion)
                fz = feasibility(rm, emb).summary()
                ex = execute_clips(rm, emb)
                row = {"robot": robot, "method": method, "motion": name, "frames": motion.num_frames,
                       "feasible": fz["feasible"], "residual_force_p95": fz["residual_force_p95"],
                       "residual_moment_p95": fz["residual_moment_p95"], "torque_ratio_p95": fz["torque_ratio_p95"],
                       "clips": [{k: c[k] for k in ("start", "frames", "success", "executed", "mampjpe_mm",
                                                    "failure")} for c in ex["clips"]]}
                rows.append(row)
                print(json.dumps(row, default=float), file=sys.stderr, flush=True)
                if args.out:
                    args.out.write_text(json.dumps(rows, indent=1, default=float))

    def cell(r: dict) -> str:
        ok = [c for c in r["clips"] if c["success"]]
        sr = 100.0 * len(ok) / len(r["clips"])
        mm = f", {np.mean([c['mampjpe_mm'] for c in ok]):.1f} mm" if ok else ""
        first = next((c for c in r["clips"] if not c["success"]), None)
        why = f" ({first['executed']}/{first['frames']} {first['failure']['reason']})" if first and not ok else ""
        return (f"{sr:.0f} %{mm}{why}; F {r['residual_force_p95']:.2f} M {r['residual_moment_p95']:.2f} "
                f"τ {r['torque_ratio_p95']:.2f}")

    by_robot = defaultdict(dict)
    for r in rows:
        by_robot[r["robot"]][(r["motion"], r["method"])] = r
    for robot, cells in by_robot.items():
        print(f"\n{robot}\n\n| motion | " + " | ".join(args.methods) + " |\n|---|" + "---|" * len(args.methods))
        for name in motions:
            print(f"| {name} | " + " | ".join(cell(cells[(name, m)]) for m in args.methods) + " |")
        total = []
        for m in args.methods:
            clips = [c for name in motions for c in cells[(name, m)]["clips"]]
            ok = [c for c in clips if c["success"]]
            mm = f", {np.mean([c['mampjpe_mm'] for c in ok]):.1f} mm" if ok else ""
            total.append(f"{100.0 * len(ok) / len(clips):.0f} % of {len(clips)}{mm}")
        print("| **Exec SR, all clips** | " + " | ".join(total) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
