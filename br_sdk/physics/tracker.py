"""Closed-loop execution of a robot motion in MuJoCo: a torque-controlled robot, real contacts, no help at the root.

:func:`execute` simulates the motion's robot from the reference's first frame and lets a :class:`Tracker` choose
the joint torques at every simulation step; nothing else acts on the body (no root wrench, no position servo).
:func:`execute_clips` applies the paper's protocol (600-frame clips) and gives Exec SR and Exec MAMPJPE.

The simulated robot (:func:`sim_model`) is a copy of the embodiment's compiled model with

- one motor actuator per DoF (``ctrl`` = joint torque in N·m, N for slides), clamped at the description's effort
  limit (where a description has none, the feasibility check's default: a share of m·g·L by joint class,
  :func:`effort_limits`);
- joint armature (rotor inertia) at least :data:`MIN_ARMATURE` and the implicit-fast integrator at ``sim_hz``;
- the model's own collision geoms against the ground plane and each other (MuJoCo's soft contacts, the model's
  friction), except pairs of bodies that already interpenetrate at the nominal pose
  (:func:`br_sdk.robots.collisions.nominal_self_contacts`).

The default tracker, :class:`WholeBodyQP`, is a whole-body inverse-dynamics QP solved at every step
(see its docstring). A *dynamic* reference, the dynamics stage's output (:func:`is_dynamic`:
``br-sdk retarget --physics``), is tracked with what the stage solved: its support schedule
(:func:`reference_schedule`), its velocities, and its contact wrenches as a cost on the QP's forces
(:attr:`QPGains.wrench_w`), and with the balanced CoM plan as any reference.

A clip *fails* at the first reference frame where the simulated robot is farther from the reference than these
thresholds (the termination rules of whole-body motion trackers trained in simulation):

- ``root_height``: |z_root − z_root_ref| > :data:`ROOT_HEIGHT_TOL` m;
- ``root_orientation``: |g_z − g_z_ref| > :data:`ROOT_ORIENTATION_TOL`, where g_z is the z component of the
  gravity direction seen in the root frame (1 upright, 0 lying; the difference ignores the heading);
- ``end_effector_height``: |z − z_ref| > :data:`EE_HEIGHT_TOL` m for a wrist or an ankle keypoint.

A simulation that diverges (non-finite state) ends as ``root_height`` with value ``nan``.
Exec MAMPJPE is the keypoint error of the executed frames against the reference's keypoints (both by MuJoCo's
forward kinematics), per frame rigidly aligned (Kabsch, as the SDK's MAMPJPE), in mm.
"""
from __future__ import annotations

import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

import daqp
import mujoco
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from br_sdk.core.errors import BrSdkError
from br_sdk.core.geometry import GRAVITY, kabsch, rotation_vector, skew
from br_sdk.core.keypoints import KEYPOINT_INDEX
from br_sdk.core.motion_types import RobotMotion
from br_sdk.core.timeseries import smooth, window_starts
from br_sdk.physics.contacts import contact_schedule, foot_contacts
from br_sdk.physics.feasibility import effort_limits as feasibility_efforts
from br_sdk.physics.tracker_balance import balanced_com
from br_sdk.robots.collisions import nominal_self_contacts
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_robot

MIN_ARMATURE = 0.01
"""kg·m²: the least joint armature of the simulated robot (descriptions often give none; tiny wrist and ankle links
are then stiff to integrate)."""
FRICTION = 0.8
"""Friction coefficient of the tracker's contact-force pyramids (the simulation keeps the model's own friction)."""
ROOT_HEIGHT_TOL = 0.25
"""m: root height error that ends a clip."""
ROOT_ORIENTATION_TOL = 0.8
"""Difference of the z component of the gravity direction in the root frame that ends a clip (0.8 ≈ the reference
upright and the robot tilted by 78°, or a 37° tilt against a reference leaning 53° the other way)."""
EE_HEIGHT_TOL = 0.25
"""m: height error of a wrist or ankle keypoint that ends a clip."""
END_EFFECTORS = ("left_wrist", "right_wrist", "left_ankle", "right_ankle")
"""Keypoints whose height error is checked."""
CLIP_FRAMES = 600
"""Frames per clip in :func:`execute_clips` (the paper's protocol)."""
SMOOTH_S = 1.0 / 30.0
"""s: standard deviation of the Gaussian smoothing of the reference's velocities and accelerations."""


class ExecutionError(BrSdkError):
    """A motion cannot be executed (wrong robot, too short, ...)."""


@dataclass
class ExecResult:
    """Outcome of one execution.

    Attributes:
        success: the simulation reached the reference's last frame without termination.
        frames: reference frames executed (all of them on success; on failure the frames before the failing one).
        mampjpe_mm: mean per-frame aligned keypoint error of the executed frames, mm (nan when none).
        failure: None, or ``{"reason": "root_height" | "root_orientation" | "end_effector_height", "frame": int,
            "value": float}`` (frame index in the motion given; value in m, or the gravity-z difference), plus
            ``"keypoint"`` (the end effector) for ``end_effector_height``.
        qpos: float64 [frames, 7 + d] the executed states at the motion's frame times.
        sim_seconds: simulated time, s.
        wall_seconds: wall-clock time of the simulation loop, s.
        qp_failures: steps where the tracker's QP found no solution (the previous torques were kept).
    """

    success: bool
    frames: int
    mampjpe_mm: float
    failure: dict | None
    qpos: np.ndarray
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    qp_failures: int = 0

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second (> 1: faster than real time)."""
        return self.sim_seconds / self.wall_seconds if self.wall_seconds > 0 else float("nan")

    def to_dict(self) -> dict:
        """JSON-ready summary (no arrays)."""
        return {"success": self.success, "frames": self.frames, "mampjpe_mm": self.mampjpe_mm,
                "failure": self.failure, "realtime_factor": self.realtime_factor, "qp_failures": self.qp_failures}


# ------------------------------------------------------------------------------------------------ the robot
_SIM_MODELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def sim_model(emb: Embodiment, sim_hz: float = 500.0) -> mujoco.MjModel:
    """The torque-controlled copy of ``emb.model`` described in the module docstring, built once per embodiment
    and rate (shared between executions: treat it as read-only).

    Returns:
        an ``MjModel``: actuator ``i`` drives DoF ``emb.joint_names[i]`` with ``ctrl`` in N·m (N), clamped to
        ±effort; timestep ``1 / sim_hz`` s.
    """
    if not sim_hz >= 200.0:
        raise ExecutionError(f"the simulation rate must be at least 200 Hz, got {sim_hz}", field="sim_hz",
                             fix="use sim_hz=500")
    cache = _SIM_MODELS.setdefault(emb, {})
    key = float(sim_hz)
    if key not in cache:
        cache[key] = _build_sim_model(emb, key)
    return cache[key]


def _build_sim_model(emb: Embodiment, sim_hz: float) -> mujoco.MjModel:
    ms = emb.mjspec.copy()
    for a, b in nominal_self_contacts(emb):
        ex = ms.add_exclude()
        ex.bodyname1, ex.bodyname2 = a, b
    m = ms.compile()
    m.opt.timestep = 1.0 / float(sim_hz)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    m.dof_armature[6:] = np.maximum(m.dof_armature[6:], MIN_ARMATURE)
    effort = effort_limits(emb)
    act = actuator_dofs(m, emb)
    m.actuator_dyntype[:] = mujoco.mjtDyn.mjDYN_NONE
    m.actuator_gaintype[:] = mujoco.mjtGain.mjGAIN_FIXED
    m.actuator_biastype[:] = mujoco.mjtBias.mjBIAS_NONE
    m.actuator_gainprm[:] = 0.0
    m.actuator_gainprm[:, 0] = 1.0
    m.actuator_biasprm[:] = 0.0
    m.actuator_gear[:] = 0.0
    m.actuator_gear[:, 0] = 1.0
    m.actuator_ctrllimited[:] = 1
    m.actuator_forcelimited[:] = 1
    m.actuator_ctrlrange[:] = np.stack([-effort, effort], 1)
    m.actuator_forcerange[:] = np.stack([-effort, effort], 1)
    assert len(act) == emb.dof
    return m


def effort_limits(emb: Embodiment) -> np.ndarray:
    """float64 [d]: the torque limit of each DoF (N·m or N), the same as the feasibility check's
    (:func:`br_sdk.physics.feasibility.effort_limits`: the description's, else a documented share of m·g·L by joint
    class)."""
    return np.asarray(feasibility_efforts(emb)[0], np.float64)


def actuator_dofs(model: mujoco.MjModel, emb: Embodiment) -> np.ndarray:
    """int [d]: the DoF (``qvel`` index) each actuator drives; actuator ``i`` must drive ``emb.joint_names[i]``."""
    if model.nu != emb.dof:
        raise ExecutionError(f"the compiled model has {model.nu} actuators for {emb.dof} DoF", field="actuators",
                             fix="recompile the robot (br-sdk check NAME)")
    out = np.empty(model.nu, dtype=int)
    for i in range(model.nu):
        j = int(model.actuator_trnid[i, 0])
        if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) != emb.joint_names[i]:
            raise ExecutionError("the actuators are not in the DoF order", field="actuators",
                                 fix="recompile the robot (br-sdk check NAME)")
        out[i] = int(model.jnt_dofadr[j])
    return out


# -------------------------------------------------------------------------------------------- the reference
def _diff(model: mujoco.MjModel, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    v = np.empty(model.nv)
    mujoco.mj_differentiatePos(model, v, 1.0, a, b)
    return v


def _smooth(x: np.ndarray, fps: float) -> np.ndarray:
    """The reference's velocities and accelerations smoothed over :data:`SMOOTH_S` seconds (Gaussian σ)."""
    return smooth(x, SMOOTH_S * fps)


