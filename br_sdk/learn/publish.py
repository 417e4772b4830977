"""Publishing a finished training run into the repository's registry (``br-sdk adapt/pretrain --publish``)."""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import yaml

from br_sdk.core.errors import BrSdkError
from br_sdk.core.io import atomic_write_text
from br_sdk.retargeting.decoder import DECODERS_DIR, DISTILLED_DIR

PUBLISHED = ("decoder.safetensors", "metrics.json", "curves.png", "job.yaml")
"""The files of a run directory that a published decoder keeps beside it."""


def check_publishable(decoders_dir: Path) -> None:
    """Refuse to publish unless ``decoders_dir`` lies in a source checkout (a ``registry/`` beside a
    ``pyproject.toml``): an installed package's data is no place for a user's decoders."""
    registry = decoders_dir.resolve().parent
    if not (registry.parent / "pyproject.toml").is_file():
        raise BrSdkError(f"--publish writes into a source checkout's registry; {registry} is an installed package's",
                         field="--publish", fix="drop --publish: a finished adapt installs its decoder in "
                                                "$BR_SDK_HOME/decoders (br-sdk install-decoder for a run)")


def publish(run_dir: Path, robot: str, shared: bool = False, variant: str = "full") -> Path:
    """Copy a finished run's decoder, metrics, curves and job into ``registry/decoders/<robot>/`` (a distilled
    decoder, ``variant="distilled"``: into ``registry/decoders/<robot>/distilled/``).

    With ``shared`` the shared model goes to ``registry/decoders/shared/`` as well. A ``card.json`` beside the
    bundle summarises it for ``registry/index.yaml``.
    """
    check_publishable(DECODERS_DIR)
    rel = f"{robot}/{DISTILLED_DIR}" if variant == "distilled" else robot
    dest = DECODERS_DIR / rel
    dest.mkdir(parents=True, exist_ok=True)
    for f in PUBLISHED:
        if (run_dir / f).is_file():
            shutil.copyfile(run_dir / f, dest / f)
    _relocate_job(dest / "job.yaml", run_dir)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    card = {"file": f"decoders/{rel}/decoder.safetensors", "kind": metrics["kind"],
            "size_bytes": (dest / "decoder.safetensors").stat().st_size, "steps": metrics["steps"],
            "train_seconds": metrics["train_seconds"],
            "heldout_mampjpe_mm": round(metrics["heldout"].get("mampjpe_mm", float("nan")), 2)}
    atomic_write_text(dest / "card.json", json.dumps(card, indent=2) + "\n")
    if shared:
        sdest = DECODERS_DIR / "shared"
        sdest.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(run_dir / "shared.safetensors", sdest / "shared.safetensors")
        for f in ("metrics.json", "curves.png", "job.yaml"):
            shutil.copyfile(run_dir / f, sdest / f)
        _relocate_job(sdest / "job.yaml", run_dir)
    return dest


def _relocate_job(job_file: Path, run_dir: Path) -> None:
    """A published job's ``out`` (and an absolute ``init``) point, relative to where the job now lies, at the same
    places, so ``br-sdk adapt NAME --job registry/decoders/NAME/job.yaml`` re-runs it."""
    doc = yaml.safe_load(job_file.read_text())
    doc["out"] = os.path.relpath(run_dir.resolve(), job_file.parent.resolve())
    if doc.get("init") and Path(doc["init"]).is_absolute():
        doc["init"] = os.path.relpath(doc["init"], job_file.parent.resolve())
    atomic_write_text(job_file, yaml.safe_dump(doc, sort_keys=False))
