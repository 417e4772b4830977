"""Filters over time shared by every stage (time is axis 0)."""
from __future__ import annotations

import numba as nb
import numpy as np
from scipy.ndimage import gaussian_filter1d

CHUNK_FRAMES = 2048
"""Frames a stage's per-frame work (collision checks, batched Gauss-Newton solves, the decoder's network) handles at
once (:func:`blocks`): the arrays such work builds per frame (geom poses and pair distances, the solver's Jacobians
and normal equations: tens of kB per frame each) are then [CHUNK_FRAMES, ...], not [T, ...], so a long motion's peak
memory does not grow with its per-frame work. The results do not depend on it (each frame is computed alone; the
network's blocks carry its receptive field as context)."""


def blocks(n: int, size: int | None = None) -> list[slice]:
    """Consecutive slices of ``range(n)`` of ``size`` frames (default :data:`CHUNK_FRAMES`; the last may be shorter),
    at least one (``slice(0, 0)`` when n = 0)."""
    size = max(1, int(CHUNK_FRAMES if size is None else size))
    return [slice(i, min(i + size, n)) for i in range(0, max(n, 1), size)]


def smooth(a: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing over time: ``a`` [T, ...] filtered along axis 0 with σ = ``sigma`` frames, edges held
    (``mode="nearest"``), float64 out. Returned as given (not copied) when ``sigma`` ≤ 0 or T < 2."""
    a = np.asarray(a)
    if sigma <= 0 or len(a) < 2:
        return a
    return gaussian_filter1d(a.astype(np.float64, copy=False), sigma, axis=0, mode="nearest")


def fill_nan(v: np.ndarray) -> np.ndarray:
    """[T] with NaNs → linear interpolation between the finite values, held at the ends (zeros if none)."""
    ok = np.isfinite(v)
    if not ok.any():
        return np.zeros_like(v)
    t = np.arange(len(v))
    return np.interp(t, t[ok], v[ok])


def natural_cubic_spline(x: np.ndarray, y: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The natural cubic spline (C², zero second derivative at both ends) through knots ``x`` [K] (strictly
    increasing) with values ``y`` [K, ...], evaluated at ``u`` [N] within [x_0, x_{K−1}] (outside, the end pieces
    are extended): float64 [N, ...]. Every column of ``y`` at once.

    The same curve as ``scipy.interpolate.CubicSpline(x, y, bc_type="natural")(u)``, as one compiled pass (a
    tridiagonal solve and the evaluation): the decoder interpolates its keyframe corrections and resamples its
    output with it on every motion, where scipy's input checks cost more than the arithmetic. K = 1: the value
    held; K = 2: the straight line."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 1 or len(x) != len(y) or len(x) == 0:
        raise ValueError(f"natural_cubic_spline: x must be [K] and y [K, ...] with K ≥ 1, got {x.shape} and {y.shape}")
    if len(x) > 1 and not (np.diff(x) > 0).all():
        raise ValueError("natural_cubic_spline: knots must be strictly increasing")
    flat = np.ascontiguousarray(y.reshape(len(x), -1))
    out = _natural_spline(x, flat, np.ascontiguousarray(u, dtype=np.float64).reshape(-1))
    return out.reshape(-1, *y.shape[1:])


@nb.njit(cache=True, error_model="numpy")
def _natural_spline(x, y, u):  # pragma: no cover - compiled
    """:func:`natural_cubic_spline` on y [K, C]: second derivatives m from the tridiagonal system (Thomas
    algorithm), then each u in its knot interval (found by a forward scan when u is sorted, bisection otherwise)."""
    K, C = y.shape
    out = np.empty((len(u), C))
    if K == 1:
        for i in range(len(u)):
            out[i] = y[0]
        return out
    m = np.zeros((K, C))
    if K > 2:
        cp = np.empty(K)  # the eliminated super-diagonal
        for i in range(1, K - 1):
            h0, h1 = x[i] - x[i - 1], x[i + 1] - x[i]
            diag = 2.0 * (h0 + h1) - (h0 * cp[i - 1] if i > 1 else 0.0)
            cp[i] = h1 / diag
            for c in range(C):
                rhs = 6.0 * ((y[i + 1, c] - y[i, c]) / h1 - (y[i, c] - y[i - 1, c]) / h0)
                m[i, c] = (rhs - (h0 * m[i - 1, c] if i > 1 else 0.0)) / diag
        for i in range(K - 3, 0, -1):
            for c in range(C):
                m[i, c] -= cp[i] * m[i + 1, c]
    k = 0
    for i in range(len(u)):
        v = u[i]
        if k > 0 and v < x[k]:  # unsorted: bisect from scratch
            lo, hi = 0, K - 2
            while lo < hi:
                mid = (lo + hi + 1) // 2
                if x[mid] <= v:
                    lo = mid
                else:
                    hi = mid - 1
            k = lo
        while k < K - 2 and v >= x[k + 1]:
            k += 1
        h = x[k + 1] - x[k]
        a, b = (x[k + 1] - v) / h, (v - x[k]) / h
        ca, cb = (a * a * a - a) * h * h / 6.0, (b * b * b - b) * h * h / 6.0
        for c in range(C):
            out[i, c] = a * y[k, c] + b * y[k + 1, c] + ca * m[k, c] + cb * m[k + 1, c]
    return out


def window_starts(num_frames: int, window: int, stride: int | None = None) -> list[int]:
    """Start frames of windows of ``window`` frames over a motion of ``num_frames``: ``0, stride, 2·stride, …``
    (``stride`` default ``window``: back to back) while a full window fits, plus one final window ending at the last
    frame when frames would otherwise be left uncovered. A motion of at most ``window`` frames is one window (start
    0; none when it has no frames)."""
    stride = window if stride is None else stride
    if num_frames <= window:
        return [0] if num_frames > 0 else []
    starts = list(range(0, num_frames - window + 1, stride))
    if starts[-1] + window < num_frames:
        starts.append(num_frames - window)
    return starts
