"""Training losses (paper eq. 5–8, docs/design.md §8). All inputs are torch tensors; keypoints in metres.

- ``geo``: Smooth-L1 between the robot keypoints x, rigidly Procrustes-aligned per frame to the targets y, and y
  (the rotation/translation of the alignment is treated as a constant: at the Procrustes optimum the loss is
  stationary in them, and this avoids back-propagating through an SVD).
- ``dir``: 1 − cos between robot and target directions of the semantic links 𝒟.
- ``trans``: Smooth-L1 between the robot pelvis keypoint and the target pelvis (world).
- ``ori``: ½‖R(x) − R(y)‖²_F between the trunk frames (hips → left, pelvis → torso up) of robot and target.
- ``temp``: Smooth-L1 between robot and target keypoint velocities (per frame), plus a small joint acceleration term.
- ``lim``: squared violation of the joint position limits (rad²).
- ``world``: Smooth-L1 between unaligned robot and target keypoints (world placement of hands and feet).
- ``label``: on robot-space frames only, whose joint angles and root orientation are known: Smooth-L1 between
  predicted and true joint angles (rad) plus ½‖R − R*‖²_F of the root orientation. A well-conditioned signal
  beside the FK terms, which alone leave the mapping slow to learn over the whole joint range.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from br_sdk.core.geometry import kabsch_torch
from br_sdk.core.keypoints import DIRECTED_LINKS
from br_sdk.nets.features import trunk_frame

SMOOTH_L1_BETA = 0.02
"""Metres: the Smooth-L1 penalty is quadratic below 2 cm and linear above."""


def procrustes_fixed(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """x [..., N, 3] aligned onto y by the per-frame optimal rotation + translation, which are not differentiated."""
    with torch.no_grad():
        r = kabsch_torch(x, y)
    return (x - x.mean(-2, keepdim=True)) @ r.transpose(-1, -2) + y.mean(-2, keepdim=True)


def motion_losses(x: torch.Tensor, y: torch.Tensor, q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor,
                  kp_weights: torch.Tensor, mask: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """All loss terms (unweighted).

    Args:
        x: [B, T, 18, 3] robot FK keypoints; y: [B, T, 18, 3] targets; q: [B, T, d] joint angles.
        lower, upper: [d] joint limits (±inf where unlimited); kp_weights: [18] per-keypoint weights (mean 1).
        mask: optional [B, T] frames that count (context frames excluded).
    """
    m = torch.ones(x.shape[:2], dtype=x.dtype, device=x.device) if mask is None else mask.to(x.dtype)
    denom = m.sum().clamp_min(1.0)

    def mean_t(v: torch.Tensor) -> torch.Tensor:  # v [B, T]
        return (v * m).sum() / denom

    w = kp_weights[None, None, :]
    x_al = procrustes_fixed(x, y)
    geo = mean_t((F.smooth_l1_loss(x_al, y, beta=SMOOTH_L1_BETA, reduction="none").sum(-1) * w).mean(-1))
    world = mean_t((F.smooth_l1_loss(x, y, beta=SMOOTH_L1_BETA, reduction="none").sum(-1) * w).mean(-1))
    a, b = zip(*DIRECTED_LINKS, strict=True)
    vx = F.normalize(x[..., list(b), :] - x[..., list(a), :], dim=-1)
    vy = F.normalize(y[..., list(b), :] - y[..., list(a), :], dim=-1)
    dir_ = mean_t((1 - (vx * vy).sum(-1)).mean(-1))
    trans = mean_t(F.smooth_l1_loss(x[..., 0, :], y[..., 0, :], beta=SMOOTH_L1_BETA, reduction="none").sum(-1))
    ori = mean_t(0.5 * (trunk_frame(x) - trunk_frame(y)).square().sum((-1, -2)))
    if x.shape[1] > 2:
        mv = m[:, 1:] * m[:, :-1]
        dv = F.smooth_l1_loss(x[:, 1:] - x[:, :-1], y[:, 1:] - y[:, :-1], beta=SMOOTH_L1_BETA / 10,
                              reduction="none").sum(-1).mean(-1)
        acc = (q[:, 2:] - 2 * q[:, 1:-1] + q[:, :-2]).square().mean(-1)
        temp = (dv * mv).sum() / mv.sum().clamp_min(1) * 30 + (acc * mv[:, 1:]).sum() / mv.sum().clamp_min(1)
    else:
        temp = x.new_zeros(())
    lim = mean_t((F.relu(lower - q).square() + F.relu(q - upper).square()).sum(-1))
    return {"geo": geo, "dir": dir_, "trans": trans, "ori": ori, "temp": temp, "lim": lim, "world": world}


def label_loss(q: torch.Tensor, rot: torch.Tensor, q_label: torch.Tensor, rot_label: torch.Tensor) -> torch.Tensor:
    """``label`` term over the frames that have labels.

    Args:
        q: [B, T, d] predicted joint angles (rad); rot: [B, T, 3, 3] predicted root orientation (world).
        q_label, rot_label: the same shapes, NaN on frames without labels.
    """
    have = ~torch.isnan(q_label[..., 0])  # [B, T]
    # masked by weights, not by indexing: no data-dependent shapes and no host sync (a GPU step does not wait)
    ql = torch.where(have[..., None], q_label, q.detach())
    rl = torch.where(have[..., None, None], rot_label, rot.detach())
    dq = F.smooth_l1_loss(q, ql, beta=0.05, reduction="none").mean(-1)
    dr = 0.5 * (rot - rl).square().sum((-1, -2))
    w = have.to(q.dtype)
    return (w * (dq + dr)).sum() / w.numel()  # = the mean over labelled frames × their fraction; 0 without any