def _derivatives(x: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed first and second time derivatives of [T, ...] samples (central differences, Gaussian σ)."""
    if len(x) < 2:
        return np.zeros_like(x), np.zeros_like(x)
    v = _smooth(np.gradient(x, axis=0) * fps, fps)
    return v, _smooth(np.gradient(v, axis=0) * fps, fps)


@dataclass
class Reference:
    """The reference motion as the tracker reads it (per reference frame; :meth:`sample` interpolates).

    Attributes:
        model: the simulated robot (:func:`sim_model`).
        emb: the embodiment.
        fps: frames per second.
        qpos: [T, 7 + d]; qvel, qacc: [T, nv] (MuJoCo's tangent space: root linear velocity in the world frame,
            angular velocity in the root frame), smoothed.
        dq: [T − 1, nv] ``mj_differentiatePos`` between consecutive frames (per frame, not per second).
        feet: bool [T, 2] (left, right) scheduled foot contact.
        com, com_vel, com_acc: [T, 3] whole-body centre of mass (m, m/s, m/s²).
        plan, plan_vel, plan_acc: [T, 3] the balanced CoM plan (:func:`br_sdk.physics.tracker_balance.balanced_com`;
            the reference's CoM when ``balance`` is off).
        foot_pos, foot_vel, foot_acc: [T, 2, 3] origin of each foot link; foot_rot: [T, 2, 3, 3].
        root_omega: [T, 3] root angular velocity in the world frame; root_alpha: [T, 3] its derivative.
        keypoints: [T, 18, 3] m (MuJoCo FK).
        wrench: None, or [T, 2, 6] the contact wrenches of a dynamic reference (:func:`is_dynamic`): per foot the
            ground's force (N) and moment (N·m, about the centre of the foot's sole points), world frame.
    """

    model: mujoco.MjModel
    emb: Embodiment
    fps: float
    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    dq: np.ndarray
    feet: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    com_acc: np.ndarray
    foot_pos: np.ndarray
    foot_vel: np.ndarray
    foot_acc: np.ndarray
    foot_rot: np.ndarray
    root_omega: np.ndarray
    root_alpha: np.ndarray
    keypoints: np.ndarray
    plan: np.ndarray
    plan_vel: np.ndarray
    plan_acc: np.ndarray
    wrench: np.ndarray | None = None
    extras: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return len(self.qpos)

    def index(self, t: float) -> tuple[int, float]:
        """(frame k, fraction a in [0, 1)) of time ``t`` s, clamped to the motion."""
        u = min(max(t * self.fps, 0.0), self.num_frames - 1.0)
        k = min(int(u), self.num_frames - 2) if self.num_frames > 1 else 0
        return k, u - k

    def sample_qpos(self, t: float) -> np.ndarray:
        """[7 + d] the reference pose at time ``t`` s (root orientation interpolated on the sphere)."""
        k, a = self.index(t)
        out = self.qpos[k].copy()
        if self.num_frames > 1 and a > 0:
            mujoco.mj_integratePos(self.model, out, self.dq[k], a)
        return out

    def lerp(self, x: np.ndarray, t: float) -> np.ndarray:
        """Linear interpolation of per-frame samples ``x`` [T, ...] at time ``t`` s."""
        k, a = self.index(t)
        if self.num_frames == 1:
            return x[0]
        return (1.0 - a) * x[k] + a * x[k + 1]


def keypoint_sites(emb: Embodiment) -> tuple[np.ndarray, np.ndarray]:
    """(bodies int [18], offsets float64 [18, 3]) of the 18 keypoints in ``emb.model``."""
    pts = emb.keypoint_points()
    bodies = np.array([mujoco.mj_name2id(emb.model, mujoco.mjtObj.mjOBJ_BODY, b) for b, _ in pts])
    return bodies, np.array([o for _, o in pts], np.float64)


def _points(data: mujoco.MjData, bodies: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    return data.xpos[bodies] + np.einsum("kij,kj->ki", data.xmat[bodies].reshape(-1, 3, 3), offsets)


ANKLE_RADIUS = 0.06
"""m: the joints of a foot's ankle are the hinges within this distance of the foot link's origin."""


def ankle_reach(emb: Embodiment, model: mujoco.MjModel) -> np.ndarray:
    """float64 [2, 2]: per foot (left, right), how far (m) the centre of pressure can be from the ankle along the
    foot's forward (x) and lateral (y) axes with the robot's whole weight on that foot: the ankle pitch's effort limit
    over m·g for x, the ankle roll's for y (inf where the ankle has no such joint: the leg above carries that moment).
    Ankle joints: hinges within :data:`ANKLE_RADIUS` of the foot link's origin at the nominal pose, a pitch when their
    axis is along the foot's lateral axis, a roll when along its forward axis."""
    d = emb.nominal_data(model)
    effort = dict(zip(emb.joint_names, effort_limits(emb), strict=True))
    weight = float(model.body_subtreemass[int(model.jnt_bodyid[0])]) * GRAVITY
    out = np.full((2, 2), np.inf)
    for f, side in enumerate(("left", "right")):
        foot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, emb.spec.feet[side].link)
        r = d.xmat[foot].reshape(3, 3)
        body = foot
        while body > 0:
            for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]):
                name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
                if (model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or name not in effort
                        or np.linalg.norm(d.xanchor[j] - d.xpos[foot]) > ANKLE_RADIUS):
                    continue
                along = np.abs(r.T @ d.xaxis[j])  # the axis in the foot frame
                if along[1] > 0.7:  # pitch: moves the centre of pressure forward and back
                    out[f, 0] = min(out[f, 0], effort[name] / weight)
                elif along[0] > 0.7:  # roll: sideways
                    out[f, 1] = min(out[f, 1], effort[name] / weight)
            body = int(model.body_parentid[body])
    return out


def ankle_reachable(soles: np.ndarray, counts: tuple[int, int], foot_pos: np.ndarray, foot_rot: np.ndarray,
                    reach: np.ndarray) -> np.ndarray:
    """The sole points [T, P, 3] (the left foot's ``counts[0]`` first) moved, in each foot's frame, to within
    ``reach`` [2, 2] (:func:`ankle_reach`) of the foot link's origin ``foot_pos`` [T, 2, 3] (orientation ``foot_rot``
    [T, 2, 3, 3]) along x and y: the part of each sole where the ankle's torque can hold the centre of pressure.
    Points already inside are unchanged."""
    out = np.array(soles, np.float64)
    at = 0
    for f, c in enumerate(counts):
        sl = slice(at, at + c)
        at += c
        if not np.isfinite(reach[f]).any():
            continue
        loc = np.einsum("tji,tpj->tpi", foot_rot[:, f], out[:, sl] - foot_pos[:, f, None])
        loc[..., :2] = np.clip(loc[..., :2], -reach[f], reach[f])
        out[:, sl] = foot_pos[:, f, None] + np.einsum("tij,tpj->tpi", foot_rot[:, f], loc)
    return out


