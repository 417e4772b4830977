"""Running a training job end to end (``br-sdk pretrain`` / ``adapt`` / ``distill`` / ``install-decoder``): the job
file with a caller's overrides (:func:`prepare_job`), the run, then its decoder installed in the user registry and,
on request, published into a source checkout's registry (:func:`train`); a finished run's bundle installed
(:func:`install_bundle`)."""
from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path

from br_sdk.core import paths
from br_sdk.core.device import check_device, training_device
from br_sdk.learn.jobs import Job, JobError, load_job
from br_sdk.learn.publish import publish as publish_run
from br_sdk.learn.trainer import Trainer
from br_sdk.retargeting.bundle import read_bundle
from br_sdk.retargeting.decoder import install_decoder
from br_sdk.robots.registry import get_robot

KINDS = ("pretrain", "adapt", "distill")
"""The job kinds (:attr:`br_sdk.learn.jobs.Job.kind`)."""


def prepare_job(kind: str, *, robot: str | None = None, job: str | Path | None = None, out: str | Path | None = None,
                steps: int | None = None, teacher: str | None = None, device: str | None = None) -> Job:
    """The job a ``kind`` run executes.

    ``pretrain``: the job file ``job`` as it is. ``adapt`` / ``distill``: the job file (default
    ``templates/jobs/<kind>.yaml``) made robot ``robot``'s — when it is the template or another robot's job, its
    ``robot``, its ``out`` (``out``, default ``./runs/<kind>_<robot>``) and a distill template's teacher (its own
    robot's decoder) follow ``robot`` — then ``out``, ``steps`` (``train.steps``) and ``teacher`` (``data.teacher``)
    override it. ``device`` (auto, cpu, cuda, cuda:N) overrides the job's ``device`` for any kind and is checked
    here, so that its error names this parameter, not the job file's field.
    """
    if kind not in KINDS:
        raise JobError(f"unknown job kind {kind!r}", field="kind", fix=f"use one of {', '.join(KINDS)}")
    if kind == "pretrain":
        if job is None:
            raise JobError("a pretrain run needs its job file", field="job", fix="templates/jobs/pretrain.yaml")
        j = load_job(job)
    else:
        if robot is None:
            raise JobError(f"an {kind} run is for one robot", field="robot", fix="give its name (list_robots())")
        get_robot(robot)  # unknown robots fail here, with the list of known ones
        j = load_job(job if job is not None else paths.TEMPLATES_DIR / "jobs" / f"{kind}.yaml")
    if j.kind != kind:
        raise JobError(f"this is a {j.kind} job", file=job, field="kind", fix=f"run it as a {j.kind} job")
    if kind != "pretrain":
        if job is None or j.robot != robot:
            if j.kind == "distill" and j.data.teacher == j.robot:
                j.data.teacher = robot  # the template's teacher is its robot's own decoder
            j.robot = robot
            j.out = str(Path(out or Path.cwd() / "runs" / f"{kind}_{robot}").resolve())
        if out:
            j.out = str(Path(out).resolve())
        if steps:
            j.train.steps = steps
        if teacher:
            j.data.teacher = teacher
    if device is not None:
        j.device = check_device(device, field="device")
        training_device(j.device, field="device")
    return j


def train(kind: str, *, robot: str | None = None, job: str | Path | None = None, out: str | Path | None = None,
          steps: int | None = None, teacher: str | None = None, device: str | None = None, resume: bool = False,
          install: bool = True, publish: bool = False, progress: bool = False,
          log: Callable[..., None] | None = None) -> dict:
    """Run a training job (:func:`prepare_job` for the arguments) and hand its decoder on.

    After the run an ``adapt`` / ``distill`` decoder is installed as ``robot``'s in the user registry (its
    distilled decoder for ``distill``; ``install=False`` leaves the registry as it is), and with ``publish`` the run is
    copied into the source checkout's ``registry/decoders/`` (:func:`br_sdk.learn.publish.publish`).

    Args:
        resume: continue from the run directory's checkpoint.
        progress: a progress bar on stderr; ``log``: called with progress lines (default: none).

    Returns:
        The run's summary (:meth:`br_sdk.learn.trainer.Trainer.run`: kind, robot, steps, train_seconds, heldout, ...)
        with ``run_dir`` and, where done, ``installed`` / ``published`` (paths); empty on a torchrun rank other
        than 0.
    """
    j = prepare_job(kind, robot=robot, job=job, out=out, steps=steps, teacher=teacher, device=device)
    doc = Trainer(j, progress=progress, log=log or (lambda *a: None)).run(resume=resume)
    if not doc:  # not rank 0 under torchrun
        return {}
    doc["run_dir"] = str(j.out_dir)
    variant = "distilled" if j.kind == "distill" else "full"
    if j.kind != "pretrain" and install:
        doc["installed"] = str(install_decoder(j.out_dir / "decoder.safetensors", j.robot, variant))
    if publish:
        doc["published"] = str(publish_run(j.out_dir, j.robot, shared=j.kind == "pretrain", variant=variant))
    return doc


def install_bundle(bundle: str | Path, allow_legacy: bool = False) -> dict:
    """Install a decoder bundle as its own robot's decoder in the user registry
    (:func:`br_sdk.retargeting.decoder.install_decoder`, for the robot its metadata names).

    Returns:
        ``{"robot": name, "installed": path}``.
    """
    with warnings.catch_warnings():  # install_decoder reads it again and warns once
        warnings.simplefilter("ignore")
        _, md = read_bundle(Path(bundle), allow_legacy)
    dest = install_decoder(bundle, md.get("robot", ""), allow_legacy=allow_legacy)
    return {"robot": md["robot"], "installed": str(dest)}
