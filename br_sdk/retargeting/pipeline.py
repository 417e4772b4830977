"""``br_sdk.retarget``: human motion → robot motion, the one pipeline the API, the CLI and the benchmarks call.

Methods:

- ``"decoder"`` (default): the robot's decoder (:func:`br_sdk.retargeting.decoder.load_decoder`), then optionally
  ``polish`` Gauss-Newton steps on every frame (:func:`br_sdk.retargeting.polish.polish`);
- ``"ik"``: per-frame mink IK towards the robot-proportioned targets (:mod:`br_sdk.retargeting.ik`) — the oracle.

Either may be followed by contact-aware refinement (``refine``, paper §3.3, :mod:`br_sdk.retargeting.refinement`),
then (``plant_feet``, on by default) by the planted-feet stage (:mod:`br_sdk.retargeting.planted`: support soles flat
on the floor, held where they landed), and then (``clearance``, on by default) by the clearance stage
(:mod:`br_sdk.retargeting.clearance`): limbs apart and every geom above the floor, on the frames that need it.

:class:`RetargetOptions` holds the choices, :class:`Retargeter` loads what they need once (the decoder) and retargets
any number of motions for one robot; :func:`run_record` and :func:`stale_reason` are what a folder job
(:mod:`br_sdk.datasets`) records in each output and checks on resume.
"""
from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from br_sdk.core.device import DeviceError, check_device, resolve_device
from br_sdk.core.errors import BrSdkError
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.core.progress import Phases, Progress, phase
from br_sdk.human.alignment import TARGET_CONVENTIONS
from br_sdk.human.loader import load_human_motion, load_motion
from br_sdk.retargeting.balance import BalanceOptions
from br_sdk.retargeting.bundle import is_robot_name
from br_sdk.retargeting.choices import METHODS as METHODS
from br_sdk.retargeting.clearance import ClearanceOptions, clear
from br_sdk.retargeting.decoder import (
    KEYFRAME_STEPS,
    PRECISIONS,
    VARIANTS,
    Decoder,
    bundle_path,
    choose_variant,
    load_decoder,
    no_decoder_error,
)
from br_sdk.retargeting.ik import PAPER_IK_OPTIONS, IKOptions, ik_targets, retarget_ik
from br_sdk.retargeting.planted import PlantOptions, held_joints, plant_feet
from br_sdk.retargeting.planted import schedule as plant_schedule
from br_sdk.retargeting.polish import polish as polish_ik
from br_sdk.retargeting.refinement import RefineOptions
from br_sdk.retargeting.refinement import refine as refine_motion
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.registry import resolve_robot

MOTION_SUFFIXES = (".bvh", ".npz", ".npy")
"""Human motion files a folder job (:func:`br_sdk.datasets.engine.run_folder`) picks up."""

STAGES: dict[str, Callable[[RobotMotion, Embodiment], tuple[RobotMotion, dict]]] = {}
"""Stages of higher layers that finish a motion, by option name (``"physics"``: :mod:`br_sdk.physics.trajopt`
registers itself on import, which the first use of ``br_sdk.retarget`` and ``br-sdk retarget --physics`` do)."""


