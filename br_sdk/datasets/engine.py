"""The folder engine: every human motion file under a folder retargeted (and optionally evaluated) onto one robot, in
this process, in a local worker pool or on a Ray cluster, with resume by content and a manifest of every clip.

- **Plan** (driver): the input files (:func:`br_sdk.retargeting.pipeline.check_folder`), each one's sha256; an
  existing output is kept when :func:`~br_sdk.retargeting.pipeline.stale_reason` finds it up to date (its recorded
  input hash, robot, spec hash, decoder hash and options all match) and the manifest holds what this run asks for
  (metrics, feasibility, Exec); everything else is a task.
- **Work** (one clip a task, :func:`run_clip`): load, retarget, the metrics of docs/design.md §8
  (:func:`br_sdk.evaluation.scores.evaluate`), optionally the feasibility verdict and Exec; the output ``.npz`` comes
  back as bytes with its manifest row. A clip that raises is a failed row with its one-line error; the job goes on.
- **Backends**: ``workers=1`` runs in this process; ``workers=N`` a spawned process pool whose initializer builds the
  robot and loads the decoder once per worker (torch threads = usable cores / N); ``ray`` the same task per clip
  on a Ray cluster, the robot spec and the decoder bundle shipped once (``ray.put``), the input's bytes with each
  task, retried on worker loss (``max_retries``).
- **Write** (driver only): each output atomically (``br_sdk.core.io``) as its result arrives, its row appended to
  ``OUT/manifest.jsonl`` at once (a crash keeps the rows done), the manifest rewritten atomically at the end (one
  row per input, sorted) and ``OUT/report.md`` (:mod:`br_sdk.datasets.report`). SIGINT stops the workers and raises
  :class:`FolderInterrupted` after the manifest is written; a rerun resumes to the same files.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import signal
import tempfile
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from br_sdk.core.errors import BrSdkError, require_module
from br_sdk.core.io import atomic_write_bytes, atomic_write_text, finite_or_none
from br_sdk.core.motion_types import RobotMotion
from br_sdk.datasets.manifest import MANIFEST, manifest_text, read_manifest
from br_sdk.datasets.report import write_report
from br_sdk.evaluation.scores import evaluate, exec_scores
from br_sdk.human.loader import load_human_motion
from br_sdk.physics.feasibility import feasibility as feasibility_report
from br_sdk.retargeting.pipeline import (
    MOTION_SUFFIXES,
    RUN_RECORD,
    Retargeter,
    RetargetOptions,
    check_folder,
    file_record,
    file_sha256,
    motion_files,
    resolve_decoder,
    run_record,
    stale_reason,
)
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.registry import discover, resolve_robot
from br_sdk.robots.spec import EmbodimentSpec

POOL_RESTARTS = 2
"""How many times a worker pool that lost a process is restarted for the clips it had not finished."""
RAY_RETRIES = 3
"""``max_retries`` of each Ray task: how often a task lost with its worker (or node) is run again."""

Progress = Callable[[int], None]


class FolderInterrupted(KeyboardInterrupt):
    """SIGINT (Ctrl-C) stopped a folder job: the workers are stopped, the outputs written so far and the manifest
    are on disk; ``str()`` is the line to print (how many clips are done), ``doc`` the partial result."""

    def __init__(self, done: int, total: int, doc: dict) -> None:
        self.done, self.total, self.doc = done, total, doc
        super().__init__(f"interrupted: {done} of {total} clips done (written or up to date); run the same command "
                         f"again to resume")


@dataclass(frozen=True)
class Recipe:
    """What a worker needs to retarget clips, sent once per worker (pool initializer, or ``ray.put``).

    Attributes:
        spec, spec_file, trust, spec_sha256: the robot (its spec object; the file its relative paths resolve
            from; whether its xacro may run code; the hash the worker's build must have).
        options: the :class:`RetargetOptions`, the decoder resolved to the bundle path the driver found.
        record: :func:`~br_sdk.retargeting.pipeline.run_record` of this job (each output stores it with its input's
            hash).
        units, fps, max_frames, fill_gaps, body_model: how each input is loaded
            (:func:`br_sdk.human.loader.load_human_motion`).
        metrics, feasibility, execute: what each clip's row gets besides the output (docs/design.md §8 metrics;
            the feasibility verdict; Exec SR and Exec MAMPJPE).
        threads: torch threads of each worker.
        bundle: Ray only: the decoder bundle's bytes (None: read ``options.decoder`` where it is).
    """

    spec: EmbodimentSpec
    spec_file: str | None
    trust: bool | None
    spec_sha256: str
    options: RetargetOptions
    record: str
    units: str | float | None = None
    fps: float | None = None
    max_frames: int | None = None
    fill_gaps: bool = False
    body_model: str | None = None
    metrics: bool = True
    feasibility: bool = False
    execute: bool = False
    threads: int = 1
    bundle: bytes | None = None


@dataclass(frozen=True)
class ClipTask:
    """One clip: ``rel`` its path under the input folder (POSIX), ``path`` the file, ``input_sha256`` the sha256
    of its bytes, ``write`` whether its output comes back, ``reason`` why an existing output is redone, ``data``
    (Ray) its bytes."""

    rel: str
    path: str
    input_sha256: str
    write: bool = True
    reason: str | None = None
    data: bytes | None = None


def usable_cores() -> int:
    """The CPU cores this process may run on (``os.sched_getaffinity``; ``os.cpu_count`` where it is missing)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


