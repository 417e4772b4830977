"""Decoder model and bundles: invariances, causal mode, bundle round trip and refusals, any rate and length."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch
import yaml
from minirobot import mini_networks

import br_sdk
from br_sdk.core.motion_types import HumanMotion
from br_sdk.human.generator import generate_clip
from br_sdk.nets.features import NUM_FEATURES, canonicalise
from br_sdk.nets.model import ModelConfig, SharedModel
from br_sdk.retargeting.decoder import Decoder, DecoderError, load_decoder, native_bf16, new_head, save_bundle


def _rotx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rotz(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


@pytest.fixture(scope="module")
def clip() -> HumanMotion:
    return generate_clip("walk_turn", seed=1, duration=3.0)


def test_features_are_invariant_to_where_and_which_way(clip):
    kp = clip.keypoints.astype(np.float64)
    moved = kp @ _rotz(1.1).T + np.array([3.0, -2.0, 0.0])
    f0, h0, b0 = canonicalise(torch.tensor(kp), clip.fps)
    f1, h1, b1 = canonicalise(torch.tensor(moved), clip.fps)
    assert f0.shape == (clip.num_frames, NUM_FEATURES)
    torch.testing.assert_close(f0, f1, atol=1e-6, rtol=1e-6)
    rz = torch.tensor(_rotz(1.1))
    torch.testing.assert_close(h1, rz @ h0, atol=1e-9, rtol=0)
    torch.testing.assert_close(b1, rz @ b0, atol=1e-9, rtol=0)


def test_features_match_their_definition_computed_by_hand(clip):
    """canonicalise against the module docstring's definitions in numpy: B = trunk_frame (torch, used by the
    losses), the heading-frame block Hᵀ (a_j − a_0) / L, root height / L, the root velocity in the heading frame
    by central differences (one-sided at the ends), the yaw rate, and L = the lower median of thigh + shank."""
    from br_sdk.nets.features import trunk_frame

    kp = clip.keypoints.astype(np.float64)
    f, H, B = (v.numpy() for v in canonicalise(torch.tensor(kp), clip.fps))
    np.testing.assert_allclose(B, trunk_frame(torch.tensor(kp)).numpy(), atol=1e-12)
    segs = [np.linalg.norm(kp[:, b] - kp[:, a], axis=-1) for a, b in ((10, 11), (11, 12), (14, 15), (15, 16))]
    L = sum(np.sort(s)[(len(s) - 1) // 2] for s in segs) / 2
    assert f[0, 131] == pytest.approx(L, abs=1e-12)
    for t in (0, 17, len(kp) - 1):
        np.testing.assert_allclose(f[t, :51], ((kp[t, 1:] - kp[t, 0]) @ H[t] / L).reshape(-1), atol=1e-12)
        assert f[t, 126] == pytest.approx(kp[t, 0, 2] / L, abs=1e-12)
        t0, t1 = max(t - 1, 0), min(t + 1, len(kp) - 1)
        vel = (kp[t1, 0] - kp[t0, 0]) / ((t1 - t0) / clip.fps)
        np.testing.assert_allclose(f[t, 127:130], vel @ H[t] / L, atol=1e-9)
    yaw = np.unwrap(np.arctan2(H[:, 1, 0], H[:, 0, 0]))
    np.testing.assert_allclose(f[17, 130], (yaw[18] - yaw[16]) * clip.fps / 2, atol=1e-9)


def test_body_and_chest_features_ignore_any_rotation_of_the_body(clip):
    """Body-frame (51) and chest-frame (24) blocks depend on the pose only, not on tilt or heading."""
    from scipy.spatial.transform import Rotation

    kp = clip.keypoints.astype(np.float64)
    r = Rotation.from_rotvec([0.4, -0.7, 1.3]).as_matrix()
    f0, _, b0 = canonicalise(torch.tensor(kp), clip.fps)
    f1, _, b1 = canonicalise(torch.tensor(kp @ r.T), clip.fps)
    torch.testing.assert_close(f0[:, 51:126], f1[:, 51:126], atol=1e-9, rtol=0)
    assert not torch.allclose(f0[:, :51], f1[:, :51], atol=1e-3)  # the heading-frame block does see the tilt
    torch.testing.assert_close(b1, torch.tensor(r) @ b0, atol=1e-9, rtol=0)
    # the body frame is orthonormal and right-handed, forward = left × up
    torch.testing.assert_close(b0.transpose(-1, -2) @ b0, torch.eye(3, dtype=b0.dtype).expand_as(b0), atol=1e-9,
                               rtol=0)
    assert torch.allclose(torch.linalg.det(b0), torch.ones(len(b0), dtype=b0.dtype))


def test_causal_model_ignores_the_future():
    torch.manual_seed(0)
    m = SharedModel(ModelConfig(hidden=16, dilations=(1, 2), causal=True)).eval()
    for p in m.parameters():  # non-zero root branch so every output is exercised
        p.data.normal_(0, 0.3)
    x = torch.randn(1, 30, NUM_FEATURES)
    y = x.clone()
    y[:, 20:] += 5.0
    h0, dp0 = m(x)
    h1, dp1 = m(y)
    torch.testing.assert_close(h0[:, :20], h1[:, :20])
    torch.testing.assert_close(dp0[:, :20], dp1[:, :20])
    assert not torch.allclose(h0[:, 20:], h1[:, 20:])
    centred = SharedModel(ModelConfig(hidden=16, dilations=(1, 2), causal=False)).eval()
    for p in centred.parameters():
        p.data.normal_(0, 0.3)
    c0, _ = centred(x)
    c1, _ = centred(y)
    rf = centred.cfg.receptive_field  # 7: frames 17.. see the change, 0..16 do not
    torch.testing.assert_close(c0[:, : 20 - rf // 2], c1[:, : 20 - rf // 2])
    assert not torch.allclose(c0[:, 20 - rf // 2], c1[:, 20 - rf // 2])


@pytest.fixture
def mini_decoder(mini_spec, tmp_path):
    emb = br_sdk.register_robot(mini_spec)
    cfg, shared, head = mini_networks(emb)
    path = save_bundle(tmp_path / "mini.safetensors", cfg, shared, head, emb, {"note": "test"})
    return Decoder(cfg, shared, head, emb, {}, precision="float32", keyframe_steps=0), path


def test_bfloat16_layers_stay_close_to_float32(mini_decoder, clip):
    """bfloat16 layers (``precision``) change the output, by less than their 8-bit mantissa allows; ``auto``
    follows the CPU; an unknown precision names the field."""
    dec, path = mini_decoder
    bf = load_decoder(path, precision="bfloat16", keyframe_steps=0)
    assert bf.bf16 and not dec.bf16
    assert load_decoder(path).bf16 == native_bf16()
    a, b = dec.decode(clip), bf.decode(clip)
    dq = np.abs(a.dof_pos - b.dof_pos)
    assert 0 < dq.max() < 0.02  # rad; outputs are O(0.1–1) rad, bfloat16 keeps ~2-3 significant digits
    np.testing.assert_allclose(a.root_pos, b.root_pos, atol=2e-3)
    with pytest.raises(DecoderError, match="precision"):
        load_decoder(path, precision="float16")


def test_bf16_blocks_copy_the_head_in_bfloat16_and_leave_it_alone(mini_decoder):
    """bf16_blocks: every layer stack of the copy computes in bfloat16 (float32 in and out) to within bfloat16's
    rounding of the float32 stack; the nominal state stays float32; the original head is untouched."""
    from br_sdk.retargeting.decoder import BF16Block, bf16_blocks

    dec, _ = mini_decoder
    copy_ = bf16_blocks(dec.head)
    stacks = [m for m in dec.head.modules() if isinstance(m, torch.nn.Sequential)]
    wrapped = [m for m in copy_.modules() if isinstance(m, BF16Block)]
    assert len(wrapped) == len(stacks) > 0
    assert all(p.dtype == torch.float32 for p in dec.head.parameters())
    assert all(p.dtype == torch.bfloat16 for m in wrapped for p in m.parameters())
    assert copy_.mu_q.dtype == torch.float32 and torch.equal(copy_.mu_q, dec.head.mu_q)
    x = torch.randn(7, stacks[0][0].in_features)
    with torch.no_grad():
        ref, got = stacks[0](x), wrapped[0](x)
    assert got.dtype == torch.float32
    assert 0 < (got - ref).abs().max() < 0.03 * ref.abs().max()


def test_bundle_round_trip_decodes_identically(mini_decoder, clip):
    dec, path = mini_decoder
    again = load_decoder(path, precision="float32", keyframe_steps=0)
    a, b = dec.decode(clip), again.decode(clip)
    np.testing.assert_array_equal(a.dof_pos, b.dof_pos)
    np.testing.assert_array_equal(a.root_quat, b.root_quat)
    assert again.meta == {"note": "test"}


def test_nominal_state_reproduces_the_nominal_pose(mini_decoder):
    """With zero residuals the decoder outputs μ_r: the spec's standing pose under the pelvis target."""
    dec, _ = mini_decoder
    emb = dec.robot
    for mod in (dec.head.orientation, dec.head.joints, dec.shared.root_translation, dec.head.correctors[0].net[-1]):
        for p in mod.parameters():
            p.data.zero_()
    kp = emb.nominal_keypoints()
    T = 10
    motion = HumanMotion(np.repeat(kp[None], T, 0).astype(np.float32), 30.0)
    rm = dec.decode(motion)
    np.testing.assert_allclose(rm.dof_pos, np.repeat(emb.nominal_dof()[None], T, 0), atol=1e-6)
    np.testing.assert_allclose(rm.root_pos, np.repeat(emb.nominal_qpos()[None, :3], T, 0), atol=1e-5)
    np.testing.assert_allclose(np.abs(rm.root_quat[:, 0]), 1.0, atol=1e-6)


