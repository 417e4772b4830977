"""Dynamic feasibility of a robot motion: can contact forces at the soles, within friction, explain it?

Method (``docs/physics.md`` has the reasoning behind every number):

1. **Velocities and accelerations.** Between frames, ``v[t+½] = mj_differentiatePos(q[t], q[t+1]) · fps`` (MuJoCo's
   own quaternion handling; the free joint's angular rows come out in the body frame, the same for both ends of
   the step). The half-step velocities are smoothed by a Savitzky-Golay filter (:data:`SMOOTH_WINDOW_S` seconds,
   polynomial order :data:`SMOOTH_POLYORDER`, ``mode="interp"``: polynomials up to that order, e.g. a free fall, pass
   unchanged, ends included); ``qvel[t]`` is the mean of the two half steps around frame t and ``qacc[t]`` their
   difference × fps (the first and last frames take their neighbour's acceleration).
2. **Inverse dynamics without contacts.** ``mj_inverse`` on the robot's model with contacts and joint limits
   disabled for the call (``mjDSBL_CONTACT | mjDSBL_LIMIT``: from kinematic data MuJoCo's constraint forces follow
   penetration depth, not physics) gives ``qfrc`` [nv], the generalised force the motion needs. Its first 6 rows
   (the free joint: world force, then moment about the root in the root's frame) have no actuator.
3. **Contact forces by a QP per frame.** At the active sole points (the contact schedule,
   :func:`br_sdk.physics.contacts.schedule_from_points` on MuJoCo's sole positions) each force is a non-negative
   combination of the 4 edges ``ẑ ± μ x̂``, ``ẑ ± μ ŷ`` of the friction pyramid inscribed in the cone of friction
   coefficient ``mu`` (so ``|f_t| ≤ μ f_n`` holds exactly). The forces enter the generalised coordinates through the
   point Jacobians (``mj_jac``: ``Jᵀ f``), so the root rows match ``qfrc``'s frames. Over the edge magnitudes
   λ ≥ 0 the QP minimises ``‖W (qfrc[:6] − J_rootᵀ f)‖² + w_τ ‖(qfrc[6:] − J_jointsᵀ f) / τ_max‖² + ε ‖λ / m g‖²``
   with ``W = diag(1, 1, 1, 1/L, 1/L, 1/L) / (m g)`` (L the nominal root height: forces as fractions of the weight,
   moments as fractions of weight × leg length), w_τ = :data:`QP_TORQUE_WEIGHT` (of the distributions that explain
   the root wrench, the one with the smallest joint torques: where two feet share the load, the motion gets the
   benefit of the doubt) and ε = :data:`QP_REGULARISATION`. Solver: DAQP through qpsolvers (:data:`SOLVER`).
4. **Per frame:** the residual ``r = qfrc[:6] − J_rootᵀ f``: force ``|r[:3]| / (m g)`` and moment ``|r[3:]|`` (N·m,
   and ÷ m g L); joint torques ``τ = qfrc[6:] − (Jᵀ f)[6:]`` ÷ the effort limits (:func:`effort_limits`); friction
   use ``|F_t| / (μ F_n)`` of the total contact force (independent of how the QP shares it between points); the
   centre-of-pressure margin (the point on the ground where the required contact wrench has no horizontal moment,
   i.e. the ZMP, against the convex hull of the active points: positive inside, m; the QP's own forces keep their
   centre of pressure inside by construction); the horizontal speed of the active points (sliding stance feet).
5. **Verdict** (:class:`Thresholds`): a frame is *bad* when its residual force, residual moment or torque ratio
   exceeds its limit; the motion is ``feasible`` when the 95th percentiles of the residual force, residual moment and
   torque ratio are within the limits and no run of bad frames lasts longer than ``max_bad_run_s``. Sliding is
   reported (``sliding_frames``) but not part of the verdict: friction-cone feasibility does not see it.

MuJoCo's contact forces are never used: they come from penetration depth when the data is kinematic.
"""
from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field