WORKERS_ENV = "BR_SDK_WORKERS"
"""Environment variable: the default number of worker processes of a folder job (unset: :func:`usable_cores`)."""


def default_workers() -> int:
    """``$BR_SDK_WORKERS`` when set (e.g. 1 on a machine shared with other jobs), else :func:`usable_cores`."""
    value = os.environ.get(WORKERS_ENV)
    if not value:
        return usable_cores()
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        raise BrSdkError(f"{WORKERS_ENV}={value!r} is not a positive whole number", field=WORKERS_ENV,
                         fix=f"e.g. {WORKERS_ENV}=2, or unset it for one worker per usable core")
    return n


def output_rel(rel: str) -> str:
    """The output of input ``rel``: the same relative path with ``.npz``."""
    return Path(rel).with_suffix(".npz").as_posix()


# ------------------------------------------------------------------------------------------------ worker side
class Worker:
    """A worker's retargeter, built once from a :class:`Recipe` (the robot compiled, the decoder loaded)."""

    def __init__(self, recipe: Recipe, emb: Embodiment | None = None) -> None:
        if emb is None:  # a worker process of its own (in the calling process, torch's threads are left alone)
            torch.set_num_threads(max(1, recipe.threads))
        self.recipe = recipe
        if emb is None:
            emb = Embodiment(recipe.spec, spec_file=recipe.spec_file, trust=recipe.trust)
        if emb.spec_sha256 != recipe.spec_sha256:
            raise BrSdkError(f"the robot built here has spec {emb.spec_sha256[:12]}, the job's is "
                             f"{recipe.spec_sha256[:12]}", file=recipe.spec_file, field="robot",
                             fix="install the same br_sdk and robot spec on every node")
        options = recipe.options
        self._tmp: Path | None = None
        if recipe.bundle is not None:
            self._tmp = Path(tempfile.mkdtemp(prefix="br_sdk_worker_"))
            bundle = self._tmp / "decoder.safetensors"
            bundle.write_bytes(recipe.bundle)
            options = replace(options, decoder=bundle)
        self.emb = emb
        self.retargeter = Retargeter(emb, options)

    def input_file(self, task: ClipTask) -> Path:
        """The file to load: ``task.path``, or (Ray) its shipped bytes under this worker's temporary folder."""
        if task.data is None:
            return Path(task.path)
        if self._tmp is None:
            self._tmp = Path(tempfile.mkdtemp(prefix="br_sdk_worker_"))
        f = self._tmp / "input" / Path(task.rel).name
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(task.data)
        return f


