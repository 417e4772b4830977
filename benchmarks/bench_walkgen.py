"""Gait figures of the generated walks on the human side and, optionally, how robots execute them.

    python benchmarks/bench_walkgen.py [--seeds 1 2 3] [--duration 20] [--robots NAME ...]
                                       [--methods ik decoder+distilled] [--out F.json]

Human side (no robot): for ``generate_clip(kind, seed, duration)`` of ``walk`` and ``walk_turn`` (30 fps), over the
steady part (2 s in from each end), per gait cycle (left contact onset to the next):

- speed ripple: max / min − 1 of the horizontal speed of the pelvis keypoint and of a segmental CoM (Winter's mass
  fractions on the keypoint segments), median over cycles;
- double support: the fraction of frames with both contact labels on (and each foot's stance fraction);
- sway: half the peak-to-peak of the pelvis' lateral offset from its path (the stride-averaged trajectory), median
  over cycles;
- vertical: half the peak-to-peak of the pelvis height per cycle;
- stance slip: the horizontal speed (cm/s) of the lowest sole point (toe keypoint or the heel point from the body's
  FK of the clip's recorded angles and root) on frames where the foot is labelled in contact on both frames;
- cadence (steps/s) and step length (m).

With ``--robots``: each walk (seed ``--seeds[0]``) is retargeted by ``br_sdk.retarget``'s pipeline per method
(``benchmarks/_motions.py`` names), then ``br_sdk.physics.feasibility`` (F p95) and
``br_sdk.physics.tracker.execute_clips`` (frames executed per 600-frame clip), as ``benchmarks/bench_exec.py`` does
for its walk rows.
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np


def gait_metrics(m, margin_s: float = 2.0) -> dict:
    """Gait figures of a generated walk (module docstring) from its keypoints, contacts and recorded FK inputs."""
    from br_sdk.core.keypoints import KEYPOINT_INDEX as K
    from br_sdk.human.body import Body, forward_kinematics, root_rotation

    kp = m.keypoints.astype(np.float64)
    fps = m.fps
    c = np.asarray(m.contacts, bool)
    n = len(kp)
    lo, hi = round(margin_s * fps), n - round(margin_s * fps)
    left = c[:, 0].copy()  # for the cycles only: gaps under 0.1 s closed (a label that flickers mid-stance)
    gaps = np.flatnonzero(np.diff(np.concatenate([[1], left.astype(np.int8), [1]])) != 0).reshape(-1, 2)
    for a, b in gaps:
        if a > 0 and b < n and b - a < 0.1 * fps:
            left[a:b] = True
    onsets = [i for i in range(max(lo, 1), hi) if left[i] and not left[i - 1]]
    out: dict = {"cycles": max(len(onsets) - 1, 0)}
    pel = kp[:, K["pelvis"]]
    from br_sdk.human.generator import segment_com

    com = segment_com(kp)
    if len(onsets) < 3:
        return out
    period = float(np.median(np.diff(onsets))) / fps
    win = max(3, round(period * fps))
    kern = np.ones(win) / win
    path = np.stack([np.convolve(np.pad(pel[:, i], win, mode="edge"), kern, "same")[win:-win] for i in range(2)], 1)
    tangent = np.gradient(path, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], 1)
    lateral = ((pel[:, :2] - path) * normal).sum(1)

    def speed(p: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.gradient(p[:, :2], axis=0) * fps, axis=1)

    rip_p, rip_c, sway, vert = [], [], [], []
    sp_p, sp_c = speed(pel), speed(com)
    for a, b in itertools.pairwise(onsets):
        rip_p.append(sp_p[a:b].max() / max(sp_p[a:b].min(), 1e-6) - 1)
        rip_c.append(sp_c[a:b].max() / max(sp_c[a:b].min(), 1e-6) - 1)
        sway.append(0.5 * np.ptp(lateral[a:b]))
        vert.append(0.5 * np.ptp(pel[a:b, 2]))
    body = Body(**m.meta["body"])
    ypr = np.radians(m.meta["root_ypr_deg"].astype(np.float64))
    _, heels = forward_kinematics(body, np.radians(m.meta["joint_angles_deg"].astype(np.float64)),
                                  m.meta["root_pos"].astype(np.float64), root_rotation(*ypr.T))
    slips = []
    for s, side in enumerate(("left", "right")):
        pts = np.stack([kp[:, K[f"{side}_foot"]], heels[:, s]], 1)  # [T, 2, 3]
        low = pts[..., 2].argmin(1)
        for i in range(lo, hi - 1):
            if c[i, s] and c[i + 1, s]:
                slips.append(np.linalg.norm(pts[i + 1, low[i], :2] - pts[i, low[i], :2]) * fps)
    slips = np.asarray(slips)
    sc = c[lo:hi]
    fwd = np.linalg.norm(path[hi - 1] - path[lo])
    return out | {
        "pelvis_speed_ripple": float(np.median(rip_p)), "com_speed_ripple": float(np.median(rip_c)),
        "double_support": float((sc[:, 0] & sc[:, 1]).mean()), "stance_fraction": float(sc.mean()),
        "flight_fraction": float((~sc[:, 0] & ~sc[:, 1]).mean()),
        "sway_m": float(np.median(sway)), "vertical_m": float(np.median(vert)),
        "slip_mean_cm_s": float(100 * slips.mean()), "slip_p95_cm_s": float(100 * np.percentile(slips, 95)),
        "slip_max_cm_s": float(100 * slips.max()),
        "cadence_steps_s": 2.0 / period, "speed_m_s": float(fwd / ((hi - 1 - lo) / fps)),
        "step_length_m": float(fwd / ((hi - 1 - lo) / fps) * period / 2), "height_m": body.height,
    }


def main() -> int:
    from br_sdk.human.generator import generate_clip

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1, 2, 3, 4, 5])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--robots", nargs="*", default=[])
    ap.add_argument("--methods", nargs="*", default=["ik", "decoder+distilled"])
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    doc: dict = {"human": [], "robots": []}
    keys = ("pelvis_speed_ripple", "com_speed_ripple", "double_support", "stance_fraction", "sway_m", "vertical_m",
            "slip_mean_cm_s", "slip_p95_cm_s", "cadence_steps_s", "step_length_m", "speed_m_s")
    print("| kind | seed | H (m) | " + " | ".join(keys) + " |\n|---|---|---|" + "---|" * len(keys))
    for kind in ("walk", "walk_turn"):
        for seed in args.seeds:
            g = gait_metrics(generate_clip(kind, seed=seed, duration=args.duration))
            doc["human"].append({"kind": kind, "seed": seed} | g)
            print(f"| {kind} | {seed} | {g.get('height_m', float('nan')):.2f} | "
                  + " | ".join(f"{g.get(k, float('nan')):.3f}" for k in keys) + " |", flush=True)
    if args.robots:
        from _motions import method_options, run_and_execute

        import br_sdk
        from br_sdk.retargeting.pipeline import Retargeter

        motions = {k: generate_clip(k, seed=args.seeds[0], duration=args.duration) for k in ("walk", "walk_turn")}
        print("\n| robot | method | motion | F p95 (m·g) | frames executed per clip |\n|---|---|---|---|---|")
        for robot in args.robots:
            emb = br_sdk.get_robot(robot)
            for method in args.methods:
                rt = Retargeter(emb, method_options(method))
                for name, motion in motions.items():
                    _, fz, ex = run_and_execute(rt, emb, motion)
                    clips = [f"{c['executed']}/{c['frames']}" + ("" if c["success"] else
                                                                 f" {c['failure']['reason']}") for c in ex["clips"]]
                    doc["robots"].append({"robot": robot, "method": method, "motion": name,
                                          "residual_force_p95": fz["residual_force_p95"], "clips": clips})
                    print(f"| {robot} | {method} | {name} | {fz['residual_force_p95']:.2f} | {', '.join(clips)} |",
                          flush=True)
    if args.out:
        args.out.write_text(json.dumps(doc, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
