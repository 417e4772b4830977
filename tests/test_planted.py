"""Planted feet: the support schedule, the stage on a decoded G1 walk (checked with MuJoCo's own FK), and the
support-sole metrics on hand-computed soles."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

import br_sdk
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.evaluation import metrics
from br_sdk.human.contacts import off_floor_seconds, relies_on_other_support, runs, support_schedule
from br_sdk.human.generator import generate_clip
from br_sdk.retargeting.clearance import clear
from br_sdk.retargeting.ik import ik_targets
from br_sdk.retargeting.pipeline import Retargeter, RetargetOptions
from br_sdk.retargeting.planted import plant_feet

FPS = 30.0


# ------------------------------------------------------------------------------------------- schedule
def _still_human(contacts: np.ndarray) -> HumanMotion:
    kp = np.zeros((len(contacts), 18, 3), np.float32)
    return HumanMotion(kp, FPS, contacts=contacts)


def test_the_schedule_has_no_short_phase_and_no_flicker_on_a_noisy_contact_signal():
    rng = np.random.default_rng(0)
    truth = (np.arange(300) // 20) % 2 == 0  # 0.67 s phases
    noisy = np.stack([truth ^ (rng.random(300) < 0.1), ~truth ^ (rng.random(300) < 0.1)], 1)
    s = support_schedule(_still_human(noisy))
    min_frames = round(0.1 * FPS)
    for f in range(2):
        for mask in (s[:, f], ~s[:, f]):
            inner = [(a, b) for a, b in runs(mask) if a > 0 and b < len(mask)]
            assert inner and min(b - a for a, b in inner) >= min_frames
        flicker = (s[1:-1, f] != s[:-2, f]) & (s[1:-1, f] != s[2:, f])
        assert not flicker.any()
    # and it still follows the signal, closer than the noisy signal itself
    for f, want in ((0, truth), (1, ~truth)):
        assert (s[:, f] == want).mean() > max(0.9, (noisy[:, f] == want).mean())


def test_a_sliding_foot_in_contact_is_not_support():
    n = 60
    kp = np.zeros((n, 18, 3), np.float32)
    from br_sdk.core.keypoints import FEET

    kp[:, FEET[1], 0] = np.arange(n) * 1.0 / FPS  # right foot slides at 1 m/s
    s = support_schedule(HumanMotion(kp, FPS, contacts=np.ones((n, 2), bool)))
    assert s[:, 0].all() and not s[:, 1].any()


# ------------------------------------------------------------------------------------------- the stage
@pytest.fixture(scope="module")
def g1_walk():
    emb = br_sdk.get_robot("unitree_g1")
    human = generate_clip("walk", seed=3, duration=4.0)
    raw, _ = Retargeter(emb, RetargetOptions(plant_feet=False, clearance=False)).run(human)
    out, _ = Retargeter(emb, RetargetOptions()).run(human)
    return emb, human, raw, out


def _mj_soles(emb, rm: RobotMotion):
    """Per foot: (tilt deg [T], sole centre [T, 3], lowest contact point z [T]) by mj_kinematics and the sole link's
    xmat, the sole plane fitted here to the spec's contact points."""
    m = emb.model
    d = mujoco.MjData(m)
    qpos = np.concatenate([rm.root_pos, rm.root_quat, rm.dof_pos], 1).astype(np.float64)
    out = []
    for side in ("left", "right"):
        pts = np.asarray(emb.spec.feet[side].contact_points, float)
        centre = pts.mean(0)
        normal = np.linalg.svd(pts - centre)[2][2]
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, emb.spec.feet[side].link)
        tilt, cen, low = [], [], []
        for qp in qpos:
            d.qpos[:] = qp
            mujoco.mj_kinematics(m, d)
            R, p = d.xmat[body].reshape(3, 3), d.xpos[body]
            tilt.append(np.degrees(np.arccos(min(1.0, abs((R @ normal)[2])))))
            cen.append(p + R @ centre)
            low.append((p + pts @ R.T)[:, 2].min())
        out.append((np.array(tilt), np.array(cen), np.array(low)))
    return out