def run_clip(worker: Worker, task: ClipTask) -> tuple[dict, bytes | None]:
    """Retarget (and evaluate) one clip: (its manifest row, the output ``.npz`` bytes or None when it failed or
    ``task.write`` is false). Any exception of the clip becomes the row's one-line ``error``."""
    r = worker.recipe
    t0 = time.perf_counter()
    row = new_row(task)
    npz = None
    src = Path(task.path)
    try:
        f = worker.input_file(task)
        try:
            human = load_human_motion(f, units=r.units, fps=r.fps, max_frames=r.max_frames, fill_gaps=r.fill_gaps,
                                      body_model=r.body_model)
            motion, _ = worker.retargeter.run(human)
        finally:
            if task.data is not None:
                f.unlink(missing_ok=True)
        motion.extras[RUN_RECORD] = np.array(file_record(r.record, task.input_sha256))
        row |= {"frames": human.num_frames, "fps": human.fps}
        if r.metrics:
            row["metrics"] = finite_or_none(evaluate(motion, human, worker.emb))
        if r.feasibility:
            row["feasible"] = bool(feasibility_report(motion, worker.emb).feasible)
        if r.execute:
            ex = exec_scores(motion, worker.emb)
            row["exec"] = {"sr_pct": ex["exec_sr_pct"], "mampjpe_mm": finite_or_none(ex["exec_mampjpe_mm"]),
                           "clips": [{k: c.get(k) for k in ("start", "frames", "success", "mampjpe_mm")}
                                     | {"failure": (c.get("failure") or {}).get("reason")} for c in ex["exec_clips"]]}
        if task.write:
            npz = motion_bytes(motion)
        row["status"] = "written"
    except Exception as e:  # a clip that raises is listed and the job goes on
        if _caused_by_sigint(e):  # a KeyboardInterrupt inside compiled code surfaces as the SystemError it causes
            raise KeyboardInterrupt from None
        line = e.line() if isinstance(e, BrSdkError) else f"{type(e).__name__}: {e}"
        if task.data is not None and worker._tmp is not None:
            line = line.replace(str(worker._tmp / "input" / Path(task.rel).name), str(src))
        row |= {"status": "failed", "error": " ".join(line.split()),
                "error_kind": e.problem if isinstance(e, BrSdkError) else type(e).__name__}
    row["seconds"] = round(time.perf_counter() - t0, 3)
    return finite_or_none(row), npz


def _caused_by_sigint(e: BaseException) -> bool:
    """Is a KeyboardInterrupt in ``e``'s chain of causes? (SIGINT during a numba or C call raises a SystemError whose
    cause is the interrupt: the job must stop, not list the clip as failed.)"""
    seen: set[int] = set()
    cur: BaseException | None = e
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


def motion_bytes(motion: RobotMotion) -> bytes:
    """The ``.npz`` bytes :meth:`RobotMotion.save` writes (saved to a private temporary file and read back)."""
    with tempfile.TemporaryDirectory(prefix="br_sdk_npz_") as d:
        return motion.save(Path(d) / "m.npz").read_bytes()


def new_row(task: ClipTask) -> dict:
    """A manifest row with every key (docs/datasets.md) and nothing measured yet."""
    return {"input": task.rel, "output": output_rel(task.rel) if task.write else None,
            "input_sha256": task.input_sha256, "status": "failed", "reason": task.reason, "error": None,
            "error_kind": None, "frames": None, "fps": None, "metrics": None, "feasible": None, "exec": None,
            "seconds": 0.0}


_WORKER: Worker | None = None
_INIT_ERROR: tuple | None = None


def _init_pool_worker(recipe: Recipe) -> None:
    """Pool initializer: ignore SIGINT (the driver stops the pool), build the worker once; a failure is kept and
    reported by each task (the driver turns it into the one-line error)."""
    global _WORKER, _INIT_ERROR
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        _WORKER = Worker(recipe)
    except BrSdkError as e:
        _INIT_ERROR = (e.problem, e.file, e.field, e.fix)
    except Exception as e:  # any failure to start is reported by the tasks
        _INIT_ERROR = (f"{type(e).__name__}: {e}", None, "worker", None)


def _pool_clip(task: ClipTask) -> tuple[dict | None, bytes | None, tuple | None]:
    if _WORKER is None:
        return None, None, _INIT_ERROR
    row, npz = run_clip(_WORKER, task)
    return row, npz, None


_RAY_WORKERS: dict[str, Worker] = {}


def _ray_clip(recipe: Recipe, task: ClipTask) -> tuple[dict | None, bytes | None, tuple | None]:
    """The Ray task: the worker process's :class:`Worker` for this recipe (built on its first task), one clip."""
    key = recipe.record
    if key not in _RAY_WORKERS:
        try:
            _RAY_WORKERS[key] = Worker(recipe)
        except BrSdkError as e:
            return None, None, (e.problem, e.file, e.field, e.fix)
    row, npz = run_clip(_RAY_WORKERS[key], task)
    return row, npz, None


