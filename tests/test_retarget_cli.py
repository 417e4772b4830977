"""``br-sdk retarget`` and ``br-sdk evaluate``: one JSON document with --json, files that replay, one-line errors."""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from conftest import shared_or_skip
from test_ik import mj_keypoints, smooth_motion

from br_sdk.cli import main
from br_sdk.core.motion_types import RobotMotion


@pytest.fixture
def mini_registered(mini_spec):
    import br_sdk

    return br_sdk.register_robot(mini_spec)


@pytest.fixture
def human_file(mini_registered, tmp_path):
    """A keypoints .npz (docs/design.md §7) of the mini robot's own FK keypoints, 45 frames at 30 fps."""
    emb = mini_registered
    pos, quat, dof = smooth_motion(emb, 45, 30.0, seed=4)
    kp = emb.keypoints(pos, quat, dof).astype(np.float32)
    path = tmp_path / "human.npz"
    np.savez(path, keypoints=kp, fps=np.float64(30.0))
    return path, kp


def run_json(capsys, argv: list[str]) -> dict:
    rc = main(argv)
    out = capsys.readouterr()
    assert rc == 0, out.err
    return json.loads(out.out)  # exactly one JSON document (json.loads rejects trailing data)


def test_retarget_json_and_replay(capsys, human_file, mini_registered, tmp_path):
    path, kp = human_file
    out = tmp_path / "robot.npz"
    t0 = time.perf_counter()
    doc = run_json(capsys, ["retarget", str(path), "--robot", "mini_humanoid", "--method", "ik", "--out", str(out),
                            "--json", "--no-clearance", "--no-plant-feet"])  # the IK's own output (the clearance
    wall = time.perf_counter() - t0
    assert "clearance_s" not in doc and "plant_s" not in doc  # stage: test_clearance; planted feet: test_planted)
    assert doc["frames"] == 45 and doc["fps"] == 30.0 and doc["robot"] == "mini_humanoid"
    assert 0 < 45 / doc["frames_per_s"] <= wall  # the method's time is part of the command's
    assert doc["cap_hit_frames"] == 0 and doc["cap_hit_frame_indices"] == []
    assert doc["ik_residual_mm_mean"] < 2.0 and doc["ik_residual_mm_max"] >= doc["ik_residual_mm_mean"]
    with np.load(out, allow_pickle=False) as d:
        qpos = np.concatenate([d["root_pos"], d["root_quat"], d["dof_pos"]], axis=1).astype(np.float64)
        assert float(d["fps"]) == 30.0 and str(d["robot"]) == "mini_humanoid"
    got = mj_keypoints(mini_registered.model, qpos, mini_registered.keypoint_points())
    assert np.linalg.norm(got - kp, axis=-1).mean() < 0.002


def test_retarget_refine_reports_contacts_and_saves(capsys, human_file, tmp_path):
    """``--refine`` reports its contact and support frames; the saved motion loads and differs from the plain one
    only where refinement acts (the root and the legs)."""
    path, _ = human_file
    out, plain = tmp_path / "refined.npz", tmp_path / "plain.npz"
    doc = run_json(capsys, ["retarget", str(path), "--robot", "mini_humanoid", "--method", "ik", "--refine", "--out",
                            str(out), "--json", "--no-clearance"])
    run_json(capsys, ["retarget", str(path), "--robot", "mini_humanoid", "--method", "ik", "--out", str(plain),
                      "--json", "--no-clearance"])
    assert doc["refined"] is True and 0 <= doc["support_frames"] <= doc["contact_frames"] <= 45
    a, b = RobotMotion.load(plain), RobotMotion.load(out)
    assert a.num_frames == b.num_frames == 45 and a.joint_names == b.joint_names
    upper = [i for i, n in enumerate(a.joint_names) if n.split("_")[-1] in ("pitch", "elbow", "wrist", "yaw")
             and "hip" not in n]
    assert len(upper) == 7  # waist yaw, both shoulders, elbows and wrists of the mini robot: not refined
    np.testing.assert_array_equal(a.dof_pos[:, upper], b.dof_pos[:, upper])


