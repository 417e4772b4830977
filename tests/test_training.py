"""Training jobs on the mini robot: kill + resume equals an uninterrupted run; 2-process DDP agrees across ranks."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from safetensors.torch import load_file

import br_sdk
from br_sdk.core.errors import BrSdkError

TINY = {
    "kind": "pretrain", "robot": "mini_humanoid", "seed": 3, "corrections": 1,
    "model": {"hidden": 32, "head_hidden": 32, "dilations": [1, 2]},
    "data": {"generated_minutes": 0.3, "robot_space_minutes": 0.15, "heldout_minutes": 0.1},
    "train": {"steps": 24, "batch": 4, "window": 8, "checkpoint_every": 4, "threads": 1, "warmup": 2},
}


def _job(tmp: Path, name: str, **over) -> Path:
    job = json.loads(json.dumps(TINY)) | {"out": str(tmp / name)}
    for k, v in over.items():
        job[k] = v
    p = tmp / f"{name}.yaml"
    p.write_text(yaml.safe_dump(job))
    return p


def _cli(*args, env) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "br_sdk.cli", *map(str, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture
def env(mini_spec, isolated_home):
    br_sdk.register_robot(mini_spec)
    return {**os.environ, "BR_SDK_HOME": str(isolated_home), "OMP_NUM_THREADS": "1"}


STEP_WORKER = """
import json, os, signal, sys
from br_sdk.cli import main
from br_sdk.learn.trainer import Trainer
kill_at, started, batch_loss = int(sys.argv[2]), [], Trainer.batch_loss
def counted(self):
    if self.step == kill_at:  # `kill_at` steps done: die as a kill -9 would, mid-run, nothing flushed
        os.kill(os.getpid(), signal.SIGKILL)
    started.append(self.step)
    return batch_loss(self)
