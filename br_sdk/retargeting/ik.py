"""Per-frame inverse kinematics with mink: the retargeting oracle every decoder is measured against.

For each frame t the robot configuration q_t = [root_pos, root_quat (wxyz), dof] is solved on the embodiment's
MuJoCo model towards 18 keypoint targets y_t [18, 3] (metres, world Z-up) by iterated differential IK
(Gauss-Newton / Levenberg-Marquardt steps, one quadratic program per iteration, solved by ``qpsolvers``):

    min_Δq  Σ_j w_j² ‖p_j(q) + J_j Δq − y_j‖²                               keypoint positions
          + w_dir² Σ_{(a,b)∈𝒟} ‖u_ab(q) + J_u Δq − v_ab‖²                   directions of the semantic links
          + w_ori² ‖log(R_target⁻¹ R_root(q)) + J_ori Δq‖²                  root orientation from the targets
          + w_post² ‖q_dof + Δq_dof − q_nominal‖²  + λ ‖Δq‖²               posture (low weight), LM damping
    s.t.    max(q_lo, q_{t−1} − v_max/fps) ≤ q_dof + Δq_dof ≤ min(q_hi, q_{t−1} + v_max/fps)
            (joint position limits; velocity limits frame to frame, only joints whose velocity limit is known)
            [optional] mink.CollisionAvoidanceLimit between non-adjacent limbs

with u_ab = (p_b − p_a)/‖p_b − p_a‖ the robot's link direction and v_ab the target's. Each frame is warm-started
from the previous one (the first from the nominal pose with the root placed on the targets' pelvis frame) and
iterated until the cost decreases by less than ``rel_tol`` (relative) or ``abs_tol``; a frame that is still
improving after ``max_iters`` iterations is reported in :attr:`IKResult.hit_cap` (never silently).

Public functions:

- :func:`ik_targets`: human motion → robot-proportioned targets (paper eq. 4, root trajectory scaled to the robot).
- :func:`solve_keypoints`: IK of a keypoint sequence [T, 18, 3] → :class:`IKResult` (RobotMotion + diagnostics).
- :func:`retarget_ik`: :func:`ik_targets` then :func:`solve_keypoints`.
- :func:`check_reachability`: the ``br-sdk check`` reachability check.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import mink
import mujoco
import numpy as np
import qpsolvers

from br_sdk.core.errors import BrSdkError, MotionError
from br_sdk.core.geometry import kabsch
from br_sdk.core.keypoints import DIRECTED_LINKS, KEYPOINT_INDEX
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.core.rotations import matrix_to_wxyz
from br_sdk.human.contacts import runs
from br_sdk.robots.embodiment import Embodiment, mj_points, random_configurations
from br_sdk.solve.weights import TaskWeights

K = KEYPOINT_INDEX
TRUNK: tuple[int, ...] = (K["pelvis"], K["torso"], K["left_shoulder"], K["right_shoulder"], K["left_hip"],
                          K["right_hip"])
"""Keypoints that place the root on a cold start."""

PREFERRED_SOLVERS: tuple[str, ...] = ("daqp", "quadprog", "proxqp", "osqp", "clarabel", "highs", "cvxopt")
"""QP backends in order of preference (daqp is fast and exact on these small dense problems)."""


REACHABILITY_TOL_M = 0.005
"""Reachability: IK must recover FK keypoints of random in-limit poses within 5 mm (see check_reachability)."""
REACHABILITY_POSES = 8
REACHABILITY_SEED = 0
REACHABILITY_SPREAD = 0.5
"""Fraction of each joint's random excursion from the nominal pose kept in the reachability poses."""
REACHABILITY_RESTARTS = 8

MAX_DAMPING = 1e2
"""A frame whose steps keep failing until the LM damping exceeds this is converged (no descent left)."""

_UNBOUNDED = 1e3
"""Stand-in for an infinite joint limit in the QP (rad or m); the QP gets finite bounds only."""


