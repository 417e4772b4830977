"""``br-sdk retarget`` and ``br-sdk evaluate`` (docs/design.md §6).

- ``retarget INPUT --robot NAME [--method decoder|ik] [--targets conformed|paper] [--keyframe-steps N]
  [--polish N [--polish-above MM]] [--precision P] [--device D] [--refine] --out OUT.npz [--json]``: human motion
  file → robot motion npz (docs/design.md §7) through :class:`br_sdk.retargeting.pipeline.Retargeter`; prints frames,
  fps, frames/s and, for IK, the residual and the frames that hit the iteration cap. ``--keyframe-steps`` sets the
  decoder's last stage (Gauss-Newton steps on keyframes; 0 = the network alone); ``--polish N`` follows the decoder
  with N batched Gauss-Newton steps on every frame, with ``--polish-above MM`` only on the frames it misses by more
  than MM; ``--precision`` sets the decoder's networks' arithmetic; ``--refine`` applies contact-aware refinement
  and reports its contact and support frames; the planted-feet stage (support soles flat on the floor) runs by
  default, ``--no-plant-feet`` skips it.
- ``retarget DIR --robot NAME --out OUTDIR [--workers N | --ray [ADDRESS]] [--overwrite]``: every .bvh / .npz / .npy
  under DIR through :func:`br_sdk.datasets.engine.run_folder` (N worker processes, default the usable cores, or Ray
  tasks), outputs that are up to date kept (resume by content: each output records its input's sha256, the robot's
  spec hash, the decoder's hash and the options; any other is redone), failures listed and the rest done, and
  ``OUTDIR/manifest.jsonl`` + ``OUTDIR/report.md`` written; SIGINT stops cleanly (exit 130). docs/datasets.md.
- ``report OUTDIR [--source DIR] [--json]``: rebuild ``report.md`` from the manifest (with ``--source``, and a rendered
  clip).
- ``--max-frames N`` (both): the input size limit (default 2 h at 30 fps, checked before the frames are read).
- ``evaluate INPUT --robot NAME [--method decoder|ik] [--motion ROBOT.npz] [--json]``: the metrics of
  docs/design.md §8 of the retargeted (or the given) robot motion against the human motion INPUT; ``evaluate DIR
  [--exec] [--out OUTDIR] [--workers N | --ray [ADDRESS]]`` the same engine as ``retarget DIR`` (with --out its
  outputs, manifest and report).
"""
from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path

from br_sdk.cli import add_json_option, add_robot_option
from br_sdk.core.errors import BrSdkError
from br_sdk.retargeting.choices import KEYFRAME_EVERY, KEYFRAME_STEPS, METHODS, PRECISIONS, VARIANTS

# Imports of numpy / MuJoCo / torch stay inside the handlers so `br-sdk --help` stays fast.

FOLDER_FLAGS = {"src": "INPUT", "out": "--out", "decoder": "--decoder", "device": "--device", "workers": "--workers",
                "ray": "--ray"}
"""Parameters of the library calls of ``retarget`` / ``evaluate`` (``RetargetOptions``,
:func:`~br_sdk.datasets.engine.run_folder`) → their flags (for the error lines)."""


