"""Decoder commands: ``pretrain``, ``adapt``, ``distill``, ``install-decoder``, ``bench``, ``export``, ``demo``."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from br_sdk.cli import emit_json
from br_sdk.retargeting.choices import VARIANTS


def _progress(args: argparse.Namespace) -> bool:
    return not getattr(args, "json", False) and sys.stderr.isatty()


def _log(args: argparse.Namespace):
    return (lambda *a: None) if getattr(args, "json", False) else (lambda *a: print(*a, file=sys.stderr))


# ------------------------------------------------------------------------------------------- pretrain
def add_pretrain_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("pretrain", help="pretrain the shared model and the robot's head (default on unitree_g1)")
    p.add_argument("--job", required=True, type=Path, help="job YAML (templates/jobs/pretrain.yaml)")
    p.add_argument("--resume", action="store_true", help="continue from the run's checkpoint")
    p.add_argument("--publish", action="store_true", help="copy the result into registry/decoders/")
    _add_train_options(p)


def _add_train_options(p: argparse.ArgumentParser) -> None:
    """The last options of ``pretrain`` / ``adapt`` / ``distill`` (``--device``, ``--json``) and their handler."""
    p.add_argument("--device", default=None, metavar="{auto,cpu,cuda,cuda:N}",
                   help="where training runs (overrides the job's `device`; auto = a CUDA GPU when present); under "
                        "torchrun each rank takes the GPU LOCAL_RANK")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_train, flags=TRAIN_FLAGS)


def _add_robot_job_parser(sub: argparse._SubParsersAction, command: str, help: str, folder: str
                          ) -> argparse.ArgumentParser:
    """``adapt`` / ``distill``: a job on one robot NAME; its decoder goes to ``decoders/NAME/<folder>`` of the user
    registry (installed) or of a source checkout (``--publish``)."""
    p = sub.add_parser(command, help=help)
    p.add_argument("name")
    p.add_argument("--job", type=Path, help=f"job YAML (default templates/jobs/{command}.yaml)")
    p.add_argument("--out", type=Path, help=f"run directory (default ./runs/{command}_NAME)")
    p.add_argument("--steps", type=int, help="override train.steps")
    p.add_argument("--resume", action="store_true", help="continue from the run's checkpoint")
    p.add_argument("--publish", action="store_true", help=f"copy the result into registry/decoders/NAME{folder}")
    p.add_argument("--no-install", action="store_true",
                   help=f"leave the user registry as it is (by default the new decoder is installed there, "
                        f"$BR_SDK_HOME/decoders/NAME{folder}, and used for NAME from then on)")
    _add_train_options(p)
    return p


def add_adapt_parser(sub: argparse._SubParsersAction) -> None:
    _add_robot_job_parser(sub, "adapt", "train a robot's branches on the frozen shared model", "")


def add_distill_parser(sub: argparse._SubParsersAction) -> None:
    p = _add_robot_job_parser(sub, "distill", "train a robot's distilled decoder: a narrower model of its own, on its "
                                              "full decoder's output (the default on CPUs without bfloat16)",
                              "/distilled")
    p.add_argument("--teacher", metavar="NAME_OR_PATH",
                   help="the decoder to learn from (default the job's, or NAME's full decoder)")


def add_install_decoder_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("install-decoder", help="install a decoder bundle for its robot in the user registry")
    p.add_argument("bundle", type=Path, help="a decoder.safetensors (e.g. runs/adapt_NAME/decoder.safetensors)")
    _add_allow_legacy(p, "install it re-written in the current format")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_install_decoder)


def _add_allow_legacy(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--allow-legacy", action="store_true",
                   help=f"accept a bundle of an older format, whose hash does not cover all it holds, and {what}; "
                        "only for a file whose source you trust")


def cmd_install_decoder(args: argparse.Namespace) -> int:
    """Handler of ``br-sdk install-decoder``: :func:`br_sdk.learn.runs.install_bundle`."""
    from br_sdk.learn.runs import install_bundle

    doc = install_bundle(args.bundle, args.allow_legacy)
    if args.json:
        emit_json(doc)
    else:
        print(f"installed the decoder of {doc['robot']}: {doc['installed']}")
    return 0


TRAIN_FLAGS = {"job": "--job", "device": "--device", "publish": "--publish"}
"""Parameters of :func:`br_sdk.learn.runs.train` → the flags of ``pretrain`` / ``adapt`` / ``distill`` (for their
error lines; an error in the job file itself names the job file's field)."""


def cmd_train(args: argparse.Namespace) -> int:
    """Handler of ``br-sdk pretrain`` / ``adapt`` / ``distill``: :func:`br_sdk.learn.runs.train`."""
    from br_sdk.learn.runs import train

    doc = train(args.command, robot=getattr(args, "name", None), job=args.job, out=getattr(args, "out", None),
                steps=getattr(args, "steps", None), teacher=getattr(args, "teacher", None), device=args.device,
                resume=args.resume, install=not getattr(args, "no_install", False), publish=args.publish,
                progress=_progress(args), log=_log(args))
    if not doc:  # not rank 0 under torchrun
        return 0
    if args.json:
        emit_json(doc)
    else:
        h = doc["heldout"]
        print(f"{doc['kind']} {doc['robot']}: {doc['steps']} steps in {doc['train_seconds']:.0f} s; held-out "
              f"MAMPJPE {h.get('mampjpe_mm', float('nan')):.1f} mm, Jitter {h.get('jitter_10m_s3', float('nan')):.2f}")
        print(f"run directory: {doc['run_dir']}")
        if "installed" in doc:
            print(f"installed: {doc['installed']} (br-sdk retarget ... --robot {doc['robot']} uses it)")
    return 0


# ---------------------------------------------------------------------------------------------- bench
def add_bench_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="decoder vs IK frames/s on the same motion, in one run")
    p.add_argument("--robot", default="unitree_g1")
    p.add_argument("--seconds", type=float, default=20.0, help="length of the generated motion (30 fps)")
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--decoder", metavar="PATH", default=None,
                   help="this bundle (or a run directory) instead of the robot's installed or shipped decoder")
    p.add_argument("--device", default="cpu", metavar="{auto,cpu,cuda,cuda:N}",
                   help="cpu (default): the CPU figures; cuda (or auto with a GPU): the decoder's network on the GPU "
                        "too, beside the CPU figures of the same run")
    p.add_argument("--variant", choices=VARIANTS, default="auto",
                   help="which of the robot's decoders runs as the default (auto: its distilled decoder on CPUs "
                        "without bfloat16 where it has one); the full decoder's figures are reported beside a "
                        "distilled one's")
    p.add_argument("--stream", action="store_true",
                   help="instead: br_sdk.stream's per-frame latency (push → robot frame) at lookahead 0 and 4")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench, flags={"device": "--device"})  # evaluation.bench.bench's parameter


