"""The planted-feet stage per robot and method: support-sole tilt and speed without and with it, and what it costs.

    python benchmarks/bench_planted.py [--robots NAME ...] [--methods ik decoder] [--bvh DIR] [--quick] [--json]

Motions: generated clips (``br_sdk.human.generator.generate_clip``: walk, walk_turn, turn_in_place, squat, reach,
kick; 6 s at 30 fps, seed 0) and every BVH file in ``--bvh`` (default ``../shared/motions/bvh``, skipped when absent).
``--quick``: walk and squat, 4 s, no BVH.

For each robot, method and motion the method runs once without the stage and without clearance; then the default
pipeline's tail is applied to that output with and without the stage (``clear(out)`` and
``clear(plant_feet(out), hold=...)``, as ``Retargeter`` does: clearance leaves the support legs alone). Over the
support schedule's frames (:func:`br_sdk.human.contacts.support_schedule` on the targets), pooled over the motions
of a set (generated, bvh):

- ``tilt_med`` / ``tilt_p90``: the angle (deg) between each support sole's contact-point plane and the floor
  (:func:`br_sdk.evaluation.metrics.sole_tilt_deg`), median and 90th percentile; ``over5``: % of them above 5°;
- ``speed_med``: horizontal speed (cm/s) of the support sole's centre between consecutive support frames, median;
- ``mampjpe``: MAMPJPE (mm, ``br_sdk.evaluate``), frame-weighted over the set's motions;
- ``plant_ms``: the stage's time per frame (ms).

Prints a Markdown table (before → after) and with ``--json`` one JSON document with every row instead.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

GENERATED = ("walk", "walk_turn", "turn_in_place", "squat", "reach", "kick")
QUICK = ("walk", "squat")


def _sole_stats(emb, rm, support: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Support-frame tilts (deg) and sole-centre speeds (m/s) of a robot motion, both feet pooled."""
    from br_sdk.evaluation import metrics

    soles = emb.soles(rm.root_pos, rm.root_quat, rm.dof_pos).astype(np.float64)
    nl, _ = emb.sole_counts
    feet = (soles[:, :nl], soles[:, nl:])
    tilt = np.concatenate([metrics.sole_tilt_deg(p)[support[:, f]] for f, p in enumerate(feet)])
    speed = np.concatenate([metrics.sole_speed(p, support[:, f], fps) for f, p in enumerate(feet)])
    return tilt, speed


def main() -> int:
    from _motions import SHARED_BVH, bvh_motions

    import br_sdk
    from br_sdk.human.contacts import support_schedule
    from br_sdk.human.generator import generate_clip
    from br_sdk.retargeting.clearance import clear
    from br_sdk.retargeting.ik import ik_targets
    from br_sdk.retargeting.pipeline import Retargeter, RetargetOptions
    from br_sdk.retargeting.planted import held_joints, plant_feet

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="*")
    ap.add_argument("--methods", nargs="*", default=["ik", "decoder"])
    ap.add_argument("--bvh", type=Path, default=SHARED_BVH)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    kinds, duration = (QUICK, 4.0) if args.quick else (GENERATED, 6.0)
    motions = {("generated", k): generate_clip(k, seed=0, duration=duration) for k in kinds}
    if not args.quick:
        motions |= {("bvh", name): m for name, m in bvh_motions(args.bvh).items()}
    pooled = defaultdict(lambda: defaultdict(list))
    rows = []
    for robot in args.robots or br_sdk.list_robots():
        emb = br_sdk.get_robot(robot)
        for method in args.methods:
            retargeter = Retargeter(emb, RetargetOptions(method=method, plant_feet=False, clearance=False))
            for (group, name), motion in motions.items():
                raw, _ = retargeter.run(motion)
                support = support_schedule(motion, ik_targets(motion, emb))
                t0 = time.perf_counter()
                planted = plant_feet(raw, motion, emb, support=support)
                seconds = time.perf_counter() - t0
                row = {"robot": robot, "method": method, "set": group, "motion": name, "frames": motion.num_frames,
                       "support_frames": int(support.any(1).sum()), "plant_s": seconds}
                acc = pooled[(robot, method, group)]
                after = clear(planted, emb, hold=held_joints(planted, emb))
                for tag, rm in (("before", clear(raw, emb)), ("after", after)):
                    tilt, speed = _sole_stats(emb, rm, support, motion.fps)
                    row[f"mampjpe_mm_{tag}"] = br_sdk.evaluate(rm, motion, emb)["mampjpe_mm"]
                    row[f"tilt_med_deg_{tag}"] = float(np.median(tilt)) if tilt.size else None
                    acc[f"tilt_{tag}"].append(tilt)
                    acc[f"speed_{tag}"].append(speed)
                    acc[f"mampjpe_{tag}"].append((row[f"mampjpe_mm_{tag}"], motion.num_frames))
                acc["seconds"].append((seconds, motion.num_frames))
                rows.append(row)
                print(json.dumps(row), file=sys.stderr)
    summary = []
    for (robot, method, group), acc in pooled.items():
        s = {"robot": robot, "method": method, "set": group}
        for tag in ("before", "after"):
            tilt, speed = np.concatenate(acc[f"tilt_{tag}"]), np.concatenate(acc[f"speed_{tag}"])
            m, w = np.array(acc[f"mampjpe_{tag}"]).T
            s |= {f"tilt_med_deg_{tag}": float(np.median(tilt)), f"tilt_p90_deg_{tag}": float(np.percentile(tilt, 90)),
                  f"tilt_over5_pct_{tag}": float(100 * (tilt > 5).mean()),
                  f"speed_med_cm_s_{tag}": float(100 * np.median(speed)),
                  f"mampjpe_mm_{tag}": float((m * w).sum() / w.sum())}
        sec, frames = np.array(acc["seconds"]).T
        s["plant_ms_per_frame"] = float(1000 * sec.sum() / frames.sum())
        summary.append(s)
    if args.json:
        print(json.dumps({"summary": summary, "rows": rows}))
        return 0
    print("| robot | method | set | tilt median (deg) | tilt p90 (deg) | > 5° (%) | sole speed median (cm/s) "
          "| MAMPJPE (mm) | stage (ms/frame) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for s in summary:
        def pair(key: str, fmt: str = ".1f", s: dict = s) -> str:
            return f"{s[key + '_before']:{fmt}} → {s[key + '_after']:{fmt}}"
        print(f"| {s['robot']} | {s['method']} | {s['set']} | {pair('tilt_med_deg')} | {pair('tilt_p90_deg')} "
              f"| {pair('tilt_over5_pct', '.0f')} | {pair('speed_med_cm_s', '.2f')} | {pair('mampjpe_mm')} "
              f"| {s['plant_ms_per_frame']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
