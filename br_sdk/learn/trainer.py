"""The training loop of ``br-sdk pretrain`` and ``br-sdk adapt``.

- **pretrain**: encoder, temporal module, trunk, root-translation branch and the robot's head all train.
- **distill**: as pretraining (every layer trains, from scratch, at the job's model sizes) on clips labelled by
  the job's teacher decoder (``data.teacher``); the result is one decoder bundle, whose shared model is its own.
- **adapt**: the shared model is frozen (and, being frozen, evaluated once over every training clip); only the
  new robot's orientation and DoF branches and μ_r train.

A run directory holds ``job.yaml``, ``checkpoint.safetensors`` (weights, optimiser state, sampler RNG state and
step; written atomically every ``checkpoint_every`` steps), ``history.json``, ``metrics.json``, ``curves.png``
and the bundles (``decoder.safetensors``; after pretraining also ``shared.safetensors``). ``resume=True``
continues from the checkpoint and reaches the same final weights as an uninterrupted run with the same seed.

The job's ``device`` (:func:`br_sdk.core.device.training_device`; ``auto`` = a CUDA GPU when present) holds the
model, the frame table, the batches, the FK and the losses; the window sampler stays a CPU generator, so a run
draws the same windows on any device. Checkpoints hold CPU tensors in the same format whatever the device, and
resume on another device kind (a GPU run continued on the CPU, or the reverse). The held-out evaluation and the
bundles are computed on the CPU, as the decoder ships.

Under ``torchrun`` (``WORLD_SIZE`` > 1) the trainable modules are wrapped in DistributedDataParallel with the
backend of the device (:func:`br_sdk.core.device.ddp_backend`: NCCL for CUDA tensors, gloo for CPU tensors), one
GPU per rank (``LOCAL_RANK``); each rank samples its own windows; rank 0 writes the files.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import io
import json
import math
import os
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save
from torch import nn

from br_sdk import __version__
from br_sdk.core.device import ddp_backend, describe, training_device
from br_sdk.core.io import atomic_write_bytes, atomic_write_text
from br_sdk.core.keypoints import KEYPOINTS
from br_sdk.evaluation.scores import evaluate_decoder
from br_sdk.learn.data import FrameTable, build_table, heldout_motions, training_motions
from br_sdk.learn.jobs import Job, JobError
from br_sdk.nets.losses import (
    CONTACT_TERMS,
    ContactIndex,
    contact_losses,
    label_loss,
    motion_losses,
    root_label_loss,
    segment_distance,
)
from br_sdk.nets.model import FK, ModelConfig, RobotHead, SharedModel, decode_robot
from br_sdk.retargeting.decoder import KEYFRAME_STEPS, SHARED_BUNDLE, Decoder, load_shared, new_head, save_bundle
from br_sdk.robots.collisions import contact_proxies
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.kinematics import KeypointFK
from br_sdk.robots.registry import get_robot

CHECKPOINT = "checkpoint.safetensors"
TRAINS_SHARED = ("pretrain", "distill")
"""Job kinds whose shared model trains (from scratch) with the head."""
LIMB_PAIR_MARGIN = 0.02
"""m: the ``limbs`` term's pairs are those whose fitted capsules come this close on some labelled frame."""
LIMB_PAIR_FRAMES = 6000
"""Labelled frames (at most, drawn at random) the pairs' distances are measured on."""


