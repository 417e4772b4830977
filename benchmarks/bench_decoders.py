"""Decoder vs IK oracle, per robot, on the same motions (the issue's Table-2-style comparison).

    python benchmarks/bench_decoders.py [--robots NAME ...] [--minutes 2] [--bvh DIR] [--refine] [--precision P]
                                        [--variant auto|full|distilled] [--decoder BUNDLE] [--out FILE.json]

Motions: held-out generated motion (seed 1000, never used in training) and every BVH file in ``--bvh``
(default ``../shared/motions/bvh`` when present). For each robot and motion set: MAMPJPE, Fail65/Fail100,
Jitter and Accel of the shipped decoder and of IK retargeting (both through the retargeting pipeline), the
decoder/IK MAMPJPE ratio, the bound ``max(1.15 × IK, IK + 5 mm)``, and frames/s of both measured in this run.
With ``--refine`` also the decoder followed by contact-aware refinement (FS, Viol).
With ``--polish N`` also the decoder followed by N IK iterations per frame (with ``--polish-above MM`` only on the
frames the decoder misses by more than MM). Prints one JSON document (and writes it to ``--out``).
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import torch

import br_sdk
from br_sdk.evaluation.scores import frame_weighted_mean
from br_sdk.human.generator import generate_motions
from br_sdk.retargeting.decoder import PRECISIONS, VARIANTS, bundle_path, cpu_precision
from br_sdk.retargeting.pipeline import Retargeter, RetargetOptions

KEYS = ("mampjpe_mm", "fail65_pct", "fail100_pct", "jitter_10m_s3", "accel_mm_frame2", "rte_mm", "fs_mm_frame",
        "viol_pct")


def run(robot: str, sets: dict, polish: int = 0, polish_above: float = 0.0, refine: bool = False,
        precision: str = "auto", variant: str = "auto", decoder: Path | None = None) -> dict:
    emb = br_sdk.get_robot(robot)
    methods = {"decoder": Retargeter(emb, RetargetOptions(precision=precision, variant=variant, decoder=decoder)),
               "ik": Retargeter(emb, RetargetOptions(method="ik"))}
    if refine:
        methods["refine"] = Retargeter(emb, RetargetOptions(refine=True))
    if polish:
        methods["polish"] = Retargeter(emb, RetargetOptions(polish=polish, polish_above_mm=polish_above))
    out = {}
    for name, motions in sets.items():
        res: dict[str, list[dict]] = {k: [] for k in methods}
        secs = dict.fromkeys(methods, 0.0)
        capped = polished = 0
        for m in motions:
            for k, r in methods.items():
                t = time.perf_counter()
                rm, summary = r.run(m)
                secs[k] += time.perf_counter() - t
                res[k].append(br_sdk.evaluate(rm, m, emb))
                capped += summary["cap_hit_frames"] if k == "ik" else 0
                polished += summary.get("polished_frames", 0)
        frames = [m.num_frames for m in motions]
        d, i = frame_weighted_mean(res["decoder"], frames), frame_weighted_mean(res["ik"], frames)
        p = frame_weighted_mean(res["polish"], frames) if polish else {}
        rf = frame_weighted_mean(res["refine"], frames) if refine else {}
        bound = max(1.15 * i["mampjpe_mm"], i["mampjpe_mm"] + 5.0)
        out[name] = {"frames": int(sum(frames)), "variant": methods["decoder"].decoder.variant,
                     "decoder_file": str(methods["decoder"].decoder.path),
                     "decoder": {k: d[k] for k in KEYS} | {"frames_per_s": sum(frames) / secs["decoder"]},
                     "ik": {k: i[k] for k in KEYS} | {"frames_per_s": sum(frames) / secs["ik"],
                                                      "cap_hit_frames": capped},
                     "mampjpe_ratio": d["mampjpe_mm"] / i["mampjpe_mm"], "bound_mm": bound,
                     "within_bound": d["mampjpe_mm"] <= bound,
                     **({f"decoder_polish{polish}": {k: p[k] for k in KEYS}
                         | {"frames_per_s": sum(frames) / secs["polish"], "above_mm": polish_above,
                            "polished_pct": 100 * polished / sum(frames)}} if polish else {}),
                     **({"decoder_refine": {k: rf[k] for k in KEYS} | {"frames_per_s": sum(frames) / secs["refine"]}}
                        if refine else {}),
                     "jitter_not_above_ik": d["jitter_10m_s3"] <= i["jitter_10m_s3"],
                     "fail65_zero_where_ik_zero": not (i["fail65_pct"] == 0 and d["fail65_pct"] > 0)}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="*")
    ap.add_argument("--minutes", type=float, default=2.0)
    ap.add_argument("--bvh", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "motions" / "bvh")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--polish", type=int, default=0, metavar="N",
                    help="also measure the decoder followed by N Gauss-Newton steps per frame")
    ap.add_argument("--polish-above", type=float, default=0.0, metavar="MM",
                    help="with --polish: only on the frames the decoder misses by more than MM")
    ap.add_argument("--refine", action="store_true",
                    help="also measure the decoder followed by contact-aware refinement")
    ap.add_argument("--precision", default="auto", choices=PRECISIONS,
                    help="of the decoder's layers (default auto: what this CPU picks, br_sdk.retargeting.decoder)")
    ap.add_argument("--variant", default="auto", choices=VARIANTS,
                    help="which of each robot's decoders (default auto: the distilled one on CPUs without bfloat16 "
                         "where the robot has one)")
    ap.add_argument("--decoder", type=Path, help="this bundle instead (with one robot in --robots)")
    a = ap.parse_args()

    sets = {"generated_heldout": generate_motions(a.minutes, seed=1000)}
    if a.bvh.is_dir():
        sets["bvh"] = [br_sdk.load_motion(p) for p in sorted(a.bvh.glob("*.bvh"))]
    robots = a.robots or [n for n in br_sdk.list_robots() if bundle_path(n).is_file()]
    active, why = cpu_precision(a.precision)
    doc = {"machine": {"cpu": platform.machine(), "python": platform.python_version(),
                       "cpu_capability": torch.backends.cpu.get_cpu_capability()},
           "precision": active, "precision_reason": why,
           "motions": {k: sum(m.num_frames for m in v) for k, v in sets.items()}, "robots": {}}
    for r in robots:
        doc["robots"][r] = run(r, sets, a.polish, a.polish_above, a.refine, a.precision, a.variant, a.decoder)
        for s, v in doc["robots"][r].items():
            print(f"{r:<15} {s:<18} decoder {v['decoder']['mampjpe_mm']:6.1f} mm  IK {v['ik']['mampjpe_mm']:6.1f} mm"
                  f"  ratio {v['mampjpe_ratio']:.2f}  jitter {v['decoder']['jitter_10m_s3']:.2f}/"
                  f"{v['ik']['jitter_10m_s3']:.2f}  fail65 {v['decoder']['fail65_pct']:.1f}/{v['ik']['fail65_pct']:.1f}"
                  f"  fps {v['decoder']['frames_per_s']:.0f}/{v['ik']['frames_per_s']:.0f}", file=sys.stderr)
            if a.polish:
                pv = v[f"decoder_polish{a.polish}"]
                print(f"{'':<15} {'':<18} +polish {a.polish}: {pv['mampjpe_mm']:6.1f} mm, {pv['frames_per_s']:.0f} "
                      f"frames/s, jitter {pv['jitter_10m_s3']:.2f}, fail65 {pv['fail65_pct']:.1f}, "
                      f"{pv['polished_pct']:.0f} % of frames", file=sys.stderr)
            if a.refine:
                rv = v["decoder_refine"]
                print(f"{'':<15} {'':<18} +refine: FS {rv['fs_mm_frame']:.2f} "
                      f"(decoder {v['decoder']['fs_mm_frame']:.2f}) mm/frame, Viol {rv['viol_pct']:.1f} "
                      f"({v['decoder']['viol_pct']:.1f}) %, MAMPJPE "
                      f"{rv['mampjpe_mm']:.1f} mm, jitter {rv['jitter_10m_s3']:.2f}", file=sys.stderr)
    text = json.dumps(doc, indent=2)
    if a.out:
        a.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