def _raise_init(err: tuple) -> None:
    problem, file, field, fix = err
    raise BrSdkError(f"a worker could not start: {problem}", file=file, field=field, fix=fix)


# ------------------------------------------------------------------------------------------------ backends
def _serial(recipe: Recipe, tasks: list[ClipTask], emb: Embodiment) -> Iterator[tuple[dict, bytes | None]]:
    worker = Worker(recipe, emb)
    for t in tasks:
        yield run_clip(worker, t)


def _pool(recipe: Recipe, tasks: list[ClipTask], workers: int) -> Iterator[tuple[dict, bytes | None]]:
    """A spawned process pool (spawn: no torch or OpenMP state forked); a pool that loses a worker is restarted for
    the clips it had not finished, :data:`POOL_RESTARTS` times, then those clips fail."""
    ctx = multiprocessing.get_context("spawn")
    remaining = {t.rel: t for t in tasks}
    restarts = 0
    while remaining:
        pool = ProcessPoolExecutor(max_workers=min(workers, len(remaining)), mp_context=ctx,
                                   initializer=_init_pool_worker, initargs=(recipe,))
        broken = False
        clean = False
        got = 0
        try:
            pending = {pool.submit(_pool_clip, t): t for t in remaining.values()}
            while pending and not broken:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    task = pending.pop(fut)
                    try:
                        row, npz, err = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    if err is not None:
                        _raise_init(err)
                    remaining.pop(task.rel)
                    got += 1
                    yield row, npz
            clean = not broken
        finally:
            _stop_pool(pool, clean)
        if broken:
            restarts += 1
            if restarts > POOL_RESTARTS or not got:  # no clip finished: restarting would fail the same way
                why = (f"a worker process died {restarts} times (out of memory or a crash)" if got else
                       "the worker processes died before finishing any clip (out of memory, a crash, or a script "
                       "that starts the job without `if __name__ == \"__main__\":`)")
                for t in remaining.values():
                    yield _lost(t, why), None
                return


def _stop_pool(pool: ProcessPoolExecutor, clean: bool) -> None:
    """Shut the pool down; unless it finished cleanly, terminate its processes first (they write nothing)."""
    if not clean:
        for p in list((getattr(pool, "_processes", None) or {}).values()):
            p.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


def _lost(task: ClipTask, why: str) -> dict:
    return new_row(task) | {"status": "failed", "error": f"{task.path}: {why}", "error_kind": why}


def import_ray() -> Any:
    """Ray, or the one-line error naming the extra to install."""
    return require_module("ray", BrSdkError("Ray is not installed", field="ray", fix="pip install 'br-sdk[ray]'"))


def _ray(recipe: Recipe, tasks: list[ClipTask], address: str | None) -> Iterator[tuple[dict, bytes | None]]:
    """The clips as Ray tasks: the recipe (robot spec, options, the decoder bundle's bytes) put in the object store
    once, each input's bytes with its task (no shared input folder needed), :data:`RAY_RETRIES` retries on worker
    loss; results come back to this driver, which writes them. Connects to ``address`` (``HOST:PORT``, or
    ``"auto"``), or starts a local Ray when None; a Ray this process already started is used as is."""
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        try:
            ray.init(address=address or None, include_dashboard=False, log_to_driver=False)
        except ConnectionError as e:
            raise BrSdkError(f"cannot reach the Ray cluster ({e})", field="ray",
                             fix="start it with `ray start --head` and give HEAD:6379, or no address for a local "
                                 "Ray") from None
        started = True
    pending: dict = {}
    try:
        decoder = recipe.options.decoder
        bundle = Path(decoder).read_bytes() if decoder is not None else None
        ref = ray.put(replace(recipe, bundle=bundle, threads=1))
        remote = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(_ray_clip)
        for t in tasks:
            pending[remote.remote(ref, replace(t, data=Path(t.path).read_bytes()))] = t
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for r in done:
                task = pending.pop(r)
                try:
                    row, npz, err = ray.get(r)
                except ray.exceptions.RayError as e:
                    yield _lost(task, f"the Ray task failed ({str(e).splitlines()[0]})"), None
                    continue
                if err is not None:
                    _raise_init(err)
                yield row, npz
    finally:
        for r in pending:
            ray.cancel(r, force=True)
        if started:
            ray.shutdown()


