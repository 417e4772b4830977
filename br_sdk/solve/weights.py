"""The weights every keypoint solve shares: the IK oracle (:class:`br_sdk.retargeting.ik.IKOptions` extends
:class:`TaskWeights`) and the compiled Gauss-Newton step (:class:`Weights`, float64 arrays the kernel reads)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from br_sdk.core.keypoints import END_EFFECTORS
from br_sdk.robots.embodiment import Embodiment

MARQUARDT = 1e-2
"""λ: Levenberg-Marquardt damping, relative to diag(Jᵀ W J)."""
EPS = 1e-6
"""ε: an absolute diagonal term that keeps the normal equations positive definite."""


@dataclass(frozen=True)
class TaskWeights:
    """Task weights of the keypoint solves (per metre of keypoint error; posture per radian).

    Attributes:
        keypoint_weight: w_j for the 14 body keypoints.
        end_effector_weight: w_j for the hands and feet (:data:`~br_sdk.core.keypoints.END_EFFECTORS`).
        posture_weight: w_post, towards the nominal joint angles (resolves redundancy).
    """

    keypoint_weight: float = 1.0
    end_effector_weight: float = 2.0
    posture_weight: float = 0.01

    def keypoint_weights(self) -> np.ndarray:
        """float64 [18]: w_j per keypoint (not squared)."""
        w = np.full(18, float(self.keypoint_weight))
        w[list(END_EFFECTORS)] = self.end_effector_weight
        return w


@dataclass(frozen=True)
class Weights:
    """The Gauss-Newton step's weights for one robot (the IK oracle's task weights, :class:`TaskWeights`), float64."""

    w: np.ndarray  # [18] squared keypoint weights
    posture: float  # w_post²
    q_nom: np.ndarray  # [d] rad
    lo: np.ndarray  # [d] clamp bounds (rad / m)
    hi: np.ndarray
    marquardt: float = MARQUARDT
    eps: float = EPS

    @classmethod
    def of(cls, emb: Embodiment, options: TaskWeights | None = None) -> Weights:
        opt = options or TaskWeights()
        w = opt.keypoint_weights()  # task weights act on residuals, as in the IK: squared in the cost
        lo, hi = (v.numpy().astype(np.float64) for v in emb.clamp_bounds())
        return cls(w**2, float(opt.posture_weight) ** 2, emb.nominal_dof(), lo, hi)
