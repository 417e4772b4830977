"""Compiled (numba) kinematics for inference: keypoint FK and the per-frame Gauss-Newton step.

The torch :class:`~br_sdk.kinematics.KeypointFK` is differentiable and serves training; a decoder's inference
spends most of its time in small tensor operations around it (the learned passes' FK, the keyframe stage's
Jacobian and 35×35 solves), whose cost is dispatch, not arithmetic. Here the same constants (read from a
``KeypointFK``, so both follow one tree) drive loops compiled by numba, in float64:

- :func:`keypoints` — the 18 keypoints [B, 18, 3] of B frames, the frames innermost so that the compiler
  vectorises them (:class:`CompiledFK` wraps it for torch callers);
- :func:`jacobian` — the keypoints and their analytic Jacobian [B, 18, 3, 6 + d], one frame at a time;
- :func:`gauss_newton` — :mod:`br_sdk.polish`'s step, one frame at a time (Jᵀ W J + posture + Marquardt,
  accumulated over each keypoint's non-zero columns only; an envelope Cholesky; joints pushed through a limit held
  there and the step solved again; a frame that does not improve keeps its start).

Functions compile on first use and are cached on disk (``cache=True``: next to this file, or in numba's user cache
directory where the package folder is read-only), so only a fresh install pays the compilation (~30 s).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba as nb
import numpy as np
import torch

from br_sdk.kinematics import KeypointFK

if TYPE_CHECKING:
    from br_sdk.polish import Weights


@dataclass(frozen=True)
class Tree:
    """A :class:`KeypointFK`'s constants as float64/int64 numpy arrays (node 0 = root frame; arrays over nodes
    1..N-1 are indexed n − 1; ``parent`` is global)."""

    parent: np.ndarray  # [N-1] int64, parent node of node n
    node_dof: np.ndarray  # [N-1] int64, the DoF index of node n
    ref: np.ndarray  # [N-1]
    hinge: np.ndarray  # [N-1] 1.0 hinge, 0.0 slide
    A0: np.ndarray  # [N-1, 3, 3]
    A1: np.ndarray
    A2: np.ndarray
    Ct: np.ndarray  # [N-1, 3]
    Ca: np.ndarray  # [N-1, 3]
    axis: np.ndarray  # [N-1, 3] joint axis in its node frame
    kp_node: np.ndarray  # [18] int64
    kp_off: np.ndarray  # [18, 3]
    dof_node: np.ndarray  # [d] int64
    cols: np.ndarray  # [18, m] int64: each keypoint's Jacobian columns that can be non-zero (0..5 root, 6 + DoF),
    ncols: np.ndarray  # [18] int64    sorted, padded; the first ncols[k] are used
    perm: np.ndarray  # [6 + d] int64: the unknowns in elimination order (DoF in post-order, then the root)
    first: np.ndarray  # [6 + d] int64: first non-zero column of each row of the permuted normal matrix

    @classmethod
    def of(cls, fk: KeypointFK) -> Tree:
        cached = getattr(fk, "_compiled_tree", None)
        if cached is not None:
            return cached

        def a(name: str, dtype: type = np.float64) -> np.ndarray:
            return np.ascontiguousarray(getattr(fk, name).detach().cpu().numpy().astype(dtype))

        first = [0] + [lo for lo, _ in fk._levels]
        parent = np.empty(len(a("_ref")), np.int64)
        for level, (lo, hi) in enumerate(fk._levels):
            parent[lo - 1:hi - 1] = a("_parent", np.int64)[lo - 1:hi - 1] + first[level]
        moves = fk._moves[..., 0].cpu().numpy() > 0  # [18, d]
        lists = [list(range(6)) + [6 + j for j in np.flatnonzero(m)] for m in moves]
        cols = np.zeros((len(lists), max(map(len, lists))), np.int64)
        for k, c in enumerate(lists):
            cols[k, :len(c)] = c
        perm, first = _elimination_order(parent, a("_node_dof", np.int64))
        tree = cls(parent, a("_node_dof", np.int64), a("_ref"), a("_hinge"), a("_A0"), a("_A1"), a("_A2"),
                   a("_Ct"), a("_Ca"), a("_axis"), a("_keypoints_nodes", np.int64), a("_keypoints_offsets"),
                   a("_dof_node", np.int64), cols, np.array([len(c) for c in lists], np.int64), perm, first)
        fk._compiled_tree = tree
        return tree

    def args(self) -> tuple:
        return (self.parent, self.node_dof, self.ref, self.hinge, self.A0, self.A1, self.A2, self.Ct, self.Ca,
                self.axis, self.kp_node, self.kp_off)


def _elimination_order(parent: np.ndarray, node_dof: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An order of the Gauss-Newton unknowns whose Cholesky factor has no fill outside its envelope.

    Two DoF share a keypoint (a non-zero in Jᵀ W J) only when one is an ancestor of the other in the joint tree.
    In a post-order of the tree every joint's descendants come right before it, so row i of the factor is non-zero
    exactly from its first descendant to i; the root's six unknowns, coupled with everything, come last (dense
    rows). For G1 that is ~1.1k multiply-adds per factorisation instead of ~7.1k.

    Returns:
        (perm [6 + d]: unknown index (0..5 root, 6 + DoF) at each position, first [6 + d]: the envelope's first
        column per position).
    """
    children: dict[int, list[int]] = {}
    for n, p in enumerate(parent, start=1):
        children.setdefault(int(p), []).append(n)
    order: list[int] = []  # nodes ≥ 1 in post-order
    span: dict[int, int] = {}  # node → position of its first descendant in `order`
    stack = [(0, False)]
    while stack:
        node, done = stack.pop()
        if done:
            if node:
                span[node] = min([span[c] for c in children.get(node, [])] + [len(order)])
                order.append(node)
            continue
        stack.append((node, True))
        stack.extend((c, False) for c in reversed(children.get(node, [])))
    perm = [6 + int(node_dof[n - 1]) for n in order] + list(range(6))
    first = [span[n] for n in order] + [0] * 6
    return np.array(perm, np.int64), np.array(first, np.int64)


