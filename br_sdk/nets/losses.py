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
- ``ground``, ``limbs``, ``sole_flat``, ``sole_slip`` (:func:`contact_losses`, on FK points of proxies fitted to
  the robot's collision geometry and soles): what the clearance and planted-feet stages otherwise correct after
  the decoder — every collision geom's lowest point above the floor, the pairs the clearance stage checks apart,
  and on the human's support frames each support sole flat and not sliding.
- ``label``: on robot-space frames only, whose joint angles and root orientation are known: Smooth-L1 between
  predicted and true joint angles (rad) plus ½‖R − R*‖²_F of the root orientation. A well-conditioned signal
  beside the FK terms, which alone leave the mapping slow to learn over the whole joint range.
- ``label_root``: Smooth-L1 between the predicted and labelled root position (m), on frames whose label carries
  one (robot-space clips; IK-labelled clips, whose root the post stages may have moved off the target pelvis).
"""
from __future__ import annotations

from dataclasses import dataclass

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


def root_label_loss(pos: torch.Tensor, pos_label: torch.Tensor) -> torch.Tensor:
    """``label_root`` term: pos, pos_label [B, T, 3] (m, world), the label NaN on frames without one; the mean over
    all frames of the labelled frames' Smooth-L1 (as :func:`label_loss` weighs its frames)."""
    have = ~torch.isnan(pos_label[..., 0])
    pl = torch.where(have[..., None], pos_label, pos.detach())
    d = F.smooth_l1_loss(pos, pl, beta=SMOOTH_L1_BETA, reduction="none").sum(-1)
    return (have.to(pos.dtype) * d).sum() / have.numel()


CONTACT_TERMS = ("ground", "limbs", "sole_flat", "sole_slip")
"""The terms of :func:`contact_losses` (job ``losses`` keys; weight 0 = not computed)."""


@dataclass(frozen=True)
class ContactIndex:
    """Rows of one FK point set [K] that :func:`contact_losses` reads (``br_sdk.robots.collisions.ContactProxies``
    as tensors; ``learn.trainer`` builds it).

    Attributes:
        ground: long [G, V] per collision geom its points (padded by repeats); ground_radius [G] m below them.
        capsules: long [G, 2] each geom's fitted capsule segment; capsule_radius [G] m.
        pairs: long [P, 2] geom pairs to keep apart.
        sole_axis: long [2, 2] per foot its sole centre and a point along the sole plane's normal.
        soles: long [2, C] per foot its sole contact points.
    """

    ground: torch.Tensor
    ground_radius: torch.Tensor
    capsules: torch.Tensor
    capsule_radius: torch.Tensor
    pairs: torch.Tensor
    sole_axis: torch.Tensor
    soles: torch.Tensor

    def to(self, device: torch.device | str) -> ContactIndex:
        return ContactIndex(*(getattr(self, f).to(device) for f in self.__dataclass_fields__))


def segment_distance(p1: torch.Tensor, q1: torch.Tensor, p2: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Distance (m) between segments p1–q1 and p2–q2, each end [..., 3]: the closest points' parameters clamped to
    the segments (differentiable where they are unique)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = (d1 * d1).sum(-1).clamp_min(1e-12)
    e = (d2 * d2).sum(-1).clamp_min(1e-12)
    b, c, f = (d1 * d2).sum(-1), (d1 * r).sum(-1), (d2 * r).sum(-1)
    den = a * e - b * b
    s = torch.where(den > 1e-12, ((b * f - c * e) / den.clamp_min(1e-12)).clamp(0, 1), torch.zeros_like(den))
    u = (b * s + f) / e
    s = torch.where(u < 0, (-c / a).clamp(0, 1), torch.where(u > 1, ((b - c) / a).clamp(0, 1), s))
    u = u.clamp(0, 1)
    gap = p1 + s[..., None] * d1 - p2 - u[..., None] * d2
    return (gap.square().sum(-1) + 1e-12).sqrt()


def contact_losses(p: torch.Tensor, index: ContactIndex, support: torch.Tensor | None,
                   mask: torch.Tensor | None = None, terms: tuple[str, ...] = CONTACT_TERMS
                   ) -> dict[str, torch.Tensor]:
    """The contact terms (unweighted) of the FK points ``p`` [B, T, K, 3] (m, world, floor z = 0).

    - ``ground``: Σ over geoms of how far (m) each geom's lowest point is below the floor, mean over frames;
    - ``limbs``: Σ over ``index.pairs`` of how far (m) their fitted capsules interpenetrate, mean over frames;
    - ``sole_flat``: 1 − cos(tilt) of each support sole (tilt: the sole plane's normal from vertical), mean over
      the support frames (``support`` bool [B, T, 2]);
    - ``sole_slip``: Smooth-L1 (β = 2 mm) of the horizontal step (m) of each support sole's centre between two
      consecutive frames on which it supports, mean over those.

    Args:
        mask: optional [B, T] frames that count. terms: which of :data:`CONTACT_TERMS` to compute.
    """
    m = torch.ones(p.shape[:2], dtype=p.dtype, device=p.device) if mask is None else mask.to(p.dtype)
    out: dict[str, torch.Tensor] = {}
    if "ground" in terms:
        low = p[..., index.ground, 2].amin(-1) - index.ground_radius  # [B, T, G]
        out["ground"] = (F.relu(-low).sum(-1) * m).sum() / m.sum().clamp_min(1.0)
    if "limbs" in terms:
        ends = p[..., index.capsules, :]  # [B, T, G, 2, 3]
        i, j = index.pairs[:, 0], index.pairs[:, 1]
        dist = segment_distance(ends[..., i, 0, :], ends[..., i, 1, :], ends[..., j, 0, :], ends[..., j, 1, :])
        depth = F.relu(index.capsule_radius[i] + index.capsule_radius[j] - dist)  # [B, T, P]
        out["limbs"] = (depth.sum(-1) * m).sum() / m.sum().clamp_min(1.0)
    if "sole_flat" in terms or "sole_slip" in terms:
        s = torch.zeros(*p.shape[:2], 2, dtype=p.dtype, device=p.device) if support is None else support.to(p.dtype)
        s = s * m[..., None]
        if "sole_flat" in terms:
            axis = p[..., index.sole_axis[:, 1], :] - p[..., index.sole_axis[:, 0], :]  # [B, T, 2, 3]
            cos = axis[..., 2] / axis.norm(dim=-1).clamp_min(1e-9)
            out["sole_flat"] = ((1 - cos) * s).sum() / s.sum().clamp_min(1.0)
        if "sole_slip" in terms:
            centre = p[..., index.soles, :2].mean(-2)  # [B, T, 2, 2]
            both = s[:, 1:] * s[:, :-1]
            move = centre[:, 1:] - centre[:, :-1]
            step = F.smooth_l1_loss(move, torch.zeros_like(move), beta=SMOOTH_L1_BETA / 10, reduction="none").sum(-1)
            out["sole_slip"] = (step * both).sum() / both.sum().clamp_min(1.0)
    return out
