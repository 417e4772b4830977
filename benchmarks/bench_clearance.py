"""The clearance stage per robot and method: collision frames before and after, and what it costs.

    python benchmarks/bench_clearance.py [--robots NAME ...] [--methods ik decoder decoder+refine ...] [--bvh DIR]
                                         [--out F.json]

Motions: the demo motion (``br_sdk.evaluation.demo.demo_motion``) and every BVH file in ``--bvh`` (default
``../shared/motions/bvh``). For each robot, method and motion, the same retargeter without and with the clearance
stage (``RetargetOptions(clearance=False)`` / default): ``br-sdk playback``'s penetration and self-collision frame
counts, MAMPJPE, Jitter and Viol (``br_sdk.evaluate``), and the stage's seconds. Prints a Markdown table of the
frame-weighted figures per robot and method (docs/clearance.md) and writes every row to ``--out``.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path


def main() -> int:
    from _motions import SHARED_BVH, bvh_motions, method_options

    import br_sdk
    from br_sdk.evaluation.demo import demo_motion
    from br_sdk.evaluation.playback import kinematic_checks
    from br_sdk.retargeting.pipeline import Retargeter

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="*")
    ap.add_argument("--methods", nargs="*", default=["ik", "decoder", "decoder+refine"])
    ap.add_argument("--bvh", type=Path, default=SHARED_BVH)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    motions = {"demo": demo_motion()} | bvh_motions(args.bvh)
    rows = []
    for robot in args.robots or br_sdk.list_robots():
        emb = br_sdk.get_robot(robot)
        for method in args.methods:
            raw, cleared = (Retargeter(emb, method_options(method, clearance=c)) for c in (False, True))
            for name, motion in motions.items():
                a, _ = raw.run(motion)
                b, summary = cleared.run(motion)
                ka, kb = kinematic_checks(a, emb), kinematic_checks(b, emb)
                ea, eb = br_sdk.evaluate(a, motion, emb), br_sdk.evaluate(b, motion, emb)
                row = {"robot": robot, "method": method, "motion": name, "frames": motion.num_frames,
                       "seconds": summary["clearance_s"], "fixed_frames": summary["clearance_fixed_frames"],
                       "lift_max_mm": summary["clearance_lift_max_mm"],
                       "excluded_pairs": kb["self_collision_excluded_pairs"], "pairs_left": kb["self_collision_pairs"]}
                for key, src in (("penetration_frames", (ka, kb)), ("self_collision_frames", (ka, kb)),
                                 ("mampjpe_mm", (ea, eb)), ("jitter_10m_s3", (ea, eb)), ("viol_pct", (ea, eb))):
                    row[key] = [src[0][key], src[1][key]]
                rows.append(row)
                print(json.dumps(row), file=sys.stderr)
    table = defaultdict(lambda: defaultdict(float))
    for r in rows:
        t, n = table[(r["robot"], r["method"])], r["frames"]
        t["frames"] += n
        t["seconds"] += r["seconds"]
        for key in ("penetration_frames", "self_collision_frames"):
            t[key + "0"] += r[key][0]
            t[key + "1"] += r[key][1]
        for key in ("mampjpe_mm", "jitter_10m_s3", "viol_pct"):
            t[key + "0"] += n * r[key][0]
            t[key + "1"] += n * r[key][1]
    print("| robot | method | ground / self frames, raw → cleared | MAMPJPE mm | Jitter 10 m/s³ | Viol % "
          "| ms / frame |")
    print("|---|---|---|---|---|---|---|")
    for (robot, method), t in table.items():
        n = t["frames"]
        cells = [f"{t['penetration_frames0']:.0f} / {t['self_collision_frames0']:.0f} → "
                 f"{t['penetration_frames1']:.0f} / {t['self_collision_frames1']:.0f}"]
        cells += [f"{t[k + '0'] / n:.2f} → {t[k + '1'] / n:.2f}" for k in ("mampjpe_mm", "jitter_10m_s3", "viol_pct")]
        print(f"| {robot} | {method} | {' | '.join(cells)} | {1e3 * t['seconds'] / n:.3f} |")
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
