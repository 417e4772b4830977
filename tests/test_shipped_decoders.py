"""The shipped decoders: load, decode, retarget by default, demo report, bench ratio (one JSON document each)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import robot_or_skip

import br_sdk
from br_sdk.cli import main
from br_sdk.retargeting.decoder import DECODERS_DIR, SHARED_BUNDLE, bundle_path, read_bundle

SHIPPED = sorted(p.parent.name for p in DECODERS_DIR.glob("*/decoder.safetensors"))


DISTILLED = sorted(p.parent.parent.name for p in DECODERS_DIR.glob("*/distilled/decoder.safetensors"))


@pytest.mark.parametrize("name", DISTILLED)
def test_a_distilled_decoder_is_smaller_and_about_as_accurate_as_its_full_one(name):
    """A shipped distilled decoder: a narrower bundle for the same robot, documented like a full one, whose
    keypoints (MuJoCo FK of its output) on a generated clip miss the robot targets by at most 3 mm more than the
    full decoder's, both in float32."""
    from br_sdk.evaluation.metrics import mampjpe
    from br_sdk.human.generator import generate_clip
    from br_sdk.retargeting.decoder import load_decoder
    from br_sdk.robots.motion_checks import robot_keypoints

    emb = robot_or_skip(name)
    full, small = (load_decoder(name, precision="float32", variant=v) for v in ("full", "distilled"))
    assert small.variant == "distilled" and small.path.parent.name == "distilled"
    assert small.cfg.hidden < full.cfg.hidden and small.path.stat().st_size < full.path.stat().st_size / 2
    metrics = json.loads((small.path.parent / "metrics.json").read_text())
    card = json.loads((small.path.parent / "card.json").read_text())
    assert metrics["kind"] == card["kind"] == "distill" and metrics["robot"] == name
    assert (small.path.parent / "job.yaml").is_file()
    human = generate_clip("reach", seed=5, duration=4.0)
    y = emb.targets(human.keypoints)
    err = {d.variant: mampjpe(robot_keypoints(d.decode(human), emb), y) for d in (full, small)}
    assert err["distilled"] <= err["full"] + 3.0, err


def test_a_shared_model_and_decoders_are_shipped():
    assert SHARED_BUNDLE.is_file()
    assert "unitree_g1" in SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_bundle_is_small_and_documented(name):
    path = bundle_path(name)
    assert path.stat().st_size < 8_000_000
    _, md = read_bundle(path)
    assert md["robot"] == name
    folder = path.parent
    metrics = json.loads((folder / "metrics.json").read_text())
    card = json.loads((folder / "card.json").read_text())
    assert metrics["robot"] == name
    assert card["heldout_mampjpe_mm"] == pytest.approx(metrics["heldout"]["mampjpe_mm"], abs=0.006)
    assert card["size_bytes"] == path.stat().st_size
    assert (folder / "job.yaml").is_file() and (folder / "curves.png").is_file()


def test_retarget_uses_the_shipped_decoder_by_default():
    from br_sdk.human.generator import generate_clip

    motion = generate_clip("wave", seed=5, duration=3.0)
    rm = br_sdk.retarget(motion, "unitree_g1")
    assert rm.num_frames == motion.num_frames and rm.dof_pos.shape[1] == 29
    m = br_sdk.evaluate(rm, motion, "unitree_g1")
    assert m["mampjpe_mm"] < 40.0  # a working decoder, not μ_r alone (the standing pose is ~100 mm off a wave)
    lim = br_sdk.get_robot("unitree_g1").limits
    assert np.all(rm.dof_pos >= lim.lower - 1e-5) and np.all(rm.dof_pos <= lim.upper + 1e-5)


def test_retarget_cli_precision_is_applied_and_reported(tmp_path, capsys):
    """``--precision float32`` gives exactly the float32 decoder's motion; bfloat16 differs from it slightly.

    What "slightly" is depends on the path that ran: with native bfloat16 instructions (AMX / AVX-512 BF16) the joints
    stay within 0.05 rad of float32; where torch emulates bfloat16 (AVX2-only CPUs) the rounding differs and a
    redundant joint (the wrist's) moves up to ~0.13 rad while the keypoints barely move. So the test bounds the
    keypoints (MuJoCo FK) on both paths and the joints by the path's own bound."""
    from br_sdk.evaluation.metrics import mampjpe
    from br_sdk.human.generator import generate_clip
    from br_sdk.human.npz import save_motion_npz
    from br_sdk.retargeting.decoder import load_decoder, native_bf16
    from br_sdk.robots.motion_checks import robot_keypoints

    src = save_motion_npz(generate_clip("wave", seed=2, duration=2.0), tmp_path / "wave.npz")
    runs = {}
    for p in ("float32", "bfloat16"):
        out = tmp_path / f"{p}.npz"
        assert main(["retarget", str(src), "--robot", "unitree_g1", "--precision", p, "--out", str(out), "--json",
                     "--no-plant-feet"]) == 0
        assert json.loads(capsys.readouterr().out)["precision"] == p
        runs[p] = br_sdk.RobotMotion.load(out).dof_pos
    want = load_decoder("unitree_g1", precision="float32").decode(br_sdk.load_motion(src), plant_feet=False).dof_pos
    np.testing.assert_array_equal(runs["float32"], want)
    joint_bound = 0.05 if native_bf16() else 0.25
    assert 0 < np.abs(runs["bfloat16"] - want).max() < joint_bound
    emb, human = br_sdk.get_robot("unitree_g1"), br_sdk.load_motion(src)
    kp = {p: robot_keypoints(br_sdk.RobotMotion.load(tmp_path / f"{p}.npz"), emb) for p in runs}
    assert np.linalg.norm(kp["bfloat16"] - kp["float32"], axis=-1).max() < 0.008  # metres, every keypoint and frame
    y = emb.targets(human.keypoints)
    assert abs(mampjpe(kp["bfloat16"], y) - mampjpe(kp["float32"], y)) < 0.5  # mm