def is_dynamic(robot_motion: RobotMotion) -> bool:
    """Whether a motion is the dynamics stage's solved output (:mod:`br_sdk.physics.trajopt`): it carries contact
    wrenches and, when it says, ``extras["physics_ok"]`` is true (a failed solve keeps the kinematic reference)."""
    ok = robot_motion.extras.get("physics_ok")
    return robot_motion.contact_force is not None and (ok is None or bool(np.asarray(ok)))


def reference_schedule(robot_motion: RobotMotion, emb: Embodiment) -> np.ndarray:
    """bool [T, P] the sole-point schedule the tracker follows: a dynamic reference's support (every sole point of a
    supporting foot, ``extras["support"]`` [T, 2], the feet its wrenches act on); otherwise
    :func:`br_sdk.physics.contacts.contact_schedule`."""
    support = robot_motion.extras.get("support")
    if is_dynamic(robot_motion) and support is not None and np.shape(support) == (robot_motion.num_frames, 2):
        return np.repeat(np.asarray(support, bool), emb.sole_counts, axis=1)
    return contact_schedule(robot_motion, emb)


def _reference_velocity(robot_motion: RobotMotion, model: mujoco.MjModel, qpos: np.ndarray,
                        dq: np.ndarray) -> np.ndarray:
    """[T, nv] the reference's velocity: a dynamic reference's stored ``extras["qvel"]`` (the solved velocities,
    MuJoCo's tangent space), else central differences of the poses, smoothed."""
    t, fps = len(qpos), float(robot_motion.fps)
    stored = robot_motion.extras.get("qvel")
    if is_dynamic(robot_motion) and stored is not None and np.shape(stored) == (t, model.nv):
        return np.asarray(stored, np.float64)
    vel_fwd = dq * fps  # velocity between frames i and i + 1
    qvel = np.empty((t, model.nv))
    qvel[0], qvel[-1] = vel_fwd[0], vel_fwd[-1]
    qvel[1:-1] = 0.5 * (vel_fwd[:-1] + vel_fwd[1:])
    return _smooth(qvel, fps)


def make_reference(robot_motion: RobotMotion, emb: Embodiment, model: mujoco.MjModel,
                   contacts: np.ndarray | None = None, *, balance: bool = True) -> Reference:
    """Everything the tracker reads from the reference, computed once.

    Args:
        robot_motion: the motion (for ``emb``), T ≥ 2 frames.
        emb: the robot.
        model: the simulated robot (:func:`sim_model`).
        contacts: bool [T, P] sole-point schedule (:func:`reference_schedule` when None).
        balance: plan a balanced CoM (:mod:`br_sdk.physics.tracker_balance`), for a dynamic reference
            (:func:`is_dynamic`) too: Atlas's reach optimised by the dynamics stage executes with the plan and falls
            at frame 54 without it (docs/execution.md, "Dynamic references").
    """
    check_robot(robot_motion, emb)
    qpos = robot_motion.qpos()
    t, fps = len(qpos), float(robot_motion.fps)
    if t < 2:
        raise ExecutionError("a motion to execute needs at least 2 frames", field="frames")
    dynamic = is_dynamic(robot_motion)
    sched = reference_schedule(robot_motion, emb) if contacts is None else np.asarray(contacts, bool)
    if sched.shape != (t, sum(emb.sole_counts)):
        raise ExecutionError(f"contacts must have shape [{t}, {sum(emb.sole_counts)}], got {list(sched.shape)}",
                             field="contacts")
    feet = foot_contacts(sched, emb)
    dq = np.stack([_diff(model, qpos[i], qpos[i + 1]) for i in range(t - 1)])
    qvel = _reference_velocity(robot_motion, model, qpos, dq)
    qacc = _smooth(np.gradient(qvel, axis=0) * fps, fps)
    data = mujoco.MjData(model)
    root = int(model.jnt_bodyid[0])
    foot_bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, emb.spec.feet[s].link) for s in ("left", "right")]
    kb, ko = keypoint_sites(emb)
    com = np.empty((t, 3))
    fpos = np.empty((t, 2, 3))
    frot = np.empty((t, 2, 3, 3))
    rrot = np.empty((t, 3, 3))
    kps = np.empty((t, 18, 3))
    for i in range(t):
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        com[i] = data.subtree_com[root]
        fpos[i] = data.xpos[foot_bodies]
        frot[i] = data.xmat[foot_bodies].reshape(2, 3, 3)
        rrot[i] = data.xmat[root].reshape(3, 3)
        kps[i] = _points(data, kb, ko)
    com_vel, com_acc = _derivatives(com, fps)
    foot_vel, foot_acc = _derivatives(fpos, fps)
    omega = np.einsum("tij,tj->ti", rrot, qvel[:, 3:6])
    alpha = _smooth(np.gradient(omega, axis=0) * fps, fps)
    if balance:
        soles = emb.soles(robot_motion.root_pos, robot_motion.root_quat, robot_motion.dof_pos).astype(np.float64)
        plan = balanced_com(com, ankle_reachable(soles, emb.sole_counts, fpos, frot, ankle_reach(emb, model)), sched,
                            fps)
        plan_vel, plan_acc = _derivatives(plan, fps)
    else:
        plan, plan_vel, plan_acc = com, com_vel, com_acc
    return Reference(model=model, emb=emb, fps=fps, qpos=qpos, qvel=qvel, qacc=qacc, dq=dq, feet=feet, com=com,
                     com_vel=com_vel, com_acc=com_acc, foot_pos=fpos, foot_vel=foot_vel, foot_acc=foot_acc,
                     foot_rot=frot, root_omega=omega, root_alpha=alpha, keypoints=kps, plan=plan, plan_vel=plan_vel,
                     plan_acc=plan_acc, extras={"schedule": sched},
                     wrench=np.asarray(robot_motion.contact_force, np.float64) if dynamic else None)


# ------------------------------------------------------------------------------------------------ trackers
class Tracker(Protocol):
    """What :func:`execute` drives: ``reset`` once per execution, then ``step`` at every simulation step."""

    def reset(self, reference: Reference) -> None:
        """Prepare for a new execution of ``reference`` (its ``model`` is the simulated robot)."""

    def step(self, state: mujoco.MjData) -> np.ndarray:
        """Joint torques [d] (N·m; the DoF order of the embodiment) for the simulation state ``state`` at
        ``state.time`` s (after ``mj_step1``: kinematics, mass matrix and bias forces are current)."""


def rotation_error(r_target: np.ndarray, r: np.ndarray) -> np.ndarray:
    """[3] rotation vector (rad, world frame) that turns rotation matrix ``r`` [3, 3] into ``r_target`` [3, 3]."""
    return rotation_vector(r_target @ r.T)


FOOTPRINT_RATIO = 0.7
"""The tracker's contact forces act at the simulation's contacts instead of the spec's sole corners when a foot's
collision geoms cover less than this share of its corners' footprint at the nominal pose."""


def _hull_area(pts: np.ndarray) -> float:
    """m²: area of the convex hull of [N, 2] points (0 when degenerate)."""
    if len(pts) < 3:
        return 0.0
    try:
        return float(ConvexHull(pts).volume)
    except QhullError:
        return 0.0


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


ROOT_BANDWIDTH = 2.64
"""Natural frequency of the root and centre-of-mass tasks, in units of the leg's pendulum frequency √(g / ℓ)."""
FOOT_BANDWIDTH = 3.73
"""Natural frequency of the swing-foot task, in units of √(g / ℓ)."""
POSTURE_BANDWIDTH = 3.23
"""Natural frequency of the posture task, in units of √(g / ℓ)."""
FORCE_REG_WEIGHT = 0.1
"""The contact-force regularisation is this over (m·g)²: the same pull on forces in units of the robot's weight."""
SETTLE_HEIGHT_SIM = 0.0005
"""m: ``settle_height`` where the forces act at the simulation's contacts (a corner that does not touch carries
nothing there); :data:`SETTLE_HEIGHT_CORNERS` where they act at the spec's corners."""
SETTLE_HEIGHT_CORNERS = 0.003


