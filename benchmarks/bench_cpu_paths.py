"""The decoder's CPU paths (float32, int8, bfloat16 where the CPU has it, and the robot's distilled decoder in
float32 where it has one) against the IK, in one run, in CPU time.

    python benchmarks/bench_cpu_paths.py [--robot unitree_g1] [--seconds 20] [--repeats 15] [--threads 1]
                                         [--emulate-avx2] [--device cuda] [--json FILE]

Each path decodes the same generated motion (as ``br-sdk bench`` does) ``--repeats`` times, interleaved with the
others, and the fastest pass is kept; the IK retargets it twice. Times are **CPU seconds of this process**
(``time.process_time``) with ``--threads`` torch threads, so that a machine shared with other work (whose wall
clock stalls while the scheduler runs someone else) still compares the paths fairly; ratios are decoder frames per
CPU-second over IK frames per CPU-second.

``--emulate-avx2`` runs the measurement in a subprocess that behaves as an AVX2-only x86 CPU: ATen's kernels capped
at AVX2 (``ATEN_CPU_CAPABILITY=avx2``; ``native_bf16`` then reports no bfloat16), oneDNN at AVX2
(``ONEDNN_MAX_CPU_ISA``), MKL's GEMMs at AVX2 (``MKL_ENABLE_INSTRUCTIONS``), fbgemm's int8 kernels at AVX2
(``FBGEMM_ENABLE_INSTRUCTIONS``) and numba's code generation at Haswell (``NUMBA_CPU_NAME=haswell``). Without MKL's
and fbgemm's caps the float32 GEMMs and the int8 GEMMs still use AVX-512 and the comparison is not an AVX2 one.

``--device cuda`` adds the decoder with its network on the GPU (keyframe stage on the CPU) at motion lengths from
the bench motion up to 10^5 frames, beside the CPU in wall-clock time: where the GPU starts to pay is what
:data:`br_sdk.core.device.DECODE_CUDA_MIN_FRAMES` should be. Prints one JSON document.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from br_sdk.core.device import AVX2_EMULATION_ENV, describe, resolve_device
from br_sdk.core.motion_types import HumanMotion
from br_sdk.evaluation.demo import concatenate
from br_sdk.human.generator import generate_motions
from br_sdk.retargeting.decoder import bundle_path, cpu_precision, int8_available, native_bf16
from br_sdk.retargeting.pipeline import Retargeter, RetargetOptions


def _cpu_time(fn, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t = time.process_time()
        fn()
        out.append(time.process_time() - t)
    return out


def cpu_paths(robot: str, seconds: float, repeats: int) -> dict:
    motion = concatenate(generate_motions(seconds / 60, seed=3), name="bench")
    paths = ["float32"] + (["int8"] if int8_available() else []) + (["bfloat16"] if native_bf16() else [])
    rts = {p: Retargeter(robot, RetargetOptions(precision=p, device="cpu", clearance=False, variant="full"))
           for p in paths}
    rts |= {f"{p}_network": Retargeter(robot, RetargetOptions(precision=p, device="cpu", keyframe_steps=0,
                                                               clearance=False, variant="full"))
            for p in paths}
    if bundle_path(robot, "distilled").is_file():
        rts |= {"distilled_float32": Retargeter(robot, RetargetOptions(precision="float32", variant="distilled",
                                                                       device="cpu", clearance=False)),
                "distilled_float32_network": Retargeter(robot, RetargetOptions(
                    precision="float32", variant="distilled", device="cpu", keyframe_steps=0, clearance=False))}
    ik = Retargeter(robot, RetargetOptions(method="ik", clearance=False))
    for r in rts.values():
        r.run(motion)
    ik.run(HumanMotion(motion.keypoints[:30], motion.fps))
    times: dict[str, list[float]] = {k: [] for k in rts}
    for _ in range(repeats):  # interleaved: every path sees the machine in the same state
        for k, r in rts.items():
            times[k] += _cpu_time(lambda r=r: r.run(motion), 1)
    ik_s = min(_cpu_time(lambda: ik.run(motion), 2))
    n = motion.num_frames
    ik_fps = n / ik_s
    auto, why = cpu_precision("auto")
    doc = {"frames": n, "ik_frames_per_cpu_s": ik_fps, "auto": auto, "auto_reason": why, "paths": {}}
    for k, v in times.items():
        fps = n / min(v)
        doc["paths"][k] = {"frames_per_cpu_s": fps, "ik_ratio": fps / ik_fps,
                           "frames_per_cpu_s_median": n / float(np.median(v))}
    return doc


def cuda_crossover(robot: str, seconds: float, device: torch.device) -> dict:
    """Wall-clock frames/s of the decoder (keyframe stage included) with its network on the CPU and on ``device``
    at motion lengths from the bench motion to 10^5 frames (the bench motion repeated)."""
    base = concatenate(generate_motions(seconds / 60, seed=3), name="bench")
    rts = {"cpu": Retargeter(robot, RetargetOptions(device="cpu", clearance=False)),
           "cuda": Retargeter(robot, RetargetOptions(device=str(device), clearance=False))}
    rows = []
    for frames in (base.num_frames, 2_000, 5_000, 10_000, 20_000, 50_000, 100_000):
        reps = -(-frames // base.num_frames)
        m = HumanMotion(np.tile(base.keypoints, (reps, 1, 1))[:frames], base.fps)
        row = {"frames": frames}
        for k, r in rts.items():
            r.run(m)
            ts = []
            for _ in range(3):
                t = time.perf_counter()
                r.run(m)
                ts.append(time.perf_counter() - t)
            row[f"{k}_frames_per_s"] = frames / min(ts)
        rows.append(row)
    return {"device": describe(device), "rows": rows}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="unitree_g1")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1: CPU time is then per core)")
    ap.add_argument("--emulate-avx2", action="store_true", help="measure in a subprocess capped at AVX2")
    ap.add_argument("--device", default="cpu", help="cuda (or cuda:N): add the GPU crossover table")
    ap.add_argument("--json", type=Path, help="also write the document here")
    a = ap.parse_args()
    if a.emulate_avx2:
        argv = [x for x in sys.argv[1:] if x != "--emulate-avx2"]
        r = subprocess.run([sys.executable, __file__, *argv], env={**os.environ, **AVX2_EMULATION_ENV},
                           capture_output=True, text=True)
        sys.stderr.write(r.stderr)
        if r.returncode:
            return r.returncode
        doc = json.loads(r.stdout) | {"emulated": AVX2_EMULATION_ENV}
    else:
        torch.set_num_threads(a.threads)
        warnings.filterwarnings("ignore", message=".*no content hash")
        doc = {"machine": {"cpu": platform.machine(), "processor": platform.processor(),
                           "cpu_capability": torch.backends.cpu.get_cpu_capability(), "native_bf16": native_bf16(),
                           "torch": torch.__version__, "threads": torch.get_num_threads(),
                           "load_avg": os.getloadavg()},
               "robot": a.robot, **cpu_paths(a.robot, a.seconds, a.repeats)}
        gpu = resolve_device(a.device)
        if gpu.type == "cuda":
            doc["cuda"] = cuda_crossover(a.robot, a.seconds, gpu)
    text = json.dumps(doc, indent=2)
    print(text)
    if a.json:
        a.json.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