def test_retarget_cli_keyframe_steps(tmp_path, capsys):
    """``--keyframe-steps 0`` gives exactly the network's output; the default's keypoints (MuJoCo FK) are closer
    to the robot targets; a negative count names the flag."""
    from br_sdk.evaluation.metrics import mampjpe
    from br_sdk.human.generator import generate_clip
    from br_sdk.human.npz import save_motion_npz
    from br_sdk.retargeting.decoder import KEYFRAME_STEPS, load_decoder
    from br_sdk.robots.motion_checks import robot_keypoints

    src = save_motion_npz(generate_clip("reach", seed=3, duration=3.0), tmp_path / "reach.npz")
    emb, human = br_sdk.get_robot("unitree_g1"), br_sdk.load_motion(src)
    err = {}
    for steps in (0, KEYFRAME_STEPS):
        out = tmp_path / f"k{steps}.npz"
        assert main(["retarget", str(src), "--robot", "unitree_g1", "--keyframe-steps", str(steps), "--precision",
                     "float32", "--out", str(out), "--json", "--no-clearance", "--no-plant-feet"]) == 0
        assert json.loads(capsys.readouterr().out)["keyframe_steps"] == steps
        rm = br_sdk.RobotMotion.load(out)
        err[steps] = mampjpe(robot_keypoints(rm, emb), emb.targets(human.keypoints))
        if steps == 0:
            want = load_decoder("unitree_g1", precision="float32", keyframe_steps=0).decode(human).dof_pos
            np.testing.assert_array_equal(rm.dof_pos, want)
    assert err[KEYFRAME_STEPS] < 0.9 * err[0]
    assert main(["retarget", str(src), "--robot", "unitree_g1", "--keyframe-steps", "-1", "--out",
                 str(tmp_path / "x.npz")]) != 0
    assert "--keyframe-steps" in capsys.readouterr().err


def test_demo_writes_motions_and_a_report(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--robots", "unitree_g1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["robots"]) == {"unitree_g1"}
    assert doc["robots"]["unitree_g1"]["mampjpe_mm"] < 60.0
    for f in ("unitree_g1.npz", "human.npz", "report.md", "report.json", "keypoint_error.png", "foot_height.png"):
        assert (tmp_path / f).is_file(), f
    rm = br_sdk.RobotMotion.load(tmp_path / "unitree_g1.npz")
    assert rm.robot == "unitree_g1" and rm.spec_sha256 == br_sdk.get_robot("unitree_g1").spec_sha256