class TrainNet(nn.Module):
    """What trains: the shared model (pretraining only) and the robot head, with its correction passes."""

    def __init__(self, shared: SharedModel | None, head: RobotHead, residual_grad: bool = False) -> None:
        super().__init__()
        self.shared = shared
        self.head = head
        self.residual_grad = residual_grad

    def forward(self, inp: torch.Tensor, dp: torch.Tensor | None, keep: slice, y: torch.Tensor, H: torch.Tensor,
                B: torch.Tensor, fk: FK, lower: torch.Tensor, upper: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Windows [B, W, ·] → (root_pos, root_rot, q) on the frames ``keep`` (context frames carry no loss and
        need no head or FK: the head is per frame); y, H, B are those frames'."""
        if self.shared is not None:
            inp, dp = self.shared(inp)
        return decode_robot(self.head, inp[:, keep], dp[:, keep], y, H, B, fk, lower, upper, self.residual_grad)


def _dist(device: torch.device) -> tuple[int, int]:
    """(rank, world size); under ``torchrun`` the process group is started with the backend of the tensors the
    training reduces (:func:`br_sdk.core.device.ddp_backend`), on this rank's GPU for NCCL."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        backend = ddp_backend(device)
        dist.init_process_group(backend, device_id=device if backend == "nccl" else None)
    return (dist.get_rank(), dist.get_world_size()) if dist.is_initialized() else (0, 1)


def _flat_optim(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], str]:
    sd = opt.state_dict()
    tensors = {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            tensors[f"optim.{pid}.{k}"] = torch.as_tensor(v).detach().cpu().clone()
    return tensors, json.dumps(sd["param_groups"])


def _unflat_optim(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], groups: str) -> None:
    state: dict[int, dict] = {}
    for key, v in tensors.items():
        if key.startswith("optim."):
            _, pid, k = key.split(".", 2)
            state.setdefault(int(pid), {})[k] = v
    opt.load_state_dict({"state": state, "param_groups": json.loads(groups)})


class Trainer:
    """Runs one :class:`~br_sdk.learn.jobs.Job`."""

    def __init__(self, job: Job, *, progress: bool = True, log=print) -> None:
        self.job = job
        self.progress = progress
        self.log = log
        self.device = training_device(job.device, file=str(job._file) if job._file else None)
        self.rank, self.world = _dist(self.device)
        if job.train.threads:
            torch.set_num_threads(job.train.threads)
        torch.manual_seed(job.seed)
        self.emb: Embodiment = get_robot(job.robot)
        self.out = job.out_dir
        if job.kind in TRAINS_SHARED:
            m = job.model
            self.cfg = ModelConfig(hidden=m.hidden, head_hidden=m.head_hidden, dilations=tuple(m.dilations),
                                   kernel=m.kernel, causal=m.causal, visual_features=m.visual_features)
            self.shared = SharedModel(self.cfg)
            self.shared_meta: dict = {}
        else:
            init = job.resolve(job.init) if job.init else SHARED_BUNDLE
            if not Path(init).is_file():
                raise JobError(f"no shared model at {init}", field="init",
                               fix="run br-sdk pretrain first or point `init` at a shared.safetensors")
            self.cfg, self.shared, _ = load_shared(init)
            self.shared_meta = {"file": str(init), "sha256": hashlib.sha256(Path(init).read_bytes()).hexdigest()}
            self.shared.requires_grad_(False)
        if job.corrections is not None:  # a head-level setting: the shared model does not depend on it
            self.cfg = replace(self.cfg, corrections=job.corrections)
        if job.canonical_body is not None:  # an input setting: the frozen shared model sees the retargeted input
            self.cfg = replace(self.cfg, canonical_body=job.canonical_body)
        self.head = new_head(self.cfg, self.emb)
        self.net = TrainNet(self.shared if job.kind in TRAINS_SHARED else None, self.head, job.correction_gradient)
        dev = self.device
        self.net.to(dev)
        self.shared.to(dev)  # adapt: frozen, outside the net
        self.params = [p for p in self.net.parameters() if p.requires_grad]
        self.opt = torch.optim.AdamW(self.params, lr=job.train.lr, weight_decay=job.train.weight_decay)
        if self.world > 1:
            self.ddp = nn.parallel.DistributedDataParallel(self.net, device_ids=[dev.index] if dev.type == "cuda"
                                                           else None)
        else:
            self.ddp = self.net
        # the robot's FK on the device (a copy: the embodiment's own stays on the CPU for everything else)
        self.fk = self.emb.fk if dev.type == "cpu" else copy.deepcopy(self.emb.fk).to(dev)
        self.lower, self.upper = (b.to(dev) for b in self.emb.clamp_bounds())
        w = torch.ones(len(KEYPOINTS))
        for k, v in job.keypoint_weights.items():
            w[KEYPOINTS.index(k)] = v
        self.kp_w = (w / w.mean()).to(dev)
        # the contact terms with a weight: their proxies' points as one FK point set on the device
        weights = job.losses.model_dump()
        self.contact_terms = tuple(k for k in CONTACT_TERMS if weights[k] > 0)
        if self.contact_terms:
            px = contact_proxies(self.emb)
            self.contact_fk = KeypointFK(self.emb.model, self.emb.root_body, self.emb.joint_names,
                                         self.emb.keypoint_points(), {"contact": px.points}).to(dev)
            f32 = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
            self.contact_index = ContactIndex(torch.as_tensor(px.ground), f32(px.ground_radius),
                                              torch.as_tensor(px.capsules), f32(px.capsule_radius),
                                              torch.as_tensor(px.pairs), torch.as_tensor(px.sole_axis),
                                              torch.as_tensor(px.soles)).to(dev)
        rf = self.cfg.receptive_field
        self.ctx = (rf - 1, 0) if self.cfg.causal else ((rf - 1) // 2, (rf - 1) // 2)
        self.sampler = torch.Generator().manual_seed(job.seed * 1000 + self.rank)
        self.step = 0
        self.elapsed_before = 0.0  # training seconds of earlier (interrupted) runs of this job
        self._t0 = time.perf_counter()
        self.history: list[dict] = []

    # -------------------------------------------------------------------------------------------- data
    def prepare(self) -> None:
        t0 = time.perf_counter()
        motions = training_motions(self.emb, self.job.data, self.cfg.fps, self.job.resolve)
        self.table: FrameTable = build_table(self.emb, motions, self.cfg.fps, self.cfg.canonical_body,
                                             self.job.data.targets)
        dev = self.device
        # the frames on the device once (clip bounds stay on the CPU: they index, they are not indexed)
        self.frames = dataclasses.replace(self.table, **{k: getattr(self.table, k).to(dev) for k in (
            "feats", "H", "B", "y", "q_label", "rot_label", "support", "pos_label")})
        self.win = self.job.train.window + sum(self.ctx)
        self.starts = self.table.window_starts(self.win)
        if "limbs" in self.contact_terms:
            self._keep_near_pairs()
        if self.job.kind == "adapt":  # frozen shared model: evaluate it once, clip by clip
            with torch.no_grad():
                hs, dps = [], []
                for sl in self.table.clips():
                    h, dp = self.shared(self.frames.feats[sl][None])
                    hs.append(h[0])
                    dps.append(dp[0])
                self.h, self.dp = torch.cat(hs), torch.cat(dps)
        self.log(f"data: {len(motions)} clips, {len(self.table)} frames at {self.cfg.fps:g} fps, "
                 f"{len(self.starts)} windows ({time.perf_counter() - t0:.1f} s)")

    def _keep_near_pairs(self) -> None:
        """The ``limbs`` term keeps only the pairs that come within :data:`LIMB_PAIR_MARGIN` of each other on some
        labelled frame (robot-space clips span the joint ranges; IK labels, human motion): a pair never that close
        there costs a segment distance per frame for nothing. Distances between links do not depend on the root,
        so the joint labels alone give them."""
        f = self.table
        have = torch.isfinite(f.q_label).all(-1).nonzero()[:, 0]
        if len(have) == 0:
            return
        pick = have[torch.randperm(len(have), generator=torch.Generator().manual_seed(0))[:LIMB_PAIR_FRAMES]]
        ci = self.contact_index.to("cpu")
        fk = self.contact_fk if self.device.type == "cpu" else copy.deepcopy(self.contact_fk).cpu()
        with torch.no_grad():
            q = f.q_label[pick]
            p = fk.points(torch.zeros(len(q), 3), torch.eye(3).expand(len(q), 3, 3), q, "contact")
            ends = p[:, ci.capsules]  # [N, G, 2, 3]
            i, j = ci.pairs[:, 0], ci.pairs[:, 1]
            gap = segment_distance(ends[:, i, 0], ends[:, i, 1], ends[:, j, 0], ends[:, j, 1]) \
                - ci.capsule_radius[i] - ci.capsule_radius[j]  # [N, P]
        near = gap.amin(0) < LIMB_PAIR_MARGIN
        self.log(f"limbs: {int(near.sum())} of {len(near)} pairs come within {100 * LIMB_PAIR_MARGIN:g} cm on "
                 f"{len(pick)} labelled frames")
        self.contact_index = dataclasses.replace(self.contact_index, pairs=self.contact_index.pairs[near.to(
            self.contact_index.pairs.device)])

    def batch_loss(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """One batch's weighted loss and its terms (detached 0-d tensors on the device; :meth:`run` reads them in
        one transfer). The windows are drawn on the CPU (the sampler) and their indices moved to the device."""
        B = self.job.train.batch
        pick = self.starts[torch.randint(len(self.starts), (B,), generator=self.sampler)]
        idx = (pick[:, None] + torch.arange(self.win)[None]).to(self.device)
        keep = slice(self.ctx[0], self.win - self.ctx[1])
        f = self.frames
        inp, dp = (f.feats[idx], None) if self.job.kind in TRAINS_SHARED else (self.h[idx], self.dp[idx])
        idx = idx[:, keep]
        y = f.y[idx]
        pos, rot, q = self.ddp(inp, dp, keep, y, f.H[idx], f.B[idx], self.fk, self.lower, self.upper)
        x = self.fk(pos, rot, q)
        terms = motion_losses(x, y, q, self.lower, self.upper, self.kp_w)
        terms["label"] = label_loss(q, rot, f.q_label[idx], f.rot_label[idx])
        wts = self.job.losses.model_dump()
        if wts["label_root"] > 0:
            terms["label_root"] = root_label_loss(pos, f.pos_label[idx])
        if self.contact_terms:  # on the batch's first contact_windows windows (a random draw like the rest)
            k = self.job.train.contact_windows or B
            p = self.contact_fk.points(pos[:k], rot[:k], q[:k], "contact")
            terms |= contact_losses(p, self.contact_index, f.support[idx[:k]], terms=self.contact_terms)
        total = sum(wts[k] * v for k, v in terms.items())
        return total, {k: v.detach() for k, v in terms.items()} | {"total": total.detach()}

    def lr_at(self, step: int, elapsed_s: float = 0.0) -> float:
        """Linear warm-up, then a cosine down to 5 % of ``lr``. With ``time_limit_min`` the cosine's progress is the
        larger of the step fraction and the fraction of the time limit spent (``elapsed_s``, training seconds of
        this job so far), so the rate reaches its floor by the deadline on a machine slower than the step count
        assumed, instead of being cut off half-way down."""
        t = self.job.train
        if step < t.warmup:
            return t.lr * (step + 1) / t.warmup
        frac = (step - t.warmup) / max(1, t.steps - t.warmup)
        if t.time_limit_min:
            frac = max(frac, elapsed_s / (60 * t.time_limit_min))
        return t.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(1.0, frac))))

    # ------------------------------------------------------------------------------------- checkpoints
    def save_checkpoint(self) -> None:
        if self.rank:
            return
        tensors = {f"net.{k}": v.detach().cpu().clone().contiguous() for k, v in self.net.state_dict().items()}
        opt_t, groups = _flat_optim(self.opt)
        tensors |= opt_t
        tensors["rng.sampler"] = self.sampler.get_state()
        md = {"step": str(self.step), "param_groups": groups, "job": self.job.to_yaml(),
              "elapsed_s": f"{self.elapsed_before + time.perf_counter() - self._t0:.1f}"}
        atomic_write_bytes(self.out / CHECKPOINT, st_save(tensors, metadata=md))
        atomic_write_text(self.out / "history.json", json.dumps(self.history))

    def load_checkpoint(self) -> bool:
        p = self.out / CHECKPOINT
        if not p.is_file():
            return False
        raw = p.read_bytes()
        tensors = st_load(raw)  # CPU tensors: load_state_dict copies them onto the parameters' device
        from safetensors import safe_open

        with safe_open(str(p), framework="pt") as f:
            md = f.metadata()
        self.net.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("net.")})
        _unflat_optim(self.opt, tensors, md["param_groups"])
        self.sampler.set_state(tensors["rng.sampler"])
        self.step = int(md["step"])
        self.elapsed_before = float(md.get("elapsed_s", 0.0))
        hist = self.out / "history.json"
        self.history = json.loads(hist.read_text())[: self.step] if hist.is_file() else []
        return True

    # --------------------------------------------------------------------------------------------- run
    def run(self, resume: bool = False) -> dict:
        self.out.mkdir(parents=True, exist_ok=True)
        if self.rank == 0:
            atomic_write_text(self.out / "job.yaml", self.job.to_yaml())
        if resume and self.load_checkpoint():
            self.log(f"resumed at step {self.step}")
        # the sampler's state is restored above; rank offsets keep ranks apart
        self.prepare()
        t = self.job.train
        start = self._t0 = time.perf_counter()
        bar = None
        if self.progress and self.rank == 0:
            from tqdm import tqdm

            bar = tqdm(total=t.steps, initial=self.step, desc=f"{self.job.kind} {self.emb.name}", unit="step",
                       file=sys.stderr, dynamic_ncols=True)
        stopped_early = False
        while self.step < t.steps:
            lr = self.lr_at(self.step, self.elapsed_before + time.perf_counter() - start)
            for g in self.opt.param_groups:
                g["lr"] = lr
            loss, terms = self.batch_loss()
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.params, 1.0)
            self.opt.step()
            parts = dict(zip(terms, torch.stack(list(terms.values())).tolist(), strict=True))  # one device sync
            self.step += 1
            self.history.append({"step": self.step, **parts})
            if bar:
                bar.update(1)
                bar.set_postfix(loss=f"{parts['total']:.4f}", geo=f"{parts['geo']:.4f}")
            if self.step % t.checkpoint_every == 0 or self.step == t.steps:
                self.save_checkpoint()
            if t.time_limit_min and (self.elapsed_before + time.perf_counter() - start) > 60 * t.time_limit_min:
                self.save_checkpoint()
                stopped_early = True
                self.log(f"time limit reached at step {self.step}")
                break
        if bar:
            bar.close()
        elapsed = self.elapsed_before + time.perf_counter() - start
        return self.finish(elapsed, stopped_early) if self.rank == 0 else {}

    def decoder(self, keyframe_steps: int = KEYFRAME_STEPS) -> Decoder:
        return Decoder(self.cfg, self.shared, self.head, self.emb, {}, keyframe_steps=keyframe_steps)

    def finish(self, elapsed: float, stopped_early: bool) -> dict:
        self.net.cpu()  # evaluated and saved as the decoder ships: on the CPU
        self.shared.cpu()
        held = heldout_motions(self.job.data, self.cfg.fps)
        metrics = evaluate_decoder(self.decoder(), held) if held else {}  # as shipped: with the keyframe stage
        network = evaluate_decoder(self.decoder(keyframe_steps=0), held) if held else {}
        meta = {
            "job": self.job.model_dump(mode="json"),
            "steps": self.step, "train_seconds": round(elapsed, 1), "stopped_early": stopped_early,
            "frames": len(self.table), "heldout": metrics, "heldout_network": network, "robot": self.emb.name,
            "spec_sha256": self.emb.spec_sha256, "shared": self.shared_meta or None,
            "versions": {"br_sdk": _version(), "torch": torch.__version__, "python": platform.python_version()},
            "machine": {"cpu": platform.machine(), "threads": torch.get_num_threads(),
                        "device": describe(self.device), "ranks": self.world},
        }
        bundle = save_bundle(self.out / "decoder.safetensors", self.cfg, self.shared, self.head, self.emb, meta)
        files = {"decoder": str(bundle)}
        if self.job.kind == "pretrain":
            files["shared"] = str(save_bundle(self.out / "shared.safetensors", self.cfg, self.shared, None, None,
                                              {"pretrained_on": self.emb.name, **meta}))
        doc = {"robot": self.emb.name, "kind": self.job.kind, "steps": self.step, "train_seconds": round(elapsed, 1),
               "stopped_early": stopped_early, "heldout": metrics, "heldout_network": network, "files": files,
               "final_loss": self.history[-1] if self.history else None}
        # the run directory's record names its files relative to itself (it is published as is)
        atomic_write_text(self.out / "metrics.json",
                          json.dumps(doc | {"files": {k: Path(v).name for k, v in files.items()}}, indent=2))
        plot_curves(self.history, self.out / "curves.png", f"{self.job.kind} {self.emb.name}")
        return doc


def _version() -> str:

    return __version__


def plot_curves(history: list[dict], path: Path, title: str) -> None:
    """Loss terms over steps (log scale), smoothed, as a PNG."""
    if not history:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([h["step"] for h in history])
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k in ("total", "geo", "world", "dir", "trans", "ori", "temp", "lim", "label", "label_root", *CONTACT_TERMS):
        v = np.array([h.get(k, np.nan) for h in history])
        if np.all(~np.isfinite(v)) or np.nanmax(v) <= 0:
            continue
        n = max(1, len(v) // 100)
        sm = np.convolve(v, np.ones(n) / n, mode="valid")
        ax.plot(steps[n - 1:], sm, label=k, lw=1.5 if k == "total" else 1)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.legend(ncol=4, fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()  # rendered in memory, then written atomically: no fixed temporary name beside it
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
