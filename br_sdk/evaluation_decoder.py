"""Metrics of a decoder on human motions (held-out generated motion, user files)."""
from __future__ import annotations

import numpy as np

from br_sdk.motion_types import HumanMotion


def evaluate_decoder(decoder, motions: list[HumanMotion]) -> dict[str, float]:
    """Frame-weighted mean of :func:`br_sdk.evaluate` over ``motions`` (each decoded at its own rate)."""
    from br_sdk.evaluation import evaluate

    rows = [evaluate(decoder.decode(m), m, decoder.robot) for m in motions]
    w = np.asarray([m.num_frames for m in motions], float)
    keys = rows[0].keys() if rows else []
    return {k: float(np.nansum([r[k] * wi for r, wi in zip(rows, w, strict=True)]) / w.sum()) for k in keys}