Trainer.batch_loss = counted
rc = main(["pretrain", "--job", sys.argv[1], "--json", *sys.argv[3:]])
print(json.dumps(started), file=sys.stderr)
sys.exit(rc)
"""
"""``br-sdk pretrain`` in a process that counts the training steps it starts (the step count before each, printed
as the last line of stderr) and SIGKILLs itself before the step that follows ``kill_at`` completed steps (-1:
never): a kill at a known step, without polling for a checkpoint."""


def _steps_run(job: Path, *args, kill_at: int = -1, env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", STEP_WORKER, str(job), str(kill_at), *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=300)


def test_killed_and_resumed_job_matches_an_uninterrupted_run(tmp_path, env):
    from safetensors import safe_open

    ref = _cli("pretrain", "--job", _job(tmp_path, "ref"), "--json", env=env)
    assert ref.wait(timeout=300) == 0, ref.stderr.read()
    job = _job(tmp_path, "killed")
    run = tmp_path / "killed"
    every, steps = TINY["train"]["checkpoint_every"], TINY["train"]["steps"]
    kill_at = 2 * every + every // 2  # between two checkpoints: the steps after the last one are lost
    killed = _steps_run(job, kill_at=kill_at, env=env)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    with safe_open(str(run / "checkpoint.safetensors"), framework="pt") as f:
        assert int(f.metadata()["step"]) == 2 * every  # the last checkpoint before the kill
    assert not (run / "decoder.safetensors").exists()
    r = _steps_run(job, "--resume", env=env)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stderr.strip().splitlines()[-1]) == list(range(2 * every, steps))  # from the checkpoint on
    assert json.loads(r.stdout)["steps"] == steps
    a = load_file(tmp_path / "ref" / "decoder.safetensors")
    b = load_file(run / "decoder.safetensors")
    assert a.keys() == b.keys()
    for k in a:
        assert (a[k] - b[k]).abs().max() <= 1e-6, k
    hist, ref_hist = (json.loads((d / "history.json").read_text()) for d in (run, tmp_path / "ref"))
    assert [h["step"] for h in hist] == list(range(1, steps + 1))  # the killed run's steps kept, none twice
    assert [h["total"] for h in hist] == pytest.approx([h["total"] for h in ref_hist], rel=1e-5)
    ref_shared, shared = (load_file(d / "shared.safetensors") for d in (tmp_path / "ref", run))
    assert shared.keys() == ref_shared.keys() and all((shared[k] - ref_shared[k]).abs().max() <= 1e-6 for k in shared)
    saved = yaml.safe_load((run / "job.yaml").read_text())["train"]
    assert {k: saved[k] for k in TINY["train"]} == TINY["train"]
    import matplotlib.image

    assert matplotlib.image.imread(run / "curves.png").ndim == 3  # a readable image, not just a file
    # held-out metrics of the decoder as shipped (keyframe stage) and of its network alone; the stage only helps
    m = json.loads((run / "metrics.json").read_text())
    assert m["heldout"]["mampjpe_mm"] < m["heldout_network"]["mampjpe_mm"]


def test_two_process_ddp_keeps_ranks_in_sync(tmp_path, env):
    """Two torchrun ranks with ``device: cpu`` reduce CPU tensors over gloo (NCCL cannot) and stay in sync.
    ``--standalone``: torchrun binds a free rendezvous port itself (a port picked here and then freed could be taken
    by another process before torchrun binds it)."""
    job = _job(tmp_path, "ddp", train=TINY["train"] | {"steps": 4}, device="cpu")
    result = tmp_path / "ddp.json"
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                        str(Path(__file__).parent / "ddp_worker.py"), str(job), str(result)], env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads(result.read_text())
    assert doc["world"] == 2 and doc["steps"] == 4
    assert doc["backend"] == "gloo" and doc["device"] == "cpu"
    assert doc["max_rank_diff"] == 0.0
    assert doc["moved"] > 0  # the weights did train


def test_proportion_augmentation_keeps_the_robot_targets():
    """A body of other proportions doing the same motion has the same robot targets (eq. 4 keeps directions)."""
    import numpy as np

    from br_sdk.human.alignment import link_vectors, robot_targets
    from br_sdk.human.generator import generate_clip
    from br_sdk.learn.data import augment_proportions

    m = generate_clip("walk_turn", seed=1, duration=3.0)
    aug = augment_proportions(m, np.random.default_rng(0), 0.12)
    f = np.asarray(aug.meta["proportion_factors"])
    assert np.abs(np.log(f)).max() > 0.02  # proportions did change
    lv0, lv1 = link_vectors(m.keypoints), link_vectors(aug.keypoints)
    np.testing.assert_allclose(np.linalg.norm(lv1, axis=-1), np.linalg.norm(lv0, axis=-1) * f, rtol=1e-4)
    lr = np.linspace(0.1, 0.4, 17)
    np.testing.assert_allclose(robot_targets(aug.keypoints, lr), robot_targets(m.keypoints, lr), atol=1e-3)


def test_trunk_augmentation_moves_the_chest_and_shoulders_but_not_the_robot_targets():
    """Another skeleton's trunk (torso keypoint elsewhere on the axis, shoulders higher or lower) on the same motion:
    the input changes by centimetres, a robot's targets (which conform the trunk to the robot's) do not."""
    import numpy as np

    from br_sdk.human.alignment import Trunk, robot_targets, trunk_fraction
    from br_sdk.human.generator import generate_clip
    from br_sdk.learn.data import augment_proportions

    m = generate_clip("wave", seed=3, duration=3.0)
    robot = Trunk(0.6, np.zeros(3), np.array([[0.0, 0.8, 0.6], [0.0, -0.8, 0.6]]))
    lr = np.linspace(0.1, 0.4, 17)
    rng = np.random.default_rng(0)
    fractions, elevations = [], []
    for _ in range(4):
        aug = augment_proportions(m, rng, 0.0, trunk_fraction_range=(0.5, 0.9), shoulder_elevation_deg=12)
        assert np.abs(aug.keypoints - m.keypoints).max() > 0.02
        np.testing.assert_allclose(robot_targets(aug.keypoints, lr, trunk=robot),
                                   robot_targets(m.keypoints, lr, trunk=robot), atol=1e-5)
        fractions.append(trunk_fraction(aug.keypoints[0]))
        elevations.append(Trunk.from_keypoints(aug.keypoints[0]).shoulder_dirs[0, 2])
    assert np.ptp(fractions) > 0.05 and np.ptp(elevations) > 0.05


def test_direction_augmentation_turns_links_rigidly():
    """Turned links keep their (scaled) lengths; σ = 0 leaves the proportion augmentation unchanged."""
    import numpy as np

    from br_sdk.human.alignment import link_vectors
    from br_sdk.human.generator import generate_clip
    from br_sdk.learn.data import augment_proportions

    m = generate_clip("reach", seed=2, duration=3.0)
    plain = augment_proportions(m, np.random.default_rng(4), 0.12)
    same = augment_proportions(m, np.random.default_rng(4), 0.12, 0.0)
    np.testing.assert_array_equal(plain.keypoints, same.keypoints)
    turned = augment_proportions(m, np.random.default_rng(4), 0.12, 10.0)
    f = np.asarray(turned.meta["proportion_factors"])
    l0 = np.linalg.norm(link_vectors(m.keypoints), axis=-1)
    np.testing.assert_allclose(np.linalg.norm(link_vectors(turned.keypoints), axis=-1), l0 * f, rtol=1e-4)
    v0, v1 = link_vectors(m.keypoints), link_vectors(turned.keypoints)
    cos = (v0 * v1).sum(-1) / np.linalg.norm(v0, axis=-1) / np.linalg.norm(v1, axis=-1)
    assert cos.min() < np.cos(np.radians(1.0))  # directions did turn
    from br_sdk.core.geometry import kabsch

    for i in range(v0.shape[1]):  # ... by one constant rotation per link: v1 = f R v0 for every frame
        x = np.concatenate([v0[:, i], -v0[:, i]]).astype(np.float64)  # ± copies: centroid 0, a pure rotation
        y = np.concatenate([v1[:, i], -v1[:, i]]).astype(np.float64) / f[i]
        r, _ = kabsch(x, y)
        np.testing.assert_allclose(x @ r.T, y, atol=2e-4)


def test_distal_augmentation_bends_hands_and_feet_only(mini_spec, isolated_home):
    """Hand and foot links of a human clip turn (by a time-varying rotation, lengths kept) and nothing else moves;
    a robot-space clip is left alone, so its joint labels hold."""
    import numpy as np

    from br_sdk.core.keypoints import LINK_NAMES
    from br_sdk.human.alignment import link_vectors
    from br_sdk.human.generator import generate_clip
    from br_sdk.learn.data import DISTAL_LINKS, augment_proportions, robot_space_motions

    m = generate_clip("walk", seed=1, duration=4.0)
    bent = augment_proportions(m, np.random.default_rng(2), 0.0, distal_sigma_deg=20)
    v0, v1 = link_vectors(m.keypoints), link_vectors(bent.keypoints)
    np.testing.assert_allclose(np.linalg.norm(v1, axis=-1), np.linalg.norm(v0, axis=-1), rtol=1e-4)
    cos = (v0 * v1).sum(-1) / np.linalg.norm(v0, axis=-1) / np.linalg.norm(v1, axis=-1)
    angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))  # [T, 17]
    distal = [LINK_NAMES.index(n) for n in DISTAL_LINKS]
    others = [i for i in range(len(LINK_NAMES)) if i not in distal]
    assert angle[:, others].max() < 0.05
    assert np.median(angle[:, distal]) > 5  # σ = 20° per axis: typically tens of degrees
    assert np.ptp(angle[:, distal], axis=0).min() > 1  # ... and it varies over the clip
    emb = br_sdk.register_robot(mini_spec)
    (r,) = robot_space_motions(emb, 8 / 60, seed=5, fps=30.0)
    same = augment_proportions(r, np.random.default_rng(2), 0.0, distal_sigma_deg=20)
    np.testing.assert_allclose(same.keypoints, r.keypoints, atol=1e-5)
    assert "dof" in same.meta


def test_robot_space_labels_reproduce_the_keypoints_and_survive_proportion_augmentation(mini_spec, isolated_home):
    """MuJoCo FK of a robot-space clip's joint/root labels gives its keypoints up to the per-frame grounding shift,
    and the robot targets of a proportion-augmented copy are the same keypoints again (so its labels hold)."""
    import numpy as np

    from br_sdk.core.geometry import kabsch
    from br_sdk.human.alignment import robot_targets
    from br_sdk.learn.data import augment_proportions, robot_space_motions
    from br_sdk.robots.embodiment import mj_points

    emb = br_sdk.register_robot(mini_spec)
    (m,) = robot_space_motions(emb, 8 / 60, seed=5, fps=30.0, spread=0.9, tilt_deg=20)
    qpos = np.concatenate([np.zeros((m.num_frames, 3)), m.meta["root_quat"], m.meta["dof"]], 1)
    pts = emb.keypoint_points()
    fk = np.stack([mj_points(emb.model, q, pts) for q in qpos])
    shift = (m.keypoints - fk).mean(1, keepdims=True)
    np.testing.assert_allclose(shift[..., :2], 0, atol=1e-5)  # only lifted, never moved sideways or turned
    np.testing.assert_allclose(m.keypoints, fk + shift, atol=1e-5)
    # the root position label is where that lift puts the root: FK of all three labels gives the keypoints
    qpos = np.concatenate([m.meta["root_pos"], m.meta["root_quat"], m.meta["dof"]], 1)
    np.testing.assert_allclose(np.stack([mj_points(emb.model, q, pts) for q in qpos]), m.keypoints, atol=1e-5)
    aug = augment_proportions(m, np.random.default_rng(0), sigma=0.15)
    assert "dof" in aug.meta
    y = robot_targets(aug.keypoints, emb.scale_vector())
    r, _ = kabsch(y, fk)
    np.testing.assert_allclose(r, np.broadcast_to(np.eye(3), r.shape), atol=1e-4)  # no rotation: labels still hold
    assert "dof" not in augment_proportions(m, np.random.default_rng(0), 0.15, direction_sigma_deg=5).meta
    assert "root_pos" not in aug.meta  # the copy's pelvis path is rescaled: its root label would not hold


def test_published_run_records_relative_paths_and_reruns_from_the_registry(tmp_path, env, monkeypatch):
    """publish() copies a run into the registry with a job whose ``out`` still points at the run directory and a
    metrics.json that names files, not absolute paths of the machine that trained it."""
    import br_sdk.learn.publish as publish_mod
    from br_sdk.learn.jobs import load_job
    from br_sdk.learn.publish import publish

    job = _job(tmp_path, "pub", train=TINY["train"] | {"steps": 4})
    r = _cli("pretrain", "--job", job, "--json", env=env)
    assert r.wait(timeout=300) == 0, r.stderr.read()
    decoders = tmp_path / "checkout" / "registry" / "decoders"
    monkeypatch.setattr(publish_mod, "DECODERS_DIR", decoders)
    with pytest.raises(BrSdkError, match="source checkout"):  # not a checkout: no pyproject.toml beside registry/
        publish(tmp_path / "pub", "mini_humanoid", shared=True)
    assert not decoders.exists()
    (tmp_path / "checkout" / "pyproject.toml").parent.mkdir(parents=True)
    (tmp_path / "checkout" / "pyproject.toml").write_text("")
    dest = publish(tmp_path / "pub", "mini_humanoid", shared=True)
    metrics = json.loads((dest / "metrics.json").read_text())
    assert metrics["files"] == {"decoder": "decoder.safetensors", "shared": "shared.safetensors"}
    for folder in (dest, decoders / "shared"):
        again = load_job(folder / "job.yaml")
        assert again.out_dir.resolve() == (tmp_path / "pub").resolve()
    card = json.loads((dest / "card.json").read_text())
    assert card["steps"] == 4 and card["size_bytes"] == (dest / "decoder.safetensors").stat().st_size
    distilled = publish(tmp_path / "pub", "mini_humanoid", variant="distilled")  # its own folder, beside the full one
    assert distilled == dest / "distilled" and (distilled / "decoder.safetensors").is_file()
    card = json.loads((distilled / "card.json").read_text())
    assert card["file"] == "decoders/mini_humanoid/distilled/decoder.safetensors"
    assert load_job(distilled / "job.yaml").out_dir.resolve() == (tmp_path / "pub").resolve()


def test_learning_rate_reaches_its_floor_by_the_time_limit():
    """With a time limit, the cosine follows the larger of step and time progress (hand-computed values)."""
    import math
    from types import SimpleNamespace

    from br_sdk.learn.jobs import job_from_dict
    from br_sdk.learn.trainer import Trainer

    def lr(time_limit, step, elapsed):
        job = job_from_dict({"kind": "adapt", "robot": "x", "out": "o", "train": {
            "steps": 1000, "lr": 1.0, "warmup": 0, "time_limit_min": time_limit}})
        return Trainer.lr_at(SimpleNamespace(job=job), step, elapsed)

    assert lr(None, 500, 10_000) == pytest.approx(0.05 + 0.95 * 0.5)  # no limit: steps only
    assert lr(10, 500, 60) == pytest.approx(0.05 + 0.95 * 0.5)  # steps ahead of time
    assert lr(10, 100, 300) == pytest.approx(0.05 + 0.95 * 0.5)  # half the time spent, a tenth of the steps
    assert lr(10, 100, 450) == pytest.approx(0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * 0.75)))
    assert lr(10, 100, 600) == pytest.approx(0.05)  # at the deadline: the floor


def test_ik_labels_are_the_oracles_solution_and_feed_the_label_loss(mini_spec, isolated_home):
    """``data.ik_labels``: a generated clip carries retarget_ik's joints and root orientation, build_table turns
    them into (finite) labels, a proportion copy keeps them and a distal-bent copy (turned hands and feet) drops
    them."""
    import numpy as np

    from br_sdk.human.generator import generate_clip
    from br_sdk.learn.data import augment_proportions, build_table, ik_labelled
    from br_sdk.retargeting.ik import retarget_ik

    emb = br_sdk.register_robot(mini_spec)
    m = generate_clip("wave", seed=3, duration=1.0)
    lab = ik_labelled(m, emb)
    ik = retarget_ik(m, emb).motion
    np.testing.assert_array_equal(lab.meta["dof"], ik.dof_pos)
    np.testing.assert_array_equal(lab.meta["root_quat"], ik.root_quat)
    table = build_table(emb, [m, lab], 30.0)
    n = m.num_frames
    assert table.q_label[:n].isnan().all() and table.q_label[n:].isfinite().all()
    assert "dof" in augment_proportions(lab, np.random.default_rng(0), 0.12).meta
    assert "dof" not in augment_proportions(lab, np.random.default_rng(0), 0.12, distal_sigma_deg=20).meta


def test_post_staged_ik_labels_have_the_default_pipelines_soles_and_root(mini_spec, isolated_home):
    """``data.label_post_stages``: the IK labels (joints, root orientation and position) are what planted feet and
    then clearance make of the IK solution, as ``br_sdk.retarget`` would; build_table gives finite root labels on
    those frames only, and the ``label_root`` term is their Smooth-L1 (hand-computed)."""
    import numpy as np
    import torch

    from br_sdk.human.generator import generate_clip
    from br_sdk.learn.data import build_table, ik_labelled
    from br_sdk.nets.losses import root_label_loss
    from br_sdk.retargeting.clearance import clear
    from br_sdk.retargeting.ik import retarget_ik
    from br_sdk.retargeting.planted import held_joints, plant_feet

    emb = br_sdk.register_robot(mini_spec)
    m = generate_clip("walk", seed=3, duration=1.5)
    lab = ik_labelled(m, emb, post_stages=True)
    planted = plant_feet(retarget_ik(m, emb).motion, m, emb)
    want = clear(planted, emb, hold=held_joints(planted, emb))
    assert planted.extras["support"].any()
    for key, field in (("dof", "dof_pos"), ("root_quat", "root_quat"), ("root_pos", "root_pos")):
        np.testing.assert_array_equal(lab.meta[key], getattr(want, field))
    assert not np.array_equal(lab.meta["root_pos"], retarget_ik(m, emb).motion.root_pos)  # the stages moved it
    table = build_table(emb, [m, lab], 30.0)
    n = m.num_frames
    assert table.pos_label[:n].isnan().all() and table.pos_label[n:].isfinite().all()
    pos = torch.zeros(1, 4, 3)
    label = torch.tensor([[[0.01, 0.0, 0.0], [0.1, 0.0, 0.0], [float("nan")] * 3, [0.0, 0.0, 0.0]]])
    # Smooth-L1 at β = 0.02 m: 0.5·0.01²/0.02 and 0.1 − 0.01, over all 4 frames (the unlabelled one adds 0)
    assert float(root_label_loss(pos, label)) == pytest.approx((0.0025 + 0.09) / 4)


def test_teacher_labels_are_the_teachers_output_and_exclude_ik_labels(mini_spec, isolated_home):
    """``data.teacher``: a human clip carries the teacher decoder's joints and root orientation (as decoded, keyframe
    stage included), which build_table turns into finite labels; a job asking for both labellers is refused."""
    import numpy as np
    import pydantic
    import torch

    from br_sdk.human.generator import generate_clip
    from br_sdk.learn.data import build_table, teacher_labelled
    from br_sdk.learn.jobs import DataSpec
    from br_sdk.nets.model import ModelConfig, SharedModel
    from br_sdk.retargeting.decoder import Decoder, new_head

    emb = br_sdk.register_robot(mini_spec)
    cfg = ModelConfig(hidden=16, head_hidden=16)
    torch.manual_seed(0)
    head = new_head(cfg, emb)
    torch.nn.init.normal_(head.joints[-1].weight, std=0.1)  # a teacher whose output is not the nominal pose
    teacher = Decoder(cfg, SharedModel(cfg), head, emb, {}, precision="float32")
    m = generate_clip("wave", seed=3, duration=1.0)
    lab = teacher_labelled(m, teacher)
    out = teacher.decode(m, plant_feet=False)  # the labels the recipes were trained on: the teacher without planting
    np.testing.assert_array_equal(lab.meta["dof"], out.dof_pos)
    np.testing.assert_array_equal(lab.meta["root_quat"], out.root_quat)
    assert np.abs(out.dof_pos - emb.nominal_dof()).max() > 1e-3
    table = build_table(emb, [lab], 30.0)
    assert table.q_label.isfinite().all()
    with pytest.raises(pydantic.ValidationError, match="keep one"):
        DataSpec(ik_labels=True, teacher="unitree_g1")


def test_distill_trains_a_smaller_model_on_the_teacher_and_auto_loads_it_without_bf16(tmp_path, env, monkeypatch):
    """``br-sdk distill NAME --teacher BUNDLE``: a narrower model of its own (its config's widths) trained on the
    teacher's labels, installed as NAME's distilled decoder; ``load_decoder(NAME)`` picks it where the CPU has no
    bfloat16 (float32, saying why) and the full decoder where it has; a distill job without a teacher is refused."""
    from br_sdk.retargeting import decoder as dec_mod

    teach = _cli("pretrain", "--job", _job(tmp_path, "teacher"), "--json", env=env)
    assert teach.wait(timeout=300) == 0, teach.stderr.read()
    teacher = tmp_path / "teacher" / "decoder.safetensors"
    dec_mod.install_decoder(teacher, "mini_humanoid")
    job = _job(tmp_path, "student", kind="distill", model={"hidden": 16, "head_hidden": 16, "dilations": [1]},
               data=TINY["data"] | {"teacher": "mini_humanoid"})
    p = _cli("distill", "mini_humanoid", "--job", job, "--teacher", teacher, "--json", env=env)
    assert p.wait(timeout=300) == 0, p.stderr.read()
    doc = json.loads(p.stdout.read())
    assert doc["kind"] == "distill" and "shared" not in doc["files"]
    assert Path(doc["installed"]) == dec_mod.installed_decoder("mini_humanoid", "distilled")
    saved = yaml.safe_load((tmp_path / "student" / "job.yaml").read_text())
    assert saved["data"]["teacher"] == str(teacher)

    monkeypatch.setattr(dec_mod, "native_bf16", lambda: False)
    d = dec_mod.load_decoder("mini_humanoid")
    assert (d.variant, d.cfg.hidden, d.active_precision) == ("distilled", 16, "float32")
    assert "bfloat16" in d.variant_reason and "distilled" in d.precision_reason
    assert dec_mod.load_decoder("mini_humanoid", variant="full").cfg.hidden == 32
    assert dec_mod.load_decoder("mini_humanoid", precision="int8" if dec_mod.int8_available() else "float32",
                                variant="auto").variant == ("full" if dec_mod.int8_available() else "distilled")
    monkeypatch.setattr(dec_mod, "native_bf16", lambda: True)
    assert dec_mod.load_decoder("mini_humanoid").variant == "full"
    with pytest.raises(BrSdkError, match="by robot name"):
        dec_mod.load_decoder(teacher, variant="distilled")
    bad = _job(tmp_path, "no_teacher", kind="distill")
    p = _cli("distill", "mini_humanoid", "--job", bad, env=env)
    assert p.wait(timeout=60) == 2 and "data.teacher" in p.stderr.read()


def test_a_robot_without_a_distilled_decoder_says_how_to_make_one(mini_spec, isolated_home):
    from br_sdk.retargeting.decoder import choose_variant, load_decoder

    br_sdk.register_robot(mini_spec)
    with pytest.raises(BrSdkError) as e:
        load_decoder("mini_humanoid", variant="distilled")
    assert "br-sdk distill mini_humanoid" in e.value.fix
    assert choose_variant("mini_humanoid", "auto", "bfloat16")[0] == "full"
    with pytest.raises(BrSdkError, match="unknown decoder variant"):
        choose_variant("mini_humanoid", "small")


def test_auto_never_pairs_a_users_own_full_decoder_with_a_shipped_distilled_one(isolated_home, monkeypatch):
    """A user who installed their own full decoder of a shipped robot (re-adapted) keeps it under ``auto`` on a CPU
    without bfloat16 unless they distilled it too: the shipped distilled decoder learnt from the shipped teacher."""
    from br_sdk.retargeting import decoder as dec_mod

    monkeypatch.setattr(dec_mod, "native_bf16", lambda: False)
    assert dec_mod.load_decoder("unitree_g1").variant == "distilled"  # nothing installed: the shipped pair
    dec_mod.install_decoder(dec_mod.bundle_path("unitree_g1"), "unitree_g1")  # "their own" full decoder
    d = dec_mod.load_decoder("unitree_g1")
    assert d.variant == "full" and d.path == dec_mod.installed_decoder("unitree_g1")
    assert "br-sdk distill unitree_g1" in d.variant_reason
    dec_mod.install_decoder(dec_mod._shipped("unitree_g1", "distilled"), "unitree_g1", "distilled")
    d = dec_mod.load_decoder("unitree_g1")
    assert d.variant == "distilled" and d.path == dec_mod.installed_decoder("unitree_g1", "distilled")