import mujoco
import numba as nb
import numpy as np
import qpsolvers
from scipy.optimize import nnls
from scipy.signal import savgol_filter

from br_sdk.core.errors import BrSdkError
from br_sdk.core.motion_types import RobotMotion
from br_sdk.human.contacts import point_speed
from br_sdk.physics.contacts import schedule_from_points
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_robot

MU_DEFAULT = 0.8
"""Coulomb friction coefficient of sole on floor (rubber on concrete or wood is 0.6–1.0; 0.8 is the common choice
of humanoid controllers)."""
SMOOTH_WINDOW_S = 0.15
"""s: Savitzky-Golay window on the half-step velocities (5 frames at 30 fps, rounded up to odd)."""
SMOOTH_POLYORDER = 2
"""Savitzky-Golay polynomial order (quadratic velocities, i.e. linear accelerations, pass unchanged)."""
QP_TORQUE_WEIGHT = 1e-5
"""Weight of the joint torques (as fractions of their effort limits) in the QP, against 1 for the root rows: among
the force distributions that explain the root wrench, the QP picks the one with the smallest torques (what a
controller would do in double support), at the price of a root residual of ~1e-5 m·g."""
QP_REGULARISATION = 1e-7
"""ε of the QP: keeps its Hessian positive definite where the torque rows leave a direction free."""
SOLVER = "daqp"
"""The qpsolvers backend: DAQP (dual active set; exact on these small dense box-constrained problems, fastest of
the pip-installable solvers at this size and already a dependency of mink)."""
DEFAULT_EFFORT_FRACTION = {"leg": 0.4, "torso": 0.2, "arm": 0.08}
"""Effort limit for a DoF whose description gives none, as a fraction of m·g·L (robot weight × nominal root height):
leg joints (ancestors of a foot link) 0.4, trunk joints (ancestors of both hands) 0.2, the rest (arms, neck) 0.08.
Medians of the described robots are: hip pitch and knee 0.47–0.6, hip roll/yaw 0.1–0.3, ankles 0.03–0.1, waist
0.14–0.27, shoulders 0.05–0.12, elbows 0.04–0.07 (G1, GR1-T1, GR2, TienKung, Atlas)."""
_EDGE_DIRS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


@dataclass(frozen=True)
class Thresholds:
    """The verdict's limits (calibration in ``docs/physics.md``)."""

    residual_force: float = 0.1
    """fraction of m·g: a frame needing more external root force than this is bad; the p95 must stay below."""
    residual_moment: float = 0.1
    """fraction of m·g·L: likewise for the external root moment."""
    torque_ratio: float = 1.0
    """|τ| ÷ effort limit, the worst joint of the frame."""
    max_bad_run_s: float = 0.2
    """s: the longest run of bad frames a feasible motion may have (isolated impact spikes pass)."""
    slide_speed: float = 0.1
    """m/s: an active sole point moving horizontally faster than this is sliding (reported only)."""


THRESHOLDS = Thresholds()


class FeasibilityError(BrSdkError):
    """The feasibility analysis cannot run on this motion or robot."""