def test_retarget_text_output(capsys, human_file, tmp_path):
    path, _ = human_file
    rc = main(["retarget", str(path), "--robot", "mini_humanoid", "--method", "ik", "--out", str(tmp_path / "r.npz")])
    out = capsys.readouterr()
    assert rc == 0
    assert "45 frames at 30 fps" in out.out and "frames that hit the iteration cap: 0" in out.out


def test_retarget_reports_cap_hits(capsys, human_file, tmp_path):
    path, kp = human_file
    bad = kp.copy()
    bad[20:] += np.linspace(0, 0.3, 18)[:, None].astype(np.float32)
    np.savez(path, keypoints=bad, fps=np.float64(30.0))
    doc = run_json(capsys, ["retarget", str(path), "--robot", "mini_humanoid", "--method", "ik", "--out",
                            str(tmp_path / "r.npz"), "--max-iters", "1", "--json"])
    assert doc["cap_hit_frames"] > 0 and len(doc["cap_hit_frame_indices"]) == doc["cap_hit_frames"]
    assert doc["cap_hit_frame_indices"] == sorted(set(doc["cap_hit_frame_indices"]))
    rc = main(["retarget", str(path), "--robot", "mini_humanoid", "--method", "ik", "--out", str(tmp_path / "r.npz"),
               "--max-iters", "1"])
    text = capsys.readouterr().out
    assert rc == 0 and f"frames that hit the iteration cap: {doc['cap_hit_frames']} (" in text


def test_evaluate_json_retarget_and_existing_motion(capsys, human_file, tmp_path):
    path, _ = human_file
    doc = run_json(capsys, ["evaluate", str(path), "--robot", "mini_humanoid", "--method", "ik", "--json",
                            "--out", str(tmp_path / "e.npz"), "--no-clearance", "--no-plant-feet"])
    m = doc["metrics"]
    assert {"mampjpe_mm", "rte_mm", "jitter_10m_s3", "accel_mm_frame2", "fail65_pct", "fail100_pct",
            "sole_tilt_median_deg", "sole_tilt_p90_deg", "sole_tilt_over5_pct", "sole_speed_median_m_s",
            "sole_speed_p90_m_s"} <= set(m)
    assert m["mampjpe_mm"] < 2.0 and m["fail65_pct"] == 0.0
    assert doc["ik"]["cap_hit_frames"] == 0 and doc["frames"] == 45
    doc2 = run_json(capsys, ["evaluate", str(path), "--robot", "mini_humanoid", "--motion", str(tmp_path / "e.npz"),
                             "--json"])
    assert doc2["method"] == "file"
    assert math.isclose(doc2["metrics"]["mampjpe_mm"], m["mampjpe_mm"], rel_tol=1e-3, abs_tol=1e-3)
    rc = main(["evaluate", str(path), "--robot", "mini_humanoid", "--motion", str(tmp_path / "e.npz")])
    text = capsys.readouterr().out
    assert rc == 0 and "mampjpe_mm" in text and "fail100_pct" in text
    # the command is one library call: the same document from br_sdk.evaluation.scores.evaluate_file
    from br_sdk.core.errors import BrSdkError
    from br_sdk.evaluation.scores import evaluate_file

    lib = evaluate_file(path, "mini_humanoid", motion=tmp_path / "e.npz")
    assert lib["method"] == "file" and lib["frames"] == doc2["frames"]
    assert math.isclose(lib["metrics"]["mampjpe_mm"], doc2["metrics"]["mampjpe_mm"], rel_tol=1e-9, abs_tol=1e-9)
    with pytest.raises(BrSdkError) as e:
        evaluate_file(path, "mini_humanoid", motion=tmp_path / "missing.npz")
    assert e.value.field == "motion"
    assert main(["evaluate", str(path), "--robot", "mini_humanoid", "--motion", str(tmp_path / "missing.npz")]) == 2
    assert "--motion" in capsys.readouterr().err


