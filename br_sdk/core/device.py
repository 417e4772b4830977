"""Where tensors live: ``--device {auto,cpu,cuda,cuda:N}`` and the ``device`` field of job files.

:func:`resolve_device` turns a device string into a :class:`torch.device`, refusing a CUDA device that this machine
or this build of torch does not have with one line that names the parameter (or job-file field; the CLI maps it
to its flag) and the fix.

- **Training** (:func:`training_device`): ``auto`` is the GPU when CUDA is present, else the CPU. Under
  ``torchrun`` each rank takes the GPU ``LOCAL_RANK`` (one GPU per rank).
- **Decoding** (:func:`decoding_device`): ``auto`` is the CPU, unless CUDA is present and the motion has at least
  :data:`DECODE_CUDA_MIN_FRAMES` model frames: a short clip is decoded faster on the CPU than it takes to launch
  the network's kernels and copy its tensors to a GPU and back.

The decoder's keyframe stage (numba kernels) runs on the CPU whatever the device; ``docs/hardware.md`` has the rules.
"""
from __future__ import annotations

import os
import re

import torch

from br_sdk.core.errors import BrSdkError

DEVICES = ("auto", "cpu", "cuda", "cuda:N")
"""The accepted device strings (``cuda:N`` with N a GPU index)."""
DECODE_CUDA_MIN_FRAMES = 20_000
"""Model frames (30 fps: about 11 minutes) from which ``auto`` decodes on a CUDA GPU rather than the CPU. A
documented constant, not a measured crossover: per motion the GPU pays a fixed cost (host ↔ device copies of the
inputs and outputs, kernel launches of ~30 small layers, synchronisation before the CPU keyframe stage) that the CPU
does not, and the CPU decodes tens of thousands of frames per second, so only long motions (or many motions
concatenated) gain; ``benchmarks/bench_cpu_paths.py --device cuda`` measures both on a machine with a GPU."""
AVX2_EMULATION_ENV = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2",
                      "FBGEMM_ENABLE_INSTRUCTIONS": "AVX2", "NUMBA_CPU_NAME": "haswell"}
"""Environment under which a process on an x86 CPU with AVX-512 / AMX behaves as on an AVX2-only one for every
library the decoder uses: ATen's kernels (then ``torch.backends.cpu.get_cpu_capability()`` reads ``AVX2`` and no
bfloat16 is reported native), oneDNN, MKL's GEMMs, fbgemm's int8 kernels and numba's code generation
(``docs/hardware.md``). Set before the process starts; caches, clocks and core counts stay the machine's."""
_PATTERN = re.compile(r"^(auto|cpu|cuda)(?::(\d+))?$")


class DeviceError(BrSdkError):
    """A device string is malformed, or names a device this machine does not have."""


def check_device(spec: str, *, field: str = "device", file: str | None = None) -> str:
    """``spec`` normalised (lower case, stripped) when it is one of :data:`DEVICES`, else :class:`DeviceError`."""
    s = str(spec).strip().lower()
    m = _PATTERN.match(s)
    if not m or (m.group(2) is not None and m.group(1) != "cuda"):
        raise DeviceError(f"unknown device {spec!r}", file=file, field=field,
                          fix="use auto, cpu, cuda or cuda:N (N = a GPU index, e.g. cuda:0)")
    return s


def cuda_devices() -> int:
    """How many CUDA GPUs this process can use (0 without a CUDA build of torch or without a GPU)."""
    return torch.cuda.device_count() if torch.cuda.is_available() else 0


def _no_cuda(spec: str, field: str, file: str | None) -> DeviceError:
    if torch.version.cuda is None:
        why = f"this torch ({torch.__version__}) is built without CUDA"
        fix = (f"use {field} cpu (or auto), or install a CUDA build of torch "
               "(pip install torch --index-url https://download.pytorch.org/whl/cu128)")
    else:
        why = f"no CUDA GPU is visible (torch {torch.__version__}, CUDA {torch.version.cuda})"
        fix = f"use {field} cpu (or auto), or check nvidia-smi and CUDA_VISIBLE_DEVICES"
    return DeviceError(f"{spec!r} asks for a CUDA GPU, but {why}", file=file, field=field, fix=fix)