def _first_pass(dec: Decoder) -> Decoder:
    """The same decoder without its correction passes."""
    cfg = replace(dec.cfg, corrections=0)
    head = new_head(cfg, dec.robot)
    head.load_state_dict({k: v for k, v in dec.head.state_dict().items() if not k.startswith("correctors.")})
    return Decoder(cfg, dec.shared, head, dec.robot, {}, precision=dec.precision, keyframe_steps=dec.keyframe_steps)


def test_correction_pass_adds_its_output_to_the_first_pass(mini_decoder, clip):
    """A corrector whose last layer outputs a constant b = (Δq, Δw, Δp) gives q + Δq, R exp(Δw), p + R Δp of the
    same model without the pass (hand-composed here with scipy's rotation vectors)."""
    from scipy.spatial.transform import Rotation

    from br_sdk.core.rotations import quat_to_matrix

    dec, _ = mini_decoder
    d = dec.robot.dof
    b = torch.linspace(-0.2, 0.3, d + 6)
    last = dec.head.correctors[0].net[-1]
    last.weight.data.zero_()
    last.bias.data.copy_(b)
    corrected = dec.predict(clip.keypoints, clip.fps, smooth=0)
    pos, quat, q = _first_pass(dec).predict(clip.keypoints, clip.fps, smooth=0)
    lo, hi = dec.robot.limits.lower, dec.robot.limits.upper
    inside = (q > lo + 1e-6) & (q < hi - 1e-6)  # where the first pass's clamp did nothing
    assert inside.mean() > 0.5
    np.testing.assert_allclose(corrected[2][inside], np.clip(q + b[:d].numpy(), lo, hi)[inside], atol=1e-5)
    R0 = quat_to_matrix(torch.as_tensor(quat)).numpy().astype(np.float64)
    want_R = R0 @ Rotation.from_rotvec(b[d:d + 3].numpy()).as_matrix()
    got_R = quat_to_matrix(torch.as_tensor(corrected[1])).numpy()
    np.testing.assert_allclose(got_R, want_R, atol=1e-5)
    np.testing.assert_allclose(corrected[0], pos + R0 @ b[d + 3:].numpy(), atol=1e-5)


