"""Morphology alignment (paper eq. 4) and rigid Procrustes alignment.

Numpy functions (float32 in/out at the API boundary; their per-frame loops compiled with numba):

- :func:`human_link_lengths`: ℓ^(h) [17] of a subject from their own motion (median link length over frames).
- :func:`align_morphology`: robot-proportioned targets ``y0 = a0``, ``y_j = y_π(j) + ℓr_j / ℓh_j (a_j − a_π(j))``.
- :class:`Trunk` / :func:`conform_trunk`: a robot's rigid trunk (torso keypoint's fraction of the pelvis →
  shoulder-midpoint axis, shoulder directions) and source keypoints given that trunk before eq. 4.
- :func:`procrustes_align`: per-frame Kabsch (rotation + translation, no scale, det = +1) of x onto y.
- :func:`robot_targets` (``targets="conformed"``, the default) and :func:`paper_targets` (``targets="paper"``): the
  two target conventions (:data:`TARGET_CONVENTIONS`).

Torch versions (differentiable, for the training losses) have a ``_torch`` suffix; torch is imported inside
them only, so ``import br_sdk.human.alignment`` does not import torch.

Links are indexed like :data:`br_sdk.core.keypoints.LINK_NAMES`: link ``j − 1`` is (π(j), j) for keypoint j = 1…17.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba as nb
import numpy as np

from br_sdk.core.errors import MotionError
from br_sdk.core.geometry import kabsch, kabsch_torch
from br_sdk.core.keypoints import KEYPOINTS, LINK_NAMES, PARENTS

if TYPE_CHECKING:
    import torch

NUM_LINKS = len(LINK_NAMES)
MIN_LINK_LENGTH = 1e-6
"""Metres; a human link shorter than this cannot be scaled (MotionError)."""


_PARENT_INDEX = np.array(PARENTS[1:])


def link_vectors(keypoints: np.ndarray) -> np.ndarray:
    """[..., 18, 3] → [..., 17, 3]: a_j − a_π(j) for j = 1…17."""
    kp = np.asarray(keypoints)
    return kp[..., 1:, :] - np.take(kp, _PARENT_INDEX, axis=-2)


def human_link_lengths(keypoints: np.ndarray) -> np.ndarray:
    """ℓ^(h): median over frames of each link length.

    Args:
        keypoints: [T, 18, 3] metres (NaN frames are ignored per link).

    Returns:
        float32 [17] metres, in :data:`~br_sdk.core.keypoints.LINK_NAMES` order.
    """
    lengths = _link_lengths(np.ascontiguousarray(np.asarray(keypoints, dtype=np.float64).reshape(-1, 18, 3)),
                            _PARENT_INDEX)
    median = np.median if np.isfinite(lengths).all() else np.nanmedian  # nanmedian is several times slower
    return median(lengths, axis=0).astype(np.float32)


@nb.njit(cache=True, error_model="numpy")
def _link_lengths(a, parent):  # pragma: no cover - compiled
    """[T, 18, 3] → [T, 17] link lengths ‖a_j − a_π(j)‖."""
    out = np.empty((len(a), 17))
    for t in range(len(a)):
        for j in range(1, 18):
            p = parent[j - 1]
            out[t, j - 1] = np.sqrt((a[t, j, 0] - a[t, p, 0]) ** 2 + (a[t, j, 1] - a[t, p, 1]) ** 2
                                    + (a[t, j, 2] - a[t, p, 2]) ** 2)
    return out


def robot_lengths_array(robot_lengths: Sequence[float] | np.ndarray | Mapping[str, float]) -> np.ndarray:
    """A [17] array or a dict keyed by LINK_NAMES (all 17 required) → float64 [17]."""
    if isinstance(robot_lengths, Mapping):
        missing = [n for n in LINK_NAMES if n not in robot_lengths]
        unknown = [n for n in robot_lengths if n not in LINK_NAMES]
        if missing or unknown:
            raise MotionError(f"robot lengths: missing {missing}, unknown {unknown}", field="robot_lengths",
                              fix=f"key the lengths by {', '.join(LINK_NAMES)}")
        return np.array([float(robot_lengths[n]) for n in LINK_NAMES])
    return _lengths(robot_lengths, "robot")


def _lengths(lengths: Sequence[float] | np.ndarray, who: str) -> np.ndarray:
    """``lengths`` as float64 [17] (metres, one a link of LINK_NAMES); another shape is a MotionError naming
    ``{who}_lengths`` (``who``: "robot" or "human")."""
    arr = np.asarray(lengths, dtype=np.float64)
    if arr.shape != (NUM_LINKS,):
        raise MotionError(f"{who} lengths must have shape [{NUM_LINKS}], got {list(arr.shape)}",
                          field=f"{who}_lengths")
    return arr


def align_morphology(keypoints: np.ndarray, robot_lengths: Sequence[float] | np.ndarray | Mapping[str, float],
                     human_lengths: np.ndarray | None = None) -> np.ndarray:
    """Robot-proportioned targets y (paper eq. 4).

    ``y_{t,0} = a_{t,0}``; ``y_{t,j} = y_{t,π(j)} + (ℓr_j / ℓh_j) (a_{t,j} − a_{t,π(j)})``, from the pelvis outward.

    Args:
        keypoints: a, [T, 18, 3] (or [18, 3]) metres.
        robot_lengths: ℓ^(r), [17] or dict keyed by LINK_NAMES, metres.
        human_lengths: ℓ^(h) [17] metres; default :func:`human_link_lengths` of ``keypoints``.

    Returns:
        y, float32, same shape as ``keypoints``.
    """
    a = np.asarray(keypoints, dtype=np.float64)
    lh = human_link_lengths(a.reshape(-1, 18, 3)).astype(np.float64) if human_lengths is None else human_lengths
    return _proportioned(a, robot_lengths_array(robot_lengths), lh, a[..., 0, :]).astype(np.float32)


def _proportioned(a: np.ndarray, lr: np.ndarray, lh: np.ndarray, root: np.ndarray) -> np.ndarray:
    """Eq. 4 from a given root trajectory: ``y_0 = root``, ``y_j = y_π(j) + (ℓr_j / ℓh_j)(a_j − a_π(j))``, float64
    [..., 18, 3]; a zero-length human link is a MotionError."""
    lh = _lengths(lh, "human")
    short = [LINK_NAMES[i] for i in np.flatnonzero(~(lh > MIN_LINK_LENGTH))]
    if short:
        raise MotionError(f"human link(s) {', '.join(short)} have zero length; they cannot be scaled",
                          field="human_lengths", fix="check the keypoint mapping of the source skeleton")
    flat = np.ascontiguousarray(a.reshape(-1, 18, 3))
    r = np.ascontiguousarray(np.broadcast_to(root, (*a.shape[:-2], 3)).reshape(-1, 3), dtype=np.float64)
    return _scaled_chain(r, flat, lr / lh, _PARENT_INDEX).reshape(a.shape)


@nb.njit(cache=True, error_model="numpy")
def _scaled_chain(root, a, ratio, parent):  # pragma: no cover - compiled
    y = np.empty_like(a)
    for t in range(len(a)):
        for c in range(3):
            y[t, 0, c] = root[t, c]
        for j in range(1, 18):
            p = parent[j - 1]
            for c in range(3):
                y[t, j, c] = y[t, p, c] + ratio[j - 1] * (a[t, j, c] - a[t, p, c])
    return y


def procrustes_align(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Per-frame rigid alignment of x onto y (Kabsch: rotation + translation, no scale, proper rotation).

    Args:
        x: [T, N, 3] (or [N, 3]) points to move (robot keypoints).
        y: same shape, targets.

    Returns:
        float32, same shape: ``R_t x_t + t_t`` with (R_t, t_t) minimising Σ_j ‖R_t x_{t,j} + t_t − y_{t,j}‖².
    """
    r, t = kabsch(x, y)
    out = np.einsum("...ij,...nj->...ni", r, np.asarray(x, dtype=np.float64)) + t[..., None, :]
    return out.astype(np.float32)