@dataclass
class FeasibilityReport:
    """Per-frame results of :func:`feasibility` ([T] arrays unless noted; NaN where undefined) and the verdict.

    Attributes:
        robot, fps, mass (kg), leg_length (m, the nominal root height), mu: the setting.
        joint_names: the d DoF names.
        contacts: bool [T, P] active sole points.
        contact_forces: [T, P, 3] N, world frame (zero at inactive points).
        residual_force: |external root force| / (m g).
        residual_moment_nm: |external root moment| N·m; residual_moment: ÷ (m g L).
        torques: [T, d] N·m (N for slides) the actuators must produce; effort: [d] the limits used;
            effort_default: bool [d] where :data:`DEFAULT_EFFORT_FRACTION` supplied the limit.
        torque_ratio: max over joints of |τ| / effort.
        friction_use: |F_t| / (μ F_n) of the total contact force (NaN without load).
        cop_margin: m, signed distance of the required centre of pressure to the support polygon (> 0 inside; NaN
            without contact or without downward load).
        slide_speed: m/s, max horizontal speed of the active points (0 without contact).
        bad: bool, the frames that break a limit.
        thresholds: the :class:`Thresholds` of the verdict.
    """

    robot: str
    fps: float
    mass: float
    leg_length: float
    mu: float
    joint_names: tuple[str, ...]
    contacts: np.ndarray
    contact_forces: np.ndarray
    residual_force: np.ndarray
    residual_moment_nm: np.ndarray
    residual_moment: np.ndarray
    torques: np.ndarray
    effort: np.ndarray
    effort_default: np.ndarray
    torque_ratio: np.ndarray
    friction_use: np.ndarray
    cop_margin: np.ndarray
    slide_speed: np.ndarray
    bad: np.ndarray = field(init=False)
    thresholds: Thresholds = THRESHOLDS

    def __post_init__(self) -> None:
        th = self.thresholds
        self.bad = ((self.residual_force > th.residual_force) | (self.residual_moment > th.residual_moment)
                    | (self.torque_ratio > th.torque_ratio))

    @property
    def num_frames(self) -> int:
        return len(self.residual_force)

    def longest_bad_run(self) -> tuple[int, int]:
        """(start frame, length in frames) of the longest run of bad frames; (−1, 0) when there is none."""
        return _longest_run(self.bad)

    def reasons(self) -> list[str]:
        """Why the motion is infeasible (empty when it is feasible)."""
        th = self.thresholds
        out = []
        if _pct(self.residual_force, 95) > th.residual_force:
            out.append(f"residual force p95 {_pct(self.residual_force, 95):.2f} m·g > {th.residual_force:g}")
        if _pct(self.residual_moment, 95) > th.residual_moment:
            out.append(f"residual moment p95 {_pct(self.residual_moment, 95):.3f} m·g·L > {th.residual_moment:g}")
        if _pct(self.torque_ratio, 95) > th.torque_ratio:
            out.append(f"torque ratio p95 {_pct(self.torque_ratio, 95):.2f} > {th.torque_ratio:g}")
        start, n = self.longest_bad_run()
        if n / self.fps > th.max_bad_run_s:
            out.append(f"{n} bad frames in a row from frame {start} ({n / self.fps:.2f} s > {th.max_bad_run_s:g} s)")
        return out

    @property
    def feasible(self) -> bool:
        return self.num_frames > 0 and not self.reasons()

    @property
    def sliding(self) -> np.ndarray:
        """bool [T]: frames where an active sole point slides faster than ``thresholds.slide_speed``."""
        return self.slide_speed > self.thresholds.slide_speed

    def worst_joints(self, k: int = 3) -> list[dict]:
        """The k joints with the highest 95th-percentile torque ratio: name, p95 ratio, frames over the limit."""
        if not self.num_frames:
            return []
        ratio = np.abs(self.torques) / self.effort
        p95 = np.percentile(ratio, 95, axis=0)
        order = np.argsort(-p95)[:k]
        return [{"joint": self.joint_names[j], "ratio_p95": float(p95[j]),
                 "frames_over": int((ratio[:, j] > self.thresholds.torque_ratio).sum()),
                 "effort": float(self.effort[j]), "effort_default": bool(self.effort_default[j])} for j in order]

    def summary(self) -> dict:
        """JSON-ready dict (NaN → None): percentiles (p50, p95, max; the CoP margin's p5, p50, min since low is
        bad), run lengths, the verdict and its reasons, the thresholds."""
        start, n = self.longest_bad_run()
        slide_start, slide_n = _longest_run(self.sliding)
        doc: dict = {"feasible": self.feasible, "reasons": self.reasons(), "frames": self.num_frames,
                     "fps": self.fps, "mu": self.mu, "mass_kg": self.mass, "leg_length_m": self.leg_length}
        for key, arr in (("residual_force", self.residual_force), ("residual_moment", self.residual_moment),
                         ("residual_moment_nm", self.residual_moment_nm), ("torque_ratio", self.torque_ratio),
                         ("friction_use", self.friction_use), ("slide_speed", self.slide_speed)):
            doc[f"{key}_p50"], doc[f"{key}_p95"], doc[f"{key}_max"] = (
                _pct(arr, 50), _pct(arr, 95), float(np.nanmax(arr)) if np.isfinite(arr).any() else math.nan)
        cop = 1000 * self.cop_margin
        doc["cop_margin_mm_p5"], doc["cop_margin_mm_p50"] = _pct(cop, 5), _pct(cop, 50)
        doc["cop_margin_mm_min"] = float(np.nanmin(cop)) if np.isfinite(cop).any() else math.nan
        doc["cop_outside_frames"] = int((self.cop_margin < 0).sum())
        doc["torque_over_frames"] = int((self.torque_ratio > self.thresholds.torque_ratio).sum())
        doc["worst_joints"] = self.worst_joints()
        doc["effort_defaults"] = int(self.effort_default.sum())
        doc["bad_frames"] = int(self.bad.sum())
        doc["longest_bad_run_frames"], doc["longest_bad_run_start"] = n, start
        doc["longest_bad_run_s"] = n / self.fps
        doc["no_contact_frames"] = int((~self.contacts.any(1)).sum())
        doc["sliding_frames"] = int(self.sliding.sum())
        doc["longest_slide_run_frames"], doc["longest_slide_run_start"] = slide_n, slide_start
        doc["thresholds"] = asdict(self.thresholds)
        return _json_ready(doc)