def cmd_bench(args: argparse.Namespace) -> int:
    if getattr(args, "stream", False):
        from br_sdk.stream.bench import bench_stream

        doc = bench_stream(args.robot, seconds=args.seconds, seed=args.seed)
        if args.json:
            emit_json(doc)
        else:
            for lookahead, row in doc["by_lookahead"].items():
                print(f"{doc['robot']} stream, lookahead {lookahead}: p50 {row['p50_ms']:.2f} ms, p99 "
                      f"{row['p99_ms']:.2f} ms per frame ({doc['precision']}, {doc['frames']} frames)")
        return 0
    from br_sdk.evaluation.bench import bench

    doc = bench(args.robot, args.seconds, args.seed, decoder=args.decoder, device=args.device, variant=args.variant)
    if args.json:
        emit_json(doc)
    else:
        print(f"{doc['robot']}: {doc['frames']} frames; decoder {doc['decoder_frames_per_s']:.0f} frames/s, "
              f"IK {doc['ik_frames_per_s']:.1f} frames/s, ratio {doc['decoder_ik_ratio']:.0f}× ({doc['precision']}"
              + (f"; float32 {doc['decoder_ik_ratio_float32']:.0f}×" if "decoder_ik_ratio_float32" in doc else "")
              + f"; network alone {doc['decoder_ik_ratio_network']:.0f}×)")
        print(f"path {doc['path']}: {doc['variant']} decoder ({doc['variant_reason']}), {doc['precision_reason']}")
        if "decoder_ik_ratio_full" in doc:
            print(f"full decoder ({doc['full_precision']}): {doc['decoder_frames_per_s_full']:.0f} frames/s, "
                  f"ratio {doc['decoder_ik_ratio_full']:.0f}×")
        dec = doc["pipeline"]["decoder"]
        print(f"default pipeline (planted feet + clearance): decoder {doc['pipeline_frames_per_s']:.0f} frames/s, "
              f"IK {doc['ik_pipeline_frames_per_s']:.1f} frames/s, ratio {doc['pipeline_ik_ratio']:.0f}×; post "
              f"stages {100 * doc['pipeline_post_share']:.0f} % of the decoder's (" + ", ".join(
                  f"{k} {1e3 * v['s']:.1f} ms, {v['frames_changed']} frames" for k, v in dec["stages"].items()) + ")")
        acc = doc["accuracy"]
        print("MAMPJPE on this motion: " + ", ".join(f"{k} {v['mampjpe_mm']:.1f} mm" for k, v in acc.items()
                                                     if isinstance(v, dict))
              + f" (bound {acc['bound_mm']:.1f} mm: {'within' if acc['within_bound'] else 'OUTSIDE'})")
        if "cuda" in doc:
            c = doc["cuda"]
            print(f"{c['device']['device']} ({c['device']['name']}): {c['frames_per_s_batch1']:.0f} frames/s on this "
                  f"motion, {c['frames_per_s_long']:.0f} on {c['long_frames']} frames (CPU: "
                  f"{c['cpu_frames_per_s_long']:.0f})")
    return 0


