"""Synthetic human motion: a library of parametric motions played on random subjects (no data files needed).

Each clip samples a subject (:class:`~br_sdk.human.body.Body`, 1.45–1.95 m), builds joint-angle trajectories for
one motion kind (:data:`MOTION_KINDS`), runs the body's FK and then grounds it:

- vertical: every frame, the pelvis height is set so that the lowest sole point (foot keypoint or heel point of
  either foot) is exactly on z = 0, plus the ballistic height during the flight phase of jumps — feet never go
  below the ground;
- horizontal: the lowest sole point of the support foot (the lower foot) is held still from frame to frame, so
  stepping moves the body and support feet do not slide (the root moves ballistically during flights).

Contacts: a foot is in contact when its lowest sole point is below 2 cm and moves slower than 0.2 m/s
horizontally (runs shorter than 0.1 s dropped).

Walks (``walk``, ``walk_turn``) are planned instead of grounded: footsteps first, then the pelvis, then the legs
by inverse kinematics (:func:`_walk`), so that support feet are fixed, double support lasts a human share of the
gait cycle and the body's CoM moves forward at a steady speed while it sways towards the stance foot; their root
and contacts are the plan's, and their leg angles get no noise.

All angles stay inside :data:`~br_sdk.human.body.JOINT_RANGES_DEG` (a smooth saturation keeps trajectories C¹ at
the limits; a walk's leg angles are inside by construction and clamped where a swing foot's ankle would leave its
range). Everything is deterministic in the seed.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.linalg import solve_banded
from scipy.optimize import linprog
from scipy.sparse import diags, vstack

from br_sdk.core.geometry import GRAVITY
from br_sdk.core.keypoints import FOOT_KEYPOINTS, KEYPOINT_INDEX, PARENTS
from br_sdk.core.motion_types import HumanMotion
from br_sdk.human.body import (
    DOF_INDEX,
    DOF_NAMES,
    RANGE_HI,
    RANGE_LO,
    ROOT_RANGES_DEG,
    Body,
    arm_ik,
    forward_kinematics,
    root_rotation,
)
from br_sdk.human.contacts import clean_runs

_LEG_DOFS = [i for i, n in enumerate(DOF_NAMES) if any(k in n for k in ("hip", "knee", "ankle"))]
CONTACT_HEIGHT = 0.02
CONTACT_SPEED = 0.2


# --- trajectory helpers --------------------------------------------------------------------------------------

def soft_clip(x: np.ndarray, lo: np.ndarray | float, hi: np.ndarray | float, margin: float = 0.1) -> np.ndarray:
    """Identity in the middle of [lo, hi], smooth (C¹, tanh) saturation within ``margin × (hi − lo)`` of each end;
    the result is always strictly inside [lo, hi]."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    m = margin * (hi - lo)
    top, bot = hi - m, lo + m
    y = np.where(x > top, top + m * np.tanh((x - top) / m), x)
    return np.where(y < bot, bot - m * np.tanh((bot - y) / m), y)


