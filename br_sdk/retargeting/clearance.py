"""Clearance: a retargeted motion whose limbs do not pass through each other or through the floor.

A tracker cannot execute a reference whose hands sit inside its hips or whose feet are under the floor, and the
per-frame targets often ask for exactly that (a human's hands brush their thighs; a BVH's ankle joint sits at the
floor where a robot's ankle is 5-8 cm above its sole). This stage runs after IK, the decoder and refinement, on the
frames that need it, with the collision checks ``br-sdk playback`` reports (:mod:`br_sdk.robots.collisions`: MuJoCo's
own, and the exact lowest point of every collision geom):

1. **Root up where both legs are down.** Per frame, the depth of each collision geom in the ground; the root is
   lifted by the depth both legs share (the shallower leg's deepest geom) or that any other limb needs, beyond
   :attr:`ClearanceOptions.allowed_depth`, as a smooth envelope over time (a running maximum over ±2σ,
   Gaussian-smoothed with σ :attr:`ClearanceOptions.lift_smoothing_s`, never below the frame's own need). Lifting the
   root changes no keypoint relative to the others: MAMPJPE (per-frame Procrustes-aligned) is unchanged by it. A
   single leg's extra depth (a swing toe scraping the floor) is left to step 2, so the stance foot is not lifted off
   the ground with it.
2. **Limbs apart, the other leg up.** On the frames whose limbs interpenetrate deeper than
   :attr:`ClearanceOptions.fix_depth`, or with a geom that deep in the ground (every
   :attr:`ClearanceOptions.stride`-th frame of each run and its last, warm-started from the previous one, corrections
   interpolated between), a small QP over the joint angles (root fixed; DAQP) moves the keypoints as little as
   possible from the frame's pose (``min Σ_k ‖J_k Δq‖² + λ‖Δq‖²``, keypoint Jacobians from ``mj_jac``) subject to
   the joint limits, a trust region and, for each contact i with the robot itself or the floor (normal n_i from geom 1
   to geom 2, point p_i; the floor does not move), the linearised separation
   ``n_iᵀ (J_2(p_i) − J_1(p_i)) Δq ≥ depth_i + gap`` — gap :attr:`ClearanceOptions.separation` between limbs, 0 for
   the floor; pairs closer than :data:`br_sdk.robots.collisions.NEAR_MARGIN` may come no closer — with slack, so a row
   no step can meet does not block the others; repeated (contacts recomputed) until no contact is deeper than
   ``allowed_depth`` or :attr:`ClearanceOptions.iters` steps. The corrections are smoothed over time (Gaussian, σ
   :attr:`ClearanceOptions.smoothing_s`) so the motion gains no jerk at the edges of a corrected run; frames still
   too deep go through the round again (:attr:`ClearanceOptions.rounds`), and any left after that are solved frame by
   frame.
3. **What is left of the floor** (a leg the QP could not lift): the root, as in step 1.

Body pairs that interpenetrate at the nominal pose or that meet at a joint through geometry-less links are not
checked (:class:`br_sdk.robots.collisions.CollisionChecker`). The output's ``extras`` hold ``clearance_lift`` [T] (m)
and ``clearance_fixed`` [T] (bool, frames whose joints were changed).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import daqp
import mujoco
import numpy as np
from scipy.ndimage import maximum_filter1d

from br_sdk.core.errors import BrSdkError, check_nonnegative
from br_sdk.core.motion_types import RobotMotion
from br_sdk.core.rotations import wxyz_to_matrix
from br_sdk.core.timeseries import blocks, smooth
from br_sdk.human.contacts import runs
from br_sdk.robots.collisions import FK_BATCH_FROM, CollisionChecker, collision_checker
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_robot
from br_sdk.solve import kernels


@dataclass(frozen=True)
class ClearanceOptions:
    """Settings of :func:`clear` (units: m, frames).

    Attributes:
        fix_depth: a frame whose limbs interpenetrate deeper than this is corrected.
        allowed_depth: what a corrected frame may keep (a contact this deep or shallower is left alone; ground
            contacts too, so feet standing on the floor stay on it).
        iters: QP steps per frame and round.
        regularisation: λ, the weight of ‖Δq‖² (rad²) against the keypoint motion (m²).
        smoothing_s: σ (s) of the Gaussian over time applied to the joint corrections.
        lift_smoothing_s: σ (s) of the Gaussian over time of the root lift's envelope (a running maximum over ±2σ).
        separation: the linearised QP step aims at this gap (m) between the surfaces of each contact, so that
            smoothing, which shaves the peaks of the corrections, leaves them apart.
        max_step: trust region of one QP step (rad, m for slides) per joint.
        max_push: the most separation (m) one QP step asks of a contact (deeper ones take several steps).
        rounds: detect → solve → interpolate → smooth rounds (each on the frames still deeper than ``fix_depth``).
        stride: within a run of frames to correct, the QP is solved on every ``stride``-th frame and the run's last,
            the corrections interpolated linearly between them (the second round catches what that misses).
    """

    fix_depth: float = 0.003
    allowed_depth: float = 0.001
    iters: int = 6
    regularisation: float = 1e-3
    smoothing_s: float = 0.05
    lift_smoothing_s: float = 0.1
    stride: int = 3
    separation: float = 0.003
    max_step: float = 0.15
    max_push: float = 0.01
    rounds: int = 3

    def check(self) -> None:
        """Refuse out-of-range settings, naming the field."""
        check_nonnegative(self, ("fix_depth", "allowed_depth", "regularisation", "smoothing_s", "lift_smoothing_s",
                                 "max_step", "max_push"))
        if self.allowed_depth > self.fix_depth:
            raise BrSdkError("allowed_depth must not exceed fix_depth", field="allowed_depth",
                             fix=f"e.g. allowed_depth={self.fix_depth / 3:g}")
        if self.stride < 1:
            raise BrSdkError(f"stride must be ≥ 1, got {self.stride}", field="stride", fix="e.g. stride=3")
        if self.rounds < 1:
            raise BrSdkError(f"rounds must be ≥ 1, got {self.rounds}", field="rounds", fix="e.g. rounds=3")
        if self.iters < 1:
            raise BrSdkError(f"iters must be ≥ 1, got {self.iters}", field="iters", fix="e.g. iters=6")


class _SeparationQP:
    """The per-frame QP of step 2 for one embodiment."""

    def __init__(self, emb: Embodiment, checker: CollisionChecker, options: ClearanceOptions) -> None:
        self.checker, self.opt = checker, options
        m = checker.model
        self.nv = m.nv
        self.lower, self.upper = (b.numpy().astype(np.float64) for b in emb.clamp_bounds())
        self.points = [(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link), np.asarray(off, np.float64))
                       for link, off in emb.keypoint_points()]
        self._jp = np.zeros((3, m.nv))
        self._jp2 = np.zeros((3, m.nv))

    def _point_jac(self, body: int, point: np.ndarray, out: np.ndarray) -> np.ndarray:
        mujoco.mj_jac(self.checker.near_model, self.checker.near_data, out, None, point, body)
        return out[:, 6:]

    @staticmethod
    def _step(H: np.ndarray, f: np.ndarray, A: np.ndarray, lo: np.ndarray, bl: np.ndarray, bu: np.ndarray,
              slack_weight: float = 1e4) -> np.ndarray | None:
        """min ½ xᵀHx + fᵀx + ½ w‖s‖² s.t. A x + s ≥ lo, s ≥ 0, bl ≤ x ≤ bu: the separation rows with slack, so
        that a row no step can meet within the trust region (a contact next to the joint axis) does not block the
        others.
        None when the solver fails."""
        n, k = len(bl), len(lo)
        Hs = np.zeros((n + k, n + k))
        Hs[:n, :n] = H
        Hs[n:, n:] = slack_weight * np.eye(k)
        As = np.hstack([A, np.eye(k)])
        upper = np.concatenate([bu, np.full(k, 1e30), np.full(k, 1e30)])
        lower = np.concatenate([bl, np.zeros(k), lo])
        x, _, flag, _ = daqp.solve(Hs, np.concatenate([f, np.zeros(k)]), As, upper, lower,
                                   np.zeros(n + 2 * k, dtype=np.int32))
        return x[:n] if flag >= 1 else None

    def solve(self, qpos: np.ndarray, start: np.ndarray | None = None, hold: np.ndarray | None = None
              ) -> np.ndarray:
        """qpos [7 + d] → qpos with the joints moved until no contact is deeper than ``allowed_depth`` (or
        ``iters`` steps); ``hold`` (bool [d]): joints left where they are.

        The objective is the keypoint motion away from ``qpos`` (not from the last iterate), so ``start`` (a qpos to
        begin from, e.g. a neighbouring frame's correction applied to this one) changes the work, not the answer."""
        opt, m, d = self.opt, self.checker.near_model, self.checker.near_data
        q0 = np.asarray(qpos, np.float64)
        q = np.array(q0 if start is None else start, np.float64)
        nd = self.nv - 6
        for _ in range(opt.iters):
            contacts = self.checker.near_contacts(q)  # near pairs too: what is apart stays apart
            if not (contacts.depth > opt.allowed_depth).any():
                break
            mujoco.mj_comPos(m, d)  # the Jacobians need cdof
            J = np.concatenate([self._point_jac(body, d.xpos[body] + d.xmat[body].reshape(3, 3) @ off,
                                                self._jp).copy() for body, off in self.points])
            H = J.T @ J + opt.regularisation * np.eye(nd)
            f = H @ (q[7:] - q0[7:])  # of ½‖J (q + x − q0)‖² + ½λ‖q + x − q0‖²
            A = np.empty((len(contacts), nd))
            b1, b2 = m.geom_bodyid[contacts.geom1], m.geom_bodyid[contacts.geom2]
            for i in range(len(contacts)):
                j1 = self._point_jac(int(b1[i]), contacts.pos[i], self._jp)  # zero for the world (floor)
                j2 = self._point_jac(int(b2[i]), contacts.pos[i], self._jp2)
                A[i] = contacts.normal[i] @ (j2 - j1)
            # deeper than allowed: limbs out to the gap, at most max_push per step (so one step within the trust
            # region can do it), on the floor up to the surface; the others (touching, near): no closer than the gap,
            # or than now if closer already
            depth = contacts.depth
            floor = (b1 == 0) | (b2 == 0)
            gap = np.where(floor, 0.0, opt.separation)
            lo = np.where(depth > opt.allowed_depth, np.minimum(depth + gap, opt.max_push),
                          np.minimum(0.0, depth + gap))
            qj = q[7:]
            step = opt.max_step
            bu = np.minimum(self.upper - qj, step)
            bl = np.maximum(self.lower - qj, -step)
            if hold is not None:
                bu, bl = np.where(hold, 0.0, bu), np.where(hold, 0.0, bl)
            x = self._step(H, f, A, lo, bl, bu)
            if x is None:
                break
            q[7:] = np.clip(qj + x, self.lower, self.upper)
        return q


class CausalClearance:
    """The clearance stage frame by frame, for a stream: each frame is corrected as it comes, from itself and what
    the previous frames left, with no look-ahead (so no smoothing over time). The root lift rises at once to the
    frame's need (step 1) and falls by at most :attr:`lift_decay` m/s; a frame that still has limbs or a leg deeper
    than ``fix_depth`` gets the QP of step 2, started from the previous frame's correction; what is left of the floor
    is lifted at once (step 3).

    Args:
        emb: the robot.
        fps: the frame rate of the frames given to :meth:`step`.
        options: :class:`ClearanceOptions` (its smoothing and stride fields do not apply).
    """

    lift_decay: float = 0.1

    def __init__(self, emb: Embodiment, fps: float, options: ClearanceOptions | None = None) -> None:
        self.options = opt = options or ClearanceOptions()
        opt.check()
        self.checker = collision_checker(emb)
        self.qp = _SeparationQP(emb, self.checker, opt)
        self.legs = _leg_columns(emb, self.checker)
        self.dt = 1.0 / fps
        self.lift = 0.0
        self.delta = np.zeros(len(emb.joint_names))

    def step(self, qpos: np.ndarray) -> np.ndarray:
        """One frame's qpos [7 + d] → its corrected qpos."""
        opt, q = self.options, np.array(qpos, np.float64)
        depth, selfpen, _ = self.checker.check(q, name_pairs=False)
        need = float(_root_need(depth, self.legs, opt.allowed_depth)[0])
        self.lift = max(need, self.lift - self.lift_decay * self.dt)
        q[2] += self.lift
        ground = float(np.maximum(depth[0] - self.lift, 0.0).max(initial=0.0))
        if selfpen[0] > opt.fix_depth or ground > opt.fix_depth:
            start = q.copy()
            start[7:] = np.clip(q[7:] + self.delta, self.qp.lower, self.qp.upper)
            solved = self.qp.solve(q, start)
            self.delta = solved[7:] - q[7:]
            q = solved
            ground = float(self.checker.depths(q)[0][0])
        else:
            self.delta[:] = 0.0
        rest = max(ground - opt.allowed_depth, 0.0)
        q[2] += rest
        self.lift += rest
        return q


def _geom_tree(checker: CollisionChecker) -> kernels.Tree:
    """The compiled FK tree of the checker's geoms: per geom its origin and the tips of its three unit axes (4
    points per geom, in the node frames), built once per checker."""
    tree = getattr(checker, "_clearance_tree", None)
    if tree is None:
        nodes, rot, off = checker.geom_frames()
        pts = np.concatenate([off[:, None], off[:, None] + rot.transpose(0, 2, 1)], axis=1)  # [G, 4, 3]
        tree = kernels.Tree.of(checker.fk).with_points(np.repeat(nodes, 4), pts.reshape(-1, 3),
                                                       np.zeros((4 * len(nodes), checker.fk.dof), bool))
        checker._clearance_tree = tree
    return tree


def _poses(checker: CollisionChecker, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The geoms' world positions [T, G, 3] (m) and rotations [T, G, 3, 3] at ``qpos`` [T, 7 + d], float64, by the
    compiled FK (:mod:`br_sdk.solve.kernels`) — the checker's own batched FK is torch's, whose per-call cost is
    dispatch; None below :data:`~br_sdk.robots.collisions.FK_BATCH_FROM` frames (the checker's MuJoCo path)."""
    if len(qpos) < FK_BATCH_FROM:
        return None
    x = kernels.keypoints(checker.fk, qpos[:, :3], wxyz_to_matrix(qpos[:, 3:7]), qpos[:, 7:],
                          tree=_geom_tree(checker)).reshape(len(qpos), -1, 4, 3)
    pos = x[:, :, 0]
    return np.ascontiguousarray(pos), np.ascontiguousarray((x[:, :, 1:] - pos[:, :, None]).transpose(0, 1, 3, 2))


def _envelope(need: np.ndarray, sigma: float) -> np.ndarray:
    """A smooth lift ≥ ``need`` [T]: a running maximum over ±2σ frames, Gaussian-smoothed (σ frames), never below
    the need itself."""
    if not need.any() or sigma <= 0 or len(need) < 2:
        return need
    w = max(1, round(2 * sigma))
    return np.maximum(smooth(maximum_filter1d(need, size=2 * w + 1, mode="nearest"), sigma), need)


def _root_need(depth: np.ndarray, legs: list[np.ndarray], allowed: float) -> np.ndarray:
    """[T] root lift (m) of step 1 from the per-geom ground depths [T, G]: the depth both legs share (the shallower
    leg's deepest geom) or any other limb has, beyond ``allowed``."""
    per_leg = [depth[:, cols].max(1, initial=0.0) for cols in legs]
    rest = np.ones(depth.shape[1], bool)
    for cols in legs:
        rest[cols] = False
    return np.maximum(np.maximum(np.minimum(*per_leg), depth[:, rest].max(1, initial=0.0)) - allowed, 0.0)


def _check(checker: CollisionChecker, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`CollisionChecker.check`'s per-geom ground depths [T, G] and self-interpenetration [T] (m) of qpos
    [T, 7 + d], in :func:`br_sdk.core.timeseries.blocks` of frames (the geoms' poses by :func:`_poses`): the check's
    geom poses and pair distances are [block, G or pairs, ...] arrays, where a long motion's [T, ...] ones would be
    gigabytes."""
    parts = [checker.check(qpos[s], _poses(checker, qpos[s]), name_pairs=False)[:2] for s in blocks(len(qpos))]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def _leg_columns(emb: Embodiment, checker: CollisionChecker) -> list[np.ndarray]:
    """Columns of :meth:`CollisionChecker.check`'s ground depths of the left and the right leg (geoms on the bodies
    below each hip keypoint's link)."""
    m = checker.model
    out = []
    for side in ("left", "right"):
        top = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, emb.spec.keypoints[f"{side}_hip"].link)
        below = np.zeros(m.nbody, bool)
        for b in range(m.nbody):  # parents come before children in MuJoCo's body order
            below[b] = b == top or (b > 0 and below[m.body_parentid[b]])
        out.append(np.flatnonzero(below[m.geom_bodyid[checker.geoms]]))
    return out


def clear(robot_motion: RobotMotion, emb: Embodiment, options: ClearanceOptions | None = None, *,
          hold: np.ndarray | None = None) -> RobotMotion:
    """The motion with its limbs apart and above the floor (module docstring); frames that need nothing are left
    exactly as they are.

    Args:
        robot_motion: a motion of ``emb`` (any length, any rate).
        emb: its embodiment.
        options: :class:`ClearanceOptions`.
        hold: bool [T, d], joints the QP leaves where they are on each frame (the planted stage's support legs:
            :func:`br_sdk.retargeting.planted.held_joints`); None = none.

    Returns:
        A new :class:`RobotMotion` with ``extras["clearance_lift"]`` [T] (m) and ``extras["clearance_fixed"]`` [T]
        (bool).
    """
    opt = options or ClearanceOptions()
    opt.check()
    check_robot(robot_motion, emb)
    checker = collision_checker(emb)
    qpos = robot_motion.qpos().astype(np.float64)
    T = len(qpos)
    if hold is not None:
        hold = np.asarray(hold, bool)
        if hold.shape != (T, qpos.shape[1] - 7):
            raise BrSdkError(f"hold must be [T, d] = [{T}, {qpos.shape[1] - 7}], got {list(hold.shape)}",
                             field="hold")
    sigma = opt.lift_smoothing_s * robot_motion.fps
    # the root comes up by what both legs (or any other limb) need; a single leg's extra depth is the QP's
    depth, selfpen = _check(checker, qpos)
    lift = _envelope(_root_need(depth, _leg_columns(emb, checker), opt.allowed_depth), sigma)
    qpos[:, 2] += lift
    ground = np.maximum(depth - lift[:, None], 0.0).max(1, initial=0.0)  # a lift moves every geom up by itself
    fixed = np.zeros(T, bool)
    bad = (selfpen > opt.fix_depth) | (ground > opt.fix_depth)
    qp = _SeparationQP(emb, checker, opt) if bad.any() else None
    for _ in range(opt.rounds):
        if not bad.any():
            break
        delta = np.zeros((T, qpos.shape[1] - 7))
        for a, b in runs(bad):  # solve every stride-th frame of a run (and its last), interpolate between
            at = np.unique(np.r_[a:b:opt.stride, b - 1])
            solved = np.zeros((len(at), delta.shape[1]))
            for n, t in enumerate(at):  # each frame starts from the previous anchor's correction
                start = None if n == 0 else np.r_[qpos[t, :7], np.clip(qpos[t, 7:] + solved[n - 1], qp.lower,
                                                                      qp.upper)]
                solved[n] = qp.solve(qpos[t], start, None if hold is None else hold[t])[7:] - qpos[t, 7:]
            span = np.arange(a, b)
            delta[a:b] = np.stack([np.interp(span, at, solved[:, j]) for j in range(delta.shape[1])], axis=1)
        delta = smooth(delta, opt.smoothing_s * robot_motion.fps)
        if hold is not None:
            delta[hold] = 0.0  # interpolation and smoothing leak into held frames
        touched = np.flatnonzero(np.abs(delta).max(1) > 0)
        qpos[touched, 7:] = np.clip(qpos[touched, 7:] + delta[touched], qp.lower, qp.upper)
        fixed[touched] = True
        depth_t, selfpen[touched] = _check(checker, qpos[touched])
        ground[touched] = depth_t.max(1, initial=0.0)
        bad = (selfpen > opt.fix_depth) | (ground > opt.fix_depth)
    for t in np.flatnonzero(bad):  # what the smoothed rounds left: solved frame by frame
        qpos[t] = qp.solve(qpos[t], hold=None if hold is None else hold[t])
        fixed[t] = True
        ground[t] = checker.depths(qpos[t:t + 1])[0][0]
    rest_lift = _envelope(np.maximum(ground - opt.allowed_depth, 0.0), sigma)  # whatever is left: the root
    qpos[:, 2] += rest_lift
    lift = lift + rest_lift
    extras = dict(robot_motion.extras) | {"clearance_lift": lift.astype(np.float32), "clearance_fixed": fixed}
    return replace(robot_motion, root_pos=qpos[:, :3].astype(np.float32),
                   dof_pos=qpos[:, 7:].astype(np.float32), extras=extras)