def leg_length(emb: Embodiment) -> float:
    """m: the height of the hips (mean of the two hip keypoints) above the lowest sole point at the nominal pose."""
    d = emb.nominal_data()
    kp = _points(d, *keypoint_sites(emb))
    sole = emb.soles(d.qpos[None, :3].astype(np.float32), d.qpos[None, 3:7].astype(np.float32),
                     d.qpos[None, 7:].astype(np.float32))[0]
    hips = kp[[KEYPOINT_INDEX["left_hip"], KEYPOINT_INDEX["right_hip"]], 2].mean()
    return float(hips - np.min(sole[:, 2]))


@dataclass
class QPGains:
    """Task gains and weights of :class:`WholeBodyQP` (stiffness kp 1/s², damping kd 1/s, weight w on the squared
    acceleration error of the task).

    The fields left at None follow the robot (:meth:`for_robot`), from its leg length ℓ (:func:`leg_length`), mass
    m and contact model:

    - stiffness and damping of each task: ``kp = ω²``, ``kd = 2 ω`` (critically damped) with ``ω = n √(g / ℓ)``, a
      fixed multiple n of the leg's inverted-pendulum frequency (:data:`ROOT_BANDWIDTH` for the root and the CoM,
      :data:`FOOT_BANDWIDTH` for the swing feet, :data:`POSTURE_BANDWIDTH` for the posture): a longer leg falls
      more slowly and is tracked more softly, with the same damping ratio;
    - ``force_reg = FORCE_REG_WEIGHT / (m g)²``: the regularisation of the contact forces is the same in units of
      the robot's weight;
    - ``settle_height`` (:data:`SETTLE_HEIGHT_SIM` / :data:`SETTLE_HEIGHT_CORNERS`): by the contact model.

    The effort limits enter as constraints: the torque bounds of the QP and the ankles' reach, which bounds the
    centre of pressure of the balanced plan (:func:`ankle_reach`). The task weights are ratios between tasks and do
    not depend on the robot.
    """

    root_kp: float | None = None
    root_kd: float | None = None
    root_pos_w: float = 10.0
    root_rot_w: float = 300.0
    com_kp: float | None = None
    com_kd: float | None = None
    com_w: float = 300.0
    """The centre of mass weighs as much as the root's orientation: with less, the posture and root tasks let the CoM
    fall behind the plan in single support and walks fall within a few steps (docs/execution.md)."""
    foot_kp: float | None = None
    foot_kd: float | None = None
    swing_w: float = 100.0
    stance_w: float = 1000.0
    stance_kd: float = 20.0
    posture_kp: float | None = None
    posture_kd: float | None = None
    posture_w: float = 1.0
    qacc_reg: float = 1e-4
    force_reg: float | None = None
    wrench_w: float = 1.0
    """Weight of a dynamic reference's contact wrenches (:attr:`Reference.wrench`): per standing foot,
    ``wrench_w · (‖F − F*‖² / (m g)² + ‖M − M*‖² / (m g a)²)`` on the QP's force variables, with ``a`` the foot's
    half-length (its sole points' largest distance from their centre). It chooses how the load is shared between the
    feet and where each foot's centre of pressure lies; the total force still follows the CoM task."""
    step_gain: float = 1.5
    """Gain on the capture-point error added to the swing feet's targets (foot placement for balance)."""
    anchor_s: float = 0.1
    """s: time constant of the anchor, the horizontal offset of the stance feet from the reference's, added to the
    root, CoM and swing-foot targets (the robot keeps to where it stands instead of sliding back to the reference)."""
    ramp_s: float = 0.08
    """Seconds over which a foot's force bound ramps up after touch-down and down before lift-off."""
    settle_kp: float = 100.0
    settle_height: float | None = None
    """A stance sole point higher than ``settle_height`` (m) is pulled down with stiffness ``settle_kp`` (1/s²)."""
    force_height: float = 0.015
    """m: a stance sole point higher than this carries no force in the QP."""
    sim_contacts: bool | None = None
    """Contact forces act where the feet's collision geoms touch the ground in the simulation (True) or at the
    spec's sole corners within ``force_height`` of the ground (False); None: the simulation's contacts when the feet's
    geoms are narrower than their corners (:data:`FOOTPRINT_RATIO`), else the corners."""
    touch_height: float = 0.03
    """m: a scheduled stance foot counts as a contact only when its lowest sole point is below this height; it has
    *landed* when that point is below ``force_height``."""
    land_speed: float = 0.3
    """m/s: a stance sole point above ``settle_height``, or of a stance foot that touches nothing in the simulation, is
    driven down at this speed (plus ``settle_kp``), so a foot that comes down late keeps landing instead of stopping
    in the air."""

    def for_robot(self, emb: Embodiment, *, sim_contacts: bool) -> QPGains:
        """A copy with the fields left at None set by the rule of the class docstring for robot ``emb``
        (``sim_contacts``: whether the forces act at the simulation's contacts)."""
        omega = np.sqrt(GRAVITY / leg_length(emb))
        weight = float(emb.model.body_subtreemass[int(emb.model.jnt_bodyid[0])]) * GRAVITY
        rule = {"force_reg": FORCE_REG_WEIGHT / weight ** 2,
                "settle_height": SETTLE_HEIGHT_SIM if sim_contacts else SETTLE_HEIGHT_CORNERS}
        for task, n in (("root", ROOT_BANDWIDTH), ("com", ROOT_BANDWIDTH), ("foot", FOOT_BANDWIDTH),
                        ("posture", POSTURE_BANDWIDTH)):
            rule[f"{task}_kp"] = float((n * omega) ** 2)
            rule[f"{task}_kd"] = float(2.0 * n * omega)
        return replace(self, **{k: v for k, v in rule.items() if getattr(self, k) is None})


class _Cost:
    """The QP's cost ½ xᵀ H x + fᵀ x over x = [qacc (nv), β (nb)]; tasks add to the qacc block."""

    def __init__(self, n: int, nv: int) -> None:
        self.H = np.zeros((n, n))
        self.f = np.zeros(n)
        self.Hq = self.H[:nv, :nv]
        self.fq = self.f[:nv]

    def task(self, j: np.ndarray, a: np.ndarray, w: float) -> None:
        """Add w ‖J qacc − a‖² (J [k, nv], a [k]) to the cost."""
        jw = j.T * w
        self.Hq[:] += jw @ j
        self.fq[:] -= jw @ a


