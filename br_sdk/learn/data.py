"""Training data for a robot: human clips (generated, user files), robot-space clips, proportion-augmented
copies of all of them, and window sampling.

Everything is turned into one concatenated table of frames at the model's rate: features [N, F], heading
rotations and body frames [N, 3, 3], robot-proportioned targets y [N, 18, 3] (``Embodiment.targets`` with
each clip's own ℓ^(h)), joint labels [N, d], root-orientation labels [N, 3, 3] and root-position labels [N, 3]
(robot-space and labelled frames of the job's robot; NaN elsewhere), plus the start of every window that fits inside
one clip.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from br_sdk.core.keypoints import KEYPOINT_INDEX, LINK_NAMES, PARENTS
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.core.rotations import quat_to_matrix, xyzw_to_wxyz
from br_sdk.human import load_motion
from br_sdk.human.alignment import Trunk, conform_trunk, link_vectors
from br_sdk.human.contacts import support_schedule
from br_sdk.human.generator import generate_motions
from br_sdk.nets.features import canonicalise, model_input
from br_sdk.retargeting.clearance import clear
from br_sdk.retargeting.decoder import ROBOT_NAME, Decoder, load_decoder
from br_sdk.retargeting.ik import retarget_ik
from br_sdk.retargeting.planted import held_joints, plant_feet
from br_sdk.robots.embodiment import Embodiment

MOTION_SUFFIXES = (".bvh", ".npz")


@dataclass
class FrameTable:
    """Frames of many clips, concatenated. ``clip_bounds`` [C, 2] (start, end) rows of each clip; ``support``
    [N, 2] each foot's support frames (:func:`br_sdk.human.contacts.support_schedule` on the clip's targets)."""

    feats: torch.Tensor
    H: torch.Tensor
    B: torch.Tensor
    y: torch.Tensor
    q_label: torch.Tensor
    rot_label: torch.Tensor
    clip_bounds: torch.Tensor
    support: torch.Tensor | None = None  # bool [N, 2] the support schedule of each clip's targets (left, right)
    pos_label: torch.Tensor | None = None  # [N, 3] m, the root position labels (NaN where there are none)

    def __len__(self) -> int:
        return len(self.feats)

    def window_starts(self, length: int) -> torch.Tensor:
        """All start rows of windows of ``length`` frames that stay inside one clip."""
        starts = [torch.arange(s, e - length + 1) for s, e in self.clip_bounds.tolist() if e - s >= length]
        if not starts:
            raise ValueError(f"no clip has {length} frames")
        return torch.cat(starts)

    def clips(self) -> list[slice]:
        return [slice(s, e) for s, e in self.clip_bounds.tolist()]


def user_motions(paths: list[Path], fps: float) -> list[HumanMotion]:
    """Load every .bvh/.npz file named (folders are searched recursively), resampled to ``fps``."""

    files: list[Path] = []
    for p in paths:
        files += sorted(f for f in p.rglob("*") if f.suffix in MOTION_SUFFIXES) if p.is_dir() else [p]
    return [load_motion(f, fps=fps) for f in files]


def robot_space_motions(emb: Embodiment, minutes: float, seed: int, fps: float, clip_s: float = 8.0,
                        spread: float = 0.6, key_s: tuple[float, float] = (0.4, 1.2), tilt_deg: float = 6.0
                        ) -> list[HumanMotion]:
    """Smooth random in-limit trajectories of the robot itself; its FK keypoints play the human.

    Joint keyframes every ``key_s`` seconds (uniform in the range) are drawn uniformly in
    ``nominal ± spread · (limit − nominal)`` and joined by smoothstep interpolation; the root turns slowly and
    tilts (roll and pitch oscillate with an amplitude of up to ``tilt_deg``); each frame is lifted so the lowest
    keypoint is on the ground. The FK loss needs no labels; the clip still carries its joint angles
    (``meta["dof"]``) and root orientation (``meta["root_quat"]``, wxyz) for the ``label`` loss.
    """
    if minutes <= 0:
        return []
    rng = np.random.default_rng(seed)
    lim = emb.limits
    q0 = emb.nominal_dof()
    lo = np.where(np.isfinite(lim.lower), lim.lower, q0 - np.pi)
    hi = np.where(np.isfinite(lim.upper), lim.upper, q0 + np.pi)
    lo_s, hi_s = q0 + spread * (lo - q0), q0 + spread * (hi - q0)
    n_clips = max(1, round(minutes * 60 / clip_s))
    n = round(clip_s * fps)
    out = []
    t = np.arange(n) / fps
    for c in range(n_clips):
        keys_t = [0.0]
        while keys_t[-1] < clip_s:
            keys_t.append(keys_t[-1] + rng.uniform(*key_s))
        keys_q = rng.uniform(lo_s, hi_s, size=(len(keys_t), emb.dof))
        keys_q[0] = q0 + 0.3 * (keys_q[0] - q0)
        k = np.clip(np.searchsorted(keys_t, t, side="right") - 1, 0, len(keys_t) - 2)
        u = (t - np.asarray(keys_t)[k]) / (np.asarray(keys_t)[k + 1] - np.asarray(keys_t)[k])
        s = u * u * (3 - 2 * u)
        q = keys_q[k] + s[:, None] * (keys_q[k + 1] - keys_q[k])
        yaw = np.cumsum(rng.normal(0, 0.6, n) / fps) + rng.uniform(-np.pi, np.pi)
        tilt = np.radians(tilt_deg) * np.sin(2 * np.pi * t / rng.uniform(2, 6) + rng.uniform(0, 6))[:, None] \
            * rng.uniform(-1, 1, size=2)
        quat = _yaw_tilt_quat(yaw, tilt[:, 0], tilt[:, 1])
        pos = np.zeros((n, 3))
        pos[:, 2] = emb.spec.nominal.root_height
        kp = emb.keypoints(pos, quat, q)
        low = kp[..., 2].min(axis=1)
        kp[..., 2] -= low[:, None]
        pos[:, 2] -= low
        out.append(HumanMotion(kp, fps, name=f"{emb.name}_space_{c:03d}",
                               meta={"source": "robot_space", "robot": emb.name, "dof": q.astype(np.float32),
                                     "root_quat": quat.astype(np.float32), "root_pos": pos.astype(np.float32)}))
    return out


def _yaw_tilt_quat(yaw: np.ndarray, roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """[T] yaw, roll, pitch (rad) → [T, 4] wxyz of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return xyzw_to_wxyz(Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], -1)).as_quat())