@dataclass(frozen=True)
class RetargetOptions:
    """What :class:`Retargeter` does (units: mm for ``polish_above_mm``).

    Attributes:
        method: ``"decoder"`` or ``"ik"`` (:data:`METHODS`).
        refine: contact-aware refinement after either method (contact feet on the ground, support feet anchored
            by lower-body IK; the contacts and support frames are in the output's ``extras``).
        polish: decoder only: this many batched Gauss-Newton steps on every frame after it; 0 = none.
        polish_above_mm: with ``polish``: only on the frames the decoder misses by more than this (mean keypoint
            error, :func:`br_sdk.retargeting.polish.frames_above`); 0 = every frame.
        precision: decoder only: of its shared network (:data:`br_sdk.retargeting.decoder.PRECISIONS`).
        keyframe_steps: decoder only: Gauss-Newton steps of its last stage (None = the default,
            :data:`br_sdk.retargeting.decoder.KEYFRAME_STEPS`; 0 = the network's output alone).
        decoder: decoder only: a bundle path (or robot name) instead of the robot's registered decoder.
        ik_options: :class:`br_sdk.retargeting.ik.IKOptions` of the IK (and the weights of ``polish``); None = the
            targets' default (``IKOptions()``, or :data:`br_sdk.retargeting.ik.PAPER_IK_OPTIONS` for ``"paper"``).
        targets: the target convention every stage solves for (:data:`br_sdk.human.alignment.TARGET_CONVENTIONS`):
            ``"conformed"`` (default) or ``"paper"`` (eq. 4 on the source joints as they are; the decoder's network
            still sees the conformed targets, its keyframe stage and ``polish`` solve for the paper's).
        device: decoder only: where its network runs (``auto``, ``cpu``, ``cuda``, ``cuda:N``;
            :func:`br_sdk.core.device.decoding_device`: ``auto`` = the CPU, a CUDA GPU for long motions); IK, the
            keyframe stage, polish and refinement run on the CPU.
        balance: with ``refine``: the root also shifts so the zero-moment point stays over the feet in contact
            (:mod:`br_sdk.retargeting.balance`), which the feasibility verdict needs.
        level_feet: accepted for compatibility, does nothing: the planted-feet stage (``plant_feet``) levels the
            support feet, with or without ``refine``.
        plant_feet: the planted-feet stage after the method and refinement (default on): on the support schedule's
            frames each support sole flat on the floor, held where it landed
            (:func:`br_sdk.retargeting.planted.plant_feet`); False keeps the earlier output.
        plant_options: its :class:`br_sdk.retargeting.planted.PlantOptions` (None = the defaults).
        clearance: the clearance stage last (default on): frames whose limbs interpenetrate are corrected and the
            root lifted where a geom is in the ground (:func:`br_sdk.retargeting.clearance.clear`); False keeps the
            method's raw output.
        clearance_options: its :class:`br_sdk.retargeting.clearance.ClearanceOptions` (None = the defaults).
        variant: decoder only: which of the robot's decoders (:data:`br_sdk.retargeting.decoder.VARIANTS`:
            ``auto`` = the distilled one on CPUs without bfloat16 where the robot has one, ``full``, ``distilled``).
        physics: last, the dynamics stage (:func:`br_sdk.physics.trajopt.optimise`, extra ``physics``): joint torques
            and contact forces that produce the motion, the motion made consistent with them (docs/physics.md).
    """

    method: str = "decoder"
    refine: bool = False
    polish: int = 0
    polish_above_mm: float = 0.0
    precision: str = "auto"
    keyframe_steps: int | None = None
    decoder: str | Path | None = None
    ik_options: IKOptions | None = None
    targets: str = "conformed"
    device: str = "auto"
    balance: bool = False
    level_feet: bool = False
    clearance: bool = True
    clearance_options: ClearanceOptions | None = None
    variant: str = "auto"
    physics: bool = False
    plant_feet: bool = True
    plant_options: PlantOptions | None = None

    def check(self) -> None:
        """Refuse contradictory or out-of-range choices, naming the option and the fix."""
        if self.method not in METHODS:
            raise BrSdkError(f"unknown method {self.method!r}", field="method", fix=f"use one of: {', '.join(METHODS)}")
        if self.polish < 0:
            raise BrSdkError(f"polish must be ≥ 0, got {self.polish}", field="polish", fix="e.g. polish=2")
        if self.polish and self.method != "decoder":
            raise BrSdkError("polish starts from the decoder's output", field="polish",
                             fix="use the decoder method with polish, or polish=0 with IK")
        if self.polish_above_mm and not self.polish:
            raise BrSdkError("polish_above_mm selects the frames polish works on", field="polish_above_mm",
                             fix="give polish=N (e.g. 2) as well, or polish_above_mm=0")
        if self.keyframe_steps is not None and self.keyframe_steps < 0:
            raise BrSdkError(f"keyframe_steps must be ≥ 0, got {self.keyframe_steps}", field="keyframe_steps",
                             fix=f"e.g. {KEYFRAME_STEPS}, or 0 for the network alone")
        if self.precision not in PRECISIONS:
            raise BrSdkError(f"unknown precision {self.precision!r}", field="precision",
                             fix=f"use one of: {', '.join(PRECISIONS)}")
        if self.variant not in VARIANTS:
            raise BrSdkError(f"unknown decoder variant {self.variant!r}", field="variant",
                             fix=f"use one of: {', '.join(VARIANTS)}")
        if self.ik_options is not None and not isinstance(self.ik_options, IKOptions):
            raise BrSdkError("ik_options must be a br_sdk.retargeting.ik.IKOptions", field="ik_options")
        if self.targets not in TARGET_CONVENTIONS:
            raise BrSdkError(f"unknown targets {self.targets!r}", field="targets",
                             fix=f"use one of: {', '.join(TARGET_CONVENTIONS)}")
        device = check_device(self.device, field="device")
        if device not in ("auto", "cpu") and self.method != "decoder":
            raise DeviceError("the IK runs on the CPU", field="device", fix="use device auto or cpu with the IK")
        if device != "auto":
            resolve_device(device, field="device")  # a CUDA device this machine lacks fails here, not mid-folder
        if self.balance and not self.refine:
            raise BrSdkError("balance is a step of the contact-aware refinement", field="balance",
                             fix="add refine=True (CLI: --refine), or drop balance")
        if self.level_feet and not self.plant_feet:
            raise BrSdkError("level_feet is the planted-feet stage, which plant_feet=False turns off",
                             field="level_feet", fix="drop level_feet (CLI: --level-feet) or --no-plant-feet")
        for name, cls in (("plant_options", PlantOptions), ("clearance_options", ClearanceOptions)):
            stage = getattr(self, name)
            if stage is not None:
                if not isinstance(stage, cls):
                    raise BrSdkError(f"{name} must be a {cls.__module__}.{cls.__qualname__}", field=name)
                stage.check()
        if self.physics and "physics" not in STAGES:
            raise BrSdkError("the dynamics stage is not loaded", field="physics",
                             fix="import br_sdk.physics.trajopt first (pip install 'br-sdk[physics]')")

    @property
    def ik(self) -> IKOptions:
        """The IK options in effect (``ik_options``, else the targets' default)."""
        if self.ik_options is not None:
            return self.ik_options
        return PAPER_IK_OPTIONS if self.targets == "paper" else IKOptions()


