"""Decoders: loading a robot's decoder bundle (by name or path), installing one, and inference.

The bundle file — its format, integrity hash, reading and writing — is :mod:`br_sdk.retargeting.bundle`
(docs/packaging.md); its names are re-exported here. A bundle carries, beside the weights, what decoding needs:
the robot's spec, a mesh-free kinematic model and its limits, so it decodes where its robot is not registered or its
description files are absent. Legacy-format bundles load only with ``allow_legacy=True``.

:meth:`Decoder.decode` accepts motion at any frame rate and of any length: it resamples to the model's rate, decodes
its frames in batched passes over blocks of :data:`br_sdk.core.timeseries.CHUNK_FRAMES` (each with the temporal
module's receptive field as context, so the result is that of one pass; each correction pass evaluates the robot's
compiled FK once per block), takes :data:`KEYFRAME_STEPS` Gauss-Newton steps on the keypoints at every
:data:`KEYFRAME_EVERY`-th frame (:func:`br_sdk.retargeting.polish.keyframe_polish`), and resamples the result back
to the motion's frame rate. With planted feet (``decode(..., plant_feet=True)``, the default) as many steps follow
on every frame over the keypoints and the support soles together, then each support leg alone where that left it
short (:func:`br_sdk.retargeting.planted.plant_keyframes`): the decoder's own output stands flat on its
support soles, so the planted-feet stage keeps those frames (:func:`br_sdk.retargeting.planted.already_planted`).
"""
from __future__ import annotations

import copy
import json
import platform
import tempfile
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeGuard, TypeVar, cast

import numpy as np
import torch
import yaml

from br_sdk.core import paths
from br_sdk.core.device import check_device, decoding_device
from br_sdk.core.errors import AssetError, SpecError
from br_sdk.core.io import atomic_write_bytes
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.core.rotations import (
    continuous_quaternions,
    matrix_to_6d,
    matrix_to_wxyz,
    quat_to_matrix,
    rot6d_to_matrix,
    smooth_quaternions,
)
from br_sdk.core.timeseries import blocks, natural_cubic_spline, smooth
from br_sdk.human.loader import resample
from br_sdk.nets.features import NUM_FEATURES, canonicalise, model_input, trunk_frame
from br_sdk.nets.model import ModelConfig, RobotHead, SharedModel, TemporalBlock, decode_robot
from br_sdk.retargeting.bundle import (
    DECODER_FORMATS,
    DecoderError,
    check_bundle_bytes,
    inside,
    is_robot_name,
    read_bundle,
)
from br_sdk.retargeting.bundle import FORMAT as FORMAT
from br_sdk.retargeting.bundle import LEGACY_FORMATS as LEGACY_FORMATS
from br_sdk.retargeting.bundle import SHARED_FORMAT as SHARED_FORMAT
from br_sdk.retargeting.bundle import check_robot_name as check_robot_name
from br_sdk.retargeting.bundle import save_bundle as save_bundle
from br_sdk.retargeting.bundle import tensors_sha256 as tensors_sha256
from br_sdk.retargeting.choices import KEYFRAME_EVERY as KEYFRAME_EVERY
from br_sdk.retargeting.choices import KEYFRAME_STEPS as KEYFRAME_STEPS
from br_sdk.retargeting.choices import PRECISIONS as PRECISIONS
from br_sdk.retargeting.choices import VARIANTS as VARIANTS
from br_sdk.retargeting.planted import plant_keyframes
from br_sdk.retargeting.planted import schedule as plant_schedule
from br_sdk.retargeting.polish import keyframe_polish
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.registry import discover, get_robot
from br_sdk.robots.spec import ROBOT_NAME as ROBOT_NAME
from br_sdk.robots.spec import EmbodimentSpec
from br_sdk.robots.standalone import StandaloneEmbodiment
from br_sdk.solve.kernels import CompiledFK
from br_sdk.solve.weights import Weights

DECODERS_DIR = paths.REGISTRY_DIR / "decoders"
"""The shipped decoders (package data); the user's installed ones are under :func:`br_sdk.core.paths.user_decoders`."""
SHARED_BUNDLE = DECODERS_DIR / "shared" / "shared.safetensors"


class BF16Block(torch.nn.Module):
    """A copy of a layer stack (``nn.Sequential``) computing in bfloat16 throughout, float32 in and out."""

    def __init__(self, block: torch.nn.Module) -> None:
        super().__init__()
        self.block = copy.deepcopy(block).to(torch.bfloat16)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x.to(torch.bfloat16)).float()


ModuleT = TypeVar("ModuleT", bound=torch.nn.Module)
"""A module type kept by the precision copies (they modify a deep copy of the module they are given)."""


def bf16_blocks(module: ModuleT) -> ModuleT:
    """A copy of ``module`` whose ``nn.Sequential`` layer stacks are :class:`BF16Block` (the activations between
    their layers stay bfloat16; parameters outside them, e.g. the head's nominal state, stay float32)."""
    out = copy.deepcopy(module)
    for parent in list(out.modules()):
        for name, child in parent.named_children():
            if isinstance(child, torch.nn.Sequential):
                setattr(parent, name, BF16Block(child))
    return out


def native_bf16() -> bool:
    """Whether this CPU has bfloat16 matrix instructions (AMX tiles or AVX-512 BF16) that torch uses: an ATen
    capability capped below AVX-512 (``ATEN_CPU_CAPABILITY=avx2``, as on an AVX2-only CPU) counts as none."""
    if torch.backends.cpu.get_cpu_capability() in ("DEFAULT", "AVX2"):
        return False
    cpu = torch.cpu
    checks = [getattr(cpu, n, None) for n in ("_is_amx_tile_supported", "_is_avx512_bf16_supported")]
    return any(bool(f()) for f in checks if f is not None)


