"""Balance: shift the root horizontally so that the motion's zero-moment point stays over its feet.

The feasibility verdict (:mod:`br_sdk.physics.feasibility`) asks whether contact forces at the soles can explain a
motion; most of what they cannot explain in a walk is a moment: the centre of mass accelerates as if pushed from a
point outside the support polygon. In the cart-table model (Kajita et al., ICRA 2003) that point is the zero-moment
point (ZMP) ``p = c_xy − c_z c̈_xy / (g + c̈_z)`` of the whole-body centre of mass c. This step, used by
``refine(..., balance=True)`` (:mod:`br_sdk.retargeting.refinement`, ``--refine-balance`` on the CLI), finds a
horizontal root offset Δ(t) that brings the ZMP back into the support polygon where it leaves it:

1. c per frame from MuJoCo (``subtree_com`` of the root after ``mj_kinematics`` + ``mj_comPos``), c̈ by a
   Savitzky-Golay derivative (:data:`DERIVATIVE_WINDOW_S`, cubic).
2. Support polygon per frame: the convex hull of the sole points of the feet in contact, shrunk by
   :attr:`BalanceOptions.margin`; ZMP error e_t = (closest point of the polygon) − p_t, zero inside it and in flight.
3. Moving the whole body by Δ moves c by Δ, so the ZMP moves by Δ − k_t Δ̈ with k_t = c_z / (g + c̈_z). Per axis,
   Δ solves the banded least-squares problem
   ``min Σ_t w_t (Δ_t − k_t Δ̈_t − e_t)² + α Σ_t (Δ̇_t)² + β Σ_t Δ_t²`` (finite differences; w_t = 1 where the ZMP
   is outside, :attr:`BalanceOptions.inside_weight` elsewhere, so a correction does not push a good frame out).

Refinement then anchors the support feet with its leg IK as usual, so the feet stay where they were while the body
moves over them. Only the root moves here: MAMPJPE (Procrustes-aligned per frame) sees the leg IK, not the shift.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy import sparse
from scipy.signal import savgol_filter
from scipy.sparse.linalg import spsolve

from br_sdk.core.errors import MotionError
from br_sdk.core.geometry import cart_table_zmp, project_to_polygon
from br_sdk.robots.embodiment import Embodiment

DERIVATIVE_WINDOW_S = 0.15
"""s: the Savitzky-Golay window of the CoM acceleration (the feasibility stage's own)."""


@dataclass(frozen=True)
class BalanceOptions:
    """Settings of :func:`balance_offsets` (units: m, s).

    Attributes:
        margin: the support polygon shrunk by this much before the ZMP is projected into it.
        inside_weight: w_t of frames whose ZMP is already inside (keep it there: Δ − kΔ̈ ≈ 0).
        smoothness: α, the weight of the squared root velocity of the offset ((m/s)²) against the ZMP error (m²).
        size: β, the weight of the offset itself (m²): large offsets drag the feet and break contacts, so the
            default asks for a moderate shift (β = 1: on G1 this halved to thirded the residual of walks; β = 10⁻³
            shifted by up to 37 cm and made mocap walks worse).
    """

    margin: float = 0.01
    inside_weight: float = 0.05
    smoothness: float = 1e-2
    size: float = 1.0


def com_trajectory(qpos: np.ndarray, emb: Embodiment) -> np.ndarray:
    """[T, 3] whole-body centre of mass (m, world) per frame of ``qpos`` [T, 7 + d]."""
    m, d = emb.model, mujoco.MjData(emb.model)
    out = np.empty((len(qpos), 3))
    for t, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        out[t] = d.subtree_com[emb.root_body]
    return out


def zmp(com: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Cart-table ZMP [T, 2] and the gain k [T] = c_z / (g + c̈_z) of a CoM trajectory [T, 3] at ``fps``."""
    T = len(com)
    win = round(DERIVATIVE_WINDOW_S * fps) | 1
    if T < 5 or win < 5:
        acc = np.zeros_like(com)
    else:
        win = min(win, T - (1 - T % 2))
        acc = savgol_filter(com, win, 3, deriv=2, delta=1.0 / fps, axis=0, mode="interp")
    return cart_table_zmp(com, acc)


def balance_offsets(qpos: np.ndarray, soles: np.ndarray, sole_foot: np.ndarray, contacts: np.ndarray, fps: float,
                    emb: Embodiment, options: BalanceOptions | None = None) -> tuple[np.ndarray, dict]:
    """The horizontal root offset Δ [T, 2] (m) of the module docstring.

    Args:
        qpos: [T, 7 + d] the motion.
        soles: [T, P, 3] sole points (world, m) of the motion; ``sole_foot`` [P] the foot (0 left, 1 right) of each.
        contacts: bool [T, 2] feet in contact.
        fps: frame rate.

    Returns:
        ``(Δ, report)``: report has ``zmp_outside_frames`` before, ``zmp_error_p95_m`` before and (linearised) after.
    """
    opt = options or BalanceOptions()
    if not (opt.margin >= 0 and opt.inside_weight > 0 and opt.smoothness >= 0 and opt.size > 0):
        raise MotionError(f"balance options out of range: {opt}", field="balance",
                          fix="margin ≥ 0, inside_weight > 0, smoothness ≥ 0, size > 0")
    T = len(qpos)
    p, k = zmp(com_trajectory(qpos, emb), fps)
    err = np.zeros((T, 2))
    for t in np.flatnonzero(contacts.any(1)):
        pts = soles[t, contacts[t][sole_foot], :2]
        if len(pts):
            err[t] = project_to_polygon(p[t], pts, margin=opt.margin) - p[t]
    outside = np.linalg.norm(err, axis=1) > 1e-9
    if not outside.any() or T < 3:
        return np.zeros((T, 2)), {"zmp_outside_frames": 0, "zmp_error_p95_m": 0.0, "zmp_error_p95_after_m": 0.0}
    dt = 1.0 / fps
    second = sparse.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(T, T), format="lil") / dt ** 2
    second[0, :], second[-1, :] = 0.0, 0.0  # no curvature term at the ends
    A = (sparse.eye(T) - sparse.diags(k) @ second.tocsr()).tocsr()
    w = sparse.diags(np.where(outside, 1.0, opt.inside_weight))
    first = sparse.diags([-1.0, 1.0], [0, 1], shape=(T - 1, T)) / dt
    N = (A.T @ w @ A + opt.smoothness * (first.T @ first) + opt.size * sparse.eye(T)).tocsc()
    delta = np.stack([spsolve(N, A.T @ (w @ err[:, i])) for i in range(2)], axis=1)
    after = err - np.stack([A @ delta[:, i] for i in range(2)], axis=1)
    e_before, e_after = np.linalg.norm(err, axis=1), np.linalg.norm(np.where(outside[:, None], after, 0), axis=1)
    return delta, {"zmp_outside_frames": int(outside.sum()),
                   "zmp_error_p95_m": float(np.percentile(e_before, 95)),
                   "zmp_error_p95_after_m": float(np.percentile(e_after, 95))}