class Retargeter:
    """Retargets human motions onto one robot with one set of :class:`RetargetOptions` (the decoder loaded once)."""

    def __init__(self, robot: Embodiment | str, options: RetargetOptions | None = None) -> None:
        self.options = opt = options or RetargetOptions()
        opt.check()
        self.emb = resolve_robot(robot)
        self.decoder: Decoder | None = None
        if opt.method == "decoder":
            steps = KEYFRAME_STEPS if opt.keyframe_steps is None else opt.keyframe_steps
            self.decoder = load_decoder(opt.decoder or self.emb.name, self.emb, precision=opt.precision,
                                        keyframe_steps=steps, device=opt.device, variant=opt.variant)

    def run(self, motion: HumanMotion | str | Path, progress: Progress | None = None
            ) -> tuple[RobotMotion, dict]:
        """Retarget one motion.

        Returns:
            (robot motion [T frames at the motion's fps], JSON-ready summary: frames, fps, frames/s of the method,
            the decoder's file and settings or the IK's residual (mm) and iteration-cap frames, with ``refine``
            the contact and support frame counts, and for each post stage that ran its seconds (``plant_s``,
            ``clearance_s``) and the frames it changed (``plant_changed_frames``, ``clearance_changed_frames``)).
        """
        opt, emb = self.options, self.emb
        human = load_human_motion(motion)
        t0 = time.perf_counter()
        # the support schedule, once: the decoder's keyframe stage and the planted-feet stage plant on it
        support = plant_schedule(human, emb, opt.plant_options, opt.targets) if opt.plant_feet else None
        if self.decoder is not None:
            out = self.decoder.decode(human, targets=opt.targets, plant_feet=opt.plant_feet, support=support)
            if opt.polish:
                out = polish_ik(out, ik_targets(human, emb, targets=opt.targets), emb, opt.polish, options=opt.ik,
                                above_mm=opt.polish_above_mm)
            dt = time.perf_counter() - t0
            if progress:
                progress(human.num_frames)
            summary: dict[str, Any] = {"frames": human.num_frames, "fps": human.fps,
                       "frames_per_s": human.num_frames / max(dt, 1e-9), "decoder": str(self.decoder.path),
                       "variant": self.decoder.variant,
                       "precision": self.decoder.active_precision, "keyframe_steps": self.decoder.keyframe_steps,
                       "keyframe_every": self.decoder.keyframe_every, "device": self.decoder.last_device,
                       "polish_iters": opt.polish,
                       "cap_hit_frames": 0}
            if opt.polish:
                summary["polished_frames"] = int(out.extras["polish_solved"].sum())
        else:
            result = retarget_ik(human, emb, options=opt.ik, progress=progress, targets=opt.targets)
            out, summary = result.motion, result.summary()
        if opt.refine:
            refine_options = RefineOptions(balance=BalanceOptions() if opt.balance else None)
            out = refine_motion(out, human, emb, refine_options, targets=opt.targets)
            summary |= {"refined": True, "contact_frames": int(out.extras["contacts"].any(1).sum()),
                        "support_frames": int(out.extras["support"].any(1).sum())}
            if opt.balance:
                summary["balance_zmp_outside_frames"] = int(out.extras.get("balance_zmp_outside_frames", 0))
        if opt.plant_feet:
            t1 = time.perf_counter()
            before = out
            out = plant_feet(out, human, emb, opt.plant_options, targets=opt.targets, support=support)
            summary |= {"planted_support_frames": int(out.extras["support"].any(1).sum()),
                        "plant_root_dz_max_mm": 1000 * float(np.abs(out.extras["plant_root_dz"]).max(initial=0.0)),
                        "plant_s": time.perf_counter() - t1, "plant_changed_frames": _changed_frames(before, out)}
        if opt.clearance:
            t1 = time.perf_counter()
            before = out
            out = clear(out, emb, opt.clearance_options, hold=held_joints(out, emb) if opt.plant_feet else None)
            summary |= {"clearance_fixed_frames": int(out.extras["clearance_fixed"].sum()),
                        "clearance_lift_max_mm": 1000 * float(out.extras["clearance_lift"].max(initial=0.0)),
                        "clearance_s": time.perf_counter() - t1,
                        "clearance_changed_frames": _changed_frames(before, out)}
        if opt.physics:
            out, done = STAGES["physics"](out, emb)
            summary |= done
        return out, summary