class WholeBodyQP:
    """Whole-body inverse-dynamics QP (TSID-style) solved at every simulation step with DAQP.

    Variables ``x = [qacc (nv), β (4P)]``: generalised accelerations and the magnitudes of the friction-pyramid edges
    (:data:`FRICTION`, 4 edges) at the P sole points. With ``M``, ``h`` (bias minus passive forces) and the sole
    points' Jacobians ``J_c``, the contact generalised force is ``J_cᵀ E β``.

    - Equality: the 6 floating-base rows ``M_u qacc + h_u = (J_cᵀ E β)_u`` (no force at the root).
    - Inequalities: torque limits ``|M_a qacc + h_a − (J_cᵀ E β)_a| ≤ τ_max``; ``0 ≤ β ≤ w · β_max`` per sole point,
      where ``w`` is 0 for a foot in the air or a corner above ``force_height``, and, while the other foot stands,
      ramps 0 → 1 over ``ramp_s`` after a scheduled touch-down and 1 → 0 before a scheduled lift-off.
    - Stance: a foot stands when the schedule says so *and* its lowest sole point is below ``touch_height`` in the
      simulation; it has *landed* once that point is below ``force_height``. When a touch-down comes late, the foot
      that stood keeps standing, and the schedule's ramp does not unload it, until the other one has landed; a stance
      corner above ``settle_height``, and every corner of a stance foot none of whose geoms touches the ground in the
      simulation, keeps coming down (``land_speed``) instead of being held where it is (a foot held a few mm in the
      air carries nothing, and the other foot alone then carries a CoM planned between both).
    - Cost (weighted least squares on task accelerations; PD feedback to the reference plus its feed-forward
      acceleration): stance sole points at zero acceleration (velocity damping; a lifted corner is pulled down);
      swing feet's origin (reference + anchor + capture-point step) and a flat sole with the reference's heading;
      the centre of mass along the balanced plan (:mod:`br_sdk.physics.tracker_balance`) + anchor; the root position
      (reference, moved with the plan and the anchor) and orientation; the posture (all joints, reference angles);
      small regularisation of ``qacc`` and ``β``; for a dynamic reference, each loaded foot's wrench (force and
      moment about the centre of its sole points) near the reference's (:attr:`QPGains.wrench_w`).
    - Anchor: the low-passed horizontal offset of the stance feet from the reference's feet; the robot keeps to
      where it stands instead of being pulled back to the reference's footprints.
    - Capture-point step: ``step_gain · ((c − c*) + (ċ − ċ*) / ω₀)`` (horizontal; ω₀ = √(g / z_c)) is added to the
      swing foot's target, so a CoM that runs ahead or lags is caught by the next step.

    Torques are ``τ = M_a qacc + h_a − (J_cᵀ E β)_a`` clamped to the limits.
    """

    def __init__(self, gains: QPGains | None = None, *, friction: float = FRICTION) -> None:
        self.given = gains or QPGains()
        self.gains = self.given  # at reset: ``given`` with the robot's gains (QPGains.for_robot) filled in
        self.friction = friction
        self.failures = 0

    # ------------------------------------------------------------------------------------------------- setup
    def reset(self, reference: Reference) -> None:
        self.ref = reference
        m, emb = reference.model, reference.emb
        self.model = m
        self.nv = m.nv
        self.root = int(m.jnt_bodyid[0])
        self.act = actuator_dofs(m, emb)
        self.tau_max = effort_limits(emb)
        self.feet_body = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, emb.spec.feet[s].link)
                          for s in ("left", "right")]
        nl, nr = emb.sole_counts
        self.sole_foot = np.array([0] * nl + [1] * nr)
        self.sole_body = np.array([self.feet_body[f] for f in self.sole_foot])
        self.sole_off = np.array([p for _, p in emb.sole_points()], np.float64)
        self.np = len(self.sole_off)
        mu = self.friction
        edges = np.array([[mu, 0, 1], [-mu, 0, 1], [0, mu, 1], [0, -mu, 1]], np.float64)
        self.edges = edges / np.linalg.norm(edges, axis=1, keepdims=True)  # [4, 3] unit forces
        self.nb = 4 * self.np
        self.n = self.nv + self.nb
        mass = float(m.body_subtreemass[self.root])
        self.weight = mass * float(np.linalg.norm(m.opt.gravity))
        self.beta_max = 3.0 * self.weight / max(1, min(nl, nr))  # per edge: far above any standing load
        half = [np.linalg.norm(self.sole_off[self.sole_foot == f] - self.sole_off[self.sole_foot == f].mean(0),
                               axis=1).max() for f in range(2)]
        self.moment_scale = self.weight * max(float(np.mean(half)), 0.02)  # N·m: the weight at a foot's edge
        nom = emb.nominal_data(m)
        r0 = nom.xmat[self.root].reshape(3, 3)
        yaw0 = np.arctan2(r0[1, 0], r0[0, 0])
        self.foot_flat = [_rot_z(-yaw0) @ nom.xmat[b].reshape(3, 3) for b in self.feet_body]  # heading 0, sole flat
        self._geom_foot = np.full(m.ngeom, -1)
        for f, b in enumerate(self.feet_body):  # geoms of each foot link and the bodies below it
            sub = {b}
            for body in range(m.nbody):
                a = body
                while a > 0 and a not in sub:
                    a = int(m.body_parentid[a])
                if a in sub:
                    sub.add(body)
            self._geom_foot[np.isin(m.geom_bodyid, list(sub))] = f
        self.sim_contacts = self.given.sim_contacts
        if self.sim_contacts is None:
            self.sim_contacts = self._geoms_narrower_than_soles(emb)
        self.gains = self.given.for_robot(emb, sim_contacts=self.sim_contacts)
        self.tau = np.zeros(m.nu)
        self.anchor = np.zeros(2)
        self.stance = [False, False]
        self.failures = 0
        self._jp = np.zeros((3, self.nv))
        self._jr = np.zeros((3, self.nv))
        self._m = np.zeros((self.nv, self.nv))
        self._jc = np.zeros((3, self.nv))
        parts = {"qvel": reference.qvel, "qacc": reference.qacc, "com": reference.com, "com_vel": reference.com_vel,
                 "com_acc": reference.com_acc, "plan": reference.plan, "plan_vel": reference.plan_vel,
                 "plan_acc": reference.plan_acc, "root_omega": reference.root_omega,
                 "root_alpha": reference.root_alpha, "foot_pos": reference.foot_pos, "foot_vel": reference.foot_vel,
                 "foot_acc": reference.foot_acc}
        if reference.wrench is not None:
            parts["wrench"] = reference.wrench
        cols, self._slices, at = [], {}, 0
        for name, x in parts.items():  # one [T, K] table: one interpolation per step
            x = x.reshape(len(x), -1)
            self._slices[name] = slice(at, at + x.shape[1])
            at += x.shape[1]
            cols.append(x)
        self._table = np.ascontiguousarray(np.hstack(cols))
        nu = len(self.act)
        self._A = np.zeros((6 + nu, self.n))
        self._bu = np.concatenate([np.full(self.nv, 1e30), np.zeros(self.nb), np.zeros(6 + nu)])
        self._bl = np.concatenate([np.full(self.nv, -1e30), np.zeros(self.nb), np.zeros(6 + nu)])
        self._sense = np.zeros(len(self._bu), dtype=np.int32)
        self._sense[self.n:self.n + 6] = 5  # the floating-base rows are equalities
        # foot force-bound ramps from the schedule: per foot, per frame, the weight at frame times
        self.ramp = self._ramps(reference.feet, reference.fps)

    def _ramps(self, feet: np.ndarray, fps: float) -> np.ndarray:
        """float [T, 2]: per foot, distance in seconds to the nearest scheduled switch inside its contact run, over
        ``ramp_s`` and clipped to [0, 1] (runs touching the clip's ends do not ramp there); 1 throughout a contact
        while the other foot is in the air."""
        t = len(feet)
        out = np.zeros((t, 2))
        r = max(self.gains.ramp_s, 1e-6)
        for f in range(2):
            c = feet[:, f]
            i = 0
            while i < t:
                if not c[i]:
                    i += 1
                    continue
                j = i
                while j < t and c[j]:
                    j += 1
                k = np.arange(i, j)
                up = (k - i + 0.5) / fps / r if i > 0 else np.full(len(k), np.inf)
                down = (j - 0.5 - k) / fps / r if j < t else np.full(len(k), np.inf)
                out[i:j, f] = np.clip(np.minimum(up, down), 0.0, 1.0)
                i = j
        # a foot ramps only while the other one stands (no double support: no ramp)
        return np.where(feet[:, ::-1], out, feet.astype(float))

    def _geoms_narrower_than_soles(self, emb: Embodiment) -> bool:
        """At the nominal pose, does either foot's contact footprint in the simulation (convex hull of its contacts
        with the ground) cover less than :data:`FOOTPRINT_RATIO` of its sole corners' hull (or touch nothing)?"""
        m = self.model
        nom = emb.nominal_data(m, forward=True)
        corners = nom.xpos[self.sole_body] + np.einsum("kij,kj->ki", nom.xmat[self.sole_body].reshape(-1, 3, 3),
                                                       self.sole_off)
        for f in range(2):
            pts = np.asarray(self._foot_contacts(nom, f, 10 ** 6)).reshape(-1, 3)
            if _hull_area(pts[:, :2]) < FOOTPRINT_RATIO * _hull_area(corners[self.sole_foot == f, :2]):
                return True
        return False

    def _foot_contacts(self, d: mujoco.MjData, f: int, k: int) -> list[np.ndarray]:
        """At most ``k`` world positions [3] of the simulation's contacts between foot ``f`` and the ground: all of
        them when few, else the extremes along the foot's axes."""
        if d.ncon == 0:
            return []
        geom = d.contact.geom
        gf, gb = self._geom_foot[geom], self.model.geom_bodyid[geom]
        sel = ((gf[:, 0] == f) & (gb[:, 1] == 0)) | ((gf[:, 1] == f) & (gb[:, 0] == 0))
        pts = list(d.contact.pos[sel])
        if len(pts) <= k:
            return pts
        p = np.array(pts)
        r = d.xmat[self.feet_body[f]].reshape(3, 3)
        loc = (p - p.mean(0)) @ r
        pick: list[int] = []
        for i in (np.argmax(loc[:, 0]), np.argmin(loc[:, 0]), np.argmax(loc[:, 1]), np.argmin(loc[:, 1])):
            if int(i) not in pick:
                pick.append(int(i))
        pick += [i for i in np.argsort(-np.linalg.norm(loc[:, :2], axis=1)) if i not in pick]
        return [p[i] for i in pick[:k]]

    def _flat(self, r: np.ndarray, f: int) -> np.ndarray:
        """[3, 3] foot ``f``'s orientation with the heading of ``r`` and its sole flat on the ground (as standing)."""
        r_rel = r @ self.foot_flat[f].T
        return _rot_z(np.arctan2(r_rel[1, 0], r_rel[0, 0])) @ self.foot_flat[f]

    # -------------------------------------------------------------------------------------------------- step
    def step(self, state: mujoco.MjData) -> np.ndarray:
        d = state
        qref, kn, r = self._reference_at(float(d.time))
        foot_ref = r["foot_pos"].reshape(2, 3)
        sole_pos, stance, landed = self._detect_stance(d, kn)
        off = self._anchor_offset(d, foot_ref, stance)
        mujoco.mj_fullM(self.model, d, self._m)
        cost = _Cost(self.n, self.nv)
        self._root_and_posture_tasks(cost, d, qref, r, off)
        cp_err = self._com_task(cost, d, r, off)
        sole_w, jsole, app = self._foot_tasks(cost, d, r, kn, sole_pos, stance, landed, off, cp_err)
        if "wrench" in r:
            self._wrench_task(cost, r["wrench"].reshape(2, 6), sole_pos, sole_w, app)
        return self._solve(cost, d, sole_w, jsole)

    def _reference_at(self, t: float) -> tuple[np.ndarray, int, dict[str, np.ndarray]]:
        """(reference pose [7 + d] at time ``t`` s, the nearest frame, the interpolated per-frame quantities by
        name: qvel, qacc, com, plan, foot_pos, ... flattened)."""
        ref = self.ref
        qref = ref.sample_qpos(t)
        k, frac = ref.index(t)
        row = self._table[k] if ref.num_frames == 1 else (1.0 - frac) * self._table[k] + frac * self._table[k + 1]
        r = {name: row[sl] for name, sl in self._slices.items()}
        kn = min(k + (1 if frac >= 0.5 else 0), ref.num_frames - 1)  # the nearest frame
        return qref, kn, r

    def _detect_stance(self, d: mujoco.MjData, kn: int) -> tuple[np.ndarray, list[bool], list[bool]]:
        """(sole points [P, 3] in the world, stance [2], landed [2]) per the class docstring's stance rule at
        reference frame ``kn``; remembers the stance for the next step."""
        g, ref = self.gains, self.ref
        sole_pos = d.xpos[self.sole_body] + np.einsum("kij,kj->ki", d.xmat[self.sole_body].reshape(-1, 3, 3),
                                                      self.sole_off)
        lowest = [float(sole_pos[self.sole_foot == f, 2].min()) for f in range(2)]
        low = [z < g.touch_height for z in lowest]
        stance = [bool(ref.feet[kn, f]) and low[f] for f in range(2)]
        landed = [stance[f] and lowest[f] < g.force_height for f in range(2)]
        for f in range(2):  # a late touch-down: the foot that stood keeps standing until the other one has landed
            if not stance[f] and self.stance[f] and low[f] and not landed[1 - f]:
                stance[f] = True
                landed[f] = lowest[f] < g.force_height
        self.stance = stance
        return sole_pos, stance, landed

    def _anchor_offset(self, d: mujoco.MjData, foot_ref: np.ndarray, stance: list[bool]) -> np.ndarray:
        """[3] m: the anchor (class docstring) after this step's update, as a horizontal offset; ``foot_ref`` [2, 3]
        the reference's foot origins."""
        g = self.gains
        if any(stance):  # anchor: where the stance feet stand against where the reference has them (xy)
            meas = np.mean([d.xpos[self.feet_body[f], :2] - foot_ref[f, :2] for f in range(2) if stance[f]], 0)
            self.anchor += min(1.0, self.model.opt.timestep / max(g.anchor_s, 1e-6)) * (meas - self.anchor)
        return np.array([self.anchor[0], self.anchor[1], 0.0])

    def _root_and_posture_tasks(self, cost: _Cost, d: mujoco.MjData, qref: np.ndarray, r: dict,
                                off: np.ndarray) -> None:
        """Root position (free joint: world-frame linear acceleration of the root origin, moved with the plan and
        the anchor ``off`` [3] m) and posture (reference joint angles), both diagonal in qacc; the root orientation
        in the world frame."""
        m, g, nv, v = self.model, self.gains, self.nv, d.qvel
        vref, aref = r["qvel"], r["qacc"]
        shift = r["plan"] - r["com"]  # the balanced plan moves the root with the CoM
        shift_v = r["plan_vel"] - r["com_vel"]
        shift_a = r["plan_acc"] - r["com_acc"]
        a = (aref[:3] + shift_a + g.root_kp * (qref[:3] + shift + off - d.qpos[:3])
             + g.root_kd * (vref[:3] + shift_v - v[:3]))
        qerr = np.empty(nv)
        mujoco.mj_differentiatePos(m, qerr, 1.0, d.qpos, qref)
        ap = aref[6:] + g.posture_kp * qerr[6:] + g.posture_kd * (vref[6:] - v[6:])
        diag = np.full(nv, g.qacc_reg)
        diag[:3] += g.root_pos_w
        diag[6:] += g.posture_w
        cost.Hq[np.diag_indices(nv)] += diag
        cost.fq[:3] -= g.root_pos_w * a
        cost.fq[6:] -= g.posture_w * ap
        jp, jrot = self._jp, self._jr
        mujoco.mj_jacBody(m, d, jp, jrot, self.root)
        r_ref = np.empty(9)
        mujoco.mju_quat2Mat(r_ref, qref[3:7])
        a = (r["root_alpha"] + g.root_kp * rotation_error(r_ref.reshape(3, 3), d.xmat[self.root].reshape(3, 3))
             + g.root_kd * (r["root_omega"] - jrot @ v))
        cost.task(jrot, a, g.root_rot_w)

    def _com_task(self, cost: _Cost, d: mujoco.MjData, r: dict, off: np.ndarray) -> np.ndarray:
        """The centre of mass along the balanced plan + anchor ``off`` [3] m. Returns the capture-point error [3] m
        (× ``step_gain``, z = 0) that the swing feet add to their targets."""
        g, v = self.gains, d.qvel
        jc = self._jc
        mujoco.mj_jacSubtreeCom(self.model, d, jc, self.root)
        com_t, com_v = r["plan"] + off, r["plan_vel"]
        com, vcom = d.subtree_com[self.root], jc @ v
        a = r["plan_acc"] + g.com_kp * (com_t - com) + g.com_kd * (com_v - vcom)
        cost.task(jc, a, g.com_w)
        omega0 = np.sqrt(GRAVITY / max(com_t[2], 0.1))
        cp_err = g.step_gain * ((com - com_t) + (vcom - com_v) / omega0)
        cp_err[2] = 0.0
        return cp_err

    def _foot_tasks(self, cost: _Cost, d: mujoco.MjData, r: dict, kn: int, sole_pos: np.ndarray,
                    stance: list[bool], landed: list[bool], off: np.ndarray,
                    cp_err: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stance feet (:meth:`_stance_foot`) and swing feet (:meth:`_swing_foot`). Returns (force-bound weight
        per sole point [P] in [0, 1], the Jacobian of each sole point's force application point [P, 3, nv], those
        points [P, 3] m in the world)."""
        ramp = self.ramp[kn]
        sole_w = np.zeros(self.np)
        jsole = np.zeros((self.np, 3, self.nv))
        app = sole_pos.copy()
        for f in range(2):
            jpf, jrf = np.zeros((3, self.nv)), np.zeros((3, self.nv))
            mujoco.mj_jacBody(self.model, d, jpf, jrf, self.feet_body[f])
            if stance[f]:
                # the scheduled ramp unloads a foot only once the other one stands on the ground
                w_f = ramp[f] if self.ref.feet[kn, f] and landed[1 - f] else 1.0
                self._stance_foot(cost, d, f, jpf, jrf, sole_pos, w_f, sole_w, jsole, app)
            else:
                self._swing_foot(cost, d, f, jpf, jrf, r, kn, off, cp_err)
        return sole_w, jsole, app

    def _stance_foot(self, cost: _Cost, d: mujoco.MjData, f: int, jpf: np.ndarray, jrf: np.ndarray,
                     sole_pos: np.ndarray, w_f: float, sole_w: np.ndarray, jsole: np.ndarray,
                     app: np.ndarray) -> None:
        """Foot ``f`` stands: its sole points at zero acceleration (velocity damping; a lifted corner comes down),
        and its force points' Jacobians, bound weights ``w_f`` and positions written into ``jsole`` [P, 3, nv],
        ``sole_w`` [P] and ``app`` [P, 3]."""
        g, v, b = self.gains, d.qvel, self.feet_body[f]
        slots = np.flatnonzero(self.sole_foot == f)
        hovering = not self._foot_contacts(d, f, 1)  # no geom of the foot touches the ground: it keeps landing
        for p in slots:
            rel = sole_pos[p] - d.xpos[b]  # point Jacobian: J_v − [rel]× J_ω
            jpp = jpf - skew(rel) @ jrf
            vp = jpp @ v
            a = -g.stance_kd * vp
            if hovering or sole_pos[p, 2] > g.settle_height:  # a lifted corner comes down (a late foot lands)
                a[2] = (g.settle_kp * (g.settle_height - sole_pos[p, 2])
                        + g.stance_kd * (-g.land_speed - vp[2]))
            cost.task(jpp, a, g.stance_w)
            if not self.sim_contacts:
                jsole[p] = jpp
                if sole_pos[p, 2] < g.force_height:  # only corners on the ground push
                    sole_w[p] = w_f
        if self.sim_contacts:  # forces where the foot's geoms touch the ground in the simulation
            pts = self._foot_contacts(d, f, len(slots))
            for p, pos in zip(slots, pts, strict=False):
                jsole[p] = jpf - skew(pos - d.xpos[b]) @ jrf
                sole_w[p] = w_f
                app[p] = pos

    def _wrench_task(self, cost: _Cost, wrench: np.ndarray, sole_pos: np.ndarray, sole_w: np.ndarray,
                     app: np.ndarray) -> None:
        """The reference's contact wrench ``wrench`` [2, 6] (force N, moment N·m about the centre of each foot's
        sole points ``sole_pos`` [P, 3]) as a cost on the force variables of each foot that carries force here
        (``sole_w`` [P] > 0 at its points, applied at ``app`` [P, 3]); :attr:`QPGains.wrench_w`."""
        nv, w = self.nv, self.gains.wrench_w
        scale = np.concatenate([np.full(3, 1.0 / self.weight), np.full(3, 1.0 / self.moment_scale)])
        for f in range(2):
            slots = np.flatnonzero((self.sole_foot == f) & (sole_w > 0))
            if not len(slots) or not np.any(wrench[f]):
                continue
            centre = sole_pos[self.sole_foot == f].mean(0)
            cols = (4 * slots[:, None] + np.arange(4)).ravel()
            lever = np.repeat(app[slots] - centre, 4, axis=0)  # [4 k, 3]
            edges = np.tile(self.edges, (len(slots), 1))
            wmap = np.vstack([edges.T, np.cross(lever, edges).T]) * scale[:, None]  # [6, 4 k]
            target = wrench[f] * scale
            idx = nv + cols
            cost.H[np.ix_(idx, idx)] += w * wmap.T @ wmap
            cost.f[idx] -= w * wmap.T @ target

    def _swing_foot(self, cost: _Cost, d: mujoco.MjData, f: int, jpf: np.ndarray, jrf: np.ndarray, r: dict,
                    kn: int, off: np.ndarray, cp_err: np.ndarray) -> None:
        """Foot ``f`` swings: its origin to the reference's + anchor ``off`` + capture-point error ``cp_err`` (m),
        its sole flat with the reference's heading."""
        g, v, b = self.gains, d.qvel, self.feet_body[f]
        foot_ref = r["foot_pos"].reshape(2, 3)
        foot_vel, foot_acc = r["foot_vel"].reshape(2, 3), r["foot_acc"].reshape(2, 3)
        a = (foot_acc[f] + g.foot_kp * (foot_ref[f] + off + cp_err - d.xpos[b])
             + g.foot_kd * (foot_vel[f] - jpf @ v))
        cost.task(jpf, a, g.swing_w)
        a = g.foot_kp * rotation_error(self._flat(self.ref.foot_rot[kn, f], f), d.xmat[b].reshape(3, 3)) - (
            g.foot_kd * (jrf @ v))
        cost.task(jrf, a, g.swing_w)

    def _solve(self, cost: _Cost, d: mujoco.MjData, sole_w: np.ndarray, jsole: np.ndarray) -> np.ndarray:
        """Assemble the constraints (floating-base equality, torque limits, force bounds: class docstring) on the
        mass matrix of this step, solve with DAQP and return the clamped torques [d] N·m (the previous ones when the
        QP has no solution)."""
        nv, n, M = self.nv, self.n, self._m
        h = d.qfrc_bias - d.qfrc_passive
        H = cost.H
        H[nv:, nv:][np.diag_indices(self.nb)] += self.gains.force_reg
        # contact generalised force per edge: [nv, nb]
        jce = np.einsum("pin,ki->npk", jsole, self.edges).reshape(nv, self.nb)
        A = self._A
        A[:6, :nv] = M[:6]
        A[6:, :nv] = M[self.act]
        A[:6, nv:] = -jce[:6]
        A[6:, nv:] = -jce[self.act]
        hu, ha = h[:6], h[self.act]
        bu, bl = self._bu, self._bl
        bu[nv:n] = np.repeat(sole_w * self.beta_max, 4)
        bu[n:n + 6] = -hu
        bl[n:n + 6] = -hu
        bu[n + 6:] = self.tau_max - ha
        bl[n + 6:] = -self.tau_max - ha
        x, _, flag, _ = daqp.solve(H, cost.f, A, bu, bl, self._sense)
        if flag < 1:
            self.failures += 1
            return self.tau
        qacc, beta = x[:nv], x[nv:]
        tau = M[self.act] @ qacc + ha - jce[self.act] @ beta
        self.tau = np.clip(tau, -self.tau_max, self.tau_max)
        self.last_forces = (beta.reshape(self.np, 4) @ self.edges)  # [P, 3] world-frame contact forces, N
        self.last_qacc = qacc
        return self.tau