# --- torch ------------------------------------------------------------------------------------------------

def align_morphology_torch(keypoints: torch.Tensor, robot_lengths: torch.Tensor,
                           human_lengths: torch.Tensor | None = None) -> torch.Tensor:
    """Torch version of :func:`align_morphology` (differentiable in keypoints and lengths).

    Args:
        keypoints: [..., 18, 3]; robot_lengths: [17] (or broadcastable [..., 17]);
        human_lengths: [17] / [..., 17]; default: median over all leading dims of the link lengths (as numpy).

    Returns:
        y [..., 18, 3].
    """
    import torch

    parents = list(PARENTS[1:])
    vec = keypoints[..., 1:, :] - keypoints[..., parents, :]
    if human_lengths is None:
        human_lengths = vec.norm(dim=-1).reshape(-1, NUM_LINKS).quantile(0.5, dim=0)
    ratio = (robot_lengths / human_lengths.clamp_min(MIN_LINK_LENGTH))[..., None]
    vec = vec * ratio
    out = [keypoints[..., 0, :]]
    for j in range(1, 18):
        out.append(out[PARENTS[j]] + vec[..., j - 1, :])
    return torch.stack(out, dim=-2)


def procrustes_align_torch(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Torch version of :func:`procrustes_align`: [..., N, 3] x aligned onto y (differentiable through the SVD;
    gradients are ill-defined only for degenerate, e.g. collinear, point sets)."""
    r = kabsch_torch(x, y)
    return (x - x.mean(dim=-2, keepdim=True)) @ r.transpose(-1, -2) + y.mean(dim=-2, keepdim=True)


LEG_LINKS = tuple(LINK_NAMES.index(n) for n in ("left_knee", "left_ankle", "right_knee", "right_ankle"))
"""Thigh and shank links (indices into LINK_NAMES): the leg length that scales the root trajectory."""


def leg_scale(robot_lengths: np.ndarray, human_lengths: np.ndarray) -> float:
    """s = Σ ℓ^(r)_leg / Σ ℓ^(h)_leg over both thighs and shanks (dimensionless)."""
    lr = robot_lengths_array(robot_lengths)
    lh = np.asarray(human_lengths, dtype=np.float64)
    return float(lr[list(LEG_LINKS)].sum() / lh[list(LEG_LINKS)].sum())


TORSO = KEYPOINTS.index("torso")
SHOULDERS = (KEYPOINTS.index("left_shoulder"), KEYPOINTS.index("right_shoulder"))
ARM_SLICES = tuple(slice(KEYPOINTS.index(f"{side}_shoulder"), KEYPOINTS.index(f"{side}_hand") + 1)
                   for side in ("left", "right"))
"""Shoulder, elbow, wrist and hand of each arm: consecutive in the keypoint contract."""


def trunk_fraction(keypoints: np.ndarray) -> float:
    """Where the torso keypoint of one pose [18, 3] sits along the trunk axis: the projection of torso − pelvis
    on the pelvis → shoulder-midpoint axis, as a fraction of that axis (dimensionless; 2/3 for auto specs)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    axis = kp[list(SHOULDERS)].mean(axis=0) - kp[0]
    return float((kp[TORSO] - kp[0]) @ axis / (axis @ axis))


def trunk_axes(keypoints: np.ndarray) -> np.ndarray:
    """[..., 18, 3] → [..., 3, 3] trunk frame, columns (forward, left, up): up = pelvis → shoulder midpoint,
    left = right → left shoulder orthogonalised to up, forward = left × up."""
    kp = np.asarray(keypoints, dtype=np.float64)
    left, right = kp[..., SHOULDERS[0], :], kp[..., SHOULDERS[1], :]
    up = 0.5 * (left + right) - kp[..., 0, :]
    up = up / np.linalg.norm(up, axis=-1, keepdims=True)
    lat = left - right
    lat = lat - (lat * up).sum(-1, keepdims=True) * up
    lat = lat / np.linalg.norm(lat, axis=-1, keepdims=True)
    return np.stack([np.cross(lat, up), lat, up], axis=-1)


@dataclass(frozen=True)
class Trunk:
    """A robot's rigid trunk as seen by its keypoints at the nominal pose (:meth:`from_keypoints`).

    ``fraction``: :func:`trunk_fraction`; ``torso_offset`` [3]: the torso keypoint's offset from its point on the
    trunk axis, in the :func:`trunk_axes` frame and in units of the axis length (zero for auto specs);
    ``shoulder_dirs`` [2, 3]: unit torso → left / right shoulder directions in the :func:`trunk_axes` frame.
    """

    fraction: float
    torso_offset: np.ndarray
    shoulder_dirs: np.ndarray

    @classmethod
    def from_keypoints(cls, keypoints: np.ndarray) -> Trunk:
        """The trunk of one pose [18, 3] (m), e.g. a robot's nominal keypoints."""
        kp = np.asarray(keypoints, dtype=np.float64)
        frame = trunk_axes(kp)
        f = trunk_fraction(kp)
        axis = kp[list(SHOULDERS)].mean(axis=0) - kp[0]
        offset = (kp[TORSO] - kp[0] - f * axis) @ frame / np.linalg.norm(axis)
        vec = kp[list(SHOULDERS)] - kp[TORSO]
        return cls(f, offset, (vec / np.linalg.norm(vec, axis=-1, keepdims=True)) @ frame)


def conform_trunk(keypoints: np.ndarray, trunk: Trunk) -> np.ndarray:
    """Source keypoints with the robot's trunk geometry, for eq. 4.

    Where a skeleton puts its chest joint varies (55 %–90 % of the way from the pelvis to the shoulders; robots'
    is at 2/3) and human shoulders are wider or narrower for their trunk height than a robot's. Eq. 4 copies the
    torso → shoulder directions, so either mismatch moves every arm target off what the robot's rigid trunk can
    reach. Here the torso keypoint is moved to ``a_pelvis + f (a_shoulder_mid − a_pelvis) + ‖a_shoulder_mid −
    a_pelvis‖ R o`` and each shoulder to ``a_torso + ‖a_shoulder − a_torso‖ R u``, with R the source's
    :func:`trunk_axes`, f, o and u the robot's fraction, torso offset and shoulder direction; elbow, wrist and hand
    move with their shoulder (arm link vectors unchanged). The pelvis, the legs, the trunk's orientation and every
    arm's direction are the source's.

    Args:
        keypoints: [..., 18, 3] metres.
        trunk: the robot's :class:`Trunk`.

    Returns:
        float64 [..., 18, 3].
    """
    a = np.array(keypoints, dtype=np.float64)
    flat = np.ascontiguousarray(a.reshape(-1, 18, 3))
    _conform(flat, float(trunk.fraction), np.asarray(trunk.torso_offset, np.float64),
             np.asarray(trunk.shoulder_dirs, np.float64), TORSO, SHOULDERS[0], SHOULDERS[1],
             np.array([[s.start, s.stop] for s in ARM_SLICES], np.int64))
    return flat.reshape(a.shape)


@nb.njit(cache=True, error_model="numpy")
def _conform(a, fraction, offset, dirs, torso, left, right, arms):  # pragma: no cover - compiled
    """:func:`conform_trunk` in place on a [T, 18, 3], one frame at a time (the frame and the axis from the source's
    shoulders and pelvis; each arm moves with its shoulder)."""
    F = np.empty((3, 3))  # columns forward, left, up
    ax = np.empty(3)
    for t in range(len(a)):
        n2 = 0.0
        for c in range(3):
            ax[c] = 0.5 * (a[t, left, c] + a[t, right, c]) - a[t, 0, c]
            n2 += ax[c] * ax[c]
        length = np.sqrt(n2)
        dot = 0.0
        for c in range(3):
            F[c, 2] = ax[c] / length
            F[c, 1] = a[t, left, c] - a[t, right, c]
            dot += F[c, 1] * F[c, 2]
        n2 = 0.0
        for c in range(3):
            F[c, 1] -= dot * F[c, 2]
            n2 += F[c, 1] * F[c, 1]
        n = np.sqrt(n2)
        for c in range(3):
            F[c, 1] /= n
        F[0, 0] = F[1, 1] * F[2, 2] - F[2, 1] * F[1, 2]
        F[1, 0] = F[2, 1] * F[0, 2] - F[0, 1] * F[2, 2]
        F[2, 0] = F[0, 1] * F[1, 2] - F[1, 1] * F[0, 2]
        for c in range(3):
            a[t, torso, c] = (a[t, 0, c] + fraction * ax[c]
                              + length * (F[c, 0] * offset[0] + F[c, 1] * offset[1] + F[c, 2] * offset[2]))
        for k in range(len(arms)):
            s = arms[k, 0]
            n2 = 0.0
            for c in range(3):
                n2 += (a[t, s, c] - a[t, torso, c]) ** 2
            n = np.sqrt(n2)
            for c in range(3):
                shift = (a[t, torso, c] + n * (F[c, 0] * dirs[k, 0] + F[c, 1] * dirs[k, 1] + F[c, 2] * dirs[k, 2])
                         - a[t, s, c])
                for j in range(s, arms[k, 1]):
                    a[t, j, c] += shift


def robot_targets(keypoints: np.ndarray, robot_lengths: Sequence[float] | np.ndarray | Mapping[str, float],
                  human_lengths: np.ndarray | None = None, *, scale_root: bool = True,
                  trunk: Trunk | None = None) -> np.ndarray:
    """Robot-proportioned targets in the world frame, float32 [T, 18, 3] metres.

    With ``trunk`` (the robot's) the source keypoints first get the robot's trunk geometry (:func:`conform_trunk`);
    ``human_lengths`` (when given) must then come from the conformed keypoints.
    Then ``y = align_morphology(a, ℓ^(r))`` (paper eq. 4), then with ``scale_root`` the pelvis trajectory is scaled to
    the robot's size so that its feet reach the ground and its steps match its legs:
    ``y_t ← y_t − y_{t,0} + p_t`` with ``p_t^z = s a_{t,0}^z`` and
    ``p_t^{xy} = a_{0,0}^{xy} + s (a_{t,0}^{xy} − a_{0,0}^{xy})``, ``s`` = :func:`leg_scale`; finally one vertical
    shift for the whole clip keeps the feet at the human's ground height (the median over frames of the lower
    foot keypoint's z is the human's), since the robot's leg links do not all scale by exactly ``s``.
    """
    a = np.asarray(keypoints, dtype=np.float64)
    if trunk is not None:
        a = conform_trunk(a, trunk)
    lh = human_link_lengths(a) if human_lengths is None else np.asarray(human_lengths)
    lr = robot_lengths_array(robot_lengths)
    root = a[:, 0].copy()
    if scale_root:
        s = leg_scale(lr, lh)
        root[:, :2] = root[0, :2] + s * (root[:, :2] - root[0, :2])
        root[:, 2] *= s
    y = _proportioned(a, lr, lh, root)
    if not scale_root:
        return y.astype(np.float32)
    feet = [KEYPOINTS.index("left_foot"), KEYPOINTS.index("right_foot")]
    y[..., 2] += np.median(a[:, feet, 2].min(-1)) - np.median(y[:, feet, 2].min(-1))
    return y.astype(np.float32)


TARGET_CONVENTIONS = ("conformed", "paper")
"""``"conformed"``: :func:`robot_targets` with the robot's trunk (:func:`conform_trunk`; the pelvis keypoint is the
hip midpoint). ``"paper"``: :func:`paper_targets` (eq. 4 on the source joints as they are, pelvis = the source's
root joint)."""


def check_convention(targets: str) -> str:
    """``targets`` if it is one of :data:`TARGET_CONVENTIONS`, else a MotionError naming them."""
    if targets not in TARGET_CONVENTIONS:
        raise MotionError(f"unknown target convention {targets!r}", field="targets",
                          fix=f"use one of: {', '.join(TARGET_CONVENTIONS)}")
    return targets


def paper_keypoints(keypoints: np.ndarray, root: np.ndarray | None = None) -> np.ndarray:
    """The paper's human keypoints a: the 18 keypoints with the pelvis replaced by the source's own root joint.

    Args:
        keypoints: [T, 18, 3] metres (the pelvis keypoint is the hip midpoint for BVH and SMPL sources).
        root: [T, 3] metres, the source's pelvis/root joint (:attr:`HumanMotion.root`); None keeps the pelvis
            keypoint (sources whose pelvis keypoint already is their root, e.g. the generator's).

    Returns:
        float64 [T, 18, 3].
    """
    a = np.array(keypoints, dtype=np.float64)
    if root is not None:
        r = np.asarray(root, dtype=np.float64)
        if r.shape != (*a.shape[:-2], 3):
            raise MotionError(f"root must have shape {[*a.shape[:-2], 3]}, got {list(r.shape)}", field="root")
        a[..., 0, :] = r
    return a


def paper_targets(keypoints: np.ndarray, robot_lengths: Sequence[float] | np.ndarray | Mapping[str, float],
                  root: np.ndarray | None = None, human_lengths: np.ndarray | None = None, *,
                  scale_root: bool = True) -> np.ndarray:
    """The paper's targets: eq. 4 on the source joints as they are, float32 [T, 18, 3] metres.

    ``a`` = :func:`paper_keypoints` (pelvis = the source's root joint), ``ℓ^(h)`` = :func:`human_link_lengths` of
    ``a`` (median over frames), ``y_0 = a_0``, ``y_j = y_π(j) + ℓr_j / ℓh_j (a_j − a_π(j))``; no trunk is conformed.
    With ``scale_root`` every frame is then translated as a whole so that its pelvis follows the leg-scaled root
    trajectory of :func:`robot_targets` (feet on the ground, steps the robot's size): a per-frame translation, so
    MAMPJPE (per-frame Procrustes), TDE and EDE (directions) are the same as with ``y_0 = a_0``.
    """
    a = paper_keypoints(keypoints, root)
    if a.ndim != 3:
        a = a.reshape(-1, 18, 3)
    lh = human_link_lengths(a).astype(np.float64) if human_lengths is None else np.asarray(human_lengths)
    lr = robot_lengths_array(robot_lengths)
    y = _proportioned(a, lr, lh, a[:, 0])
    if not scale_root:
        return y.astype(np.float32)
    s = leg_scale(lr, lh)
    p = a[:, 0].copy()
    p[:, :2] = p[0, :2] + s * (p[:, :2] - p[0, :2])
    p[:, 2] *= s
    y += (p - a[:, 0])[:, None, :]
    feet = [KEYPOINTS.index("left_foot"), KEYPOINTS.index("right_foot")]
    y[..., 2] += np.median(a[:, feet, 2].min(-1)) - np.median(y[:, feet, 2].min(-1))
    return y.astype(np.float32)