def _changed_frames(before: RobotMotion, after: RobotMotion) -> int:
    """How many frames a stage changed: root position, orientation or any joint angle not bit-identical."""
    return int((np.any(before.root_pos != after.root_pos, axis=1) | np.any(before.root_quat != after.root_quat, axis=1)
                | np.any(before.dof_pos != after.dof_pos, axis=1)).sum())


def retarget(motion: HumanMotion | str | Path, robot: Embodiment | str, method: str = "decoder", refine: bool = False,
             *, progress: Progress | None = None, **options: Any) -> RobotMotion:
    """Retarget a human motion onto a robot.

    Args:
        motion: HumanMotion (keypoints [T, 18, 3] m, Z-up) or a path to a human motion file.
        robot: robot name or Embodiment.
        method, refine, **options: the fields of :class:`RetargetOptions` (each explained there), by name; an unknown
            name is refused with the list of fields.
        progress: called with the number of frames done.

    Returns:
        RobotMotion [T frames, at the motion's fps] that MuJoCo replays as ``qpos = [root_pos, root_quat, dof_pos]``;
        for ``"ik"`` its ``extras`` hold the per-frame IK residual (m), iterations and iteration-cap flags.
    """
    known = {f.name for f in fields(RetargetOptions)}
    unknown = sorted(set(options) - known)
    if unknown:
        raise BrSdkError(f"unknown option(s) {', '.join(unknown)}", field=unknown[0],
                         fix=f"br_sdk.retarget takes the fields of RetargetOptions: {', '.join(sorted(known))}")
    opt = RetargetOptions(method=method, refine=refine, **options)
    return Retargeter(robot, opt).run(motion, progress)[0]


