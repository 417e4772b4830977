"""Compiled (numba) kinematics for inference: keypoint FK and the Gauss-Newton step.

The torch :class:`~br_sdk.robots.kinematics.KeypointFK` is differentiable and serves training; a decoder's inference
spends most of its time in small tensor operations around it (the learned passes' FK, the keyframe stage's
Jacobian and 35×35 solves), whose cost is dispatch, not arithmetic. Here the same constants (read from a
``KeypointFK``, so both follow one tree) drive loops compiled by numba, in float64, with the frames as the
innermost loop wherever the work is the same for every frame, so that the compiler vectorises across frames:

- :func:`keypoints` — the 18 keypoints [B, 18, 3] of B frames (:class:`CompiledFK` wraps it for torch callers);
- :func:`gauss_newton` — the polish step's equations (:mod:`br_sdk.retargeting.polish`: Jᵀ W J + posture +
  Marquardt, accumulated over each keypoint's non-zero columns only; an envelope Cholesky; joints pushed through a
  limit held there and those frames solved again; a frame that does not improve keeps its start);
- :func:`jacobian` — the keypoints and their analytic Jacobian [B, 18, 3, 6 + d] from the same code as the step's
  (for tests and benchmarks).

Functions compile on first use and are cached on disk (``cache=True``: next to this file, or in numba's user cache
directory where the package folder is read-only), so only a fresh install pays the compilation (~30 s).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numba as nb
import numpy as np
import torch

from br_sdk.robots.kinematics import KeypointFK

if TYPE_CHECKING:
    from br_sdk.solve.weights import Weights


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
        node_dof = a("_node_dof", np.int64)
        perm, first = _elimination_order(parent, node_dof)
        tree = cls(parent, node_dof, a("_ref"), a("_hinge"), a("_A0"), a("_A1"), a("_A2"),
                   a("_Ct"), a("_Ca"), a("_axis"), a("_keypoints_nodes", np.int64), a("_keypoints_offsets"),
                   a("_dof_node", np.int64), cols, np.array([len(c) for c in lists], np.int64), perm, first)
        fk._compiled_tree = tree
        return tree

    def with_points(self, nodes: np.ndarray, offsets: np.ndarray, moving: np.ndarray) -> Tree:
        """The same tree solving for other points fixed to its nodes (e.g. a foot's sole contact points) instead of
        the 18 keypoints: ``nodes`` [K] (a :class:`KeypointFK` point set's ``_<name>_nodes``), ``offsets`` [K, 3] m
        in those nodes' frames, ``moving`` bool [K, d] (the DoF that move each point)."""
        lists = [list(range(6)) + [6 + j for j in np.flatnonzero(m)] for m in np.asarray(moving, bool)]
        cols = np.zeros((len(lists), max(map(len, lists))), np.int64)
        for k, c in enumerate(lists):
            cols[k, :len(c)] = c
        return replace(self, kp_node=np.ascontiguousarray(nodes, np.int64),
                       kp_off=np.ascontiguousarray(offsets, np.float64), cols=cols,
                       ncols=np.array([len(c) for c in lists], np.int64))

    def chain(self) -> tuple[Tree, np.ndarray]:
        """The tree cut down to the joints that move its points: the nodes on the paths from the root to the points'
        nodes (for a foot's contact points, that leg's chain), renumbered in the same order, and their DoF numbered
        0..c-1 in the order of this tree's DoF.

        A solve on the cut tree with ``q[:, dofs]`` [B, c] is this tree's solve with every other joint fixed
        (:func:`gauss_newton` with those joints not ``free``): the same equations, c instead of d joint unknowns and
        c instead of N − 1 node poses.

        Returns:
            (the cut tree, dofs int64 [c]: this tree's DoF index of each of its DoF, increasing).
        """
        keep: set[int] = set()
        for node in self.kp_node:
            n = int(node)
            while n > 0 and n not in keep:
                keep.add(n)
                n = int(self.parent[n - 1])
        nodes = np.array(sorted(keep), np.int64)  # a parent's index is below its children's: the order is kept
        new = np.zeros(len(self.parent) + 1, np.int64)
        new[nodes] = np.arange(1, len(nodes) + 1)
        m = nodes - 1
        dofs = np.sort(self.node_dof[m])
        local = np.full(len(self.dof_node), -1, np.int64)
        local[dofs] = np.arange(len(dofs))
        node_dof = local[self.node_dof[m]]
        parent = new[self.parent[m]]
        cols = self.cols.copy()
        for k, nc in enumerate(self.ncols):
            c = cols[k, :nc]
            if (local[c[c >= 6] - 6] < 0).any():
                raise ValueError("a point's Jacobian columns name a DoF outside its chain")
            cols[k, :nc] = np.where(c < 6, c, 6 + local[np.maximum(c - 6, 0)])
        perm, first = _elimination_order(parent, node_dof)
        cut = Tree(parent, node_dof, self.ref[m].copy(), self.hinge[m].copy(), self.A0[m].copy(), self.A1[m].copy(),
                   self.A2[m].copy(), self.Ct[m].copy(), self.Ca[m].copy(), self.axis[m].copy(),
                   new[self.kp_node], self.kp_off.copy(), new[self.dof_node[dofs]], cols, self.ncols.copy(), perm,
                   first)
        return cut, dofs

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
def _chol_frames(A, g, out, L, s, perm, first, idx):  # pragma: no cover - compiled
    """out[:, b] = A[:, :, b]⁻¹ g[:, b] for the frames b in idx: envelope Cholesky with the frames innermost.
    A, L [n, n, B]; g, out [n, B]; s [B] scratch. A frame whose pivot is not positive is solved by LU instead."""
    n = A.shape[0]
    m = len(idx)
    bad = np.zeros(A.shape[2], np.bool_)
    for i in range(n):
        pi, fi = perm[i], first[i]
        for j in range(fi, i + 1):
            pj, fj = perm[j], max(fi, first[j])
            for u in range(m):
                s[u] = A[pi, pj, idx[u]]
            for k in range(fj, j):
                for u in range(m):
                    s[u] -= L[i, k, u] * L[j, k, u]
            if j < i:
                for u in range(m):
                    L[i, j, u] = s[u] / L[j, j, u]
            else:
                for u in range(m):
                    if s[u] <= 0.0:
                        bad[idx[u]] = True
                        s[u] = 1.0
                    L[i, i, u] = np.sqrt(s[u])
    z = np.empty((n, m))
    for i in range(n):
        for u in range(m):
            s[u] = g[perm[i], idx[u]]
        for k in range(first[i], i):
            for u in range(m):
                s[u] -= L[i, k, u] * z[k, u]
        for u in range(m):
            z[i, u] = s[u] / L[i, i, u]
    for i in range(n - 1, -1, -1):
        for u in range(m):
            s[u] = z[i, u]
        for k in range(i + 1, n):
            if first[k] <= i:
                for u in range(m):
                    s[u] -= L[k, i, u] * z[k, u]
        for u in range(m):
            z[i, u] = s[u] / L[i, i, u]
            out[perm[i], idx[u]] = z[i, u]
    for u in range(m):
        b = idx[u]
        if bad[b]:
            out[:, b] = np.linalg.solve(np.ascontiguousarray(A[:, :, b]), np.ascontiguousarray(g[:, b]))


@nb.njit(cache=True, error_model="numpy")
def _poses_frames(Q, node_dof, ref, hinge, parent, A0, A1, A2, Ct, Ca, R, t):  # pragma: no cover - compiled
    """Every node's pose in the root frame for B frames, the frames innermost (vectorised): Q [d, B] → R [N, 3, 3, B],
    t [N, 3, B] (parents come before children): R_n = R_p (A0 + s A1 + c1 A2) for a hinge (s = sin θ, c1 = 1 − cos θ),
    t_n = t_p + R_p (Ct + sl Ca) (sl = a slide's travel)."""
    M = len(parent)
    B = Q.shape[1]
    for i in range(3):
        for j in range(3):
            R[0, i, j, :] = 1.0 if i == j else 0.0
        t[0, i, :] = 0.0
    S = np.empty(B)
    C = np.empty(B)
    SL = np.empty(B)
    for n in range(1, M + 1):
        m, p = n - 1, parent[n - 1]
        if hinge[m] > 0.5:
            for b in range(B):
                th = Q[node_dof[m], b] - ref[m]
                S[b] = np.sin(th)
                C[b] = 1.0 - np.cos(th)
                SL[b] = 0.0
        else:
            for b in range(B):
                S[b] = 0.0
                C[b] = 0.0
                SL[b] = Q[node_dof[m], b] - ref[m]
        for i in range(3):
            for j in range(3):
                a0, a1, a2 = A0[m, 0, j], A0[m, 1, j], A0[m, 2, j]
                b0, b1, b2 = A1[m, 0, j], A1[m, 1, j], A1[m, 2, j]
                c0, c1, c2 = A2[m, 0, j], A2[m, 1, j], A2[m, 2, j]
                for b in range(B):
                    s, c = S[b], C[b]
                    R[n, i, j, b] = (R[p, i, 0, b] * (a0 + s * b0 + c * c0) + R[p, i, 1, b] * (a1 + s * b1 + c * c1)
                                     + R[p, i, 2, b] * (a2 + s * b2 + c * c2))
            u0, u1, u2, v0, v1, v2 = Ct[m, 0], Ct[m, 1], Ct[m, 2], Ca[m, 0], Ca[m, 1], Ca[m, 2]
            for b in range(B):
                sl = SL[b]
                t[n, i, b] = (t[p, i, b] + R[p, i, 0, b] * (u0 + v0 * sl) + R[p, i, 1, b] * (u1 + v1 * sl)
                              + R[p, i, 2, b] * (u2 + v2 * sl))


@nb.njit(cache=True, error_model="numpy")
def _points_frames(P, Rr, R, t, kp_node, kp_off, x):  # pragma: no cover - compiled
    """World keypoints x [18, 3, B] from the node poses and the root pose (P [3, B], Rr [3, 3, B])."""
    B = P.shape[1]
    for k in range(len(kp_node)):
        nd = kp_node[k]
        o0, o1, o2 = kp_off[k, 0], kp_off[k, 1], kp_off[k, 2]
        for b in range(B):
            l0 = t[nd, 0, b] + R[nd, 0, 0, b] * o0 + R[nd, 0, 1, b] * o1 + R[nd, 0, 2, b] * o2
            l1 = t[nd, 1, b] + R[nd, 1, 0, b] * o0 + R[nd, 1, 1, b] * o1 + R[nd, 1, 2, b] * o2
            l2 = t[nd, 2, b] + R[nd, 2, 0, b] * o0 + R[nd, 2, 1, b] * o1 + R[nd, 2, 2, b] * o2
            for i in range(3):
                x[k, i, b] = P[i, b] + Rr[i, 0, b] * l0 + Rr[i, 1, b] * l1 + Rr[i, 2, b] * l2


@nb.njit(cache=True, error_model="numpy")
def _cost_frames(x, Y, w, out):  # pragma: no cover - compiled
    """Weighted squared keypoint error per frame into out [B]."""
    B = x.shape[2]
    out[:] = 0.0
    for k in range(x.shape[0]):
        for b in range(B):
            out[b] += w[k] * ((Y[k, 0, b] - x[k, 0, b]) ** 2 + (Y[k, 1, b] - x[k, 1, b]) ** 2
                              + (Y[k, 2, b] - x[k, 2, b]) ** 2)


@nb.njit(cache=True, error_model="numpy")
def _keypoints(P, Rr, Q, parent, node_dof, ref, hinge, A0, A1, A2, Ct, Ca, axis, kp_node,
               kp_off):  # pragma: no cover - compiled
    """Keypoints x [18, 3, B] of B frames given frames innermost (P [3, B], Rr [3, 3, B], Q [d, B])."""
    B = Q.shape[1]
    R = np.empty((len(parent) + 1, 3, 3, B))
    t = np.empty((len(parent) + 1, 3, B))
    x = np.empty((len(kp_node), 3, B))
    _poses_frames(Q, node_dof, ref, hinge, parent, A0, A1, A2, Ct, Ca, R, t)
    _points_frames(P, Rr, R, t, kp_node, kp_off, x)
    return x


@nb.njit(cache=True, error_model="numpy")
def _axes_frames(P, Rr, R, t, axis, dof_node, ax, pv):  # pragma: no cover - compiled
    """Each DoF's world axis ax [d, 3, B] and pivot pv [d, 3, B] from the root pose (P [3, B], Rr [3, 3, B]) and
    the node poses (R, t)."""
    for j in range(len(dof_node)):
        m = dof_node[j]
        for b in range(P.shape[1]):
            a0 = R[m, 0, 0, b] * axis[m - 1, 0] + R[m, 0, 1, b] * axis[m - 1, 1] + R[m, 0, 2, b] * axis[m - 1, 2]
            a1 = R[m, 1, 0, b] * axis[m - 1, 0] + R[m, 1, 1, b] * axis[m - 1, 1] + R[m, 1, 2, b] * axis[m - 1, 2]
            a2 = R[m, 2, 0, b] * axis[m - 1, 0] + R[m, 2, 1, b] * axis[m - 1, 1] + R[m, 2, 2, b] * axis[m - 1, 2]
            for i in range(3):
                ax[j, i, b] = Rr[i, 0, b] * a0 + Rr[i, 1, b] * a1 + Rr[i, 2, b] * a2
                pv[j, i, b] = (P[i, b] + Rr[i, 0, b] * t[m, 0, b] + Rr[i, 1, b] * t[m, 1, b]
                               + Rr[i, 2, b] * t[m, 2, b])


@nb.njit(cache=True, error_model="numpy")
def _columns_frames(k, x, P, ax, pv, hinge, dof_node, cols, mk, Jc):  # pragma: no cover - compiled
    """Keypoint k's Jacobian columns cols[k, :mk] into Jc [3, mk, B]: root translation (identity), root rotation
    (a small world rotation ω: e_c × (x − p)), a hinge's a × (x − pivot), a slide's a."""
    B = P.shape[1]
    for a in range(mk):
        c = cols[k, a]
        if c < 3:
            for i in range(3):
                v = 1.0 if i == c else 0.0
                for b in range(B):
                    Jc[i, a, b] = v
        elif c < 6:
            for b in range(B):
                r0, r1, r2 = x[k, 0, b] - P[0, b], x[k, 1, b] - P[1, b], x[k, 2, b] - P[2, b]
                if c == 3:
                    Jc[0, a, b], Jc[1, a, b], Jc[2, a, b] = 0.0, -r2, r1
                elif c == 4:
                    Jc[0, a, b], Jc[1, a, b], Jc[2, a, b] = r2, 0.0, -r0
                else:
                    Jc[0, a, b], Jc[1, a, b], Jc[2, a, b] = -r1, r0, 0.0
        else:
            j = c - 6
            if hinge[dof_node[j] - 1] > 0.5:
                for b in range(B):
                    a0, a1, a2 = ax[j, 0, b], ax[j, 1, b], ax[j, 2, b]
                    e0, e1, e2 = x[k, 0, b] - pv[j, 0, b], x[k, 1, b] - pv[j, 1, b], x[k, 2, b] - pv[j, 2, b]
                    Jc[0, a, b] = a1 * e2 - a2 * e1
                    Jc[1, a, b] = a2 * e0 - a0 * e2
                    Jc[2, a, b] = a0 * e1 - a1 * e0
            else:
                for b in range(B):
                    Jc[0, a, b], Jc[1, a, b], Jc[2, a, b] = ax[j, 0, b], ax[j, 1, b], ax[j, 2, b]


@nb.njit(cache=True, error_model="numpy")
def _jacobian(P, Rr, Q, parent, node_dof, ref, hinge, A0, A1, A2, Ct, Ca, axis, kp_node, kp_off, dof_node, cols,
              ncols):  # pragma: no cover - compiled
    """Keypoints x [18, 3, B] and their Jacobian J [18, 3, 6 + d, B], frames innermost."""
    d, B = Q.shape
    K = len(kp_node)
    R = np.empty((len(parent) + 1, 3, 3, B))
    t = np.empty((len(parent) + 1, 3, B))
    x = np.empty((K, 3, B))
    ax = np.empty((d, 3, B))
    pv = np.empty((d, 3, B))
    Jc = np.empty((3, cols.shape[1], B))
    J = np.zeros((K, 3, 6 + d, B))
    _poses_frames(Q, node_dof, ref, hinge, parent, A0, A1, A2, Ct, Ca, R, t)
    _points_frames(P, Rr, R, t, kp_node, kp_off, x)
    _axes_frames(P, Rr, R, t, axis, dof_node, ax, pv)
    for k in range(K):
        _columns_frames(k, x, P, ax, pv, hinge, dof_node, cols, ncols[k], Jc)
        for a in range(ncols[k]):
            J[k, :, cols[k, a], :] = Jc[:, a, :]
    return x, J


@nb.njit(cache=True, error_model="numpy")
def _gauss_newton(P, Rr, Q, Y, w, posture, q_nom, lo, hi, free, iters, marquardt, eps, tol, parent, node_dof, ref,
                  hinge, A0, A1, A2, Ct, Ca, axis, kp_node, kp_off, dof_node, cols, ncols, perm, first
                  ):  # pragma: no cover - compiled
    """Gauss-Newton steps on B frames with the frames innermost (vectorised): P [3, B], Rr [3, 3, B], Q [d, B]
    updated in place towards Y [18, 3, B]; returns kept [B] (frames that did not improve, reset to their start).
    tol > 0: a frame whose largest step is below tol stops there (the others go on, compacted, as Pw, Rw, Qw, Yw
    over the frames ``live``); tol = 0: every frame takes every step."""
    d, B = Q.shape
    K = len(kp_node)
    N = len(parent) + 1
    n = 6 + d
    P0, R0, Q0 = P.copy(), Rr.copy(), Q.copy()
    Pw, Rw, Qw, Yw = P, Rr, Q, Y
    live = np.arange(B)
    R = np.empty((N, 3, 3, B))
    t = np.empty((N, 3, B))
    x = np.empty((K, 3, B))
    ax = np.empty((d, 3, B))
    pv = np.empty((d, 3, B))
    Jc = np.empty((3, cols.shape[1], B))
    A = np.empty((n, n, B))
    g = np.empty((n, B))
    step = np.empty((n, B))
    L = np.empty((n, n, B))
    s = np.empty(B)
    start = np.empty(B)
    held = np.zeros(B, np.bool_)
    all_frames = np.arange(B)
    Bw = B
    for it in range(iters):
        _poses_frames(Qw, node_dof, ref, hinge, parent, A0, A1, A2, Ct, Ca, R, t)
        _points_frames(Pw, Rw, R, t, kp_node, kp_off, x)
        if it == 0:
            _cost_frames(x, Yw, w, start)
        _axes_frames(Pw, Rw, R, t, axis, dof_node, ax, pv)
        A[:] = 0.0
        g[:] = 0.0
        for k in range(K):
            mk = ncols[k]
            _columns_frames(k, x, Pw, ax, pv, hinge, dof_node, cols, mk, Jc)
            wk = w[k]
            for c3 in range(3):
                for b in range(Bw):
                    g[c3, b] += wk * (Yw[k, c3, b] - x[k, c3, b])
                for e in range(c3, mk):
                    ce = cols[k, e]
                    for b in range(Bw):
                        A[c3, ce, b] += wk * Jc[c3, e, b]
            for a in range(3, mk):
                ca = cols[k, a]
                for b in range(Bw):
                    g[ca, b] += wk * (Jc[0, a, b] * (Yw[k, 0, b] - x[k, 0, b])
                                      + Jc[1, a, b] * (Yw[k, 1, b] - x[k, 1, b])
                                      + Jc[2, a, b] * (Yw[k, 2, b] - x[k, 2, b]))
                for e in range(a, mk):
                    ce = cols[k, e]
                    for b in range(Bw):
                        A[ca, ce, b] += wk * (Jc[0, a, b] * Jc[0, e, b] + Jc[1, a, b] * Jc[1, e, b]
                                              + Jc[2, a, b] * Jc[2, e, b])
        for i in range(n):
            for c in range(i + 1, n):
                for b in range(Bw):
                    A[c, i, b] = A[i, c, b]
        for i in range(n):
            extra = posture if i >= 6 else 0.0
            for b in range(Bw):
                A[i, i, b] += extra + marquardt * A[i, i, b] + eps
        for j in range(d):
            for b in range(Bw):
                g[6 + j, b] += posture * (q_nom[j] - Qw[j, b])
        for i in range(n):
            if free[i] == 0:
                for c in range(n):
                    for b in range(Bw):
                        A[i, c, b] = 0.0
                        A[c, i, b] = 0.0
                for b in range(Bw):
                    A[i, i, b] = 1.0
                    g[i, b] = 0.0
        _chol_frames(A, g, step, L, s, perm, first, all_frames)
        held[:] = False
        for j in range(d):
            for b in range(Bw):
                v = Qw[j, b] + step[6 + j, b]
                if (v < lo[j] and step[6 + j, b] < 0) or (v > hi[j] and step[6 + j, b] > 0):
                    held[b] = True
                    for c in range(n):
                        A[6 + j, c, b] = 0.0
                        A[c, 6 + j, b] = 0.0
                    A[6 + j, 6 + j, b] = 1.0
                    g[6 + j, b] = 0.0
        hit = np.flatnonzero(held)
        if len(hit):
            _chol_frames(A, g, step, L, s, perm, first, hit)
        for b in range(Bw):
            for i in range(3):
                Pw[i, b] += step[i, b]
            w0, w1, w2 = step[3, b], step[4, b], step[5, b]
            th = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
            if th >= 1e-12:
                kx, ky, kz = w0 / th, w1 / th, w2 / th
                sn, c1 = np.sin(th), 1.0 - np.cos(th)
                e00 = 1.0 - c1 * (ky * ky + kz * kz)
                e11 = 1.0 - c1 * (kx * kx + kz * kz)
                e22 = 1.0 - c1 * (kx * kx + ky * ky)
                e01, e10 = -sn * kz + c1 * kx * ky, sn * kz + c1 * kx * ky
                e02, e20 = sn * ky + c1 * kx * kz, -sn * ky + c1 * kx * kz
                e12, e21 = -sn * kx + c1 * ky * kz, sn * kx + c1 * ky * kz
                for j in range(3):
                    o0, o1, o2 = Rw[0, j, b], Rw[1, j, b], Rw[2, j, b]
                    Rw[0, j, b] = e00 * o0 + e01 * o1 + e02 * o2
                    Rw[1, j, b] = e10 * o0 + e11 * o1 + e12 * o2
                    Rw[2, j, b] = e20 * o0 + e21 * o1 + e22 * o2
            for j in range(d):
                Qw[j, b] = min(max(Qw[j, b] + step[6 + j, b], lo[j]), hi[j])
        if tol > 0.0:
            done = np.zeros(Bw, np.bool_)
            for b in range(Bw):
                big = 0.0
                for i in range(n):
                    big = max(big, abs(step[i, b]))
                done[b] = big < tol
            if done.any():  # write the finished frames back, go on with the others
                for u in range(Bw):
                    if done[u]:
                        P[:, live[u]] = Pw[:, u]
                        Rr[:, :, live[u]] = Rw[:, :, u]
                        Q[:, live[u]] = Qw[:, u]
                on = np.flatnonzero(~done)
                Bw = len(on)
                if Bw == 0:
                    break
                Pw, Rw = np.ascontiguousarray(Pw[:, on]), np.ascontiguousarray(Rw[:, :, on])
                Qw, Yw, live = np.ascontiguousarray(Qw[:, on]), np.ascontiguousarray(Yw[:, :, on]), live[on]
                R, t = np.empty((N, 3, 3, Bw)), np.empty((N, 3, Bw))
                x, ax, pv = np.empty((K, 3, Bw)), np.empty((d, 3, Bw)), np.empty((d, 3, Bw))
                Jc, A, g = np.empty((3, cols.shape[1], Bw)), np.empty((n, n, Bw)), np.empty((n, Bw))
                step, L, s = np.empty((n, Bw)), np.empty((n, n, Bw)), np.empty(Bw)
                held, all_frames = np.zeros(Bw, np.bool_), np.arange(Bw)
    if tol > 0.0:
        for u in range(Bw):
            P[:, live[u]] = Pw[:, u]
            Rr[:, :, live[u]] = Rw[:, :, u]
            Q[:, live[u]] = Qw[:, u]
        R, t, x, s = np.empty((N, 3, 3, B)), np.empty((N, 3, B)), np.empty((K, 3, B)), np.empty(B)
    kept = np.zeros(B, np.bool_)
    if iters > 0:
        _poses_frames(Q, node_dof, ref, hinge, parent, A0, A1, A2, Ct, Ca, R, t)
        _points_frames(P, Rr, R, t, kp_node, kp_off, x)
        _cost_frames(x, Y, w, s)
        for b in range(B):
            if s[b] >= start[b]:
                kept[b] = True
                P[:, b] = P0[:, b]
                Rr[:, :, b] = R0[:, :, b]
                Q[:, b] = Q0[:, b]
    return kept


# ------------------------------------------------------------------------------------------------ API
def _f64(a: np.ndarray, shape_tail: tuple[int, ...]) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(-1, *shape_tail))


def _frames_last(root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray, d: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """float64 copies with the frames innermost: P [3, B], Rr [3, 3, B], Q [d, B]."""
    return (np.ascontiguousarray(_f64(root_pos, (3,)).T),
            np.ascontiguousarray(_f64(root_rot, (3, 3)).transpose(1, 2, 0)), np.ascontiguousarray(_f64(q, (d,)).T))


def keypoints(fk: KeypointFK, root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray, *,
              tree: Tree | None = None) -> np.ndarray:
    """The 18 keypoints float64 [B, 18, 3] (m, world) of B frames: root_pos [B, 3] m, root_rot [B, 3, 3],
    q [B, d] rad / m; with ``tree`` (:meth:`Tree.with_points`) its K points [B, K, 3] instead."""
    tree = tree or Tree.of(fk)
    P, Rr, Q = _frames_last(root_pos, root_rot, q, len(tree.dof_node))
    return np.ascontiguousarray(_keypoints(P, Rr, Q, *tree.args()).transpose(2, 0, 1))


def jacobian(fk: KeypointFK, root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints x [B, 18, 3] (m) and their Jacobian J [B, 18, 3, 6 + d], float64, of B frames (root_pos [B, 3],
    root_rot [B, 3, 3], q [B, d]). Columns: root translation (world), root rotation (a small world-frame rotation ω
    about the root origin, ``R ← exp([ω]×) R``), then the d DoF."""
    tree = Tree.of(fk)
    P, Rr, Q = _frames_last(root_pos, root_rot, q, len(tree.dof_node))
    x, J = _jacobian(P, Rr, Q, *tree.args(), tree.dof_node, tree.cols, tree.ncols)
    return np.ascontiguousarray(x.transpose(2, 0, 1)), np.ascontiguousarray(J.transpose(3, 0, 1, 2))


def gauss_newton(fk: KeypointFK, root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray, y: np.ndarray,
                 iters: int, weights: Weights, free: np.ndarray | None = None, *, tree: Tree | None = None,
                 tol: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``iters`` Gauss-Newton steps per frame (:mod:`br_sdk.retargeting.polish`'s equations), float64.

    Args:
        root_pos: [B, 3] m, root_rot: [B, 3, 3], q: [B, d]: the start; y: [B, 18, 3] targets (m).
        weights: :class:`br_sdk.solve.weights.Weights` (keypoint weights, posture, joint bounds, damping).
        free: bool [6 + d] the unknowns solved for (default all).
        tree: the points solved for (:meth:`Tree.with_points`; default the 18 keypoints, ``Tree.of(fk)``); y is
            then [B, K, 3] and ``weights.w`` [K].
        tol: a frame stops once its largest step (rad / m) is below ``tol`` (the frames still moving go on alone);
            0 (default): every frame takes all ``iters`` steps.

    Returns:
        (root_pos [B, 3], root_rot [B, 3, 3], q [B, d], kept [B] bool: the frames that kept their start).
    """
    tree = tree or Tree.of(fk)
    d = len(tree.dof_node)
    f = np.ones(6 + d, np.uint8) if free is None else np.asarray(free, np.uint8)
    P, Rr, Q = _frames_last(root_pos, root_rot, q, d)
    Y = np.ascontiguousarray(_f64(y, (len(tree.kp_node), 3)).transpose(1, 2, 0))
    w = weights
    kept = _gauss_newton(P, Rr, Q, Y, w.w, w.posture, w.q_nom, w.lo, w.hi, f, int(iters), w.marquardt, w.eps,
                         float(tol),
                         *tree.args(), tree.dof_node, tree.cols, tree.ncols, tree.perm, tree.first)
    return np.ascontiguousarray(P.T), np.ascontiguousarray(Rr.transpose(2, 0, 1)), np.ascontiguousarray(Q.T), kept


class CompiledFK:
    """A :class:`KeypointFK` with the compiled :func:`keypoints`, for inference: called like the torch module
    (``(root_pos [..., 3], root_rot [..., 3, 3], q [..., d]) → float32 [..., 18, 3]``), no gradients."""

    def __init__(self, fk: KeypointFK) -> None:
        self.fk = fk

    def __call__(self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        x = keypoints(self.fk, root_pos.detach().numpy(), root_rot.detach().numpy(), q.detach().numpy())
        return torch.from_numpy(x).float().reshape(*q.shape[:-1], -1, 3)
