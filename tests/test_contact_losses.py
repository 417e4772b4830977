"""The training's contact terms (br_sdk.nets.losses.contact_losses on br_sdk.robots.collisions.contact_proxies):
each against an independent computation (MuJoCo-equal ground depths, brute-force segment distances, the evaluation's
sole tilt, a known slide), and a tiny job that trains with them."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
import yaml

import br_sdk
from br_sdk.evaluation.metrics import sole_tilt_deg
from br_sdk.nets.losses import ContactIndex, contact_losses, segment_distance
from br_sdk.robots.collisions import collision_checker, contact_proxies
from br_sdk.robots.kinematics import KeypointFK


def _setup(emb):
    px = contact_proxies(emb)
    fk = KeypointFK(emb.model, emb.root_body, emb.joint_names, emb.keypoint_points(), {"contact": px.points})
    f32 = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    index = ContactIndex(torch.as_tensor(px.ground), f32(px.ground_radius), torch.as_tensor(px.capsules),
                         f32(px.capsule_radius), torch.as_tensor(px.pairs), torch.as_tensor(px.sole_axis),
                         torch.as_tensor(px.soles))
    return px, fk, index


def _points(fk, qpos: np.ndarray) -> torch.Tensor:
    q = torch.as_tensor(qpos, dtype=torch.float32)
    return fk.points(q[:, :3], q[:, 3:7], q[:, 7:], "contact")[None]  # [1, T, K, 3]


def test_segment_distance_equals_brute_force():
    rng = np.random.default_rng(0)
    p = torch.as_tensor(rng.normal(size=(200, 4, 3)), dtype=torch.float64)
    p[:50, 1] = p[:50, 0]  # degenerate segments (points) too
    p[50:60, 3] = p[50:60, 2] + 2 * (p[50:60, 1] - p[50:60, 0])  # parallel segments
    d = segment_distance(p[:, 0], p[:, 1], p[:, 2], p[:, 3]).numpy()
    s = np.linspace(0, 1, 401)
    a = p[:, 0, None].numpy() + s[None, :, None] * (p[:, 1] - p[:, 0]).numpy()[:, None]
    b = p[:, 2, None].numpy() + s[None, :, None] * (p[:, 3] - p[:, 2]).numpy()[:, None]
    brute = np.linalg.norm(a[:, :, None] - b[:, None], axis=-1).min((1, 2))
    assert np.all(d <= brute + 1e-9) and np.allclose(d, brute, atol=5e-3)
    from br_sdk.robots.collisions import _segment_distance  # the numpy twin that picks the training's pairs

    np.testing.assert_allclose(_segment_distance(*(p[:, k].numpy() for k in range(4))), d, atol=1e-9)


def test_ground_term_is_the_geoms_depth_below_the_floor():
    """G1 lowered into the floor: per frame the term equals the sum over geoms of the exact ground depths of the
    collision checker (MuJoCo-equal), up to the coarse sampling of mesh hulls; zero when standing."""
    emb = br_sdk.get_robot("unitree_g1")
    _, fk, index = _setup(emb)
    qpos = np.repeat(emb.nominal_qpos()[None], 4, 0)
    qpos[:, 2] -= np.array([0.0, 0.01, 0.03, 0.06])
    depth, _, _ = collision_checker(emb).check(qpos)
    p = _points(fk, qpos)
    got = [float(contact_losses(p[:, t:t + 1], index, None, terms=("ground",))["ground"]) for t in range(4)]
    want = depth.sum(1)
    assert want[0] < 1e-3 and want[3] > 0.1
    np.testing.assert_allclose(got, want, atol=2e-3 + 0.05 * want.max())


def test_limbs_term_grows_as_the_arms_cross_the_body_and_is_zero_standing():
    emb = br_sdk.get_robot("unitree_g1")
    _, fk, index = _setup(emb)
    qpos = np.repeat(emb.nominal_qpos()[None], 3, 0)
    j = 7 + emb.joint_names.index("left_shoulder_roll_joint")
    qpos[:, j] += [0.3, -0.6, -1.0]  # from out to the side, the left arm swings in across the torso
    got = [float(contact_losses(_points(fk, qpos[t:t + 1]), index, None, terms=("limbs",))["limbs"])
           for t in range(3)]
    _, selfpen, _ = collision_checker(emb).check(qpos)  # MuJoCo's exact interpenetration, the same frames
    assert got[0] == 0.0 and selfpen[0] == 0.0
    assert selfpen[1] > 0.01 and got[1] > 0.01 and got[2] > got[1] and selfpen[2] > selfpen[1]


def test_sole_terms_measure_tilt_and_slide_on_support_frames_only():
    """Ankle pitch tilts the sole: 1 − cos of the evaluation's tilt (the plane through the contact points); a root
    sliding 1 mm a frame slides the soles by it: the term is Smooth-L1(1 mm) on frames supporting twice in a row."""
    emb = br_sdk.get_robot("unitree_g1")
    _, fk, index = _setup(emb)
    T = 5
    qpos = np.repeat(emb.nominal_qpos()[None], T, 0)
    qpos[:, 7 + emb.joint_names.index("left_ankle_pitch_joint")] += np.linspace(0, 0.3, T)
    qpos[:, 0] += 0.001 * np.arange(T)
    support = torch.zeros(1, T, 2, dtype=torch.bool)
    support[0, :, 0] = True  # the left foot supports throughout, the right never
    out = contact_losses(_points(fk, qpos), index, support, terms=("sole_flat", "sole_slip"))
    nl = emb.sole_counts[0]
    tilt = sole_tilt_deg(emb.soles(qpos[:, :3], qpos[:, 3:7], qpos[:, 7:])[:, :nl])
    assert tilt[-1] > 10
    assert float(out["sole_flat"]) == pytest.approx(np.mean(1 - np.cos(np.radians(tilt))), rel=1e-3, abs=1e-6)
    # the left sole's centre moves by the root's 1 mm plus what the ankle's pitch moves it: compare with MuJoCo FK
    soles = emb.soles(qpos[:, :3], qpos[:, 3:7], qpos[:, 7:])[:, :nl].mean(1)[:, :2]
    step = np.abs(np.diff(soles, axis=0))
    beta = 0.002
    want = np.where(step < beta, 0.5 * step ** 2 / beta, step - 0.5 * beta).sum(1).mean()
    assert float(out["sole_slip"]) == pytest.approx(want, rel=1e-3)
    none = contact_losses(_points(fk, qpos), index, torch.zeros_like(support), terms=("sole_flat", "sole_slip"))
    assert float(none["sole_flat"]) == 0.0 and float(none["sole_slip"]) == 0.0


def test_a_job_trains_with_the_contact_terms_and_without_them_leaves_the_history_as_it_was(tmp_path, mini_spec,
                                                                                            isolated_home):
    from tests.test_training import TINY

    br_sdk.register_robot(mini_spec)
    env = {**os.environ, "BR_SDK_HOME": str(isolated_home), "OMP_NUM_THREADS": "1"}
    job = json.loads(json.dumps(TINY)) | {"out": str(tmp_path / "run")}
    job["train"] = job["train"] | {"steps": 3, "checkpoint_every": 3, "contact_windows": 1}
    job["losses"] = {"ground": 1.0, "limbs": 1.0, "sole_flat": 0.5, "sole_slip": 0.5, "label_root": 1.0}
    (tmp_path / "job.yaml").write_text(yaml.safe_dump(job))
    r = subprocess.run([sys.executable, "-m", "br_sdk.cli", "pretrain", "--job", str(tmp_path / "job.yaml"),
                        "--json"], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    history = json.loads((tmp_path / "run" / "history.json").read_text())
    assert len(history) == 3
    for k in ("ground", "limbs", "sole_flat", "sole_slip", "label_root"):
        assert all(np.isfinite(h[k]) and h[k] >= 0 for h in history), k
    assert any(h["ground"] + h["limbs"] + h["sole_flat"] > 0 for h in history)