def _options(args: argparse.Namespace):
    """The :class:`~br_sdk.retargeting.pipeline.RetargetOptions` the flags ask for (checked)."""
    from dataclasses import replace

    from br_sdk.retargeting.ik import PAPER_IK_OPTIONS, IKOptions
    from br_sdk.retargeting.pipeline import RetargetOptions

    ik = PAPER_IK_OPTIONS if getattr(args, "targets", "conformed") == "paper" else IKOptions()
    if getattr(args, "max_iters", None) is not None:
        if args.max_iters < 1:
            raise BrSdkError(f"--max-iters must be at least 1, got {args.max_iters}", field="--max-iters")
        ik = replace(ik, max_iters=args.max_iters)
    if getattr(args, "collision", False):
        ik = replace(ik, collision_avoidance=True)
    if getattr(args, "no_velocity_limits", False):
        ik = replace(ik, velocity_limits=False)
    if args.polish_above and not args.polish:
        raise BrSdkError("--polish-above selects the frames --polish works on", field="--polish-above",
                         fix="add --polish N (e.g. --polish 2), or drop --polish-above")
    if args.method == "decoder" and args.keyframe_steps < 0:
        raise BrSdkError(f"--keyframe-steps must be ≥ 0, got {args.keyframe_steps}", field="--keyframe-steps",
                         fix=f"e.g. --keyframe-steps {KEYFRAME_STEPS}, or 0 for the network alone")
    if args.method != "decoder" and args.polish:
        raise BrSdkError("--polish starts from the decoder's output", field="--polish",
                         fix="use --method decoder with --polish, or drop --polish")
    if getattr(args, "physics", False):
        import br_sdk.physics.trajopt  # noqa: F401  (registers the dynamics stage)
    device = _device(args)
    if args.method != "decoder" and device not in ("auto", "cpu"):
        raise BrSdkError("the IK runs on the CPU", field="--device", fix="drop --device, or use --method decoder")
    opt = RetargetOptions(method=args.method, refine=args.refine, polish=args.polish,
                          polish_above_mm=args.polish_above, precision=args.precision,
                          keyframe_steps=args.keyframe_steps, decoder=getattr(args, "decoder", None), ik_options=ik,
                          targets=getattr(args, "targets", "conformed"), device=device,
                          clearance=not getattr(args, "no_clearance", False), balance=getattr(args, "balance", False),
                          level_feet=getattr(args, "level_feet", False), variant=getattr(args, "variant", "auto"),
                          physics=getattr(args, "physics", False),
                          plant_feet=not getattr(args, "no_plant_feet", False))
    opt.check()
    return opt


def _device(args: argparse.Namespace) -> str:
    """``--device`` checked, a CUDA device this machine lacks refused naming the flag (br_sdk.core.device)."""
    from br_sdk.core.device import check_device, resolve_device

    device = check_device(getattr(args, "device", "auto"), field="--device")
    if device != "auto":
        resolve_device(device, field="--device")
    return device


def _add_ik_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--method", choices=METHODS, default="decoder",
                   help="decoder: the robot's shipped decoder (default); ik: per-frame IK, the oracle")
    p.add_argument("--refine", action="store_true",
                   help="contact-aware refinement: contact feet on the ground, support feet anchored (lower-body IK)")
    p.add_argument("--targets", choices=("conformed", "paper"), default="conformed",
                   help="target convention: conformed (default: the source given the robot's trunk) or paper (eq. 4 "
                        "on the source joints as they are, pelvis = the source's root joint)")
    p.add_argument("--polish", type=int, default=0, metavar="N",
                   help="decoder only: then N batched Gauss-Newton steps on the keypoints from the decoder's output")
    p.add_argument("--polish-above", type=float, default=0.0, metavar="MM",
                   help="with --polish: polish only the frames the decoder misses by more than MM (mean keypoint "
                        "error, mm); 0 = every frame")
    p.add_argument("--keyframe-steps", type=int, default=KEYFRAME_STEPS, metavar="N",
                   help=f"decoder only: Gauss-Newton steps of its last stage, on every {KEYFRAME_EVERY}th model frame "
                        f"(default {KEYFRAME_STEPS}); 0 = the network's output alone")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="decoder only: of its shared network; auto = bfloat16 where the CPU multiplies it natively")
    p.add_argument("--decoder", metavar="PATH", default=None,
                   help="decoder only: this bundle (or a run directory holding decoder.safetensors) instead of the "
                        "robot's installed or shipped decoder")
    p.add_argument("--variant", choices=VARIANTS, default="auto",
                   help="decoder only: which of the robot's decoders; auto (default) = its distilled decoder on CPUs "
                        "without bfloat16 where it has one (faster there), else the full one (docs/hardware.md)")
    p.add_argument("--device", default="auto", metavar="{auto,cpu,cuda,cuda:N}",
                   help="decoder only: where its network runs; auto (default) = the CPU, or a CUDA GPU for long "
                        "motions (docs/hardware.md); the keyframe stage and the IK run on the CPU")
    p.add_argument("--max-iters", type=int, default=None, help="IK iteration cap per frame (default 20)")
    p.add_argument("--collision", action="store_true", help="IK avoids limb-limb collisions (slower)")
    p.add_argument("--balance", action="store_true",
                   help="with --refine: also shift the root so the zero-moment point stays over the feet in contact "
                        "(what the feasibility verdict needs; docs/physics.md)")
    p.add_argument("--level-feet", action="store_true",
                   help="accepted for compatibility, does nothing: support feet are planted flat by default "
                        "(--no-plant-feet turns that off)")
    p.add_argument("--no-plant-feet", action="store_true",
                   help="skip the planted-feet stage, which puts each support sole flat on the floor where it landed "
                        "(docs/execution.md)")
    p.add_argument("--no-clearance", action="store_true",
                   help="keep the method's raw output: skip the last stage, which separates interpenetrating limbs and "
                        "lifts the root where a geom is in the ground (docs/physics.md)")
    p.add_argument("--no-velocity-limits", action="store_true", help="ignore joint velocity limits")
    p.add_argument("--units", default=None, metavar="UNIT",
                   help="units of the input (m, cm, mm, inch, cmu or metres per unit); default: detected (BVH) or "
                        "metres (.npz, checked against a plausible body height)")
    p.add_argument("--body-model", default=None, metavar="DIR",
                   help="AMASS input: the folder of the SMPL-H / SMPL-X model .npz files you obtained "
                        "(default: $BR_SDK_BODY_MODELS; docs/formats.md)")
    p.add_argument("--height", type=float, default=None, metavar="M",
                   help="video input: the person's height in metres (default 1.70; docs/live.md)")
    p.add_argument("--fps", type=float, default=None, metavar="F",
                   help="the input's frame rate where the file has none (HumanML3D .npy: default 20); other inputs "
                        "are resampled to F")
    _add_max_frames_argument(p)
    p.add_argument("--fill-gaps", action="store_true",
                   help="interpolate frames with NaN/inf keypoints (mocap gaps) instead of refusing the file")
    add_json_option(p)


