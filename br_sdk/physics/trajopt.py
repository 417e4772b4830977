"""Dynamics-consistent references: trajectory optimisation of a kinematic robot motion with Crocoddyl.

A retargeted motion is kinematics only: nothing says the ground can push the robot through it. This stage finds the
nearest motion that the rigid-body dynamics and the contacts *can* produce, with the joint torques and contact
wrenches that produce it (docs/physics.md, "Dynamics-consistent references"):

1. **Support schedule** (:func:`support_schedule`): a foot supports while its sole points stand low and slow
   (:func:`br_sdk.physics.contacts.schedule_from_points`, heights taken above the clip's floor, the 5th percentile of
   the lowest sole point), debounced (gaps and runs shorter than :data:`SUPPORT_MIN_S` dropped). The clip's floor is
   moved onto z = 0 with the whole reference (:func:`floor_offset`).
2. **Knots** every ``dt = 1 / (fps · k)`` s (``k`` knots per frame, ``dt`` nearest :attr:`TrajoptOptions.knot_dt`),
   the reference interpolated between frames (configuration on the manifold, velocity linearly from the smoothed
   finite differences of :func:`br_sdk.physics.feasibility.derivatives`).
3. **One optimal-control problem per window** of :attr:`TrajoptOptions.window_s` overlapping the next by
   :attr:`TrajoptOptions.overlap_s`, solved by box-FDDP (control bounds = the effort limits of
   :func:`br_sdk.physics.feasibility.effort_limits`) from the reference with quasi-static torques (clipped to the
   bounds) and the previous window's solution over the overlap (the window starts at the previous solution's state
   on its first knot: the stitched trajectory is continuous). Per knot: forward dynamics with a 6-D flat-foot contact
   per supporting foot, placed where the reference puts the foot down (on z = 0, heading only); costs: tracking of
   the reference state, torque regularisation, the contact wrench inside a friction pyramid, a centre-of-pressure box
   and a normal-force range (a quadratic barrier on :class:`crocoddyl.WrenchCone`, μ =
   :attr:`TrajoptOptions.mu_fraction` of the simulator's, the sole shrunk by :attr:`TrajoptOptions.sole_margin`,
   normal force ≤ :attr:`TrajoptOptions.max_normal_force`), the swing foot's placement, and in the last
   :attr:`TrajoptOptions.touchdown_s` before a touch-down the foot at its contact placement, at rest (no impact);
   joint range and speed limits as quadratic barriers; a terminal state cost per window. No CoM cost: the state
   tracking holds the root, and the contacts carry the balance. Every weight is made dimensionless with the robot's
   mass ``m``, leg length ``L`` (nominal root height) and time scale ``sqrt(L / g)``, so one set fits every robot.
   A capped solve that leaves dynamics gaps has its last local policy rolled out through the dynamics (gap-free by
   construction), kept when it stays near the solver's trajectory.
4. **Verification** after the solve: joint range, joint speed and torque ÷ effort limit on every knot
   (:class:`LimitReport`); a window whose solution is not finite or keeps a dynamics gap above
   :attr:`TrajoptOptions.gap_tol`, or a solution farther from the reference than
   :attr:`TrajoptOptions.max_deviation_mm` (:func:`deviation`), fails the clip, which then keeps its kinematic
   reference and says so (``extras["physics_ok"]`` False, ``summary["ok"]`` False with the reason).

The result's independent check is :func:`inverse_dynamics_check`: MuJoCo's inverse dynamics of the output with
contacts disabled, the stored contact wrenches applied through the sole Jacobians.

Crocoddyl and Pinocchio are the optional ``physics`` extra; they are imported by the functions that need them.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import mujoco
import numpy as np

from br_sdk.core.errors import BrSdkError, check_positive, require_module
from br_sdk.core.motion_types import RobotMotion
from br_sdk.core.rotations import wxyz_to_matrix
from br_sdk.human.contacts import clean_runs, runs
from br_sdk.physics.contacts import foot_contacts, schedule_from_points, sole_trajectories
from br_sdk.physics.feasibility import MU_DEFAULT, derivatives, effort_limits, inverse_model
from br_sdk.physics.pin_model import (
    PhysicsExtraError,
    PinRobot,
    build_pin_robot,
    import_pinocchio,
    q_from_mujoco,
    q_to_mujoco,
    v_from_mujoco,
    v_to_mujoco,
)
from br_sdk.retargeting.pipeline import STAGES
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_robot

SUPPORT_MIN_S = 0.1
"""s: support runs (and gaps between them) shorter than this are dropped (closed)."""
FLOOR_PERCENTILE = 5.0
"""The clip's floor: this percentile of the lowest sole point's height over the clip."""


@dataclass(frozen=True)
class TrajoptOptions:
    """The dynamics stage's choices (SI units; weights are dimensionless, see the module docstring).

    Attributes:
        knot_dt: s, the target knot spacing (the actual one divides the frame period; 1/60 s: 2 knots per 30 fps
            frame, where the solver closes every window's gaps within the default iterations; 0.01 s: 3 per frame,
            more compute for the same iterations).
        window_s: s, the length of one optimal-control problem.
        overlap_s: s, how far a window reaches into the next (its last part is re-solved there).
        max_iters: box-FDDP iterations per window (the cap).
        retry_iters: iterations more for a window that fails after ``max_iters`` (gaps its policy cannot close,
            a non-finite rollout), continued from where the solver stopped; 0: none.
        threads: OpenMP threads of Crocoddyl and Pinocchio's linear algebra while the stage runs.
        mu_fraction: the friction coefficient of the wrench cone as a fraction of the simulator's
            (:data:`br_sdk.physics.feasibility.MU_DEFAULT`).
        sole_margin: m, the centre-of-pressure box is the sole's contact-point extent shrunk by this on each edge.
        max_normal_force: the wrench cone's upper bound on one sole's normal force, in m·g (touch-downs without
            force spikes).
        touchdown_s: s before a touch-down in which the swing foot is held at its contact placement, at rest.
        gap_tol: the largest dynamics gap (state-space norm) a window's solution may keep.
        drift_tol: where the capped solve leaves gaps, its local policy is rolled out through the dynamics (gap-free
            by construction); the rollout is kept when its root stays within this many L of the solver's.
        contact_gains: (kp, kd) of the contacts' Baumgarte stabilisation, in units of g / L and sqrt(g / L)
            (critically damped at about 6.3 √(g / L): a sole that lands 2 cm off its placement is back within
            about 0.3 s; with the 4 g / L of before, soles stayed centimetres below the floor after a fast landing).
        contact_damping: damping of J M⁻¹ Jᵀ in the contact dynamics, times 1 / m, on robots with fewer than six
            joints between the root and a foot (e.g. no ankle roll: two flat feet make J M⁻¹ Jᵀ singular and squeeze
            each other with tens of kN); the equations of motion still hold exactly with the forces it gives, but the
            feet creep where it acts, so robots with six-joint legs get none.
        sigma_root_pos: root position tracking tolerance, in L.
        sigma_root_rot: rad.
        sigma_joint: rad.
        sigma_vel: velocity tolerance, in sqrt(g L) (linear) and sqrt(g / L) (angular, joints).
        sigma_torque: torque regularisation tolerance, in effort limits.
        sigma_wrench: wrench-cone barrier tolerance, in m·g.
        sigma_swing: swing-foot placement tolerance, in L (position) and rad (orientation, the same number).
        sigma_touchdown: touch-down placement tolerance, in L (and rad).
        sigma_limit: joint range / speed barrier tolerance, in rad (and rad/s · sqrt(L / g)).
        max_deviation_mm: a solution farther than this from the reference (:func:`deviation`, keypoint p90 in mm)
            fails the clip, which keeps its kinematic reference: it is no longer the same motion (docs/physics.md,
            "Feet below the floor": decoded mocap walks solved to 61-335 mm on GR1-T1, GR2 and H1, with the root
            0.15-0.55 m away, where G1, R1 and TienKung stay within 18-34 mm).
        sigma_floor: tolerance, in L, of the barrier that keeps a foot that does not support (swing, touch-down)
            from going below the floor: ½ (depth / (σ L))² on its sole frame's height.
        terminal_factor: the terminal state cost's weight relative to one running knot's (× window knots).
    """

    knot_dt: float = 1.0 / 60.0
    window_s: float = 1.5
    overlap_s: float = 0.3
    max_iters: int = 20
    retry_iters: int = 40
    threads: int = 1
    mu_fraction: float = 0.7
    sole_margin: float = 0.01
    max_normal_force: float = 1.5
    touchdown_s: float = 0.04
    gap_tol: float = 1e-3
    drift_tol: float = 0.05
    contact_gains: tuple[float, float] = (40.0, 12.6)
    contact_damping: float = 0.02
    sigma_root_pos: float = 0.1
    sigma_root_rot: float = 0.2
    sigma_joint: float = 0.1
    sigma_vel: float = 0.1
    sigma_torque: float = 1.0
    sigma_wrench: float = 0.01
    sigma_swing: float = 0.05
    sigma_touchdown: float = 0.005
    sigma_limit: float = 0.01
    sigma_floor: float = 0.0005
    max_deviation_mm: float = 50.0
    terminal_factor: float = 0.1

    def check(self) -> None:
        """Refuse values the stage cannot use, naming the option."""
        check_positive(self, ("knot_dt", "window_s", "mu_fraction", "gap_tol", "max_normal_force", "sigma_root_pos",
                              "sigma_root_rot", "sigma_joint", "sigma_vel", "sigma_torque", "sigma_wrench",
                              "sigma_swing", "sigma_touchdown", "sigma_limit", "sigma_floor", "drift_tol",
                              "max_deviation_mm"))
        if not 0 <= self.overlap_s < self.window_s:
            raise BrSdkError(f"overlap_s must be in [0, window_s), got {self.overlap_s}", field="overlap_s",
                             fix=f"e.g. {TrajoptOptions.overlap_s}")
        if self.retry_iters < 0:
            raise BrSdkError(f"retry_iters must be ≥ 0, got {self.retry_iters}", field="retry_iters")
        if self.max_iters < 1 or self.threads < 1:
            raise BrSdkError("max_iters and threads must be ≥ 1", field="max_iters/threads")


@dataclass
class LimitReport:
    """The limits re-verified on the solution's knots.

    Attributes:
        range_excess_max: rad (m for slides), the worst excursion beyond a joint's range (0 inside).
        range_frames: knots with any joint beyond its range by more than 1e-3.
        speed_ratio_max: the worst |joint speed| ÷ velocity limit (joints with a known limit).
        torque_ratio_max: the worst |torque| ÷ effort limit.
        normal_force_min: the smallest normal force of a supporting sole ÷ m·g (< 0: the ground pulls).
        friction_ratio_max: the worst tangential ÷ (μ × normal) force of a supporting sole carrying more than 1 % of
            the weight (μ of the wrench cone).
        friction_excess_max: the worst tangential force beyond μ × normal of a supporting sole, ÷ m·g (0 inside the
            cone): what the ratio says in force, where a near-unloaded sole's ratio is large and its excess is not.
        support_height_max: m, the worst |height| of a supporting sole frame above or below the floor (the contacts
            hold it at its placement on z = 0 only as fast as their Baumgarte gains bring it back).
        swing_depth_max: m, how far a sole frame that does not support goes below the floor (0: never).
    """

    range_excess_max: float
    range_frames: int
    speed_ratio_max: float
    torque_ratio_max: float
    normal_force_min: float = 0.0
    friction_ratio_max: float = 0.0
    friction_excess_max: float = 0.0
    support_height_max: float = 0.0
    swing_depth_max: float = 0.0

    @property
    def ok(self) -> bool:
        """Every limit held (range within 1 mrad, speed and torque within their limits, no pulling ground)."""
        return (self.range_excess_max <= 1e-3 and self.speed_ratio_max <= 1.0 + 1e-6
                and self.torque_ratio_max <= 1.0 + 1e-6 and self.normal_force_min >= -1e-3)


@dataclass
class TrajoptResult:
    """The stage's output.

    Attributes:
        motion: the robot motion at the input's rate, ``joint_torque`` [T, d] N·m and ``contact_force`` [T, 2, 6]
            (left, right: world-frame force N, then moment N·m about the sole frame's origin) filled, ``extras``:
            ``qvel`` [T, 6 + d] (MuJoCo's convention), ``support`` bool [T, 2], ``physics_ok`` bool [];
            the kinematic reference unchanged (torques and forces None) when the stage failed.
        ok: every window solved.
        reason: why not ("" when ok).
        dt: s, the knot spacing.
        qpos: [N + 1, 7 + d] MuJoCo rows at the knots (the kinematic reference's when not ok).
        qvel: [N + 1, 6 + d].
        torque: [N, d] N·m, the torque over each knot interval.
        wrench: [N, 2, 6] contact wrenches as ``contact_force``.
        support: bool [N + 1, 2].
        windows: per window: start and end knot, iterations, converged, cost, dynamics gap, seconds.
        limits: :class:`LimitReport` of the knots.
        seconds: wall-clock seconds of the whole stage.
        cpu_seconds: CPU seconds of this process over the stage (all its threads; the figure that does not grow
            with other processes' load).
        floor: m, the reference's floor height that was moved to z = 0.
        options: the options used.
        deviation: how far the solution is from the kinematic reference (:func:`deviation`; empty when no window
            sequence was solved).
    """

    motion: RobotMotion
    ok: bool
    reason: str
    dt: float
    qpos: np.ndarray
    qvel: np.ndarray
    torque: np.ndarray | None
    wrench: np.ndarray | None
    support: np.ndarray
    windows: list[dict]
    limits: LimitReport | None
    seconds: float
    floor: float
    options: TrajoptOptions = field(default_factory=TrajoptOptions)
    cpu_seconds: float = 0.0
    deviation: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready: ok, reason, seconds, seconds per second of motion, knots, windows, limits, options."""
        duration = max(self.motion.num_frames - 1, 1) / self.motion.fps
        return {"ok": self.ok, "reason": self.reason, "seconds": round(self.seconds, 3),
                "seconds_per_motion_s": round(self.seconds / duration, 3),
                "cpu_seconds_per_motion_s": round(self.cpu_seconds / duration, 3), "knot_dt": self.dt,
                "knots": int(len(self.qpos) - 1), "floor_m": round(self.floor, 4),
                "threads": self.options.threads, "max_iters": self.options.max_iters,
                "retry_iters": self.options.retry_iters,
                "support_frames": self.motion.extras["support"].sum(0).tolist(),
                "windows": self.windows, "limits": asdict(self.limits) if self.limits else None,
                "deviation": self.deviation}


# ------------------------------------------------------------------------------------------------ threads
@contextmanager
def omp_threads(n: int) -> Iterator[None]:
    """OpenMP's thread count (Eigen's products inside Pinocchio and Crocoddyl) set to ``n`` for the duration. On a
    loaded machine the default (one thread per core, busy-waiting) makes every Riccati step many times slower."""
    name = ctypes.util.find_library("gomp")
    lib = None
    if name:
        try:
            lib = ctypes.CDLL(name)
        except OSError:
            lib = None
    if lib is None:
        yield
        return
    before = int(lib.omp_get_max_threads())
    lib.omp_set_num_threads(int(n))
    try:
        yield
    finally:
        lib.omp_set_num_threads(before)


def import_crocoddyl() -> Any:
    """``crocoddyl``, or a one-line error naming the extra to install."""
    return require_module("crocoddyl", PhysicsExtraError(
        "the dynamics stage needs crocoddyl", field="physics",
        fix="pip install 'br-sdk[physics]' (crocoddyl==3.2.1, pin==4.0.0)"))


# ------------------------------------------------------------------------------------------------ schedule
def floor_offset(soles: np.ndarray) -> float:
    """m: the clip's floor height, :data:`FLOOR_PERCENTILE` of the lowest sole point's height over the frames
    (``soles``: [T, P, 3] m, world)."""
    return float(np.percentile(soles[..., 2].min(axis=1), FLOOR_PERCENTILE)) if len(soles) else 0.0


def support_schedule(robot_motion: RobotMotion, emb: Embodiment, floor: float = 0.0) -> np.ndarray:
    """bool [T, 2] (left, right): the feet that support, frame by frame (step 1 of the module docstring).

    A local rule until the SDK has one shared support schedule: a foot supports when any of its sole points is
    active in :func:`br_sdk.physics.contacts.schedule_from_points` on heights above ``floor`` (m), then gaps and runs
    shorter than :data:`SUPPORT_MIN_S` are closed / dropped (a debounced, per-foot schedule).
    """
    pts = sole_trajectories(robot_motion, emb)
    pts[..., 2] -= floor
    feet = foot_contacts(schedule_from_points(pts, robot_motion.fps), emb)
    min_frames = max(1, round(SUPPORT_MIN_S * robot_motion.fps))
    return np.stack([clean_runs(feet[:, s], min_frames) for s in range(2)], axis=1)


# ------------------------------------------------------------------------------------------------ helpers
def _yaw_only(rot: np.ndarray) -> np.ndarray:
    """The rotation about world z nearest to ``rot``'s heading (its x axis projected on the floor)."""
    x = rot[:, 0].copy()
    x[2] = 0.0
    n = np.linalg.norm(x)
    x = x / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])
    return np.array([[x[0], -x[1], 0.0], [x[1], x[0], 0.0], [0.0, 0.0, 1.0]])


@dataclass
class _Problem:
    """Everything the windows share: the model, the knots' reference and the contact placements."""

    rob: PinRobot
    state: Any
    actuation: Any
    effort: np.ndarray
    x_ref: list[np.ndarray]
    support: np.ndarray  # [N + 1, 2]
    sole_ref: list[list[Any]]  # [2][N + 1] SE3 of the reference's sole frames
    contact_ref: list[list[Any]]  # [2][N + 1] SE3 of the contact placement of the phase at / after the knot
    touchdown: np.ndarray  # bool [N + 1, 2]: the last swing knots before a touch-down
    dt: float
    weights: dict[str, np.ndarray]
    gains: np.ndarray
    mu: float
    x_lb: np.ndarray
    x_ub: np.ndarray
    contact_damping: float


FLOOR_LB, FLOOR_UB = np.array([-1e3, -1e3, 0.0]), np.full(3, 1e3)
"""m: bounds of a sole frame's world position under the floor barrier (only its height is bounded, below by 0)."""


def _weights(rob: PinRobot, opt: TrajoptOptions, effort: np.ndarray) -> dict[str, np.ndarray]:
    """Activation weights of every cost, 1/σ² (1/σ for the joint-limit barrier, whose activation squares its
    weights), made dimensionless by m, L and sqrt(L / g)."""
    g = rob.gravity
    length = rob.leg_length
    d = rob.model.nv - 6
    lin_v, ang_v = opt.sigma_vel * math.sqrt(g * length), opt.sigma_vel * math.sqrt(g / length)
    sx = np.concatenate([np.full(3, opt.sigma_root_pos * length), np.full(3, opt.sigma_root_rot),
                         np.full(d, opt.sigma_joint), np.full(3, lin_v), np.full(3 + d, ang_v)])
    place = lambda s: np.concatenate([np.full(3, s * length), np.full(3, s)])  # noqa: E731
    return {"state": 1.0 / sx**2, "torque": 1.0 / (opt.sigma_torque * effort) ** 2,
            "wrench": np.array([1.0 / (opt.sigma_wrench * rob.weight) ** 2]),
            "swing": 1.0 / place(opt.sigma_swing) ** 2, "touchdown": 1.0 / place(opt.sigma_touchdown) ** 2,
            "floor": np.array([1.0 / (opt.sigma_floor * length) ** 2]),
            "touchdown_vel": 1.0 / np.concatenate([np.full(3, 0.1 * lin_v), np.full(3, 0.1 * ang_v)]) ** 2,
            # crocoddyl's weighted barrier squares its weights (a = ½‖w ⊙ excess‖²): 1/σ here is 1/σ² there
            "limit": 1.0 / np.concatenate([np.full(6, 1.0), np.full(d, opt.sigma_limit), np.full(6, 1.0),
                                           np.full(d, opt.sigma_limit * math.sqrt(g / length))])}


def _chain_joints(emb: Embodiment, link: str) -> int:
    """The number of DoF joints between the root and ``link`` (MuJoCo's tree)."""
    m = emb.model
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)
    n = 0
    while body > 0:
        n += sum(1 for j in range(m.body_jntadr[body], m.body_jntadr[body] + m.body_jntnum[body])
                 if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE)
        body = int(m.body_parentid[body])
    return n


def _prepare(robot_motion: RobotMotion, emb: Embodiment, rob: PinRobot, opt: TrajoptOptions, floor: float,
             support_frames: np.ndarray) -> _Problem:
    pin, croc = import_pinocchio(), import_crocoddyl()
    model = rob.model
    fps = robot_motion.fps
    k = max(1, round(1.0 / (fps * opt.knot_dt)))
    dt = 1.0 / (fps * k)
    qpos = robot_motion.qpos()
    qpos[:, 2] -= floor
    t = len(qpos)
    qvel, _ = derivatives(emb.model, qpos, fps)
    q_frames, v_frames = q_from_mujoco(qpos), v_from_mujoco(qpos, qvel)
    n = (t - 1) * k
    x_ref, support = [], np.zeros((n + 1, 2), dtype=bool)
    for j in range(n + 1):
        f, r = divmod(j, k)
        if r == 0:
            q, v = q_frames[f], v_frames[f]
        else:
            a = r / k
            q = pin.interpolate(model, q_frames[f], q_frames[f + 1], a)
            v = (1 - a) * v_frames[f] + a * v_frames[f + 1]
        x_ref.append(np.concatenate([q, v]))
        support[j] = support_frames[min(f + (1 if r > k / 2 else 0), t - 1)]
    data = model.createData()
    sole_ref: list[list[Any]] = [[], []]
    for x in x_ref:
        pin.framesForwardKinematics(model, data, x[:model.nq])
        for s in range(2):
            sole_ref[s].append(data.oMf[rob.soles[s].frame].copy())
    contact_ref: list[list[Any]] = [[None] * (n + 1), [None] * (n + 1)]
    touchdown = np.zeros((n + 1, 2), dtype=bool)
    td = max(1, round(opt.touchdown_s / dt))
    for s in range(2):
        for a, b in runs(support[:, s]):
            first = sole_ref[s][a]  # where the reference puts the foot down, flat on the floor
            pos = first.translation.copy()
            pos[2] = 0.0
            placement = pin.SE3(_yaw_only(first.rotation), pos)
            prev_end = max([e for _, e in runs(support[:a, s])], default=0)
            for j in range(prev_end, b):
                contact_ref[s][j] = placement
            if a > 0:
                touchdown[max(prev_end, a - td):a, s] = True
    state = croc.StateMultibody(model)
    actuation = croc.ActuationModelFloatingBase(state)
    effort = effort_limits(emb)[0]
    lim = emb.limits
    d = emb.dof
    big = 1e3
    lo = np.where(np.isfinite(lim.lower), lim.lower, -big)
    hi = np.where(np.isfinite(lim.upper), lim.upper, big)
    vel = np.where(np.isfinite(lim.velocity) & (lim.velocity > 0), lim.velocity, big)
    x_lb = np.concatenate([np.full(6, -big), lo, np.full(6, -big), -vel])
    x_ub = np.concatenate([np.full(6, big), hi, np.full(6, big), vel])
    g = float(np.linalg.norm(emb.model.opt.gravity))
    gains = np.array([opt.contact_gains[0] * g / rob.leg_length, opt.contact_gains[1] * math.sqrt(g / rob.leg_length)])
    assert d == actuation.nu
    chains = [_chain_joints(emb, emb.spec.feet[side].link) for side in ("left", "right")]
    damping = opt.contact_damping / rob.mass if min(chains) < 6 else 0.0
    return _Problem(rob=rob, state=state, actuation=actuation, effort=effort, x_ref=x_ref, support=support,
                    sole_ref=sole_ref, contact_ref=contact_ref, touchdown=touchdown, dt=dt,
                    weights=_weights(rob, opt, effort), gains=gains, mu=opt.mu_fraction * MU_DEFAULT,
                    x_lb=x_lb, x_ub=x_ub, contact_damping=damping)


def _knot_model(p: _Problem, j: int, opt: TrajoptOptions, terminal: bool, window_knots: int) -> Any:
    """The integrated action model of knot ``j`` (a terminal one, dt = 0, for the window's last knot)."""
    pin, croc = import_pinocchio(), import_crocoddyl()
    state, nu, model = p.state, p.actuation.nu, p.rob.model
    w = p.weights
    costs = croc.CostModelSum(state, nu)
    xw = w["state"] * (opt.terminal_factor * window_knots if terminal else 1.0)
    costs.addCost("state", croc.CostModelResidual(
        state, croc.ActivationModelWeightedQuad(xw), croc.ResidualModelState(state, p.x_ref[j], nu)), 1.0)
    costs.addCost("limits", croc.CostModelResidual(
        state, croc.ActivationModelWeightedQuadraticBarrier(croc.ActivationBounds(p.x_lb, p.x_ub), w["limit"]),
        croc.ResidualModelState(state, state.zero(), nu)), 1.0)
    if not terminal:
        costs.addCost("torque", croc.CostModelResidual(
            state, croc.ActivationModelWeightedQuad(w["torque"]), croc.ResidualModelControl(state, nu)), 1.0)
    contacts = croc.ContactModelMultiple(state, nu)
    for s, sole in enumerate(p.rob.soles):
        name = model.frames[sole.frame].name
        if p.support[j, s]:
            contacts.addContact(name, croc.ContactModel6D(state, sole.frame, p.contact_ref[s][j], pin.LOCAL, nu,
                                                          p.gains))
            if not terminal:
                box = np.maximum(2.0 * sole.half_extent - 2.0 * opt.sole_margin, 0.25 * 2.0 * sole.half_extent)
                cone = croc.WrenchCone(np.eye(3), p.mu, box, 4, True, 0.0, opt.max_normal_force * p.rob.weight)
                costs.addCost(f"cone_{name}", croc.CostModelResidual(
                    state, croc.ActivationModelQuadraticBarrier(croc.ActivationBounds(cone.lb, cone.ub)),
                    croc.ResidualModelContactWrenchCone(state, sole.frame, cone, nu, True)), float(w["wrench"][0]))
            continue
        costs.addCost(f"floor_{name}", croc.CostModelResidual(  # a foot in the air stays above the floor
            state, croc.ActivationModelQuadraticBarrier(croc.ActivationBounds(FLOOR_LB, FLOOR_UB)),
            croc.ResidualModelFrameTranslation(state, sole.frame, np.zeros(3), nu)), float(w["floor"][0]))
        if p.touchdown[j, s] and p.contact_ref[s][j] is not None:
            costs.addCost(f"touchdown_{name}", croc.CostModelResidual(
                state, croc.ActivationModelWeightedQuad(w["touchdown"]),
                croc.ResidualModelFramePlacement(state, sole.frame, p.contact_ref[s][j], nu)), 1.0)
            costs.addCost(f"touchdown_vel_{name}", croc.CostModelResidual(
                state, croc.ActivationModelWeightedQuad(w["touchdown_vel"]),
                croc.ResidualModelFrameVelocity(state, sole.frame, pin.Motion.Zero(), pin.LOCAL_WORLD_ALIGNED, nu)),
                1.0)
        else:
            costs.addCost(f"swing_{name}", croc.CostModelResidual(
                state, croc.ActivationModelWeightedQuad(w["swing"]),
                croc.ResidualModelFramePlacement(state, sole.frame, p.sole_ref[s][j], nu)), 1.0)
    if p.support[j].any():
        dmodel = croc.DifferentialActionModelContactFwdDynamics(state, p.actuation, contacts, costs,
                                                                p.contact_damping, True)
    else:
        dmodel = croc.DifferentialActionModelFreeFwdDynamics(state, p.actuation, costs)
    iam = croc.IntegratedActionModelEuler(dmodel, 0.0 if terminal else p.dt)
    if not terminal:
        iam.u_lb, iam.u_ub = -p.effort, p.effort
    return iam


def _gap(p: _Problem, problem: Any, xs: list[np.ndarray]) -> float:
    """The largest dynamics gap ‖f(x_j, u_j) ⊖ x_{j+1}‖ of a calculated problem."""
    return max((float(np.linalg.norm(p.state.diff(rd.xnext, xs[i + 1])))
                for i, rd in enumerate(problem.runningDatas)), default=0.0)


def _rollout(p: _Problem, problem: Any, xs: list[np.ndarray], us: list[np.ndarray],
             gains: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The solver's last local policy ``u = u_j − K_j (x ⊖ x_j)`` rolled out through the dynamics from the
    window's first state (torques clipped to the effort limits): a gap-free trajectory near the solver's."""
    x = xs[0].copy()
    out_x, out_u = [x], []
    for j, (model, data) in enumerate(zip(problem.runningModels, problem.runningDatas, strict=True)):
        u = np.clip(us[j] - gains[j] @ p.state.diff(xs[j], x), -p.effort, p.effort)
        model.calc(data, x, u)
        x = np.array(data.xnext)
        out_x.append(x)
        out_u.append(u)
    return out_x, out_u


def _wrenches(p: _Problem, datas: list, support: np.ndarray) -> np.ndarray:
    """[N, 2, 6] world-frame contact wrenches (force, moment about the sole frame's origin) from the solved data."""
    pin = import_pinocchio()
    model = p.rob.model
    out = np.zeros((len(datas), 2, 6))
    for j, rd in enumerate(datas):
        if not support[j].any():
            continue
        dd = rd.differential
        contacts = dd.multibody.contacts.contacts.todict()
        for s, sole in enumerate(p.rob.soles):
            name = model.frames[sole.frame].name
            if name not in contacts:
                continue
            o_m_f = dd.pinocchio.oMf[sole.frame]
            f_world = o_m_f.act(contacts[name].f)  # LOCAL contact: the wrench in the sole frame → world, origin
            at = pin.SE3(np.eye(3), o_m_f.translation).actInv(f_world)
            out[j, s] = np.concatenate([at.linear, at.angular])
    return out


def friction_figures(wrench: np.ndarray, support: np.ndarray, mu: float, weight: float) -> tuple[float, float]:
    """(:attr:`LimitReport.friction_ratio_max`, :attr:`LimitReport.friction_excess_max`) of sole wrenches ``wrench``
    [K, 2, 6] (world force N first) on the supporting knots ``support`` bool [K, 2], with friction coefficient ``mu``
    and the robot's weight m·g (N)."""
    tangential = np.linalg.norm(wrench[..., :2], axis=-1)
    normal = wrench[..., 2]
    loaded = support & (normal > 0.01 * weight)
    ratio = float((tangential / (mu * np.maximum(normal, 1e-9)))[loaded].max(initial=0.0))
    excess = float(np.maximum(tangential - mu * np.maximum(normal, 0.0), 0.0)[support].max(initial=0.0)) / weight
    return ratio, excess


def _limit_report(qpos: np.ndarray, qvel: np.ndarray, torque: np.ndarray, wrench: np.ndarray, support: np.ndarray,
                  emb: Embodiment, p: _Problem) -> LimitReport:
    effort = p.effort
    lim = emb.limits
    q = qpos[:, 7:]
    excess = np.maximum(np.nan_to_num(lim.lower - q, neginf=0.0), np.nan_to_num(q - lim.upper, neginf=0.0))
    excess = np.maximum(excess, 0.0)
    vel = np.where(np.isfinite(lim.velocity) & (lim.velocity > 0), lim.velocity, np.inf)
    speed = np.abs(qvel[:, 6:]) / vel
    ratio, excess_f = friction_figures(wrench, support, p.mu, p.rob.weight)
    pin = import_pinocchio()
    data = p.rob.model.createData()
    height = np.empty((len(support), 2))
    for j, q in enumerate(q_from_mujoco(qpos[:len(support)])):
        pin.framesForwardKinematics(p.rob.model, data, q)
        height[j] = [data.oMf[sole.frame].translation[2] for sole in p.rob.soles]
    return LimitReport(range_excess_max=float(excess.max(initial=0.0)),
                       range_frames=int((excess > 1e-3).any(axis=1).sum()),
                       speed_ratio_max=float(speed.max(initial=0.0)),
                       torque_ratio_max=float((np.abs(torque) / effort).max(initial=0.0)),
                       normal_force_min=float(wrench[..., 2][support].min(initial=np.inf)) / p.rob.weight
                       if support.any() else 0.0,
                       friction_ratio_max=ratio, friction_excess_max=excess_f,
                       support_height_max=float(np.abs(height[support]).max(initial=0.0)),
                       swing_depth_max=float(np.maximum(-height[~support], 0.0).max(initial=0.0)))


def _solve_window(p: _Problem, opt: TrajoptOptions, x0: np.ndarray, start: int, end: int,
                  prev_xs: list[np.ndarray] | None, prev_us: list[np.ndarray] | None,
                  clip: bool) -> tuple[Any, list[np.ndarray], list[np.ndarray], dict, str]:
    """One window, knots ``start..end``, from ``x0``: (problem, xs, us, its log entry, "" or why it failed).

    The initial guess: the reference with quasi-static torques (``clip``: clipped to the torque bounds; box-FDDP
    finds no feasible first step from some guesses outside them, and converges more slowly from clipped ones on
    others), the previous window's solution over the overlap.
    """
    croc = import_crocoddyl()
    running = [_knot_model(p, j, opt, False, end - start) for j in range(start, end)]
    terminal = _knot_model(p, end, opt, True, end - start)
    problem = croc.ShootingProblem(x0.copy(), running, terminal)
    problem.nthreads = opt.threads
    xs_init = [x0.copy()] + [p.x_ref[j].copy() for j in range(start + 1, end + 1)]
    us_init = list(problem.quasiStatic(xs_init[:-1]))
    if clip:
        us_init = [np.clip(u, -p.effort, p.effort) for u in us_init]
    for i, x in enumerate(prev_xs or []):
        if i < len(xs_init):
            xs_init[i] = x
    for i, u in enumerate(prev_us or []):
        if i < len(us_init):
            us_init[i] = u
    solver = croc.SolverBoxFDDP(problem)
    where = f"window at {start * p.dt:.2f} s: "
    iterations = 0
    for budget in (opt.max_iters, opt.retry_iters):  # a window that fails gets retry_iters more, from where it is
        if budget < 1:
            break
        guess = (xs_init, us_init) if iterations == 0 else (list(solver.xs), list(solver.us))
        converged, xs, us, info, reason = _run_solver(p, opt, problem, solver, guess, budget, where)
        iterations += int(solver.iter)
        if not reason:
            break
    info = {"start_s": round(start * p.dt, 3), "end_s": round(end * p.dt, 3), "iterations": iterations,
            "converged": converged} | info | {"clipped_guess": clip}
    return problem, xs, us, info, reason


def _run_solver(p: _Problem, opt: TrajoptOptions, problem: Any, solver: Any, guess: tuple[list, list], budget: int,
                where: str) -> tuple[bool, list[np.ndarray], list[np.ndarray], dict, str]:
    """``budget`` box-FDDP iterations from ``guess`` (xs, us), then the checks of step 5 (module docstring):
    (converged, xs, us, log entry, "" or why the window fails)."""
    reason = ""
    try:
        converged = bool(solver.solve(guess[0], guess[1], budget, False))
    except Exception as e:  # crocoddyl raises on numerical breakdown
        converged, reason = False, where + f"solver error ({str(e).strip()[:80]})"
    xs, us = [np.array(x) for x in solver.xs], [np.array(u) for u in solver.us]
    problem.calc(xs, us)
    gap = solved_gap = _gap(p, problem, xs)
    rolled_out, drift = False, 0.0
    if gap > opt.gap_tol and len(solver.K) == len(us):  # the capped solve left gaps: roll its policy out
        rolled, us = _rollout(p, problem, xs, us, [np.array(k) for k in solver.K])
        drift = float(np.nan_to_num(max(np.linalg.norm(a[:3] - b[:3]) for a, b in zip(rolled, xs, strict=True)),
                                    nan=np.inf))
        xs = rolled
        problem.calc(xs, us)
        gap, rolled_out = _gap(p, problem, xs), True
    finite = all(np.isfinite(x).all() for x in xs) and all(np.isfinite(u).all() for u in us)
    if not reason:
        if not finite:
            reason = where + "non-finite solution"
        elif not gap <= opt.gap_tol:
            reason = where + f"dynamics gap {gap:.2g} > {opt.gap_tol:g}"
        elif drift > opt.drift_tol * p.rob.leg_length:
            reason = where + f"the solver left gaps and its policy drifts {drift:.2f} m"
    info = {"cost": float(solver.cost), "gap": gap, "solver_gap": solved_gap, "rolled_out": rolled_out}
    return converged, xs, us, info, reason


# ------------------------------------------------------------------------------------------------ the stage
def _solve_windows(p: _Problem, opt: TrajoptOptions) -> tuple[list[np.ndarray], list[np.ndarray], list, list[dict],
                                                              str]:
    """Every window in turn (step 3 of the module docstring), each started from the previous one's state at its
    commit knot and warm-started over the overlap: (xs [N + 1], us [N], the running datas [N], the windows' log,
    "" or why the first failing window failed — the lists then stop there)."""
    n = len(p.x_ref) - 1
    win = max(2, round(opt.window_s / p.dt))
    step = max(1, win - round(opt.overlap_s / p.dt))
    xs_all: list[np.ndarray] = [p.x_ref[0]]
    us_all: list[np.ndarray] = []
    datas_all: list = []
    windows: list[dict] = []
    prev_xs: list[np.ndarray] | None = None
    prev_us: list[np.ndarray] | None = None
    reason = ""
    start = 0
    while start < n:
        end = min(n, start + win)
        commit = end if end == n else min(end, start + step)
        tw = time.perf_counter()
        for clip in (False, True):  # the second guess only where the first fails
            problem, xs, us, info, reason = _solve_window(p, opt, xs_all[-1], start, end, prev_xs, prev_us, clip)
            if not reason:
                break
        windows.append(info | {"seconds": round(time.perf_counter() - tw, 3)})
        if reason:
            break
        keep = commit - start
        xs_all += xs[1:keep + 1]
        us_all += us[:keep]
        datas_all += [problem.runningDatas[i] for i in range(keep)]
        prev_xs, prev_us = xs[keep:], us[keep:]
        start = commit
    return xs_all, us_all, datas_all, windows, reason


def optimise(robot_motion: RobotMotion, emb: Embodiment, options: TrajoptOptions | None = None,
             support: np.ndarray | None = None) -> TrajoptResult:
    """The dynamics-consistent version of a kinematic robot motion (module docstring).

    Args:
        robot_motion: the kinematic reference (``qpos = [root_pos, root_quat, dof_pos]`` at ``fps``), ≥ 2 frames.
        emb: its robot.
        options: :class:`TrajoptOptions` (None = the defaults).
        support: bool [T, 2] supporting feet (left, right); None = :func:`support_schedule`.

    Returns:
        :class:`TrajoptResult`: the output motion (joint torques and contact wrenches per frame), the knot
        trajectory, per-window convergence and gaps, the limits re-verified; on failure the kinematic reference.

    Raises:
        PhysicsExtraError: crocoddyl / pinocchio are not installed.
        BrSdkError: a motion of one frame, or a motion for another robot.
    """
    opt = options or TrajoptOptions()
    opt.check()
    check_robot(robot_motion, emb)
    if robot_motion.num_frames < 2:
        raise BrSdkError("the dynamics stage needs at least 2 frames", field="physics",
                         fix="give a longer motion, or drop --physics")
    import_crocoddyl()  # the missing extra fails here, before any work
    t0, c0 = time.perf_counter(), time.process_time()
    rob = build_pin_robot(emb)
    floor = floor_offset(sole_trajectories(robot_motion, emb))
    if support is None:
        support = support_schedule(robot_motion, emb, floor)
    support = np.asarray(support, dtype=bool)
    if support.shape != (robot_motion.num_frames, 2):
        raise BrSdkError(f"support has shape {list(support.shape)}, not [T, 2]", field="support")
    with omp_threads(opt.threads):
        p = _prepare(robot_motion, emb, rob, opt, floor, support)
        xs_all, us_all, datas_all, windows, reason = _solve_windows(p, opt)
    if reason:
        return _kept(robot_motion, p, opt, support, floor, reason, windows, t0, c0)
    x = np.array(xs_all)
    nq = rob.model.nq
    qpos = q_to_mujoco(x[:, :nq])
    qvel = v_to_mujoco(qpos, x[:, nq:])
    torque = np.array(us_all)
    wrench = _wrenches(p, datas_all, p.support[:-1])
    k = round(1.0 / (robot_motion.fps * p.dt))
    frames = np.arange(0, len(qpos), k)
    tau_f = torque[np.minimum(frames, len(torque) - 1)]
    wr_f = wrench[np.minimum(frames, len(wrench) - 1)]
    qf = qpos[frames]
    quat = qf[:, 3:7] / np.linalg.norm(qf[:, 3:7], axis=1, keepdims=True)
    out = RobotMotion(root_pos=qf[:, :3], root_quat=quat, dof_pos=qf[:, 7:], fps=robot_motion.fps,
                      joint_names=robot_motion.joint_names, robot=robot_motion.robot,
                      spec_sha256=robot_motion.spec_sha256,
                      extras=dict(robot_motion.extras) | {"qvel": qvel[frames].astype(np.float32),
                                                          "support": support, "physics_ok": np.array(True)},
                      joint_torque=tau_f, contact_force=wr_f)
    reference = replace(robot_motion, root_pos=robot_motion.root_pos - np.float32([0.0, 0.0, floor]))
    dev = deviation(out, reference, emb)
    limits = _limit_report(qpos, qvel, torque, wrench, p.support[:-1], emb, p)
    if dev["keypoint_p90_mm"] > opt.max_deviation_mm:
        why = (f"the solution is {dev['keypoint_p90_mm']:.0f} mm from the reference (keypoint p90), more than "
               f"max_deviation_mm = {opt.max_deviation_mm:g}")
        return replace(_kept(robot_motion, p, opt, support, floor, why, windows, t0, c0), limits=limits,
                       deviation=dev)
    return TrajoptResult(motion=out, ok=True, reason="", dt=p.dt, qpos=qpos, qvel=qvel, torque=torque,
                         wrench=wrench, support=p.support, windows=windows, limits=limits,
                         seconds=time.perf_counter() - t0, floor=floor, options=opt,
                         cpu_seconds=time.process_time() - c0, deviation=dev)


def _kept(robot_motion: RobotMotion, p: _Problem, opt: TrajoptOptions, support: np.ndarray, floor: float, reason: str,
          windows: list[dict], t0: float, c0: float) -> TrajoptResult:
    """The result of a clip that keeps its kinematic reference (``physics_ok`` False, no torques), saying why;
    ``support`` [T, 2] is its schedule per frame, ``floor`` the floor height moved to z = 0."""
    out = replace(robot_motion, extras=dict(robot_motion.extras) | {"support": support, "physics_ok": np.array(False)})
    nq = p.rob.model.nq
    ref = np.array(p.x_ref)
    qpos = q_to_mujoco(ref[:, :nq])
    return TrajoptResult(motion=out, ok=False, reason=reason, dt=p.dt, qpos=qpos, qvel=v_to_mujoco(qpos, ref[:, nq:]),
                         torque=None, wrench=None, support=p.support, windows=windows, limits=None,
                         seconds=time.perf_counter() - t0, floor=floor, options=opt,
                         cpu_seconds=time.process_time() - c0)


# ------------------------------------------------------------------------------------------------ check
def deviation(motion: RobotMotion, reference: RobotMotion, emb: Embodiment) -> dict:
    """How far ``motion`` is from ``reference`` (same frames): ``keypoint_p90_mm`` and ``keypoint_median_mm``, the
    per-frame mean distance of the 18 keypoints relative to the pelvis keypoint (root-relative, no rotation removed),
    its 90th percentile and median over frames; ``root_max_m``, the largest root position difference."""
    ka = emb.keypoints(motion.root_pos, motion.root_quat, motion.dof_pos)
    kb = emb.keypoints(reference.root_pos, reference.root_quat, reference.dof_pos)
    err = 1000.0 * np.linalg.norm((ka - ka[:, :1]) - (kb - kb[:, :1]), axis=-1).mean(-1)
    return {"keypoint_p90_mm": round(float(np.percentile(err, 90)), 1),
            "keypoint_median_mm": round(float(np.median(err)), 1),
            "root_max_m": round(float(np.linalg.norm(motion.root_pos - reference.root_pos, axis=1).max()), 4)}


@dataclass
class DynamicsCheck:
    """MuJoCo's inverse dynamics of a solution (:func:`inverse_dynamics_check`), per knot interval.

    Attributes:
        residual_force: [N] |root residual force| ÷ m·g.
        residual_moment: [N] |root residual moment| ÷ (m·g·L).
        joint_residual: [N] worst |needed − stored joint torque| ÷ effort limit of the interval.
        torque_ratio: [N] worst |stored torque| ÷ effort limit.
    """

    residual_force: np.ndarray
    residual_moment: np.ndarray
    joint_residual: np.ndarray
    torque_ratio: np.ndarray

    def summary(self) -> dict:
        """JSON-ready: p95 and max of each measure."""
        out = {}
        for k in ("residual_force", "residual_moment", "joint_residual", "torque_ratio"):
            a = getattr(self, k)
            out[f"{k}_p95"] = float(np.percentile(a, 95)) if len(a) else 0.0
            out[f"{k}_max"] = float(a.max(initial=0.0))
        return out


def inverse_dynamics_check(emb: Embodiment, result: TrajoptResult) -> DynamicsCheck:
    """Whether the stored torques and contact wrenches produce the stored motion, by MuJoCo alone.

    Per knot interval j: ``qacc = (qvel[j+1] − qvel[j]) / dt`` (MuJoCo's velocity convention; the free joint's
    world-frame linear rows differentiated in the root's frame, ``R₀ ((v_b1 − v_b0) / dt + ω₀ × v_b0)``, since the
    root turns during the interval), ``mj_inverse`` with contacts and limits disabled gives the generalised force
    the motion needs; the stored wrenches enter as ``Jᵀ f`` (MuJoCo's point Jacobians at the sole frames'
    origins, world frame) and the torques on the joint rows. What remains on the free joint's rows is force from
    nowhere.

    Raises:
        BrSdkError: the result has no torques (the stage failed).
    """
    if result.torque is None or result.wrench is None:
        raise BrSdkError("the stage failed: there are no torques to check", field="physics", fix=result.reason)
    rob = build_pin_robot(emb)
    pin = import_pinocchio()
    with inverse_model(emb) as model:
        data = mujoco.MjData(model)
        pdata = rob.model.createData()
        n = len(result.torque)
        effort = effort_limits(emb)[0]
        rf, rm, jr, tr = (np.zeros(n) for _ in range(4))
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        for j in range(n):
            data.qpos[:], data.qvel[:] = result.qpos[j], result.qvel[j]
            qacc = (result.qvel[j + 1] - result.qvel[j]) / result.dt
            # the free joint's linear velocity is world-frame: differentiate it in the root's frame, + ω × v
            r0, r1 = wxyz_to_matrix(result.qpos[j, 3:7]), wxyz_to_matrix(result.qpos[j + 1, 3:7])
            vb0, vb1 = r0.T @ result.qvel[j, :3], r1.T @ result.qvel[j + 1, :3]
            qacc[:3] = r0 @ ((vb1 - vb0) / result.dt + np.cross(result.qvel[j, 3:6], vb0))
            data.qacc[:] = qacc
            mujoco.mj_inverse(model, data)
            need = data.qfrc_inverse.copy()
            pin.framesForwardKinematics(rob.model, pdata, q_from_mujoco(result.qpos[j]))
            gen = np.zeros(model.nv)
            for s, sole in enumerate(rob.soles):
                w = result.wrench[j, s]
                if not np.any(w):
                    continue
                body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, sole.link)
                mujoco.mj_jac(model, data, jacp, jacr, pdata.oMf[sole.frame].translation, body)
                gen += jacp.T @ w[:3] + jacr.T @ w[3:]
            r = need - gen
            r[6:] -= result.torque[j]
            rf[j] = np.linalg.norm(r[:3]) / rob.weight
            rm[j] = np.linalg.norm(r[3:6]) / (rob.weight * rob.leg_length)
            jr[j] = float((np.abs(r[6:]) / effort).max(initial=0.0))
            tr[j] = float((np.abs(result.torque[j]) / effort).max(initial=0.0))
    return DynamicsCheck(residual_force=rf, residual_moment=rm, joint_residual=jr, torque_ratio=tr)


def physics_stage(robot_motion: RobotMotion, emb: Embodiment) -> tuple[RobotMotion, dict]:
    """The retarget pipeline's last stage (``RetargetOptions(physics=True)``, ``br-sdk retarget --physics``):
    :func:`optimise` with the default options; returns (motion, its summary under ``"physics"``)."""
    result = optimise(robot_motion, emb)
    return result.motion, {"physics": result.summary()}


STAGES["physics"] = physics_stage