INT8_ENGINE = "fbgemm"
"""PyTorch's quantised engine of the int8 layers (fbgemm: x86 kernels for AVX2 and AVX-512)."""
INT8_FLOAT_LAYERS = ("encoder.0", "trunk.", "correctors.")
"""Layers (name prefixes in the shared model or the head) that stay float32 in the int8 path: the first encoder
layer (raw features of mixed scales), the trunk (its output feeds every branch) and the correction passes (their
inputs are small residuals). With them quantised too the decoder's jitter rose above the IK's on generated motion
(``docs/hardware.md``)."""


def _quantize_dynamic():
    """``torch.ao.quantization.quantize_dynamic`` and its per-channel qconfig, or None where this torch lacks them
    (the eager quantisation API is deprecated upstream)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from torch.ao.quantization import per_channel_dynamic_qconfig, quantize_dynamic
    except ImportError:
        return None
    return quantize_dynamic, per_channel_dynamic_qconfig


def int8_available() -> bool:
    """Whether the int8 layers can run here: an x86-64 CPU with at least AVX2 (torch's ATen capability) and a torch
    with the fbgemm engine and the eager dynamic-quantisation API."""
    return (platform.machine().lower() in ("x86_64", "amd64")
            and torch.backends.cpu.get_cpu_capability() in ("AVX2", "AVX512")
            and INT8_ENGINE in torch.backends.quantized.supported_engines and _quantize_dynamic() is not None)


def cpu_precision(precision: str) -> tuple[str, str]:
    """Resolve a :data:`PRECISIONS` entry on this CPU: (``"bfloat16"``, ``"int8"`` or ``"float32"``, why)."""
    if precision not in PRECISIONS:
        raise DecoderError(f"unknown precision {precision!r}", field="precision", fix=f"use one of {PRECISIONS}")
    if precision == "int8" and not int8_available():
        raise DecoderError(f"int8 layers need an x86-64 CPU with AVX2 and torch's {INT8_ENGINE} engine (this: "
                           f"{platform.machine()}, {torch.backends.cpu.get_cpu_capability()})", field="precision",
                           fix="use precision auto or float32")
    if precision != "auto":
        return precision, "asked for"
    if native_bf16():
        return "bfloat16", "the CPU multiplies bfloat16 natively (AMX or AVX-512 BF16)"
    if int8_available():
        return "int8", (f"no bfloat16 instructions; int8 dynamic quantisation of the linear layers ({INT8_ENGINE}, "
                        f"{torch.backends.cpu.get_cpu_capability()})")
    return "float32", (f"no bfloat16 instructions and no int8 kernels on this CPU ({platform.machine()}, "
                       f"{torch.backends.cpu.get_cpu_capability()})")


class LinearTemporalBlock(torch.nn.Module):
    """A :class:`~br_sdk.nets.model.TemporalBlock` whose dilated convolution is an ``nn.Linear`` over the k shifts
    side by side (the product the block computes; weights [C, k C], tap-major), so that a quantiser that replaces
    linear layers replaces it too. [B, T, C] → [B, T, C], the same function as the block it copies."""

    def __init__(self, block: TemporalBlock) -> None:
        super().__init__()
        w = block.conv.weight.detach()
        self.linear = torch.nn.Linear(w.shape[1] * w.shape[2], w.shape[0])
        with torch.no_grad():
            self.linear.weight.copy_(w.permute(0, 2, 1).reshape(w.shape[0], -1))
            bias = block.conv.bias
            assert bias is not None  # TemporalBlock's convolution has a bias
            self.linear.bias.copy_(bias.detach())
        self.norm = copy.deepcopy(block.norm)
        self.pad = block.pad
        self.kernel, self.dilation = block.conv.kernel_size[0], block.conv.dilation[0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        left, right = self.pad
        T, dil = x.shape[1], self.dilation
        xp = torch.cat([x[:, :1].expand(-1, left, -1), x, x[:, -1:].expand(-1, right, -1)], 1)
        shifts = torch.cat([xp[:, i * dil:i * dil + T] for i in range(self.kernel)], -1)
        return x + torch.nn.functional.gelu(self.norm(self.linear(shifts)))


def int8_layers(module: ModuleT) -> ModuleT:
    """A copy of ``module`` (a shared model or a head) whose linear layers, temporal convolutions included
    (:class:`LinearTemporalBlock`), are int8 dynamically quantised (weights per output channel) with
    :data:`INT8_ENGINE`, except :data:`INT8_FLOAT_LAYERS`; float32 in and out. Parameters outside layers (the
    head's nominal state) stay float32."""
    qd = _quantize_dynamic()
    if qd is None:
        raise DecoderError("this torch has no torch.ao.quantization.quantize_dynamic", field="precision",
                           fix="use precision auto or float32")
    quantize, qconfig = qd
    out = copy.deepcopy(module)
    for parent in list(out.modules()):
        for name, child in parent.named_children():
            if isinstance(child, TemporalBlock):
                setattr(parent, name, LinearTemporalBlock(child))
    spec = {name: qconfig for name, m in out.named_modules()
            if isinstance(m, torch.nn.Linear) and not name.startswith(INT8_FLOAT_LAYERS)}
    engine = torch.backends.quantized.engine
    try:
        torch.backends.quantized.engine = INT8_ENGINE  # the weights are packed for this engine's kernels
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the eager quantisation API's deprecation notices
            return quantize(out.eval(), spec)
    finally:
        torch.backends.quantized.engine = engine


def nominal_state(emb: Embodiment, canonical_body: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """μ_r initialisation from the spec's nominal pose: (μ_p [3], μ_o [6], μ_q [d]).

    μ_p is the root position relative to the nominal pelvis keypoint in the robot's heading frame (the nominal
    pose faces +x), μ_o the 6D nominal root orientation relative to the nominal body frame
    (:func:`~br_sdk.nets.features.trunk_frame` of the nominal keypoints as the encoder observes them,
    :func:`~br_sdk.nets.features.model_input`), μ_q the nominal joint angles.
    """
    qpos = emb.nominal_qpos()
    kp = emb.nominal_keypoints()
    mu_p = torch.tensor(qpos[:3] - kp[0], dtype=torch.float32)
    body = trunk_frame(torch.as_tensor(model_input(kp[None], canonical_body)[0]))
    mu_o = matrix_to_6d(body.T @ quat_to_matrix(torch.tensor(qpos[3:7], dtype=torch.float32)))
    return mu_p, mu_o, torch.tensor(qpos[7:], dtype=torch.float32)


def new_head(cfg: ModelConfig, emb: Embodiment) -> RobotHead:
    return RobotHead(cfg, emb.dof, *nominal_state(emb, cfg.canonical_body))


# ------------------------------------------------------------------------------------------------ files
def _sub(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    return {k[len(prefix) + 1:]: v for k, v in tensors.items() if k.startswith(prefix + ".")}


def _config(md: dict[str, str], path: Path) -> ModelConfig:
    """The bundle's model config, refused when its input features are not this version's."""
    cfg = ModelConfig.from_dict(json.loads(md["config"]))
    if cfg.features != NUM_FEATURES:
        raise DecoderError(f"bundle was trained on {cfg.features} input features, this br_sdk computes "
                           f"{NUM_FEATURES}", file=path, field="config.features",
                           fix="re-train it with this version (br-sdk pretrain / br-sdk adapt)")
    return cfg


def load_shared(path: str | Path, allow_legacy: bool = False) -> tuple[ModelConfig, SharedModel, dict]:
    """The shared model of any bundle, checked (:func:`~br_sdk.retargeting.bundle.read_bundle`; a legacy format
    only with ``allow_legacy``): (config, model in eval mode, meta)."""
    tensors, md = read_bundle(path, allow_legacy)
    cfg = _config(md, Path(path))
    shared = SharedModel(cfg)
    shared.load_state_dict(_sub(tensors, "shared"))
    return cfg, shared.eval(), json.loads(md.get("meta", "{}"))


# ---------------------------------------------------------------------------------------------- decoder
OUTPUT_SMOOTHING_FRAMES = 0.5
"""σ (model frames, 30 fps) of the Gaussian over the decoder's outputs: it takes the frame-to-frame noise of a
network's output (jitter) off at a negligible cost in keypoint error; larger σ trades accuracy for smoothness."""
BF16_SMOOTHING_FRAMES = 0.6
"""The same with bfloat16 or int8 layers (:data:`PRECISIONS`) and for a distilled decoder
(:attr:`Decoder.smoothed_more`)."""
BF16_PRE_SMOOTHING_FRAMES = 0.6
"""σ (model frames) of a Gaussian over the network's outputs *before* the keyframe stage with bfloat16 or int8 layers
and for a distilled decoder (:attr:`Decoder.smoothed_more`): their rounding noise (a distilled network's own
frame-to-frame noise) is independent from frame to frame, and the keyframe stage corrects only every
:data:`KEYFRAME_EVERY`-th frame, so without it the frames in between keep that noise (``docs/jitter.md``)."""
SINGLE_POSE_FRAMES = 8
"""A one-frame motion (a single pose) is decoded as this many model frames of that pose held still."""


@dataclass
class Decoder:
    """A robot's decoder: shared model + its head. ``decode(motion) -> RobotMotion``."""

    cfg: ModelConfig
    shared: SharedModel
    head: RobotHead
    robot: Embodiment
    meta: dict
    path: Path | None = None
    precision: str = "auto"
    """Of the shared network's layers (:data:`PRECISIONS`)."""
    keyframe_steps: int = KEYFRAME_STEPS
    """Gauss-Newton steps on the keypoints after the network (:func:`~.polish.keyframe_polish`); 0 = the
    network's output alone."""
    keyframe_every: int = KEYFRAME_EVERY
    """Their keyframe spacing (model frames); a causal model solves every frame (it must not see the future)."""
    device: str = "auto"
    """Where the network (shared model, head and its correction passes with the torch FK) runs
    (:func:`br_sdk.core.device.decoding_device`: ``auto`` = the CPU, or a CUDA GPU for motions of at least
    :data:`br_sdk.core.device.DECODE_CUDA_MIN_FRAMES` model frames). The keyframe stage, the smoothing and the
    resampling run on the CPU (numba kernels) whatever the device; a motion is decoded in blocks of frames
    (:meth:`run_chunked`)."""

    variant: str = "full"
    """Which of the robot's decoders this is (:data:`VARIANTS`; set by :func:`load_decoder`)."""
    variant_reason: str = ""
    """Why :func:`load_decoder` chose it (:func:`choose_variant`)."""

    def __post_init__(self) -> None:
        self.shared.eval()
        self.head.eval()
        self._lo, self._hi = self.robot.clamp_bounds()
        self._precision, self.precision_reason = cpu_precision(self.precision)
        self.bf16 = self._precision == "bfloat16"
        self.int8 = self._precision == "int8"
        # the networks that run: the float32 modules themselves, or copies in bfloat16 / with int8 layers (the same
        # attributes and calls, typed as the modules they copy)
        self._network: SharedModel
        self._head: RobotHead
        if self.int8:
            self._network, self._head = int8_layers(self.shared), int8_layers(self.head)
        else:
            self._network = copy.deepcopy(self.shared).to(torch.bfloat16) if self.bf16 else self.shared
            self._head = bf16_blocks(self.head) if self.bf16 else self.head
        self._weights = Weights.of(self.robot)
        self._fk = CompiledFK(self.robot.fk)
        self.device = check_device(self.device, field="device")
        self._stacks: dict[torch.device, tuple] = {}
        self.last_device = "cpu"
        """The device the last :meth:`predict` ran its network on."""
        if self.keyframe_steps < 0 or self.keyframe_every < 1:
            raise DecoderError(f"keyframe_steps must be ≥ 0 and keyframe_every ≥ 1, got {self.keyframe_steps} and "
                               f"{self.keyframe_every}", field="keyframe_steps",
                               fix=f"e.g. {KEYFRAME_STEPS} steps every {KEYFRAME_EVERY} frames, or 0 steps")

    @property
    def active_precision(self) -> str:
        """What ``precision`` resolved to on this CPU: ``"bfloat16"``, ``"int8"`` or ``"float32"``
        (:func:`cpu_precision`; why in :attr:`precision_reason`)."""
        return self._precision

    @property
    def smoothed_more(self) -> bool:
        """Whether the outputs are smoothed by :data:`BF16_PRE_SMOOTHING_FRAMES` before the keyframe stage and by
        :data:`BF16_SMOOTHING_FRAMES` (not :data:`OUTPUT_SMOOTHING_FRAMES`) after it: with bfloat16 or int8 layers
        (rounding noise) and for a distilled decoder, by name or by path (its bundle's job is ``kind: distill``: a
        narrower network's noise; the effect on jitter and MAMPJPE is in ``docs/jitter.md``)."""
        return self.bf16 or self.int8 or ((self.meta.get("job") or {}).get("kind") == "distill")

    @property
    def network_targets(self) -> str:
        """The target convention the network was trained with (its job's ``data.targets``; ``"conformed"`` for
        bundles that do not say)."""
        return str(((self.meta.get("job") or {}).get("data") or {}).get("targets", "conformed"))

    def observations(self, keypoints: np.ndarray, fps: float, root: np.ndarray | None = None
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The network's inputs for keypoints [T, 18, 3] at the model's rate: features [T, F]
        (:func:`~br_sdk.nets.features.canonicalise` of :func:`~br_sdk.nets.features.model_input`), heading and body
        frames
        [T, 3, 3], and the robot targets y [T, 18, 3] (m)."""
        feats, H, B = canonicalise(torch.as_tensor(model_input(keypoints, self.cfg.canonical_body)), fps)
        y = self.robot.targets(keypoints, convention=self.network_targets, root=root)
        return feats, H, B, torch.as_tensor(y)

    @torch.inference_mode()
    def predict(self, keypoints: np.ndarray, fps: float, smooth: float | None = None, *, targets: str = "conformed",
                root: np.ndarray | None = None, support: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Decode keypoints already at the model's rate: [T, 18, 3] → (root_pos [T,3], root_quat [T,4], q [T,d]).

        ``smooth``: σ (frames) of a Gaussian over time on the outputs; default :data:`OUTPUT_SMOOTHING_FRAMES`
        (:data:`BF16_SMOOTHING_FRAMES` where :attr:`smoothed_more`, whose outputs are also smoothed by
        :data:`BF16_PRE_SMOOTHING_FRAMES` before a keyframe stage), and 0 for a causal (streaming) model, which must
        not see the future. ``targets``: the convention the keyframe stage solves for (the network sees the targets
        it was trained with, :attr:`network_targets`); ``root`` [T, 3] m: the source's root joint for ``"paper"``.
        ``support``: bool [T, 2] a support schedule at this rate: after the keyframe stage, the same steps on every
        frame plant those feet where the keyframe stage put them (:func:`br_sdk.retargeting.planted.plant_keyframes`).
        """
        feats, H, B, y = self.observations(keypoints, fps, root)
        dev = decoding_device(self.device, len(feats), field="device")
        pos, rot, q = self.run_chunked(self.stack(dev), feats, H, B, y)
        self.last_device = str(dev)
        if self.smoothed_more and self.keyframe_steps > 0 and not self.cfg.causal and len(q) > 1:
            pos, rot, q = _smooth_network_output(pos, rot, q, BF16_PRE_SMOOTHING_FRAMES)
        if self.keyframe_steps > 0:
            every = 1 if self.cfg.causal else self.keyframe_every
            if targets != self.network_targets:
                y = torch.as_tensor(self.robot.targets(keypoints, convention=targets, root=root))
            pos, rot, q = keyframe_polish(pos, rot, q, y.float(), self.robot, self.keyframe_steps, every,
                                         self._weights)
            if support is not None and support.any() and not self.cfg.causal:
                # then planted, from where the keypoint steps put the feet (the network alone can miss them by cm)
                planted = plant_keyframes(pos.numpy(), rot.numpy(), q.numpy(), y.numpy(), self.robot,
                                          self.keyframe_steps, support, fps, self._weights)
                pos, rot, q = (torch.from_numpy(v.astype(np.float32)) for v in planted)
        default = BF16_SMOOTHING_FRAMES if self.smoothed_more else OUTPUT_SMOOTHING_FRAMES
        sigma = (0.0 if self.cfg.causal else default) if smooth is None else smooth
        return _smooth(pos.numpy(), matrix_to_wxyz(rot.numpy()).astype(np.float32), q.numpy(), sigma)

    def stack(self, device: torch.device) -> tuple:
        """The network on ``device``: (shared network, head, FK, lower, upper, bfloat16?). The CPU's is the one
        built at load (compiled FK for the correction passes); another device's is a copy made on first use, with
        the robot's torch FK (:class:`~br_sdk.robots.kinematics.KeypointFK`) and bfloat16 layers where
        :attr:`precision` resolved to bfloat16 and the GPU supports it (else float32; int8 layers are CPU-only)."""
        device = torch.device(device)
        if device.type == "cpu":
            return self._network, self._head, self._fk, self._lo, self._hi, self.bf16
        if device not in self._stacks:
            bf16 = self.bf16 and (device.type != "cuda" or torch.cuda.is_bf16_supported())
            net = copy.deepcopy(self.shared).to(device)
            head = (bf16_blocks(self.head) if bf16 else copy.deepcopy(self.head)).to(device)
            self._stacks[device] = (net.to(torch.bfloat16) if bf16 else net, head.eval(),
                                    copy.deepcopy(self.robot.fk).to(device), self._lo.to(device), self._hi.to(device),
                                    bf16)
        return self._stacks[device]

    def run_chunked(self, stack: tuple, feats: torch.Tensor, H: torch.Tensor, B: torch.Tensor, y: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`run_network` over a motion of any length in :func:`br_sdk.core.timeseries.blocks` of frames, each
        run with :attr:`temporal_span` frames of context on either side and only its own frames kept: every frame
        sees the inputs it sees in one pass (the temporal module's edge padding applies at the motion's ends only),
        so the result is the one-pass result while the activations (``[block, kernel · hidden]`` per temporal block)
        stay the size of a block. Inputs as :meth:`run_network`'s; outputs on the CPU."""
        T = len(feats)
        past, future = self.temporal_span
        parts = []
        for s in blocks(T):
            a, b = max(0, s.start - past), min(T, s.stop + future)
            out = self.run_network(stack, feats[a:b], H[a:b], B[a:b], y[a:b])
            parts.append([v[s.start - a:s.stop - a].cpu() for v in out])
        if len(parts) == 1:
            return parts[0][0], parts[0][1], parts[0][2]
        pos, rot, q = (torch.cat(v) for v in zip(*parts, strict=True))
        return pos, rot, q

    @staticmethod
    def run_network(stack: tuple, feats: torch.Tensor, H: torch.Tensor, B: torch.Tensor, y: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The network of a :meth:`stack` on one motion in one batch: features [T, F], frames H, B [T, 3, 3] and
        targets y [T, 18, 3] m (any device; copied to the stack's) → (root_pos [T, 3] m, root_rot [T, 3, 3], q [T, d]
        rad clamped to the limits) on the stack's device, in the dtypes of the CPU path (float32 network outputs
        composed with the targets' dtype)."""
        network, head, fk, lo, hi, bf16 = stack
        dev = lo.device
        feats, H, B, y = (v.to(dev, non_blocking=True) for v in (feats, H, B, y))
        h, dp = (v.float() for v in network(feats[None].to(torch.bfloat16 if bf16 else torch.float32)))
        pos, rot, q = decode_robot(head, h, dp, y[None], H[None], B[None], fk, lo, hi)
        return pos[0], rot[0], torch.maximum(torch.minimum(q[0], hi), lo)

    def decode(self, motion: HumanMotion, targets: str = "conformed", plant_feet: bool = True,
               support: np.ndarray | None = None) -> RobotMotion:
        """Robot motion for a human motion at any frame rate and length (resampled to the model's rate and back);
        ``targets``: the convention of the keyframe stage's targets (:meth:`predict`). ``plant_feet``: the keyframe
        stage also plants the support feet (:func:`br_sdk.retargeting.planted.plant_keyframes`) on ``support`` (bool
        [T, 2] at the motion's rate; None: the planted-feet stage's own, :func:`br_sdk.retargeting.planted.schedule`);
        not for a causal model, nor without a keyframe stage."""

        if motion.num_frames == 0:
            raise DecoderError("the motion has no frames", field="keypoints", fix="give at least one frame")
        if motion.num_frames == 1:  # a single pose: decoded as that pose held still, at the model's rate
            held = replace(
                motion, keypoints=np.repeat(motion.keypoints, SINGLE_POSE_FRAMES, axis=0), fps=self.cfg.fps,
                contacts=None if motion.contacts is None else np.repeat(motion.contacts, SINGLE_POSE_FRAMES, axis=0),
                root=None if motion.root is None else np.repeat(motion.root, SINGLE_POSE_FRAMES, axis=0))
            out = self.decode(held, targets=targets, plant_feet=plant_feet,
                              support=None if support is None else np.repeat(support, SINGLE_POSE_FRAMES, axis=0))
            return RobotMotion(out.root_pos[:1], out.root_quat[:1], out.dof_pos[:1], motion.fps, out.joint_names,
                               out.robot, out.spec_sha256)
        kp, _ = resample(motion.keypoints, motion.fps, self.cfg.fps)
        root = None if motion.root is None else resample(motion.root[:, None], motion.fps, self.cfg.fps)[0][:, 0]
        at_model = None
        if plant_feet and self.keyframe_steps > 0 and not self.cfg.causal:
            at_rate = plant_schedule(motion, self.robot, targets=targets) if support is None \
                else np.asarray(support, bool)
            if at_rate.shape != (motion.num_frames, 2):
                raise DecoderError(f"support must be [T, 2] = [{motion.num_frames}, 2], got {list(at_rate.shape)}",
                                   field="support")
            at_model = at_rate[np.clip(np.round(np.arange(len(kp)) * motion.fps / self.cfg.fps).astype(int), 0,
                                       motion.num_frames - 1)]
        pos, quat, q = self.predict(kp.astype(np.float32), self.cfg.fps, targets=targets, root=root, support=at_model)
        pos, quat, q = _resample_back(pos, quat, q, self.cfg.fps, motion.fps, motion.num_frames)
        q = np.clip(q, self._lo.numpy(), self._hi.numpy())  # a cubic spline can overshoot a limit
        return RobotMotion(pos, quat, q, motion.fps, self.robot.joint_names, self.robot.name, self.robot.spec_sha256)

    # ------------------------------------------------------------------------------ incremental (streaming) use
    @property
    def temporal_span(self) -> tuple[int, int]:
        """(past, future): how many model frames before and after a frame the temporal module's output at that frame
        depends on (the sum of its blocks' left and right paddings; future = 0 for a causal model)."""
        blocks = cast(list[TemporalBlock], list(self.shared.temporal))
        return sum(b.pad[0] for b in blocks), sum(b.pad[1] for b in blocks)

    @torch.inference_mode()
    def encode_frames(self, feats: torch.Tensor) -> torch.Tensor:
        """The shared network's per-frame encoder: features [T, F] → [T, hidden] (the network's dtype), so that a
        stream encodes each frame once (:mod:`br_sdk.stream`)."""
        return self._network.encoder(feats.to(torch.bfloat16 if self.bf16 else torch.float32)[None])[0]

    @torch.inference_mode()
    def decode_window(self, enc: torch.Tensor, index: int, y: torch.Tensor, H: torch.Tensor, B: torch.Tensor
                      ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One frame of :meth:`predict` from a window of encoder outputs, without re-running the whole motion.

        The temporal module runs over ``enc`` [W, hidden] (:meth:`encode_frames` of W consecutive model frames, its
        edges padded as :meth:`predict` pads a motion's ends), then the trunk, the heads, the correction passes,
        the clamp and :attr:`keyframe_steps` Gauss-Newton steps on frame ``index`` of the window only. With the
        window spanning :attr:`temporal_span` around ``index`` (or reaching the motion's ends) the result is
        :meth:`predict`'s for that frame before its keyframe interpolation and output smoothing.

        Args:
            enc: [W, hidden] encoder outputs; index: the frame in the window to decode.
            y: [18, 3] that frame's robot targets (m); H, B: [3, 3] its heading and body frames.

        Returns:
            (root_pos [3] m, root_rot [3, 3], q [d] rad within the clamp bounds), float32.
        """
        u = enc[None]
        for block in self._network.temporal:
            u = block(u)
        h = self._network.trunk(u[:, index:index + 1])
        h, dp = h.float(), self._network.root_translation(h).float()
        y1 = y.float()[None, None]
        pos, rot, q = decode_robot(self._head, h, dp, y1, H.float()[None, None], B.float()[None, None], self._fk,
                                   self._lo, self._hi)
        pos, rot = pos[0], rot[0]
        q = torch.maximum(torch.minimum(q[0], self._hi), self._lo)
        if self.keyframe_steps > 0:
            pos, rot, q = keyframe_polish(pos, rot, q, y1[0], self.robot, self.keyframe_steps, 1, self._weights)
        return pos[0], rot[0], q[0]


def _smooth_network_output(pos: torch.Tensor, rot: torch.Tensor, q: torch.Tensor, sigma: float
                           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Gaussian smoothing over time (σ frames) of a network's output before the keyframe stage, in one pass over
    root position [T, 3], the rotations' first two columns [T, 6] (re-orthonormalised, Gram–Schmidt) and joints
    [T, d]: for neighbouring frames averaging the columns is rotation averaging to first order, as smoothing
    quaternions is, without the conversions."""
    T = len(q)
    flat = torch.cat([pos.reshape(T, 3), matrix_to_6d(rot).reshape(T, 6), q.reshape(T, -1)], dim=1).numpy()
    out = torch.from_numpy(smooth(flat, sigma).astype(np.float32))
    return out[:, :3], rot6d_to_matrix(out[:, 3:9]), out[:, 9:]


def _smooth(pos: np.ndarray, quat: np.ndarray, q: np.ndarray, sigma: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gaussian smoothing over time (σ frames) of root position, joints (stays within limits: a convex combination)
    and sign-continuous quaternions (renormalised)."""
    if sigma <= 0 or len(pos) < 2:
        return pos, quat, q
    return smooth(pos, sigma).astype(np.float32), smooth_quaternions(quat, sigma), smooth(q, sigma).astype(np.float32)


def _resample_back(pos: np.ndarray, quat: np.ndarray, q: np.ndarray, fps_in: float, fps_out: float, n_out: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resampling by a natural cubic spline through the model frames (root position, joints and sign-continuous
    quaternion components, renormalised): piecewise-linear resampling puts a kink, i.e. a jerk spike, at every model
    frame, which at 60–120 fps made the output several times jerkier than the IK's on smooth motion."""
    n_in = len(pos)
    if abs(fps_in - fps_out) < 1e-9 and n_in == n_out:
        return pos, quat, q
    quat = continuous_quaternions(quat)
    if n_in < 2:
        return np.repeat(pos[:1], n_out, axis=0), np.repeat(quat[:1], n_out, axis=0), np.repeat(q[:1], n_out, axis=0)
    u = np.clip(np.arange(n_out) * (fps_in / fps_out), 0, n_in - 1)
    flat = np.concatenate([pos, quat, q], axis=1).astype(np.float64)  # one spline for every column
    out = natural_cubic_spline(np.arange(n_in), flat, u).astype(np.float32)
    qt = out[:, 3:7] / np.linalg.norm(out[:, 3:7], axis=1, keepdims=True)
    return out[:, :3], qt, out[:, 7:]


DISTILLED_DIR = "distilled"
"""The folder of a robot's distilled decoder, beside its full decoder (shipped and user registries alike)."""


def _is_name(name_or_path: str | Path) -> TypeGuard[str]:
    return is_robot_name(name_or_path)


def bundle_path(name_or_path: str | Path, variant: str = "full") -> Path:
    """The bundle a robot name or a path stands for.

    A ``str`` that is a robot name (snake_case, no suffix) is looked up in the user registry
    (``$BR_SDK_HOME/decoders/NAME/decoder.safetensors``, where ``br-sdk adapt`` installs), then among the shipped
    decoders (``registry/decoders/NAME/``); with ``variant="distilled"`` in their ``distilled/`` folders, and from
    the registry that holds the full decoder: a user who installed their own full decoder (a re-adapted robot) gets
    only their own distilled one, never the shipped distillation of another teacher. A folder in the working
    directory of that name is not looked at (give ``./NAME`` for it). When neither holds one, the user-registry path
    is returned (it does not exist). Anything else is a path: a bundle file, or a folder holding
    ``decoder.safetensors`` (a run directory).
    """
    if _is_name(name_or_path):
        mine, shipped = installed_decoder(name_or_path, variant), _shipped(name_or_path, variant)
        if variant == "distilled" and installed_decoder(name_or_path).is_file():
            return mine
        return shipped if shipped.is_file() and not mine.is_file() else mine
    p = Path(name_or_path)
    return p / "decoder.safetensors" if p.is_dir() else p


def _shipped(name: str, variant: str) -> Path:
    return DECODERS_DIR.joinpath(name, *([DISTILLED_DIR] if variant == "distilled" else []), "decoder.safetensors")


def installed_decoder(name: str, variant: str = "full") -> Path:
    """Where the user registry keeps the decoder of robot ``name`` (:func:`br_sdk.core.paths.user_decoders`; a
    distilled one in its ``distilled/`` folder). ``name`` must be a robot name and the path, links followed, must
    stay in the registry (:func:`~br_sdk.retargeting.bundle.inside`), else :class:`DecoderError`."""
    check_robot_name(name, field="name")
    path = paths.user_decoders().joinpath(name, *([DISTILLED_DIR] if variant == "distilled" else []),
                                          "decoder.safetensors")
    inside(paths.user_decoders(), path, field="name")
    return path


def choose_variant(name_or_path: str | Path, variant: str = "auto", precision: str = "auto") -> tuple[str, str]:
    """Resolve a :data:`VARIANTS` entry for a robot name or bundle path: (``"full"`` or ``"distilled"``, why).

    ``auto`` picks the distilled decoder for a robot name where the CPU has no bfloat16 instructions
    (:func:`native_bf16`), ``precision`` is ``auto`` or ``float32`` and the robot has a distilled decoder
    (:func:`bundle_path`: beside the full one, in the same registry); a bundle path is what it is (``full``)."""
    if variant not in VARIANTS:
        raise DecoderError(f"unknown decoder variant {variant!r}", field="variant", fix=f"use one of {VARIANTS}")
    if not _is_name(name_or_path):
        if variant == "distilled":
            raise DecoderError("the distilled variant is looked up by robot name", field="variant",
                               fix="give the robot's name, or the bundle path with variant auto or full")
        return "full", "a bundle path"
    if variant != "auto":
        return variant, "asked for"
    if native_bf16():
        return "full", "the CPU multiplies bfloat16 natively: the full decoder in bfloat16"
    if precision not in ("auto", "float32"):
        return "full", f"precision {precision} asked for"
    if not bundle_path(name_or_path, "distilled").is_file():
        return "full", f"no distilled decoder of {name_or_path} (br-sdk distill {name_or_path} makes one)"
    return "distilled", ("no bfloat16 instructions: the distilled decoder in float32, its narrower layers faster "
                         "here than the full one in float32 or int8 (docs/hardware.md)")


INSTALLED_BESIDE = ("metrics.json", "job.yaml", "curves.png")
"""A run directory's files that :func:`install_decoder` copies beside the bundle, when present."""


def install_decoder(bundle: str | Path, name: str, variant: str = "full", allow_legacy: bool = False) -> Path:
    """Install a decoder bundle as robot ``name``'s in the user registry (:func:`installed_decoder`; ``variant``
    ``"distilled"``: as its distilled decoder), atomically, with the run's :data:`INSTALLED_BESIDE` files found
    beside it; ``load_decoder(name)`` then finds it first.

    The bundle must be a valid decoder (:func:`read_bundle`: its robot a registry name, its integrity hash intact)
    for that robot; every path written is checked to stay in the user registry, and nothing is written when a
    check fails. A legacy-format bundle is refused unless ``allow_legacy``; allowed, it is installed re-written in
    the current format (as ``br-sdk export`` does), so that loading it by name needs no ``allow_legacy``."""
    bundle = Path(bundle)
    if not bundle.is_file():
        raise DecoderError("no such decoder bundle", file=bundle, fix="give a decoder.safetensors")
    data = bundle.read_bytes()
    _, md = check_bundle_bytes(data, bundle, allow_legacy)
    if md.get("format") not in DECODER_FORMATS or md.get("robot") != name:
        raise DecoderError(f"not a decoder of {name!r} (robot {md.get('robot')!r})", file=bundle, field="robot",
                           fix=f"install the decoder.safetensors of a br-sdk adapt {name} run")
    dest = installed_decoder(name, variant)
    beside = [f for f in INSTALLED_BESIDE if (bundle.parent / f).is_file()]
    for f in beside:
        inside(paths.user_decoders(), dest.parent / f, file=bundle)
    if md["format"] != FORMAT:
        dec = load_decoder(bundle, precision="float32", allow_legacy=True)
        with tempfile.TemporaryDirectory() as tmp:
            data = save_bundle(Path(tmp) / "upgraded.safetensors", dec.cfg, dec.shared, dec.head, dec.robot,
                               dec.meta).read_bytes()
    for f in beside:
        atomic_write_bytes(dest.parent / f, (bundle.parent / f).read_bytes())
    return atomic_write_bytes(dest, data)


def no_decoder_error(name: str, variant: str = "full") -> DecoderError:
    """The error for a robot without a decoder, naming the run directory of ``br-sdk adapt NAME`` when there is
    one in the working directory."""
    if variant == "distilled":
        return DecoderError(f"no distilled decoder for {name!r} (neither installed in {paths.user_decoders()} nor "
                            "shipped)", file=installed_decoder(name, variant), field="variant",
                            fix=f"distil one: br-sdk distill {name}, or use variant auto or full")
    run = Path("runs") / f"adapt_{name}"
    where = f"./{run.as_posix()}/"
    if (run / "decoder.safetensors").is_file():
        fix = (f"a finished adaptation run is in {where}: pass --decoder {run.as_posix()}/decoder.safetensors, or "
               f"install it: br-sdk install-decoder {run.as_posix()}/decoder.safetensors")
    elif (run / "checkpoint.safetensors").is_file():
        fix = f"an unfinished adaptation run is in {where}: finish it with br-sdk adapt {name} --resume"
    else:
        fix = f"adapt one: br-sdk adapt {name} (or give a bundle path)"
    return DecoderError(f"no decoder for {name!r} (neither installed in {paths.user_decoders()} nor shipped)",
                        file=installed_decoder(name), fix=fix)


def bundle_robot(md: dict[str, str], path: Path) -> Embodiment:
    """The robot a decoder bundle decodes for: the registered robot of its name when that loads, else (not
    registered, or its description files unavailable) the bundle's own kinematic model
    (:class:`~br_sdk.robots.standalone.StandaloneEmbodiment`)."""
    name = md["robot"]
    if name in discover():
        try:
            return get_robot(name)
        except (AssetError, SpecError):
            if "model_xml" not in md:
                raise
    elif "model_xml" not in md:
        raise DecoderError(f"robot {name!r} is not registered and this {md['format']} bundle carries no kinematic "
                           "model", file=path, field="robot",
                           fix=f"register the robot (br-sdk register PATH), or re-export the bundle where it is: "
                               f"br-sdk export {name} --out FILE.safetensors")
    spec = EmbodimentSpec.from_dict(yaml.safe_load(md["spec_yaml"]), file=None)
    if spec.sha256() != md["spec_sha256"]:
        raise DecoderError("the embedded spec does not match the bundle's spec hash", file=path, field="spec_yaml",
                           fix="the file is corrupted or was edited: download or export it again")
    return StandaloneEmbodiment(spec, md["model_xml"], json.loads(md.get("limits", "{}")), where=path)


def _same_but_effort(emb: Embodiment, md: dict) -> bool:
    """Does the bundle's embedded spec differ from the robot's only in effort limits
    (:meth:`~br_sdk.robots.spec.EmbodimentSpec.decoder_sha256`)?"""
    try:
        trained = EmbodimentSpec.from_dict(yaml.safe_load(md["spec_yaml"]), file=None)
    except (KeyError, SpecError, yaml.YAMLError):
        return False
    return trained.decoder_sha256() == emb.spec.decoder_sha256()


def load_decoder(name_or_path: str | Path, robot: Embodiment | None = None, precision: str = "auto",
                 keyframe_steps: int = KEYFRAME_STEPS, keyframe_every: int = KEYFRAME_EVERY,
                 device: str = "auto", variant: str = "auto", allow_legacy: bool = False) -> Decoder:
    """Load a decoder by robot name or bundle path (:func:`bundle_path`: the user's installed decoder first, then
    the shipped one).

    ``precision`` of the shared network's layers at inference: :data:`PRECISIONS`; ``keyframe_steps`` /
    ``keyframe_every``: the Gauss-Newton stage after the network (:attr:`Decoder.keyframe_steps`; 0 = off);
    ``device``: where the network runs (:attr:`Decoder.device`); ``variant``: which of a robot's decoders a name
    loads (:data:`VARIANTS`, :func:`choose_variant`; the choice and why in :attr:`Decoder.variant` /
    :attr:`Decoder.variant_reason`). A distilled decoder chosen by ``auto`` runs in float32 where ``precision`` is
    ``auto``: at its width int8's per-call quantisation costs more than it saves.

    The bundle's integrity hash and robot name are checked (:func:`read_bundle`; a legacy format is refused unless
    ``allow_legacy``), and its spec must match the robot's up to effort limits (which a decoder does not depend on:
    :meth:`~br_sdk.robots.spec.EmbodimentSpec.decoder_sha256`): a decoder trained for another version of a robot (or
    another robot) is refused with the fix. ``robot`` defaults
    to :func:`bundle_robot` (the registered robot, else the bundle's own model).
    """

    variant, why = choose_variant(name_or_path, variant, precision)
    path = bundle_path(name_or_path, variant)
    if not path.is_file():
        if _is_name(name_or_path):
            raise no_decoder_error(name_or_path, variant)
        raise DecoderError("no such decoder bundle", file=path, fix="give a .safetensors bundle or a robot name")
    tensors, md = read_bundle(path, allow_legacy)
    if md.get("format") not in DECODER_FORMATS:
        raise DecoderError("this is a shared-model bundle, not a robot decoder", file=path, field="format",
                           fix="use a robot's decoder.safetensors")
    emb = robot or bundle_robot(md, path)
    if emb.name != md["robot"]:
        raise DecoderError(f"decoder is for robot {md['robot']!r}, not {emb.name!r}", file=path, field="robot",
                           fix=f"use the decoder of {emb.name} (br-sdk adapt {emb.name})")
    if emb.spec_sha256 != md["spec_sha256"] and not _same_but_effort(emb, md):
        raise DecoderError(f"decoder was trained for spec {md['spec_sha256'][:12]} of {emb.name}, the registered "
                           f"spec is {emb.spec_sha256[:12]}", file=path, field="spec_sha256",
                           fix=f"re-run br-sdk adapt {emb.name} for the current spec")
    cfg = _config(md, path)
    shared = SharedModel(cfg)
    shared.load_state_dict(_sub(tensors, "shared"))
    head = new_head(cfg, emb)
    head.load_state_dict(_sub(tensors, "head"))
    float32_default = variant == "distilled" and precision == "auto"
    dec = Decoder(cfg, shared, head, emb, json.loads(md.get("meta", "{}")), path,
                  "float32" if float32_default else precision, keyframe_steps, keyframe_every, device, variant, why)
    if float32_default:
        dec.precision_reason = "the distilled decoder's default: at its width int8's per-call quantisation costs more"
    return dec