def _add_max_frames_argument(p: argparse.ArgumentParser) -> None:
    """``--max-frames N``: the size limit of the input motion (br_sdk.core.motion_types.MAX_FRAMES)."""
    p.add_argument("--max-frames", type=int, default=None, metavar="N",
                   help="the most frames an input may hold or be resampled to; also bounds its duration to N/30 s "
                        "(default 216000: 2 h at 30 fps; docs/design.md §7)")


def _add_folder_arguments(p: argparse.ArgumentParser, overwrite_help: str) -> None:
    """The folder form's ``--overwrite`` (its help ``overwrite_help``), ``--workers N``, ``--ray [ADDRESS]`` and
    ``--feasibility`` (docs/datasets.md)."""
    p.add_argument("--overwrite", action="store_true", help=overwrite_help)
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="folder input: worker processes (default: $BR_SDK_WORKERS, else the usable cores); each "
                        "loads the robot and the decoder once")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="folder input: run the clips as Ray tasks, on the cluster at ADDRESS (HEAD:6379) or, "
                        "without one, a local Ray (pip install 'br-sdk[ray]'; docs/datasets.md)")
    p.add_argument("--feasibility", action="store_true",
                   help="folder input: also the dynamic-feasibility verdict of each clip, in the manifest")


def _refuse_folder_flags(args: argparse.Namespace) -> None:
    """``--workers``, ``--ray`` and ``--feasibility`` are the folder form's: with one file, one line saying so."""
    given = [f for f, on in (("--workers", args.workers is not None), ("--ray", args.ray is not None),
                             ("--feasibility", args.feasibility)) if on]
    if given:
        raise BrSdkError(f"{given[0]} is for a folder of motions", file=args.input, field=given[0],
                         fix="give a folder as INPUT, or drop it (one file: br-sdk playback --physics gives the "
                             "feasibility verdict)")


def _run_folder(args: argparse.Namespace, out: Path | None, *, execute: bool = False, what: str = "retarget"):
    """:func:`br_sdk.datasets.engine.run_folder` with the flags; returns (doc, exit status or None). SIGINT: the
    line saying how many clips are done on stderr and status 130."""
    from br_sdk.cli import progress_bar
    from br_sdk.datasets.engine import FolderInterrupted, run_folder
    from br_sdk.retargeting.pipeline import check_folder, motion_files

    src = Path(args.input)
    files = check_folder(src, out) if out is not None else motion_files(src)
    options = _options(args)
    if args.ray is not None and args.workers is not None:
        raise BrSdkError("--workers sets the local pool; Ray runs as many tasks as the cluster has CPUs",
                         field="--workers", fix="drop --workers with --ray")
    try:
        # the folder job's bar: clips/s and ETA
        with progress_bar(len(files), f"{what} {args.robot}", show=not args.json, unit="clip",
                          smoothing=0.1) as progress:
            doc = run_folder(src, out, args.robot, options, workers=args.workers, ray=args.ray or None,
                             use_ray=args.ray is not None, overwrite=getattr(args, "overwrite", False),
                             progress=progress, units=_units(args), fps=args.fps, max_frames=args.max_frames,
                             fill_gaps=args.fill_gaps, body_model=args.body_model, feasibility=args.feasibility,
                             execute=execute)
    except FolderInterrupted as e:
        print(str(e), file=sys.stderr)
        return e.doc, 130
    return doc, None