# --------------------------------------------------------------------------------------------- kernels
@nb.njit(cache=True, error_model="numpy")
def _node_poses(q, parent, node_dof, ref, hinge, A0, A1, A2, Ct, Ca, R, t):  # pragma: no cover - compiled
    """Every node's pose in the root frame into R [N, 3, 3], t [N, 3] (parents come before children): node n's
    R_n = R_p (A0 + s A1 + c1 A2) (a hinge: s = sin θ, c1 = 1 − cos θ) and t_n = t_p + R_p (Ct + sl Ca) (a slide: sl
    = its travel)."""
    for i in range(3):
        for j in range(3):
            R[0, i, j] = 1.0 if i == j else 0.0
        t[0, i] = 0.0
    for n in range(1, len(parent) + 1):
        m = n - 1
        th = q[node_dof[m]] - ref[m]
        p = parent[m]
        if hinge[m] > 0.5:
            s, c1 = np.sin(th), 1.0 - np.cos(th)
            sl = 0.0
        else:
            s, c1 = 0.0, 0.0
            sl = th
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += R[p, i, k] * (A0[m, k, j] + s * A1[m, k, j] + c1 * A2[m, k, j])
                R[n, i, j] = acc
            acc = t[p, i]
            for k in range(3):
                acc += R[p, i, k] * (Ct[m, k] + Ca[m, k] * sl)
            t[n, i] = acc


@nb.njit(cache=True, error_model="numpy")
def _points(pos, rot, R, t, kp_node, kp_off, x):  # pragma: no cover - compiled
    """World keypoints x [18, 3] from the node poses and the root pose (pos [3], rot [3, 3])."""
    for k in range(len(kp_node)):
        n = kp_node[k]
        a0 = t[n, 0] + R[n, 0, 0] * kp_off[k, 0] + R[n, 0, 1] * kp_off[k, 1] + R[n, 0, 2] * kp_off[k, 2]
        a1 = t[n, 1] + R[n, 1, 0] * kp_off[k, 0] + R[n, 1, 1] * kp_off[k, 1] + R[n, 1, 2] * kp_off[k, 2]
        a2 = t[n, 2] + R[n, 2, 0] * kp_off[k, 0] + R[n, 2, 1] * kp_off[k, 1] + R[n, 2, 2] * kp_off[k, 2]
        for i in range(3):
            x[k, i] = pos[i] + rot[i, 0] * a0 + rot[i, 1] * a1 + rot[i, 2] * a2


@nb.njit(cache=True, error_model="numpy")
def _cost(x, y, w):  # pragma: no cover - compiled
    c = 0.0
    for k in range(x.shape[0]):
        c += w[k] * ((y[k, 0] - x[k, 0]) ** 2 + (y[k, 1] - x[k, 1]) ** 2 + (y[k, 2] - x[k, 2]) ** 2)
    return c