@dataclass(frozen=True)
class IKOptions(TaskWeights):
    """IK weights and stopping rules (units: keypoint residuals in metres, directions unitless, angles rad).

    Attributes:
        keypoint_weight: w_j for the 14 body keypoints (per metre of error).
        end_effector_weight: w_j for the hands and feet.
        direction_weight: w_dir, per unit of direction error (≈ a point ``w_dir`` m along the link).
        root_orientation_weight: w_ori, per radian; the target is the pelvis frame of the targets (lateral axis
            from the hips, up from pelvis → torso) composed with the robot's own offset at the nominal pose.
        posture_weight: w_post, per radian, towards the nominal joint angles (resolves redundancy).
        damping: λ, Levenberg-Marquardt damping on every step (tangent space).
        max_iters: iteration cap per frame (warm-started frames).
        first_frame_iters: iteration cap for the first frame (cold start from the nominal pose).
        rel_tol: converged when the cost decreased by less than this fraction in an iteration.
        abs_tol: converged when the cost is below this (weighted m²).
        velocity_limits: enforce the spec's joint velocity limits between consecutive frames.
        backward_repair: s; where the velocity limits held a joint back (a run of frames at its speed limit: the
            forward pass took the wrong branch at a singularity, e.g. a straight elbow whose twist is free), the frames
            before the run are solved again backwards from its end, up to this far back, and kept where their
            keypoint error is lower (0: off; :func:`repair_backwards`).
        collision_avoidance: add mink's CollisionAvoidanceLimit between non-adjacent limbs (slower).
        solver: qpsolvers backend; default: the first installed of :data:`PREFERRED_SOLVERS`.
    """

    direction_weight: float = 0.3
    root_orientation_weight: float = 0.1
    damping: float = 1e-4
    max_iters: int = 20
    first_frame_iters: int = 100
    rel_tol: float = 1e-3
    abs_tol: float = 1e-10
    velocity_limits: bool = True
    backward_repair: float = 2.0
    collision_avoidance: bool = False
    solver: str | None = None


@dataclass
class IKResult:
    """What :func:`solve_keypoints` returns.

    Attributes:
        motion: the RobotMotion (docs/design.md §7); its ``extras`` hold ``ik_residual_m`` [T], ``ik_iterations`` [T]
            and ``ik_hit_cap`` [T] (saved in the npz too).
        keypoints: float64 [T, 18, 3] robot FK keypoints of the solution (MuJoCo), metres.
        targets: float64 [T, 18, 3] the IK targets, metres.
        residual_m: [T] mean over keypoints of ‖p_j − y_j‖ per frame, metres (no alignment).
        iterations: int [T] QP iterations per frame.
        hit_cap: bool [T] frames still improving when the iteration cap stopped them.
        seconds: wall time of the solve.
        solver: the QP backend used.
    """

    motion: RobotMotion
    keypoints: np.ndarray
    targets: np.ndarray
    residual_m: np.ndarray
    iterations: np.ndarray
    hit_cap: np.ndarray
    seconds: float
    solver: str

    @property
    def frames_per_s(self) -> float:
        return float(len(self.residual_m) / self.seconds) if self.seconds > 0 else math.inf

    def summary(self) -> dict[str, float | int | list[int] | str]:
        """JSON-ready summary: frames, fps, frames/s, residual mean/max (mm), frames that hit the cap."""
        capped = np.flatnonzero(self.hit_cap)
        return {
            "frames": len(self.residual_m),
            "fps": float(self.motion.fps),
            "seconds": round(self.seconds, 3),
            "frames_per_s": round(self.frames_per_s, 1),
            "ik_residual_mm_mean": float(1000 * self.residual_m.mean()) if len(self.residual_m) else math.nan,
            "ik_residual_mm_max": float(1000 * self.residual_m.max()) if len(self.residual_m) else math.nan,
            "iterations_mean": float(self.iterations.mean()) if len(self.iterations) else 0.0,
            "cap_hit_frames": len(capped),
            "cap_hit_frame_indices": capped[:100].tolist(),
            "solver": self.solver,
        }


def pick_solver(preferred: str | None = None) -> str:
    """The QP backend: ``preferred`` if installed, else the first installed of :data:`PREFERRED_SOLVERS`."""
    available = list(qpsolvers.available_solvers)
    if preferred:
        if preferred not in available:
            raise BrSdkError(f"QP solver {preferred!r} is not installed (installed: {', '.join(available) or 'none'})",
                             field="solver", fix="pip install daqp, or pick an installed solver")
        return preferred
    for s in PREFERRED_SOLVERS:
        if s in available:
            return s
    if available:
        return available[0]
    raise BrSdkError("no QP solver is installed for mink", field="solver", fix="pip install daqp")