def _units(args: argparse.Namespace) -> str | float | None:
    u = getattr(args, "units", None)
    if u is None:
        return None
    try:
        return float(u)
    except ValueError:
        return u


def _load_kwargs(args: argparse.Namespace) -> dict:
    """The keywords of :func:`br_sdk.human.loader.load_motion` the flags give."""
    return {"units": _units(args), "fps": args.fps, "height": args.height, "max_frames": args.max_frames,
            "fill_gaps": args.fill_gaps, "body_model": args.body_model}


def _capped_line(summary: dict) -> str:
    n = summary["cap_hit_frames"]
    if not n:
        return "frames that hit the iteration cap: 0"
    idx = summary["cap_hit_frame_indices"]
    more = ", ..." if n > len(idx) else ""
    return f"frames that hit the iteration cap: {n} ({', '.join(map(str, idx[:20]))}{more if n > 20 else ''})"


# ------------------------------------------------------------------------------------------------ retarget
def add_retarget_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("retarget", help="human motion file → robot motion npz (decoder, or --method ik)")
    p.add_argument("input", help="human motion (.bvh or .npz), or a folder of them")
    add_robot_option(p)
    p.add_argument("--out", required=True, help="robot motion .npz to write (docs/design.md §7); a folder for a folder")
    _add_folder_arguments(p, "folder input: redo outputs that are up to date")
    p.add_argument("--physics", action="store_true",
                   help="last, the dynamics stage: joint torques and contact forces that produce the motion, the "
                        "motion made consistent with them (extra physics; docs/physics.md)")
    _add_ik_arguments(p)
    p.set_defaults(func=cmd_retarget, flags=FOLDER_FLAGS)


def cmd_retarget(args: argparse.Namespace) -> int:
    """Handler of ``br-sdk retarget``: :func:`br_sdk.retargeting.pipeline.retarget_file` (a folder: ``run_folder``)."""
    from br_sdk.cli import emit_json, progress_bar
    from br_sdk.retargeting.pipeline import retarget_file

    if Path(args.input).is_dir():
        return _retarget_folder(args)
    _refuse_folder_flags(args)
    bar = not args.json and args.method == "ik"
    summary = retarget_file(args.input, args.robot, args.out, options=_options(args), load=_load_kwargs(args),
                            progress=lambda n, label: progress_bar(n, label, show=bar))
    emb_name, out = summary["robot"], summary["out"]
    if args.json:
        emit_json(summary)
    elif args.method == "decoder":
        print(f"{emb_name}: {summary['frames']} frames at {summary['fps']:g} fps → {out}")
        polished = f" + {args.polish} polish steps" if args.polish else ""
        print(f"decoder{polished}: {summary['frames_per_s']:.0f} frames/s ({summary['decoder']})")
    else:
        print(f"{emb_name}: {summary['frames']} frames at {summary['fps']:g} fps → {out}")
        print(f"IK: {summary['frames_per_s']:.0f} frames/s, residual mean {summary['ik_residual_mm_mean']:.1f} mm, "
              f"max {summary['ik_residual_mm_max']:.1f} mm, {summary['iterations_mean']:.1f} iterations/frame "
              f"({summary['solver']})")
        print(_capped_line(summary))
    if "physics" in summary and not args.json:
        ph = summary["physics"]
        state = "ok" if ph["ok"] else f"FAILED, the kinematic motion kept ({ph['reason']})"
        print(f"physics: {state}; {ph['seconds']:.1f} s ({ph['seconds_per_motion_s']:.2f} s, CPU "
              f"{ph['cpu_seconds_per_motion_s']:.2f} s per s of motion), {len(ph['windows'])} windows")
    return 0