@pytest.mark.parametrize("argv, needle", [
    (["--method", "decoder"], "no decoder for 'mini_humanoid'"),
    (["--robot", "no_such_robot"], "unknown robot"),
    (["--method", "ik", "--polish-above", "30"], "--polish-above selects the frames --polish works on"),
])
def test_retarget_errors_are_one_line(capsys, human_file, tmp_path, argv, needle):
    path, _ = human_file
    base = ["retarget", str(path), "--robot", "mini_humanoid", "--out", str(tmp_path / "x.npz")]
    rc = main(base + argv)
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1


def test_bad_paths_are_one_line(capsys, human_file, tmp_path):
    path, _ = human_file
    for argv in (["retarget", str(path), "--robot", "mini_humanoid", "--out", str(tmp_path / "x.csv")],
                 ["retarget", str(tmp_path / "missing.bvh"), "--robot", "mini_humanoid", "--out",
                  str(tmp_path / "x.npz")],
                 ["evaluate", str(path), "--robot", "mini_humanoid", "--motion", str(tmp_path / "none.npz")]):
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 2 and len(err.strip().splitlines()) == 1, argv


def test_evaluate_cmu_walk_on_g1(capsys):
    """Real mocap (../shared): CMU 02_01 walk on the G1 — MAMPJPE in the range of the paper's oracle rows."""
    bvh = shared_or_skip("motions", "bvh", "cmu_02_01.bvh")
    from br_sdk.core.errors import AssetError
    from br_sdk.robots import registry

    try:
        registry.get_robot("unitree_g1")
    except AssetError as e:
        pytest.skip(f"G1 assets unavailable: {e.line()}")
    doc = run_json(capsys, ["evaluate", str(bvh), "--robot", "unitree_g1", "--method", "ik", "--json"])
    assert doc["frames"] > 300
    assert doc["metrics"]["mampjpe_mm"] < 60.0 and doc["metrics"]["fail100_pct"] == 0.0
    assert doc["ik"]["cap_hit_frames"] == 0


def test_retarget_a_folder_resumes_and_reports_bad_files(capsys, human_file, tmp_path):
    """A folder in, a folder out (same relative paths): outputs equal the one-file command's; a second run keeps
    the outputs that are newer than their inputs; a broken file is listed (exit 2) and the others are written."""
    import shutil

    path, _ = human_file
    src = tmp_path / "in"
    (src / "sub").mkdir(parents=True)
    shutil.copy(path, src / "a.npz")
    shutil.copy(path, src / "sub" / "b.npz")
    out = tmp_path / "out"
    argv = ["retarget", str(src), "--robot", "mini_humanoid", "--method", "ik", "--out", str(out), "--json"]
    doc = run_json(capsys, argv)
    assert doc["files"] == 2 and doc["written"] == 2 and doc["failed"] == [] and doc["frames"] == 90
    single = tmp_path / "single.npz"
    run_json(capsys, ["retarget", str(path), "--robot", "mini_humanoid", "--method", "ik", "--out", str(single),
                      "--json"])
    np.testing.assert_array_equal(RobotMotion.load(out / "sub" / "b.npz").dof_pos, RobotMotion.load(single).dof_pos)
    again = run_json(capsys, argv)
    assert again["written"] == 0 and again["skipped"] == 2
    (src / "broken.npz").write_bytes(b"not a motion")
    rc = main(argv)
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert rc == 2 and doc["written"] == 0 and [f["file"] for f in doc["failed"]] == [str(src / "broken.npz")]
    assert "broken.npz" in captured.err
    assert main(["retarget", str(src), "--robot", "mini_humanoid", "--out", str(tmp_path / "x.npz")]) == 2
    assert "--out: with a folder as input, the output is a folder" in capsys.readouterr().err