def test_a_decoded_walk_stands_flat_and_still_on_its_support_soles(g1_walk):
    emb, human, raw, out = g1_walk
    support = support_schedule(human, ik_targets(human, emb))
    assert support.any(0).all()
    tilt, speed, low, raw_tilt = [], [], [], []
    for f, ((t, c, lo), (t0, _, _)) in enumerate(zip(_mj_soles(emb, out), _mj_soles(emb, raw), strict=True)):
        s = support[:, f]
        tilt.append(t[s])
        raw_tilt.append(t0[s])
        low.append(lo[s])
        both = s[1:] & s[:-1]
        speed.append((np.linalg.norm(np.diff(c[:, :2], axis=0), axis=1) * FPS)[both])
    tilt, speed, low, raw_tilt = map(np.concatenate, (tilt, speed, low, raw_tilt))
    assert np.median(raw_tilt) > 3.0  # there was something to fix
    assert np.median(tilt) <= 2.0
    assert np.median(speed) <= 0.02
    assert np.abs(low).max() <= 0.005
    # the SDK's own metric agrees with this independent computation
    soles = emb.soles(out.root_pos, out.root_quat, out.dof_pos)
    nl, _ = emb.sole_counts
    m = metrics.support_sole_metrics(soles[:, :nl], soles[:, nl:], support, FPS)
    assert m["sole_tilt_median_deg"] == pytest.approx(np.median(tilt), abs=0.05)


def test_a_floating_reference_comes_back_with_its_feet_on_the_floor(g1_walk):
    emb, human, raw, _ = g1_walk
    up = RobotMotion(raw.root_pos + np.float32([0, 0, 0.10]), raw.root_quat, raw.dof_pos, raw.fps, raw.joint_names,
                     raw.robot, raw.spec_sha256)
    planted = plant_feet(up, human, emb)
    support = planted.extras["support"]
    for f, (tilt, _, low) in enumerate(_mj_soles(emb, planted)):
        s = support[:, f]
        assert np.abs(low[s]).max() <= 0.005
        assert np.median(tilt[s]) <= 2.0


def test_the_stage_keeps_what_the_decoder_planted(g1_walk):
    """The decoder plants its own support feet (its keyframe stage): on a generated G1 walk the planted-feet stage
    finds nearly every support frame planted already and keeps those frames' pose as the decoder gave it — flat
    within 1°, on the floor within 1 mm by MuJoCo's FK of the decoder's own output."""
    emb, human, _, out = g1_walk
    r = Retargeter(emb, RetargetOptions(plant_feet=False, clearance=False))
    support = out.extras["support"]
    decoded = r.decoder.decode(human, support=support)  # the decoder's planting keyframe stage, no stage after it
    kept = out.extras["plant_kept"]
    assert kept.sum() >= 0.85 * support.sum()
    for f, (tilt, _, low) in enumerate(_mj_soles(emb, decoded)):
        k = kept[:, f]
        assert tilt[k].max() <= 1.0 + 1e-3
        assert np.abs(low[k]).max() <= 1e-3 + 1e-5
    # the stage leaves a frame whose feet are both kept as the decoder gave it, unless a foot planted anew on a
    # neighbouring frame moved the root (its shift is smoothed over time)
    once = plant_feet(decoded, human, emb, support=support)
    both = kept.all(1)
    still = both & np.all(once.root_pos == decoded.root_pos, axis=1)
    assert still.sum() >= max(20, 0.5 * both.sum())
    np.testing.assert_array_equal(once.dof_pos[still], decoded.dof_pos[still])


def test_a_phase_already_planted_keeps_the_methods_pose(g1_walk):
    """The stage run again on its own output (every phase flat and in place) keeps it: every support phase is
    kept, and frames no kept phase's neighbour moves come back bit-identical. A phase pitched 3° is planted anew,
    and with the keep tolerances at 0 no phase is kept."""
    from dataclasses import replace

    from br_sdk.retargeting.planted import PlantOptions, already_planted, soles

    emb, human, raw, _ = g1_walk
    once = plant_feet(raw, human, emb)
    support = once.extras["support"]
    twice = plant_feet(once, human, emb)
    assert (twice.extras["plant_kept"] == support).all()
    same = np.all(twice.dof_pos == once.dof_pos, axis=1) & np.all(twice.root_pos == once.root_pos, axis=1)
    assert same.mean() > 0.9
    both = support.all(1)  # both feet kept: nothing moves the root, so nothing moves at all
    np.testing.assert_array_equal(twice.dof_pos[both], once.dof_pos[both])
    np.testing.assert_array_equal(twice.root_pos[both], once.root_pos[both])
    world = emb.soles(once.root_pos, once.root_quat, once.dof_pos).astype(np.float64)
    # pitch the left sole of its first support phase by 3° about its centre: no longer kept
    a, b = runs(support[:, 0])[0]
    idx = soles(emb)[0].index
    pts = world[a:b, idx]
    c = pts.mean(1, keepdims=True)
    th = np.radians(3.0)
    pitch = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    world[a:b, idx] = c + (pts - c) @ pitch.T
    world[a:b, idx, 2] -= world[a:b, idx, 2].min(1, keepdims=True)
    kept = already_planted(emb, world, support, PlantOptions())
    assert not kept[a:b, 0].any() and kept[:, 1][support[:, 1]].all()
    assert not already_planted(emb, world, support, replace(PlantOptions(), keep_tilt_deg=0.0)).any()
    # pitched on its first two frames only: within an edge of 3 frames the rest of the phase is kept, those two not;
    # pitched on one frame in its middle: the phase is planted anew whole (kept and re-planted frames would alternate)
    world = emb.soles(once.root_pos, once.root_quat, once.dof_pos).astype(np.float64)
    edge = world.copy()
    c2 = world[a:a + 2, idx].mean(1, keepdims=True)
    edge[a:a + 2, idx] = c2 + (world[a:a + 2, idx] - c2) @ pitch.T
    kept = already_planted(emb, edge, support, PlantOptions(), edge=3)
    assert not kept[a:a + 2, 0].any() and kept[a + 2:b, 0].all()
    middle = world.copy()
    t = (a + b) // 2
    middle[t, idx] = world[t, idx].mean(0) + (world[t, idx] - world[t, idx].mean(0)) @ pitch.T
    assert not already_planted(emb, middle, support, PlantOptions(), edge=3)[a:b, 0].any()