# ------------------------------------------------------------------------------------------------ geometry
def keypoint_frame(kp: np.ndarray) -> np.ndarray:
    """Pelvis frame of keypoints: [..., 18, 3] → rotation [..., 3, 3] with columns (forward, left, up).

    left = unit(left_hip − right_hip); up = unit(torso − pelvis orthogonalised against left); forward = left × up.
    """
    kp = np.asarray(kp, dtype=np.float64)
    left = kp[..., K["left_hip"], :] - kp[..., K["right_hip"], :]
    left = left / np.maximum(np.linalg.norm(left, axis=-1, keepdims=True), 1e-9)
    up = kp[..., K["torso"], :] - kp[..., K["pelvis"], :]
    up = up - (up * left).sum(-1, keepdims=True) * left
    up = up / np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-9)
    fwd = np.cross(left, up)
    return np.stack([fwd, left, up], axis=-1)


def ik_targets(motion: HumanMotion, emb: Embodiment, *, scale_root: bool = True,
               targets: str = "conformed") -> np.ndarray:
    """Robot-proportioned targets of a human motion for ``emb``, float64 [T, 18, 3] m: :meth:`Embodiment.targets`.

    ``targets="conformed"`` (default): the source given the robot's trunk geometry, paper eq. 4, pelvis trajectory
    scaled to the legs. ``"paper"``: eq. 4 on the source joints as they are, from the source's root joint
    (``motion.root``), translated per frame onto the leg-scaled root trajectory
    (:func:`br_sdk.human.alignment.paper_targets`).
    """
    return emb.targets(motion.keypoints, scale_root=scale_root, convention=targets,
                       root=motion.root).astype(np.float64)


# --------------------------------------------------------------------------------------------- mink pieces
class KeypointTask(mink.Task):
    """Keypoint positions and semantic-link directions as one mink task.

    Error (length 3·18 + 3·|𝒟|): ``[p_j(q) − y_j]_j`` then ``[u_ab(q) − v_ab]_{(a,b)∈𝒟}`` (unit vectors).
    Jacobian: ``J_j = mj_jac`` at the keypoint; ``J_u = (I − u uᵀ)/‖p_b − p_a‖ (J_b − J_a)``.
    """

    def __init__(self, model: mujoco.MjModel, points: list[tuple[str, tuple[float, float, float]]],
                 weights: np.ndarray, direction_weight: float,
                 directions: tuple[tuple[int, int], ...] = DIRECTED_LINKS) -> None:
        n, nd = len(points), len(directions)
        cost = np.concatenate([np.repeat(np.asarray(weights, float), 3), np.full(3 * nd, float(direction_weight))])
        super().__init__(cost=cost, gain=1.0)
        self.model = model
        self.bodies = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b, _ in points])
        self.offsets = np.array([o for _, o in points], dtype=np.float64)
        self.directions = np.array(directions, dtype=int).reshape(-1, 2)
        self.target = np.zeros((n, 3))
        self.target_dirs = np.zeros((nd, 3))
        self._jac = np.zeros((n, 3, model.nv))

    def set_target(self, y: np.ndarray) -> None:
        """y: [18, 3] metres."""
        self.target = np.asarray(y, dtype=np.float64).reshape(-1, 3)
        a, b = self.directions[:, 0], self.directions[:, 1]
        v = self.target[b] - self.target[a]
        self.target_dirs = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)

    def positions(self, data: mujoco.MjData) -> np.ndarray:
        """[18, 3] keypoints at the configuration in ``data`` (after mj_kinematics)."""
        xmat = data.xmat[self.bodies].reshape(-1, 3, 3)
        return data.xpos[self.bodies] + np.einsum("nij,nj->ni", xmat, self.offsets)

    def error(self, data: mujoco.MjData) -> np.ndarray:
        """The task error without the Jacobian (for cost evaluations)."""
        p = self.positions(data)
        d = p[self.directions[:, 1]] - p[self.directions[:, 0]]
        u = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
        return np.concatenate([(p - self.target).reshape(-1), (u - self.target_dirs).reshape(-1)])

    def _error_jacobian(self, configuration: mink.Configuration) -> tuple[np.ndarray, np.ndarray]:
        data = configuration.data
        p = self.positions(data)
        for i, b in enumerate(self.bodies):
            mujoco.mj_jac(self.model, data, self._jac[i], None, p[i], int(b))
        a, b = self.directions[:, 0], self.directions[:, 1]
        d = p[b] - p[a]
        length = np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
        u = d / length
        proj = (np.eye(3)[None] - u[:, :, None] * u[:, None, :]) / length[:, :, None]
        ju = np.einsum("nij,njk->nik", proj, self._jac[b] - self._jac[a])
        err = np.concatenate([(p - self.target).reshape(-1), (u - self.target_dirs).reshape(-1)])
        jac = np.concatenate([self._jac.reshape(-1, self.model.nv), ju.reshape(-1, self.model.nv)])
        return err, jac

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        return self.error(configuration.data)

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        return self._error_jacobian(configuration)[1]

    def compute_qp_residual(self, configuration: mink.Configuration) -> tuple[np.ndarray, np.ndarray, float]:
        err, jac = self._error_jacobian(configuration)
        return self._weighted_residual(err, jac)