def _retarget_folder(args: argparse.Namespace) -> int:
    """``retarget DIR --out OUTDIR``: :func:`br_sdk.datasets.engine.run_folder`; exit status 2 when any file failed,
    130 on SIGINT."""
    src, out = Path(args.input), Path(args.out)
    doc, status = _run_folder(args, out)
    doc.pop("rows")
    doc = {"robot": args.robot, "input": str(src), "out": str(out), "method": args.method, **doc}

    def summary() -> None:
        print(f"{args.robot}: {doc['written']} written, {doc['skipped']} up to date, {len(doc['failed'])} failed of "
              f"{doc['files']} files → {out} ({doc['frames']} frames, {doc['frames_per_s']:.0f} frames/s, "
              f"{doc['clips_per_s']:.2f} clips/s, {doc['backend']})")
        if doc["redone"]:
            reasons = sorted({r["reason"] for r in doc["redone"]})
            print(f"redone {len(doc['redone'])} existing outputs: {'; '.join(reasons)}")
        print(f"manifest: {doc['manifest']}; report: {doc['report']}")

    return _report_folder(args, doc, status, summary)


def _report_folder(args: argparse.Namespace, doc: dict, status: int | None, summary: Callable[[], None]) -> int:
    """The end of a folder job: ``doc`` (marked ``interrupted`` when ``status`` is SIGINT's 130) on stdout as JSON
    with --json, else ``summary()`` of a complete run; one ``error:`` line a failed clip on stderr (its error line
    names the file; else the file is prefixed). Returns the exit status: ``status``, else 2 when any clip failed."""
    from br_sdk.cli import emit_json

    if status is not None:
        doc["interrupted"] = True
    if args.json:
        emit_json(doc)
    elif status is None:
        summary()
    for item in doc["failed"]:
        line = item["error"] or ""
        print(f"error: {line if line.startswith(item['file']) else item['file'] + ': ' + line}", file=sys.stderr)
    return status if status is not None else (2 if doc["failed"] else 0)


# ------------------------------------------------------------------------------------------------ report
def add_report_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="rebuild a folder job's report.md from its manifest.jsonl")
    p.add_argument("out", help="the --out folder of `retarget DIR` (or `evaluate DIR --out`)")
    p.add_argument("--source", type=Path, help="the job's input folder: the report then shows a rendered clip")
    add_json_option(p)
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    """Handler of ``br-sdk report OUT``: :func:`br_sdk.datasets.report.write_report`, then its numbers."""
    from br_sdk.cli import emit_json
    from br_sdk.datasets.manifest import read_manifest
    from br_sdk.datasets.report import summarise, write_report

    out = Path(args.out)
    path = write_report(out, args.source)
    summary = summarise(sorted(read_manifest(out).values(), key=lambda r: r["input"]))
    if args.json:
        emit_json({"out": str(out), "report": str(path), **summary})
        return 0
    mm = summary["metrics"].get("mampjpe_mm")
    print(f"{summary['clips']} clips: {summary['written']} written, {summary['skipped']} up to date, "
          f"{summary['failed']} failed; {summary['hours']:.2f} h; MAMPJPE "
          f"{'n/a' if mm is None else f'{mm:.1f} mm'} → {path}")
    for reason, n in summary["failure_reasons"].items():
        print(f"  {n} × {reason}")
    return 0


# ------------------------------------------------------------------------------------------------ evaluate
def add_evaluate_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="metrics (MAMPJPE, RTE, Jitter, Fail65, ...) of retargeting a human motion")
    p.add_argument("input", help="human motion file, or a folder of them (frame-weighted means over its files)")
    add_robot_option(p)
    p.add_argument("--motion", default=None, help="evaluate this robot motion .npz instead of retargeting INPUT")
    p.add_argument("--out", default=None, help="also save the retargeted robot motion here (.npz); a folder for a "
                                               "folder (with its manifest.jsonl and report.md)")
    _add_folder_arguments(p, "folder input with --out: redo outputs that are up to date")
    p.add_argument("--exec", action="store_true",
                   help="also execute it in MuJoCo with the closed-loop tracker: Exec SR and Exec MAMPJPE over "
                        "600-frame clips")
    _add_ik_arguments(p)
    p.set_defaults(func=cmd_evaluate, flags=FOLDER_FLAGS | {"motion": "--motion"})


def _fmt(x: float) -> str:
    return "   n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:8.2f}"