def test_bench_reports_the_decoder_ik_ratio(capsys):
    """The bench times the shipped decoder as shipped (its bundle, precision and keyframe stage) on the motion it
    says, and reports the network alone (and float32 where the default is bfloat16 or int8) beside it, with the
    path that ran and why, and the accuracy of what it timed on that motion."""
    from br_sdk.evaluation.demo import concatenate
    from br_sdk.human.generator import generate_motions
    from br_sdk.retargeting.decoder import KEYFRAME_STEPS, load_decoder

    assert main(["bench", "--robot", "unitree_g1", "--seconds", "4", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    motion = concatenate(generate_motions(4 / 60, seed=3), name="bench")
    assert doc["frames"] == motion.num_frames
    acc = doc["accuracy"]
    for method in ("decoder", "ik"):  # the same outputs retargeted and scored again here
        out = br_sdk.retarget(motion, "unitree_g1", method=method, clearance=False, plant_feet=False)
        assert acc[method]["mampjpe_mm"] == pytest.approx(br_sdk.evaluate(out, motion, "unitree_g1")["mampjpe_mm"],
                                                          rel=1e-6)
    ik = acc["ik"]["mampjpe_mm"]
    assert acc["bound_mm"] == pytest.approx(max(1.15 * ik, ik + 5.0))
    assert acc["within_bound"] == (acc["decoder"]["mampjpe_mm"] <= acc["bound_mm"])
    d = load_decoder("unitree_g1")  # as the bench loads it: variant and precision auto
    assert Path(doc["decoder"]) == d.path
    active = d.active_precision
    assert doc["precision"] == active and doc["precision_reason"] == d.precision_reason
    assert doc["path"] == f"cpu/{active}" + ("/distilled" if d.variant == "distilled" else "")
    assert (doc["variant"], doc["variant_reason"]) == (d.variant, d.variant_reason)
    assert doc["keyframe_steps"] == KEYFRAME_STEPS
    assert ("decoder_ik_ratio_float32" in doc) == (active != "float32")
    assert ("decoder_ik_ratio_full" in doc) == (d.variant == "distilled")
    assert {"decoder_ik_ratio", "decoder_ik_ratio_network", "ik_frames_per_s_median"} <= set(doc)
    # the default pipeline, as br_sdk.retarget runs it: the frames each post stage changed, counted here again
    pipe = doc["pipeline"]
    assert doc["pipeline_ik_ratio"] == pytest.approx(doc["pipeline_frames_per_s"] / doc["ik_pipeline_frames_per_s"])
    for method in ("decoder", "ik"):
        # the planted stage's input: the method's output (the decoder plants in its own keyframe stage)
        raw = d.decode(motion) if method == "decoder" else br_sdk.retarget(motion, "unitree_g1", method=method,
                                                                           clearance=False, plant_feet=False)
        planted = br_sdk.retarget(motion, "unitree_g1", method=method, clearance=False)
        default = br_sdk.retarget(motion, "unitree_g1", method=method)
        for stage, (a, b) in {"plant_feet": (raw, planted), "clearance": (planted, default)}.items():
            changed = (np.any(a.qpos() != b.qpos(), axis=1)).sum()
            assert pipe[method]["stages"][stage]["frames_changed"] == changed, (method, stage)
            assert pipe[method]["stages"][stage]["s"] > 0
        assert 0 < pipe[method]["post_share"] < 1
    assert doc["pipeline_post_share"] == pipe["decoder"]["post_share"]


@pytest.mark.skipif(__import__("platform").machine().lower() not in ("x86_64", "amd64"),
                    reason="the AVX2 emulation caps x86 instruction sets")
def test_without_bfloat16_auto_runs_the_distilled_decoder_and_the_bench_says_so():
    """In a process that behaves as an AVX2-only CPU (``AVX2_EMULATION_ENV``), ``br-sdk bench`` runs G1's shipped
    distilled decoder in float32, says why, and reports the full decoder (int8 there) beside it."""
    import os
    import subprocess
    import sys

    from br_sdk.core.device import AVX2_EMULATION_ENV
    from br_sdk.retargeting.decoder import DECODERS_DIR

    assert (DECODERS_DIR / "unitree_g1" / "distilled" / "decoder.safetensors").is_file()
    r = subprocess.run([sys.executable, "-m", "br_sdk.cli", "bench", "--robot", "unitree_g1", "--seconds", "2",
                        "--json"], env={**os.environ, **AVX2_EMULATION_ENV}, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["cpu_capability"] == "AVX2"
    assert (doc["variant"], doc["precision"], doc["path"]) == ("distilled", "float32", "cpu/float32/distilled")
    assert "no bfloat16" in doc["variant_reason"]
    assert Path(doc["decoder"]) == DECODERS_DIR / "unitree_g1" / "distilled" / "decoder.safetensors"
    assert doc["full_precision"] in ("int8", "float32")
    assert doc["decoder_ik_ratio_full"] == pytest.approx(doc["decoder_frames_per_s_full"] / doc["ik_frames_per_s"])
    # the "full" figures are the full decoder's: its output on the bench motion, retargeted again on the same CPU
    again = ("import json, br_sdk\n"
             "from br_sdk.evaluation.demo import concatenate\n"
             "from br_sdk.human.generator import generate_motions\n"
             "m = concatenate(generate_motions(2 / 60, seed=3), name='bench')\n"
             "out = br_sdk.retarget(m, 'unitree_g1', variant='full', clearance=False, plant_feet=False)\n"
             "print(json.dumps(br_sdk.evaluate(out, m, 'unitree_g1')['mampjpe_mm']))")
    r = subprocess.run([sys.executable, "-c", again], env={**os.environ, **AVX2_EMULATION_ENV}, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert doc["accuracy"]["full"]["mampjpe_mm"] == pytest.approx(json.loads(r.stdout), rel=1e-6)
    assert doc["accuracy"]["full"]["mampjpe_mm"] != doc["accuracy"]["decoder"]["mampjpe_mm"]  # not the distilled one
    assert doc["accuracy"]["within_bound"]