def random_trunk(keypoints: np.ndarray, rng: np.random.Generator, fraction_range: tuple[float, float],
                 elevation_deg: float) -> Trunk:
    """A skeleton convention other than the clip's: the torso keypoint at a fraction ~ U(fraction_range) of the
    trunk axis, and the shoulder directions of the first frame [18, 3] (m) turned up or down together by an angle
    ~ U(−elevation_deg, elevation_deg) about the trunk's forward axis."""
    own = Trunk.from_keypoints(keypoints)
    e = np.radians(rng.uniform(-elevation_deg, elevation_deg))
    dirs = []
    for u, side in zip(own.shoulder_dirs, (1.0, -1.0), strict=True):  # +e raises the left one about +x, −e the right
        c, s = np.cos(side * e), np.sin(side * e)
        dirs.append([u[0], c * u[1] - s * u[2], s * u[1] + c * u[2]])
    return Trunk(float(rng.uniform(*fraction_range)), np.zeros(3), np.array(dirs))


DISTAL_LINKS: tuple[str, ...] = ("left_hand", "right_hand", "left_foot", "right_foot")
"""Links whose direction :func:`distal_rotations` varies: wrist → hand and ankle → foot."""


def distal_rotations(n: int, fps: float, rng: np.random.Generator, sigma_deg: float) -> list[Rotation]:
    """One time-varying rotation per :data:`DISTAL_LINKS` link, [4] × n frames (``scipy`` ``Rotation``).

    Rotation vector (world frame) r(t) = r₀ + r₁ sin(2π t / P + φ), r₀, r₁ ~ N(0, σ²) per axis, P ~ U(1, 4) s: a
    per-clip offset (where a skeleton puts its hand or toe joint) and a slow bend (a wrist flexing, a foot rolling),
    as real mocap has them. Generated hands follow the forearm (bend median 2°) and feet stay near 66° from the shin,
    where CMU/SFU clips have 11–35° wrist bends (up to 74°) and 85–95° at the ankle.
    """
    t = np.arange(n) / fps
    rots = []
    for _ in DISTAL_LINKS:
        r0, r1 = np.radians(rng.normal(0, sigma_deg, (2, 3)))
        phase = 2 * np.pi * t / rng.uniform(1, 4) + rng.uniform(0, 2 * np.pi)
        rots.append(Rotation.from_rotvec(r0 + np.sin(phase)[:, None] * r1))
    return rots


