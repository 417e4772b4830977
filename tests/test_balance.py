"""Balance (br_sdk.retargeting.balance, ``refine(..., RefineOptions(balance=...))``): the root shifted so the
zero-moment point stays over the feet, judged by the feasibility stage's independent residual (mj_inverse and the
contact-force QP), and the cart-table ZMP against a hand-computed case."""
from __future__ import annotations

import numpy as np
import pytest

import br_sdk
from br_sdk.core.errors import BrSdkError
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.physics.feasibility import feasibility
from br_sdk.retargeting.balance import BalanceOptions, balance_offsets, zmp
from br_sdk.retargeting.refinement import RefineOptions, refine
from br_sdk.robots.embodiment import load_embodiment

FPS = 30.0


@pytest.fixture
def mini(mini_spec):
    return load_embodiment(mini_spec)


def test_cart_table_zmp_of_a_hand_computed_oscillation():
    """c = (A sin ωt, 0, h): c̈_x = −Aω² sin ωt, so p_x = A sin ωt (1 + h ω² / g); the 0.15 s Savitzky-Golay
    derivative attenuates the acceleration at 1.5 Hz by a few per cent (within 4 % of the amplitude)."""
    t = np.arange(300) / 120.0
    A, w, h = 0.02, 2 * np.pi * 1.5, 0.8
    com = np.stack([A * np.sin(w * t), np.zeros_like(t), np.full_like(t, h)], 1)
    p, k = zmp(com, 120.0)
    want = A * np.sin(w * t) * (1 + h * w * w / 9.81)
    np.testing.assert_allclose(p[20:-20, 0], want[20:-20], atol=0.04 * np.abs(want).max())
    assert np.corrcoef(p[20:-20, 0], want[20:-20])[0, 1] > 0.999
    np.testing.assert_allclose(k, h / 9.81, rtol=1e-6)


def _rocking(emb, n: int) -> RobotMotion:
    """The nominal pose, both feet down, the root rocking ±4 cm along x at 1.5 Hz: the ZMP swings ~±25 cm, far
    beyond the feet."""
    qpos = emb.nominal_qpos()
    pos = np.repeat(qpos[None, :3], n, 0)
    pos[:, 0] += 0.04 * np.sin(2 * np.pi * 1.5 * np.arange(n) / FPS)
    return RobotMotion(pos, np.repeat(qpos[None, 3:7], n, 0), np.repeat(emb.nominal_dof()[None], n, 0), FPS,
                       emb.joint_names, emb.name, emb.spec_sha256)


def test_balance_moves_the_zmp_into_the_feet_and_the_residual_falls(mini):
    n = 90
    rm = _rocking(mini, n)
    contacts = np.ones((n, 2), bool)
    nl, nr = mini.sole_counts
    soles = mini.soles(rm.root_pos, rm.root_quat, rm.dof_pos).astype(np.float64)
    # the feet do not move with the root in the reference the offsets are for: use the standing soles
    soles[:] = soles[:1]
    delta, report = balance_offsets(rm.qpos().astype(np.float64), soles, np.r_[np.zeros(nl, int), np.ones(nr, int)],
                                    contacts, FPS, mini)
    assert report["zmp_outside_frames"] > n // 3
    assert report["zmp_error_p95_after_m"] < 0.5 * report["zmp_error_p95_m"]
    assert np.abs(delta[:, 1]).max() < 0.01  # nothing to fix sideways
    human = HumanMotion(np.repeat(mini.nominal_keypoints()[None], n, 0).astype(np.float32), FPS, contacts=contacts)
    plain = refine(rm, human, mini)
    balanced = refine(rm, human, mini, RefineOptions(balance=BalanceOptions()))
    a, b = feasibility(plain, mini).summary(), feasibility(balanced, mini).summary()
    assert b["residual_moment_p95"] < 0.8 * a["residual_moment_p95"]
    assert int(balanced.extras["balance_zmp_outside_frames"]) == report["zmp_outside_frames"]


def test_balance_needs_refine_and_sane_options(mini):
    from br_sdk.retargeting.pipeline import RetargetOptions

    with pytest.raises(BrSdkError, match="balance"):
        RetargetOptions(method="ik", balance=True).check()
    with pytest.raises(BrSdkError, match="level_feet"):
        RetargetOptions(method="ik", level_feet=True, plant_feet=False).check()
    RetargetOptions(method="ik", level_feet=True).check()  # an alias of the planted-feet stage, on by default
    rm = _rocking(mini, 10)
    with pytest.raises(BrSdkError, match="balance"):
        balance_offsets(rm.qpos(), np.zeros((10, 2, 3)), np.array([0, 1]), np.ones((10, 2), bool), FPS, mini,
                        BalanceOptions(size=0.0))


def test_cli_balance_flag(tmp_path, mini_spec, capsys):
    import json

    from br_sdk.cli import main
    from br_sdk.human.generator import generate_clip
    from br_sdk.human.npz import save_motion_npz

    br_sdk.register_robot(mini_spec)
    src = save_motion_npz(generate_clip("walk", seed=0, duration=2.0), tmp_path / "walk.npz")
    assert main(["retarget", str(src), "--robot", "mini_humanoid", "--method", "ik", "--balance", "--out",
                 str(tmp_path / "a.npz")]) == 2
    assert "--refine" in capsys.readouterr().err
    assert main(["retarget", str(src), "--robot", "mini_humanoid", "--method", "ik", "--refine", "--balance",
                 "--out", str(tmp_path / "b.npz"), "--json"]) == 0
    assert "balance_zmp_outside_frames" in json.loads(capsys.readouterr().out)