def test_correction_pass_sees_the_pose_not_where_or_which_way(mini_decoder, clip):
    """The corrector's residual is taken in the root frame: the same motion moved and turned about +z decodes to
    the same joint angles."""
    dec, _ = mini_decoder
    moved = clip.keypoints.astype(np.float64) @ _rotz(2.0).T + np.array([1.5, -4.0, 0.0])
    _, _, q0 = dec.predict(clip.keypoints, clip.fps, smooth=0)
    _, _, q1 = dec.predict(moved.astype(np.float32), clip.fps, smooth=0)
    _, _, q_first = _first_pass(dec).predict(clip.keypoints, clip.fps, smooth=0)
    assert np.abs(q0 - q_first).max() > 1e-2  # the pass does change the output
    np.testing.assert_allclose(q1, q0, atol=2e-4)


@pytest.mark.parametrize("fps", [24.0, 30.0, 120.0])
def test_any_rate_and_length(mini_decoder, clip, fps):
    from br_sdk.human.loader import resample

    dec, _ = mini_decoder
    kp, _ = resample(clip.keypoints, clip.fps, fps)
    m = HumanMotion(kp.astype(np.float32), fps)
    rm = dec.decode(m)
    assert rm.num_frames == m.num_frames and rm.fps == fps
    assert np.allclose(np.linalg.norm(rm.root_quat, axis=1), 1, atol=1e-5)
    short = dec.decode(HumanMotion(kp[:2].astype(np.float32), fps))
    assert short.num_frames == 2


