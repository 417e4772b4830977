"""Geometry shared by every stage: rigid alignment (Kabsch), the cross-product matrix, the cart-table ZMP and the
projection onto a support polygon. One implementation of each; the stages call these."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import ConvexHull, QhullError

if TYPE_CHECKING:
    import torch

GRAVITY = 9.81
"""m/s², standard gravity (the SDK's worlds are Z-up)."""


def skew(v: np.ndarray) -> np.ndarray:
    """[3, 3] the cross-product matrix of ``v`` [3]: ``skew(v) @ x == np.cross(v, x)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def kabsch(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best rigid transform of point sets: ``R x + t ≈ y`` in least squares, det R = +1, no scale.

    Args:
        x, y: [..., N, 3].

    Returns:
        (R [..., 3, 3], t [..., 3]) float64.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    cx = x.mean(axis=-2, keepdims=True)
    cy = y.mean(axis=-2, keepdims=True)
    h = np.swapaxes(x - cx, -1, -2) @ (y - cy)  # [..., 3, 3] = Σ x_c y_cᵀ
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    d = np.where(d == 0, 1.0, d)
    corr = np.zeros(h.shape)
    corr[..., 0, 0] = 1.0
    corr[..., 1, 1] = 1.0
    corr[..., 2, 2] = d
    r = np.swapaxes(vt, -1, -2) @ corr @ np.swapaxes(u, -1, -2)
    t = cy[..., 0, :] - np.einsum("...ij,...j->...i", r, cx[..., 0, :])
    return r, t


def kabsch_torch(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Torch version of :func:`kabsch`'s rotation: R [..., 3, 3] with ``R (x − x̄) ≈ y − ȳ`` for x, y [..., N, 3]
    (differentiable through the SVD; gradients are ill-defined only for degenerate, e.g. collinear, point sets)."""
    import torch  # torch loads on first use: the numpy functions here do not need it

    cx = x.mean(dim=-2, keepdim=True)
    cy = y.mean(dim=-2, keepdim=True)
    h = (x - cx).transpose(-1, -2) @ (y - cy)
    u, _, vh = torch.linalg.svd(h)
    v = vh.transpose(-1, -2)
    d = torch.sign(torch.linalg.det(v @ u.transpose(-1, -2)))
    d = torch.where(d == 0, torch.ones_like(d), d)
    ones = torch.ones_like(d)
    corr = torch.diag_embed(torch.stack([ones, ones, d], dim=-1))
    return v @ corr @ u.transpose(-1, -2)


def cart_table_zmp(com: np.ndarray, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cart-table (linear inverted pendulum with its own height) zero-moment point on the floor z = 0.

    Args:
        com: [T, 3] centre of mass, m; acc: [T, 3] its acceleration, m/s² (each caller estimates it its own way).

    Returns:
        (ZMP [T, 2] m, gain k [T] = c_z / (g + c̈_z), the denominator floored at 0.1 g so free fall stays finite).
    """
    k = com[:, 2] / np.maximum(GRAVITY + acc[:, 2], 0.1 * GRAVITY)
    return com[:, :2] - k[:, None] * acc[:, :2], k


def project_to_polygon(p: np.ndarray, pts: np.ndarray, *, margin: float = 0.0, shrink: float = 0.0) -> np.ndarray:
    """The point of a support polygon nearest to ``p`` [2] (``p`` itself when inside).

    The polygon is the convex hull of ``pts`` [N, 2], first shrunk towards its centroid by the fraction ``shrink``,
    then inset by ``margin`` metres. A degenerate hull (one point, points on a line) projects onto the points'
    segment; a polygon the margin swallows gives its centroid.
    """
    pts = np.asarray(pts, float)
    p = np.asarray(p, float)
    c = pts.mean(0)
    pts = c + (1.0 - shrink) * (pts - c)
    try:
        hull = ConvexHull(pts) if len(pts) >= 3 else None
    except (QhullError, ValueError):
        hull = None
    if hull is None:  # a segment or a point
        lo, hi = (pts[0], pts[0]) if len(pts) < 2 else _extreme_pair(pts)
        ab = hi - lo
        u = np.clip(((p - lo) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
        return lo + u * ab
    eq = hull.equations.copy()  # n·x + b ≤ 0 inside, n unit
    eq[:, 2] += margin
    if (eq[:, :2] @ p + eq[:, 2] <= 0).all():
        return p.copy()
    # the nearest point of the inset polygon: among the feasible projections onto its edge lines and its feasible
    # vertices (pairs of edge lines), the nearest
    cands = [x for n, b in zip(eq[:, :2], eq[:, 2], strict=True)
             if (eq[:, :2] @ (x := p - (n @ p + b) * n) + eq[:, 2] <= 1e-9).all()]
    for i in range(len(eq)):
        for j in range(i + 1, len(eq)):
            m = eq[[i, j], :2]
            if abs(np.linalg.det(m)) < 1e-12:
                continue
            x = np.linalg.solve(m, -eq[[i, j], 2])
            if (eq[:, :2] @ x + eq[:, 2] <= 1e-9).all():
                cands.append(x)
    if not cands:
        return pts.mean(0)
    cands = np.array(cands)
    return cands[np.argmin(np.linalg.norm(cands - p, axis=1))]


def _extreme_pair(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two points of a collinear set [N, 2] farthest apart (the segment's ends)."""
    d = pts - pts[0]
    axis = d[np.argmax(np.linalg.norm(d, axis=1))]
    s = d @ axis
    return pts[np.argmin(s)], pts[np.argmax(s)]


def rotation_vector(m: np.ndarray) -> np.ndarray:
    """[3] the rotation vector (axis × angle, rad, angle in [0, π]) of a rotation matrix ``m`` [3, 3]: the log map.
    Closed form from the skew part and the trace; near π, where that part vanishes, from scipy."""
    v = 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    s = float(np.linalg.norm(v))
    c = 0.5 * (float(np.trace(m)) - 1.0)
    if s < 1e-6 and c < 0:  # about π: the axis is not in the skew part
        from scipy.spatial.transform import Rotation

        return Rotation.from_matrix(m).as_rotvec()
    angle = math.atan2(s, c)
    return v * (angle / s) if s > 1e-12 else v