@pytest.mark.parametrize("robot", ["unitree_g1", "unitree_h1", "booster_t1"])
def test_the_keyframe_trees_points_are_the_keypoints_and_soles_mujoco_places(robot):
    """The tree the planting keyframe stage solves on: the 18 keypoints then every sole contact point, where MuJoCo's
    own FK puts the spec's keypoint and sole points at random configurations."""
    from br_sdk.core.rotations import wxyz_to_matrix
    from br_sdk.retargeting.planted import _keyframe_tree
    from br_sdk.robots.embodiment import mj_points, random_configurations
    from br_sdk.solve import kernels

    emb = br_sdk.get_robot(robot)
    qpos = random_configurations(emb, 6, seed=2)
    got = kernels.keypoints(emb.fk, qpos[:, :3], wxyz_to_matrix(qpos[:, 3:7]), qpos[:, 7:], tree=_keyframe_tree(emb))
    points = emb.keypoint_points() + emb.sole_points()
    want = np.stack([mj_points(emb.model, q, points) for q in qpos])
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_a_joint_above_both_legs_is_no_legs_to_solve():
    """Booster T1's waist sits between its root and both hips: a leg solve that moved it for one foot moved the
    other foot and twisted the trunk (its walks' residual force p95 0.08 → 0.03 m·g once it stays). No joint is in
    both legs' solved DoF, the waist in neither; planting a decoded walk leaves the waist as decoded, and both legs
    are still planted (MuJoCo FK)."""
    emb = br_sdk.get_robot("booster_t1")
    from br_sdk.retargeting.planted import _moving, soles

    left, right = soles(emb)
    assert not (left.dofs & right.dofs).any()
    waist = _moving(emb, "left") & _moving(emb, "right")
    assert waist.any() and not (left.dofs | right.dofs)[waist].any()
    human = generate_clip("walk", seed=3, duration=3.0)
    raw, _ = Retargeter(emb, RetargetOptions(plant_feet=False, clearance=False)).run(human)
    out = plant_feet(raw, human, emb)
    np.testing.assert_array_equal(out.dof_pos[:, waist], raw.dof_pos[:, waist])
    support = out.extras["support"]
    for f, (tilt, _, low) in enumerate(_mj_soles(emb, out)):
        assert np.median(tilt[support[:, f]]) <= 1.0
        assert np.percentile(np.abs(low[support[:, f]]), 90) <= 0.002


def test_the_decoders_keyframe_stage_plants_the_support_feet(g1_walk):
    """With planted feet on (the default), the decoder's own output stands flat on its support soles (MuJoCo FK),
    where the same decoder without it does not; and the default pipeline after it is as close to the targets."""
    emb, human, raw, out = g1_walk
    support = support_schedule(human, ik_targets(human, emb))
    decoder = Retargeter(emb, RetargetOptions()).decoder
    planted = decoder.decode(human)
    tilt, raw_tilt, low = [], [], []
    for f, ((t, _, lo), (t0, _, _)) in enumerate(zip(_mj_soles(emb, planted), _mj_soles(emb, raw), strict=True)):
        tilt.append(t[support[:, f]])
        raw_tilt.append(t0[support[:, f]])
        low.append(lo[support[:, f]])
    tilt, raw_tilt, low = map(np.concatenate, (tilt, raw_tilt, low))
    assert np.median(raw_tilt) > 3.0
    assert np.median(tilt) <= 1.0 and np.percentile(tilt, 90) <= 3.0
    assert np.median(np.abs(low)) <= 0.003
    y = ik_targets(human, emb)
    old = Retargeter(emb, RetargetOptions(plant_feet=False, clearance=False)).run(human)[0]
    old = clear(plant_feet(old, human, emb), emb)
    err = [metrics.mampjpe_per_frame(emb.keypoints(m.root_pos, m.root_quat, m.dof_pos), y).mean() for m in (out, old)]
    assert err[0] <= err[1] + 0.5  # mm: no farther from the targets than planting after the decoder


