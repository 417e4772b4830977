"""Foundation benchmark: cold ``get_robot`` time per robot, and keypoint FK throughput at batch 4096.

Prints one JSON document. FK throughput is reported with a baseline measured in the same run: MuJoCo's
``mj_kinematics`` over the same configurations, one frame at a time (what a CPU loop would do), so the
``*_vs_mujoco`` ratios compare like with like on whatever machine runs this.

    python benchmarks/bench_foundation.py [--robots unitree_g1 ...] [--batch 4096] [--repeats 5]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

COLD = """
import time
t = time.perf_counter(); import torch, mujoco, br_sdk.robots.embodiment; imp = time.perf_counter() - t
t = time.perf_counter(); e = br_sdk.get_robot({name!r}); dt = time.perf_counter() - t
print(imp, dt)
"""


def cold_get_robot(name: str, fresh_cache: bool) -> tuple[float, float]:
    """(seconds to import torch/MuJoCo, seconds of the first get_robot) in a new process."""
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as home:
        if fresh_cache:
            env["BR_SDK_HOME"] = home
        out = subprocess.run([sys.executable, "-W", "ignore", "-c", COLD.format(name=name)], env=env,
                             capture_output=True, text=True, check=True).stdout
    imp, dt = out.strip().splitlines()[-1].split()
    return float(imp), float(dt)


def fk_throughput(name: str, batch: int, repeats: int) -> dict:
    import mujoco
    import numpy as np
    import torch

    import br_sdk
    from br_sdk.core.rotations import quat_to_matrix
    from br_sdk.robots.embodiment import mj_points, random_configurations
    from br_sdk.solve import kernels

    emb = br_sdk.get_robot(name)
    qpos = random_configurations(emb, batch, seed=0)
    t = torch.as_tensor(qpos, dtype=torch.float32)
    pos, quat, q = t[:, :3], t[:, 3:7], t[:, 7:]

    def best(fn) -> float:
        fn()
        times = []
        for _ in range(repeats):
            s = time.perf_counter()
            fn()
            times.append(time.perf_counter() - s)
        return min(times)

    with torch.no_grad():
        fwd = best(lambda: emb.fk(pos, quat, q))
        rot = quat_to_matrix(quat).numpy()
        jac = best(lambda: kernels.jacobian(emb.fk, qpos[:, :3], rot, qpos[:, 7:]))
        compiled = best(lambda: kernels.keypoints(emb.fk, qpos[:, :3], rot, qpos[:, 7:]))
    qg = q.clone().requires_grad_(True)
    pg = pos.clone().requires_grad_(True)
    rg = quat.clone().requires_grad_(True)
    fb = best(lambda: emb.fk(pg, rg, qg).square().sum().backward())
    data = mujoco.MjData(emb.model)
    pts = emb.keypoint_points()
    n_mj = min(batch, 1024)
    mj = best(lambda: [mj_points(emb.model, qp, pts, data) for qp in qpos[:n_mj]]) * batch / n_mj
    return {"forward_frames_per_s": batch / fwd, "forward_backward_frames_per_s": batch / fb,
            "jacobian_frames_per_s": batch / jac, "compiled_forward_frames_per_s": batch / compiled,
            "mujoco_loop_frames_per_s": batch / mj, "forward_vs_mujoco": mj / fwd,
            "forward_backward_vs_mujoco": mj / fb, "torch_threads": torch.get_num_threads(),
            "_np": np.__version__}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="*")
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    import br_sdk

    robots = a.robots or br_sdk.list_robots()
    doc = {"machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                       "python": platform.python_version()}, "batch": a.batch, "robots": {}}
    for name in robots:
        imp, fresh = cold_get_robot(name, True)
        _, warm = cold_get_robot(name, False)
        row = {"import_s": imp, "cold_get_robot_s_fresh_cache": fresh, "cold_get_robot_s_warm_cache": warm}
        row |= fk_throughput(name, a.batch, a.repeats)
        row.pop("_np")
        doc["robots"][name] = row
        print(f"{name}: {json.dumps({k: round(v, 3) for k, v in row.items()})}", file=sys.stderr)
    json.dump(doc, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