def _evaluate_folder(args: argparse.Namespace) -> int:
    """``evaluate DIR [--exec] [--out OUTDIR]``: :func:`br_sdk.datasets.engine.run_folder` with the metrics (and with
    ``--exec`` Exec) of every file — frame-weighted over the files, Exec SR over all the folder's clips; exit status
    2 when any file failed, 130 on SIGINT."""
    from br_sdk.datasets.report import summarise

    if args.motion:
        raise BrSdkError("--motion takes one file; a folder is retargeted and evaluated file by file",
                         field="--motion", fix="drop it, or evaluate one file")
    src = Path(args.input)
    out = Path(args.out) if args.out else None
    run, status = _run_folder(args, out, execute=args.exec, what="evaluate")
    rows = [r for r in run["rows"] if r["status"] != "failed"]
    summary = summarise(rows)
    doc = {"robot": args.robot, "input": str(src), "method": args.method, "files": run["files"],
           "failed": run["failed"], "frames": summary["frames"], "metrics": summary["metrics"],
           "per_file": [{"file": r["input"], "frames": r["frames"], "metrics": r["metrics"]}
                        | ({"exec_sr_pct": r["exec"]["sr_pct"], "exec_mampjpe_mm": r["exec"]["mampjpe_mm"],
                            "clips": len(r["exec"]["clips"])} if args.exec and r.get("exec") else {})
                        | ({"feasible": r["feasible"]} if args.feasibility else {}) for r in rows],
           "seconds": run["seconds"], "backend": run["backend"], "workers": run["workers"]}
    if args.exec:
        doc |= {"exec_sr_pct": summary["exec_sr_pct"], "exec_mampjpe_mm": summary["exec_mampjpe_mm"],
                "exec_clips": summary["exec_clips"]}
    if out is not None:
        doc |= {"out": str(out), "manifest": run["manifest"], "report": run["report"]}

    def summary() -> None:
        print(f"{doc['robot']} ← {src} ({doc['files'] - len(doc['failed'])} of {doc['files']} files, "
              f"{doc['frames']} frames, {args.method}; frame-weighted)")
        _print_metrics(doc, doc["exec_clips"] if args.exec else None)

    return _report_folder(args, doc, status, summary)


def _print_metrics(doc: dict, exec_clips: int | None) -> None:
    """``evaluate``'s table: one line a metric of ``doc["metrics"]`` with its unit, then, when ``exec_clips`` (the
    number of clips executed) is given, Exec SR and Exec MAMPJPE of ``doc``."""
    from br_sdk.evaluation.scores import METRIC_UNITS

    for k, v in doc["metrics"].items():
        print(f"  {k:<18} {_fmt(v)}  {METRIC_UNITS.get(k, '')}")
    if exec_clips is not None:
        print(f"  {'exec_sr_pct':<18} {_fmt(doc['exec_sr_pct'])}  %  ({exec_clips} clip(s) of ≤ 600 frames)")
        print(f"  {'exec_mampjpe_mm':<18} {_fmt(doc['exec_mampjpe_mm'])}  mm")


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Handler of ``br-sdk evaluate``: :func:`br_sdk.evaluation.scores.evaluate_file` (a folder: ``run_folder``)."""
    from br_sdk.cli import emit_json, progress_bar
    from br_sdk.evaluation.scores import evaluate_file

    if Path(args.input).is_dir():
        return _evaluate_folder(args)
    _refuse_folder_flags(args)
    doc = evaluate_file(args.input, args.robot, motion=args.motion, options=None if args.motion else _options(args),
                        execute=args.exec, out=args.out, load=_load_kwargs(args),
                        progress=lambda n, label: progress_bar(n, label, show=not args.json and args.method == "ik"))
    if args.json:
        emit_json(doc)
        return 0
    print(f"{doc['robot']} ← {args.input} ({doc['frames']} frames at {doc['fps']:g} fps, {doc['method']})")
    _print_metrics(doc, len(doc["exec_clips"]) if args.exec else None)
    if args.exec:
        for c in doc["exec_clips"]:
            if c["failure"]:
                print(f"    clip from frame {c['start']}: {c['failure']['reason']} at frame {c['failure']['frame']}")
    if "ik" in doc:
        s = doc["ik"]
        print(f"  IK: {s['frames_per_s']:.0f} frames/s, residual mean {s['ik_residual_mm_mean']:.1f} mm; "
              + _capped_line(s))
    return 0