def test_decoder_for_another_spec_is_refused(mini_decoder, mini_spec):
    _, path = mini_decoder
    spec = yaml.safe_load(mini_spec.read_text())
    spec["nominal"]["joints"]["left_elbow"] = -0.3
    mini_spec.write_text(yaml.safe_dump(spec))
    br_sdk.register_robot(mini_spec, overwrite=True)
    with pytest.raises(DecoderError, match="re-run br-sdk adapt mini_humanoid"):
        load_decoder(path)


def test_decoder_for_another_robot_is_refused(mini_decoder):
    _, path = mini_decoder
    with pytest.raises(DecoderError, match="not 'unitree_g1'"):
        load_decoder(path, robot=br_sdk.get_robot("unitree_g1"))


def test_not_a_bundle(tmp_path):
    bad = tmp_path / "x.safetensors"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(DecoderError, match="not a safetensors"):
        load_decoder(bad)


def test_output_smoothing_is_a_gaussian_over_time_and_off_when_causal(mini_decoder, clip):
    """The default output is the raw prediction convolved in time with a σ = OUTPUT_SMOOTHING_FRAMES Gaussian
    (checked against scipy on the raw output); a causal model's output is left raw."""
    from scipy.ndimage import gaussian_filter1d

    from br_sdk.retargeting.decoder import OUTPUT_SMOOTHING_FRAMES

    dec, _ = mini_decoder
    kp = clip.keypoints
    _, _, raw = dec.predict(kp, clip.fps, smooth=0)
    _, _, smooth = dec.predict(kp, clip.fps)
    np.testing.assert_allclose(smooth, gaussian_filter1d(raw, OUTPUT_SMOOTHING_FRAMES, axis=0, mode="nearest"),
                               atol=1e-6)
    jerk = lambda a: np.abs(np.diff(a, 3, axis=0)).mean()  # noqa: E731
    assert jerk(smooth) < jerk(raw)
    dec.cfg.causal = True
    try:
        _, _, streamed = dec.predict(kp, clip.fps)
    finally:
        dec.cfg.causal = False
    np.testing.assert_array_equal(streamed, raw)


def test_quaternion_signs_are_made_continuous():
    """Each sign follows the product of the signs of consecutive dot products (hand-made case), same rotations."""
    from br_sdk.core.rotations import continuous_quaternions

    a = np.array([1.0, 0.0, 0.0, 0.0])
    b = np.array([0.6, 0.8, 0.0, 0.0])
    got = continuous_quaternions(np.stack([a, -a, b, -b, b]))
    np.testing.assert_array_equal(got, np.stack([a, a, b, b, b]))