class JointBoxLimit(mink.Limit):
    """Box limits on the DoF after the step: ``lo ≤ q_dof + Δq_dof ≤ hi`` (``lo``/``hi`` [d], set per frame).

    Joint position limits and frame-to-frame velocity limits both become such a box; the root (free joint) is
    not limited. Assumes 1-DoF joints in qpos[7:] / qvel[6:] (hinge or slide), as every embodiment has.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        d = model.nv - 6
        self.projection = np.zeros((d, model.nv))
        self.projection[:, 6:] = np.eye(d)
        self.G = np.vstack([self.projection, -self.projection])
        self.lo = np.full(d, -_UNBOUNDED)
        self.hi = np.full(d, _UNBOUNDED)

    def set_box(self, lo: np.ndarray, hi: np.ndarray) -> None:
        self.lo = np.maximum(np.asarray(lo, float), -_UNBOUNDED)
        self.hi = np.minimum(np.asarray(hi, float), _UNBOUNDED)

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> mink.Constraint:
        del dt
        q = configuration.q[7:]
        h = np.concatenate([self.hi - q, q - self.lo])
        return mink.Constraint(G=self.G, h=np.maximum(h, 0.0))


def limb_collision_pairs(emb: Embodiment) -> list[tuple[list[int], list[int]]]:
    """Geom-id pairs (collision geometry only) between non-adjacent limbs: each forearm and hand (the subtree below
    the elbow keypoint's link) vs the other's, both whole legs (below the hip keypoint's links) and the pelvis/torso
    bodies; left vs right shank and foot (below the knees). Empty pairs (no collision geometry there) are dropped."""
    m = emb.model
    spec = emb.spec.keypoints

    def geoms(link: str) -> list[int]:
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)
        ids = mink.get_subtree_geom_ids(m, bid)
        return [g for g in ids if m.geom_contype[g] or m.geom_conaffinity[g]]

    def body_geoms(link: str) -> list[int]:
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)
        return [g for g in mink.get_body_geom_ids(m, bid) if m.geom_contype[g] or m.geom_conaffinity[g]]

    la, ra = geoms(spec["left_elbow"].link), geoms(spec["right_elbow"].link)
    ll, rl = geoms(spec["left_knee"].link), geoms(spec["right_knee"].link)
    lh, rh = geoms(spec["left_hip"].link), geoms(spec["right_hip"].link)  # whole legs: hands reach the hip links
    core = sorted(set(body_geoms(spec["pelvis"].link)) | set(body_geoms(spec["torso"].link)))
    pairs = [(la, ra), (la, lh + rh), (ra, lh + rh), (la, core), (ra, core), (ll, rl)]
    return [(a, b) for a, b in pairs if a and b]


# -------------------------------------------------------------------------------------------------- solver
class IKSolver:
    """Stateful per-frame IK for one embodiment (reuse it across motions of that robot)."""

    def __init__(self, emb: Embodiment, options: IKOptions | None = None) -> None:
        self.emb = emb
        self.options = opt = options or IKOptions()
        self.solver = pick_solver(opt.solver)
        m = emb.model
        self.model = m
        self.configuration = mink.Configuration(m, emb.nominal_qpos())
        weights = opt.keypoint_weights()
        self.keypoint_task = KeypointTask(m, emb.keypoint_points(), weights, opt.direction_weight)
        self.root_task = mink.FrameTask(int(emb.root_body), "body", position_cost=0.0,
                                        orientation_cost=opt.root_orientation_weight)
        self.posture_task = mink.PostureTask(m, cost=opt.posture_weight)
        self.posture_task.set_target(emb.nominal_qpos())
        self.tasks: list[mink.Task] = [self.keypoint_task, self.posture_task]
        if opt.root_orientation_weight > 0:
            self.tasks.append(self.root_task)
        self.box = JointBoxLimit(m)
        self.limits: list[mink.Limit] = [self.box]
        self.collision_pairs: list[tuple[list[int], list[int]]] = []
        if opt.collision_avoidance:
            self.collision_pairs = limb_collision_pairs(emb)
            if self.collision_pairs:
                self.limits.append(mink.CollisionAvoidanceLimit(m, self.collision_pairs,
                                                                minimum_distance_from_collisions=0.005,
                                                                collision_detection_distance=0.05))
        lim = emb.limits
        self.lower = np.where(np.isfinite(lim.lower), lim.lower, -_UNBOUNDED)
        self.upper = np.where(np.isfinite(lim.upper), lim.upper, _UNBOUNDED)
        self.velocity = np.asarray(lim.velocity, dtype=float)
        self.has_velocity = np.isfinite(self.velocity) & (self.velocity > 0)
        # Root orientation offset: R_root = R_keypoint_frame · R_off (from the nominal pose).
        nom = emb.nominal_qpos()
        data = mujoco.MjData(m)
        kp0 = mj_points(m, nom, emb.keypoint_points(), data)
        r_root0 = data.xmat[emb.root_body].reshape(3, 3).copy()
        self.r_off = keypoint_frame(kp0).T @ r_root0
        self.r_root0 = r_root0
        self.nominal_keypoints = kp0
        self.pelvis_in_root = r_root0.T @ (kp0[K["pelvis"]] - data.xpos[emb.root_body])

    # ------------------------------------------------------------------------------------------ pieces
    def root_rotation_target(self, y: np.ndarray) -> np.ndarray:
        """[3, 3] root body rotation implied by the targets' pelvis frame."""
        return keypoint_frame(y) @ self.r_off

    def initial_qpos(self, y: np.ndarray, how: str = "trunk") -> np.ndarray:
        """Nominal joints with the root placed on the targets y [18, 3].

        ``how="trunk"``: the rigid transform (Kabsch) that best maps the nominal trunk keypoints (pelvis, torso,
        shoulders, hips) onto the targets' is applied to the nominal root. ``how="frame"``: root orientation from
        the targets' pelvis frame (:func:`keypoint_frame`), position so that the pelvis keypoint lands on y_pelvis.
        """
        q = self.emb.nominal_qpos()
        if how == "trunk":
            r, t = kabsch(self.nominal_keypoints[list(TRUNK)], np.asarray(y, float)[list(TRUNK)])
            q[0:3] = r @ q[0:3] + t
            r = r @ self.r_root0
        else:
            r = self.root_rotation_target(y)
            q[0:3] = y[K["pelvis"]] - r @ self.pelvis_in_root
        q[3:7] = matrix_to_wxyz(r)
        return q

    def solve_continuation(self, y: np.ndarray, q_start: np.ndarray, max_iters: int, stages: int = 1
                           ) -> tuple[np.ndarray, int, bool]:
        """Solve towards y [18, 3] through ``stages`` intermediate targets on the straight line from the start
        pose's keypoints to y (continuation; it steers a cold start around local minima next to joint limits).
        Returns (qpos, total iterations, hit_cap of the last stage)."""
        q = np.asarray(q_start, dtype=np.float64)
        if stages <= 1:
            return self.solve_frame(y, q, max_iters)
        self.configuration.update(q)
        kp0 = self.keypoint_task.positions(self.configuration.data).copy()
        total, capped = 0, False
        for k in range(1, stages + 1):
            q, it, capped = self.solve_frame(kp0 + (k / stages) * (y - kp0), q, max_iters)
            total += it
        return q, total, capped

    def solve_first_frame(self, y: np.ndarray, max_iters: int, q_joints: np.ndarray | None = None
                          ) -> tuple[np.ndarray, int, bool]:
        """Cold start towards y [18, 3]: from the root placements of :meth:`initial_qpos` (nominal joints, or
        ``q_joints`` [d]), directly and by a 3-stage continuation; keeps the lowest-cost result.
        Returns (qpos, total iterations, hit_cap of the kept solve)."""
        best: tuple[float, np.ndarray, bool] | None = None
        total = 0
        for how, stages in (("trunk", 1), ("trunk", 3), ("frame", 1)):
            q0 = self.initial_qpos(y, how)
            if q_joints is not None:
                q0[7:] = q_joints
            q, it, capped = self.solve_continuation(y, q0, max_iters, stages)
            total += it
            self.keypoint_task.set_target(y)
            self.configuration.update(q)
            c = self._cost()
            if best is None or c < best[0]:
                best = (c, q, capped)
        assert best is not None
        return best[1], total, best[2]

    def keypoint_cost(self, y: np.ndarray, q: np.ndarray) -> float:
        """The keypoint task's cost alone (weighted m², positions and directions) of ``q`` [7 + d] towards y [18, 3]."""
        self.keypoint_task.set_target(y)
        self.configuration.update(q)
        e = self.keypoint_task.cost * self.keypoint_task.compute_error(self.configuration)
        return float(e @ e)

    def _cost(self) -> float:
        c = 0.0
        for task in self.tasks:
            e = task.cost * task.compute_error(self.configuration)
            c += float(e @ e)
        return c

    def set_box(self, q_prev: np.ndarray | None, fps: float | None) -> None:
        """Position limits, tightened by ``q_prev[7:] ± v_max/fps`` where the velocity limit is known."""
        lo, hi = self.lower.copy(), self.upper.copy()
        if q_prev is not None and fps and self.options.velocity_limits and self.has_velocity.any():
            step = self.velocity[self.has_velocity] / fps
            qd = q_prev[7:][self.has_velocity]
            lo[self.has_velocity] = np.maximum(lo[self.has_velocity], qd - step)
            hi[self.has_velocity] = np.minimum(hi[self.has_velocity], qd + step)
        self.box.set_box(lo, hi)

    def solve_frame(self, y: np.ndarray, q_start: np.ndarray, max_iters: int) -> tuple[np.ndarray, int, bool]:
        """Iterate from ``q_start`` towards targets y [18, 3] within the current box.

        Returns:
            (best qpos [7 + d], iterations, hit_cap) — ``hit_cap`` when the cap stopped a still-improving solve.
        """
        opt = self.options
        self.keypoint_task.set_target(y)
        self.root_task.set_target(mink.SE3.from_rotation(mink.SO3.from_matrix(self.root_rotation_target(y))))
        cfg = self.configuration
        q0 = np.array(q_start, dtype=np.float64)
        q0[7:] = np.clip(q0[7:], self.box.lo, self.box.hi)
        cfg.update(q0)
        cost = self._cost()
        best_q = q0
        iters = 0
        lam = opt.damping
        converged = cost <= opt.abs_tol
        while not converged and iters < max_iters:
            try:
                v = mink.solve_ik(cfg, self.tasks, 1.0, self.solver, damping=lam, limits=self.limits)
            except mink.NoSolutionFound:
                converged = True  # nothing better to do from here; keep the best iterate
                break
            iters += 1
            q = cfg.integrate(v, 1.0)
            q[7:] = np.clip(q[7:], self.box.lo, self.box.hi)
            cfg.update(q)
            new_cost = self._cost()
            if new_cost < cost:  # accept; relax the damping back towards its floor
                decrease = (cost - new_cost) / cost
                best_q, cost = q, new_cost
                lam = max(lam / 4.0, opt.damping)
                converged = cost <= opt.abs_tol or decrease <= opt.rel_tol
            else:  # reject: back to the best iterate, damp harder (Levenberg-Marquardt)
                cfg.update(best_q)
                lam *= 10.0
                converged = lam > MAX_DAMPING
        return best_q, iters, not converged


def solve_keypoints(emb: Embodiment, targets: np.ndarray, fps: float, *, options: IKOptions | None = None,
                    q_init: np.ndarray | None = None, progress: Callable[[int], None] | None = None,
                    solver: IKSolver | None = None) -> IKResult:
    """Per-frame IK of a keypoint sequence.

    Args:
        emb: the robot.
        targets: [T, 18, 3] keypoint targets, metres, world Z-up.
        fps: frame rate (sets the frame-to-frame velocity limits).
        options: weights and caps (default :class:`IKOptions`).
        q_init: optional [7 + d] start for the first frame (default: nominal joints, root on the targets).
        progress: called with 1 after every frame.
        solver: a reusable :class:`IKSolver` for ``emb`` (its options win over ``options``).

    Returns:
        :class:`IKResult`.
    """
    y = np.asarray(targets, dtype=np.float64)
    if y.ndim != 3 or y.shape[1:] != (18, 3) or len(y) == 0:
        raise MotionError(f"IK targets must have shape [T>0, 18, 3], got {list(y.shape)}", field="keypoints")
    if not np.isfinite(y).all():
        raise MotionError("IK targets contain NaN/inf", field="keypoints", fix="fill or drop the bad frames first")
    ik = solver or IKSolver(emb, options)
    opt = ik.options
    t0 = time.perf_counter()
    n = len(y)
    qpos = np.empty((n, emb.model.nq))
    iters = np.zeros(n, dtype=np.int32)
    capped = np.zeros(n, dtype=bool)
    q_prev: np.ndarray | None = None
    for t in range(n):
        if q_prev is None:
            ik.set_box(None, None)
            if q_init is None:
                q, iters[t], capped[t] = ik.solve_first_frame(y[t], opt.first_frame_iters)
            else:
                q, iters[t], capped[t] = ik.solve_frame(y[t], np.asarray(q_init, float), opt.first_frame_iters)
        else:
            ik.set_box(q_prev, fps)
            q, iters[t], capped[t] = ik.solve_frame(y[t], q_prev, opt.max_iters)
        q[3:7] /= np.linalg.norm(q[3:7])
        qpos[t] = q_prev = q
        if progress is not None:
            progress(1)
    if opt.velocity_limits and opt.backward_repair > 0 and n > 2:
        repair_backwards(ik, y, qpos, fps, round(opt.backward_repair * fps), iters, capped)
    seconds = time.perf_counter() - t0
    data = mujoco.MjData(emb.model)
    pts = emb.keypoint_points()
    kp = np.stack([mj_points(emb.model, q, pts, data) for q in qpos])
    residual = np.linalg.norm(kp - y, axis=-1).mean(-1)
    motion = RobotMotion(root_pos=qpos[:, 0:3], root_quat=qpos[:, 3:7], dof_pos=qpos[:, 7:], fps=fps,
                         joint_names=emb.joint_names, robot=emb.name, spec_sha256=emb.spec_sha256,
                         extras={"ik_residual_m": residual.astype(np.float32), "ik_iterations": iters,
                                 "ik_hit_cap": capped})
    return IKResult(motion, kp, y, residual, iters, capped, seconds, ik.solver)


MEET_TOL = 0.01
"""rad: a backward re-solve (:func:`repair_backwards`) has met the forward solution when every joint is this close."""


def saturated_runs(ik: IKSolver, qpos: np.ndarray, fps: float) -> list[tuple[int, int]]:
    """[(a, b)]: frames ``a+1 .. b`` each moved some joint by ≥ 98 % of its velocity limit × 1/fps from the frame
    before (qpos [T, 7 + d]): where the frame-to-frame limits held the solution back."""
    hv = ik.has_velocity
    if not hv.any():
        return []
    step = ik.velocity[hv] / fps
    sat = (np.abs(np.diff(qpos[:, 7:][:, hv], axis=0)) >= 0.98 * step).any(axis=1)  # [T - 1]: t → t + 1
    return [(a, b) for a, b in runs(sat)]


def repair_backwards(ik: IKSolver, y: np.ndarray, qpos: np.ndarray, fps: float, reach: int, iters: np.ndarray,
                     capped: np.ndarray) -> int:
    """Re-solve, backwards, the frames before each run of speed-limited frames (:func:`saturated_runs`), in place.

    The forward pass can enter a singular configuration (a straight elbow or knee, whose twist the keypoints do not
    fix) on the branch the warm start gives, and leave it only at the speed limits once the targets decide the
    branch: a jump of several frames. From the run's last frame, frames ``b−1, b−2, …`` are solved warm-started from
    the frame after them (within the velocity limits of it) until the backward solution meets the forward one
    (every joint within :data:`MEET_TOL`) or ``reach`` frames, the run before or the first frame are passed (so no
    frame is solved more than twice). The backward frames replace the forward ones when they join it (they met it,
    reached frame 0, or the frame before them steps to them within the velocity limits) and their summed keypoint
    cost (:meth:`IKSolver.keypoint_cost`) over the re-solved frames is lower.

    Args:
        ik: the solver of the forward pass; y: [T, 18, 3] targets; qpos: [T, 7 + d] the forward solution (changed in
        place); fps: Hz; reach: frames; iters, capped: [T] per-frame logs of the kept solves (changed in place).

    Returns:
        The number of frames replaced.
    """
    opt = ik.options
    replaced = 0
    prev_end = 0
    for a, b in saturated_runs(ik, qpos, fps):
        lo = max(0, a - reach, prev_end)  # never back across the run before: each frame is re-solved once at most
        prev_end = b
        back: dict[int, tuple[np.ndarray, int, bool]] = {}
        q_next = qpos[b].copy()
        met = False
        for t in range(b - 1, lo - 1, -1):
            ik.set_box(q_next, fps)
            q, it, cap = ik.solve_frame(y[t], q_next, opt.max_iters)
            q[3:7] /= np.linalg.norm(q[3:7])
            back[t] = (q, it, cap)
            if t <= a and np.abs(q[7:] - qpos[t, 7:]).max() < MEET_TOL:
                met = True
                break
            q_next = q
        if not back:
            continue
        first = min(back)
        joins = met or first == 0 or bool(np.all(  # the frame before the re-solved ones steps within the limits
            np.abs(back[first][0][7:] - qpos[first - 1, 7:])[ik.has_velocity] <= ik.velocity[ik.has_velocity] / fps))
        if not joins:
            continue
        frames = sorted(back)
        forward = sum(ik.keypoint_cost(y[t], qpos[t]) for t in frames)
        backward = sum(ik.keypoint_cost(y[t], back[t][0]) for t in frames)
        if backward < forward:
            for t in frames:
                qpos[t], iters[t], capped[t] = back[t]  # the kept solve's iterations and cap
            replaced += len(frames)
    return replaced


PAPER_IK_OPTIONS = IKOptions(direction_weight=0.1)
"""The IK's default options for the paper's targets: a lower w_dir, since the paper's pelvis → torso direction
(from the source's root joint to its chest joint) is one a robot's rigid trunk cannot follow together with the
torso and shoulder positions; at the default w_dir the direction terms pull the trunk off them."""


def retarget_ik(motion: HumanMotion, emb: Embodiment, *, options: IKOptions | None = None,
                progress: Callable[[int], None] | None = None, targets: str = "conformed") -> IKResult:
    """Human motion → robot motion by per-frame IK towards :func:`ik_targets` (``targets``: its convention; with
    ``"paper"`` and no ``options``, :data:`PAPER_IK_OPTIONS`)."""
    if options is None and targets == "paper":
        options = PAPER_IK_OPTIONS
    return solve_keypoints(emb, ik_targets(motion, emb, targets=targets), motion.fps, options=options,
                           progress=progress)


# ----------------------------------------------------------------------------------------------- check
def reachability_errors(emb: Embodiment, n: int = REACHABILITY_POSES, seed: int = REACHABILITY_SEED, *,
                        spread: float = REACHABILITY_SPREAD, restarts: int = REACHABILITY_RESTARTS,
                        options: IKOptions | None = None) -> np.ndarray:
    """[n, 18] keypoint errors (m) of IK towards the FK keypoints of ``n`` random in-limit poses.

    Poses: :func:`br_sdk.robots.embodiment.random_configurations` (random root, joints uniform within limits), with the
    joints pulled towards the nominal pose: ``q = q_nom + spread (q_rand − q_nom)`` (still within limits).
    IK: cold start from the nominal joints with the root placed on the targets (:meth:`IKSolver.solve_first_frame`);
    a pose not recovered within 1 mm (mean) is retried from up to ``restarts`` random in-limit joint starts
    (seeded), keeping the best — a local IK can stall in a local minimum next to joint limits.
    """

    opt = options or replace(IKOptions(), first_frame_iters=300, rel_tol=1e-6, abs_tol=1e-12,
                             posture_weight=0.0, root_orientation_weight=0.0, velocity_limits=False)
    ik = IKSolver(emb, opt)
    ik.set_box(None, None)
    data = mujoco.MjData(emb.model)
    pts = emb.keypoint_points()
    nominal = emb.nominal_dof()
    poses = random_configurations(emb, n, seed)
    poses[:, 7:] = nominal + spread * (poses[:, 7:] - nominal)
    starts = nominal + spread * (random_configurations(emb, restarts, seed + 1)[:, 7:] - nominal)
    errs = np.empty((n, 18))
    for i, qp in enumerate(poses):
        y = mj_points(emb.model, qp, pts, data)
        q, _, _ = ik.solve_first_frame(y, opt.first_frame_iters)
        e = np.linalg.norm(mj_points(emb.model, q, pts, data) - y, axis=-1)
        for start in starts:
            if e.mean() <= 1e-3:
                break
            q, _, _ = ik.solve_first_frame(y, opt.first_frame_iters, q_joints=start)
            e2 = np.linalg.norm(mj_points(emb.model, q, pts, data) - y, axis=-1)
            if e2.mean() < e.mean():
                e = e2
        errs[i] = e
    return errs