def local_rank() -> int | None:
    """``LOCAL_RANK`` under ``torchrun`` (this process's index on its machine), else None."""
    v = os.environ.get("LOCAL_RANK")
    return int(v) if v not in (None, "") else None


def resolve_device(spec: str = "auto", *, field: str = "device", file: str | None = None,
                   auto_cuda: bool = True) -> torch.device:
    """The :class:`torch.device` of a device string (:data:`DEVICES`).

    ``auto`` is CUDA when present and ``auto_cuda``, else the CPU. ``cuda`` is the GPU ``LOCAL_RANK`` under
    ``torchrun`` (one GPU per rank), else GPU 0. Asking for CUDA where there is none, or for a GPU index the machine
    does not have, raises :class:`DeviceError` naming ``field`` (the CLI flag or the job file's field) and the fix.
    """
    s = check_device(spec, field=field, file=file)
    name, index = _PATTERN.match(s).groups()
    n = cuda_devices()
    if name == "cpu" or (name == "auto" and (n == 0 or not auto_cuda)):
        return torch.device("cpu")
    if n == 0:
        raise _no_cuda(s, field, file)
    if index is None:
        lr = local_rank()
        i = 0 if lr is None else lr
    else:
        i = int(index)
    if i >= n:
        raise DeviceError(f"{s!r} asks for GPU {i}, but {n} CUDA GPU{'s' if n > 1 else ''} "
                          f"{'are' if n > 1 else 'is'} visible", file=file, field=field,
                          fix=f"use cuda:0 … cuda:{n - 1}, or start at most {n} ranks per machine under torchrun")
    return torch.device("cuda", i)


def training_device(spec: str = "auto", *, field: str = "device", file: str | None = None) -> torch.device:
    """The device a training job runs on (:func:`resolve_device`; ``auto`` = CUDA when present). Under ``torchrun``
    with more than one rank an explicit ``cuda:N`` is refused: each rank takes its own GPU (``LOCAL_RANK``)."""
    s = check_device(spec, field=field, file=file)
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and re.match(r"^cuda:\d+$", s):
        raise DeviceError(f"{s!r} puts every torchrun rank on one GPU", file=file, field=field,
                          fix="use cuda (or auto): each rank takes the GPU LOCAL_RANK")
    dev = resolve_device(s, field=field, file=file)
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    return dev


def decoding_device(spec: str, model_frames: int, *, field: str = "device") -> torch.device:
    """The device a decoder runs its network on for a motion of ``model_frames`` frames at the model's rate:
    ``auto`` = CUDA when present and ``model_frames`` ≥ :data:`DECODE_CUDA_MIN_FRAMES`, else the CPU."""
    s = check_device(spec, field=field)
    if s == "auto":
        return resolve_device("auto", field=field, auto_cuda=model_frames >= DECODE_CUDA_MIN_FRAMES)
    return resolve_device(s, field=field)


def ddp_backend(device: torch.device) -> str:
    """The collective backend for tensors on ``device``: NCCL for CUDA tensors, gloo for CPU tensors (NCCL cannot
    reduce CPU tensors, gloo has no fast GPU path)."""
    return "nccl" if torch.device(device).type == "cuda" else "gloo"


def describe(device: torch.device) -> dict:
    """JSON-ready facts about a device: ``device``, and for CUDA the GPU's ``name`` and ``memory_gib``, for the CPU
    torch's ``cpu_capability`` (e.g. ``AVX2``, ``AVX512``) and ``threads``."""
    device = torch.device(device)
    if device.type == "cuda":
        p = torch.cuda.get_device_properties(device)
        return {"device": str(device), "name": p.name, "memory_gib": round(p.total_memory / 2**30, 1)}
    return {"device": "cpu", "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "threads": torch.get_num_threads()}