def load_and_retarget(src: str | Path, robot: Embodiment | str, *, options: RetargetOptions | None = None,
                      load: dict[str, Any] | None = None, progress: Phases | None = None,
                      label: str = "retarget") -> tuple[Retargeter, HumanMotion, RobotMotion, dict]:
    """Load a human motion file (:func:`br_sdk.human.loader.load_motion` with ``load``'s keywords; bad input fails
    before the robot and decoder load) and retarget it with ``options``: (the retargeter, the human motion, the robot
    motion, :meth:`Retargeter.run`'s summary). ``progress``: one phase named ``label <robot>``."""
    human = load_motion(Path(src), **(load or {}))
    retargeter = Retargeter(robot, options)
    with phase(progress, human.num_frames, f"{label} {retargeter.emb.name}") as step:
        motion, summary = retargeter.run(human, progress=step)
    return retargeter, human, motion, summary


def retarget_file(src: str | Path, robot: Embodiment | str, out: str | Path, *, options: RetargetOptions | None = None,
                  load: dict[str, Any] | None = None, progress: Phases | None = None) -> dict:
    """``br-sdk retarget FILE --out OUT.npz``: :func:`load_and_retarget`, then the robot motion written atomically
    to ``out``.

    Returns:
        ``{"robot", "input", "out", "method"}`` + :meth:`Retargeter.run`'s summary.

    Raises:
        BrSdkError: ``src`` missing (field ``src``), ``out`` not an ``.npz`` or in a folder that does not exist or
            cannot be written (field ``out``), and whatever loading and retargeting refuse.
    """
    src, out = Path(src), Path(out)
    if not src.exists():
        raise BrSdkError("no such file or folder", file=src, field="src",
                         fix="give a .bvh / .npz human motion or a folder of them")
    if out.suffix.lower() != ".npz":
        raise BrSdkError("the output must be a .npz file", file=out, field="out", fix="name it OUT.npz")
    if out.parent and not out.parent.exists():
        raise BrSdkError("the output directory does not exist", file=out.parent, field="out",
                         fix="create the directory first")
    retargeter, _, motion, summary = load_and_retarget(src, robot, options=options, load=load, progress=progress)
    try:
        motion.save(out)
    except OSError as e:
        raise BrSdkError(f"cannot write the robot motion ({e.strerror})", file=out, field="out") from None
    return {"robot": retargeter.emb.name, "input": str(src), "out": str(out), "method": retargeter.options.method,
            **summary}


def motion_files(folder: Path, exclude: Path | None = None) -> list[Path]:
    """The human motion files (:data:`MOTION_SUFFIXES`) under ``folder``, sorted, none inside ``exclude``."""
    ex = exclude.resolve() if exclude is not None else None
    return sorted(f for f in folder.rglob("*") if f.suffix.lower() in MOTION_SUFFIXES and f.is_file()
                  and (ex is None or ex not in f.resolve().parents))


def check_folder(src: Path, out: Path) -> list[Path]:
    """The motion files of a folder job ``src`` → ``out``, or the error that names what is wrong with either."""
    if out.suffix.lower() == ".npz" or out.is_file():
        raise BrSdkError("with a folder as input, the output is a folder", file=out, field="out",
                         fix="give a directory (it is created), e.g. robot_motions/")
    files = motion_files(src, exclude=out)
    if not files:
        raise BrSdkError(f"no {' or '.join(MOTION_SUFFIXES)} motion files in the folder", file=src, field="src",
                         fix="give a folder of human motions, or one file")
    return files


RUN_RECORD = "retarget_run"
"""The extras entry of a folder job's output: a JSON string of what made it (:func:`run_record` plus the input's
sha256), checked on resume (:func:`stale_reason`)."""
RUN_RECORD_FORMAT = 2
"""The record's ``format``: 2 adds the input's content hash (``input_sha256``); a record without it is stale."""


