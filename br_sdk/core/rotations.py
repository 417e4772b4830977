"""Rotation conversions (torch, batched; numpy where named): quaternions are wxyz, 6D is the first two columns of R."""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy.spatial.transform import Rotation

from br_sdk.core.timeseries import smooth


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """[..., 4] wxyz (normalised here) → [..., 3, 3]."""
    q = F.normalize(q, dim=-1)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(*q.shape[:-1], 3, 3)


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """[..., 4] wxyz (the SDK's order, MuJoCo's) → [..., 4] xyzw (scipy's, and some trackers' files)."""
    q = np.asarray(q)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """[..., 4] xyzw → [..., 4] wxyz."""
    q = np.asarray(q)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """[..., 4] wxyz (numpy; normalised here) → [..., 3, 3] rotation matrices, float64 (scipy)."""
    q = np.asarray(q, dtype=np.float64)
    return Rotation.from_quat(wxyz_to_xyzw(q.reshape(-1, 4))).as_matrix().reshape(*q.shape[:-1], 3, 3)


def matrix_to_wxyz(m: np.ndarray) -> np.ndarray:
    """[..., 3, 3] rotation matrices (numpy) → [..., 4] wxyz with w ≥ 0, float64 (scipy; the matrices are taken as
    orthonormal)."""
    m = np.asarray(m, dtype=np.float64)
    xyzw = Rotation.from_matrix(m.reshape(-1, 3, 3), assume_valid=True).as_quat(canonical=True)
    return xyzw_to_wxyz(xyzw).reshape(*m.shape[:-2], 4)


def matrix_to_6d(m: torch.Tensor) -> torch.Tensor:
    """[..., 3, 3] → [..., 6]: the first two columns, column-major (c0, c1)."""
    return torch.cat([m[..., :, 0], m[..., :, 1]], dim=-1)


def rot6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """[..., 6] (two columns, any scale) → [..., 3, 3] by Gram–Schmidt."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def axis_angle_to_matrix(w: torch.Tensor) -> torch.Tensor:
    """[..., 3] rotation vectors (rad) → [..., 3, 3] (Rodrigues' formula; the identity at w = 0)."""
    th = w.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    k = w / th
    z = torch.zeros_like(k[..., 0])
    kx = torch.stack([z, -k[..., 2], k[..., 1], k[..., 2], z, -k[..., 0], -k[..., 1], k[..., 0], z], -1)
    kx = kx.reshape(*w.shape[:-1], 3, 3)
    s, c = torch.sin(th)[..., None], torch.cos(th)[..., None]
    return torch.eye(3, dtype=w.dtype, device=w.device) + s * kx + (1 - c) * (kx @ kx)


def as_matrix(rot: torch.Tensor) -> torch.Tensor:
    """Accept a root orientation as [..., 4] wxyz, [..., 6] 6D or [..., 3, 3] and return [..., 3, 3]."""
    if rot.shape[-2:] == (3, 3):
        return rot
    if rot.shape[-1] == 4:
        return quat_to_matrix(rot)
    if rot.shape[-1] == 6:
        return rot6d_to_matrix(rot)
    raise ValueError(f"root orientation must be [...,4] wxyz, [...,6] 6D or [...,3,3], got {list(rot.shape)}")


def continuous_quaternions(quat: np.ndarray, *, first_w_positive: bool = False) -> np.ndarray:
    """[T, ..., 4] → a copy with signs flipped so that consecutive quaternions (per trailing series: [T, 4] one
    rotation, [T, B, 4] one per body) have a non-negative dot product (the same rotations). Frame t's sign is the
    product of the signs of the dot products up to t; ``first_w_positive`` first makes the first frame's w ≥ 0."""
    q = np.array(quat)
    if len(q) == 0:
        return q
    if first_w_positive:
        q[0] *= np.where(q[0, ..., :1] < 0, -1.0, 1.0)
    if len(q) > 1:
        dots = np.einsum("t...i,t...i->t...", q[1:], q[:-1])
        q[1:] *= np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)[..., None]
    return q


def smooth_quaternions(quat: np.ndarray, sigma: float) -> np.ndarray:
    """[T, 4] wxyz → the same, Gaussian-smoothed over time (σ frames) after making the signs continuous, renormalised
    (a good approximation of rotation averaging for neighbouring frames)."""
    q = smooth(continuous_quaternions(np.asarray(quat, dtype=np.float64)), sigma)
    return (q / np.linalg.norm(q, axis=1, keepdims=True)).astype(np.float32)