def test_turning_the_stage_off_gives_the_old_output_exactly(g1_walk):
    emb, human, raw, _ = g1_walk
    off, summary = Retargeter(emb, RetargetOptions(plant_feet=False)).run(human)
    old = clear(raw, emb)
    for a, b in ((off.root_pos, old.root_pos), (off.root_quat, old.root_quat), (off.dof_pos, old.dof_pos)):
        np.testing.assert_array_equal(a, b)
    assert "plant_s" not in summary


# ------------------------------------------------------------------------------------------- metrics
def _rectangle(n: int) -> np.ndarray:
    return np.tile(np.array([[0.12, 0.03, 0.0], [0.12, -0.03, 0.0], [-0.05, 0.03, 0.0], [-0.05, -0.03, 0.0]]),
                   (n, 1, 1))


def test_the_tilt_of_a_sole_pitched_by_a_known_angle():
    n = 10
    a = np.radians(7.0)
    pitch = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    c, s = np.cos(0.6), np.sin(0.6)
    yaw = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    left = _rectangle(n) @ (yaw @ pitch).T + [0.3, 0.2, 0.01]  # tilted 7° whatever the heading
    right = _rectangle(n)  # flat
    support = np.zeros((n, 2), bool)
    support[:, 0] = True
    m = metrics.support_sole_metrics(left, right, support, FPS)
    assert m["sole_tilt_median_deg"] == pytest.approx(7.0, abs=1e-6)
    assert m["sole_tilt_over5_pct"] == 100.0
    support[:, 1] = True
    m = metrics.support_sole_metrics(left, right, support, FPS)
    assert m["sole_tilt_over5_pct"] == 50.0


def test_the_speed_of_a_sole_moving_at_a_known_speed():
    n = 30
    moving = _rectangle(n) + (np.arange(n) / FPS)[:, None, None] * np.array([0.03, 0.04, 0.2])  # 5 cm/s horizontally
    support = np.zeros((n, 2), bool)
    support[5:25, 0] = True  # 19 consecutive pairs
    support[:, 1] = False
    m = metrics.support_sole_metrics(moving, _rectangle(n), support, FPS)
    assert m["sole_speed_median_m_s"] == pytest.approx(0.05, rel=1e-9)
    assert m["sole_speed_p90_m_s"] == pytest.approx(0.05, rel=1e-9)
    assert np.isnan(metrics.support_sole_metrics(moving, moving, np.zeros((n, 2), bool), FPS)["sole_tilt_p90_deg"])


def test_a_human_hanging_off_the_floor_is_told_apart_from_a_jump():
    """Both feet 0.3 m up for 1.2 s (hanging) relies on other support; a 0.4 s flight (a jump) does not; one foot
    up (a kick) is on the floor. Hand-made keypoints at 30 fps."""
    fps, t = 30.0, 90
    kp = np.zeros((t, 18, 3))
    kp[:, :, 2] = 1.0  # everything else high up
    feet = [13, 17, 12, 16]  # left/right foot, left/right ankle
    kp[:, feet, 2] = [0.0, 0.0, 0.08, 0.08]
    hang = kp.copy()
    hang[30:66, feet, 2] += 0.3  # 36 frames = 1.2 s
    assert off_floor_seconds(hang, fps) == pytest.approx(1.2)
    assert relies_on_other_support(hang, fps)
    jump = kp.copy()
    jump[30:42, feet, 2] += 0.3  # 0.4 s
    assert off_floor_seconds(jump, fps) == pytest.approx(0.4)
    assert not relies_on_other_support(jump, fps)
    kick = kp.copy()
    kick[30:66, [13, 12], 2] += 0.5  # the left foot up, the right one down
    assert off_floor_seconds(kick, fps) == 0.0
    # a clip cut from the motion 0.3 s before the hang ends: its own frames hold 0.3 s of it, the stretch is 1.2 s
    tail = slice(57, 90)
    assert not relies_on_other_support(hang[tail], fps)
    assert relies_on_other_support(hang, fps, frames=tail)
    assert not relies_on_other_support(hang, fps, frames=slice(66, 90))  # after the hang