def file_sha256(path: Path) -> str:
    """sha256 (hex) of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def resolve_decoder(options: RetargetOptions, emb: Embodiment) -> tuple[Path, str] | None:
    """The decoder bundle ``options`` load for ``emb`` and its variant, found as
    :func:`~br_sdk.retargeting.decoder.load_decoder` finds them but without loading it; None for the IK. A missing
    bundle is the loader's one-line error."""
    if options.method != "decoder":
        return None
    name = options.decoder or emb.name
    variant, _ = choose_variant(name, options.variant, options.precision)
    path = bundle_path(name, variant)
    if not path.is_file():
        if isinstance(name, str) and is_robot_name(name):
            raise no_decoder_error(name, variant)
        raise BrSdkError("no such decoder bundle", file=path, field="decoder",
                         fix="give a .safetensors bundle or a robot name")
    return path, variant


def run_record(retargeter: Retargeter | None = None, *, robot: Embodiment | None = None,
               options: RetargetOptions | None = None, units: str | float | None = None, fps: float | None = None,
               fill_gaps: bool = False) -> str:
    """What a folder job's outputs depend on besides the input file, as one JSON string: the robot and its spec
    hash, every :class:`RetargetOptions` field but ``decoder`` (the decoder is named by its content instead: path,
    variant and the bundle file's sha256) and the loading options ``units``, ``fps`` and ``fill_gaps``.

    Give a ``retargeter`` (its robot, options and the decoder it loaded), or ``robot`` and ``options`` (the decoder
    they would load, :func:`resolve_decoder`, unloaded). The per-file record adds ``input_sha256``
    (:func:`file_record`)."""
    if retargeter is not None:
        emb, opt = retargeter.emb, retargeter.options
        dec = retargeter.decoder
        found = (Path(dec.path), dec.variant) if dec is not None and dec.path is not None else None
    else:
        if robot is None or options is None:
            raise TypeError("run_record needs a retargeter, or robot and options")
        emb, opt = robot, options
        found = resolve_decoder(opt, emb)
    doc = {"format": RUN_RECORD_FORMAT, "robot": emb.name, "spec_sha256": emb.spec_sha256,
           "options": {k: v for k, v in asdict(opt).items() if k != "decoder"},
           "units": units, "fps": fps, "fill_gaps": fill_gaps,
           "decoder": None if found is None else {
               "path": str(found[0]), "variant": found[1],
               "sha256": file_sha256(found[0]) if found[0].is_file() else ""}}
    return json.dumps(doc, sort_keys=True, default=str)


def file_record(record: str, input_sha256: str) -> str:
    """The :data:`RUN_RECORD` an output of the input with content hash ``input_sha256`` stores: ``record``
    (:func:`run_record`) with ``input_sha256`` added."""
    return json.dumps(json.loads(record) | {"input_sha256": input_sha256}, sort_keys=True)


def stale_reason(dest: Path, input_sha256: str, record: str) -> str | None:
    """Why the existing output ``dest`` must be redone, or None when it is up to date: it must be readable as a robot
    motion and its :data:`RUN_RECORD` must hold the content hash of its input (``input_sha256``, the sha256 of the
    input file's bytes), the robot and spec hash, the decoder's content hash and the options of this run
    (``record``, :func:`run_record`); anything else (another input, robot, spec, decoder or option, an older
    record without a content hash, a file written by hand) is redone. File times are not looked at."""
    try:
        done = RobotMotion.load(dest)
    except BrSdkError as e:
        return f"unreadable ({e.problem})"
    mine = json.loads(record)
    if done.robot != mine["robot"]:
        return f"made for robot {done.robot}"
    if done.spec_sha256 != mine["spec_sha256"]:
        return "made for another spec of the robot"
    theirs = done.extras.get(RUN_RECORD)
    if theirs is None or theirs.ndim != 0:
        return "records no options"
    try:
        old = json.loads(str(theirs))
    except ValueError:
        return "records no options"
    if not isinstance(old, dict) or "input_sha256" not in old:
        return "stale: no content hash"
    if old["input_sha256"] != input_sha256:
        return "its input changed"
    if (old.get("decoder") or {}).get("sha256") != (mine.get("decoder") or {}).get("sha256") \
            or (old.get("decoder") or {}).get("variant") != (mine.get("decoder") or {}).get("variant"):
        return "made with another decoder"
    if {k: old.get(k) for k in mine if k != "decoder"} != {k: v for k, v in mine.items() if k != "decoder"}:
        return "made with other options"
    return None