@nb.njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract"})
def _solve_spd(A, g, out, L, z, perm, first):  # pragma: no cover - compiled
    """out = A⁻¹ g for a symmetric positive-definite A [n, n]: envelope Cholesky of A permuted by ``perm`` (row i
    of the factor is non-zero from column ``first[i]`` only; :meth:`Tree.of` picks an order without fill outside
    it), into the scratch L [n, n] and z [n]; LU on A where a pivot is not positive."""
    n = len(g)
    for i in range(n):
        pi, fi = perm[i], first[i]
        for j in range(fi, i + 1):
            s = A[pi, perm[j]]
            for k in range(max(fi, first[j]), j):
                s -= L[i, k] * L[j, k]
            if j < i:
                L[i, j] = s / L[j, j]
            elif s <= 0.0:
                out[:] = np.linalg.solve(A, g)
                return
            else:
                L[i, i] = np.sqrt(s)
    for i in range(n):  # L z = P g
        s = g[perm[i]]
        for k in range(first[i], i):
            s -= L[i, k] * z[k]
        z[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ x = z, out = Pᵀ x
        s = z[i]
        for k in range(i + 1, n):
            if first[k] <= i:
                s -= L[k, i] * z[k]
        z[i] = s / L[i, i]
        out[perm[i]] = z[i]


@nb.njit(cache=True, error_model="numpy")
def _rotate(w, r, E, old):  # pragma: no cover - compiled
    """r ← exp([w]×) r for a rotation vector w [3] (Rodrigues) and r [3, 3]; E, old: [3, 3] scratch."""
    th = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if th < 1e-12:
        return
    kx, ky, kz = w[0] / th, w[1] / th, w[2] / th
    s, c1 = np.sin(th), 1.0 - np.cos(th)
    E[0, 0] = 1.0 - c1 * (ky * ky + kz * kz)
    E[1, 1] = 1.0 - c1 * (kx * kx + kz * kz)
    E[2, 2] = 1.0 - c1 * (kx * kx + ky * ky)
    E[0, 1] = -s * kz + c1 * kx * ky
    E[1, 0] = s * kz + c1 * kx * ky
    E[0, 2] = s * ky + c1 * kx * kz
    E[2, 0] = -s * ky + c1 * kx * kz
    E[1, 2] = -s * kx + c1 * ky * kz
    E[2, 1] = s * kx + c1 * ky * kz
    old[:] = r
    for i in range(3):
        for j in range(3):
            r[i, j] = E[i, 0] * old[0, j] + E[i, 1] * old[1, j] + E[i, 2] * old[2, j]


@nb.njit(cache=True, error_model="numpy")
def _keypoints(pos, rot, S, C1, SL, parent, A0, A1, A2, Ct, Ca, kp_node, kp_off):  # pragma: no cover - compiled
    """Keypoints [B, 18, 3] of B frames, the frames innermost (vectorised): node poses R [N, 3, 3, B], t [N, 3, B]
    from each node's sin θ, 1 − cos θ and slide travel S, C1, SL [N − 1, B] (numpy computes those vectorised too)."""
    M, B = S.shape
    R = np.empty((M + 1, 3, 3, B))
    t = np.empty((M + 1, 3, B))
    for i in range(3):
        for j in range(3):
            R[0, i, j, :] = 1.0 if i == j else 0.0
        t[0, i, :] = 0.0
    for n in range(1, M + 1):
        m, p = n - 1, parent[n - 1]
        for i in range(3):
            for j in range(3):
                a0, a1, a2 = A0[m, 0, j], A0[m, 1, j], A0[m, 2, j]
                b0, b1, b2 = A1[m, 0, j], A1[m, 1, j], A1[m, 2, j]
                c0, c1, c2 = A2[m, 0, j], A2[m, 1, j], A2[m, 2, j]
                for b in range(B):
                    s, c = S[m, b], C1[m, b]
                    R[n, i, j, b] = (R[p, i, 0, b] * (a0 + s * b0 + c * c0) + R[p, i, 1, b] * (a1 + s * b1 + c * c1)
                                     + R[p, i, 2, b] * (a2 + s * b2 + c * c2))
            u0, u1, u2, v0, v1, v2 = Ct[m, 0], Ct[m, 1], Ct[m, 2], Ca[m, 0], Ca[m, 1], Ca[m, 2]
            for b in range(B):
                sl = SL[m, b]
                t[n, i, b] = (t[p, i, b] + R[p, i, 0, b] * (u0 + v0 * sl) + R[p, i, 1, b] * (u1 + v1 * sl)
                              + R[p, i, 2, b] * (u2 + v2 * sl))
    out = np.empty((B, len(kp_node), 3))
    loc = np.empty((3, B))
    for k in range(len(kp_node)):
        nd = kp_node[k]
        o0, o1, o2 = kp_off[k, 0], kp_off[k, 1], kp_off[k, 2]
        for i in range(3):
            for b in range(B):
                loc[i, b] = t[nd, i, b] + R[nd, i, 0, b] * o0 + R[nd, i, 1, b] * o1 + R[nd, i, 2, b] * o2
        for b in range(B):
            for i in range(3):
                out[b, k, i] = (pos[b, i] + rot[b, i, 0] * loc[0, b] + rot[b, i, 1] * loc[1, b]
                                + rot[b, i, 2] * loc[2, b])
    return out


@nb.njit(cache=True, error_model="numpy")
def _axes(p, r, R, t, axis, dof_node, ax, pv):  # pragma: no cover - compiled
    """Each DoF's world axis ax [d, 3] and pivot pv [d, 3] (root pose p [3], r [3, 3]; node poses R, t)."""
    for j in range(len(dof_node)):
        m = dof_node[j]
        a0 = R[m, 0, 0] * axis[m - 1, 0] + R[m, 0, 1] * axis[m - 1, 1] + R[m, 0, 2] * axis[m - 1, 2]
        a1 = R[m, 1, 0] * axis[m - 1, 0] + R[m, 1, 1] * axis[m - 1, 1] + R[m, 1, 2] * axis[m - 1, 2]
        a2 = R[m, 2, 0] * axis[m - 1, 0] + R[m, 2, 1] * axis[m - 1, 1] + R[m, 2, 2] * axis[m - 1, 2]
        for i in range(3):
            ax[j, i] = r[i, 0] * a0 + r[i, 1] * a1 + r[i, 2] * a2
            pv[j, i] = p[i] + r[i, 0] * t[m, 0] + r[i, 1] * t[m, 1] + r[i, 2] * t[m, 2]


@nb.njit(cache=True, error_model="numpy")
def _columns(k, x, p, ax, pv, hinge, dof_node, cols, mk, Jc):  # pragma: no cover - compiled
    """Keypoint k's Jacobian columns cols[k, :mk] into Jc [3, mk]: root translation (identity), root rotation
    (a small world rotation ω: e_c × (x − p)), a hinge's a × (x − pivot), a slide's a."""
    r0, r1, r2 = x[k, 0] - p[0], x[k, 1] - p[1], x[k, 2] - p[2]
    for a in range(mk):
        c = cols[k, a]
        if c < 3:
            Jc[0, a], Jc[1, a], Jc[2, a] = 0.0, 0.0, 0.0
            Jc[c, a] = 1.0
        elif c == 3:
            Jc[0, a], Jc[1, a], Jc[2, a] = 0.0, -r2, r1
        elif c == 4:
            Jc[0, a], Jc[1, a], Jc[2, a] = r2, 0.0, -r0
        elif c == 5:
            Jc[0, a], Jc[1, a], Jc[2, a] = -r1, r0, 0.0
        else:
            j = c - 6
            a0, a1, a2 = ax[j, 0], ax[j, 1], ax[j, 2]
            if hinge[dof_node[j] - 1] > 0.5:
                e0, e1, e2 = x[k, 0] - pv[j, 0], x[k, 1] - pv[j, 1], x[k, 2] - pv[j, 2]
                Jc[0, a], Jc[1, a], Jc[2, a] = a1 * e2 - a2 * e1, a2 * e0 - a0 * e2, a0 * e1 - a1 * e0
            else:
                Jc[0, a], Jc[1, a], Jc[2, a] = a0, a1, a2


@nb.njit(cache=True, error_model="numpy")
def _jacobian(pos, rot, q, parent, node_dof, ref, hinge, A0, A1, A2, Ct, Ca, axis, kp_node, kp_off, dof_node, cols,
              ncols):  # pragma: no cover - compiled
    B, d = q.shape
    K = len(kp_node)
    N = len(parent) + 1
    xs = np.empty((B, K, 3))
    J = np.zeros((B, K, 3, 6 + d))
    R = np.empty((N, 3, 3))
    t = np.empty((N, 3))
    ax = np.empty((d, 3))
    pv = np.empty((d, 3))
    Jc = np.empty((3, cols.shape[1]))
    for b in range(B):
        _node_poses(q[b], parent, node_dof, ref, hinge, A0, A1, A2, Ct, Ca, R, t)
        _points(pos[b], rot[b], R, t, kp_node, kp_off, xs[b])
        _axes(pos[b], rot[b], R, t, axis, dof_node, ax, pv)
        for k in range(K):
            _columns(k, xs[b], pos[b], ax, pv, hinge, dof_node, cols, ncols[k], Jc)
            for a in range(ncols[k]):
                for i in range(3):
                    J[b, k, i, cols[k, a]] = Jc[i, a]
    return xs, J


@nb.njit(cache=True, error_model="numpy")
def _gauss_newton(pos, rot, q, y, w, posture, q_nom, lo, hi, free, iters, marquardt, eps, parent, node_dof, ref,
                  hinge, A0, A1, A2, Ct, Ca, axis, kp_node, kp_off, dof_node, cols, ncols, perm, first
                  ):  # pragma: no cover - compiled
    B, d = q.shape
    K = len(kp_node)
    N = len(parent) + 1
    n = 6 + d
    p_out, r_out, q_out = pos.copy(), rot.copy(), q.copy()
    kept = np.zeros(B, np.bool_)
    R = np.empty((N, 3, 3))  # scratch, allocated once (a malloc per frame costs as much as the frame's work)
    t = np.empty((N, 3))
    x = np.empty((K, 3))
    ax = np.empty((d, 3))  # world joint axes
    pv = np.empty((d, 3))  # world joint pivots
    Jc = np.empty((3, cols.shape[1]))  # one keypoint's non-zero Jacobian columns
    A = np.empty((n, n))
    g = np.empty(n)
    step = np.empty(n)
    L = np.empty((n, n))
    z = np.empty(n)
    E = np.empty((3, 3))
    old = np.empty((3, 3))
    for b in range(B):
        p, r, qq = p_out[b], r_out[b], q_out[b]
        start = 0.0
        for it in range(iters):
            _node_poses(qq, parent, node_dof, ref, hinge, A0, A1, A2, Ct, Ca, R, t)
            _points(p, r, R, t, kp_node, kp_off, x)
            if it == 0:
                start = _cost(x, y[b], w)
            _axes(p, r, R, t, axis, dof_node, ax, pv)
            A[:] = 0.0
            g[:] = 0.0
            for k in range(K):  # A += w_k J_kᵀ J_k, g += w_k J_kᵀ (y_k − x_k) over keypoint k's non-zero columns
                mk = ncols[k]
                _columns(k, x, p, ax, pv, hinge, dof_node, cols, mk, Jc)
                wk = w[k]
                d0, d1, d2 = y[b, k, 0] - x[k, 0], y[b, k, 1] - x[k, 1], y[b, k, 2] - x[k, 2]
                g[0] += wk * d0  # the root translation's columns are the identity: rows 0-2 need no products
                g[1] += wk * d1
                g[2] += wk * d2
                for c3 in range(3):
                    for e in range(c3, mk):
                        A[c3, cols[k, e]] += wk * Jc[c3, e]
                for a in range(3, mk):
                    ca = cols[k, a]
                    u0, u1, u2 = wk * Jc[0, a], wk * Jc[1, a], wk * Jc[2, a]
                    g[ca] += u0 * d0 + u1 * d1 + u2 * d2
                    for e in range(a, mk):
                        A[ca, cols[k, e]] += u0 * Jc[0, e] + u1 * Jc[1, e] + u2 * Jc[2, e]
            for i in range(n):  # cols are sorted, so only A[i, c ≥ i] was filled
                for c in range(i + 1, n):
                    A[c, i] = A[i, c]
            for i in range(n):
                A[i, i] += (posture if i >= 6 else 0.0) + marquardt * A[i, i] + eps
            for j in range(d):
                g[6 + j] += posture * (q_nom[j] - qq[j])
            for i in range(n):  # fixed unknowns: identity rows and columns, zero right-hand side
                if free[i] == 0:
                    for c in range(n):
                        A[i, c] = 0.0
                        A[c, i] = 0.0
                    A[i, i] = 1.0
                    g[i] = 0.0
            _solve_spd(A, g, step, L, z, perm, first)
            held = False  # joints the step would push through a limit are held there and the step solved again
            for j in range(d):
                v = qq[j] + step[6 + j]
                if (v < lo[j] and step[6 + j] < 0) or (v > hi[j] and step[6 + j] > 0):
                    held = True
                    for c in range(n):
                        A[6 + j, c] = 0.0
                        A[c, 6 + j] = 0.0
                    A[6 + j, 6 + j] = 1.0
                    g[6 + j] = 0.0
            if held:
                _solve_spd(A, g, step, L, z, perm, first)
            for i in range(3):
                p[i] += step[i]
            _rotate(step[3:6], r, E, old)
            for j in range(d):
                qq[j] = min(max(qq[j] + step[6 + j], lo[j]), hi[j])
        _node_poses(qq, parent, node_dof, ref, hinge, A0, A1, A2, Ct, Ca, R, t)
        _points(p, r, R, t, kp_node, kp_off, x)
        if iters > 0 and _cost(x, y[b], w) >= start:
            kept[b] = True
            p[:] = pos[b]
            r[:] = rot[b]
            qq[:] = q[b]
    return p_out, r_out, q_out, kept


# ------------------------------------------------------------------------------------------------ API
def _f64(a: np.ndarray, shape_tail: tuple[int, ...]) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(-1, *shape_tail))


