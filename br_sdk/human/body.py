"""A parametric human: segment lengths from height, joint angles → 18 keypoints through its own FK.

Frames: the pelvis frame has x forward, y left, z up; every segment is rigid, so link lengths are exactly
constant. Rest pose (all angles 0): standing upright, arms hanging, feet flat (sole at the ankle height below
the ankle).

Angles (degrees in :data:`JOINT_RANGES_DEG`; the FK takes radians):

- spine (pelvis → torso): ``Ry(flex) Rx(−lat) Rz(twist)`` — flex > 0 bends forward, lat > 0 to the left,
  twist > 0 turns the chest to the left;
- shoulder / hip: ``Ry(−flex) Rx(±abd) Rz(∓rot)`` (upper sign left) — flex > 0 moves the limb forward, abd > 0
  away from the midline, rot > 0 is internal rotation;
- elbow: ``Ry(−flex)`` (forearm forward), knee: ``Ry(flex)`` (shank backward), both 1 DoF;
- wrist: ``Ry(−flex) Rx(±dev)``; ankle: ``Ry(−dorsi) Rx(∓inv)`` — dorsi > 0 lifts the toes.

Segment proportions (fractions of standing height H) follow Winter, *Biomechanics and Motor Control of
Human Movement* (4th ed., Fig. 4.1), and Drillis & Contini (1966): thigh 0.245, shank 0.246, ankle height
0.039, upper arm 0.186, forearm 0.146; the remaining offsets put the hip joints at 0.53 H, the chest point at
≈ 0.72 H and the shoulder joint centres at ≈ 0.80 H.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from br_sdk.core.keypoints import KEYPOINT_INDEX

DOF_NAMES: tuple[str, ...] = (
    "spine_flex", "spine_lat", "spine_twist",
    "l_shoulder_flex", "l_shoulder_abd", "l_shoulder_rot", "l_elbow", "l_wrist_flex", "l_wrist_dev",
    "r_shoulder_flex", "r_shoulder_abd", "r_shoulder_rot", "r_elbow", "r_wrist_flex", "r_wrist_dev",
    "l_hip_flex", "l_hip_abd", "l_hip_rot", "l_knee", "l_ankle_dorsi", "l_ankle_inv",
    "r_hip_flex", "r_hip_abd", "r_hip_rot", "r_knee", "r_ankle_dorsi", "r_ankle_inv",
)
DOF_INDEX = {n: i for i, n in enumerate(DOF_NAMES)}

_LIMB_RANGES = {
    "shoulder_flex": (-50.0, 180.0), "shoulder_abd": (-20.0, 180.0), "shoulder_rot": (-90.0, 70.0),
    "elbow": (0.0, 150.0), "wrist_flex": (-70.0, 80.0), "wrist_dev": (-20.0, 30.0),
    "hip_flex": (-20.0, 120.0), "hip_abd": (-30.0, 45.0), "hip_rot": (-40.0, 45.0),
    "knee": (0.0, 150.0), "ankle_dorsi": (-50.0, 30.0), "ankle_inv": (-20.0, 30.0),
}
JOINT_RANGES_DEG: dict[str, tuple[float, float]] = {
    "spine_flex": (-30.0, 80.0), "spine_lat": (-35.0, 35.0), "spine_twist": (-45.0, 45.0),
    **{f"{s}_{k}": v for s in ("l", "r") for k, v in _LIMB_RANGES.items()},
}
"""Joint ranges in degrees (after the American Academy of Orthopaedic Surgeons' normal adult ranges of motion,
ankle dorsiflexion widened to 30° for weight-bearing squats). Shoulder rot and hip rot: internal > 0."""
JOINT_RANGES_DEG = {n: JOINT_RANGES_DEG[n] for n in DOF_NAMES}

ROOT_RANGES_DEG: dict[str, tuple[float, float]] = {"pitch": (-20.0, 60.0), "roll": (-20.0, 20.0)}
"""Pelvis pitch (> 0 tilts forward) and roll ranges; yaw is free."""

RANGE_LO = np.array([JOINT_RANGES_DEG[n][0] for n in DOF_NAMES])
RANGE_HI = np.array([JOINT_RANGES_DEG[n][1] for n in DOF_NAMES])

HEIGHT_RANGE_M = (1.45, 1.95)

_RATIOS = {
    "spine": 0.20, "shoulder_width": 0.098, "shoulder_up": 0.075, "upper_arm": 0.186, "forearm": 0.146,
    "hand": 0.05, "hip_width": 0.048, "hip_down": 0.0, "thigh": 0.245, "shank": 0.246,
    "ankle_height": 0.039, "foot_forward": 0.075, "heel_back": 0.03,
}


@dataclass(frozen=True)
class Body:
    """Segment dimensions in metres (see the module docstring for where each sits)."""

    height: float
    spine: float
    shoulder_width: float
    shoulder_up: float
    upper_arm: float
    forearm: float
    hand: float
    hip_width: float
    hip_down: float
    thigh: float
    shank: float
    ankle_height: float
    foot_forward: float
    heel_back: float

    @classmethod
    def from_height(cls, height: float) -> Body:
        """Average proportions for a standing height in metres."""
        return cls(height=height, **{k: v * height for k, v in _RATIOS.items()})

    @classmethod
    def sample(cls, rng: np.random.Generator, height: float | None = None) -> Body:
        """A random subject: height uniform in 1.45–1.95 m, each ratio × (1 + 0.03 N(0, 1)) clipped to ±8 %."""
        h = float(rng.uniform(*HEIGHT_RANGE_M)) if height is None else float(height)
        dims = {k: v * h * float(np.clip(1.0 + 0.03 * rng.standard_normal(), 0.92, 1.08)) for k, v in _RATIOS.items()}
        return cls(height=h, **dims)

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _rx(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(*a.shape, 3, 3)


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(*a.shape, 3, 3)


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*a.shape, 3, 3)


def root_rotation(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """[T] radians → [T, 3, 3] ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    return _rz(yaw) @ _ry(pitch) @ _rx(roll)


