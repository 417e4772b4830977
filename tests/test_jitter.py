"""The decoder's jerk: resampling back to the input rate and the keyframe corrections must not add kinks
(jitter is the mean norm of the third difference, :func:`br_sdk.evaluation.metrics.jitter`)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from br_sdk.core.timeseries import natural_cubic_spline
from br_sdk.evaluation.metrics import jitter
from br_sdk.retargeting.decoder import _resample_back
from br_sdk.retargeting.polish import interpolate_corrections


def _smooth_signal(t: np.ndarray) -> np.ndarray:
    """[T, 3] a smooth (1 Hz-ish) trajectory in metres."""
    return np.stack([0.3 * np.sin(2.0 * np.pi * 0.8 * t), 0.2 * np.cos(2.0 * np.pi * 1.1 * t), 0.05 * t], axis=1)


@pytest.mark.parametrize("knots", [2, 3, 4, 9, 158])
def test_natural_cubic_spline_is_scipys(knots):
    """The compiled spline against scipy's natural CubicSpline: uneven knots, [K, 4, 3] values, evaluation points
    sorted and shuffled (the kernel's scan and its bisection), the ends included."""
    rng = np.random.default_rng(knots)
    x = np.cumsum(rng.uniform(0.2, 2.0, knots))
    y = rng.normal(size=(knots, 4, 3))
    u = np.r_[x[0], np.sort(rng.uniform(x[0], x[-1], 200)), x[-1]]
    ref = CubicSpline(x, y, axis=0, bc_type="natural")(u)
    np.testing.assert_allclose(natural_cubic_spline(x, y, u), ref, rtol=0, atol=1e-10)
    shuffled = rng.permutation(len(u))
    np.testing.assert_allclose(natural_cubic_spline(x, y, u[shuffled]), ref[shuffled], rtol=0, atol=1e-10)


def test_natural_cubic_spline_edge_cases():
    """One knot holds its value; knots out of order are refused."""
    np.testing.assert_array_equal(natural_cubic_spline(np.array([2.0]), np.array([[1.5, -1.0]]), np.arange(3.0)),
                                  [[1.5, -1.0]] * 3)
    with pytest.raises(ValueError, match="strictly increasing"):
        natural_cubic_spline(np.array([0.0, 2.0, 1.0]), np.zeros((3, 2)), np.arange(2.0))


def test_resampling_back_to_120_fps_adds_no_jerk():
    """30 fps model frames → 120 fps output: within 20 % of the true signal's jitter (piecewise-linear
    resampling gave tens of times the true jerk: a velocity jump at every model frame)."""
    t30, t120 = np.arange(60) / 30.0, np.arange(237) / 120.0
    sig = _smooth_signal(t30).astype(np.float32)
    quat = np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (60, 1))
    pos, qt, _ = _resample_back(sig, quat, sig, 30.0, 120.0, 237)
    truth = jitter(_smooth_signal(t120)[:, None], 120.0)
    got = jitter(pos[:, None], 120.0)
    assert got <= 1.2 * truth, (got, truth)
    np.testing.assert_allclose(pos, _smooth_signal(t120), atol=2e-3)  # and it still follows the signal
    np.testing.assert_allclose(np.linalg.norm(qt, axis=1), 1.0, atol=1e-6)


def test_keyframe_corrections_are_smooth_between_keyframes():
    """Corrections known every 4th frame of a smooth error: the interpolated ones have a third difference
    close to the true error's (linear interpolation: a kink at every keyframe)."""
    n = 121
    t = np.arange(n)
    true = _smooth_signal(t / 30.0)
    keys = np.r_[np.arange(0, n, 4), n - 1] if (n - 1) % 4 else np.arange(0, n, 4)
    (got,) = interpolate_corrections(keys, n, true[keys])
    inner = slice(8, n - 8)  # away from the natural spline's free ends
    assert jitter(got[inner, None], 30.0) <= 1.2 * jitter(true[inner, None], 30.0)
    np.testing.assert_allclose(got[keys], true[keys], atol=1e-12)


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_g1_decoder_is_not_jerkier_than_ik_on_a_walk(fps):
    """End to end on a short held-out generated walk: the shipped G1 decoder's jitter ≤ the IK's."""
    import br_sdk
    from br_sdk.core.errors import BrSdkError
    from br_sdk.human.generator import generate_clip

    try:
        emb = br_sdk.get_robot("unitree_g1")
        dec = br_sdk.load_decoder("unitree_g1", emb)
    except BrSdkError as e:
        pytest.skip(f"unitree_g1 or its decoder unavailable ({e.line()})")
    m = generate_clip("walk", seed=1002, fps=fps, duration=4.0)

    def jit(rm):
        return jitter(emb.keypoints(rm.root_pos, rm.root_quat, rm.dof_pos), fps)

    assert jit(dec.decode(m)) <= jit(br_sdk.retarget(m, emb, method="ik"))


def test_distilled_decoder_is_smoothed_as_bfloat16_layers_are(monkeypatch):
    """A distilled decoder's outputs are smoothed before and after its keyframe stage (``smoothed_more``, by name
    or by path): on a walk its keypoint jitter is well below what the same decoder gives with only the float32
    output smoothing, and its keypoints stay as close to the targets (within 0.5 mm MAMPJPE)."""
    import br_sdk
    from br_sdk.core.errors import BrSdkError
    from br_sdk.human.generator import generate_clip

    try:
        emb = br_sdk.get_robot("unitree_g1")
        dec = br_sdk.load_decoder("unitree_g1", emb, precision="float32", variant="distilled")
    except BrSdkError as e:
        pytest.skip(f"unitree_g1 or its distilled decoder unavailable ({e.line()})")
    assert dec.smoothed_more and br_sdk.load_decoder(dec.path, emb, precision="float32").smoothed_more
    assert not br_sdk.load_decoder("unitree_g1", emb, precision="float32", variant="full").smoothed_more
    m = generate_clip("walk", seed=1003, duration=6.0)
    smoothed = dec.decode(m)
    monkeypatch.setattr(type(dec), "smoothed_more", property(lambda self: False))  # float32's smoothing only
    plain = dec.decode(m)

    def jit(rm):
        return jitter(emb.keypoints(rm.root_pos, rm.root_quat, rm.dof_pos), m.fps)

    assert jit(smoothed) < 0.85 * jit(plain), (jit(smoothed), jit(plain))
    err = [br_sdk.evaluate(rm, m, emb)["mampjpe_mm"] for rm in (smoothed, plain)]
    assert err[0] <= err[1] + 0.5, err
