"""``br-sdk bench``: decoder and IK throughput on the same generated motion, both warm, in one run.

Both go through the retargeting pipeline (:class:`br_sdk.retargeting.pipeline.Retargeter`), as a user's call does.
This machine's speed drifts over seconds, so the decoder's timed passes are interleaved with IK's and the fastest
of each is reported (medians beside them).

The report says which CPU path ran and why (``path``, ``precision``, ``precision_reason``, ``cpu_capability``:
:func:`br_sdk.retargeting.decoder.cpu_precision`). With ``device`` a CUDA GPU, ``cuda`` holds the decoder with its
network on the GPU (keyframe stage on the CPU) on the bench motion and on :data:`CUDA_LONG_FRAMES` frames, beside
the CPU's figures on the same long motion, from the same run. ``accuracy`` holds the errors of the outputs that
were timed (the decoder path that ran, IK, and the full decoder beside a distilled one) on the same motion.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from br_sdk.core.device import check_device, describe, resolve_device
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.evaluation.demo import concatenate
from br_sdk.evaluation.scores import evaluate
from br_sdk.human.generator import generate_motions
from br_sdk.retargeting.clearance import clear
from br_sdk.retargeting.pipeline import Retargeter, RetargetOptions
from br_sdk.robots.embodiment import Embodiment

BENCH_REPEATS = 60
"""Timed decoder passes over the motion ; the fastest one is reported, and the
median beside it."""
IK_REPEATS = 3
"""Timed IK passes over the motion , after an untimed warm-up on its first
:data:`IK_WARMUP_FRAMES` frames (a process's first call is slower), each after a third of the decoder's
passes (this machine's speed drifts over seconds); the fastest one is reported, like the decoder's."""
IK_WARMUP_FRAMES = 30
PIPELINE_REPEATS = 3
"""Timed passes of each method's default pipeline (:data:`PIPELINE_STAGES` included) per IK round, interleaved
with the others like the methods' own passes; the fastest one is reported."""
PIPELINE_STAGES = (("plant_feet", "plant"), ("clearance", "clearance"))
"""The post stages of the default pipeline: (name in the report, prefix of their keys in the pipeline's summary)."""
CUDA_LONG_FRAMES = 100_000
"""Frames of the long motion of the CUDA figures (the bench motion repeated)."""
CUDA_REPEATS = 5
"""Timed passes of each CUDA figure (after a warm-up pass); the fastest is reported."""
ACCURACY_KEYS = ("mampjpe_mm", "mampjpe_paper_mm", "jitter_10m_s3", "fail65_pct", "viol_pct")
"""The :func:`br_sdk.evaluation.scores.evaluate` metrics ``accuracy`` reports for each timed method."""


def bench(robot: str, seconds: float = 20.0, seed: int = 3, decoder: str | Path | None = None,
          device: str = "cpu", variant: str = "auto") -> dict:
    """Decoder and IK throughput on one generated motion; ``decoder_ik_ratio`` = decoder / IK frames/s, both the
    fastest of their timed passes, both warm.

    The decoder runs as shipped: its default precision (``auto``: bfloat16 layers where the CPU has bfloat16 matrix
    instructions; where that is bfloat16, the float32 figures are reported beside it) and its Gauss-Newton keyframe
    stage (the network alone, ``keyframe_steps`` = 0, is reported beside it as ``*_network``). Where the default
    precision is not float32 (bfloat16, or int8 on CPUs without bfloat16), float32's figures are reported beside it.
    ``variant``: which of the robot's decoders is the default (:data:`br_sdk.retargeting.decoder.VARIANTS`;
    ``auto`` = its distilled decoder on a CPU without bfloat16 where it has one); where that is the distilled one,
    the full decoder's figures (at its own default precision) are reported beside it (``*_full``).

    ``device``: ``cpu`` (default) or a CUDA device (``cuda``, ``cuda:N``, ``auto`` with a GPU) for the ``cuda``
    figures; the CPU figures are measured either way, with the network on the CPU.

    The ratio compares the methods: both run without the planted-feet and clearance stages, which come after either
    method and are the same code for both (:mod:`br_sdk.retargeting.planted`,
    :mod:`br_sdk.retargeting.clearance`); its time on the decoder's output of the same
    motion is reported beside them (``clearance_ms``, ``clearance_fixed_frames``) together with the frames/s of
    decoder + clearance and IK + clearance (``*_with_clearance``), from the same run.

    What a user gets is the default pipeline (:func:`pipeline_figures`): each method exactly as ``br_sdk.retarget``
    runs it with its defaults (planted feet and clearance on; the network on the CPU), timed in the same rounds:
    ``pipeline_frames_per_s``, ``pipeline_ik_ratio`` and per post stage the frames it changed and its seconds."""
    gpu = resolve_device(check_device(device, field="device"), field="device")
    motion = concatenate(generate_motions(seconds / 60, seed=seed), name="bench")
    decoders, ik, pipelines = _retargeters(robot, decoder, variant)
    default = decoders["default"]
    outs = _warm(motion, decoders, ik, pipelines)
    reps, ik_times, ik_out, runs = _timed_rounds(motion, decoders, ik, pipelines)
    doc = _throughput(motion, decoders, reps, ik_times)
    out = outs["default"]
    doc["accuracy"] = accuracy(motion, default.emb, {"decoder": out, "ik": ik_out}
                               | ({"full": outs["full"]} if "full" in outs else {}))
    doc |= _clearance_figures(motion, out, default.emb, min(reps["default"]), min(ik_times))
    doc |= pipeline_figures(motion.num_frames, runs, doc["ik_frames_per_s"])
    if gpu.type == "cuda":
        doc["cuda"] = cuda_figures(robot, motion, decoder, gpu, default)
    return doc


def _retargeters(robot: str, decoder: str | Path | None, variant: str
                 ) -> tuple[dict[str, Retargeter], Retargeter, dict[str, Retargeter]]:
    """The retargeters :func:`bench` times: the decoders without the post stages (``default``, ``network`` = no
    keyframe stage, ``float32`` where the default precision is another, ``full`` where the default is the distilled
    decoder), IK without them, and each method's default pipeline (``decoder``, ``ik``); networks on the CPU."""
    bare = {"clearance": False, "plant_feet": False}  # the method alone
    default = Retargeter(robot, RetargetOptions(decoder=decoder, device="cpu", **bare, variant=variant))
    dec = default.decoder
    decoders = {"default": default,
                "network": Retargeter(robot, RetargetOptions(decoder=decoder, keyframe_steps=0, device="cpu",
                                                             **bare, variant=dec.variant))}
    if dec.active_precision != "float32":
        decoders["float32"] = Retargeter(robot, RetargetOptions(decoder=decoder, precision="float32", device="cpu",
                                                                **bare, variant=dec.variant))
    if dec.variant == "distilled":
        decoders["full"] = Retargeter(robot, RetargetOptions(decoder=decoder, device="cpu", **bare,
                                                             variant="full"))
    ik = Retargeter(robot, RetargetOptions(method="ik", **bare))
    # each method as br_sdk.retarget runs it with its defaults (planted feet and clearance on), on the CPU
    pipelines = {"decoder": Retargeter(robot, RetargetOptions(decoder=decoder, device="cpu", variant=variant)),
                 "ik": Retargeter(robot, RetargetOptions(method="ik"))}
    return decoders, ik, pipelines


def _warm(motion: HumanMotion, decoders: dict[str, Retargeter], ik: Retargeter, pipelines: dict[str, Retargeter]
          ) -> dict[str, RobotMotion]:
    """One untimed pass of each retargeter (IK's on the first :data:`IK_WARMUP_FRAMES` frames; the post stages'
    first call compiles their kernels). Returns the decoders' outputs on ``motion`` (the timed passes repeat them)."""
    outs = {k: d.run(motion)[0] for k, d in decoders.items()}
    ik.run(HumanMotion(motion.keypoints[:IK_WARMUP_FRAMES], motion.fps))
    pipelines["decoder"].run(motion)
    pipelines["ik"].run(HumanMotion(motion.keypoints[:IK_WARMUP_FRAMES], motion.fps))
    return outs


def _timed_rounds(motion: HumanMotion, decoders: dict[str, Retargeter], ik: Retargeter,
                  pipelines: dict[str, Retargeter]
                  ) -> tuple[dict[str, list[float]], list[float], RobotMotion, dict[str, list[tuple[float, dict]]]]:
    """:data:`IK_REPEATS` rounds, each of a share of the :data:`BENCH_REPEATS` decoder passes, one IK pass and
    :data:`PIPELINE_REPEATS` decoder pipeline passes + one IK pipeline pass, so all see the machine in the same
    state. Returns the decoders' pass times (s) by name, IK's (s), IK's output, and each pipeline's (s, summary)."""
    reps: dict[str, list[float]] = {k: [] for k in decoders}
    runs: dict[str, list[tuple[float, dict]]] = {k: [] for k in pipelines}
    ik_times = []
    for _ in range(IK_REPEATS):
        for _ in range(BENCH_REPEATS // IK_REPEATS):  # the best of many short repetitions: without the scheduler
            for k, d in decoders.items():
                t = time.perf_counter()
                d.run(motion)
                reps[k].append(time.perf_counter() - t)
        t = time.perf_counter()
        ik_out, _ = ik.run(motion)
        ik_times.append(time.perf_counter() - t)
        for _ in range(PIPELINE_REPEATS):
            t = time.perf_counter()
            _, summary = pipelines["decoder"].run(motion)
            runs["decoder"].append((time.perf_counter() - t, summary))
        t = time.perf_counter()
        _, summary = pipelines["ik"].run(motion)
        runs["ik"].append((time.perf_counter() - t, summary))
    return reps, ik_times, ik_out, runs


def _throughput(motion: HumanMotion, decoders: dict[str, Retargeter], reps: dict[str, list[float]],
                ik_times: list[float]) -> dict:
    """The report's throughput figures (frames/s, fastest and median pass; decoder / IK ratios) from the pass times
    (s) of :func:`_timed_rounds`, and which decoder path ran and why."""
    dec = decoders["default"].decoder
    ik_fps = motion.num_frames / min(ik_times)
    dec_fps = motion.num_frames / min(reps["default"])
    doc = {"robot": decoders["default"].emb.name, "decoder": str(dec.path), "frames": motion.num_frames,
           "fps": motion.fps, "decoder_frames_per_s": dec_fps,
           "decoder_frames_per_s_median": motion.num_frames / float(np.median(reps["default"])),
           "ik_frames_per_s": ik_fps, "ik_frames_per_s_median": motion.num_frames / float(np.median(ik_times)),
           "decoder_ik_ratio": dec_fps / ik_fps,
           "precision": dec.active_precision,
           "path": f"cpu/{dec.active_precision}" + ("/distilled" if dec.variant == "distilled" else ""),
           "variant": dec.variant, "variant_reason": dec.variant_reason, "precision_reason": dec.precision_reason,
           "cpu_capability": torch.backends.cpu.get_cpu_capability(),
           "keyframe_steps": dec.keyframe_steps,
           "keyframe_every": dec.keyframe_every, "torch_threads": torch.get_num_threads()}
    net_fps = motion.num_frames / min(reps["network"])
    doc |= {"decoder_frames_per_s_network": net_fps, "decoder_ik_ratio_network": net_fps / ik_fps}
    if "float32" in reps:
        fps32 = motion.num_frames / min(reps["float32"])
        doc |= {"decoder_frames_per_s_float32": fps32, "decoder_ik_ratio_float32": fps32 / ik_fps}
    if "full" in reps:
        fps_full = motion.num_frames / min(reps["full"])
        doc |= {"decoder_frames_per_s_full": fps_full, "decoder_ik_ratio_full": fps_full / ik_fps,
                "full_precision": decoders["full"].decoder.active_precision}
    return doc


def _clearance_figures(motion: HumanMotion, out: RobotMotion, emb: Embodiment, dec_s: float, ik_s: float) -> dict:
    """The clearance stage on the decoder's output ``out``: its fastest of three passes (ms), the frames it fixed,
    and the frames/s of each method followed by it (``dec_s``, ``ik_s``: the methods' fastest pass, s)."""
    clear_times = []
    for _ in range(3):
        t = time.perf_counter()
        cleared = clear(out, emb)
        clear_times.append(time.perf_counter() - t)
    dt_clear = min(clear_times)
    return {"clearance_ms": 1e3 * dt_clear, "clearance_fixed_frames": int(cleared.extras["clearance_fixed"].sum()),
            "decoder_frames_per_s_with_clearance": motion.num_frames / (dec_s + dt_clear),
            "ik_frames_per_s_with_clearance": motion.num_frames / (ik_s + dt_clear)}


def pipeline_figures(frames: int, runs: dict[str, list[tuple[float, dict]]], ik_fps: float) -> dict:
    """The default pipeline of each method from its timed passes ``runs`` (seconds, the pipeline's summary): the
    fastest pass's frames/s, and per post stage (:data:`PIPELINE_STAGES`) the frames it changed and its seconds
    (the fastest pass's stage seconds, so the share is of the same pass), and the stages' share of the pass.

    Top-level keys: ``pipeline_frames_per_s`` (the decoder's), ``ik_pipeline_frames_per_s``,
    ``pipeline_ik_ratio`` (decoder pipeline / IK pipeline), ``pipeline_method_ik_ratio`` (decoder pipeline / IK
    alone, ``ik_fps``), ``pipeline_post_share`` (the decoder pipeline's post stages / its whole time);
    ``pipeline`` holds both methods' details."""
    detail = {}
    for method, passes in runs.items():
        dt, summary = min(passes, key=lambda p: p[0])
        stages = {name: {"frames_changed": int(summary.get(f"{key}_changed_frames", 0)),
                         "s": float(summary.get(f"{key}_s", 0.0))} for name, key in PIPELINE_STAGES}
        post = sum(v["s"] for v in stages.values())
        detail[method] = {"frames_per_s": frames / dt, "s": dt,
                          "frames_per_s_median": frames / float(np.median([p[0] for p in passes])),
                          "method_s": frames / summary["frames_per_s"], "stages": stages, "post_s": post,
                          "post_share": post / dt}
    dec, ik = detail["decoder"], detail["ik"]
    return {"pipeline_frames_per_s": dec["frames_per_s"], "ik_pipeline_frames_per_s": ik["frames_per_s"],
            "pipeline_ik_ratio": dec["frames_per_s"] / ik["frames_per_s"],
            "pipeline_method_ik_ratio": dec["frames_per_s"] / ik_fps, "pipeline_post_share": dec["post_share"],
            "pipeline": detail}


def accuracy(motion: HumanMotion, emb: Embodiment, outputs: dict) -> dict:
    """Errors (:data:`ACCURACY_KEYS`, :func:`~br_sdk.evaluation.scores.evaluate`) of each timed method's output on
    the bench motion, without the clearance stage as timed, and the decoder's bound ``max(1.15 × IK, IK + 5 mm)``
    on MAMPJPE (conformed targets)."""
    doc: dict = {"motion": f"the bench motion ({motion.num_frames} frames), no clearance stage"}
    for name, out in outputs.items():
        m = evaluate(out, motion, emb)
        doc[name] = {k: float(m[k]) for k in ACCURACY_KEYS}
    ik = doc["ik"]["mampjpe_mm"]
    doc["bound_mm"] = max(1.15 * ik, ik + 5.0)
    doc["within_bound"] = doc["decoder"]["mampjpe_mm"] <= doc["bound_mm"]
    return doc


def cuda_figures(robot: str, motion: HumanMotion, decoder: str | Path | None, gpu: torch.device,
                 cpu: Retargeter) -> dict:
    """Decoder frames/s with its network on ``gpu`` (keyframe stage on the CPU) on ``motion`` (one motion = batch 1)
    and on :data:`CUDA_LONG_FRAMES` frames of it repeated, the network alone on the long motion, and ``cpu``'s
    frames/s on the same long motion; each the fastest of :data:`CUDA_REPEATS` passes after a warm-up."""
    reps = -(-CUDA_LONG_FRAMES // motion.num_frames)
    long = HumanMotion(np.tile(motion.keypoints, (reps, 1, 1))[:CUDA_LONG_FRAMES], motion.fps)
    on_gpu = Retargeter(robot, RetargetOptions(decoder=decoder, device=str(gpu), clearance=False))
    net_gpu = Retargeter(robot, RetargetOptions(decoder=decoder, device=str(gpu), keyframe_steps=0, clearance=False))

    def fps(r: Retargeter, m: HumanMotion, n: int = CUDA_REPEATS) -> float:
        r.run(m)
        times = []
        for _ in range(n):
            t = time.perf_counter()
            r.run(m)
            times.append(time.perf_counter() - t)
        return m.num_frames / min(times)

    return {"device": describe(gpu), "precision": "bfloat16" if on_gpu.decoder.stack(gpu)[5] else "float32",
            "frames_per_s_batch1": fps(on_gpu, motion), "long_frames": long.num_frames,
            "frames_per_s_long": fps(on_gpu, long), "frames_per_s_long_network": fps(net_gpu, long),
            "cpu_frames_per_s_long": fps(cpu, long, 2)}