# --------------------------------------------------------------------------------------------- export
def add_export_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a robot's decoder for another project: the bundle, or --onnx its network")
    p.add_argument("robot", metavar="NAME", help="robot name (its installed or shipped decoder) or a decoder bundle "
                                                 "path; the bundle written carries the spec, the mesh-free kinematic "
                                                 "model and an integrity hash, so it loads where the robot is not "
                                                 "registered")
    p.add_argument("--out", type=Path, required=True, help="FILE.safetensors (bundle) or, with --onnx, FILE.onnx")
    p.add_argument("--onnx", action="store_true", help="the network as ONNX (needs pip install 'br-sdk[onnx]')")
    p.add_argument("--variant", choices=VARIANTS[1:], default="full",
                   help="for a robot name: its full decoder (default) or its distilled one")
    _add_allow_legacy(p, "write it in the current format (a file that fails its check is never re-written)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_export, flags=EXPORT_FLAGS)


EXPORT_FLAGS = {"out": "--out", "onnx": "--onnx"}
"""Parameters of :func:`br_sdk.learn.export.export_decoder` → the flags of ``br-sdk export``."""


def cmd_export(args: argparse.Namespace) -> int:
    """Handler of ``br-sdk export``: :func:`br_sdk.learn.export.export_decoder`."""
    from br_sdk.learn.export import export_decoder

    doc = export_decoder(args.robot, args.out, onnx=args.onnx, variant=args.variant, allow_legacy=args.allow_legacy)
    if args.json:
        emit_json(doc)
        return 0
    what = "ONNX network" if args.onnx else "decoder bundle"
    print(f"wrote {args.out} ({what} of {doc['robot']}, {doc['bytes'] / 1e6:.1f} MB)")
    if doc.get("max_abs_diff") is not None:
        print(f"onnxruntime vs torch on a 3 s walk: max |Δ| {doc['max_abs_diff']:.1e}")
    return 0


# ----------------------------------------------------------------------------------------------- demo
def add_demo_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="decode a generated motion for every robot with a decoder; write a report")
    p.add_argument("--out", type=Path, default=Path("br_sdk_demo"))
    p.add_argument("--robots", nargs="*")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    from br_sdk.evaluation.demo import run_demo

    t = time.perf_counter()
    log = _log(args)
    doc = run_demo(args.out, args.robots, args.seed, progress=log)
    doc["seconds"] = round(time.perf_counter() - t, 1)
    if args.json:
        emit_json(doc)
        return 0
    print((args.out / "report.md").read_text())
    print(f"wrote {args.out}/ in {doc['seconds']:.0f} s")
    return 0