def augment_proportions(m: HumanMotion, rng: np.random.Generator, sigma: float,
                        direction_sigma_deg: float = 0.0, trunk_fraction_range: tuple[float, float] | None = None,
                        shoulder_elevation_deg: float = 0.0, distal_sigma_deg: float = 0.0) -> HumanMotion:
    """The same motion performed by a body of other proportions (training-time augmentation).

    Every link (π(j), j) is scaled by its own factor ``exp(σ·N(0,1))`` (clipped to ±35 %; left and right share a
    factor up to a small asymmetry), keypoints are rebuilt from the pelvis outward along the original link
    directions, and the pelvis trajectory is scaled by the legs' mean factor (longer legs, longer steps) and
    re-grounded. The robot targets of the result (eq. 4) have the same link directions as the original's, so the
    decoder learns to ignore human proportions, and a robot-space clip's joint labels stay exact.

    With ``direction_sigma_deg`` > 0 every link is also turned by one constant rotation per clip (random axis,
    angle ~ N(0, σ) degrees, in the pelvis heading frame of frame 0): keypoint semantics that differ between
    sources (marker placement, where a skeleton puts its chest or toe) then vary in training, and the targets
    follow the turned links (joint labels, which no longer hold, are dropped).

    With ``trunk_fraction_range`` the result is finally given a :func:`random_trunk` (:func:`conform_trunk`): the
    torso keypoint elsewhere on the trunk axis and the shoulders higher or lower on the trunk, as other skeletons
    have them. Robot targets conform the trunk to the robot's again, so they do not change and the decoder learns to
    ignore the convention; joint labels stay exact.

    With ``distal_sigma_deg`` > 0 the hand and foot links of a human clip (not of a robot-space clip, whose wrists
    and ankles already span their limits and whose labels must hold) are turned by :func:`distal_rotations`; the
    targets follow them.
    """
    a = m.keypoints.astype(np.float64)
    vec = link_vectors(a)
    if distal_sigma_deg > 0 and m.meta.get("source") != "robot_space":
        for name, rot in zip(DISTAL_LINKS, distal_rotations(len(a), m.fps, rng, distal_sigma_deg), strict=True):
            i = LINK_NAMES.index(name)
            vec[:, i] = rot.apply(vec[:, i])
    if direction_sigma_deg > 0:
        axes = rng.normal(size=(len(LINK_NAMES), 3))
        angles = np.radians(rng.normal(0, direction_sigma_deg, len(LINK_NAMES)))
        rots = Rotation.from_rotvec(axes / np.linalg.norm(axes, axis=1, keepdims=True) * angles[:, None])
        vec = np.stack([rots[i].apply(vec[:, i]) for i in range(len(LINK_NAMES))], axis=1)
    base = {}
    f = np.empty(len(LINK_NAMES))
    for i, name in enumerate(LINK_NAMES):
        key = name.replace("left_", "").replace("right_", "")
        if key not in base:
            base[key] = rng.normal() * sigma
        f[i] = np.exp(np.clip(base[key] + rng.normal() * sigma / 4, -0.3, 0.3))
    legs = [LINK_NAMES.index(n) for n in ("left_knee", "left_ankle", "right_knee", "right_ankle")]
    f_leg = float(f[legs].mean())
    out = np.empty_like(a)
    root = a[:, 0].copy()
    root[:, :2] = root[0, :2] + f_leg * (root[:, :2] - root[0, :2])
    root[:, 2] *= f_leg
    out[:, 0] = root
    for j in range(1, 18):
        out[:, j] = out[:, PARENTS[j]] + f[j - 1] * vec[:, j - 1]
    if trunk_fraction_range is not None:
        out = conform_trunk(out, random_trunk(out[0], rng, trunk_fraction_range, shoulder_elevation_deg))
    feet = [KEYPOINT_INDEX["left_foot"], KEYPOINT_INDEX["right_foot"]]
    out[..., 2] += np.median(a[:, feet, 2].min(-1)) - np.median(out[:, feet, 2].min(-1))
    meta = {**m.meta, "proportion_factors": f.round(4).tolist()}
    meta.pop("root_pos", None)  # the pelvis path is rescaled: a root position label no longer holds
    if direction_sigma_deg > 0 or (distal_sigma_deg > 0 and m.meta.get("source") != "robot_space"):
        # turned links: an IK-labelled human clip's labels no longer hold
        meta.pop("dof", None)
        meta.pop("root_quat", None)
    return HumanMotion(out.astype(np.float32), m.fps, contacts=m.contacts, name=f"{m.name}_prop", meta=meta)


