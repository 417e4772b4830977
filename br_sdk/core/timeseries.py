"""Filters over time shared by every stage (time is axis 0)."""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d


def smooth(a: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing over time: ``a`` [T, ...] filtered along axis 0 with σ = ``sigma`` frames, edges held
    (``mode="nearest"``), float64 out. Returned as given (not copied) when ``sigma`` ≤ 0 or T < 2."""
    a = np.asarray(a)
    if sigma <= 0 or len(a) < 2:
        return a
    return gaussian_filter1d(a.astype(np.float64, copy=False), sigma, axis=0, mode="nearest")