def smoothstep(u: np.ndarray) -> np.ndarray:
    """Quintic 6u⁵ − 15u⁴ + 10u³ on [0, 1] (zero velocity and acceleration at both ends)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (u * (6 * u - 15) + 10)


def keyframes(t: np.ndarray, times: list[float], values: list[np.ndarray]) -> np.ndarray:
    """Piecewise smoothstep interpolation between key poses (held before the first / after the last key).

    Args:
        t: [T] seconds; times: K increasing key times; values: K arrays of the same shape S.

    Returns:
        [T, *S].
    """
    vals = np.stack([np.asarray(v, dtype=np.float64) for v in values])
    out = np.empty((len(t), *vals.shape[1:]))
    idx = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
    for i in range(len(t)):
        k = idx[i]
        if k >= len(times) - 1:
            out[i] = vals[-1]
        else:
            w = smoothstep(np.array((t[i] - times[k]) / (times[k + 1] - times[k])))
            out[i] = vals[k] + w * (vals[k + 1] - vals[k])
    return out


def smooth_noise(rng: np.random.Generator, t: np.ndarray, n: int, amplitude: float,
                 freq: tuple[float, float] = (0.1, 0.6)) -> np.ndarray:
    """[T, n] smooth random signal: a sum of 3 sinusoids per channel, random phases and frequencies in ``freq``
    Hz, RMS about ``amplitude``."""
    f = rng.uniform(*freq, size=(3, n))
    ph = rng.uniform(0, 2 * np.pi, size=(3, n))
    return amplitude * np.sqrt(2 / 3) * np.sin(2 * np.pi * f[None] * t[:, None, None] + ph[None]).sum(axis=1)


def _pose(**kw: float) -> np.ndarray:
    v = np.zeros(len(DOF_NAMES))
    for name, val in kw.items():
        if name.startswith("both_"):
            v[DOF_INDEX["l_" + name[5:]]] = val
            v[DOF_INDEX["r_" + name[5:]]] = val
        else:
            v[DOF_INDEX[name]] = val
    return v


def _neutral(rng: np.random.Generator) -> np.ndarray:
    """Relaxed standing: arm details vary from call to call, the legs do not (so feet stay put)."""
    return _pose(both_shoulder_abd=rng.uniform(4, 12), both_elbow=rng.uniform(5, 20), both_knee=3.0,
                 both_shoulder_rot=rng.uniform(0, 15), both_hip_abd=2.0)


def _flat_ankles(angles: np.ndarray, pitch_deg: np.ndarray, weight: float = 1.0) -> np.ndarray:
    """Add the dorsiflexion that keeps each foot flat: dorsi += weight · (pitch − hip_flex + knee)."""
    out = angles.copy()
    for p in ("l", "r"):
        flat = pitch_deg - angles[:, DOF_INDEX[f"{p}_hip_flex"]] + angles[:, DOF_INDEX[f"{p}_knee"]]
        out[:, DOF_INDEX[f"{p}_ankle_dorsi"]] += weight * flat
    return out


class _Clip:
    """Trajectories of one clip before grounding (degrees)."""

    def __init__(self, t: np.ndarray) -> None:
        n = len(t)
        self.t = t
        self.angles = np.zeros((n, len(DOF_NAMES)))
        self.yaw = np.zeros(n)
        self.pitch = np.zeros(n)
        self.roll = np.zeros(n)
        self.flight = np.zeros(n, dtype=bool)
        self.flight_z = np.zeros(n)
        self.flight_v = np.zeros((n, 2))  # horizontal velocity in flight, m/s, world
        self.root: np.ndarray | None = None  # [T, 3] m: a planned root (then no grounding, legs exact)
        self.contacts: np.ndarray | None = None  # [T, 2] bool: the plan's contacts, with ``root``


def _reach_pose(body: Body, rng: np.random.Generator, side: str, target_chest: np.ndarray) -> dict[str, float]:
    return arm_ik(body, target_chest, side, pole=np.array([-0.4, 0.6 * (1 if side == "left" else -1), -1.0]))


# --- the motion library -------------------------------------------------------------------------------------

def _leg_ik(body: Body, side: str, hip: np.ndarray, r_root: np.ndarray, ankle: np.ndarray,
            r_foot: np.ndarray) -> np.ndarray:
    """Leg angles that put the ankle at ``ankle`` with the foot frame ``r_foot`` (the inverse of the body's FK).

    The knee follows from the hip–ankle distance (clamped to the leg's length); the knee's axis is the one
    perpendicular to the hip→ankle line and to the foot's forward axis (a 2-DoF ankle cannot turn the foot about
    the shank, so the hip's rotation carries the foot's heading); the ankle takes the remaining pitch and roll.

    Args:
        body: dimensions; side: ``"left"`` or ``"right"``.
        hip: [T, 3] hip joint, metres; r_root: [T, 3, 3] pelvis orientation.
        ankle: [T, 3] ankle target, metres; r_foot: [T, 3, 3] foot orientation (x forward along the sole, z up
            from it).

    Returns:
        [T, 6] degrees: hip_flex, hip_abd, hip_rot, knee, ankle_dorsi, ankle_inv.
    """
    sgn = 1.0 if side == "left" else -1.0
    a, b = body.thigh, body.shank
    rt = np.swapaxes(r_root, 1, 2)
    d = np.einsum("tij,tj->ti", rt, ankle - hip)
    f = rt @ r_foot
    r = np.clip(np.linalg.norm(d, axis=1), abs(a - b) + 1e-6, a + b - 1e-9)
    d_hat = d / np.linalg.norm(d, axis=1, keepdims=True)
    knee = np.arccos(np.clip((r * r - a * a - b * b) / (2 * a * b), -1.0, 1.0))
    v = np.stack([-b * np.sin(knee), np.zeros_like(knee), -a - b * np.cos(knee)], axis=1) / r[:, None]
    y_h = np.cross(f[:, :, 0], d_hat)
    y_h /= np.linalg.norm(y_h, axis=1, keepdims=True)
    w = np.cross(y_h, d_hat)
    w_h = np.stack([v[:, 2], np.zeros_like(knee), -v[:, 0]], axis=1)
    world = np.stack([d_hat, y_h, w], axis=2)
    local = np.stack([v, np.broadcast_to([0.0, 1.0, 0.0], v.shape), w_h], axis=2)
    r_hip = world @ np.swapaxes(local, 1, 2)  # Ry(-flex) Rx(sgn abd) Rz(-sgn rot)
    beta = np.arcsin(np.clip(-r_hip[:, 1, 2], -1.0, 1.0))
    alpha = np.arctan2(r_hip[:, 0, 2], r_hip[:, 2, 2])
    gamma = np.arctan2(r_hip[:, 1, 0], r_hip[:, 1, 1])
    c, s = np.cos(knee), np.sin(knee)
    z, o = np.zeros_like(knee), np.ones_like(knee)
    r_knee = r_hip @ np.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(-1, 3, 3)
    m = np.swapaxes(r_knee, 1, 2) @ f  # Ry(-dorsi) Rx(-sgn inv)
    dorsi = -np.arctan2(-m[:, 2, 0], m[:, 0, 0])
    inv = -sgn * np.arctan2(-m[:, 1, 2], m[:, 1, 1])
    return np.degrees(np.stack([-alpha, sgn * beta, -sgn * gamma, knee, dorsi, inv], axis=1))


def _foot_rot(yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """[T] radians (pitch > 0 lifts the toes) → [T, 3, 3] foot orientation ``Rz(yaw) Ry(-pitch)``."""
    return root_rotation(yaw, -pitch, np.zeros_like(yaw))


def _lipm_lateral(zmp: np.ndarray, fps: float, height: float) -> np.ndarray:
    """The lateral CoM path of a linear inverted pendulum over a ZMP path: y − ÿ / ω² = zmp, ω² = g / height,
    at rest at both ends (a boundary-value solve, so the body shifts its weight ahead of each step).

    Args:
        zmp: [T] metres; fps: frames per second; height: pendulum height, metres.

    Returns:
        [T] metres.
    """
    n = len(zmp)
    if n < 3:
        return zmp.astype(np.float64).copy()
    k = fps * fps * height / GRAVITY  # 1 / (ω² dt²)
    ab = np.zeros((3, n))
    ab[0, 1:] = -k
    ab[1, :] = 1 + 2 * k
    ab[2, :-1] = -k
    ab[1, 0] = ab[1, -1] = 1 + k  # zero slope at the ends
    return solve_banded((1, 1), ab, zmp)


def _highest_below(ceiling: np.ndarray, fps: float, acc: float) -> np.ndarray:
    """The highest path under a ceiling with a bounded acceleration: maximise Σ z subject to z ≤ ceiling and
    |z̈| ≤ acc (second differences), a linear programme.

    Args:
        ceiling: [T] metres; fps: frames per second; acc: m/s².

    Returns:
        [T] metres (the ceiling's minimum everywhere where the programme fails).
    """
    n = len(ceiling)
    if n < 3:
        return np.full(n, ceiling.min())
    d2 = diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(n - 2, n))
    bound = np.full(n - 2, acc / fps ** 2)
    res = linprog(-np.ones(n), A_ub=vstack([d2, -d2]), b_ub=np.concatenate([bound, bound]),
                  bounds=list(zip(np.full(n, ceiling.min() - 1.0), ceiling, strict=True)), method="highs")
    return res.x if res.status == 0 else np.full(n, ceiling.min())


def _walk(c: _Clip, rng: np.random.Generator, body: Body, turning: bool) -> None:
    """A walk (:func:`_walk_plan`); a clip shorter than :data:`WALK_MIN_S` is the middle of a walk that long (in
    stride from its first frame to its last)."""
    n = len(c.t)
    fps = _fps(c.t)
    n_long = round(WALK_MIN_S * fps) + 1
    if n >= n_long:
        _walk_plan(c, rng, body, turning)
        return
    long = _Clip(np.arange(n_long) / fps)
    _walk_plan(long, rng, body, turning)
    w = slice((n_long - n) // 2, (n_long - n) // 2 + n)
    c.angles, c.yaw, c.pitch, c.roll = long.angles[w], long.yaw[w], long.pitch[w], long.roll[w]
    assert long.root is not None and long.contacts is not None
    c.root, c.contacts = long.root[w], long.contacts[w]


WALK_MIN_S = 4.0
"""Shortest walk planned from standing to standing (seconds); a shorter clip is a window of one."""


def _walk_plan(c: _Clip, rng: np.random.Generator, body: Body, turning: bool) -> None:
    """A walk planned step by step, so that it holds by construction what a human walk shows.

    1. **Timing.** Steps every ``1 / cadence`` s (1.7–2 steps/s); each foot's stance lasts 58–62 % of the gait
       cycle, so the two double-support phases take 16–24 % of it. The clip starts and ends standing, with a
       starting step and a closing step that puts the feet side by side.
    2. **Path.** The body progresses along a path at a constant speed (step length 0.25–0.31 × height), eased
       in over the first steps and out over the last; ``turning`` bends the path (a smooth random turn rate),
       straight otherwise.
    3. **Footprints.** Each step lands where the pelvis will be at the middle of its stance, a little to its side
       (the path's normal), heading along the path. A stance foot rolls over its heel (heel strike, toes up), lies
       flat, then rolls over its toes (heel off, toe-off): each rocker turns about the sole point on the floor,
       so that point does not move. A swing foot goes from the toe-off pose to the next heel strike (quintic
       progression, lifted clear of the floor).
    4. **Pelvis.** The body's CoM (:func:`segment_com`) follows the path, sideways a linear inverted pendulum
       over a ZMP that rests under the stance foot and crosses to the other in each double support (sway towards
       the stance foot at half the step frequency); the pelvis is placed where it puts the CoM there, taking up
       the ripple the swinging legs and arms add (a few fixed-point rounds). Up and down: the highest path under
       what the legs reach (knee bent 4° at least) with a bounded vertical acceleration (:func:`_highest_below`),
       so it is lowest around heel strike and highest at mid-stance; yaw, roll and pitch: a few degrees each.
    5. **Legs** by :func:`_leg_ik` (a swing foot out of reach is drawn towards the hip); arms swing against the
       legs. The clip's ``root`` and ``contacts`` (stance phases, heel strike to toe-off) are the plan's: no
       grounding after the fact.

    The steps, in order: :func:`_walk_params` (every random draw), :func:`_walk_path`, :func:`_walk_prints`,
    :func:`_stance_feet`, :func:`_swing_feet`, :func:`_walk_pelvis` and :func:`_walk_fixed_point` (pelvis height
    and place with the legs, :func:`_walk_angles`).
    """
    p = _walk_params(c.t, rng, body, turning)
    path = _walk_path(c.t, p)
    prints = _walk_prints(p, path)
    ankles, feet_rot, contacts = _stance_feet(c.t, p, body, prints)
    swing_w = _swing_feet(c.t, p, body, prints, ankles, feet_rot)
    pelvis = _walk_pelvis(c.t, p, path, body)
    c.yaw, c.pitch, c.roll = pelvis.yaw, pelvis.pitch, pelvis.roll
    c.root = _walk_fixed_point(c, p, body, pelvis, ankles, feet_rot, swing_w)
    c.contacts = contacts


@dataclass(frozen=True, eq=False)
class _WalkParams:
    """The drawn parameters of one walk (:func:`_walk_params`): metres, seconds, radians unless noted."""

    fps: float  # frames per second of the clip
    dur: float  # the clip's last time, s
    ts: float  # step period (1 / cadence), s
    beta: float  # stance, fraction of the gait cycle (two steps)
    step_len: float  # m
    speed: float  # along the path in stride, m/s
    width: float  # each ankle's offset from the path, m
    p_hs: float  # foot pitch at heel strike (toes up), rad
    p_to: float  # foot pitch at toe-off (toes down), rad
    t_heel: float  # heel strike → foot flat, s
    t_toe: float  # heel off → toe-off, s
    lift: float  # swing ankle lift above the straight line, m
    sag: float  # the pelvis below the legs' reach, m
    vertical_acc: float  # the pelvis' largest vertical acceleration, m/s²
    back: float  # a print behind the pelvis at mid-stance, m
    zmp_in: float  # the ZMP's lateral place on the stance foot, fraction of its offset
    yaw_amp: float  # pelvis yaw amplitude, rad
    roll_amp: float  # pelvis roll amplitude, rad
    tilt: float  # pelvis anterior tilt, degrees
    arm: np.ndarray  # [2] shoulder swing amplitude (left, right), degrees
    base: np.ndarray  # [27] the standing pose under the walk (DOF_NAMES), degrees
    spine_flex: float  # degrees
    side1: float  # +1: the left foot steps first, −1: the right
    t_s: float  # standing until then, s
    n_steps: int  # steps before the closing one
    rate: np.ndarray  # [T] turn rate, degrees/s (zeros when straight)


def _walk_params(t: np.ndarray, rng: np.random.Generator, body: Body, turning: bool) -> _WalkParams:
    """Step 1 of :func:`_walk_plan`: every random draw of a walk, all here, first and always in this order (the
    same seed gives the same walk).

    Args:
        t: [T] the clip's times, seconds; rng: the clip's generator; body: the subject; turning: draw a turn rate.

    Returns:
        The parameters and the step timing they give.
    """
    n = len(t)
    dur = float(t[-1]) if n > 1 else 1.0
    h = body.height
    cadence = rng.uniform(1.7, 2.0)  # steps per second
    ts = 1.0 / cadence
    beta = rng.uniform(0.58, 0.62)
    step_len = rng.uniform(0.25, 0.31) * h
    width = body.hip_width * rng.uniform(0.55, 0.85)
    p_hs = np.radians(rng.uniform(10.0, 13.0))
    p_to = np.radians(rng.uniform(22.0, 32.0))
    t_heel = rng.uniform(0.08, 0.12) * 2 * ts
    t_toe = rng.uniform(0.18, 0.24) * 2 * ts
    lift = rng.uniform(0.035, 0.05) * h
    sag = rng.uniform(0.003, 0.006) * h / 1.75
    vertical_acc = rng.uniform(0.25, 0.35) * GRAVITY
    back = rng.uniform(0.05, 0.10) * step_len
    zmp_in = rng.uniform(0.75, 0.95)
    yaw_amp = np.radians(rng.uniform(2.0, 5.0))
    roll_amp = np.radians(rng.uniform(1.5, 3.5))
    tilt = rng.uniform(3.0, 7.0)
    arm = rng.uniform(12, 25, size=2)
    base = _neutral(rng)
    spine_flex = rng.uniform(2, 6) - tilt
    side1 = 1.0 if rng.random() < 0.5 else -1.0
    t_s = min(rng.uniform(0.4, 0.9), 0.1 * dur)
    tail = min(rng.uniform(0.5, 1.0), 0.1 * dur)
    rate = smooth_noise(rng, t, 1, rng.uniform(25, 45), freq=(0.05, 0.2))[:, 0] if turning else np.zeros(n)
    return _WalkParams(
        fps=_fps(t), dur=dur, ts=ts, beta=beta, step_len=step_len, speed=step_len / ts, width=width, p_hs=p_hs,
        p_to=p_to, t_heel=t_heel, t_toe=t_toe, lift=lift, sag=sag, vertical_acc=vertical_acc, back=back,
        zmp_in=zmp_in, yaw_amp=yaw_amp, roll_amp=roll_amp, tilt=tilt, arm=arm, base=base, spine_flex=spine_flex,
        side1=side1, t_s=t_s, n_steps=max(0, int((dur - tail - t_s) / ts) - 1), rate=rate)


@dataclass(frozen=True, eq=False)
class _WalkPath:
    """A walk's steps and the path its body follows, on a fine time grid (:func:`_walk_path`).

    N is the number of steps with the closing one (0: standing only); the step-time arrays have max(N, 1) entries.
    """

    n_total: int  # N
    sides: np.ndarray  # [N] +1 where step k is the left foot's, −1 the right's
    hs: np.ndarray  # heel strikes, s (t_s alone when standing only)
    lo: np.ndarray  # their lift-offs, s
    mid: np.ndarray  # their mid-stances, s
    g: np.ndarray  # [G] the grid, s
    env_g: np.ndarray  # [G] the speed envelope: 0 standing, 1 in stride
    psi_g: np.ndarray  # [G] heading, rad
    xy_g: np.ndarray  # [G, 2] path point, m

    def at(self, x: np.ndarray | float, col: np.ndarray) -> np.ndarray:
        """A grid column ``col`` [G] at times x (seconds; linear interpolation), shaped like x."""
        return np.interp(x, self.g, col)

    def point(self, x: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Path point [..., 2] (metres) and heading [...] (radians) at times x (seconds)."""
        return np.stack([self.at(x, self.xy_g[:, 0]), self.at(x, self.xy_g[:, 1])], axis=-1), self.at(x, self.psi_g)


def _normal(psi: np.ndarray | float) -> np.ndarray:
    """The path's left normal [..., 2] for headings psi [...] (radians)."""
    return np.stack([-np.sin(psi), np.cos(psi)], axis=-1)


def _walk_path(t: np.ndarray, p: _WalkParams) -> _WalkPath:
    """Steps 1–2 of :func:`_walk_plan`: the step times, the speed profile (eased in after ``t_s`` and out towards
    the last mid-stance) and the path it integrates to, heading turned by ``p.rate``.

    Args:
        t: [T] the clip's times, seconds; p: the walk's parameters.

    Returns:
        The steps and the path on a 500 Hz grid from 0 to the clip's end.
    """
    n_total = p.n_steps + 1 if p.n_steps else 0  # with the closing step (none: standing only)
    hs = p.t_s + p.ts * np.arange(1, n_total + 1) if n_total else np.array([p.t_s])  # heel strikes, steps 1 … N
    lo = hs - 2 * p.ts * (1 - p.beta)
    mid = hs + p.beta * p.ts
    t_stop = mid[p.n_steps - 1] if p.n_steps else p.t_s
    ramp = min(2 * p.ts, 0.5 * (t_stop - p.t_s)) if p.n_steps else 1.0
    g = np.linspace(0.0, p.dur, max(2, int(p.dur * 500) + 1))
    env_g = smoothstep((g - p.t_s) / ramp) * smoothstep((t_stop - g) / ramp) if p.n_steps else np.zeros(len(g))
    psi_g = np.cumsum(np.interp(g, t, p.rate) * env_g) * (g[1] - g[0]) * np.pi / 180
    vel = p.speed * env_g[:, None] * np.stack([np.cos(psi_g), np.sin(psi_g)], axis=1)
    xy_g = np.concatenate([[[0.0, 0.0]], np.cumsum(0.5 * (vel[1:] + vel[:-1]) * (g[1] - g[0]), axis=0)])
    return _WalkPath(n_total=n_total, sides=p.side1 * (-1.0) ** np.arange(n_total), hs=hs, lo=lo, mid=mid, g=g,
                     env_g=env_g, psi_g=psi_g, xy_g=xy_g)


class _Print(NamedTuple):
    """One footprint: where the ankle is while the foot lies flat, and when the foot is on the floor."""

    xy: np.ndarray  # [2] ankle, m
    yaw: float  # heading, rad
    start: float  # heel strike, s (−inf: on the floor from the start)
    end: float  # toe-off, s (inf: on the floor to the end)


def _walk_prints(p: _WalkParams, path: _WalkPath) -> dict[float, list[_Print]]:
    """Step 3 of :func:`_walk_plan`, the footprints: each step lands where the pelvis will be at the middle of its
    stance (a little behind it), ``p.width`` to its side, heading along the path; both feet start side by side.

    Returns:
        Per side (+1 left, −1 right) its prints in time order.
    """
    prints: dict[float, list[_Print]] = {}
    xy0, psi0 = path.point(0.0)
    for sd in (1.0, -1.0):
        prints[sd] = [_Print(xy0 + sd * p.width * _normal(psi0), float(psi0), -np.inf, np.inf)]
    for k in range(path.n_total):
        sd = path.sides[k]
        m_k = path.mid[min(k, p.n_steps - 1)]
        xy_k, psi_k = path.point(m_k)
        xy_k = xy_k - p.back * path.at(m_k, path.env_g) * np.array([np.cos(psi_k), np.sin(psi_k)])
        prints[sd][-1] = prints[sd][-1]._replace(end=path.lo[k])
        prints[sd].append(_Print(xy_k + sd * p.width * _normal(psi_k), float(psi_k), path.hs[k], np.inf))
    return prints


def _heel_toe(xy: np.ndarray, yaw: float, body: Body) -> tuple[np.ndarray, np.ndarray]:
    """The heel and toe points [3] (metres, on the floor) of a flat foot whose ankle is over xy [2] m, heading
    yaw (radians)."""
    fwd = np.array([np.cos(yaw), np.sin(yaw)])
    heel = np.append(xy - body.heel_back * fwd, 0.0)
    return heel, heel + np.append((body.heel_back + body.foot_forward) * fwd, 0.0)


def _sole_offsets(body: Body) -> tuple[np.ndarray, np.ndarray]:
    """The ankle [3] from the heel point and from the toe point, in the foot frame, metres."""
    return (np.array([body.heel_back, 0.0, body.ankle_height]),
            np.array([-body.foot_forward, 0.0, body.ankle_height]))


def _stance_feet(t: np.ndarray, p: _WalkParams, body: Body,
                 prints: dict[float, list[_Print]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 3 of :func:`_walk_plan`, the stance feet: each rolls over its heel (heel strike, toes up), lies flat,
    then rolls over its toes (toe-off), each rocker turning about the sole point on the floor (which stays put).

    Args:
        t: [T] seconds; p: the parameters; body: the subject; prints: :func:`_walk_prints`.

    Returns:
        ankles [2, T, 3] m and foot orientations [2, T, 3, 3] (left, right; set in stance, zero in swing) and the
        contacts [T, 2] bool (stance: heel strike to toe-off).
    """
    n = len(t)
    sole_back, sole_front = _sole_offsets(body)
    ankles, feet_rot, contacts = np.zeros((2, n, 3)), np.zeros((2, n, 3, 3)), np.zeros((n, 2), dtype=bool)
    for f, sd in enumerate((1.0, -1.0)):
        pr = prints[sd]
        for j, (xy, yaw, start, end) in enumerate(pr):
            m = (t >= start) & (t < end) if np.isfinite(end) else t >= start
            contacts[m, f] = True
            tm = t[m]
            prev = pr[j - 1].xy if j > 0 else xy
            nxt = pr[j + 1].xy if j + 1 < len(pr) else xy
            scale_hs = min(1.0, float(np.linalg.norm(xy - prev)) / p.step_len)
            scale_to = min(1.0, float(np.linalg.norm(nxt - xy)) / p.step_len)
            pitch = np.zeros(len(tm))
            if np.isfinite(start):  # heel rocker
                u = (tm - start) / p.t_heel
                pitch += scale_hs * p.p_hs * (1 - _s3(u)) * (u < 1)
            if np.isfinite(end):  # toe rocker
                u = (tm - (end - p.t_toe)) / p.t_toe
                pitch -= scale_to * p.p_to * _s3(u) * (u > 0)
            rot = _foot_rot(np.full(len(tm), yaw), pitch)
            heel, toe = _heel_toe(xy, yaw, body)
            an = np.where((pitch > 0)[:, None], heel + np.einsum("tij,j->ti", rot, sole_back),
                          toe + np.einsum("tij,j->ti", rot, sole_front))
            ankles[f, m], feet_rot[f, m] = an, rot
    return ankles, feet_rot, contacts


def _swing_ends(a: _Print, b: _Print, p: _WalkParams,
                body: Body) -> tuple[tuple[np.ndarray, float, float], tuple[np.ndarray, float, float]]:
    """The poses a swing from print a to print b leaves (a's toe-off) and takes (b's heel strike): each the ankle
    [3] m, the foot's yaw and pitch (radians), as the stance rockers have them there."""
    sole_back, sole_front = _sole_offsets(body)
    scale = min(1.0, float(np.linalg.norm(b.xy - a.xy)) / p.step_len)
    _, toe = _heel_toe(a.xy, a.yaw, body)
    pch_a = -p.p_to * scale
    rot_a = _foot_rot(np.array([a.yaw]), np.array([pch_a]))[0]
    heel, _ = _heel_toe(b.xy, b.yaw, body)
    pch_b = p.p_hs * scale
    rot_b = _foot_rot(np.array([b.yaw]), np.array([pch_b]))[0]
    return (toe + rot_a @ sole_front, a.yaw, pch_a), (heel + rot_b @ sole_back, b.yaw, pch_b)


def _swing_feet(t: np.ndarray, p: _WalkParams, body: Body, prints: dict[float, list[_Print]],
                ankles: np.ndarray, feet_rot: np.ndarray) -> np.ndarray:
    """Step 3 of :func:`_walk_plan`, the swing feet: from one print's toe-off to the next one's heel strike
    (a late quintic progression), lifted ``p.lift`` above the straight line and more where a sole point would
    come within 1 cm of the floor.

    Args:
        t: [T] seconds; p, body, prints: as :func:`_stance_feet`; ankles [2, T, 3] m and feet_rot [2, T, 3, 3]:
            :func:`_stance_feet`'s, filled in here in the swing frames.

    Returns:
        [2, T] the swing weight: 1 in mid-swing, 0 at lift-off, touch-down and in stance.
    """
    swing_w = np.zeros((2, len(t)))
    for f, sd in enumerate((1.0, -1.0)):
        pr = prints[sd]
        for j in range(1, len(pr)):
            t0, t1 = pr[j - 1].end, pr[j].start
            m = (t >= t0) & (t < t1)
            if not m.any():
                continue
            u = (t[m] - t0) / (t1 - t0)
            q = smoothstep(u ** 1.4)  # late: the foot reaches its landing place as the body comes over it
            (a0, y0, p0), (a1, y1, p1) = _swing_ends(pr[j - 1], pr[j], p, body)
            pitch = p0 + (p1 - p0) * q
            rot = _foot_rot(y0 + (y1 - y0) * q, pitch)
            an = a0 + (a1 - a0) * q[:, None]
            an[:, 2] += p.lift * u * u * (1 - u) ** 3 / 0.03456  # highest at 40 % of the swing
            # keep the sole clear of the floor: lift more where a sole point would touch it
            low = np.minimum(np.einsum("tij,j->ti", rot, [body.foot_forward, 0.0, -body.ankle_height])[:, 2],
                             np.einsum("tij,j->ti", rot, [-body.heel_back, 0.0, -body.ankle_height])[:, 2])
            an[:, 2] += np.maximum(0.0, 0.01 - (an[:, 2] + low)).max() * u * u * (1 - u) ** 3 / 0.03456
            ankles[f, m], feet_rot[f, m] = an, rot
            swing_w[f, m] = smoothstep(u / 0.25) * smoothstep((1 - u) / 0.15)
    return swing_w


@dataclass(frozen=True, eq=False)
class _WalkPelvis:
    """The pelvis' planned path, orientation and gait phase (:func:`_walk_pelvis`); its height comes later."""

    env: np.ndarray  # [T] the speed envelope
    phase: dict[float, np.ndarray]  # side (+1 left) → [T] hip-forward phase of that leg, rad
    yaw: np.ndarray  # [T] rad
    pitch: np.ndarray  # [T] rad
    roll: np.ndarray  # [T] rad
    r_root: np.ndarray  # [T, 3, 3] pelvis orientation
    plan: np.ndarray  # [T, 2] where the body's CoM goes, m
    hips: list[np.ndarray]  # (left, right) [T, 3] hip joint from the pelvis, world axes, m


def _walk_pelvis(t: np.ndarray, p: _WalkParams, path: _WalkPath, body: Body) -> _WalkPelvis:
    """Step 4 of :func:`_walk_plan`, the pelvis sideways and its orientation: the CoM's lateral offset from the
    path is a linear inverted pendulum over a ZMP that rests under the stance foot and crosses to the other in
    each double support; yaw, roll and pitch swing a few degrees with the gait.

    Args:
        t: [T] seconds; p: the parameters; path: :func:`_walk_path`; body: the subject.
    """
    n = len(t)
    env = np.interp(t, path.g, path.env_g)
    xy, psi = path.point(t)
    zmp = np.zeros(n)
    knots_t, knots_v = [0.0, p.t_s], [0.0, 0.0]
    for k in range(path.n_total):  # single support on the other foot from lift-off to heel strike
        knots_t += [path.lo[k], path.hs[k]]
        knots_v += [-path.sides[k] * p.width * p.zmp_in] * 2
    if p.n_steps:
        knots_t += [path.hs[-1] + (2 * p.beta - 1) * p.ts + 0.5 * p.ts]
        knots_v += [0.0]
        zmp = np.interp(t, knots_t, knots_v)
    lateral = _lipm_lateral(zmp, p.fps, 0.53 * body.height)
    phase_1 = np.pi / 2 + np.pi * (t - path.hs[0]) / p.ts  # hip-forward phase of the first stepping foot
    phase = {1.0: phase_1 if p.side1 > 0 else phase_1 + np.pi}
    phase[-1.0] = phase[1.0] + np.pi
    yaw = psi - env * p.yaw_amp * np.sin(phase[1.0])
    roll = env * p.roll_amp * np.cos(phase[1.0] - np.pi / 2 - p.beta * np.pi)
    pitch = np.radians(p.tilt + env * 1.0 * np.cos(2 * (phase[1.0] - np.pi / 2 - p.beta * np.pi)))
    r_root = root_rotation(yaw, pitch, roll)
    hips = [np.einsum("tij,j->ti", r_root, [0.0, sd * body.hip_width, -body.hip_down]) for sd in (1.0, -1.0)]
    return _WalkPelvis(env=env, phase=phase, yaw=yaw, pitch=pitch, roll=roll, r_root=r_root,
                       plan=xy + lateral[:, None] * _normal(psi), hips=hips)


def _walk_angles(c: _Clip, p: _WalkParams, body: Body, pelvis: _WalkPelvis, root: np.ndarray, ankles: np.ndarray,
                 feet_rot: np.ndarray, swing_w: np.ndarray, reach: float) -> None:
    """Step 5 of :func:`_walk_plan`: ``c.angles`` [T, 27] degrees for the pelvis at ``root`` [T, 3] m: the legs by
    :func:`_leg_ik` (a swing foot beyond ``reach`` m of its hip drawn towards it), the arms swinging against the
    legs, the spine following the pelvis."""
    env, phase = pelvis.env, pelvis.phase
    c.angles[:] = p.base
    for f, (s, sd) in enumerate((("l", 1.0), ("r", -1.0))):
        hip = root + pelvis.hips[f]
        d = ankles[f] - hip  # a swing foot out of reach comes nearer the hip (smoothly)
        dn = np.linalg.norm(d, axis=1)
        near = soft_clip(dn, 0.0, reach, margin=0.06) / dn
        target = hip + d * (1 + swing_w[f] * (near - 1))[:, None]
        legs = _leg_ik(body, "left" if sd > 0 else "right", hip, pelvis.r_root, target, feet_rot[f])
        for i, name in enumerate(("hip_flex", "hip_abd", "hip_rot", "knee", "ankle_dorsi", "ankle_inv")):
            c.angles[:, DOF_INDEX[f"{s}_{name}"]] = legs[:, i]
        ph = phase[sd]
        c.angles[:, DOF_INDEX[f"{s}_shoulder_flex"]] = -env * p.arm[f] * np.sin(ph) + 3.0
        c.angles[:, DOF_INDEX[f"{s}_elbow"]] += env * (10.0 + 10.0 * np.maximum(0.0, -np.sin(ph)))
    c.angles[:, DOF_INDEX["spine_twist"]] = (np.degrees(env * p.yaw_amp * np.sin(phase[1.0]))
                                             + env * 3.0 * np.sin(phase[1.0]))
    c.angles[:, DOF_INDEX["spine_flex"]] = p.spine_flex
    c.angles[:, DOF_INDEX["spine_lat"]] = 0.8 * np.degrees(pelvis.roll)


def _walk_fixed_point(c: _Clip, p: _WalkParams, body: Body, pelvis: _WalkPelvis, ankles: np.ndarray,
                      feet_rot: np.ndarray, swing_w: np.ndarray) -> np.ndarray:
    """Steps 4–5 of :func:`_walk_plan`, the pelvis and the legs together: the pelvis as high as the support legs
    reach (knee bent 4° at least) under a bounded vertical acceleration (:func:`_highest_below`), and placed
    where it puts the body's CoM on ``pelvis.plan`` once the legs and arms (:func:`_walk_angles`, which sets
    ``c.angles``) add their ripple: a few fixed-point rounds.

    Args:
        c: the clip; p, body, pelvis: as above; ankles [2, T, 3] m, feet_rot [2, T, 3, 3], swing_w [2, T]: the
            feet (:func:`_stance_feet`, :func:`_swing_feet`).

    Returns:
        [T, 3] the pelvis, metres.
    """
    hips, fps = pelvis.hips, p.fps
    root = np.zeros((len(c.t), 3))
    root[:, :2] = pelvis.plan
    reach = np.sqrt(body.thigh ** 2 + body.shank ** 2 + 2 * body.thigh * body.shank * np.cos(np.radians(4.0)))
    for it in range(7):  # the pelvis where it puts the body's CoM on the plan: the legs and arms move the CoM
        allowed = np.min([np.where(swing_w[f] < 1 - 1e-6, ankles[f, :, 2] - hips[f][:, 2] + np.sqrt(
            np.maximum(reach ** 2 - ((root[:, :2] + hips[f][:, :2] - ankles[f, :, :2]) ** 2).sum(1), 0.0)), np.inf)
            for f in (0, 1)], axis=0)  # the highest pelvis the support legs reach
        root[:, 2] = _highest_below(allowed - p.sag, fps, p.vertical_acc)
        _walk_angles(c, p, body, pelvis, root, ankles, feet_rot, swing_w, reach)
        if it < 6:
            kp, _ = forward_kinematics(body, np.radians(c.angles), root, pelvis.r_root)
            off = segment_com(kp)[:, :2] - root[:, :2]
            w = max(1, round(2 * p.ts * fps))  # its ripple only: the stride-averaged offset stays
            off -= np.stack([np.convolve(np.pad(off[:, i], w, mode="edge"), np.ones(w) / w, "same")[w:-w]
                             for i in range(2)], axis=1)
            root[:, :2] = pelvis.plan - off
    return root


_MASS_FRACTIONS = {"torso": 0.497, "left_elbow": 0.028, "left_wrist": 0.016, "left_hand": 0.006, "right_elbow": 0.028,
                   "right_wrist": 0.016, "right_hand": 0.006, "left_knee": 0.100, "left_ankle": 0.0465,
                   "left_foot": 0.0145, "right_knee": 0.100, "right_ankle": 0.0465, "right_foot": 0.0145}
"""Segment mass fractions (Winter), keyed by each segment's child keypoint; the head (0.081) sits above the
shoulders."""


def segment_com(kp: np.ndarray) -> np.ndarray:
    """[T, 18, 3] keypoints → [T, 3] the body's CoM: segment midpoints weighted by :data:`_MASS_FRACTIONS`."""
    com = np.zeros((len(kp), 3))
    for name, w in _MASS_FRACTIONS.items():
        j = KEYPOINT_INDEX[name]
        com += w * 0.5 * (kp[:, j] + kp[:, PARENTS[j]])
    sh = 0.5 * (kp[:, KEYPOINT_INDEX["left_shoulder"]] + kp[:, KEYPOINT_INDEX["right_shoulder"]])
    com += 0.081 * (1.5 * sh - 0.5 * kp[:, KEYPOINT_INDEX["torso"]])
    return com / (sum(_MASS_FRACTIONS.values()) + 0.081)


def _s3(u: np.ndarray) -> np.ndarray:
    """Cubic 3u² − 2u³ on [0, 1] (zero slope at both ends)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3 - 2 * u)


def _fps(t: np.ndarray) -> float:
    return 1.0 / (t[1] - t[0]) if len(t) > 1 else 30.0


def _turn_in_place(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    t = c.t
    dur = t[-1]
    env = smoothstep(t / 0.8) * smoothstep((dur - t) / 0.8)
    phase = 2 * np.pi * rng.uniform(0.9, 1.3) * t
    c.angles[:] = _neutral(rng)
    for p, off in (("l", 0.0), ("r", np.pi)):
        lift = np.maximum(0.0, np.sin(phase + off)) ** 2
        c.angles[:, DOF_INDEX[f"{p}_hip_flex"]] += env * 25 * lift
        c.angles[:, DOF_INDEX[f"{p}_knee"]] += env * 45 * lift
    c.angles = _flat_ankles(c.angles, np.zeros(len(t)))
    direction = rng.choice([-1.0, 1.0])
    c.yaw[:] = direction * np.cumsum(env * rng.uniform(40, 80)) / _fps(t) * np.pi / 180


def _arm_swings(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    t = c.t
    env = smoothstep(t / 0.8) * smoothstep((t[-1] - t) / 0.8)
    f = rng.uniform(0.5, 1.0)
    amp = rng.uniform(30, 80)
    opposite = rng.random() < 0.5
    c.angles[:] = _neutral(rng)
    ph = 2 * np.pi * f * t
    c.angles[:, DOF_INDEX["l_shoulder_flex"]] += env * (amp * np.sin(ph) + amp * 0.3)
    c.angles[:, DOF_INDEX["r_shoulder_flex"]] += env * (amp * np.sin(ph + (np.pi if opposite else 0)) + amp * 0.3)
    c.angles[:, DOF_INDEX["spine_twist"]] += env * 5 * np.sin(ph)
    for p in ("l", "r"):
        c.angles[:, DOF_INDEX[f"{p}_knee"]] += env * 5 * (1 + np.sin(2 * ph))
    c.angles = _flat_ankles(c.angles, np.zeros(len(t)))


def _arm_circles(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    t = c.t
    env = smoothstep(t / 1.0) * smoothstep((t[-1] - t) / 1.0)
    f = rng.uniform(0.4, 1.0) * rng.choice([-1.0, 1.0])
    amp = rng.uniform(20, 50)
    ph = 2 * np.pi * f * t
    c.angles[:] = _neutral(rng)
    if rng.random() < 0.5:  # arms out to the side, circling
        for p in ("l", "r"):
            c.angles[:, DOF_INDEX[f"{p}_shoulder_abd"]] = env * (85 + amp * np.cos(ph)) + (1 - env) * 8
            c.angles[:, DOF_INDEX[f"{p}_shoulder_flex"]] = env * amp * np.sin(ph)
            c.angles[:, DOF_INDEX[f"{p}_elbow"]] *= 1 - 0.8 * env
    else:  # windmill in the sagittal plane
        for p, off in (("l", 0.0), ("r", np.pi * (rng.random() < 0.5))):
            c.angles[:, DOF_INDEX[f"{p}_shoulder_flex"]] = env * (80 + 85 * np.sin(ph + off))
            c.angles[:, DOF_INDEX[f"{p}_shoulder_abd"]] = 8 + env * 12
    c.angles = _flat_ankles(c.angles, np.zeros(len(t)))


def _reach(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    t = c.t
    n_reach = max(1, int(t[-1] // 2.5))
    times, poses = [0.0], [_neutral(rng)]
    span = body.upper_arm + body.forearm
    for _ in range(n_reach):
        side = "left" if rng.random() < 0.5 else "right"
        sgn = 1 if side == "left" else -1
        az = rng.uniform(-30, 80)  # degrees from forward toward the reaching side
        el = rng.uniform(-50, 60)
        dist = rng.uniform(0.6, 0.98) * span
        d = dist * np.array([math.cos(math.radians(el)) * math.cos(math.radians(az)),
                             sgn * math.cos(math.radians(el)) * math.sin(math.radians(az)), math.sin(math.radians(el))])
        pose = _neutral(rng)
        for k, v in _reach_pose(body, rng, side, d).items():
            pose[DOF_INDEX[k]] = v
        pose[DOF_INDEX["spine_twist"]] = -sgn * rng.uniform(0, 20) * (az > 30)
        pose[DOF_INDEX["spine_flex"]] = rng.uniform(0, 25) if el < 0 else rng.uniform(-5, 5)
        pose[DOF_INDEX[f"{side[0]}_wrist_flex"]] = rng.uniform(-30, 30)
        t0 = times[-1] + rng.uniform(0.3, 0.8)
        times += [t0 + rng.uniform(0.6, 1.0), t0 + rng.uniform(1.2, 1.6)]
        poses += [pose, pose + rng.normal(0, 3, len(DOF_NAMES))]
        times.append(times[-1] + rng.uniform(0.6, 1.0))
        poses.append(_neutral(rng))
    c.angles = keyframes(t, times, poses)
    c.angles = _flat_ankles(c.angles, np.zeros(len(t)))


def _lower_and_rise(c: _Clip, rng: np.random.Generator, margin: float, make_pose, descend: tuple[float, float],
                    hold: tuple[float, float], rise: tuple[float, float]) -> None:
    """Repeated cycles neutral → a low pose (held) → neutral, with the body pitched forward at the bottom.

    ``make_pose()`` returns (joint angles, pitch in degrees); ``descend``/``hold``/``rise`` are second ranges.
    """
    t = c.t
    times, poses, pitches = [0.0], [_neutral(rng)], [0.0]
    while times[-1] < t[-1] - margin:
        pose, pitch = make_pose()
        t_low = times[-1] + rng.uniform(0.3, 0.8) + rng.uniform(*descend)
        times += [t_low, t_low + rng.uniform(*hold)]
        poses += [pose, pose]
        pitches += [pitch, pitch]
        times.append(times[-1] + rng.uniform(*rise))
        poses.append(_neutral(rng))
        pitches.append(0.0)
    c.angles = keyframes(t, times, poses)
    c.pitch = np.radians(keyframes(t, times, [np.array([p]) for p in pitches])[:, 0])
    c.angles = _flat_ankles(c.angles, np.degrees(c.pitch))


def _squat(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    def make_pose() -> tuple[np.ndarray, float]:
        depth = rng.uniform(0.4, 1.0)
        knee = 40 + 85 * depth
        pitch = rng.uniform(10, 25) * depth
        hip = knee * rng.uniform(0.7, 0.85)
        return _pose(both_hip_flex=hip, both_knee=knee, spine_flex=rng.uniform(5, 25) * depth,
                     both_hip_abd=rng.uniform(5, 15), both_shoulder_flex=rng.uniform(40, 90), both_elbow=10,
                     both_shoulder_abd=8), pitch

    _lower_and_rise(c, rng, 2.5, make_pose, (0.8, 1.3), (0.2, 0.6), (0.8, 1.3))


def _wave(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    t = c.t
    side = rng.choice(["l", "r"])
    env = smoothstep((t - 0.3) / 0.8) * smoothstep((t[-1] - 0.3 - t) / 0.8)
    f = rng.uniform(1.5, 2.5)
    c.angles[:] = _neutral(rng)
    ph = 2 * np.pi * f * t
    c.angles[:, DOF_INDEX[f"{side}_shoulder_abd"]] = 8 + env * rng.uniform(90, 130)
    c.angles[:, DOF_INDEX[f"{side}_shoulder_flex"]] += env * rng.uniform(0, 30)
    c.angles[:, DOF_INDEX[f"{side}_shoulder_rot"]] = env * (-60 + 15 * np.sin(ph))
    c.angles[:, DOF_INDEX[f"{side}_elbow"]] = 10 + env * (rng.uniform(60, 90) + 20 * np.sin(ph + 0.5))
    c.angles[:, DOF_INDEX[f"{side}_wrist_dev"]] = env * 10 * np.sin(ph)
    c.angles = _flat_ankles(c.angles, np.zeros(len(t)))


def _stretch(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    t = c.t
    up = _pose(both_shoulder_flex=rng.uniform(155, 172), both_shoulder_abd=rng.uniform(5, 20), both_elbow=5,
               spine_flex=-rng.uniform(5, 20), both_wrist_flex=-20)
    lat = rng.uniform(15, 30)
    left = up + _pose(spine_lat=lat, r_shoulder_abd=20)
    right = up + _pose(spine_lat=-lat, l_shoulder_abd=20)
    seq = [_neutral(rng), up, up, left, left, up, right, right, up, _neutral(rng)]
    steps = np.cumsum([0.0, *rng.uniform(0.6, 1.4, len(seq) - 1)])
    scale = t[-1] / steps[-1] if steps[-1] > t[-1] else 1.0
    c.angles = keyframes(t, list(steps * scale), seq)
    c.angles = _flat_ankles(c.angles, np.zeros(len(t)))


def _hands_to(c: _Clip, rng: np.random.Generator, body: Body, where: str) -> None:
    t = c.t
    pose = _neutral(rng)
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        if where == "head":
            target = np.array([rng.uniform(-0.02, 0.06), -sgn * body.shoulder_width + sgn * rng.uniform(0.04, 0.08),
                               0.16 * body.height - body.shoulder_up]) - np.array([0.0, 0.0, 0.0])
            pole = np.array([0.0, sgn * 1.0, 0.3])
        else:  # behind the back, at the lower back
            target = np.array([-rng.uniform(0.10, 0.16), -sgn * body.shoulder_width + sgn * rng.uniform(0.0, 0.06),
                               -(body.spine + body.shoulder_up) + rng.uniform(0.0, 0.12)])
            pole = np.array([-0.5, sgn * 1.0, 0.0])
        for k, v in arm_ik(body, target, side, pole=pole).items():
            pose[DOF_INDEX[k]] = v
    t_in = rng.uniform(0.4, 1.0)
    t_hold = max(t_in + 1.0, t[-1] - rng.uniform(1.2, 1.8))
    c.angles = keyframes(t, [0.0, t_in, t_in + 0.9, t_hold, t_hold + 0.9],
                         [_neutral(rng), _neutral(rng), pose, pose, _neutral(rng)])
    c.angles[:, DOF_INDEX["spine_twist"]] += smooth_noise(rng, t, 1, 4.0)[:, 0]
    c.angles = _flat_ankles(c.angles, np.zeros(len(t)))


def _kick(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    t = c.t
    times, poses = [0.0], [_neutral(rng)]
    while times[-1] < t[-1] - 2.0:
        p = rng.choice(["l", "r"])
        q = "r" if p == "l" else "l"
        chamber = _neutral(rng) + _pose(**{f"{p}_hip_flex": rng.uniform(50, 80), f"{p}_knee": rng.uniform(80, 110),
                                           f"{q}_knee": 10, "spine_flex": -5, "both_shoulder_abd": 25})
        ext = chamber.copy()
        ext[DOF_INDEX[f"{p}_hip_flex"]] = rng.uniform(60, 95)
        ext[DOF_INDEX[f"{p}_knee"]] = rng.uniform(5, 20)
        ext[DOF_INDEX[f"{p}_ankle_dorsi"]] = -rng.uniform(10, 35)
        t0 = times[-1] + rng.uniform(0.4, 0.9)
        times += [t0 + 0.35, t0 + 0.6, t0 + 0.9, t0 + 1.4]
        poses += [chamber, ext, chamber, _neutral(rng)]
    c.angles = keyframes(t, times, poses)
    c.angles = _flat_ankles(c.angles, np.zeros(len(t)), weight=0.5)


def _jump(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    t = c.t
    times, poses = [0.0], [_neutral(rng)]
    flights: list[tuple[float, float, np.ndarray]] = []
    while times[-1] < t[-1] - 2.5:
        depth = rng.uniform(0.3, 0.7)
        crouch = _pose(both_hip_flex=60 * depth + 10, both_knee=90 * depth + 10, spine_flex=20 * depth,
                       both_shoulder_flex=-40, both_elbow=20)
        air = _pose(both_hip_flex=rng.uniform(5, 30), both_knee=rng.uniform(5, 40), both_ankle_dorsi=-30,
                    both_shoulder_flex=rng.uniform(90, 160), both_elbow=10)
        flight_time = rng.uniform(0.3, 0.5)
        t0 = times[-1] + rng.uniform(0.3, 0.8)
        t_crouch, t_take = t0 + 0.5, t0 + 0.8
        t_land = t_take + flight_time
        times += [t_crouch, t_take, t_take + flight_time * 0.5, t_land, t_land + 0.25, t_land + 0.9]
        poses += [crouch, _pose(both_shoulder_flex=100, both_ankle_dorsi=-25), air,
                  _pose(both_ankle_dorsi=-15, both_shoulder_flex=60), crouch, _neutral(rng)]
        heading = rng.uniform(-np.pi, np.pi)
        speed = rng.uniform(0.0, 1.2) * (rng.random() < 0.6)
        flights.append((t_take, t_land, speed * np.array([np.cos(heading), np.sin(heading)])))
    c.angles = keyframes(t, times, poses)
    c.angles = _flat_ankles(c.angles, np.zeros(len(t)), weight=0.7)
    for t_take, t_land, v in flights:
        m = (t > t_take) & (t < t_land)
        tau = t[m] - t_take
        dur = t_land - t_take
        c.flight[m] = True
        c.flight_z[m] = 0.5 * GRAVITY * tau * (dur - tau)
        c.flight_v[m] = v


def _bend(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    def make_pose() -> tuple[np.ndarray, float]:
        pitch = rng.uniform(20, 45)
        spine = rng.uniform(20, 55)
        return _pose(both_hip_flex=pitch + rng.uniform(0, 10), both_knee=rng.uniform(0, 20), spine_flex=spine,
                     both_shoulder_flex=min(pitch + spine, 100) * rng.uniform(0.6, 1.0), both_elbow=10,
                     both_shoulder_abd=6), pitch

    _lower_and_rise(c, rng, 3.0, make_pose, (1.0, 1.6), (0.4, 1.0), (1.0, 1.5))


def _random_poses(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    """Key poses every 0.8–2 s, uniform within a sub-range of each joint's range (arms and spine: the middle
    80 %; legs: hip flex −15…110, abd −15…40, rot ±35, knee 0…140), the body pitched −10…45° and rolled ±10°,
    joined by smoothstep transitions."""
    t = c.t
    times, poses, tilts = [0.0], [_neutral(rng)], [np.zeros(2)]
    lo, hi = RANGE_LO.copy(), RANGE_HI.copy()
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    lo, hi = mid - 0.8 * half, mid + 0.8 * half
    for p in ("l", "r"):
        for name, (a, b) in {"hip_flex": (-15, 110), "hip_abd": (-15, 40), "hip_rot": (-35, 35),
                             "knee": (0, 140), "ankle_dorsi": (-25, 20), "ankle_inv": (-15, 15)}.items():
            lo[DOF_INDEX[f"{p}_{name}"]], hi[DOF_INDEX[f"{p}_{name}"]] = a, b
    while times[-1] < t[-1]:
        times.append(times[-1] + rng.uniform(0.8, 2.0))
        poses.append(rng.uniform(lo, hi))
        tilts.append(np.array([rng.uniform(-10, 45), rng.uniform(-10, 10)]))
    c.angles = keyframes(t, times, poses)
    tilt = np.radians(keyframes(t, times, tilts))
    c.pitch, c.roll = tilt[:, 0], tilt[:, 1]
    c.angles = _flat_ankles(c.angles, np.degrees(c.pitch), weight=0.8)


def _arms_free(rng: np.random.Generator, up: bool = False) -> dict[str, float]:
    """Independent arm poses; ``up`` raises them overhead (reaching for a hold)."""
    kw: dict[str, float] = {}
    for p in ("l", "r"):
        kw[f"{p}_shoulder_flex"] = rng.uniform(110, 175) if up else rng.uniform(-30, 120)
        kw[f"{p}_shoulder_abd"] = rng.uniform(0, 60)
        kw[f"{p}_shoulder_rot"] = rng.uniform(-30, 40)
        kw[f"{p}_elbow"] = rng.uniform(0, 110)
    return kw


def _crouch(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    """Down into a deep crouch or onto one knee, held, and back up (knees to 150°, hips to 125°)."""
    def make_pose() -> tuple[np.ndarray, float]:
        depth = rng.uniform(0.6, 1.0)
        if rng.random() < 0.6:  # deep crouch, legs a little asymmetric
            kw = {f"{p}_knee": 95 + 55 * depth + rng.uniform(-10, 0) for p in ("l", "r")}
            kw |= {f"{p}_hip_flex": 75 + 50 * depth + rng.uniform(-10, 5) for p in ("l", "r")}
            kw |= {f"{p}_hip_abd": rng.uniform(5, 35) for p in ("l", "r")}
            pitch = rng.uniform(15, 45) * depth
        else:  # one knee down, the other leg forward
            fwd, back = ("l", "r") if rng.random() < 0.5 else ("r", "l")
            kw = {f"{fwd}_hip_flex": rng.uniform(80, 110), f"{fwd}_knee": rng.uniform(80, 115),
                  f"{back}_hip_flex": rng.uniform(-10, 25), f"{back}_knee": rng.uniform(90, 140),
                  f"{back}_ankle_dorsi": rng.uniform(-40, 0)}
            pitch = rng.uniform(0, 20)
        kw |= _arms_free(rng) | {"spine_flex": rng.uniform(0, 35)}
        return _pose(**kw), pitch

    _lower_and_rise(c, rng, 2.5, make_pose, (0.8, 1.4), (0.3, 1.0), (0.8, 1.4))


def _climb(c: _Clip, rng: np.random.Generator, body: Body) -> None:
    """Alternating high steps (hips to 120°, knees to 140°) with the arms reaching up for holds."""
    t = c.t
    times, poses, pitches = [0.0], [_neutral(rng)], [np.zeros(1)]
    side = "l" if rng.random() < 0.5 else "r"
    while times[-1] < t[-1]:
        other = "r" if side == "l" else "l"
        kw = {f"{side}_hip_flex": rng.uniform(60, 120), f"{side}_knee": rng.uniform(70, 140),
              f"{side}_hip_abd": rng.uniform(0, 30), f"{other}_hip_flex": rng.uniform(-10, 30),
              f"{other}_knee": rng.uniform(0, 45), "spine_flex": rng.uniform(0, 25)}
        kw |= _arms_free(rng, up=rng.random() < 0.7)
        times.append(times[-1] + rng.uniform(0.6, 1.4))
        poses.append(_pose(**kw))
        pitches.append(np.array([rng.uniform(0, 35)]))
        side = other
    c.angles = keyframes(t, times, poses)
    c.pitch = np.radians(keyframes(t, times, pitches)[:, 0])
    c.angles = _flat_ankles(c.angles, np.degrees(c.pitch), weight=0.5)


MOTION_KINDS: dict[str, Callable[[_Clip, np.random.Generator, Body], None]] = {
    "walk": lambda c, r, b: _walk(c, r, b, turning=False),
    "walk_turn": lambda c, r, b: _walk(c, r, b, turning=True),
    "turn_in_place": _turn_in_place,
    "arm_swings": _arm_swings,
    "arm_circles": _arm_circles,
    "reach": _reach,
    "squat": _squat,
    "wave": _wave,
    "stretch": _stretch,
    "hands_on_head": lambda c, r, b: _hands_to(c, r, b, "head"),
    "hands_behind_back": lambda c, r, b: _hands_to(c, r, b, "back"),
    "kick": _kick,
    "jump": _jump,
    "bend": _bend,
    "random_poses": _random_poses,
    "crouch": _crouch,
    "climb": _climb,
}
"""Motion kinds of the library."""

DURATION_RANGE_S = {"walk": (6, 12), "walk_turn": (8, 14), "jump": (5, 9), "random_poses": (6, 12)}
DEFAULT_DURATION_S = (5.0, 9.0)


# --- grounding and assembly ---------------------------------------------------------------------------------

def _ground(body: Body, angles_rad: np.ndarray, clip: _Clip, fps: float) -> tuple[np.ndarray, np.ndarray,
                                                                                  np.ndarray, np.ndarray]:
    """Place the root so the lowest sole point is on z = 0 and the support foot does not slide."""
    n = len(angles_rad)
    rot = root_rotation(clip.yaw, clip.pitch, clip.roll)
    rel, heels = forward_kinematics(body, angles_rad, np.zeros((n, 3)), rot)
    soles = np.stack([rel[:, FOOT_KEYPOINTS["left"]], heels[:, 0], rel[:, FOOT_KEYPOINTS["right"]], heels[:, 1]],
                     axis=1)  # [T, 4, 3]: left toe, left heel, right toe, right heel
    lowest = soles[..., 2].argmin(axis=1)
    root = np.zeros((n, 3))
    root[:, 2] = -soles[np.arange(n), lowest, 2] + clip.flight_z
    for i in range(1, n):
        if clip.flight[i]:
            root[i, :2] = root[i - 1, :2] + clip.flight_v[i] / fps
        else:
            k = lowest[i]
            root[i, :2] = root[i - 1, :2] + soles[i - 1, k, :2] - soles[i, k, :2]
    kp = rel + root[:, None, :]
    heels = heels + root[:, None, :]
    soles = soles + root[:, None, :]
    return kp, heels, soles, root


def _contacts(soles: np.ndarray, fps: float) -> np.ndarray:
    n = len(soles)
    out = np.zeros((n, 2), dtype=bool)
    for s in range(2):
        pts = soles[:, 2 * s:2 * s + 2]  # toe, heel
        low = pts[..., 2].min(axis=1)
        which = pts[..., 2].argmin(axis=1)
        p = pts[np.arange(n), which]
        v = np.zeros(n)
        if n > 1:
            d = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=-1) * fps
            v[1:] = d
            v[0] = d[0]
        out[:, s] = clean_runs((low < CONTACT_HEIGHT) & (v < CONTACT_SPEED), max(1, round(0.1 * fps)))
    return out


def generate_clip(kind: str, *, seed: int = 0, fps: float = 30.0, duration: float | None = None,
                  body: Body | None = None, name: str | None = None) -> HumanMotion:
    """One synthetic clip.

    Args:
        kind: a :data:`MOTION_KINDS` name.
        seed: random seed (same seed, same clip).
        fps: frames per second.
        duration: seconds (default: random per kind, 5–14 s).
        body: the subject (default: :meth:`Body.sample`).
        name: clip name (default ``kind``).

    Returns:
        HumanMotion (keypoints float32 [T, 18, 3] m, contacts [T, 2]) with ``meta``: ``generator`` (kind),
        ``seed``, ``body`` (dimensions), ``joint_angles_deg`` [T, 27] (:data:`~br_sdk.human.body.DOF_NAMES`),
        ``root_pos`` [T, 3], ``root_ypr_deg`` [T, 3].
    """
    if kind not in MOTION_KINDS:
        raise ValueError(f"unknown motion kind {kind!r}; known: {', '.join(MOTION_KINDS)}")
    rng = np.random.default_rng(seed)
    body = Body.sample(rng) if body is None else body
    if duration is None:
        duration = float(rng.uniform(*DURATION_RANGE_S.get(kind, DEFAULT_DURATION_S)))
    n = max(2, round(duration * fps))
    clip = _Clip(np.arange(n) / fps)
    MOTION_KINDS[kind](clip, rng, body)
    noise = smooth_noise(rng, clip.t, len(DOF_NAMES), 1.5)
    noise[:, _LEG_DOFS] *= 0.0 if clip.root is not None else 0.2
    clip.angles += noise
    angles = soft_clip(clip.angles, RANGE_LO, RANGE_HI)
    if clip.root is not None:  # a planned root: the legs are exact (inside their ranges by construction)
        angles[:, _LEG_DOFS] = np.clip(clip.angles[:, _LEG_DOFS], RANGE_LO[_LEG_DOFS], RANGE_HI[_LEG_DOFS])
        root = clip.root
        kp, _ = forward_kinematics(body, np.radians(angles), root, root_rotation(clip.yaw, clip.pitch, clip.roll))
        contacts = clip.contacts
    else:
        clip.pitch = np.radians(soft_clip(np.degrees(clip.pitch), *ROOT_RANGES_DEG["pitch"]))
        clip.roll = np.radians(soft_clip(np.degrees(clip.roll), *ROOT_RANGES_DEG["roll"]))
        kp, _, soles, root = _ground(body, np.radians(angles), clip, fps)
        contacts = _contacts(soles, fps)
        contacts[clip.flight] = False
    meta = {"generator": kind, "seed": int(seed), "body": body.as_dict(), "joint_angles_deg": angles.astype(np.float32),
            "root_pos": root.astype(np.float32),
            "root_ypr_deg": np.degrees(np.stack([clip.yaw, clip.pitch, clip.roll], axis=1)).astype(np.float32)}
    return HumanMotion(keypoints=kp.astype(np.float32), fps=fps, contacts=contacts, name=name or kind, meta=meta)


def generate_motions(minutes: float, seed: int = 0, fps: float = 30.0,
                     kinds: list[str] | None = None,
                     progress: Callable[[int], None] | None = None) -> list[HumanMotion]:
    """A library of clips totalling ``minutes`` of motion: ``round(minutes · 60 · fps)`` frames (the last clip is
    shortened to hit the total exactly; no clip is shorter than 2 s, so a total under 2 s gives one 2 s clip).

    Kinds cycle through :data:`MOTION_KINDS` (or ``kinds``) in a freshly shuffled order every round, each clip on a
    new random subject; clip i uses a seed derived from (seed, i), so the library is deterministic in ``seed``.
    ``progress`` is called with the number of frames added after each clip.
    """
    if not minutes > 0:
        raise ValueError(f"minutes must be positive, got {minutes}")
    names = list(MOTION_KINDS) if kinds is None else list(kinds)
    rng = np.random.default_rng(seed)
    total = round(minutes * 60 * fps)
    clips: list[HumanMotion] = []
    done = 0
    order: list[str] = []
    ss = np.random.SeedSequence(seed)
    while done < total:
        if not order:
            order = list(rng.permutation(names))
        kind = order.pop()
        clip_seed = int(ss.spawn(1)[0].generate_state(1)[0])
        remaining = (total - done) / fps
        duration = float(np.random.default_rng(clip_seed).uniform(*DURATION_RANGE_S.get(kind, DEFAULT_DURATION_S)))
        if remaining - duration < 2.0:
            duration = remaining
        duration = max(duration, 2.0)
        m = generate_clip(kind, seed=clip_seed, fps=fps, duration=duration, name=f"{len(clips):04d}_{kind}")
        clips.append(m)
        done += m.num_frames
        if progress is not None:
            progress(m.num_frames)
    return clips
