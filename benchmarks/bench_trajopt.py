"""The dynamics stage's cost beside the kinematic pipeline's, and MuJoCo's verdict on its output, per robot.

    python benchmarks/bench_trajopt.py [--robots unitree_g1 ...] [--seconds 3] [--method ik|decoder]
        [--max-iters N] [--threads N] [--knot-dt S] [--json]

Motion: the generator's walk (``br_sdk.human.generator.generate_clip("walk", seed=0)``, 30 fps, ``--seconds``
long). Per robot, in one run: the kinematic pipeline (``--method``, clearance on; the decoder loaded before the clock
starts) and then the dynamics stage (:func:`br_sdk.physics.trajopt.optimise`) on its output, each timed as wall-clock
seconds per second of motion, and as CPU seconds of the process (what other processes' load does not inflate; the
stage's first call also builds the Pinocchio model, included). The ratio ``stage / kinematic`` is the number to
compare across machines.
Then :func:`br_sdk.physics.trajopt.inverse_dynamics_check`: MuJoCo's inverse dynamics of the output (contacts
disabled, stored contact wrenches applied): root residual force p95 (÷ m·g), moment p95 (÷ m·g·L), torque ÷ effort
limit max. Robots whose description is unavailable are listed as skipped.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", nargs="*", default=["unitree_g1"], help="robot names (default unitree_g1); 'all'")
    ap.add_argument("--seconds", type=float, default=3.0, help="length of the generated walk (s)")
    ap.add_argument("--method", default="ik", choices=("ik", "decoder"), help="the kinematic pipeline's method")
    ap.add_argument("--max-iters", type=int, default=None, help="box-FDDP iterations per window (default: the stage's)")
    ap.add_argument("--threads", type=int, default=1, help="OpenMP threads of the solver")
    ap.add_argument("--knot-dt", type=float, default=None, help="knot spacing (s; default: the stage's)")
    ap.add_argument("--json", action="store_true", help="one JSON document (default: a short table)")
    args = ap.parse_args()

    from dataclasses import replace

    import br_sdk
    from br_sdk.core.errors import AssetError
    from br_sdk.human.generator import generate_clip
    from br_sdk.physics.trajopt import TrajoptOptions, inverse_dynamics_check, optimise
    from br_sdk.retargeting.pipeline import Retargeter, RetargetOptions

    names = br_sdk.list_robots() if args.robots in (["all"], []) else args.robots
    clip = generate_clip("walk", seed=0, duration=args.seconds)
    opt = TrajoptOptions(threads=args.threads)
    if args.max_iters is not None:
        opt = replace(opt, max_iters=args.max_iters)
    if args.knot_dt is not None:
        opt = replace(opt, knot_dt=args.knot_dt)
    rows, skipped = [], {}
    for name in names:
        try:
            retargeter = Retargeter(name, RetargetOptions(method=args.method))
        except (AssetError, FileNotFoundError) as e:
            skipped[name] = getattr(e, "problem", str(e))
            continue
        emb = retargeter.emb
        t0, c0 = time.perf_counter(), time.process_time()
        motion, _ = retargeter.run(clip)
        kin, kin_cpu = time.perf_counter() - t0, time.process_time() - c0
        res = optimise(motion, emb, opt)
        seconds = (motion.num_frames - 1) / motion.fps
        row = {"robot": name, "motion_s": round(seconds, 3), "kinematic_s_per_s": round(kin / seconds, 3),
               "stage_s_per_s": round(res.seconds / seconds, 3), "ratio": round(res.seconds / max(kin, 1e-9), 2),
               "kinematic_cpu_s_per_s": round(kin_cpu / seconds, 3),
               "stage_cpu_s_per_s": round(res.cpu_seconds / seconds, 3),
               "ok": res.ok, "reason": res.reason, "windows": len(res.windows),
               "iterations": [w["iterations"] for w in res.windows],
               "rolled_out_windows": sum(w["rolled_out"] for w in res.windows)}
        weight = float(emb.model.body_subtreemass[0]) * 9.81
        if res.ok:
            check = inverse_dynamics_check(emb, res).summary()
            row |= {"residual_force_p95": round(check["residual_force_p95"], 5),
                    "residual_moment_p95": round(check["residual_moment_p95"], 5),
                    "torque_ratio_max": round(check["torque_ratio_max"], 4),
                    "normal_force_min": round(res.limits.normal_force_min, 4),
                    "peak_normal_force": round(float(res.wrench[..., 2].max()) / weight, 3),
                    "speed_ratio_max": round(res.limits.speed_ratio_max, 3),
                    "range_excess_max": round(res.limits.range_excess_max, 5)}
        rows.append(row)
    doc = {"clip": "walk", "clip_seconds": args.seconds, "method": args.method, "threads": opt.threads,
           "max_iters": opt.max_iters, "knot_dt": opt.knot_dt, "window_s": opt.window_s, "overlap_s": opt.overlap_s,
           "robots": rows, "skipped": skipped, "cpu": platform.processor() or platform.machine(),
           "cores": os.cpu_count(), "load_average_1min": round(os.getloadavg()[0], 2),
           "python": platform.python_version()}
    if args.json:
        print(json.dumps(doc, indent=2))
        return
    print(f"walk {args.seconds:g} s, {args.method}, {opt.threads} thread(s), ≤ {opt.max_iters} iterations/window, "
          f"load {doc['load_average_1min']}")
    for r in rows:
        line = (f"{r['robot']:<16} kinematic {r['kinematic_s_per_s']:.2f} s/s  stage {r['stage_s_per_s']:.2f} s/s "
                f"(×{r['ratio']:.1f}; CPU {r['stage_cpu_s_per_s']:.2f} s/s)  ")
        if r["ok"]:
            line += (f"residual force p95 {r['residual_force_p95']:.4f} m·g, moment p95 {r['residual_moment_p95']:.4f}"
                     f" m·g·L, torque/limit max {r['torque_ratio_max']:.2f}")
        else:
            line += f"FAILED: {r['reason']}"
        print(line)
    for name, why in skipped.items():
        print(f"{name:<16} skipped: {why}")


if __name__ == "__main__":
    main()
