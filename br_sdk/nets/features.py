"""Human observations for the decoder: the 18 keypoints canonicalised per frame (compiled loops; torch in and out).

Per frame t (docs/design.md §8 default encoder input), with the heading frame H_t = yaw rotation of the body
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
root orientation is predicted relative to B_t (:func:`br_sdk.nets.model.compose_root`).
"""
from __future__ import annotations

import numba as nb
import numpy as np
import torch
import torch.nn.functional as F

from br_sdk.core.keypoints import KEYPOINT_INDEX as K
from br_sdk.human.alignment import Trunk, robot_targets

NUM_FEATURES = 132
_LEGS = ((K["left_hip"], K["left_knee"]), (K["left_knee"], K["left_ankle"]),
         (K["right_hip"], K["right_knee"]), (K["right_knee"], K["right_ankle"]))


CANONICAL_TRUNK = Trunk(0.72, np.zeros(3), np.array([[0.0, 0.787, 0.617], [0.0, -0.787, 0.617]]))
"""The trunk of the body the encoder sees with ``canonical_body``: the built-in generator's (torso keypoint at 72 %
of the pelvis → shoulder-midpoint axis, shoulders 38° above the horizontal from it; medians over its clips), which
the shared model was pretrained on. Real skeletons put the chest elsewhere (docs/targets.md)."""


CANONICAL_LENGTHS = np.array([0.345, 0.212, 0.315, 0.249, 0.084, 0.212, 0.315, 0.249, 0.084,
                              0.081, 0.420, 0.421, 0.143, 0.081, 0.420, 0.421, 0.143])
"""Link lengths (m, :data:`~br_sdk.core.keypoints.LINK_NAMES` order) of the body the encoder sees with
``canonical_body``: the built-in generator's medians."""


def model_input(keypoints: np.ndarray, canonical_body: bool) -> np.ndarray:
    """The keypoints [T, 18, 3] (m) the encoder observes, float32 [T, 18, 3].

    With ``canonical_body`` the motion retargeted to one canonical body: :func:`br_sdk.human.alignment.robot_targets`
    with :data:`CANONICAL_LENGTHS` and :data:`CANONICAL_TRUNK`, the same input whatever the subject's proportions
    and wherever its skeleton puts the chest joint and the shoulders (link directions, the pelvis trajectory scaled
    by the leg ratio, as for a robot). Without it, the keypoints as they are.
    """
    kp = np.asarray(keypoints, dtype=np.float32)
    return robot_targets(kp, CANONICAL_LENGTHS, trunk=CANONICAL_TRUNK) if canonical_body else kp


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