def keypoints(fk: KeypointFK, root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The 18 keypoints float64 [B, 18, 3] (m, world) of B frames: root_pos [B, 3] m, root_rot [B, 3, 3],
    q [B, d] rad / m."""
    tree = Tree.of(fk)
    th = np.ascontiguousarray((_f64(q, (len(tree.dof_node),))[:, tree.node_dof] - tree.ref).T)  # [N − 1, B]
    hinge = (tree.hinge > 0.5)[:, None]
    S, C1, SL = np.where(hinge, np.sin(th), 0.0), np.where(hinge, 1.0 - np.cos(th), 0.0), np.where(hinge, 0.0, th)
    return _keypoints(_f64(root_pos, (3,)), _f64(root_rot, (3, 3)), S, C1, SL, tree.parent, tree.A0, tree.A1,
                      tree.A2, tree.Ct, tree.Ca, tree.kp_node, tree.kp_off)


def jacobian(fk: KeypointFK, root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints x [B, 18, 3] (m) and their Jacobian J [B, 18, 3, 6 + d], float64, of B frames (root_pos [B, 3],
    root_rot [B, 3, 3], q [B, d]). Columns: root translation (world), root rotation (a small world-frame rotation ω
    about the root origin, ``R ← exp([ω]×) R``), then the d DoF."""
    tree = Tree.of(fk)
    return _jacobian(_f64(root_pos, (3,)), _f64(root_rot, (3, 3)), _f64(q, (len(tree.dof_node),)), *tree.args(),
                     tree.dof_node, tree.cols, tree.ncols)


def gauss_newton(fk: KeypointFK, root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray, y: np.ndarray,
                 iters: int, weights: Weights, free: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``iters`` Gauss-Newton steps per frame (:mod:`br_sdk.polish`'s equations), float64.

    Args:
        root_pos: [B, 3] m, root_rot: [B, 3, 3], q: [B, d]: the start; y: [B, 18, 3] targets (m).
        weights: :class:`br_sdk.polish.Weights` (keypoint weights, posture, joint bounds, damping).
        free: bool [6 + d] the unknowns solved for (default all).

    Returns:
        (root_pos [B, 3], root_rot [B, 3, 3], q [B, d], kept [B] bool: the frames that kept their start).
    """
    tree = Tree.of(fk)
    d = len(tree.dof_node)
    f = np.ones(6 + d, np.uint8) if free is None else np.asarray(free, np.uint8)
    w = weights
    return _gauss_newton(_f64(root_pos, (3,)), _f64(root_rot, (3, 3)), _f64(q, (d,)), _f64(y, (18, 3)),
                         w.w, w.posture, w.q_nom, w.lo, w.hi, f, int(iters), w.marquardt, w.eps, *tree.args(),
                         tree.dof_node, tree.cols, tree.ncols, tree.perm, tree.first)


class CompiledFK:
    """A :class:`KeypointFK` with the compiled :func:`keypoints`, for inference: called like the torch module
    (``(root_pos [..., 3], root_rot [..., 3, 3], q [..., d]) → float32 [..., 18, 3]``), no gradients."""

    def __init__(self, fk: KeypointFK) -> None:
        self.fk = fk

    def __call__(self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        x = keypoints(self.fk, root_pos.detach().numpy(), root_rot.detach().numpy(), q.detach().numpy())
        return torch.from_numpy(x).float().reshape(*q.shape[:-1], -1, 3)
