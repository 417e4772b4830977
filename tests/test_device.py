"""Devices: ``--device`` / the job's ``device`` resolve as documented, a CUDA device this machine lacks is a one-line
error naming the flag, the trainer's and the decoder's tensors all reach the device (the ``meta`` device stands in
for a GPU: an op mixing it with a CPU tensor raises), checkpoints resume on another device, and the int8 CPU path
computes what float32 computes up to its rounding.

CUDA itself is not exercised here unless this machine has it (``docs/hardware.md``)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
import yaml
from minirobot import mini_networks

import br_sdk
from br_sdk.cli import main
from br_sdk.core import device as devmod
from br_sdk.core.device import (
    DECODE_CUDA_MIN_FRAMES,
    DeviceError,
    check_device,
    cuda_devices,
    ddp_backend,
    decoding_device,
    resolve_device,
    training_device,
)

NO_CUDA = pytest.mark.skipif(cuda_devices() > 0, reason="this machine has CUDA: the no-CUDA errors cannot occur")
TINY = {
    "kind": "pretrain", "robot": "mini_humanoid", "seed": 3, "corrections": 1,
    "model": {"hidden": 32, "head_hidden": 32, "dilations": [1, 2]},
    "data": {"generated_minutes": 0.1, "robot_space_minutes": 0.05, "heldout_minutes": 0.05},
    "train": {"steps": 2, "batch": 4, "window": 8, "checkpoint_every": 2, "threads": 1, "warmup": 1},
}


def test_device_strings_are_checked_and_normalised():
    assert [check_device(s) for s in ("auto", " CPU ", "cuda", "cuda:3")] == ["auto", "cpu", "cuda", "cuda:3"]
    for bad in ("gpu", "cpu:0", "cuda:x", "cuda:", "auto:1", ""):
        with pytest.raises(DeviceError) as e:
            check_device(bad, field="--device")
        assert e.value.field == "--device" and "cuda:N" in e.value.fix
    assert resolve_device("cpu") == torch.device("cpu")
    assert ddp_backend(torch.device("cpu")) == "gloo" and ddp_backend(torch.device("cuda", 1)) == "nccl"


@NO_CUDA
def test_cuda_where_there_is_none_names_the_flag_and_the_fix():
    assert resolve_device("auto") == torch.device("cpu")
    assert decoding_device("auto", 10 * DECODE_CUDA_MIN_FRAMES) == torch.device("cpu")
    for spec in ("cuda", "cuda:0"):
        with pytest.raises(DeviceError) as e:
            resolve_device(spec, field="--device")
        err = e.value
        assert err.field == "--device" and "CUDA" in err.problem and "--device cpu" in err.fix
        assert "\n" not in str(err)


def test_auto_follows_cuda_and_the_motion_length(monkeypatch):
    """With GPUs visible (their count stands in for torch's): training ``auto`` takes one, ``cuda`` is the GPU
    ``LOCAL_RANK``, decoding ``auto`` takes it from :data:`DECODE_CUDA_MIN_FRAMES` model frames on, and an index
    past the count or ``cuda:N`` under several ranks is refused."""
    monkeypatch.setattr(devmod, "cuda_devices", lambda: 2)
    monkeypatch.delenv("LOCAL_RANK", raising=False)
    assert resolve_device("auto") == torch.device("cuda", 0)
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    assert decoding_device("auto", DECODE_CUDA_MIN_FRAMES - 1) == torch.device("cpu")
    assert decoding_device("auto", DECODE_CUDA_MIN_FRAMES) == torch.device("cuda", 0)
    assert decoding_device("cpu", 10 * DECODE_CUDA_MIN_FRAMES) == torch.device("cpu")
    monkeypatch.setenv("LOCAL_RANK", "1")
    assert resolve_device("cuda") == torch.device("cuda", 1)
    monkeypatch.setenv("LOCAL_RANK", "2")
    with pytest.raises(DeviceError, match="2 CUDA GPUs are visible"):
        resolve_device("auto", field="device")
    monkeypatch.setenv("WORLD_SIZE", "2")
    with pytest.raises(DeviceError, match="every torchrun rank on one GPU") as e:
        training_device("cuda:0")
    assert e.value.field == "device"


def _job(tmp_path, **over) -> dict:
    return json.loads(json.dumps(TINY)) | {"out": str(tmp_path / "run")} | over


@NO_CUDA
def test_job_file_asking_for_cuda_is_one_line(tmp_path, mini_spec, capsys):
    br_sdk.register_robot(mini_spec)
    job = tmp_path / "job.yaml"
    job.write_text(yaml.safe_dump(_job(tmp_path, device="cuda")))
    assert main(["pretrain", "--job", str(job), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(job.resolve()) in err and ": device:" in err and "cpu" in err
    assert main(["pretrain", "--job", str(job), "--device", "cuda:1", "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--device" in err
    job.write_text(yaml.safe_dump(_job(tmp_path, device="gpu")))
    assert main(["pretrain", "--job", str(job)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "device" in err and "unknown device 'gpu'" in err


def test_train_device_parameter_names_itself_and_the_cli_its_flag(tmp_path, capsys):
    """learn.runs' ``device`` parameter is checked before the run, its error naming the parameter (no file); the CLI
    line names ``--device``; the job file's own bad device names the file and its field."""
    from br_sdk.learn.runs import prepare_job

    job = tmp_path / "job.yaml"
    job.write_text(yaml.safe_dump(_job(tmp_path)))
    with pytest.raises(DeviceError) as e:
        prepare_job("pretrain", job=job, device="gpu")
    assert e.value.field == "device" and e.value.file is None and "unknown device 'gpu'" in e.value.problem
    assert prepare_job("pretrain", job=job, device="CPU").device == "cpu"
    assert main(["pretrain", "--job", str(job), "--device", "gpu"]) == 2
    assert capsys.readouterr().err == f"error: --device: {e.value.problem} (fix: {e.value.fix})\n"


@NO_CUDA
@pytest.mark.parametrize("argv", [["retarget", "X", "--robot", "mini_humanoid", "--out", "o.npz"],
                                  ["evaluate", "X", "--robot", "mini_humanoid"],
                                  ["bench", "--robot", "mini_humanoid"]])
def test_decoding_commands_refuse_a_missing_gpu_in_one_line(argv, capsys, tmp_path, mini_spec):
    from br_sdk.human.generator import generate_clip

    br_sdk.register_robot(mini_spec)
    human = tmp_path / "h.npz"
    np.savez(human, keypoints=generate_clip("walk", seed=0, duration=1.0).keypoints, fps=np.float64(30.0))
    argv = [str(human) if a == "X" else a for a in argv]
    assert main([*argv, "--device", "cuda", "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--device" in err and "CUDA" in err


@pytest.fixture
def meta_trainer(monkeypatch, mini_spec, tmp_path):
    """A Trainer whose device is ``meta``: tensors without data, so a CPU tensor left in the computation raises."""
    import br_sdk.learn.trainer as trainer_mod
    from br_sdk.learn.jobs import job_from_dict

    br_sdk.register_robot(mini_spec)

    def make(**over):
        with monkeypatch.context() as m:
            m.setattr(trainer_mod, "training_device", lambda *a, **k: torch.device("meta"))
            return trainer_mod.Trainer(job_from_dict(_job(tmp_path, **over)), progress=False, log=lambda *a: None)

    return make


@pytest.mark.parametrize("kind", ["pretrain", "adapt"])
def test_training_batch_model_fk_and_losses_live_on_the_device(meta_trainer, kind):
    """Pretraining and adaptation (the shipped shared model, frozen, evaluated once over the table on the device)."""
    over = {"kind": kind, "model": {}} if kind == "adapt" else {}
    tr = meta_trainer(correction_gradient=True, **over)
    tr.prepare()
    if kind == "adapt":
        assert tr.h.device.type == "meta" and not any(p.requires_grad for p in tr.shared.parameters())
    loss, terms = tr.batch_loss()
    loss.backward()
    assert loss.device.type == "meta" and {t.device.type for t in terms.values()} == {"meta"}
    assert all(p.grad is not None and p.grad.device.type == "meta" for p in tr.params)
    assert {b.device.type for b in tr.fk.buffers()} == {"meta"}
    assert {b.device.type for b in br_sdk.get_robot("mini_humanoid").fk.buffers()} == {"cpu"}  # a copy moved


@pytest.mark.filterwarnings("ignore:for .*copying from a non-meta parameter")
def test_a_cpu_checkpoint_resumes_on_another_device(meta_trainer, tmp_path):
    from br_sdk.learn.jobs import job_from_dict
    from br_sdk.learn.trainer import Trainer

    cpu = Trainer(job_from_dict(_job(tmp_path, device="cpu")), progress=False, log=lambda *a: None)
    cpu.run()
    other = meta_trainer()
    assert other.load_checkpoint() and other.step == cpu.step == 2
    assert {p.device.type for p in other.net.parameters()} == {"meta"}
    state = [v for st in other.opt.state.values() for k, v in st.items() if k != "step"]
    assert state and {v.device.type for v in state} == {"meta"}  # Adam's moments follow their parameters


@pytest.fixture
def mini_decoder(mini_spec):
    from br_sdk.retargeting.decoder import Decoder

    emb = br_sdk.register_robot(mini_spec)
    cfg, shared, head = mini_networks(emb)
    return lambda **k: Decoder(cfg, shared, head, emb, {}, **({"precision": "float32", "keyframe_steps": 0} | k))


def test_the_decoders_network_runs_on_the_device(mini_decoder):
    from br_sdk.human.generator import generate_clip

    dec = mini_decoder()
    kp = generate_clip("walk", seed=2, duration=2.0).keypoints.astype(np.float32)
    feats, H, B, y = dec.observations(kp, dec.cfg.fps)
    stack = dec.stack(torch.device("meta"))
    pos, rot, q = dec.run_network(stack, feats, H, B, y)  # inputs on the CPU, copied to the stack's device
    assert {t.device.type for t in (pos, rot, q)} == {"meta"}
    assert (pos.shape, rot.shape, q.shape) == ((len(kp), 3), (len(kp), 3, 3), (len(kp), dec.robot.dof))
    assert {p.device.type for p in dec.shared.parameters()} == {"cpu"}  # the loaded model stays where it was
    with torch.inference_mode():
        cpu = [t.numpy() for t in dec.run_network(dec.stack(torch.device("cpu")), feats, H, B, y)]
    out = dec.predict(kp, dec.cfg.fps, smooth=0)
    assert dec.last_device == "cpu"
    np.testing.assert_array_equal(out[0], cpu[0])


def test_linear_temporal_block_computes_the_convolution():
    from br_sdk.nets.model import TemporalBlock
    from br_sdk.retargeting.decoder import LinearTemporalBlock

    torch.manual_seed(1)
    for causal in (False, True):
        block = TemporalBlock(16, 3, 2, causal)
        x = torch.randn(2, 25, 16)
        ref = x + torch.nn.functional.gelu(block.norm(block.conv(torch.nn.functional.pad(
            x.transpose(1, 2), block.pad, mode="replicate")).transpose(1, 2)))  # the convolution, independently
        torch.testing.assert_close(LinearTemporalBlock(block)(x), ref, atol=1e-5, rtol=1e-5)


def test_int8_layers_stay_close_to_float32(mini_decoder):
    """int8 dynamic quantisation: every linear layer replaced, outputs within int8 rounding of float32's."""
    from br_sdk.human.generator import generate_clip
    from br_sdk.retargeting.decoder import INT8_FLOAT_LAYERS, LinearTemporalBlock, int8_available, int8_layers

    if not int8_available():
        pytest.skip("no int8 kernels on this CPU (x86-64 with AVX2 and fbgemm needed)")
    f32, i8 = mini_decoder(), mini_decoder(precision="int8")
    assert i8.active_precision == "int8" and i8.precision_reason == "asked for"
    q = int8_layers(f32.shared)
    kept = {n for n, m in q.named_modules() if type(m) is torch.nn.Linear}  # the rest replaced, temporal ones too
    assert kept == {n for n, m in f32.shared.named_modules() if type(m) is torch.nn.Linear
                    and n.startswith(INT8_FLOAT_LAYERS)} and len(kept) < 5
    assert sum(1 for m in q.modules() if isinstance(m, LinearTemporalBlock)) == len(f32.cfg.dilations)
    clip = generate_clip("walk", seed=2, duration=2.0)
    a, b = f32.decode(clip), i8.decode(clip)
    dq = np.abs(a.dof_pos - b.dof_pos)
    assert 0 < dq.max() < 0.05 and dq.mean() < 0.01  # rad, with outputs of O(0.1–1) rad
    np.testing.assert_allclose(a.root_pos, b.root_pos, atol=5e-3)


def test_auto_precision_on_an_avx2_only_cpu_is_int8():
    """ATen capped at AVX2 (as on an AVX2-only x86 CPU): no bfloat16, so ``auto`` takes the int8 layers and says
    why (in a subprocess: the capability is read once per process)."""
    code = ("import torch, json; from br_sdk.retargeting.decoder import cpu_precision, native_bf16; "
            "print(json.dumps([torch.backends.cpu.get_cpu_capability(), native_bf16(), *cpu_precision('auto')]))")
    env = {**os.environ, "ATEN_CPU_CAPABILITY": "avx2"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    cap, bf16, active, why = json.loads(r.stdout.strip().splitlines()[-1])
    if cap != "AVX2":
        pytest.skip(f"this CPU cannot run the AVX2 kernels ({cap})")
    assert not bf16 and active == "int8" and "no bfloat16" in why
