"""Publishing a finished training run into the repository's registry (``br-sdk adapt/pretrain --publish``)."""
from __future__ import annotations

import json
import os
from pathlib import Path

import yaml

from br_sdk.core.errors import BrSdkError
from br_sdk.core.io import atomic_write_bytes, atomic_write_text
from br_sdk.retargeting.bundle import check_robot_name, inside, read_bundle
from br_sdk.retargeting.decoder import DECODERS_DIR, DISTILLED_DIR

PUBLISHED = ("decoder.safetensors", "metrics.json", "curves.png", "job.yaml")
"""The files of a run directory that a published decoder keeps beside it."""


def check_publishable(decoders_dir: Path) -> None:
    """Refuse to publish unless ``decoders_dir`` lies in a source checkout (a ``registry/`` beside a
    ``pyproject.toml``): an installed package's data is no place for a user's decoders."""
    registry = decoders_dir.resolve().parent
    if not (registry.parent / "pyproject.toml").is_file():
        raise BrSdkError(f"publishing writes into a source checkout's registry; {registry} is an installed "
                         "package's", field="publish", fix="do not publish: a finished adapt installs its decoder in "
                                                           "$BR_SDK_HOME/decoders (install_bundle for a run)")


def publish(run_dir: Path, robot: str, shared: bool = False, variant: str = "full") -> Path:
    """Copy a finished run's decoder, metrics, curves and job into ``registry/decoders/<robot>/`` (a distilled
    decoder, ``variant="distilled"``: into ``registry/decoders/<robot>/distilled/``).

    With ``shared`` the shared model goes to ``registry/decoders/shared/`` as well. A ``card.json`` beside the
    bundle summarises it for ``registry/index.yaml``. The bundle is checked first (its robot is ``robot``, its
    integrity hash intact), every destination must stay in the registry, and each file is written atomically (a
    temporary file in the same folder, then ``os.replace``).
    """
    check_publishable(DECODERS_DIR)
    check_robot_name(robot, field="robot")
    _, md = read_bundle(run_dir / "decoder.safetensors")
    if md.get("robot") != robot:
        raise BrSdkError(f"the run's decoder is for robot {md.get('robot')!r}, not {robot!r}",
                         file=run_dir / "decoder.safetensors", field="robot", fix=f"publish a run of {robot}")
    rel = f"{robot}/{DISTILLED_DIR}" if variant == "distilled" else robot
    dest = inside(DECODERS_DIR, DECODERS_DIR / rel)
    for f in PUBLISHED:
        if (run_dir / f).is_file():
            _copy(run_dir / f, dest / f)
    _relocate_job(dest / "job.yaml", run_dir)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    card = {"file": f"decoders/{rel}/decoder.safetensors", "kind": metrics["kind"],
            "size_bytes": (dest / "decoder.safetensors").stat().st_size, "steps": metrics["steps"],
            "train_seconds": metrics["train_seconds"],
            "heldout_mampjpe_mm": round(metrics["heldout"].get("mampjpe_mm", float("nan")), 2)}
    atomic_write_text(dest / "card.json", json.dumps(card, indent=2) + "\n")
    if shared:
        read_bundle(run_dir / "shared.safetensors")
        sdest = inside(DECODERS_DIR, DECODERS_DIR / "shared")
        for f in ("shared.safetensors", "metrics.json", "curves.png", "job.yaml"):
            _copy(run_dir / f, sdest / f)
        _relocate_job(sdest / "job.yaml", run_dir)
    return dest


def _copy(src: Path, dest: Path) -> None:
    """``src``'s bytes to ``dest``, atomically (:func:`br_sdk.core.io.atomic_write_bytes`: readers of the registry
    never see a half-written file, and an interrupted publish leaves the previous one)."""
    atomic_write_bytes(dest, src.read_bytes())


def _relocate_job(job_file: Path, run_dir: Path) -> None:
    """A published job's ``out`` (and an absolute ``init``) point, relative to where the job now lies, at the same
    places, so ``br-sdk adapt NAME --job registry/decoders/NAME/job.yaml`` re-runs it."""
    doc = yaml.safe_load(job_file.read_text())
    doc["out"] = os.path.relpath(run_dir.resolve(), job_file.parent.resolve())
    if doc.get("init") and Path(doc["init"]).is_absolute():
        doc["init"] = os.path.relpath(doc["init"], job_file.parent.resolve())
    atomic_write_text(job_file, yaml.safe_dump(doc, sort_keys=False))
