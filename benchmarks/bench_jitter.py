"""Decoder vs IK jitter and MAMPJPE per robot and input frame rate (30, 60, 120 fps).

    python benchmarks/bench_jitter.py [--robots NAME ...] [--fps 30 60 120] [--minutes 0.5] [--bvh DIR] [--out F.json]

Motions: every BVH file in ``--bvh`` (default ``../shared/motions/bvh``) loaded at each frame rate
(``br_sdk.load_motion(path, fps=F)``, linear resampling of the source) and held-out generated motion (seed 1000)
generated at that rate. Each set: frame-weighted mean Jitter (10 m/s³) and MAMPJPE (mm) of
``br_sdk.retarget(..., method="ik")`` and of the shipped decoder. Prints one JSON document.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def main() -> int:
    import br_sdk
    from br_sdk.human.generator import generate_motions
    from br_sdk.retargeting.decoder import bundle_path
    from br_sdk.retargeting.pipeline import Retargeter, RetargetOptions

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="*")
    ap.add_argument("--fps", nargs="*", type=float, default=[30.0, 60.0, 120.0])
    ap.add_argument("--minutes", type=float, default=0.5)
    ap.add_argument("--bvh", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "motions" / "bvh")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    robots = a.robots or [n for n in br_sdk.list_robots() if bundle_path(n).is_file()]
    doc: dict = {"fps": a.fps, "robots": {}}
    for fps in a.fps:
        sets = {"generated_heldout": generate_motions(a.minutes, seed=1000, fps=fps)}
        if a.bvh.is_dir():
            sets["bvh"] = [br_sdk.load_motion(p, fps=fps) for p in sorted(a.bvh.glob("*.bvh"))]
        for r in robots:
            emb = br_sdk.get_robot(r)
            methods = {m: Retargeter(emb, RetargetOptions(method=m)) for m in ("ik", "decoder")}
            for name, motions in sets.items():
                w = np.array([m.num_frames for m in motions], float)
                row = {}
                for meth, rt in methods.items():
                    ev = [br_sdk.evaluate(rt.run(m)[0], m, emb) for m in motions]
                    row[meth] = {k: float(np.dot([e[k] for e in ev], w) / w.sum()) for k in ("jitter_10m_s3",
                                                                                             "mampjpe_mm")}
                row["jitter_ratio"] = row["decoder"]["jitter_10m_s3"] / row["ik"]["jitter_10m_s3"]
                doc["robots"].setdefault(r, {}).setdefault(f"{fps:g}", {})[name] = row
                print(f"{r:<15} {fps:4.0f} fps {name:<18} jitter decoder {row['decoder']['jitter_10m_s3']:8.2f} IK "
                      f"{row['ik']['jitter_10m_s3']:8.2f} ratio {row['jitter_ratio']:.2f}  MAMPJPE decoder "
                      f"{row['decoder']['mampjpe_mm']:6.2f} IK {row['ik']['mampjpe_mm']:6.2f}", file=sys.stderr,
                      flush=True)
    text = json.dumps(doc, indent=2)
    if a.out:
        a.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
