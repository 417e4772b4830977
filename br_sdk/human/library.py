"""A synthetic human-motion library on disk (``br-sdk generate``): one keypoints ``.npz`` per generated clip and a
``manifest.json`` describing them."""
from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from br_sdk.core.io import atomic_write_text
from br_sdk.core.motion_types import HumanMotion
from br_sdk.human.generator import generate_motions
from br_sdk.human.npz import save_motion_npz


def motion_summary(motion: HumanMotion) -> dict:
    """A JSON-ready summary: name, frames, fps, seconds, contact fractions, pelvis travel (m), keypoint z range."""
    kp = np.asarray(motion.keypoints, dtype=np.float64)
    out = {"name": motion.name, "frames": motion.num_frames, "fps": motion.fps,
           "seconds": round(motion.duration, 3),
           "pelvis_travel_m": round(float(np.linalg.norm(kp[-1, 0, :2] - kp[0, 0, :2])), 3) if len(kp) else 0.0,
           "z_range_m": [round(float(kp[..., 2].min()), 3), round(float(kp[..., 2].max()), 3)] if len(kp) else []}
    if motion.contacts is not None and len(kp):
        out["contact_fraction"] = [round(float(x), 3) for x in motion.contacts.mean(axis=0)]
    return out


def write_library(out: Path, minutes: float, *, seed: int = 0, fps: float = 30.0,
                  progress: Callable[[int], None] | None = None) -> list[dict]:
    """Generate ``minutes`` of motion (:func:`br_sdk.human.generator.generate_motions`) into ``out`` (created).

    Returns:
        One summary per clip (:func:`motion_summary`, its file name and the subject's height in m), also written
        to ``out/manifest.json`` with the seed, rate and length.
    """
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for m in generate_motions(minutes, seed=seed, fps=fps, progress=progress):
        path = out / f"{m.name}.npz"
        save_motion_npz(m, path)
        files.append({**motion_summary(m), "file": path.name, "height_m": round(m.meta["body"]["height"], 3)})
    manifest = {"generator": "br_sdk.human.generator", "seed": seed, "fps": fps, "minutes": minutes, "clips": files}
    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=1) + "\n")
    return files
