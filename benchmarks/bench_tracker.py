"""The tracker's settings against each other on the same references: frames executed per motion, Exec SR.

    python benchmarks/bench_tracker.py [--robot unitree_g1] [--methods decoder ik] [--bvh DIR] [--seed 1]
                                       [--gains com_w=30 step_gain=1.0] [--gains ...] [--workers 2]
                                       [--motions squat reach cmu_02_01] [--refs DIR]

Each ``--gains`` is one setting (``br_sdk.physics.tracker.QPGains`` fields as ``name=value``; none = the defaults);
every setting executes the same references (``br_sdk.retarget`` of the generated walk, walk_turn (20 s), squat and
reach (12 s) and the BVH clips of ``--bvh``, by each method; ``benchmarks/_motions.py`` names), the first 600
frames of each (one clip: the paper's clip length), in a process pool. Prints one row per reference and setting
(frames executed / frames, the failure) and, per setting, the clips executed and the mean fraction of frames.
``--motions`` keeps the named motions only; ``--refs DIR`` keeps the retargeted references in DIR and reuses them in
later runs (compare trackers on exactly the same references without retargeting again).
"""
from __future__ import annotations

import argparse
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

KINDS = {"walk": 20.0, "walk_turn": 20.0, "squat": 12.0, "reach": 12.0}


def _execute(path: str, gains: dict) -> tuple[int, int, str]:
    import br_sdk
    from br_sdk.core.motion_types import RobotMotion
    from br_sdk.physics import tracker as trk

    rm = RobotMotion.load(path)
    emb = br_sdk.get_robot(rm.robot)
    rm = trk._slice(rm, 0, min(trk.CLIP_FRAMES, rm.num_frames))
    res = trk.execute(rm, emb, tracker=trk.WholeBodyQP(trk.QPGains(**gains)))
    return res.frames, rm.num_frames, (res.failure or {}).get("reason", "executed")


def main() -> int:
    from _motions import SHARED_BVH, bvh_motions, method_options

    import br_sdk
    from br_sdk.human.generator import generate_clip
    from br_sdk.retargeting.pipeline import Retargeter

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="unitree_g1")
    ap.add_argument("--methods", nargs="*", default=["decoder", "ik"])
    ap.add_argument("--bvh", type=Path, default=SHARED_BVH)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--gains", nargs="*", action="append", default=None, metavar="NAME=VALUE")
    ap.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--motions", nargs="*", default=None, help="motion names to keep (default: all)")
    ap.add_argument("--refs", type=Path, default=None, help="folder that keeps the retargeted references")
    args = ap.parse_args()
    settings = [{k: float(v) for k, v in (a.split("=", 1) for a in g)} for g in (args.gains or [[]])]
    emb = br_sdk.get_robot(args.robot)
    keep = set(args.motions) if args.motions else None
    motions = {k: (lambda k=k, s=s: generate_clip(k, seed=args.seed, duration=s)) for k, s in KINDS.items()}
    motions |= {k: (lambda m=m: m) for k, m in bvh_motions(args.bvh).items()}
    motions = {k: v for k, v in motions.items() if keep is None or k in keep}
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.refs / args.robot if args.refs else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        refs = []
        for method in args.methods:
            rt = None
            for name, motion in motions.items():
                path = folder / f"{name}__{method}__seed{args.seed}.npz"
                if not path.is_file():
                    rt = rt or Retargeter(emb, method_options(method))
                    rt.run(motion())[0].save(path)
                refs.append((f"{name} ({method})", str(path)))
        paths = [p for _, p in refs]
        if args.workers <= 1:  # in this process: a forked pool of a process that ran torch can hang
            results = {i: [_execute(p, g) for p in paths] for i, g in enumerate(settings)}
        else:
            with ProcessPoolExecutor(args.workers, mp_context=get_context("spawn")) as pool:
                results = {i: list(pool.map(_execute, paths, [g] * len(refs))) for i, g in enumerate(settings)}
    print(f"\n{args.robot}\n\n| reference | " + " | ".join(str(g or "defaults") for g in settings) + " |\n|---|"
          + "---|" * len(settings))
    for j, (label, _) in enumerate(refs):
        print(f"| {label} | " + " | ".join(f"{f}/{n} {why}" for f, n, why in (results[i][j] for i in results)) + " |")
    print("| **clips executed, mean fraction of frames** | " + " | ".join(
        f"{sum(w == 'executed' for _, _, w in r)} of {len(r)}, {sum(f / n for f, n, _ in r) / len(r):.2f}"
        for r in results.values()) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