def build_table(emb: Embodiment, motions: list[HumanMotion], fps: float, canonical_body: bool = False,
                targets: str = "conformed") -> FrameTable:
    """Features (of :func:`~br_sdk.nets.features.model_input`), frames, robot targets (of the ``targets``
    convention) and (robot-space clips of ``emb`` only) joint and root-orientation labels of ``motions`` (all at
    ``fps``)."""
    feats, Hs, Bs, ys, qs, Rs, ps, bounds, support = [], [], [], [], [], [], [], [], []
    start = 0
    for m in motions:
        if m.num_frames < 2:
            continue
        f, H, Bf = canonicalise(torch.as_tensor(model_input(m.keypoints, canonical_body)), fps)
        feats.append(f)
        Hs.append(H)
        Bs.append(Bf)
        ys.append(torch.as_tensor(emb.targets(m.keypoints, convention=targets, root=m.root)))
        support.append(torch.as_tensor(support_schedule(m, ys[-1].numpy())))
        if m.meta.get("robot") == emb.name and "dof" in m.meta:
            qs.append(torch.as_tensor(m.meta["dof"], dtype=torch.float32))
            Rs.append(quat_to_matrix(torch.as_tensor(m.meta["root_quat"], dtype=torch.float32)))
        else:
            qs.append(torch.full((m.num_frames, emb.dof), float("nan")))
            Rs.append(torch.full((m.num_frames, 3, 3), float("nan")))
        ps.append(torch.as_tensor(m.meta["root_pos"], dtype=torch.float32)
                  if m.meta.get("robot") == emb.name and "root_pos" in m.meta
                  else torch.full((m.num_frames, 3), float("nan")))
        bounds.append((start, start + m.num_frames))
        start += m.num_frames
    return FrameTable(torch.cat(feats), torch.cat(Hs), torch.cat(Bs), torch.cat(ys), torch.cat(qs), torch.cat(Rs),
                      torch.tensor(bounds, dtype=torch.long), torch.cat(support), torch.cat(ps))