def test_matrix_to_wxyz_inverts_quat_to_matrix_with_w_non_negative():
    """Hand-made: a 90° turn about z is (cos 45°, 0, 0, sin 45°); random quaternions come back up to sign, w ≥ 0."""
    from br_sdk.core.rotations import matrix_to_wxyz, quat_to_matrix

    rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(matrix_to_wxyz(rz), [math.sqrt(0.5), 0, 0, math.sqrt(0.5)], atol=1e-12)
    q = np.random.default_rng(0).normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    got = matrix_to_wxyz(quat_to_matrix(torch.tensor(q)).numpy())
    np.testing.assert_allclose(got, q * np.sign(q[:, :1]), atol=1e-12)


@pytest.mark.parametrize("residual_grad", [False, True])
def test_correction_residual_carries_gradient_only_when_asked(mini_decoder, clip, residual_grad):
    """Without ``residual_grad`` the pass's input is a constant: d Σ q / dθ of the first pass's joint branch equals
    that of the first pass alone (Δq does not depend on θ); with it, the residual's path adds to it."""
    from br_sdk.nets.model import decode_robot

    dec, _ = mini_decoder
    feats, H, B = canonicalise(torch.as_tensor(clip.keypoints), clip.fps)
    y = torch.as_tensor(dec.robot.targets(clip.keypoints))[None]
    h, dp = dec.shared(feats[None])
    h, dp = h.detach(), dp.detach()
    theta = dec.head.joints[-1].weight

    def grad(head) -> torch.Tensor:
        _, _, q = decode_robot(head, h, dp, y, H[None], B[None], dec.robot.fk, dec._lo, dec._hi, residual_grad)
        return torch.autograd.grad(q.sum(), theta)[0]

    plain = _first_pass(dec)
    plain.head.joints[-1].weight = theta  # share θ so both gradients are with respect to the same tensor
    g_first, g_corrected = grad(plain.head), grad(dec.head)
    if residual_grad:
        assert (g_corrected - g_first).abs().max() > 1e-4
    else:
        torch.testing.assert_close(g_corrected, g_first, atol=1e-6, rtol=1e-6)


def test_canonical_body_is_the_generators_and_hides_skeleton_and_proportions(clip):
    """The canonical trunk and lengths are what the built-in generator's clips have (the shared model's pretraining
    data), and with ``canonical_body`` a clip performed by a body of other proportions whose skeleton puts its
    chest joint elsewhere and its shoulders higher gives the encoder the same features."""
    from br_sdk.human.alignment import Trunk, conform_trunk, human_link_lengths
    from br_sdk.human.generator import generate_motions
    from br_sdk.learn.data import augment_proportions
    from br_sdk.nets.features import CANONICAL_LENGTHS, CANONICAL_TRUNK, model_input

    gen = generate_motions(1.0, seed=5)
    trunks = [Trunk.from_keypoints(m.keypoints[0]) for m in gen]
    assert abs(np.median([t.fraction for t in trunks]) - CANONICAL_TRUNK.fraction) < 0.02
    np.testing.assert_allclose(np.median([t.shoulder_dirs for t in trunks], 0), CANONICAL_TRUNK.shoulder_dirs,
                               atol=0.03)
    np.testing.assert_allclose(np.median([human_link_lengths(m.keypoints) for m in gen], 0), CANONICAL_LENGTHS,
                               atol=0.01)
    other = augment_proportions(clip, np.random.default_rng(3), 0.12).keypoints
    other = conform_trunk(other, Trunk(0.86, np.zeros(3), np.array([[0, 0.7, 0.714], [0, -0.7, 0.714]])))
    assert np.abs(other - clip.keypoints).max() > 0.03  # another body and skeleton: centimetres apart
    f0, _, b0 = canonicalise(torch.as_tensor(model_input(clip.keypoints, True)), clip.fps)
    f1, _, b1 = canonicalise(torch.as_tensor(model_input(other, True)), clip.fps)
    g0, _, _ = canonicalise(torch.as_tensor(model_input(clip.keypoints, False)), clip.fps)
    g1, _, _ = canonicalise(torch.as_tensor(model_input(other, False)), clip.fps)
    # what is left is the slight left/right asymmetry of the other body (its trunk axis leans by a fraction of a
    # degree): < 5e-3 leg lengths, where the raw keypoints differ by > 5e-2
    assert float((f0 - f1).abs().max()) < min(5e-3, 0.1 * float((g0 - g1).abs().max()))
    torch.testing.assert_close(b0, b1, atol=5e-3, rtol=0)
    np.testing.assert_array_equal(model_input(clip.keypoints, False), clip.keypoints.astype(np.float32))


