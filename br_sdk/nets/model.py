"""The decoder model (paper §3.1, docs/design.md §8): a shared motion representation and per-robot heads.

    features [B, T, F (+ visual)] ─► encoder (per-frame MLP) ─► temporal module (dilated 1-D convolutions over
    a window; causal or centred) ─► u_t ─► trunk (MLP, shared) ─► h_t
        ├─► root-translation branch (shared): Δp_t [3]
        └─► per robot r: root-orientation branch Δo_t [6], DoF branch Δq_t [d_r]
    output = μ_r + residual, μ_r = (p, o, q) learnable, initialised from the robot's nominal pose;
    then ``corrections`` learned correction passes (per robot, :class:`Corrector`): the FK keypoints of the
    current output are compared with the targets, and a small MLP maps (h_t, that residual in the root frame,
    q − μ_q) to a correction of the joints and the root (:func:`decode_robot`).

Root translation is predicted in the human's heading frame H_t and root orientation relative to the human's
body frame B_t; the caller composes them (:func:`compose_root`), which keeps the model invariant to where the
motion happens and which way it faces.
The model knows nothing of files, robots' descriptions or the CLI.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from br_sdk.core.keypoints import KEYPOINTS
from br_sdk.core.rotations import axis_angle_to_matrix, rot6d_to_matrix
from br_sdk.nets.features import NUM_FEATURES

FK = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
"""(root_pos [..., 3] m, root_rot [..., 3, 3], q [..., d] rad) → keypoints [..., 18, 3] m."""


@dataclass
class ModelConfig:
    """Sizes of the shared model. ``dilations`` set the temporal window: receptive field = 1 + 2 Σ d (centred)."""

    features: int = NUM_FEATURES
    visual_features: int = 0
    hidden: int = 256
    head_hidden: int = 256
    dilations: tuple[int, ...] = (1, 2, 4)
    kernel: int = 3
    causal: bool = False
    fps: float = 30.0
    corrections: int = 0
    """Learned correction passes of the robot heads (a head-level setting: an adaptation job may change it)."""
    canonical_body: bool = False
    """The encoder observes the motion retargeted to one canonical body (:func:`br_sdk.nets.features.model_input`; an
    input setting: an adaptation job may turn it on for a shared model pretrained without it)."""
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["dilations"] = list(self.dilations)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        d = dict(d)
        d["dilations"] = tuple(d.get("dilations", (1, 2, 4)))
        return cls(**d)

    @property
    def receptive_field(self) -> int:
        """Frames of context the temporal module sees (past only when causal)."""
        return 1 + (self.kernel - 1) * sum(self.dilations)


class TemporalBlock(nn.Module):
    """Residual dilated 1-D convolution over time; [B, T, C] → [B, T, C] (replicate padding).

    The convolution runs time-major as one matrix product of the k dilated shifts side by side ([B, T, k C] @
    [k C, C]): no transposes between the per-frame layers, and one large product instead of a convolution over a
    transposed tensor (faster on CPU, most in bfloat16). The weights keep ``nn.Conv1d``'s layout."""

    def __init__(self, channels: int, kernel: int, dilation: int, causal: bool) -> None:
        super().__init__()
        self.conv = nn.Conv1d(channels, channels, kernel, dilation=dilation)
        self.norm = nn.LayerNorm(channels)
        span = (kernel - 1) * dilation
        self.pad = (span, 0) if causal else (span // 2, span - span // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        left, right = self.pad
        T, dil = x.shape[1], self.conv.dilation[0]
        xp = torch.cat([x[:, :1].expand(-1, left, -1), x, x[:, -1:].expand(-1, right, -1)], 1)
        shifts = torch.cat([xp[:, i * dil:i * dil + T] for i in range(self.conv.kernel_size[0])], -1)
        w = self.conv.weight  # [C_out, C_in, k] → [C_out, k C_in], tap-major like `shifts`
        y = nn.functional.linear(shifts, w.permute(0, 2, 1).reshape(w.shape[0], -1), self.conv.bias)
        return x + nn.functional.gelu(self.norm(y))


class SharedModel(nn.Module):
    """Encoder + temporal module + trunk + root-translation branch (frozen after pretraining)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c = cfg.hidden
        self.encoder = nn.Sequential(nn.Linear(cfg.features + cfg.visual_features, c), nn.GELU(), nn.Linear(c, c))
        self.temporal = nn.ModuleList(TemporalBlock(c, cfg.kernel, d, cfg.causal) for d in cfg.dilations)
        self.trunk = nn.Sequential(nn.LayerNorm(c), nn.Linear(c, c), nn.GELU(), nn.Linear(c, c), nn.GELU())
        self.root_translation = nn.Linear(c, 3)
        nn.init.zeros_(self.root_translation.weight)
        nn.init.zeros_(self.root_translation.bias)

    def representation(self, feats: torch.Tensor) -> torch.Tensor:
        """[B, T, F] → trunk output h [B, T, hidden]."""
        u = self.encoder(feats)
        for block in self.temporal:
            u = block(u)
        return self.trunk(u)

    def forward(self, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """[B, T, F] → (h [B, T, hidden], Δp [B, T, 3])."""
        h = self.representation(feats)
        return h, self.root_translation(h)


class Corrector(nn.Module):
    """One learned correction pass: (h [.., hidden], residual [.., 18, 3] m in the root frame, q − μ_q [.., d])
    → (Δq [.., d] rad, Δw [.., 3] root rotation vector in the root frame, Δp [.., 3] m in the root frame).

    The last layer starts at zero, so a new pass starts as the identity."""

    RESIDUAL_SCALE = 10.0
    """Input scale of the residual (1/m): 10 cm → 1."""

    def __init__(self, cfg: ModelConfig, dof: int) -> None:
        super().__init__()
        hh = cfg.head_hidden
        self.dof = dof
        self.net = nn.Sequential(nn.Linear(cfg.hidden + 3 * len(KEYPOINTS) + dof, hh), nn.GELU(),
                                 nn.Linear(hh, hh), nn.GELU(), nn.Linear(hh, dof + 6))
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def forward(self, h: torch.Tensor, residual: torch.Tensor, dq: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        z = torch.cat([h, residual.flatten(-2) * self.RESIDUAL_SCALE, dq], -1)
        o = self.net(z)
        return o[..., :self.dof], o[..., self.dof:self.dof + 3], o[..., self.dof + 3:]


class RobotHead(nn.Module):
    """Per-robot branches, the learnable nominal state μ_r = (μ_p [3], μ_o [6], μ_q [d]) and ``cfg.corrections``
    :class:`Corrector` passes."""

    def __init__(self, cfg: ModelConfig, dof: int, mu_p: torch.Tensor, mu_o: torch.Tensor, mu_q: torch.Tensor) -> None:
        super().__init__()
        c, hh = cfg.hidden, cfg.head_hidden
        self.dof = dof
        self.orientation = nn.Sequential(nn.Linear(c, hh), nn.GELU(), nn.Linear(hh, 6))
        self.joints = nn.Sequential(nn.Linear(c, hh), nn.GELU(), nn.Linear(hh, hh), nn.GELU(), nn.Linear(hh, dof))
        for last in (self.orientation[-1], self.joints[-1]):
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)
        self.mu_p = nn.Parameter(mu_p.clone().float())
        self.mu_o = nn.Parameter(mu_o.clone().float())
        self.mu_q = nn.Parameter(mu_q.clone().float())
        self.correctors = nn.ModuleList(Corrector(cfg, dof) for _ in range(cfg.corrections))

    def forward(self, h: torch.Tensor, dp: torch.Tensor) -> dict[str, torch.Tensor]:
        """h [B, T, hidden], Δp [B, T, 3] → {"root_local" [B,T,3], "rot6d" [B,T,6], "q" [B,T,d]}."""
        return {"root_local": self.mu_p + dp, "rot6d": self.mu_o + self.orientation(h), "q": self.mu_q + self.joints(h)}


def compose_root(out: dict[str, torch.Tensor], pelvis_target: torch.Tensor, H: torch.Tensor, B: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """World root pose from the head's frame-relative outputs.

    ``p_t = ŷ_{t,0} + H_t (μ_p + Δp_t)``, ``R_t = B_t · R6(μ_o + Δo_t)``: the translation is an offset in the
    heading frame, the orientation a correction of the human's body frame (hips and pelvis → torso), which the
    robot's root follows up to its waist.

    Args:
        out: a :class:`RobotHead` output.
        pelvis_target: [B, T, 3] the robot-proportioned pelvis target ŷ_0 (m, world).
        H: [B, T, 3, 3] heading rotations.
        B: [B, T, 3, 3] body frames (:func:`br_sdk.nets.features.trunk_frame`).

    Returns:
        (root_pos [B, T, 3] m, root_rot [B, T, 3, 3]).
    """
    pos = pelvis_target + torch.einsum("btij,btj->bti", H, out["root_local"])
    rot = B @ rot6d_to_matrix(out["rot6d"])
    return pos, rot


def decode_robot(head: RobotHead, h: torch.Tensor, dp: torch.Tensor, y: torch.Tensor, H: torch.Tensor,
                 B: torch.Tensor, fk: FK, lower: torch.Tensor, upper: torch.Tensor, residual_grad: bool = False
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The head's output as a world root pose and joints, after its correction passes.

    Each pass evaluates ``fk`` on the current output (joints clamped to [lower, upper]), takes the residual
    r = y − x with its mean over keypoints removed (a root offset is not a pose error), rotates it into the current
    root frame, and adds its :class:`Corrector`'s output: q ← q + Δq, R ← R exp(Δw), p ← p + R Δp.
    With ``residual_grad`` (training) gradients also flow through the residual and q − μ_q into the first pass,
    which then learns an output the pass can correct; without it they reach the first pass through the additive
    path only, and the pass's FK needs no backward.

    Args:
        head: the robot's head; h [B, T, hidden], dp [B, T, 3] the shared model's outputs.
        y: [B, T, 18, 3] robot-proportioned targets (m, world); H, B: [B, T, 3, 3] heading and body frames.
        fk: the robot's keypoint FK; lower, upper: [d] joint limits (finite).

    Returns:
        (root_pos [B, T, 3] m, root_rot [B, T, 3, 3], q [B, T, d] rad, not clamped).
    """
    out = head(h, dp)
    pos, rot = compose_root(out, y[..., 0, :], H, B)
    q = out["q"]
    for corrector in head.correctors:
        with torch.set_grad_enabled(residual_grad and torch.is_grad_enabled()):
            x = fk(pos, rot, torch.maximum(torch.minimum(q, upper), lower))
            r = y - x
            r = torch.einsum("btji,btkj->btki", rot, r - r.mean(-2, keepdim=True))
            dq_in = q - head.mu_q
        dq, dw, dpos = corrector(h, r, dq_in)
        q = q + dq
        pos = pos + torch.einsum("btij,btj->bti", rot, dpos)
        rot = rot @ axis_angle_to_matrix(dw)
    return pos, rot, q
