"""Exec SR, Exec MAMPJPE, feasibility and support-sole figures per robot and method (docs/execution.md).

    python benchmarks/bench_exec.py [--robots NAME ...] [--methods ik decoder+full decoder+distilled ...]
                                    [--bvh DIR] [--seed 1] [--out F.json]

Motions: generated walk and walk_turn (20 s), squat and reach (12 s) (``generate_clip(kind, seed)``, 30 fps) and
every BVH file in ``--bvh`` (default ``../shared/motions/bvh``). Each is retargeted by ``br_sdk.retarget`` as a user
calls it (clearance and planted feet on; a method is ``ik`` or ``decoder`` with ``+refine``, ``+balance``,
``+noplant``, ``+physics`` as wanted: benchmarks/_motions.py), then ``br_sdk.physics.feasibility`` (residual
force / moment and torque ratio p95) and
``br_sdk.physics.tracker.execute_clips`` (600-frame clips; per clip success, frames executed, failure) run on it.
A clip whose human relies on support other than the floor (:func:`br_sdk.human.contacts.relies_on_other_support`:
both feet more than 0.1 m above the floor for more than 0.5 s at a stretch: hanging, climbing, sitting on a prop) is
executed and listed but left out of Exec SR. Support-sole tilt and speed
(:func:`br_sdk.evaluation.metrics.support_sole_metrics`) are pooled over the support frames of every motion.
Prints one Markdown table per robot (motions × methods), then one summary table (robot × method: Exec SR, Exec
MAMPJPE, clips feasible, F p95 median, tilt median / p90, sole speed median); writes every row to ``--out``. Slow:
about a minute per robot and method on a 2-core CPU.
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
    from _motions import SHARED_BVH, bvh_motions, method_options, run_and_execute

    import br_sdk
    from br_sdk.evaluation.metrics import sole_speed, sole_tilt_deg, support_sole_metrics
    from br_sdk.human.contacts import relies_on_other_support
    from br_sdk.human.generator import generate_clip
    from br_sdk.retargeting.pipeline import Retargeter

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="*")
    ap.add_argument("--methods", nargs="*", default=["ik", "decoder+full", "decoder+distilled"])
    ap.add_argument("--bvh", type=Path, default=SHARED_BVH)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    motions = {k: generate_clip(k, seed=args.seed, duration=s) for k, s in KINDS.items()} | bvh_motions(args.bvh)
    rows = []
    pooled_soles = defaultdict(lambda: ([], []))  # (robot, method) → (tilts, speeds) over every support frame
    for robot in args.robots or br_sdk.list_robots():
        emb = br_sdk.get_robot(robot)
        for method in args.methods:
            rt = Retargeter(emb, method_options(method))
            for name, motion in motions.items():
                rm, fz, ex = run_and_execute(rt, emb, motion)
                soles = emb.soles(rm.root_pos, rm.root_quat, rm.dof_pos).astype(np.float64)
                nl = emb.sole_counts[0]
                support = rm.extras.get("support")
                sole = {}
                if support is not None:
                    support = np.asarray(support, bool)
                    sole = support_sole_metrics(soles[:, :nl], soles[:, nl:], support, rm.fps)
                    for f, pts in enumerate((soles[:, :nl], soles[:, nl:])):
                        pooled_soles[(robot, method)][0].append(sole_tilt_deg(pts)[support[:, f]])
                        pooled_soles[(robot, method)][1].append(sole_speed(pts, support[:, f], rm.fps))
                clips = []
                for c in ex["clips"]:
                    a = round(c["start"] * motion.fps / rm.fps)
                    b = round((c["start"] + c["frames"]) * motion.fps / rm.fps)
                    clips.append({k: c[k] for k in ("start", "frames", "success", "executed", "mampjpe_mm", "failure")}
                                 | {"excluded": relies_on_other_support(motion.keypoints, motion.fps,
                                                                       frames=slice(a, b))})
                row = {"robot": robot, "method": method, "motion": name, "frames": motion.num_frames,
                       "feasible": fz["feasible"], "residual_force_p95": fz["residual_force_p95"],
                       "residual_moment_p95": fz["residual_moment_p95"], "torque_ratio_p95": fz["torque_ratio_p95"],
                       "sole": sole, "clips": clips}
                rows.append(row)
                print(json.dumps(row, default=float), file=sys.stderr, flush=True)
                if args.out:
                    args.out.write_text(json.dumps(rows, indent=1, default=float))

    def counted(clips: list[dict]) -> list[dict]:
        return [c for c in clips if not c["excluded"]]

    def cell(r: dict) -> str:
        if not counted(r["clips"]):
            return f"excluded (other support); {sum(c['executed'] for c in r['clips'])} frames executed"
        ok = [c for c in counted(r["clips"]) if c["success"]]
        sr = 100.0 * len(ok) / len(counted(r["clips"]))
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
            clips = counted([c for name in motions for c in cells[(name, m)]["clips"]])
            ok = [c for c in clips if c["success"]]
            mm = f", {np.mean([c['mampjpe_mm'] for c in ok]):.1f} mm" if ok else ""
            total.append(f"{100.0 * len(ok) / max(len(clips), 1):.0f} % of {len(clips)}{mm}")
        print("| **Exec SR, counted clips** | " + " | ".join(total) + " |")
    print("\n| robot | method | Exec SR | Exec MAMPJPE (mm) | motions feasible | F p95 median (m·g) | "
          "tilt median / p90 (deg) | sole speed median (cm/s) |\n|---|---|---|---|---|---|---|---|")
    for robot, cells in by_robot.items():
        for m in args.methods:
            rs = [cells[(name, m)] for name in motions]
            clips = counted([c for r in rs for c in r["clips"]])
            ok = [c for c in clips if c["success"]]
            mm = f"{np.mean([c['mampjpe_mm'] for c in ok]):.1f}" if ok else "—"
            tilts, speeds = (np.concatenate(x) if x else np.zeros(0) for x in pooled_soles[(robot, m)])

            def pct(x: np.ndarray, q: float) -> float:
                return float(np.percentile(x, q)) if x.size else float("nan")

            print(f"| {robot} | {m} | {100.0 * len(ok) / max(len(clips), 1):.0f} % of {len(clips)} | {mm} | "
                  f"{sum(r['feasible'] for r in rs)} / {len(rs)} | "
                  f"{np.median([r['residual_force_p95'] for r in rs]):.2f} | "
                  f"{pct(tilts, 50):.1f} / {pct(tilts, 90):.1f} | {100 * pct(speeds, 50):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
