"""Contact-aware refinement (paper §3.3, eq. 9): the feet of a robot motion touch the ground where the human's do,
and support feet do not slide.

Given a robot motion and the human motion it came from (same frames and rate):

1. Contacts c [T, 2] (left, right): the human's (``motion.contacts``), else detected on the robot targets
   (:func:`br_sdk.human.contacts.detect_contacts` on :func:`br_sdk.retargeting.ik.ik_targets`) — the contacts
   :func:`br_sdk.evaluate` scores Viol and FS on.
2. Root height: on a frame with a contact, the root moves vertically so that the lowest sole point of its lowest
   contact foot is on the ground (z = 0): no floating, no penetration. Between contact frames the correction is
   interpolated linearly (held before the first and after the last), then smoothed over time.
3. Support s: the support schedule (:func:`br_sdk.human.contacts.support_schedule` on the targets: in contact and
   the target foot's horizontal speed ≤ τ_v, :attr:`RefineOptions.support_speed`, debounced; the one the planted-feet
   stage and the metrics use) where the robot's foot keypoint is also that slow (a foot the method swings fast is
   not dragged to an anchor): each run of support frames of a foot gets one anchor, the median horizontal position
   over the run of its ankle and foot keypoints.
4. Root horizontal correction: the mean over support feet of (anchor − foot keypoint), interpolated between
   support frames and smoothed like the height. With :attr:`RefineOptions.balance`, also the offset that keeps the
   zero-moment point over the feet in contact (:mod:`br_sdk.retargeting.balance`: what the feasibility residual
   measures, moved into the support polygon); with :attr:`RefineOptions.level_feet`, the support feet are then
   turned level and the root re-grounded (:func:`_level`).
5. Lower-body IK: on support frames, batched Gauss-Newton steps (:func:`br_sdk.solve.kernels.gauss_newton`, the IK
   oracle's weights) over the leg joints only (the DoF that move an ankle or foot keypoint and not the torso),
   towards the anchored ankle and foot keypoints of the support feet and the current position of every other
   keypoint. The residual Δq_t = q^IK_t − q̂_t (zero off support) is smoothed over time (Filt of eq. 9) and added
   back: q_t = q̂_t + Filt(Δq)_t, clamped to the limits.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from br_sdk.core.errors import MotionError
from br_sdk.core.keypoints import ANKLE_KEYPOINTS, FEET, FOOT_KEYPOINTS, KEYPOINT_INDEX, SIDES
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.core.timeseries import fill_nan, smooth
from br_sdk.human.contacts import detect_contacts, point_speed, runs, support_schedule
from br_sdk.retargeting.balance import BalanceOptions, balance_offsets
from br_sdk.retargeting.ik import ik_targets
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_match, foot_heights
from br_sdk.solve import kernels
from br_sdk.solve.weights import Weights


@dataclass(frozen=True)
class RefineOptions:
    """Settings of :func:`refine` (units: m/s, s).

    Attributes:
        support_speed: τ_v, the horizontal foot speed (m/s) below which a contact foot supports the body.
        smoothing_s: σ (s) of the Gaussian over time applied to the root corrections and to the IK residual.
        ik_iters: Gauss-Newton steps of the lower-body IK per support frame.
        balance: also shift the root so the zero-moment point stays over the feet in contact
            (:mod:`br_sdk.retargeting.balance`; None = off), before the leg IK anchors the support feet.
        level_feet: support feet level on the floor (step 4c; off by default): each support foot's sole link turned
            to its nominal, level orientation (its heading kept) by a pose IK over that leg's joints, then the root
            lowered or raised so the lowest sole point of the support feet is on the floor again. The targets give a
            foot the human's ankle→toe slope: 6-20° of tilt on a squat without it, 2-12° with it (docs/execution.md).
        level_iters: Gauss-Newton steps of that IK per foot and frame.
    """

    support_speed: float = 0.2
    smoothing_s: float = 1 / 30
    ik_iters: int = 3
    balance: BalanceOptions | None = None
    level_feet: bool = False
    level_iters: int = 5


def refine(robot_motion: RobotMotion, motion: HumanMotion, emb: Embodiment,
           options: RefineOptions | None = None, *, targets: str = "conformed") -> RobotMotion:
    """Contact-aware refinement of ``robot_motion`` (the module docstring's steps); ``targets``: the convention of
    the targets contacts are detected on when ``motion.contacts`` is None (:func:`br_sdk.retargeting.ik.ik_targets`).

    Returns:
        RobotMotion with ``extras["contacts"]`` and ``extras["support"]`` (bool [T, 2], left/right) beside any
        extras it had.
    """

    opt = options or RefineOptions()
    check_match(robot_motion, motion, emb)
    if opt.support_speed <= 0 or opt.smoothing_s < 0 or opt.ik_iters < 1:
        raise MotionError(f"refine options out of range: {opt}", field="refine",
                          fix="support_speed > 0, smoothing_s ≥ 0, ik_iters ≥ 1")
    fps = robot_motion.fps
    y = ik_targets(motion, emb, targets=targets)
    contacts = motion.contacts
    if contacts is None:
        contacts = detect_contacts(y, fps)
    contacts = np.asarray(contacts, bool)
    pos = np.asarray(robot_motion.root_pos, np.float64).copy()
    quat = np.asarray(robot_motion.root_quat, np.float32)
    q = np.asarray(robot_motion.dof_pos, np.float32)
    sigma = opt.smoothing_s * fps

    # 2. root height: the lowest contact foot's lowest sole point on the ground
    h = foot_heights(robot_motion, emb)  # [T, 2]
    on = contacts.any(1)
    if on.any():
        low = np.where(contacts, h, np.inf).min(1)
        pos[:, 2] += smooth(fill_nan(np.where(on, -low, np.nan)), sigma)
    # 3. support feet and the anchors of their ankle and foot keypoints
    kp = emb.keypoints(pos, quat, q).astype(np.float64)
    support, anchors = _support_anchors(kp, motion, y, fps, opt.support_speed)
    any_support = support.any(1)
    if any_support.any():  # 4. root horizontal correction
        pos[:, :2] += _root_shift(kp, support, anchors, sigma)
    report = None
    if opt.balance is not None and contacts.any():
        # 4b. the root over the feet: ZMP back into the support polygon (br_sdk.retargeting.balance)
        soles = emb.soles(pos, quat, q).astype(np.float64)
        nl, nr = emb.sole_counts
        qpos = np.concatenate([pos, quat, q], axis=1).astype(np.float64)
        delta, report = balance_offsets(qpos, soles, np.r_[np.zeros(nl, int), np.ones(nr, int)], contacts, fps,
                                        emb, opt.balance)
        pos[:, :2] += delta
    if opt.level_feet and any_support.any():  # 4c
        q = _level_support_feet(pos, quat, q, support, emb, opt, sigma)
    if any_support.any():  # 5
        q = _anchor_support_feet(pos, quat, q, support, anchors, emb, opt, sigma)
    extras = dict(robot_motion.extras) | {"contacts": contacts, "support": support}
    if report is not None:
        extras["balance_zmp_outside_frames"] = np.array(report["zmp_outside_frames"])
    return RobotMotion(pos.astype(np.float32), quat, q, fps, robot_motion.joint_names, robot_motion.robot,
                       robot_motion.spec_sha256, extras=extras)


def _support_anchors(kp: np.ndarray, motion: HumanMotion, y: np.ndarray, fps: float, support_speed: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Step 3: the support feet (bool [T, 2], left/right: the human's support schedule on the targets ``y``, and the
    robot's foot keypoint moving slower than ``support_speed`` m/s horizontally in the keypoints ``kp`` [T, K, 3]
    at ``fps`` Hz) and, per support run, the anchors of the ankle and foot keypoints: their median xy over the run
    [T, foot, (ankle, foot), xy] (m; NaN off support)."""
    n = len(kp)
    speed = point_speed(kp[:, list(FEET)] * np.array([1.0, 1.0, 0.0]), fps)  # [T, 2] horizontal
    support = support_schedule(motion, y, support_speed=support_speed) & (speed <= support_speed)
    anchors = np.full((n, 2, 2, 2), np.nan)  # [T, foot, (ankle, foot), xy]
    for f, side in enumerate(SIDES):
        pts = [ANKLE_KEYPOINTS[side], FOOT_KEYPOINTS[side]]
        for a, b in runs(support[:, f]):
            anchors[a:b, f] = np.median(kp[a:b, pts, :2], axis=0)
    return support, anchors


def _root_shift(kp: np.ndarray, support: np.ndarray, anchors: np.ndarray, sigma: float) -> np.ndarray:
    """Step 4: the root's horizontal correction [T, 2] (m), the mean over support feet of anchor − foot keypoint
    (keypoints ``kp`` [T, K, 3], ``support`` [T, 2], ``anchors`` of :func:`_support_anchors`), gaps filled and
    smoothed over time (``sigma`` frames)."""
    foot_xy = kp[:, list(FEET), :2]
    diff = np.where(support[..., None], anchors[:, :, 1] - foot_xy, 0.0).sum(1)
    count = support.sum(1)[:, None]
    xy = np.where(count > 0, diff / np.maximum(count, 1), np.nan)
    return np.stack([smooth(fill_nan(xy[:, i]), sigma) for i in range(2)], 1)


def _level_support_feet(pos: np.ndarray, quat: np.ndarray, q: np.ndarray, support: np.ndarray, emb: Embodiment,
                        opt: RefineOptions, sigma: float) -> np.ndarray:
    """Step 4c: the support feet (``support`` [T, 2]) turned level (their heading kept) by the legs' joints, the
    residual smoothed (``sigma`` frames) and clamped to the limits; then ``pos`` [T, 3] (m) is raised or lowered in
    place so the lowest support sole point is on the floor. Returns the joints [T, D] (float32, rad)."""
    frames = np.flatnonzero(support.any(1))
    lo, hi = (b.numpy() for b in emb.clamp_bounds())
    dl = np.zeros(q.shape)
    dl[frames] = _level(pos[frames], quat[frames], q[frames], support[frames], emb, opt.level_iters) - q[frames]
    q = np.clip(q + smooth(dl, sigma), lo, hi).astype(np.float32)
    soles = emb.soles(pos, quat, q)[..., 2].astype(np.float64)
    nl, _ = emb.sole_counts
    low = np.where(support, np.stack([soles[:, :nl].min(1), soles[:, nl:].min(1)], 1), np.inf).min(1)
    pos[:, 2] += smooth(fill_nan(np.where(support.any(1), -low, np.nan)), sigma)
    return q


def _anchor_support_feet(pos: np.ndarray, quat: np.ndarray, q: np.ndarray, support: np.ndarray,
                         anchors: np.ndarray, emb: Embodiment, opt: RefineOptions, sigma: float) -> np.ndarray:
    """Step 5: lower-body IK moving the support feet's ankle and foot keypoints to their ``anchors`` (xy, m; every
    other keypoint where it now is), the residual smoothed (``sigma`` frames) and clamped to the limits. Returns the
    joints [T, D] (float32, rad)."""
    frames = np.flatnonzero(support.any(1))
    lo, hi = (b.numpy() for b in emb.clamp_bounds())
    targets = emb.keypoints(pos, quat, q).astype(np.float64)
    for f, side in enumerate(SIDES):
        on_f = support[:, f]
        for j, k in enumerate((ANKLE_KEYPOINTS[side], FOOT_KEYPOINTS[side])):
            targets[on_f, k, :2] = anchors[on_f, f, j]
    dq = np.zeros(q.shape)
    dq[frames] = _leg_ik(pos[frames], quat[frames], q[frames], targets[frames], emb, opt.ik_iters) - q[frames]
    return np.clip(q + smooth(dq, sigma), lo, hi).astype(np.float32)


def _leg_ik(pos: np.ndarray, quat: np.ndarray, q: np.ndarray, targets: np.ndarray, emb: Embodiment,
            iters: int) -> np.ndarray:
    """Joint angles [B, d] after Gauss-Newton steps over the leg DoF only (root and other joints fixed)."""
    from scipy.spatial.transform import Rotation


    fk = emb.fk
    feet = [k for s in SIDES for k in (ANKLE_KEYPOINTS[s], FOOT_KEYPOINTS[s])]
    legs = (fk.dof_moving(feet) & ~fk.dof_moving([KEYPOINT_INDEX["torso"]])).numpy()
    free = np.r_[np.zeros(6, bool), legs]
    rot = Rotation.from_quat(np.asarray(quat, np.float64)[:, [1, 2, 3, 0]]).as_matrix()  # scipy is xyzw
    return kernels.gauss_newton(fk, pos, rot, q, targets, iters, Weights.of(emb), free)[2]


def _level(pos: np.ndarray, quat: np.ndarray, q: np.ndarray, support: np.ndarray, emb: Embodiment,
           iters: int) -> np.ndarray:
    """Joint angles [B, d] with each support foot's sole link in its nominal (level) orientation turned to the foot's
    current heading, its origin's horizontal position kept and its height free: per frame and foot, damped
    Gauss-Newton steps of a 5-D pose IK (x, y, rotation) over that leg's joints (the DoF that move its ankle or foot
    keypoint and not the torso; Jacobians from MuJoCo's ``mj_jacBody``), limits clamped."""
    m = emb.model
    d = mujoco.MjData(m)
    fk = emb.fk
    torso = fk.dof_moving([KEYPOINT_INDEX["torso"]])
    nl, _ = emb.sole_counts
    sole_links = [link for link, _ in emb.sole_points()]
    lo, hi = (b.numpy().astype(np.float64) for b in emb.clamp_bounds())
    d.qpos[:] = emb.nominal_qpos()
    mujoco.mj_kinematics(m, d)
    sides = []
    for f, side in enumerate(SIDES):
        dofs = np.flatnonzero((fk.dof_moving([ANKLE_KEYPOINTS[side], FOOT_KEYPOINTS[side]]) & ~torso).numpy())
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, sole_links[0 if f == 0 else nl])
        sides.append((f, dofs, body, d.xmat[body].reshape(3, 3).copy()))
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    out = np.array(q, np.float64)
    for t in range(len(out)):
        d.qpos[:] = np.concatenate([pos[t], quat[t], out[t]])
        mujoco.mj_kinematics(m, d)
        for f, dofs, body, level in sides:
            if not support[t, f]:
                continue
            turn = d.xmat[body].reshape(3, 3) @ level.T  # from the nominal orientation: keep its heading only
            yaw = np.arctan2(turn[1, 0], turn[0, 0])
            c, s_ = np.cos(yaw), np.sin(yaw)
            target = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]) @ level
            xy = d.xpos[body][:2].copy()
            for _ in range(iters):
                R = d.xmat[body].reshape(3, 3)
                err = np.concatenate([xy - d.xpos[body][:2], Rotation.from_matrix(target @ R.T).as_rotvec()])
                if np.abs(err).max() < 1e-5:
                    break
                mujoco.mj_comPos(m, d)
                mujoco.mj_jacBody(m, d, jp, jr, body)
                J = np.vstack([jp[:2, 6:][:, dofs], jr[:, 6:][:, dofs]])
                step = np.linalg.solve(J.T @ J + 1e-4 * np.eye(len(dofs)), J.T @ err)
                out[t, dofs] = np.clip(out[t, dofs] + step, lo[dofs], hi[dofs])
                d.qpos[7:] = out[t]
                mujoco.mj_kinematics(m, d)
    return out
