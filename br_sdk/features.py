"""Human observations for the decoder: the 18 keypoints canonicalised per frame (torch).

Per frame t (DESIGN §8 default encoder input), with the heading frame H_t = yaw rotation of the body
(forward = left × up, left from hips and shoulders, up = +z):

- local keypoints ``H_tᵀ (a_{t,j} − a_{t,0}) / L`` for the 17 non-root keypoints (51), L = the subject's leg
  length (thigh + shank, metres), so features are nearly size-free;
- root height ``a_{t,0}^z / L`` (1);
- root linear velocity in the heading frame ``H_tᵀ (a_{t+1,0} − a_{t,0}) · fps / L`` (3, leg lengths per second);
- yaw rate (1, rad/s);
- the leg length L itself (1, metres).

Total :data:`NUM_FEATURES` = 57. Velocities use central differences (one-sided at the ends).
"""
from __future__ import annotations

import torch

from br_sdk.keypoints import KEYPOINT_INDEX as K

NUM_FEATURES = 57
_LEGS = ((K["left_hip"], K["left_knee"]), (K["left_knee"], K["left_ankle"]),
         (K["right_hip"], K["right_knee"]), (K["right_knee"], K["right_ankle"]))


def leg_length(kp: torch.Tensor) -> torch.Tensor:
    """[..., T, 18, 3] → [...] median over frames of (thigh + shank), averaged over both legs (m)."""
    seg = torch.stack([(kp[..., b, :] - kp[..., a, :]).norm(dim=-1) for a, b in _LEGS], -1)  # [..., T, 4]
    return seg.median(dim=-2).values.sum(-1) / 2


def heading(kp: torch.Tensor) -> torch.Tensor:
    """[..., 18, 3] → yaw angle [...] (rad) of the body's forward direction."""
    left = (kp[..., K["left_hip"], :] - kp[..., K["right_hip"], :]
            + kp[..., K["left_shoulder"], :] - kp[..., K["right_shoulder"], :])
    # forward = left × up with up = +z  →  (left_y, −left_x)
    return torch.atan2(-left[..., 0], left[..., 1])


def yaw_matrix(yaw: torch.Tensor) -> torch.Tensor:
    """[...] rad → [..., 3, 3] rotation about +z."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    z, o = torch.zeros_like(yaw), torch.ones_like(yaw)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*yaw.shape, 3, 3)


def _unwrap(yaw: torch.Tensor) -> torch.Tensor:
    d = torch.diff(yaw, dim=-1)
    d = (d + torch.pi) % (2 * torch.pi) - torch.pi
    return torch.cat([yaw[..., :1], yaw[..., :1] + torch.cumsum(d, -1)], -1)


def _rate(x: torch.Tensor, fps: float) -> torch.Tensor:
    """Central difference along the time axis (-2 for [..., T, C]); x [..., T, C] → [..., T, C] per second."""
    if x.shape[-2] < 2:
        return torch.zeros_like(x)
    pad = torch.cat([2 * x[..., :1, :] - x[..., 1:2, :], x, 2 * x[..., -1:, :] - x[..., -2:-1, :]], -2)
    return (pad[..., 2:, :] - pad[..., :-2, :]) * (fps / 2)


def canonicalise(kp: torch.Tensor, fps: float, leg: torch.Tensor | None = None
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """Features and heading rotations of a motion.

    Args:
        kp: [..., T, 18, 3] human keypoints (m, Z-up).
        fps: frames per second.
        leg: [...] leg length (m); default :func:`leg_length` of ``kp``.

    Returns:
        (features [..., T, 57], H [..., T, 3, 3] heading rotations).
    """
    leg = leg_length(kp) if leg is None else leg
    yaw = _unwrap(heading(kp))
    H = yaw_matrix(yaw)
    L = leg[..., None, None, None]
    root = kp[..., :1, :]
    local = torch.einsum("...ji,...kj->...ki", H, kp[..., 1:, :] - root) / L  # Hᵀ v
    vel = _rate(kp[..., 0, :], fps)
    vel_local = torch.einsum("...ji,...j->...i", H, vel) / leg[..., None, None]
    yaw_rate = _rate(yaw[..., None], fps)
    feats = torch.cat([local.flatten(-2), kp[..., 0, 2:3] / leg[..., None, None], vel_local, yaw_rate,
                       leg[..., None, None].expand(*yaw.shape, 1)], -1)
    return feats, H