def canonicalise(kp: torch.Tensor, fps: float, leg: torch.Tensor | None = None
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Features, heading rotations and body frames of a motion (compiled, one frame at a time, float64 inside).

    Args:
        kp: [..., T, 18, 3] human keypoints (m, Z-up).
        fps: frames per second.
        leg: [...] leg length (m); default the median over frames of thigh + shank, averaged over both legs (the
            lower middle value for an even frame count).

    Returns:
        (features [..., T, 132], H [..., T, 3, 3] heading rotations, B [..., T, 3, 3] body frames), in ``kp``'s
        dtype.
    """
    lead, T = kp.shape[:-3], kp.shape[-3]
    a = np.ascontiguousarray(kp.detach().cpu().numpy().astype(np.float64).reshape(-1, T, 18, 3))
    legs = np.full(len(a), np.nan) if leg is None else np.asarray(leg.detach().cpu().numpy(), np.float64).reshape(-1)
    out = [_canonical(c, float(fps), float(g), _LEG_INDEX, _ARM_INDEX, _FRAME_INDEX)
           for c, g in zip(a, legs, strict=True)]
    return tuple(torch.from_numpy(np.stack(v).reshape(*lead, T, *v[0].shape[1:])).to(kp.device, kp.dtype)
                 for v in zip(*out, strict=True))


_LEG_INDEX = np.array(_LEGS, np.int64)
_ARM_INDEX = np.array(ARM_KEYPOINTS, np.int64)
_FRAME_INDEX = np.array([K["left_hip"], K["right_hip"], K["left_shoulder"], K["right_shoulder"], K["torso"]], np.int64)


@nb.njit(cache=True, error_model="numpy")
def _unit_frame(lx, ly, lz, ux, uy, uz, out):  # pragma: no cover - compiled
    """:func:`_frame` of one left (l) and approximate up (u) vector into out [3, 3] (normalised with a 1e-12
    floor, as F.normalize)."""
    n = max(np.sqrt(lx * lx + ly * ly + lz * lz), 1e-12)
    lx, ly, lz = lx / n, ly / n, lz / n
    d = ux * lx + uy * ly + uz * lz
    ux, uy, uz = ux - d * lx, uy - d * ly, uz - d * lz
    n = max(np.sqrt(ux * ux + uy * uy + uz * uz), 1e-12)
    ux, uy, uz = ux / n, uy / n, uz / n
    out[0, 0], out[1, 0], out[2, 0] = ly * uz - lz * uy, lz * ux - lx * uz, lx * uy - ly * ux
    out[0, 1], out[1, 1], out[2, 1] = lx, ly, lz
    out[0, 2], out[1, 2], out[2, 2] = ux, uy, uz


@nb.njit(cache=True, error_model="numpy")
def _canonical(kp, fps, leg, legs, arms, idx):  # pragma: no cover - compiled
    """:func:`canonicalise` of one motion kp [T, 18, 3] (``leg`` NaN: from the motion; idx: left hip, right hip,
    left shoulder, right shoulder, torso)."""
    T = kp.shape[0]
    lh, rh, ls, rs, torso = idx[0], idx[1], idx[2], idx[3], idx[4]
    if np.isnan(leg):
        seg = np.empty(T)
        leg = 0.0
        for i in range(len(legs)):
            for t in range(T):
                a, b = legs[i, 0], legs[i, 1]
                seg[t] = np.sqrt((kp[t, b, 0] - kp[t, a, 0]) ** 2 + (kp[t, b, 1] - kp[t, a, 1]) ** 2
                                 + (kp[t, b, 2] - kp[t, a, 2]) ** 2)
            leg += np.sort(seg)[(T - 1) // 2]  # the lower middle value, as torch.median
        leg /= 2
    yaw = np.empty(T)
    for t in range(T):  # heading: forward = left × up (+z) from hips and shoulders
        lx = kp[t, lh, 0] - kp[t, rh, 0] + kp[t, ls, 0] - kp[t, rs, 0]
        ly = kp[t, lh, 1] - kp[t, rh, 1] + kp[t, ls, 1] - kp[t, rs, 1]
        yaw[t] = np.arctan2(-lx, ly)
    for t in range(1, T):  # unwrapped
        d = yaw[t] - yaw[t - 1]
        yaw[t] = yaw[t - 1] + ((d + np.pi) % (2 * np.pi) - np.pi)
    H = np.zeros((T, 3, 3))
    B = np.empty((T, 3, 3))
    C = np.empty((3, 3))
    mid = np.empty(3)
    feats = np.empty((T, 132))
    for t in range(T):
        c, s = np.cos(yaw[t]), np.sin(yaw[t])
        H[t, 0, 0], H[t, 0, 1], H[t, 1, 0], H[t, 1, 1], H[t, 2, 2] = c, -s, s, c, 1.0
        _unit_frame(kp[t, lh, 0] - kp[t, rh, 0], kp[t, lh, 1] - kp[t, rh, 1], kp[t, lh, 2] - kp[t, rh, 2],
                    kp[t, torso, 0] - kp[t, 0, 0], kp[t, torso, 1] - kp[t, 0, 1], kp[t, torso, 2] - kp[t, 0, 2], B[t])
        for k in range(3):
            mid[k] = 0.5 * (kp[t, ls, k] + kp[t, rs, k])
        _unit_frame(kp[t, ls, 0] - kp[t, rs, 0], kp[t, ls, 1] - kp[t, rs, 1], kp[t, ls, 2] - kp[t, rs, 2],
                    mid[0] - kp[t, torso, 0], mid[1] - kp[t, torso, 1], mid[2] - kp[t, torso, 2], C)
        for j in range(1, 18):
            r0, r1, r2 = kp[t, j, 0] - kp[t, 0, 0], kp[t, j, 1] - kp[t, 0, 1], kp[t, j, 2] - kp[t, 0, 2]
            for i in range(3):
                feats[t, 3 * (j - 1) + i] = (H[t, 0, i] * r0 + H[t, 1, i] * r1 + H[t, 2, i] * r2) / leg
                feats[t, 51 + 3 * (j - 1) + i] = (B[t, 0, i] * r0 + B[t, 1, i] * r1 + B[t, 2, i] * r2) / leg
        for a in range(len(arms)):
            r0, r1, r2 = kp[t, arms[a], 0] - mid[0], kp[t, arms[a], 1] - mid[1], kp[t, arms[a], 2] - mid[2]
            for i in range(3):
                feats[t, 102 + 3 * a + i] = (C[0, i] * r0 + C[1, i] * r1 + C[2, i] * r2) / leg
        feats[t, 126] = kp[t, 0, 2] / leg
        feats[t, 131] = leg
    for t in range(T):  # root velocity and yaw rate: central differences, reflected at the ends, 0 for one frame
        t0, t1 = max(t - 1, 0), min(t + 1, T - 1)
        # the ends use 2 x_end − x_next beyond them: twice the one-sided difference, over two frames
        f = 0.0 if T < 2 else (fps / 2 if t1 - t0 == 2 else fps)
        v0, v1, v2 = ((kp[t1, 0, 0] - kp[t0, 0, 0]) * f, (kp[t1, 0, 1] - kp[t0, 0, 1]) * f,
                      (kp[t1, 0, 2] - kp[t0, 0, 2]) * f)
        w = (yaw[t1] - yaw[t0]) * f
        for i in range(3):
            feats[t, 127 + i] = (H[t, 0, i] * v0 + H[t, 1, i] * v1 + H[t, 2, i] * v2) / leg
        feats[t, 130] = w
    return feats, H, B