# ----------------------------------------------------------------------------------------------- execution
def gravity_z(quat: np.ndarray) -> float:
    """z component of the gravity direction (−z) in the frame of a body with orientation ``quat`` (wxyz), sign
    flipped so that upright is 1: the (2, 2) entry of its rotation matrix."""
    _, x, y, _ = np.asarray(quat, float) / np.linalg.norm(quat)
    return float(1.0 - 2.0 * (x * x + y * y))


def check_termination(root_z: float, root_z_ref: float, root_quat: np.ndarray, root_quat_ref: np.ndarray,
                      ee_z: np.ndarray, ee_z_ref: np.ndarray) -> tuple[str, float] | None:
    """The termination rules of the module docstring for one frame.

    Args:
        root_z, root_z_ref: root heights, m.
        root_quat, root_quat_ref: [4] wxyz.
        ee_z, ee_z_ref: [E] end-effector keypoint heights, m.

    Returns:
        None, or (reason, value): the first rule broken, in the order root height, root orientation, end effector.
    """
    vals = (root_z, root_z_ref, *np.ravel(ee_z), *np.ravel(ee_z_ref))
    if not np.all(np.isfinite(vals)) or not np.all(np.isfinite(root_quat)):
        return "root_height", float("nan")
    e = abs(root_z - root_z_ref)
    if e > ROOT_HEIGHT_TOL:
        return "root_height", float(e)
    e = abs(gravity_z(root_quat) - gravity_z(root_quat_ref))
    if e > ROOT_ORIENTATION_TOL:
        return "root_orientation", float(e)
    e = float(np.max(np.abs(np.asarray(ee_z) - np.asarray(ee_z_ref))))
    if e > EE_HEIGHT_TOL:
        return "end_effector_height", e
    return None