def test_canonical_body_setting_travels_in_the_bundle(mini_spec, tmp_path, clip):
    """A bundle trained with canonical_body decodes with it after loading (and differs from one without)."""
    from br_sdk.human.alignment import Trunk, conform_trunk

    emb = br_sdk.register_robot(mini_spec)
    cfg = ModelConfig(hidden=32, head_hidden=32, dilations=(1, 2), canonical_body=True)
    torch.manual_seed(1)
    shared, head = SharedModel(cfg), new_head(cfg, emb)
    for p in [*shared.parameters(), *head.orientation.parameters(), *head.joints.parameters()]:
        p.data.normal_(0, 0.3)
    path = save_bundle(tmp_path / "ct.safetensors", cfg, shared, head, emb, {})
    again = load_decoder(path)
    assert again.cfg.canonical_body
    kp = conform_trunk(clip.keypoints, Trunk(0.86, np.zeros(3), np.array([[0, 0.6, 0.8], [0, -0.6, 0.8]])))
    other = HumanMotion(kp.astype(np.float32), clip.fps)  # a skeleton unlike the generator's
    on = again.decode(other).dof_pos
    np.testing.assert_array_equal(on, Decoder(cfg, shared, head, emb, {}).decode(other).dof_pos)
    off = Decoder(replace(cfg, canonical_body=False), shared, head, emb, {}).decode(other).dof_pos
    assert np.abs(off - on).max() > 1e-4


def test_keyframe_stage_brings_the_output_to_the_targets_and_streams_causally(mini_decoder, clip):
    """With ``keyframe_steps`` the decoder's keypoints (MuJoCo FK, br_sdk.evaluation.scores) end several times closer to
    the robot targets than the network's output alone; a causal decoder solves every frame, so its output for the
    first frames does not change when later frames of the motion do. Bad settings name the field."""
    from br_sdk.evaluation.metrics import mampjpe
    from br_sdk.robots.motion_checks import robot_keypoints

    net, path = mini_decoder
    dec = load_decoder(path, precision="float32", keyframe_steps=2, keyframe_every=4)
    y = net.robot.targets(clip.keypoints)
    e_net = mampjpe(robot_keypoints(net.decode(clip), net.robot), y)
    e_dec = mampjpe(robot_keypoints(dec.decode(clip), dec.robot), y)
    assert e_dec < 0.4 * e_net
    dec.cfg.causal = True
    try:
        later = clip.keypoints.copy()
        sh = later[20:, 2:3]  # the left arm turned rigidly about its shoulder from frame 20 on (lengths kept)
        later[20:, 3:6] = sh + (later[20:, 3:6] - sh) @ _rotx(0.6).T.astype(np.float32)
        a = dec.predict(clip.keypoints, clip.fps)
        b = dec.predict(later, clip.fps)
    finally:
        dec.cfg.causal = False
    rf = dec.cfg.receptive_field
    np.testing.assert_allclose(a[2][:20], b[2][:20], atol=5e-4)  # float rounding of the longer batch only
    assert np.abs(a[2][20 + rf:] - b[2][20 + rf:]).max() > 2e-2
    with pytest.raises(DecoderError, match="keyframe_steps"):
        load_decoder(path, keyframe_every=0)
