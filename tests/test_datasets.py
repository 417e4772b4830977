"""Folder jobs (``br_sdk.datasets``): one process, a worker pool and Ray give the same outputs and manifest rows;
SIGINT then a rerun gives the files of a clean run; resume is by content (input, robot, decoder, options); a broken
clip is listed and the others finish; the manifest and the report hold what the clips measured."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import br_sdk
from br_sdk.cli import main
from br_sdk.core.motion_types import RobotMotion
from br_sdk.datasets.engine import MANIFEST, run_folder
from br_sdk.datasets.manifest import read_manifest
from br_sdk.datasets.report import pick_clip
from br_sdk.evaluation.scores import evaluate
from br_sdk.human.loader import load_human_motion
from br_sdk.nets.model import ModelConfig, SharedModel
from br_sdk.retargeting.decoder import new_head, save_bundle
from br_sdk.retargeting.pipeline import RUN_RECORD, Retargeter, RetargetOptions

REPO = Path(__file__).resolve().parents[1]
CFG = ModelConfig(hidden=32, head_hidden=32, dilations=(1, 2), corrections=1, canonical_body=True)
FAST = {"clearance": False}  # the clearance stage is the slow part on the mini robot; it has its own tests


def _bundle(emb, path: Path, seed: int) -> Path:
    """A small randomly initialised decoder for ``emb`` (another seed: another decoder, the same robot)."""
    torch.manual_seed(seed)
    shared, head = SharedModel(CFG), new_head(CFG, emb)
    for p in [*shared.parameters(), *head.parameters()]:
        p.data.normal_(0, 0.05)
    return save_bundle(path, CFG, shared, head, emb, {"note": f"seed {seed}"})


@pytest.fixture
def library(tmp_path):
    """The mini robot registered, two decoders of it, and a folder of clips: three motions in two folders (human
    keypoints of smooth in-limit robot motions) and one corrupt file."""
    from minirobot import write_robot
    from test_ik import smooth_motion

    emb = br_sdk.register_robot(write_robot(tmp_path / "mini"))
    src = tmp_path / "in"
    (src / "walk").mkdir(parents=True)
    for i, (name, n) in enumerate((("a.npz", 40), ("walk/b.npz", 60), ("walk/c.npz", 30))):
        pos, quat, dof = smooth_motion(emb, n, 30.0, seed=i)
        np.savez(src / name, keypoints=emb.keypoints(pos, quat, dof).astype(np.float32), fps=np.float64(30.0))
    (src / "walk" / "broken.npz").write_bytes(b"not a motion")
    return emb, _bundle(emb, tmp_path / "dec0.safetensors", 0), _bundle(emb, tmp_path / "dec1.safetensors", 1), src


def _rows(out: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "seconds"} for r in sorted(read_manifest(out).values(),
                                                                            key=lambda r: r["input"])]


def _assert_same_outputs(a: Path, b: Path, names=("a.npz", "walk/b.npz", "walk/c.npz")) -> None:
    for n in names:
        ma, mb = RobotMotion.load(a / n), RobotMotion.load(b / n)
        np.testing.assert_allclose(ma.dof_pos, mb.dof_pos, atol=1e-5, rtol=0)
        np.testing.assert_allclose(ma.root_pos, mb.root_pos, atol=1e-5, rtol=0)
        np.testing.assert_allclose(ma.root_quat, mb.root_quat, atol=1e-5, rtol=0)
        assert str(ma.extras[RUN_RECORD]) == str(mb.extras[RUN_RECORD])


def test_one_process_and_a_pool_give_the_clips_retargeted_alone_and_the_same_manifest(library, tmp_path):
    emb, dec0, _, src = library
    opt = RetargetOptions(decoder=dec0, **FAST)
    one = run_folder(src, tmp_path / "one", emb.name, opt, workers=1)
    two = run_folder(src, tmp_path / "two", emb.name, opt, workers=2)
    assert (one["backend"], two["backend"]) == ("process", "pool")
    for doc in (one, two):
        assert doc["written"] == 3 and [f["file"] for f in doc["failed"]] == [str(src / "walk" / "broken.npz")]
        assert "not an npz archive" in doc["failed"][0]["error"]
    _assert_same_outputs(tmp_path / "one", tmp_path / "two")
    assert _rows(tmp_path / "one") == _rows(tmp_path / "two")
    # independent: each output is what one Retargeter makes of its clip, and its row holds evaluate()'s metrics
    alone = Retargeter(emb, opt)
    rows = read_manifest(tmp_path / "two")
    for name in ("a.npz", "walk/b.npz"):
        human = load_human_motion(src / name)
        ref, _ = alone.run(human)
        np.testing.assert_allclose(RobotMotion.load(tmp_path / "two" / name).dof_pos, ref.dof_pos, atol=1e-5)
        assert rows[name]["frames"] == human.num_frames and rows[name]["status"] == "written"
        assert rows[name]["metrics"]["mampjpe_mm"] == pytest.approx(evaluate(ref, human, emb)["mampjpe_mm"], abs=1e-3)
    assert rows["walk/broken.npz"]["status"] == "failed" and rows["walk/broken.npz"]["output"] == "walk/broken.npz"


def test_ray_gives_the_same_outputs_and_manifest(library, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'br-sdk[ray]')")
    emb, dec0, _, src = library
    opt = RetargetOptions(decoder=dec0, **FAST)
    run_folder(src, tmp_path / "one", emb.name, opt, workers=1)
    ray.init(num_cpus=2, include_dashboard=False, address="local", log_to_driver=False,
             _node_ip_address="127.0.0.1")
    try:
        doc = run_folder(src, tmp_path / "ray", emb.name, opt, use_ray=True)
    finally:
        ray.shutdown()
    assert doc["backend"] == "ray" and doc["written"] == 3 and len(doc["failed"]) == 1
    _assert_same_outputs(tmp_path / "one", tmp_path / "ray")
    assert _rows(tmp_path / "one") == _rows(tmp_path / "ray")


def test_resume_is_by_content_robot_decoder_and_options(library, tmp_path):
    from minirobot import write_robot

    emb, dec0, dec1, src = library
    out = tmp_path / "out"
    opt = RetargetOptions(decoder=dec0, **FAST)
    assert run_folder(src, out, emb.name, opt)["written"] == 3
    again = run_folder(src, out, emb.name, opt)
    assert again["written"] == 0 and again["skipped"] == 3 and len(again["failed"]) == 1
    os.utime(src / "a.npz")  # newer, same bytes: still up to date
    assert run_folder(src, out, emb.name, opt)["skipped"] == 3

    def reasons(doc):
        return sorted({r["reason"] for r in doc["redone"]})

    other_decoder = run_folder(src, out, emb.name, RetargetOptions(decoder=dec1, **FAST))
    assert other_decoder["written"] == 3 and reasons(other_decoder) == ["made with another decoder"]
    other_option = run_folder(src, out, emb.name, RetargetOptions(decoder=dec1, clearance=False, plant_feet=False))
    assert other_option["written"] == 3 and reasons(other_option) == ["made with other options"]
    opt = RetargetOptions(decoder=dec1, clearance=False, plant_feet=False)
    kp = np.load(src / "walk" / "c.npz")["keypoints"]
    np.savez(src / "walk" / "c.npz", keypoints=kp + np.float32(0.01), fps=np.float64(30.0))  # new content
    changed = run_folder(src, out, emb.name, opt)
    assert changed["written"] == 1 and reasons(changed) == ["its input changed"]
    # another robot on the same --out (the same spec under another name, IK: it has no decoder)
    other = br_sdk.register_robot(write_robot(tmp_path / "b", name="mini_b"))
    ik = RetargetOptions(method="ik", **FAST)
    moved = run_folder(src, out, other.name, ik)
    assert moved["written"] == 3 and reasons(moved) == [f"made for robot {emb.name}"]
    assert {RobotMotion.load(out / n).robot for n in ("a.npz", "walk/b.npz", "walk/c.npz")} == {"mini_b"}
    # an output of the older record format (no content hash) is redone
    m = RobotMotion.load(out / "a.npz")
    rec = json.loads(str(m.extras[RUN_RECORD]))
    del rec["input_sha256"]
    m.extras[RUN_RECORD] = np.array(json.dumps(rec))
    m.save(out / "a.npz")
    old = run_folder(src, out, other.name, ik)
    assert old["written"] == 1 and reasons(old) == ["stale: no content hash"]


def test_manifest_report_and_the_report_command(library, tmp_path, capsys):
    emb, dec0, _, src = library
    out = tmp_path / "out"
    rc = main(["retarget", str(src), "--robot", emb.name, "--decoder", str(dec0), "--no-clearance", "--out", str(out),
               "--workers", "1", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 2 and doc["written"] == 3 and doc["manifest"] == str(out / MANIFEST)
    lines = (out / MANIFEST).read_text().splitlines()
    assert [json.loads(x)["input"] for x in lines] == ["a.npz", "walk/b.npz", "walk/broken.npz", "walk/c.npz"]
    report = (out / "report.md").read_text()
    assert "3 written, 0 up to date, 1 failed; 130 frames" in report and (out / "report.png").stat().st_size > 1000
    assert "| 1 | not an npz archive (File is not a zip file) |" in report
    assert "| walk | 3 | 1 | 90 |" in report  # per folder: b (60) + c (30) frames, the broken clip failed
    rows = read_manifest(out)
    want = (rows["a.npz"]["metrics"]["mampjpe_mm"] * 40 + rows["walk/b.npz"]["metrics"]["mampjpe_mm"] * 60
            + rows["walk/c.npz"]["metrics"]["mampjpe_mm"] * 30) / 130
    (out / "report.md").unlink()
    assert main(["report", str(out), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["clips"] == 4 and rep["failed"] == 1 and rep["failure_reasons"] == {
        "not an npz archive (File is not a zip file)": 1}
    assert rep["metrics"]["mampjpe_mm"] == pytest.approx(want) and (out / "report.md").is_file()
    assert main(["report", str(tmp_path)]) == 2 and "no manifest.jsonl" in capsys.readouterr().err
    # the folder job passed its input folder: the report shows the clip with the highest MAMPJPE, rendered (or says
    # in one line why not); `report` without --source keeps no clip section
    worst = max((r for r in rows.values() if r["status"] == "written"), key=lambda r: r["metrics"]["mampjpe_mm"])
    assert pick_clip(list(rows.values()))["input"] == worst["input"]
    assert "## A clip" not in (out / "report.md").read_text()
    assert main(["report", str(out), "--source", str(src)]) == 0
    report = (out / "report.md").read_text()
    from PIL import Image

    from br_sdk.core.errors import BrSdkError
    from br_sdk.evaluation.render import open_renderer

    try:  # whether this machine renders offscreen decides what the report must hold
        open_renderer(emb.model, 64, 48).close()
    except BrSdkError as e:
        assert f"No rendered clip of {worst['input']}: {e.line()}" in report  # it says why: the same reason
    else:
        assert f"## A clip\n\n{worst['input']}, the robot beside its human motion:" in report
        gif = out / "clips" / (Path(worst["input"]).with_suffix("").as_posix().replace("/", "__") + ".gif")
        with Image.open(gif) as im, Image.open(gif.with_suffix(".png")) as poster:
            assert im.n_frames > 1 and poster.size[0] > 0  # an animation and its poster, readable


def test_the_report_shows_a_failed_execution_first():
    """pick_clip: a clip whose execution failed comes before a worse MAMPJPE; failed clips and clips without an
    output are never shown."""
    rows = [{"input": "a", "output": "a.npz", "status": "written", "metrics": {"mampjpe_mm": 50.0}},
            {"input": "b", "output": "b.npz", "status": "written", "metrics": {"mampjpe_mm": 10.0},
             "exec": {"sr_pct": 0.0}},
            {"input": "c", "output": None, "status": "failed", "error": "x"}]
    assert pick_clip(rows)["input"] == "b"
    assert pick_clip(rows[:1])["input"] == "a"
    assert pick_clip(rows[2:]) is None


def _cli(*argv: str) -> list[str]:
    return [sys.executable, "-m", "br_sdk.cli", *argv]


@pytest.mark.parametrize("workers", ["1", pytest.param("2", marks=pytest.mark.slow)])
def test_sigint_mid_run_then_rerun_gives_the_files_of_a_clean_run(library, tmp_path, capsys, workers):
    """SIGINT once the first output is on disk: exit 130 with the count of clips done, only whole outputs (each with
    its manifest row); the rerun keeps them and does the rest, ending with a clean run's files and rows."""
    emb, dec0, _, src = library
    for i in range(3 if workers == "1" else 12):  # more clips, so that SIGINT lands mid-run
        (src / f"more{i}.npz").write_bytes((src / "walk" / "b.npz").read_bytes())
    total = len(list(src.rglob("*.npz")))
    out = tmp_path / "out"
    argv = _cli("retarget", str(src), "--robot", emb.name, "--decoder", str(dec0), "--no-clearance", "--out",
                str(out), "--workers", workers)
    env = os.environ | {"PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(out.rglob("*.npz")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    done = int(err.split("interrupted: ")[1].split(" of ")[0])
    assert 1 <= done < total - 1 and f"of {total} clips done" in err
    written = [r for r in read_manifest(out).values() if r["status"] == "written"]
    assert len(written) == done == len(list(out.rglob("*.npz")))  # a row for each clip done, no partial file
    rerun = subprocess.run([*argv, "--json"], env=env, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 2, rerun.stderr
    assert json.loads(rerun.stdout)["skipped"] == done
    clean = tmp_path / "clean"
    assert main([*argv[3:5], "--robot", emb.name, "--decoder", str(dec0), "--no-clearance", "--out", str(clean),
                 "--workers", "1", "--json"]) == 2
    names = sorted(p.relative_to(clean).as_posix() for p in clean.rglob("*.npz"))
    assert names == sorted(p.relative_to(out).as_posix() for p in out.rglob("*.npz"))
    _assert_same_outputs(out, clean, names)
    strip = ("seconds", "status", "reason")
    assert [{k: v for k, v in r.items() if k not in strip} for r in _rows(out)] == \
        [{k: v for k, v in r.items() if k not in strip} for r in _rows(clean)]


def test_evaluate_folder_with_out_writes_the_manifest_and_reuses_it(library, tmp_path, capsys):
    emb, dec0, _, src = library
    out = tmp_path / "ev"
    argv = ["evaluate", str(src), "--robot", emb.name, "--decoder", str(dec0), "--no-clearance", "--out", str(out),
            "--workers", "1", "--json"]
    assert main(argv) == 2
    doc = json.loads(capsys.readouterr().out)
    rows = read_manifest(out)
    assert {f["file"]: f["metrics"]["mampjpe_mm"] for f in doc["per_file"]} == {
        k: r["metrics"]["mampjpe_mm"] for k, r in rows.items() if r["status"] == "written"}
    assert main(argv) == 2
    again = json.loads(capsys.readouterr().out)
    assert again["metrics"] == doc["metrics"] and all(r["status"] != "written" for r in read_manifest(out).values())


def test_ray_missing_and_folder_flags_on_one_file_are_one_line(library, tmp_path, capsys, monkeypatch):
    emb, dec0, _, src = library
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray → ImportError
    rc = main(["retarget", str(src), "--robot", emb.name, "--decoder", str(dec0), "--out", str(tmp_path / "o"),
               "--ray"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "pip install 'br-sdk[ray]'" in err
    assert not (tmp_path / "o").exists()  # refused before any work
    for flag in (["--workers", "2"], ["--ray"], ["--feasibility"]):
        rc = main(["retarget", str(src / "a.npz"), "--robot", emb.name, "--out", str(tmp_path / "a.npz"), *flag])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and f"{flag[0]} is for a folder of motions" in err


@pytest.mark.slow
def test_a_killed_worker_is_replaced_and_the_job_finishes(library, tmp_path):
    """SIGKILL one pool worker once the first output is on disk: the pool is restarted for the clips it had not
    finished, every clip ends written (the broken one failed), and the outputs are those of a one-process run."""
    import threading

    emb, dec0, _, src = library
    for i in range(6):
        (src / f"more{i}.npz").write_bytes((src / "walk" / "b.npz").read_bytes())
    out = tmp_path / "out"
    killed: list[int] = []

    def kill_a_worker() -> None:
        deadline = time.monotonic() + 120
        while not list(out.rglob("*.npz")) and time.monotonic() < deadline:
            time.sleep(0.02)
        for pid in (int(p) for p in os.listdir("/proc") if p.isdigit()):
            try:
                parent = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
                spawned = b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if parent == os.getpid() and spawned:
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return

    opt = RetargetOptions(decoder=dec0)
    t = threading.Thread(target=kill_a_worker, daemon=True)
    t.start()
    doc = run_folder(src, out, emb.name, opt, workers=2)
    t.join()
    assert killed and doc["written"] == 9 and len(doc["failed"]) == 1
    run_folder(src, tmp_path / "one", emb.name, opt, workers=1)
    _assert_same_outputs(out, tmp_path / "one", [f"more{i}.npz" for i in range(6)] + ["a.npz", "walk/c.npz"])


def test_an_interrupt_inside_compiled_code_stops_the_job():
    """SIGINT during a numba call surfaces as a SystemError caused by the KeyboardInterrupt: the clip is not listed as
    failed, the job stops (run_clip re-raises KeyboardInterrupt); any other error is the clip's."""
    from br_sdk.datasets.engine import _caused_by_sigint

    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as k:
            raise SystemError("CPUDispatcher(<function _canonical>) returned a result with an exception set") from k
    except SystemError as e:
        assert _caused_by_sigint(e)
    assert not _caused_by_sigint(SystemError("no cause"))
    try:
        try:
            raise ValueError("inner")
        except ValueError:
            raise RuntimeError("outer") from None
    except RuntimeError as e:
        assert not _caused_by_sigint(e)
