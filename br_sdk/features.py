"""Human observations for the decoder: the 18 keypoints canonicalised per frame (torch).

Per frame t (DESIGN §8 default encoder input), with the heading frame H_t = yaw rotation of the body
(forward = left × up, left from hips and shoulders, up = +z), the body frame B_t (:func:`trunk_frame`: left
from the hips, up from pelvis → torso) and the chest frame C_t (left from the shoulders, up from the torso
point → shoulder midpoint), and L = the subject's leg length (thigh + shank, metres):

- local keypoints ``H_tᵀ (a_{t,j} − a_{t,0}) / L`` for the 17 non-root keypoints (51), so features are nearly
  size-free;
- the same 17 in the body frame ``B_tᵀ (a_{t,j} − a_{t,0}) / L`` (51): joint angles of the legs and the waist
  are nearly local functions of these;
- the 8 arm keypoints in the chest frame ``C_tᵀ (a_{t,j} − s_t) / L``, s_t = shoulder midpoint (24): the same
  for the arms;
- root height ``a_{t,0}^z / L`` (1);
- root linear velocity in the heading frame ``H_tᵀ (a_{t+1,0} − a_{t,0}) · fps / L`` (3, leg lengths per second);
- yaw rate (1, rad/s);
- the leg length L itself (1, metres).

With a model's ``canonical_body`` the keypoints are first retargeted to one canonical body (:func:`model_input`),
so the encoder sees the same input whatever the subject's proportions and the skeleton's conventions.

Total :data:`NUM_FEATURES` = 132. Velocities use central differences (one-sided at the ends). The decoder's
root orientation is predicted relative to B_t (:func:`br_sdk.model.compose_root`).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from br_sdk.alignment import Trunk, robot_targets
from br_sdk.keypoints import KEYPOINT_INDEX as K

NUM_FEATURES = 132
_LEGS = ((K["left_hip"], K["left_knee"]), (K["left_knee"], K["left_ankle"]),
         (K["right_hip"], K["right_knee"]), (K["right_knee"], K["right_ankle"]))


CANONICAL_TRUNK = Trunk(0.72, np.zeros(3), np.array([[0.0, 0.787, 0.617], [0.0, -0.787, 0.617]]))
"""The trunk of the body the encoder sees with ``canonical_body``: the built-in generator's (torso keypoint at 72 %
of the pelvis → shoulder-midpoint axis, shoulders 38° above the horizontal from it; medians over its clips), which
the shared model was pretrained on. Real skeletons differ (CMU 81–87 %, SFU 57 %)."""


CANONICAL_LENGTHS = np.array([0.345, 0.212, 0.315, 0.249, 0.084, 0.212, 0.315, 0.249, 0.084,
                              0.081, 0.420, 0.421, 0.143, 0.081, 0.420, 0.421, 0.143])
"""Link lengths (m, :data:`~br_sdk.keypoints.LINK_NAMES` order) of the body the encoder sees with
``canonical_body``: the built-in generator's medians."""


def model_input(keypoints: np.ndarray, canonical_body: bool) -> np.ndarray:
    """The keypoints [T, 18, 3] (m) the encoder observes, float32 [T, 18, 3].

    With ``canonical_body`` the motion retargeted to one canonical body: :func:`br_sdk.alignment.robot_targets`
    with :data:`CANONICAL_LENGTHS` and :data:`CANONICAL_TRUNK`, the same input whatever the subject's proportions
    and wherever its skeleton puts the chest joint and the shoulders (link directions, the pelvis trajectory scaled
    by the leg ratio, as for a robot). Without it, the keypoints as they are.
    """
    kp = np.asarray(keypoints, dtype=np.float32)
    return robot_targets(kp, CANONICAL_LENGTHS, trunk=CANONICAL_TRUNK) if canonical_body else kp


def leg_length(kp: torch.Tensor) -> torch.Tensor:
    """[..., T, 18, 3] → [...] median over frames of (thigh + shank), averaged over both legs (m)."""
    seg = torch.stack([(kp[..., b, :] - kp[..., a, :]).norm(dim=-1) for a, b in _LEGS], -1)  # [..., T, 4]
    return seg.median(dim=-2).values.sum(-1) / 2


ARM_KEYPOINTS = tuple(K[f"{s}_{p}"] for s in ("left", "right") for p in ("shoulder", "elbow", "wrist", "hand"))


def _frame(left: torch.Tensor, up: torch.Tensor) -> torch.Tensor:
    """Orthonormal frame, columns (forward, left, up), from a left vector and an approximate up vector."""
    left = F.normalize(left, dim=-1)
    up = F.normalize(up - (up * left).sum(-1, keepdim=True) * left, dim=-1)
    return torch.stack([torch.cross(left, up, dim=-1), left, up], -1)


def trunk_frame(kp: torch.Tensor) -> torch.Tensor:
    """[..., 18, 3] → [..., 3, 3] body frame B: columns (forward, left, up), left = right hip → left hip, up =
    pelvis → torso (orthogonalised)."""
    return _frame(kp[..., K["left_hip"], :] - kp[..., K["right_hip"], :],
                  kp[..., K["torso"], :] - kp[..., K["pelvis"], :])


def chest_frame(kp: torch.Tensor) -> torch.Tensor:
    """[..., 18, 3] → [..., 3, 3] chest frame C: left = right → left shoulder, up = torso → shoulder midpoint."""
    ls, rs = kp[..., K["left_shoulder"], :], kp[..., K["right_shoulder"], :]
    return _frame(ls - rs, (ls + rs) / 2 - kp[..., K["torso"], :])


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
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Features, heading rotations and body frames of a motion.

    Args:
        kp: [..., T, 18, 3] human keypoints (m, Z-up).
        fps: frames per second.
        leg: [...] leg length (m); default :func:`leg_length` of ``kp``.

    Returns:
        (features [..., T, 132], H [..., T, 3, 3] heading rotations, B [..., T, 3, 3] body frames).
    """
    leg = leg_length(kp) if leg is None else leg
    yaw = _unwrap(heading(kp))
    H = yaw_matrix(yaw)
    B = trunk_frame(kp)
    C = chest_frame(kp)
    L = leg[..., None, None, None]
    root = kp[..., :1, :]
    rel = kp[..., 1:, :] - root
    local = torch.einsum("...ji,...kj->...ki", H, rel) / L  # Hᵀ v
    body = torch.einsum("...ji,...kj->...ki", B, rel) / L
    mid = (kp[..., K["left_shoulder"], :] + kp[..., K["right_shoulder"], :])[..., None, :] / 2
    arms = torch.einsum("...ji,...kj->...ki", C, kp[..., list(ARM_KEYPOINTS), :] - mid) / L
    vel = _rate(kp[..., 0, :], fps)
    vel_local = torch.einsum("...ji,...j->...i", H, vel) / leg[..., None, None]
    yaw_rate = _rate(yaw[..., None], fps)
    feats = torch.cat([local.flatten(-2), body.flatten(-2), arms.flatten(-2), kp[..., 0, 2:3] / leg[..., None, None],
                       vel_local, yaw_rate, leg[..., None, None].expand(*yaw.shape, 1)], -1)
    return feats, H, B