# ------------------------------------------------------------------------------------------------ helpers
def _pct(a: np.ndarray, q: float) -> float:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else math.nan


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    best, start, cur, cur_start = 0, -1, 0, 0
    for i, b in enumerate(np.asarray(mask, bool)):
        if b:
            if cur == 0:
                cur_start = i
            cur += 1
            if cur > best:
                best, start = cur, cur_start
        else:
            cur = 0
    return start, best


def _json_ready(o):
    if isinstance(o, dict):
        return {k: _json_ready(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_json_ready(v) for v in o]
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def joint_classes(emb: Embodiment) -> list[str]:
    """Per DoF: ``"leg"`` (its body is an ancestor of a foot link, or the foot itself), ``"torso"`` (an ancestor of
    both hands' links) or ``"arm"`` (everything else: arms, neck, head)."""
    m = emb.model

    def chain(name: str) -> set[int]:
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        out = set()
        while b > 0:
            out.add(int(b))
            b = int(m.body_parentid[b])
        return out

    feet = chain(emb.spec.feet["left"].link) | chain(emb.spec.feet["right"].link)
    hands = [chain(emb.spec.keypoints[f"{s}_hand"].link) for s in ("left", "right")]
    out = []
    for j in range(1, m.njnt):
        b = int(m.jnt_bodyid[j])
        out.append("leg" if b in feet else "torso" if b in hands[0] and b in hands[1] else "arm")
    return out


def effort_limits(emb: Embodiment) -> tuple[np.ndarray, np.ndarray]:
    """The actuator effort limits the physics stage uses, per DoF (N·m; N for slides).

    Returns:
        ``(effort [d], defaulted bool [d])``: the description's / spec's limit (``emb.limits.effort``) where it gives
        one, else :data:`DEFAULT_EFFORT_FRACTION` of m·g·L by :func:`joint_classes` (``defaulted`` True there).
    """
    eff = np.array(emb.limits.effort, dtype=np.float64)
    missing = ~(np.isfinite(eff) & (eff > 0))
    if missing.any():
        m = emb.model
        scale = float(m.body_subtreemass[emb.root_body]) * float(np.linalg.norm(m.opt.gravity)) * float(
            emb.nominal_qpos()[2])
        cls = joint_classes(emb)
        eff[missing] = [DEFAULT_EFFORT_FRACTION[cls[i]] * scale for i in np.flatnonzero(missing)]
    return eff, missing


def derivatives(model: mujoco.MjModel, qpos: np.ndarray, fps: float, *, window_s: float = SMOOTH_WINDOW_S,
                polyorder: int = SMOOTH_POLYORDER) -> tuple[np.ndarray, np.ndarray]:
    """``(qvel [T, nv], qacc [T, nv])`` of qpos rows [T, nq] at ``fps`` (step 1 of the module docstring; zeros for
    a single frame). ``window_s = 0`` disables the smoothing."""
    t = len(qpos)
    nv = model.nv
    if t < 2:
        return np.zeros((t, nv)), np.zeros((t, nv))
    half = np.empty((t - 1, nv))
    for i in range(t - 1):
        mujoco.mj_differentiatePos(model, half[i], 1.0 / fps, qpos[i], qpos[i + 1])
    win = math.ceil(window_s * fps) if window_s > 0 else 0
    win += 1 - win % 2  # odd
    win = min(win, (t - 1) - (1 - (t - 1) % 2))  # odd and ≤ the number of half steps
    if win > polyorder + 1:
        half = savgol_filter(half, win, polyorder, axis=0, mode="interp")
    qvel = np.empty((t, nv))
    qvel[1:-1] = 0.5 * (half[:-1] + half[1:])
    qacc = np.empty((t, nv))
    if t > 2:
        qacc[1:-1] = (half[1:] - half[:-1]) * fps
        qacc[0], qacc[-1] = qacc[1], qacc[-2]
        qvel[0] = half[0] - 0.5 * qacc[0] / fps
        qvel[-1] = half[-1] + 0.5 * qacc[-1] / fps
    else:
        qacc[:] = 0.0
        qvel[:] = half[0]
    return qvel, qacc


@contextmanager
def inverse_model(emb: Embodiment) -> Iterator[mujoco.MjModel]:
    """``emb.model`` with contacts and joint limits disabled for the duration (restored after)."""
    model = emb.model
    saved = int(model.opt.disableflags)
    model.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    try:
        yield model
    finally:
        model.opt.disableflags = saved


def inverse_dynamics(emb: Embodiment, qpos: np.ndarray, qvel: np.ndarray, qacc: np.ndarray) -> np.ndarray:
    """[T, nv] ``qfrc_inverse`` of ``mj_inverse`` with contacts and joint limits disabled (step 2)."""
    with inverse_model(emb) as model:
        data = mujoco.MjData(model)
        out = np.empty((len(qpos), model.nv))
        for i in range(len(qpos)):
            data.qpos[:], data.qvel[:], data.qacc[:] = qpos[i], qvel[i], qacc[i]
            mujoco.mj_inverse(model, data)
            out[i] = data.qfrc_inverse
    return out


def friction_edges(mu: float) -> np.ndarray:
    """[3, 4] the edges ``ẑ ± μ x̂``, ``ẑ ± μ ŷ`` of the friction pyramid inscribed in the cone of coefficient μ
    (unit normal component: λ on an edge is its normal force)."""
    e = np.zeros((3, 4))
    e[:2] = mu * _EDGE_DIRS.T
    e[2] = 1.0
    return e


def solve_nonnegative_qp(h: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``argmin ½ λᵀ h λ + gᵀ λ`` over λ ≥ 0 (h positive definite): DAQP through qpsolvers; if the solver gives up
    (not seen), NNLS on the same problem through h's Cholesky factor."""
    lam = qpsolvers.solve_qp(h, g, lb=np.zeros(len(g)), solver=SOLVER)
    if lam is None:
        c = np.linalg.cholesky(h)  # h = c cᵀ: ½‖cᵀ λ + c⁻¹ g‖² has the same minimiser
        lam, _ = nnls(c.T, -np.linalg.solve(c, g))
    return np.maximum(lam, 0.0)


@nb.njit(cache=True)
def _cross2(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


@nb.njit(cache=True)
def _seg_dist(p, a, b):
    abx, aby = b[0] - a[0], b[1] - a[1]
    den = abx * abx + aby * aby
    s = 0.0
    if den > 0:
        s = min(1.0, max(0.0, ((p[0] - a[0]) * abx + (p[1] - a[1]) * aby) / den))
    dx, dy = p[0] - (a[0] + s * abx), p[1] - (a[1] + s * aby)
    return math.sqrt(dx * dx + dy * dy)


@nb.njit(cache=True)
def polygon_margin(pts: np.ndarray, p: np.ndarray) -> float:
    """Signed distance (m) of p [2] to the convex hull of pts [K, 2] (K ≥ 1; Andrew's monotone chain): > 0
    inside, < 0 outside; a degenerate hull (one point, a segment) has no inside."""
    k = len(pts)
    order = np.argsort(pts[:, 0] + 1e-9 * pts[:, 1])
    srt = pts[order]
    hull = np.empty((2 * k, 2))
    m = 0
    for i in range(k):  # lower chain
        while m >= 2 and _cross2(hull[m - 2], hull[m - 1], srt[i]) <= 1e-12:
            m -= 1
        hull[m] = srt[i]
        m += 1
    lo = m + 1
    for i in range(k - 2, -1, -1):  # upper chain
        while m >= lo and _cross2(hull[m - 2], hull[m - 1], srt[i]) <= 1e-12:
            m -= 1
        hull[m] = srt[i]
        m += 1
    m = max(m - 1, 1)  # the last point repeats the first
    if m == 1:
        return -_seg_dist(p, hull[0], hull[0])
    d = 1e300
    inside = m >= 3
    for i in range(m):
        a, b = hull[i], hull[(i + 1) % m]
        if inside and _cross2(a, b, p) < 0:
            inside = False
        d = min(d, _seg_dist(p, a, b))
    return d if inside else -d


@nb.njit(cache=True)
def _margins(pts: np.ndarray, active: np.ndarray, zmp: np.ndarray) -> np.ndarray:
    out = np.full(len(pts), np.nan)
    for i in range(len(pts)):
        if np.isfinite(zmp[i, 0]) and active[i].any():
            out[i] = polygon_margin(pts[i][active[i]], zmp[i])
    return out


def feasibility(robot_motion: RobotMotion, emb: Embodiment, *, mu: float = MU_DEFAULT,
                contacts: np.ndarray | None = None, window_s: float = SMOOTH_WINDOW_S,
                thresholds: Thresholds = THRESHOLDS) -> FeasibilityReport:
    """The dynamic-feasibility analysis of the module docstring.

    Args:
        robot_motion: the motion (``qpos = [root_pos, root_quat, dof_pos]`` at ``fps``).
        emb: its robot.
        mu: friction coefficient (default :data:`MU_DEFAULT`).
        contacts: bool [T, P] active sole points (default :func:`br_sdk.physics.contacts.contact_schedule`).
        window_s: smoothing window (s, 0 = none; :data:`SMOOTH_WINDOW_S`).
        thresholds: the verdict's limits.

    Returns:
        :class:`FeasibilityReport`.
    """
    check_robot(robot_motion, emb)
    if not mu > 0:
        raise FeasibilityError(f"friction coefficient {mu}", field="mu", fix="give μ > 0 (default 0.8)")
    qpos = robot_motion.qpos()
    t, p_count = len(qpos), sum(emb.sole_counts)
    if contacts is not None:
        contacts = np.asarray(contacts, dtype=bool)
        if contacts.shape != (t, p_count):
            raise FeasibilityError(f"contacts have shape {list(contacts.shape)}, not [T, P] = [{t}, {p_count}]",
                                   field="contacts", fix="one column per sole point of emb.soles()")
    mass = float(emb.model.body_subtreemass[emb.root_body])
    weight = mass * float(np.linalg.norm(emb.model.opt.gravity))
    leg = float(emb.nominal_qpos()[2])
    effort, defaulted = effort_limits(emb)
    qfrc, pts, jac, root_rot, root_pos = _dynamics(emb, qpos, robot_motion.fps, window_s)
    if contacts is None:
        contacts = schedule_from_points(pts, robot_motion.fps)
    forces, gen = _contact_forces(jac, qfrc, contacts, mu, weight, leg, effort)
    measures = _frame_measures(qfrc, gen, forces, pts, root_rot, root_pos, contacts, robot_motion.fps, mu, weight,
                               leg, effort)
    return FeasibilityReport(
        robot=emb.name, fps=robot_motion.fps, mass=mass, leg_length=leg, mu=mu, joint_names=emb.joint_names,
        contacts=contacts, contact_forces=forces, effort=effort, effort_default=defaulted, thresholds=thresholds,
        **measures)


def _dynamics(emb: Embodiment, qpos: np.ndarray, fps: float, window_s: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps 1-2 of the module docstring on ``qpos`` [T, nq] at ``fps`` (Hz): the smoothed derivatives
    (:func:`derivatives`, ``window_s`` s), MuJoCo's inverse dynamics, the sole points and their Jacobians.

    Returns:
        qfrc [T, nv] (N, N·m: root force (world) and moment (root frame), then joint torques), sole points [T, P, 3]
        (m, world), their translation Jacobians [T, P, 3, nv], the root's rotation [T, 3, 3] and position [T, 3].
    """
    bodies = np.array([mujoco.mj_name2id(emb.model, mujoco.mjtObj.mjOBJ_BODY, link) for link, _ in emb.sole_points()])
    offsets = np.array([off for _, off in emb.sole_points()], dtype=np.float64)
    root = emb.root_body
    t, p_count = len(qpos), len(bodies)
    with inverse_model(emb) as model:
        nv = model.nv
        qvel, qacc = derivatives(model, qpos, fps, window_s=window_s)
        data = mujoco.MjData(model)
        qfrc = np.empty((t, nv))
        pts = np.empty((t, p_count, 3))
        jac = np.zeros((t, p_count, 3, nv))
        root_rot = np.empty((t, 3, 3))
        root_pos = np.empty((t, 3))
        for i in range(t):
            data.qpos[:], data.qvel[:], data.qacc[:] = qpos[i], qvel[i], qacc[i]
            mujoco.mj_inverse(model, data)
            qfrc[i] = data.qfrc_inverse
            root_rot[i] = data.xmat[root].reshape(3, 3)
            root_pos[i] = data.xpos[root]
            pts[i] = data.xpos[bodies] + np.einsum("kij,kj->ki", data.xmat[bodies].reshape(-1, 3, 3), offsets)
            for k in range(p_count):
                mujoco.mj_jac(model, data, jac[i, k], None, pts[i, k], bodies[k])
    return qfrc, pts, jac, root_rot, root_pos


def _contact_forces(jac: np.ndarray, qfrc: np.ndarray, contacts: np.ndarray, mu: float, weight: float, leg: float,
                    effort: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Step 3: per frame, the friction-pyramid forces at the active sole points (``contacts`` bool [T, P]) that best
    carry ``qfrc`` [T, nv] through the Jacobians ``jac`` [T, P, 3, nv]. Rows are scaled to fractions of m·g (root
    force, ``weight`` N), m·g·L (root moment, ``leg`` m) and ``effort`` [D] (joints, weighted); the pyramid-edge
    coefficients λ are in units of m·g.

    Returns:
        contact forces [T, P, 3] (N, world) and their generalised forces [T, nv].
    """
    t, nv = qfrc.shape
    p_count = jac.shape[1]
    edges = friction_edges(mu)
    scale = np.concatenate([np.full(3, 1.0 / weight), np.full(3, 1.0 / (weight * leg)),
                            math.sqrt(QP_TORQUE_WEIGHT) / effort])
    cols = np.einsum("tpin,ij->tnpj", jac, edges).reshape(t, nv, 4 * p_count) * (scale[:, None] * weight)
    target = qfrc * scale
    hess = np.einsum("tnk,tnl->tkl", cols, cols)
    hess[:, np.arange(4 * p_count), np.arange(4 * p_count)] += QP_REGULARISATION
    grad = -np.einsum("tnk,tn->tk", cols, target)
    lam = np.zeros((t, p_count, 4))
    for i in range(t):
        act = np.flatnonzero(contacts[i])
        if len(act):
            idx = (4 * act[:, None] + np.arange(4)).reshape(-1)
            lam[i, act] = solve_nonnegative_qp(hess[i][np.ix_(idx, idx)], grad[i, idx]).reshape(-1, 4)
    forces = np.einsum("ij,tpj->tpi", edges, lam) * weight  # N, world
    return forces, np.einsum("tpin,tpi->tn", jac, forces)


def _frame_measures(qfrc: np.ndarray, gen: np.ndarray, forces: np.ndarray, pts: np.ndarray, root_rot: np.ndarray,
                    root_pos: np.ndarray, contacts: np.ndarray, fps: float, mu: float, weight: float, leg: float,
                    effort: np.ndarray) -> dict[str, np.ndarray]:
    """Step 4: the per-frame measures of :class:`FeasibilityReport` from the required generalised forces ``qfrc``
    [T, nv], those the contact ``forces`` [T, P, 3] (N) give (``gen`` [T, nv]), the sole points ``pts`` [T, P, 3] (m)
    and the root's pose (``root_rot`` [T, 3, 3], ``root_pos`` [T, 3] m). Keys are the report's field names."""
    t, p_count = contacts.shape
    r = qfrc[:, :6] - gen[:, :6]
    res_f, res_m = np.linalg.norm(r[:, :3], axis=1), np.linalg.norm(r[:, 3:], axis=1)
    torques = qfrc[:, 6:] - gen[:, 6:]
    net = forces.sum(1)
    loaded = net[:, 2] > 1e-3 * weight
    friction = np.where(loaded, np.linalg.norm(net[:, :2], axis=1) / (mu * np.where(loaded, net[:, 2], 1.0)), np.nan)
    # the required contact wrench about the world origin, and where on the ground it has no horizontal moment
    force = qfrc[:, :3]
    moment = np.einsum("tij,tj->ti", root_rot, qfrc[:, 3:6]) + np.cross(root_pos, force)
    down = force[:, 2] > 1e-3 * weight
    zmp = np.where(down[:, None], np.stack([-moment[:, 1], moment[:, 0]], 1) / np.where(down, force[:, 2], 1.0)[
        :, None], np.nan)
    cop = _margins(np.ascontiguousarray(pts[..., :2]), contacts, zmp)
    speed = point_speed(pts[..., :2], fps) if t > 1 else np.zeros((t, p_count))
    slide = np.where(contacts, speed, 0.0).max(axis=1) if p_count else np.zeros(t)
    ratio = np.abs(torques) / effort
    return {"residual_force": res_f / weight, "residual_moment_nm": res_m, "residual_moment": res_m / (weight * leg),
            "torques": torques, "torque_ratio": ratio.max(axis=1) if torques.shape[1] else np.zeros(t),
            "friction_use": friction, "cop_margin": cop, "slide_speed": slide}