def training_motions(emb: Embodiment, data, fps: float, resolve) -> list[HumanMotion]:
    """The job's training motions: generated + robot-space + user files (all at ``fps``); the human clips labelled
    by the IK oracle (``ik_labels``: the generated clips) or a teacher decoder (``teacher``: generated and user
    clips) when the job asks."""
    motions = generate_motions(data.generated_minutes, seed=data.generated_seed, fps=fps) \
        if data.generated_minutes > 0 else []
    if data.ik_labels:  # the generated clips only
        motions = [ik_labelled(m, emb, data.targets, post_stages=data.label_post_stages) for m in motions]
    motions += user_motions([resolve(p) for p in data.paths], fps)
    if data.teacher:  # generated and user clips
        teacher = load_decoder(data.teacher if ROBOT_NAME.match(data.teacher) else resolve(data.teacher), emb,
                               precision="float32", device="cpu", variant="full")
        motions = [teacher_labelled(m, teacher, data.targets, post_stages=data.label_post_stages) for m in motions]
    motions += robot_space_motions(emb, data.robot_space_minutes, data.generated_seed + 7, fps,
                                   spread=data.robot_space_spread, key_s=tuple(data.robot_space_key_s),
                                   tilt_deg=data.robot_space_tilt_deg)
    rng = np.random.default_rng(data.generated_seed + 11)
    return motions + [augment_proportions(m, rng, data.proportion_sigma, data.direction_sigma_deg,
                                          data.trunk_fraction_range, data.shoulder_elevation_deg,
                                          data.distal_sigma_deg)
                      for _ in range(data.proportion_copies) for m in motions]


def ik_labelled(m: HumanMotion, emb: Embodiment, targets: str = "conformed", post_stages: bool = False
                ) -> HumanMotion:
    """``m`` with the IK oracle's solution for ``emb`` (towards the ``targets`` convention) as joint,
    root-orientation and root-position labels (``meta["dof"]``, ``meta["root_quat"]``, ``meta["root_pos"]``,
    ``meta["robot"]``), as robot-space clips carry theirs.

    ``post_stages``: the solution goes through the post stages ``br_sdk.retarget`` runs by default (planted feet,
    then clearance) first, so the labels have planted soles and limbs apart and out of the floor: a decoder trained
    on them learns output those stages leave nearly as it is."""
    r = retarget_ik(m, emb, targets=targets).motion
    if post_stages:
        r = post_staged(r, m, emb, targets)
    meta = {**m.meta, "robot": emb.name, "dof": r.dof_pos, "root_quat": r.root_quat, "root_pos": r.root_pos}
    return HumanMotion(m.keypoints, m.fps, contacts=m.contacts, name=m.name, meta=meta, root=m.root)


def post_staged(r: RobotMotion, m: HumanMotion, emb: Embodiment, targets: str) -> RobotMotion:
    """``r`` (retargeted from ``m``) through the post stages ``br_sdk.retarget`` runs by default: planted feet,
    then clearance holding the planted legs."""
    r = plant_feet(r, m, emb, targets=targets)
    return clear(r, emb, hold=held_joints(r, emb))


def teacher_labelled(m: HumanMotion, teacher: Decoder, targets: str = "conformed", post_stages: bool = False
                     ) -> HumanMotion:
    """``m`` with a teacher decoder's output (float32, keyframe stage included, no clearance stage) as joint,
    root-orientation and root-position labels, as :func:`ik_labelled` gives the IK oracle's: distillation into a
    smaller model. ``post_stages``: as :func:`ik_labelled`'s."""
    r = teacher.decode(m, targets=targets, plant_feet=False)  # the teacher as the recipes were labelled
    if post_stages:
        r = post_staged(r, m, teacher.robot, targets)
    meta = {**m.meta, "robot": teacher.robot.name, "dof": r.dof_pos, "root_quat": r.root_quat, "root_pos": r.root_pos}
    return HumanMotion(m.keypoints, m.fps, contacts=m.contacts, name=m.name, meta=meta, root=m.root)


def heldout_motions(data, fps: float) -> list[HumanMotion]:
    return generate_motions(data.heldout_minutes, seed=data.heldout_seed, fps=fps) if data.heldout_minutes > 0 else []