# ------------------------------------------------------------------------------------------------ resume
def _has_what_is_asked(row: dict | None, recipe: Recipe) -> str | None:
    """Why an up-to-date output's manifest row lacks what this run asks for (None when it has it)."""
    if row is None or row.get("status") == "failed":
        return "not in the manifest"
    if recipe.metrics and row.get("metrics") is None:
        return "no metrics recorded"
    if recipe.feasibility and row.get("feasible") is None:
        return "no feasibility verdict recorded"
    if recipe.execute and row.get("exec") is None:
        return "no Exec result recorded"
    return None


# ------------------------------------------------------------------------------------------------ the job
def run_folder(src: Path, out: Path | None, robot: Embodiment | str | Retargeter,
               options: RetargetOptions | None = None, *, workers: int | None = 1, ray: str | None = None,
               use_ray: bool = False, overwrite: bool = False, progress: Progress | None = None,
               units: str | float | None = None, fps: float | None = None, max_frames: int | None = None,
               fill_gaps: bool = False, body_model: str | Path | None = None, metrics: bool = True,
               feasibility: bool = False, execute: bool = False, report: bool = True) -> dict:
    """Every human motion file under ``src`` → ``out/<same relative path>.npz``, with ``out/manifest.jsonl`` and
    ``out/report.md`` (``out`` None: nothing is written, every clip is done; ``evaluate DIR`` without ``--out``).

    Args:
        src, out: the input folder and the output folder (created).
        robot: a robot name, an :class:`Embodiment`, or a :class:`Retargeter` (its robot and options; with
            ``workers=1`` it is used as is).
        options: the :class:`RetargetOptions` (default: the defaults); ignored with a Retargeter.
        workers: processes (None: :func:`default_workers`, the usable cores); 1 runs in this process.
        ray, use_ray: with ``use_ray``, the clips run on Ray at address ``ray`` (None or ``""``: a local Ray).
        overwrite: redo outputs that are up to date.
        progress: called with 1 per clip done (written, up to date or failed).
        units, fps, max_frames, fill_gaps, body_model: how inputs load
            (:func:`br_sdk.human.loader.load_human_motion`; ``body_model``: AMASS inputs' SMPL-H / SMPL-X folder,
            part of what a rerun compares).
        metrics, feasibility, execute: what each manifest row gets (metrics of docs/design.md §8, on by default;
            the feasibility verdict; Exec).
        report: write ``out/report.md`` (:func:`br_sdk.datasets.report.write_report`).

    Returns:
        JSON-ready dict: files, written, skipped, redone [{file, reason}], failed [{file, error}], frames (of the
        clips done by this run), seconds, frames_per_s, clips_per_s, backend, workers, manifest, report, and
        ``rows`` (the manifest rows, sorted by input).

    Raises:
        FolderInterrupted: on SIGINT, after the workers are stopped and the manifest written.
    """
    src = Path(src)
    out = Path(out) if out is not None else None
    if use_ray:
        import_ray()  # missing: the one-line error before any work
    if out is not None:
        files = check_folder(src, out)
    else:
        files = motion_files(src)
        if not files:
            raise BrSdkError(f"no {' or '.join(MOTION_SUFFIXES)} motion files in the folder", file=src,
                             field="src", fix="give a folder of human motions, or one file")
    given = robot if isinstance(robot, Retargeter) else None
    emb = given.emb if given is not None else resolve_robot(robot)  # type: ignore[arg-type]
    opt = given.options if given is not None else (options or RetargetOptions())
    opt.check()
    n_workers = default_workers() if workers is None else int(workers)
    if n_workers < 1:
        raise BrSdkError(f"at least 1 worker, got {n_workers}", field="workers")
    record = _job_record(given, emb, opt, units=units, fps=fps, fill_gaps=fill_gaps, body_model=body_model)
    recipe = Recipe(spec=emb.spec, spec_file=emb.spec_file, trust=_trust(emb), spec_sha256=emb.spec_sha256,
                    options=_worker_options(opt, emb), record=record, units=units, fps=fps, max_frames=max_frames,
                    fill_gaps=fill_gaps, body_model=None if body_model is None else str(body_model), metrics=metrics,
                    feasibility=feasibility, execute=execute,
                    threads=max(1, usable_cores() // n_workers) if not use_ray else 1)

    old = read_manifest(out) if out is not None else {}
    rows, tasks, redone = _plan(src, out, files, old, recipe, overwrite)
    backend = "ray" if use_ray else ("pool" if n_workers > 1 and len(tasks) > 1 else "process")
    t0 = time.perf_counter()
    log = _Appender(out / MANIFEST if out is not None else None)
    for row in rows.values():
        log.add(row)
        if progress:
            progress(1)
    done = _Done(rows)
    try:
        for row, npz in _results(recipe, tasks, backend, n_workers, ray, emb, given):
            done.keep(row, npz, out, log, progress)
    except KeyboardInterrupt:
        doc = _finish(src, out, files, rows, redone, done.frames, t0, backend, n_workers, report)
        raise FolderInterrupted(sum(r["status"] != "failed" for r in rows.values()), len(files), doc) from None
    finally:
        log.close()
    return _finish(src, out, files, rows, redone, done.frames, t0, backend, n_workers, report)


def _job_record(given: Retargeter | None, emb: Embodiment, opt: RetargetOptions, *, units: str | float | None,
                fps: float | None, fill_gaps: bool, body_model: str | Path | None) -> str:
    """The run record (:func:`~br_sdk.retargeting.pipeline.run_record`, canonical JSON) each output of the job stores:
    what a rerun compares, with how inputs load (and the body-model folder when one is given)."""
    if given is None:
        record = run_record(robot=emb, options=opt, units=units, fps=fps, fill_gaps=fill_gaps)
    else:
        record = json.dumps(json.loads(run_record(given)) | {"units": units, "fps": fps, "fill_gaps": fill_gaps},
                            sort_keys=True)
    if body_model is not None:
        record = json.dumps(json.loads(record) | {"body_model": str(body_model)}, sort_keys=True)
    return record


def _plan(src: Path, out: Path | None, files: list[Path], old: dict[str, dict], recipe: Recipe, overwrite: bool
          ) -> tuple[dict[str, dict], list[ClipTask], list[dict]]:
    """Which of ``files`` (under ``src``) to do: an up-to-date output whose manifest row ``old`` has what ``recipe``
    asks is skipped (its row kept), an unreadable input is a failed row, the rest are tasks (``overwrite``: all).

    Returns:
        rows by input path relative to ``src`` (skipped and unreadable), the tasks, and the outputs redone
        [{file, reason, input}] (stale, or missing what is asked).
    """
    rows: dict[str, dict] = {}
    tasks: list[ClipTask] = []
    redone: list[dict] = []
    for f in files:
        rel = f.relative_to(src).as_posix()
        try:
            sha = file_sha256(f)
        except OSError as e:
            rows[rel] = _lost(ClipTask(rel, str(f), ""), f"cannot read ({e.strerror})")
            continue
        why = None
        if out is not None and (out / output_rel(rel)).exists() and not overwrite:
            why = stale_reason(out / output_rel(rel), sha, recipe.record)
            if why is None:
                prev = old.get(rel)
                why = _has_what_is_asked(prev if prev and prev.get("input_sha256") == sha else None, recipe)
                if why is None and prev is not None:
                    rows[rel] = prev | {"status": "skipped", "reason": None, "error": None, "error_kind": None,
                                        "seconds": 0.0}
                    continue
            redone.append({"file": str(out / output_rel(rel)), "reason": why, "input": rel})
        tasks.append(ClipTask(rel, str(f), sha, write=out is not None, reason=why))
    return rows, tasks, redone


def _results(recipe: Recipe, tasks: list[ClipTask], backend: str, workers: int, address: str | None,
             emb: Embodiment, given: Retargeter | None) -> Iterator[tuple[dict, bytes | None]]:
    """The tasks' (manifest row, output npz bytes or None) as they finish, on ``backend`` ("ray" at ``address``,
    "pool" of ``workers`` processes, or "process": this one, with the caller's Retargeter ``given`` if any)."""
    if not tasks:
        return iter(())
    if backend == "ray":
        return _ray(recipe, tasks, address or None)
    if backend == "pool":
        return _pool(recipe, tasks, workers)
    return _serial(recipe, tasks, emb) if given is None else _serial_given(recipe, tasks, given)


@dataclass
class _Done:
    """The clips finished so far: ``rows`` by input (the run's manifest rows) and ``frames``, those of the clips
    written by this run."""

    rows: dict[str, dict]
    frames: int = 0

    def keep(self, row: dict, npz: bytes | None, out: Path | None, log: _Appender, progress: Progress | None) -> None:
        """A finished clip: its output written atomically under ``out``, its frames counted (written clips), its
        ``row`` kept and added to the manifest ``log``, one step of ``progress``."""
        if npz is not None and out is not None and row["output"]:
            atomic_write_bytes(out / row["output"], npz)
        if row["status"] == "written":
            self.frames += int(row["frames"] or 0)
        self.rows[row["input"]] = row
        log.add(row)
        if progress:
            progress(1)


def _serial_given(recipe: Recipe, tasks: list[ClipTask], given: Retargeter) -> Iterator[tuple[dict, bytes | None]]:
    """``workers=1`` with the caller's own :class:`Retargeter` (its robot and decoder as loaded)."""
    worker = Worker.__new__(Worker)
    worker.recipe, worker.emb, worker.retargeter, worker._tmp = recipe, given.emb, given, None
    for t in tasks:
        yield run_clip(worker, t)


def _trust(emb: Embodiment) -> bool | None:
    """Whether the registry trusts the robot's spec file (its xacro may run code), None when it is not registered."""
    entry = discover().get(emb.name)
    if entry is not None and emb.spec_file is not None and Path(entry.path) == Path(emb.spec_file):
        return entry.trusted
    return None


def _worker_options(opt: RetargetOptions, emb: Embodiment) -> RetargetOptions:
    """``opt`` with the decoder fixed to the bundle the driver resolved (a distilled decoder chosen by ``auto``
    keeps its float32 default), so that every worker, pool or Ray, loads the same file with the same arithmetic."""
    found = resolve_decoder(opt, emb)
    if found is None:
        return opt
    path, variant = found
    precision = "float32" if variant == "distilled" and opt.precision == "auto" else opt.precision
    return replace(opt, decoder=path, variant="auto", precision=precision)


class _Appender:
    """Appends manifest rows as they come (flushed a line at a time), so a crash keeps them."""

    def __init__(self, path: Path | None) -> None:
        self.f = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.f = open(path, "a", encoding="utf-8")  # noqa: SIM115 — closed by close()

    def add(self, row: dict) -> None:
        if self.f is not None:
            self.f.write(json.dumps(row, sort_keys=True) + "\n")
            self.f.flush()

    def close(self) -> None:
        if self.f is not None:
            self.f.close()
            self.f = None


def _finish(src: Path, out: Path | None, files: list[Path], rows: dict[str, dict], redone: list[dict], frames: int,
            t0: float, backend: str, workers: int, report: bool) -> dict:
    """Rewrite the manifest atomically (one row per input of this folder, sorted), write the report, and the
    result document."""
    dt = time.perf_counter() - t0
    ordered = sorted(rows.values(), key=lambda r: r["input"])
    written = [r for r in ordered if r["status"] == "written"]
    doc: dict[str, Any] = {
        "files": len(files), "written": len(written), "skipped": sum(r["status"] == "skipped" for r in ordered),
        "redone": [{"file": r["file"], "reason": r["reason"]} for r in redone
                   if rows.get(r["input"], {}).get("status") == "written"],
        "failed": [{"file": str(src / r["input"]), "error": r["error"]} for r in ordered if r["status"] == "failed"],
        "frames": frames, "seconds": round(dt, 2), "frames_per_s": frames / dt if dt > 0 else 0.0,
        "clips_per_s": len(written) / dt if dt > 0 else 0.0, "backend": backend, "workers": workers,
        "manifest": None, "report": None, "rows": ordered}
    if out is not None:
        atomic_write_text(out / MANIFEST, manifest_text(ordered))
        doc["manifest"] = str(out / MANIFEST)
        if report:
            doc["report"] = str(write_report(out, src))
    return doc
