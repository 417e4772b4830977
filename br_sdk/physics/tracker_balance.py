"""A balanced centre-of-mass plan for the tracker: the reference's CoM, moved just enough that its zero-moment
point stays inside the support polygon.

A kinematic reference (retargeted mocap) rarely has a ZMP inside its feet: its CoM may hang beside the stance foot
in single support, and a tracker that follows it falls. Under the linear inverted pendulum with the reference's own
CoM height z(t), the ZMP of a CoM trajectory c(t) is ``p = c_xy − z / (g + z̈) · c̈_xy``. :func:`balanced_com`
finds the horizontal CoM trajectory closest to the reference whose ZMP lies in the support polygon, by a few rounds
of a banded least-squares problem (per axis):

    minimise  Σ_t ‖c_t − k_t c̈_t − p*_t‖² + ZMP_REF_WEIGHT² ‖c_t − c_ref,t‖² + SMOOTH_WEIGHT² ‖c̈_t‖² · (1/fps²)²

where ``p*`` is the ZMP of the previous round projected onto the support polygon (the convex hull of the scheduled
sole points, shrunk towards its centre by :data:`SUPPORT_SHRINK`), and frames without support (flight) carry no ZMP
term. Accelerations are second differences at the motion's frame rate.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import diags, identity
from scipy.sparse.linalg import spsolve

from br_sdk.core.geometry import cart_table_zmp, project_to_polygon

SUPPORT_SHRINK = 0.85
"""Fraction by which the support polygon shrinks towards its centroid (a margin for the tracker's errors)."""
ZMP_REF_WEIGHT = 0.1
"""Weight of staying near the reference CoM, relative to the ZMP term (both in metres)."""
SMOOTH_WEIGHT = 0.02
"""Weight of the CoM's acceleration × frame time² (damps the least-squares solution's ripples)."""
START_WEIGHT = 10.0
START_FRAMES = 2
"""The plan keeps to the reference's CoM with weight START_WEIGHT over the first START_FRAMES frames (position and
velocity at the start, where the execution begins from the reference's state)."""
ROUNDS = 4
"""Rounds of project-and-solve."""


def _second_difference(t: int, fps: float):
    """[T, T] sparse second difference × fps² (rows 0 and T − 1 copy their neighbours' stencils)."""
    main = np.full(t, -2.0)
    off = np.ones(t - 1)
    d2 = diags([off, main, off], [-1, 0, 1], shape=(t, t), format="lil")
    d2[0, :3] = [1.0, -2.0, 1.0]
    d2[t - 1, t - 3:] = [1.0, -2.0, 1.0]
    return d2.tocsr() * fps * fps


def zmp(com: np.ndarray, fps: float) -> np.ndarray:
    """[T, 2] ZMP (m) of a CoM trajectory ``com`` [T, 3] under the linear inverted pendulum with its own height."""
    d2 = _second_difference(len(com), fps)
    return cart_table_zmp(com, d2 @ com)[0]


def balanced_com(com: np.ndarray, soles: np.ndarray, schedule: np.ndarray, fps: float, *,
                 shrink: float | None = None) -> np.ndarray:
    """The balanced CoM plan of the module docstring.

    Args:
        com: [T, 3] reference CoM, m.
        soles: [T, P, 3] reference sole points, m.
        schedule: bool [T, P] their contacts.
        fps: frames per second.
        shrink: the support polygon's shrink (default :data:`SUPPORT_SHRINK`).

    Returns:
        float64 [T, 3]: the plan (z unchanged).
    """
    com = np.asarray(com, np.float64)
    t = len(com)
    if t < 3:
        return com.copy()
    d2 = _second_difference(t, fps)
    _, k = cart_table_zmp(com, d2 @ com)
    supported = schedule.any(1)
    A = (identity(t, format="csr") - diags(k) @ d2)
    W = diags(supported.astype(float))
    near = np.full(t, ZMP_REF_WEIGHT ** 2)
    near[:START_FRAMES] = START_WEIGHT ** 2  # the execution starts from the reference's state: so does the plan
    reg = diags(near)
    smooth = (SMOOTH_WEIGHT / (fps * fps)) ** 2 * (d2.T @ d2)
    lhs = (A.T @ W @ A + reg + smooth).tocsc()
    plan = com.copy()
    shrink = SUPPORT_SHRINK if shrink is None else shrink
    for _ in range(ROUNDS):
        p = plan[:, :2] - k[:, None] * (d2 @ plan[:, :2])
        target = p.copy()
        for i in np.flatnonzero(supported):
            target[i] = project_to_polygon(p[i], soles[i, schedule[i], :2], shrink=shrink)
        if np.allclose(target, p, atol=1e-4):
            break
        for ax in range(2):
            rhs = A.T @ (W @ target[:, ax]) + near * com[:, ax]
            plan[:, ax] = spsolve(lhs, rhs)
    return plan