def test_frame_weighted_mean_skips_undefined_metrics():
    """Hand-computed: a NaN leaves its row out of that metric's mean; a metric undefined everywhere is NaN."""
    from br_sdk.evaluation.scores import frame_weighted_mean

    rows = [{"a": 1.0, "fs": float("nan"), "z": float("nan")}, {"a": 4.0, "fs": 2.0, "z": None}]
    out = frame_weighted_mean(rows, [100, 300])
    assert out["a"] == pytest.approx((1 * 100 + 4 * 300) / 400)
    assert out["fs"] == pytest.approx(2.0)  # not 2 * 300 / 400, which a nansum over all frames would give
    assert np.isnan(out["z"])


def test_evaluate_a_folder_weights_files_by_frames_and_lists_failures(capsys, human_file, mini_registered, tmp_path):
    """`evaluate DIR --json`: the folder's metrics are the frame-weighted means of the per-file metrics that
    `evaluate FILE` reports, and a broken file is listed (exit 2) while the others are evaluated."""
    _, kp = human_file
    src = tmp_path / "clips"
    (src / "sub").mkdir(parents=True)
    np.savez(src / "a.npz", keypoints=kp, fps=np.float64(30.0))
    np.savez(src / "sub" / "b.npz", keypoints=kp[:30], fps=np.float64(30.0))
    (src / "broken.npz").write_bytes(b"not a zip")
    rc = main(["evaluate", str(src), "--robot", "mini_humanoid", "--method", "ik", "--json"])
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert rc == 2 and doc["files"] == 3 and [f["file"] for f in doc["failed"]] == [str(src / "broken.npz")]
    singles = {}
    for name in ("a.npz", "sub/b.npz"):
        one = run_json(capsys, ["evaluate", str(src / name), "--robot", "mini_humanoid", "--method", "ik", "--json"])
        singles[name] = (one["frames"], one["metrics"])
    assert {f["file"]: f["frames"] for f in doc["per_file"]} == {k: v[0] for k, v in singles.items()}
    (fa, ma), (fb, mb) = singles["a.npz"], singles["sub/b.npz"]
    want = (ma["mampjpe_mm"] * fa + mb["mampjpe_mm"] * fb) / (fa + fb)
    assert doc["frames"] == fa + fb and doc["metrics"]["mampjpe_mm"] == pytest.approx(want, rel=1e-6)


def test_retarget_file_is_the_command(capsys, human_file, tmp_path):
    """``retarget FILE`` is one call of ``br_sdk.retargeting.pipeline.retarget_file``: the same summary and file; its
    errors name its parameters (``src``, ``out``) and the command prints them as INPUT / --out, writing nothing."""
    from br_sdk.core.errors import BrSdkError
    from br_sdk.retargeting.pipeline import RetargetOptions, retarget_file

    path, _ = human_file
    opts = RetargetOptions(method="ik", clearance=False, plant_feet=False)
    lib = retarget_file(path, "mini_humanoid", tmp_path / "lib.npz", options=opts)
    doc = run_json(capsys, ["retarget", str(path), "--robot", "mini_humanoid", "--method", "ik", "--no-clearance",
                            "--no-plant-feet", "--out", str(tmp_path / "cli.npz"), "--json"])
    assert lib["frames"] == doc["frames"] and lib["method"] == doc["method"] == "ik"
    a, b = RobotMotion.load(tmp_path / "lib.npz"), RobotMotion.load(tmp_path / "cli.npz")
    np.testing.assert_allclose(a.dof_pos, b.dof_pos, atol=1e-6)
    for kw, field in (({"src": tmp_path / "missing.bvh"}, "src"), ({"out": tmp_path / "x.txt"}, "out"),
                      ({"out": tmp_path / "no" / "x.npz"}, "out")):
        args = {"src": path, "out": tmp_path / "ok.npz"} | kw
        with pytest.raises(BrSdkError) as e:
            retarget_file(args["src"], "mini_humanoid", args["out"], options=opts)
        assert e.value.field == field
    assert not (tmp_path / "x.txt").exists() and not (tmp_path / "ok.npz").exists()
    assert main(["retarget", str(path), "--robot", "mini_humanoid", "--method", "ik", "--out",
                 str(tmp_path / "x.txt")]) == 2
    assert "--out" in capsys.readouterr().err
