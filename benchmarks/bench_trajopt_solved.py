"""How many decoded motions the dynamics stage solves, per robot (docs/physics.md, "Measured after the barrier fix").

    python benchmarks/bench_trajopt_solved.py [--robots NAME ...] [--method decoder|ik] [--bvh DIR] [--out F.jsonl]

Motions: every BVH file in ``--bvh`` (default ``../shared/motions/bvh``) and the generator's 6 s reach (seed 1),
each retargeted by ``br_sdk.retarget`` with its defaults and ``--method``, then
:func:`br_sdk.physics.trajopt.optimise` with the default :class:`~br_sdk.physics.trajopt.TrajoptOptions`. Prints one
line per robot and motion (solved?, the failing window's reason, iterations per window, wall seconds; for a solved
clip its deviation from the reference, keypoint p90 mm and root m, and the soles' heights, supporting |z| max and
swing depth max in cm: ``summary()["deviation"]`` and ``["limits"]``) and the count of solved clips; ``--out``
appends the rows as JSON lines. Slow: ~10-100 s per clip on a 2-core CPU.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from _motions import SHARED_BVH, bvh_motions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", nargs="*", default=None, help="robot names (default: every registered robot)")
    ap.add_argument("--method", default="decoder", choices=("decoder", "ik"))
    ap.add_argument("--bvh", type=Path, default=SHARED_BVH)
    ap.add_argument("--out", type=Path, default=None, help="append the rows here (JSON lines)")
    args = ap.parse_args()

    import br_sdk
    from br_sdk.core.errors import AssetError
    from br_sdk.human.generator import generate_clip
    from br_sdk.physics.trajopt import optimise
    from br_sdk.retargeting.pipeline import Retargeter, RetargetOptions

    motions = bvh_motions(args.bvh) | {"reach": generate_clip("reach", seed=1, duration=6.0)}
    solved = total = 0
    for name in args.robots or br_sdk.list_robots():
        try:
            retargeter = Retargeter(name, RetargetOptions(method=args.method))
        except AssetError as e:
            print(f"{name}: skipped ({e.problem})")
            continue
        for motion_name, human in motions.items():
            motion, _ = retargeter.run(human)
            t0 = time.perf_counter()
            res = optimise(motion, retargeter.emb)
            row = {"robot": name, "motion": motion_name, "method": args.method, "ok": res.ok, "reason": res.reason,
                   "iterations": [w["iterations"] for w in res.windows], "seconds": round(time.perf_counter() - t0, 1),
                   "motion_s": round((motion.num_frames - 1) / motion.fps, 2), "deviation": res.deviation,
                   "support_height_max": res.limits.support_height_max if res.limits else None,
                   "swing_depth_max": res.limits.swing_depth_max if res.limits else None}
            dev = res.deviation
            extra = (f"  keypoint p90 {dev['keypoint_p90_mm']:.0f} mm, root {dev['root_max_m']:.2f} m,"
                     f" sole |z| {100 * res.limits.support_height_max:.1f} cm, swing depth "
                     f"{100 * res.limits.swing_depth_max:.1f} cm") if res.ok and res.limits else ""
            solved += res.ok
            total += 1
            print(f"{name:14s} {motion_name:22s} {'solved' if res.ok else 'FAILED ' + res.reason}  "
                  f"iterations {row['iterations']}  {row['seconds']} s{extra}", flush=True)
            if args.out is not None:
                with args.out.open("a") as f:
                    f.write(json.dumps(row) + "\n")
    print(f"solved {solved} of {total} clips ({args.method})")


if __name__ == "__main__":
    main()