def _mv(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("tij,j->ti", r, v) if v.ndim == 1 else np.einsum("tij,tj->ti", r, v)


def forward_kinematics(body: Body, angles: np.ndarray, root_pos: np.ndarray,
                       root_rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints of the parametric human.

    Args:
        body: segment dimensions.
        angles: [T, 27] radians in :data:`DOF_NAMES` order.
        root_pos: [T, 3] pelvis position, metres.
        root_rot: [T, 3, 3] pelvis orientation.

    Returns:
        (keypoints [T, 18, 3] float64, heels [T, 2, 3]: the heel sole points (left, right), which with the foot
        keypoints bound the sole).
    """
    a = np.asarray(angles, dtype=np.float64)
    t = len(a)
    kp = np.zeros((t, 18, 3))
    heels = np.zeros((t, 2, 3))
    d = DOF_INDEX
    k = KEYPOINT_INDEX
    b = body
    kp[:, k["pelvis"]] = root_pos
    r_sp = root_rot @ _ry(a[:, d["spine_flex"]]) @ _rx(-a[:, d["spine_lat"]]) @ _rz(a[:, d["spine_twist"]])
    kp[:, k["torso"]] = root_pos + _mv(r_sp, np.array([0.0, 0.0, b.spine]))
    for side, sgn, p in (("left", 1.0, "l"), ("right", -1.0, "r")):
        # arm
        sh = kp[:, k["torso"]] + _mv(r_sp, np.array([0.0, sgn * b.shoulder_width, b.shoulder_up]))
        r_sh = r_sp @ _ry(-a[:, d[f"{p}_shoulder_flex"]]) @ _rx(sgn * a[:, d[f"{p}_shoulder_abd"]]) \
            @ _rz(-sgn * a[:, d[f"{p}_shoulder_rot"]])
        el = sh + _mv(r_sh, np.array([0.0, 0.0, -b.upper_arm]))
        r_el = r_sh @ _ry(-a[:, d[f"{p}_elbow"]])
        wr = el + _mv(r_el, np.array([0.0, 0.0, -b.forearm]))
        r_wr = r_el @ _ry(-a[:, d[f"{p}_wrist_flex"]]) @ _rx(sgn * a[:, d[f"{p}_wrist_dev"]])
        hd = wr + _mv(r_wr, np.array([0.0, 0.0, -b.hand]))
        kp[:, k[f"{side}_shoulder"]], kp[:, k[f"{side}_elbow"]] = sh, el
        kp[:, k[f"{side}_wrist"]], kp[:, k[f"{side}_hand"]] = wr, hd
        # leg
        hip = root_pos + _mv(root_rot, np.array([0.0, sgn * b.hip_width, -b.hip_down]))
        r_hip = root_rot @ _ry(-a[:, d[f"{p}_hip_flex"]]) @ _rx(sgn * a[:, d[f"{p}_hip_abd"]]) \
            @ _rz(-sgn * a[:, d[f"{p}_hip_rot"]])
        kn = hip + _mv(r_hip, np.array([0.0, 0.0, -b.thigh]))
        r_kn = r_hip @ _ry(a[:, d[f"{p}_knee"]])
        an = kn + _mv(r_kn, np.array([0.0, 0.0, -b.shank]))
        r_an = r_kn @ _ry(-a[:, d[f"{p}_ankle_dorsi"]]) @ _rx(-sgn * a[:, d[f"{p}_ankle_inv"]])
        ft = an + _mv(r_an, np.array([b.foot_forward, 0.0, -b.ankle_height]))
        heels[:, 0 if side == "left" else 1] = an + _mv(r_an, np.array([-b.heel_back, 0.0, -b.ankle_height]))
        kp[:, k[f"{side}_hip"]], kp[:, k[f"{side}_knee"]] = hip, kn
        kp[:, k[f"{side}_ankle"]], kp[:, k[f"{side}_foot"]] = an, ft
    return kp, heels


def arm_ik(body: Body, target: np.ndarray, side: str, *, pole: np.ndarray | None = None) -> dict[str, float]:
    """Shoulder and elbow angles (degrees) that put the wrist at ``target``.

    Args:
        body: dimensions.
        target: [3] wrist position relative to the shoulder joint, in the chest frame (x forward, y left, z up).
        side: ``"left"`` or ``"right"``.
        pole: [3] direction the elbow should point to (chest frame); default down, back and outward.

    Returns:
        ``{"<p>_shoulder_flex", "<p>_shoulder_abd", "<p>_shoulder_rot", "<p>_elbow"}`` in degrees (not clipped to
        the ranges). Targets out of reach are pulled onto the reachable shell.
    """
    sgn = 1.0 if side == "left" else -1.0
    p = side[0]
    a, b = body.upper_arm, body.forearm
    d = np.asarray(target, dtype=np.float64)
    r = float(np.clip(np.linalg.norm(d), abs(a - b) + 1e-3, a + b - 1e-4))
    dh = d / max(np.linalg.norm(d), 1e-9)
    cos_e = (r * r - a * a - b * b) / (2 * a * b)
    e = float(np.arccos(np.clip(cos_e, -1.0, 1.0)))
    cos_al = (a * a + r * r - b * b) / (2 * a * r)
    al = float(np.arccos(np.clip(cos_al, -1.0, 1.0)))
    pole = np.array([-0.3, 0.5 * sgn, -1.0]) if pole is None else np.asarray(pole, dtype=np.float64)
    n = pole - dh * (pole @ dh)
    if np.linalg.norm(n) < 1e-6:
        n = np.array([1.0, 0.0, 0.0]) - dh * dh[0]
    n /= np.linalg.norm(n)
    u = np.cos(al) * dh + np.sin(al) * n  # upper arm direction
    f = (dh * r - a * u) / b  # forearm direction
    x_axis = f - np.cos(e) * u  # forearm = cos(e) u + sin(e) x
    if np.linalg.norm(x_axis) < 1e-6:
        x_axis = -n - u * (-n @ u)
    x_axis /= np.linalg.norm(x_axis)
    z_axis = -u
    y_axis = np.cross(z_axis, x_axis)
    rot = np.stack([x_axis, y_axis, z_axis], axis=1)
    beta = float(np.arcsin(np.clip(-rot[1, 2], -1.0, 1.0)))
    alpha = float(np.arctan2(rot[0, 2], rot[2, 2]))
    gamma = float(np.arctan2(rot[1, 0], rot[1, 1]))
    return {f"{p}_shoulder_flex": np.degrees(-alpha), f"{p}_shoulder_abd": np.degrees(sgn * beta),
            f"{p}_shoulder_rot": np.degrees(-sgn * gamma), f"{p}_elbow": np.degrees(e)}