def _kabsch_error(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """[T] mm: per-frame mean distance after the rigid (rotation + translation) alignment of x [T, K, 3] onto y."""
    r, t = kabsch(x, y)
    xa = np.einsum("tij,tkj->tki", r, np.asarray(x, np.float64)) + t[:, None, :]
    return 1000.0 * np.linalg.norm(xa - y, axis=-1).mean(-1)


def _initial_state(model: mujoco.MjModel, data: mujoco.MjData, qpos: np.ndarray, qvel: np.ndarray) -> None:
    """Reference pose and velocity, lifted so that no geom starts inside the ground."""
    mujoco.mj_resetData(model, data)
    data.qpos[:] = qpos
    data.qvel[:] = qvel
    mujoco.mj_forward(model, data)
    depth = 0.0
    for c in data.contact[:data.ncon]:
        if model.geom_bodyid[c.geom1] == 0 or model.geom_bodyid[c.geom2] == 0:
            depth = max(depth, -float(c.dist))
    if depth > 0:
        data.qpos[2] += depth
        mujoco.mj_forward(model, data)


def execute(robot_motion: RobotMotion, emb: Embodiment, *, contacts: np.ndarray | None = None,
            tracker: Tracker | None = None, sim_hz: float = 500.0,
            progress: Callable[[int], None] | None = None) -> ExecResult:
    """Execute a robot motion in MuJoCo with a tracker (module docstring).

    Args:
        robot_motion: the reference, T ≥ 2 frames, for ``emb``.
        emb: the robot.
        contacts: bool [T, P] sole-point contact schedule (default: :func:`reference_schedule`).
        tracker: default :class:`WholeBodyQP`.
        sim_hz: simulation rate, ≥ 200 Hz.
        progress: called with 1 after each reference frame.

    Returns:
        :class:`ExecResult`; ``failure["frame"]`` indexes ``robot_motion``'s frames.
    """
    model = sim_model(emb, sim_hz)
    ref = make_reference(robot_motion, emb, model, contacts)
    tracker = tracker or WholeBodyQP()
    tracker.reset(ref)
    data = mujoco.MjData(model)
    _initial_state(model, data, ref.qpos[0], ref.qvel[0])
    kb, ko = keypoint_sites(emb)
    ee = np.array([KEYPOINT_INDEX[k] for k in END_EFFECTORS])
    root = int(model.jnt_bodyid[0])
    n, fps, dt = ref.num_frames, ref.fps, model.opt.timestep
    qpos_out = np.empty((n, model.nq))
    kp_out = np.empty((n, 18, 3))
    failure = None
    k = 0
    start = time.perf_counter()
    while k < n:
        mujoco.mj_step1(model, data)
        while k < n and data.time >= k / fps - 0.5 * dt:
            qpos_out[k] = data.qpos
            kp_out[k] = _points(data, kb, ko)
            verdict = check_termination(float(data.xpos[root, 2]), float(ref.qpos[k, 2]), data.qpos[3:7],
                                        ref.qpos[k, 3:7], kp_out[k, ee, 2], ref.keypoints[k, ee, 2])
            if verdict is not None:
                failure = {"reason": verdict[0], "frame": int(k), "value": verdict[1]}
                if verdict[0] == "end_effector_height":
                    failure["keypoint"] = END_EFFECTORS[int(np.argmax(np.abs(kp_out[k, ee, 2]
                                                                         - ref.keypoints[k, ee, 2])))]
                break
            k += 1
            if progress:
                progress(1)
        if failure is not None or k >= n:
            break
        data.ctrl[:] = tracker.step(data)
        mujoco.mj_step2(model, data)
    wall = time.perf_counter() - start
    err = _kabsch_error(kp_out[:k], ref.keypoints[:k]) if k else np.zeros(0)
    return ExecResult(success=failure is None, frames=k, mampjpe_mm=float(err.mean()) if k else float("nan"),
                      failure=failure, qpos=qpos_out[:k].copy(), sim_seconds=float(data.time), wall_seconds=wall,
                      qp_failures=int(getattr(tracker, "failures", 0)))


def clip_starts(num_frames: int, clip_frames: int = CLIP_FRAMES) -> list[int]:
    """First frames of the clips of a motion: one clip when it has at most ``clip_frames`` frames, else consecutive
    clips of ``clip_frames`` and, when frames remain, a last clip ending at the motion's end."""
    return window_starts(num_frames, clip_frames) or [0]


def _slice(rm: RobotMotion, a: int, b: int) -> RobotMotion:
    """Frames ``a:b`` of a motion, with its per-frame arrays (torques, wrenches, extras with T rows) cut alike."""
    t = rm.num_frames

    def cut(x: np.ndarray | None) -> np.ndarray | None:
        return x[a:b] if x is not None else None

    extras = {k: (v[a:b] if np.ndim(v) and len(v) == t else v) for k, v in rm.extras.items()}
    return RobotMotion(root_pos=rm.root_pos[a:b], root_quat=rm.root_quat[a:b], dof_pos=rm.dof_pos[a:b], fps=rm.fps,
                       joint_names=rm.joint_names, robot=rm.robot, spec_sha256=rm.spec_sha256, extras=extras,
                       joint_torque=cut(rm.joint_torque), contact_force=cut(rm.contact_force))


def execute_clips(robot_motion: RobotMotion, emb: Embodiment, *, clip_frames: int = CLIP_FRAMES,
                  contacts: np.ndarray | None = None, **kw) -> dict:
    """Exec SR and Exec MAMPJPE of a motion over its clips (:func:`clip_starts`), each executed from its own first
    frame by :func:`execute` (``**kw``: ``tracker``, ``sim_hz``, ``progress``).

    Returns:
        ``{"exec_sr_pct": % of clips executed to the end, "exec_mampjpe_mm": mean of the successful clips'
        MAMPJPE (nan when none), "exec_mampjpe_all_mm": mean over all clips' executed frames, "clips": [{"start",
        "frames", "success", "executed", "mampjpe_mm", "failure"}, ...]}`` (failure frames index the whole motion).
    """
    sched = reference_schedule(robot_motion, emb) if contacts is None else np.asarray(contacts, bool)
    clips = []
    for s in clip_starts(robot_motion.num_frames, clip_frames):
        e = min(s + clip_frames, robot_motion.num_frames)
        res = execute(_slice(robot_motion, s, e), emb, contacts=sched[s:e], **kw)
        fail = dict(res.failure, frame=res.failure["frame"] + s) if res.failure else None
        clips.append({"start": s, "frames": e - s, "success": res.success, "executed": res.frames,
                      "mampjpe_mm": res.mampjpe_mm, "failure": fail, "realtime_factor": res.realtime_factor})
    ok = [c for c in clips if c["success"]]
    executed = sum(c["executed"] for c in clips)
    return {"exec_sr_pct": 100.0 * len(ok) / len(clips),
            "exec_mampjpe_mm": float(np.mean([c["mampjpe_mm"] for c in ok])) if ok else float("nan"),
            "exec_mampjpe_all_mm": float(sum(c["mampjpe_mm"] * c["executed"] for c in clips if c["executed"])
                                         / executed) if executed else float("nan"),
            "clips": clips}
