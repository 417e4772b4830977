"""Planted feet: during support, each support sole lies flat on the floor where it landed.

A kinematic retarget gives a robot's foot the human's ankle→toe slope, so a robot that executes it stands on an
edge of its sole. This stage runs after the method (IK or the decoder, and refinement when asked) and before the
clearance stage, on the frames of the support schedule (:func:`br_sdk.human.contacts.support_schedule`: the foot in
contact and not sliding, debounced), for each foot:

1. **The sole.** The plane through the spec's ``feet.<side>.contact_points`` (link frame): centre m (their mean),
   normal n (least-squares, pointing up at the nominal pose) and forward axis u (the points' long axis, heel → toe).
   Its pose on a frame is the link's, read off the world contact points (:func:`sole_poses`).
2. **The target.** Per support phase, the sole's heading (yaw of u) and the horizontal position of the foot's ankle
   keypoint are held at their values over the phase (circular mean, median); the sole is flat (n vertical, turned
   about the ankle) and its lowest contact point on the floor (z = 0). The target positions of the contact points
   follow.
3. **The root.** The root moves with the support feet's ankles: on support frames by the mean over the support feet
   of (the ankle where the planted sole puts it − where it is), interpolated between support frames and smoothed over
   time (:attr:`PlantOptions.root_smoothing_s`), so a support leg keeps its shape and the body, not the knee, takes
   up the foot's new height and place (a root translation costs no MAMPJPE). After the leg solve, what a leg cannot
   reach (a straight knee, a joint at its limit) lowers or raises the root further, as a smooth envelope over time,
   or moves it sideways, and the legs are solved again (:attr:`PlantOptions.rounds`); a foot still not flat after
   that gives up its heading, then its place, never its flatness (:data:`RELAX_PASSES`: the sole's centre and
   normal alone).
4. **The legs.** Only the frames that need it are solved: a foot whose contact points are all within
   :data:`REACH` of their targets (and, on support, whose sole is within :data:`FLAT_DEG` of level) keeps its
   angles. The others get batched damped Gauss-Newton steps (:func:`br_sdk.solve.kernels.gauss_newton` on the sole
   contact points, :meth:`br_sdk.solve.kernels.Tree.with_points`) on that leg's chain alone
   (:meth:`~br_sdk.solve.kernels.Tree.chain`: the joints between the root and the sole link; the unknowns are those
   of them that do not move the torso), root and every other joint fixed, limits clamped, every frame of a foot in
   one batch, each frame stopping at convergence (:data:`STEP_TOL`). A frame that ends farther than :data:`REACH`
   from its targets is solved again from the leg's nominal angles (a straight knee is a singular start) and keeps
   whichever ends closer. Rounds after the first start from the previous round's angles, so a frame the root's
   correction did not move is not solved again.
5. **Swing and blend.** A swing foot moves with the root (lifted where that would put a contact point under the
   floor); within :attr:`PlantOptions.blend_s` of a support phase its target blends from the planted pose into that
   (a raised cosine; a swing shorter than two blends goes from one planted pose to the next), so touch-down and
   toe-off roll into and out of the flat sole without a jump. The leg solve runs on the frames that need it: support,
   blend and lifted frames.

A support frame the method already planted (:func:`already_planted`: flat within ``keep_tilt_deg``, on the floor
within ``keep_height_m``, within ``keep_drift_m`` of where the phase's planted frames stand, in a phase planted on
every frame but its first and last ``blend_s``) keeps the method's pose: its targets are its own contact points, it
asks the root for no move, and its leg is solved only where another foot moves the root. The phase's other frames
(a touch-down the resampling to the motion's rate rounded off) are planted where its kept frames stand. A decoder
that plants its own feet (:func:`plant_keyframes`) leaves this stage little to do.

The output's ``extras`` hold ``support`` [T, 2] (bool, the schedule), ``plant_kept`` [T, 2] (bool, the support frames
kept as the method planted them) and ``plant_root_dz`` [T] (m, the root's vertical correction).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import mujoco
import numpy as np
from scipy.ndimage import maximum_filter1d

from br_sdk.core.errors import MotionError, check_nonnegative, check_positive
from br_sdk.core.keypoints import KEYPOINT_INDEX, SIDES
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.core.rotations import wxyz_to_matrix
from br_sdk.core.timeseries import blocks, fill_nan, smooth
from br_sdk.human.alignment import kabsch
from br_sdk.human.contacts import MIN_PHASE_S, SUPPORT_SPEED, runs, support_schedule
from br_sdk.retargeting.ik import ik_targets
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_match
from br_sdk.solve import kernels
from br_sdk.solve.weights import Weights

RELAX_PASSES = 3
"""Leg solves, after the root's rounds, for a support foot the leg cannot put flat with its held heading (a joint at
its limit, a leg without an ankle roll): the sole's centre and normal only (heading free), first at its held place,
then where the leg got to: flat and on the floor first, in place second."""
AXIS = 0.1
"""Length (m) of the sole-normal segment those solves match."""
REACH = 2e-4
"""m: a foot whose every solved point is this close to its target needs no solve, and a leg solve that ends farther
than this from its target is solved again from the leg's nominal angles."""
FLAT_DEG = 0.5
"""deg: a support sole tilted less than this is flat (no solve; no relaxed solve after the rounds)."""
STEP_TOL = 1e-5
"""rad: a frame's leg solve stops once its largest joint step is below this (:func:`br_sdk.solve.kernels.gauss_newton`'s
``tol``)."""


@dataclass(frozen=True)
class PlantOptions:
    """Settings of :func:`plant_feet` (units: m/s, s).

    Attributes:
        support_speed: τ_v of the support schedule (:func:`br_sdk.human.contacts.support_schedule`).
        min_phase_s: shortest support or swing phase of the schedule.
        blend_s: duration of the fade of a leg's correction outside support (touch-down and toe-off roll).
        root_smoothing_s: σ (s) of the Gaussian over time of the root's vertical correction.
        iters: Gauss-Newton steps of the leg solve per round (at most: a frame stops at convergence).
        rounds: leg solves; between two, the root height takes up what the legs could not reach.
        keep_tilt_deg, keep_drift_m, keep_height_m: a support frame the method already planted keeps the method's
            pose (:func:`already_planted`): its sole tilted at most ``keep_tilt_deg`` from level, its lowest
            contact point within ``keep_height_m`` of the floor (the clearance stage's allowed depth: a sole kept
            deeper would make it lift the root), and its centre within ``keep_drift_m`` (horizontally) of where the
            phase's flat, grounded frames stand, in a phase that is so on every frame but its first and last
            ``blend_s``. 0 = every frame is planted anew.
    """

    support_speed: float = SUPPORT_SPEED
    min_phase_s: float = MIN_PHASE_S
    blend_s: float = 0.1
    root_smoothing_s: float = 0.05
    iters: int = 10
    rounds: int = 3
    keep_tilt_deg: float = 1.0
    keep_drift_m: float = 0.002
    keep_height_m: float = 0.001

    def check(self) -> None:
        """Refuse out-of-range settings, naming the field."""
        check_positive(self, ("support_speed", "min_phase_s"), MotionError)
        check_nonnegative(self, ("blend_s", "root_smoothing_s", "keep_tilt_deg", "keep_drift_m", "keep_height_m"),
                          MotionError)
        if self.iters < 1 or self.rounds < 1:
            raise MotionError(f"iters and rounds must be ≥ 1, got {self.iters}, {self.rounds}", field="iters",
                              fix="e.g. iters=10, rounds=3")


@dataclass(frozen=True)
class Sole:
    """One foot's sole (link frame of its sole link) and the leg that moves it.

    Attributes:
        points: [P, 3] m, the spec's contact points.
        centre: [3] m, their mean (m).
        basis: [3, 3], columns (u forward, n × u, n up): the sole frame in the link frame.
        index: slice of this foot's points in :meth:`Embodiment.soles`.
        dofs: bool [d], the leg joints the stage moves for this foot (its own: none that moves the torso or the
            other leg).
        tree: the leg's chain (:meth:`br_sdk.solve.kernels.Tree.chain`: the joints between the root and the sole
            link) solving for this foot's contact points; its angles are ``q[:, chain]``.
        ankle: [3] m, the ankle keypoint in the sole frame (centre at m) at the nominal pose.
        axis_tree: the same chain solving for the sole's centre and a point :data:`AXIS` above it.
        chain: int [c], the DoF index of each of the chain's joints.
        weights: the chain solve's :class:`~br_sdk.solve.weights.Weights` (unit point weights, no posture term,
            the chain's nominal angles and bounds); ``weights.w`` is replaced per tree.
        free: bool [6 + c], the chain solve's unknowns (the root fixed; the chain's joints in ``dofs``).
        axes: [2, P], weights of the centred contact points that give the sole frame's first two axes (u and
            n × u: in the points' span), so that the same weights on world points give them in the world.
    """

    points: np.ndarray
    centre: np.ndarray
    basis: np.ndarray
    index: slice
    dofs: np.ndarray
    tree: kernels.Tree
    ankle: np.ndarray
    axis_tree: kernels.Tree
    chain: np.ndarray
    weights: Weights
    free: np.ndarray
    axes: np.ndarray


def soles(emb: Embodiment) -> tuple[Sole, Sole]:
    """The (left, right) :class:`Sole` of an embodiment (cached on it)."""
    cached = getattr(emb, "_planted_soles", None)
    if cached is not None:
        return cached
    q0 = emb.nominal_qpos()
    world0 = emb.soles(q0[:3], q0[3:7], q0[7:]).astype(np.float64)
    torso = emb.fk.dof_moving([KEYPOINT_INDEX["torso"]]).numpy()
    moving = [_moving(emb, side) for side in SIDES]
    both = moving[0] & moving[1]  # a joint above both legs (Booster T1's waist)
    nl, nr = emb.sole_counts
    out = [_sole(emb, side, slice(0, nl) if f == 0 else slice(nl, nl + nr), world0, moving[f], torso | both)
           for f, side in enumerate(SIDES)]
    emb._planted_soles = result = (out[0], out[1])
    return result


def _moving(emb: Embodiment, side: str) -> np.ndarray:
    """bool [d]: the DoF between the root and that foot's sole link."""
    m = emb.model
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, emb.spec.feet[side].link)
    chain = {body}
    b = body
    while b > 0:
        b = int(m.body_parentid[b])
        chain.add(b)
    return np.array([int(m.jnt_bodyid[j + 1]) in chain for j in range(emb.dof)])


def _sole(emb: Embodiment, side: str, idx: slice, world0: np.ndarray, moving: np.ndarray, fixed: np.ndarray
          ) -> Sole:
    """One foot's :class:`Sole`: ``idx`` its points in :meth:`Embodiment.soles`, ``world0`` [P, 3] m all contact
    points at the nominal pose, ``moving`` bool [d] its chain's DoF (:func:`_moving`), ``fixed`` bool [d] the DoF no
    leg solve moves: those that move the torso keypoint, and those above both legs (a waist between the root and the
    hips: solving it for one foot would move the other)."""
    fk = emb.fk
    pts = np.asarray(emb.spec.feet[side].contact_points, np.float64)
    centre = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - centre)
    u, n = vt[0], vt[2]
    r0, t0 = kabsch(pts, world0[idx])
    if (r0 @ n)[2] < 0:
        n = -n
    kp0 = emb.nominal_keypoints()
    fwd = kp0[KEYPOINT_INDEX[f"{side}_foot"]] - kp0[KEYPOINT_INDEX[f"{side}_ankle"]]
    if (r0 @ u)[:2] @ fwd[:2] < 0:
        u = -u
    u = u - (u @ n) * n
    u /= np.linalg.norm(u)
    basis = np.stack([u, np.cross(n, u), n], 1)
    nodes = fk._soles_nodes.numpy()[idx]
    offsets = fk._soles_offsets.numpy().astype(np.float64)[idx]
    full = kernels.Tree.of(fk)
    tree, dofs = full.with_points(nodes, offsets, np.tile(moving, (len(nodes), 1))).chain()
    # the sole's normal axis (its centre and a point AXIS above it, in the node frame of the contact points):
    # matching those two fixes position and flatness and leaves the heading free
    rn, tn = kabsch(pts, offsets)
    axis_off = np.stack([rn @ centre + tn, rn @ (centre + AXIS * n) + tn])
    axis_tree, _ = full.with_points(nodes[:2], axis_off, np.tile(moving, (2, 1))).chain()
    # the ankle in the sole frame: R_sole = r0 · basis, the sole centre at r0 · centre + t0
    ankle = basis.T @ (r0.T @ (kp0[KEYPOINT_INDEX[f"{side}_ankle"]] - t0) - centre)
    base = Weights.of(emb)
    weights = Weights(np.ones(len(nodes)), 0.0, base.q_nom[dofs], base.lo[dofs], base.hi[dofs], base.marquardt,
                      base.eps)
    leg = moving & ~fixed
    axes = np.linalg.lstsq((pts - centre).T, basis[:, :2], rcond=None)[0].T  # Σ_p axes[a, p] (x_p − m) = basis[:, a]
    return Sole(pts, centre, basis, idx, leg, tree, ankle, axis_tree, dofs, weights,
                np.r_[np.zeros(6, bool), leg[dofs]], axes)


def held_joints(robot_motion: RobotMotion, emb: Embodiment) -> np.ndarray:
    """bool [T, d]: each support foot's leg joints on its support frames (``extras["support"]`` of
    :func:`plant_feet`'s output): what a later stage must not move to keep the planted soles (the clearance stage's
    ``hold``). All False when the motion has no schedule."""
    support = robot_motion.extras.get("support")
    out = np.zeros((robot_motion.num_frames, emb.dof), bool)
    if support is None:
        return out
    for f, sole in enumerate(soles(emb)):
        out |= np.asarray(support, bool)[:, f, None] & sole.dofs[None]
    return out


def sole_poses(emb: Embodiment, world: np.ndarray, sole: Sole) -> tuple[np.ndarray, np.ndarray]:
    """Sole-frame poses from world contact points ``world`` [T, P, 3] (this foot's, m, as the FK places them: a
    rigid motion of the spec's points): (rotation [T, 3, 3] world from sole frame, centre [T, 3] m).

    The sole's axes are fixed combinations of its centred points (:attr:`Sole.axes`), so a rigid motion carries
    them: two weighted sums and a cross product per frame (orthonormalised against rounding), the rotation a
    least-squares fit (Kabsch) would give, without its SVD per frame."""
    centre = world.mean(1)
    d = world - centre[:, None]
    u = np.einsum("p,tpi->ti", sole.axes[0], d)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.einsum("p,tpi->ti", sole.axes[1], d)
    v -= (v * u).sum(1, keepdims=True) * u
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return np.stack([u, v, np.cross(u, v)], 2), centre


@dataclass
class _Round:
    """One round's leg solves (:func:`_solve_legs`): q [T, d] the angles, err [T, 2] (m) the vertical and side
    [T, 2, 2] (m) the horizontal residual of each support sole's contact points (their mean; NaN / 0 off support)."""

    q: np.ndarray
    err: np.ndarray
    side: np.ndarray


def schedule(motion: HumanMotion, emb: Embodiment, options: PlantOptions | None = None,
             targets: str = "conformed") -> np.ndarray:
    """bool [T, 2] (left, right): the support schedule the stage plants on, of the human motion's robot targets
    (:func:`br_sdk.human.contacts.support_schedule` with the options' ``support_speed`` and ``min_phase_s``)."""
    opt = options or PlantOptions()
    return support_schedule(motion, ik_targets(motion, emb, targets=targets), support_speed=opt.support_speed,
                            min_phase_s=opt.min_phase_s)


def plant_feet(robot_motion: RobotMotion, motion: HumanMotion, emb: Embodiment, options: PlantOptions | None = None,
               *, targets: str = "conformed", support: np.ndarray | None = None) -> RobotMotion:
    """Support soles flat on the floor, held where they landed (the module docstring's steps).

    Args:
        robot_motion: the robot motion [T] to correct.
        motion: the human motion it came from (same frames and rate): its support schedule.
        emb: the robot.
        options: :class:`PlantOptions` (None = the defaults).
        targets: the target convention the schedule is measured on (:func:`br_sdk.retargeting.ik.ik_targets`).
        support: bool [T, 2] a schedule to use instead (left, right).

    Returns:
        RobotMotion [T] with ``extras["support"]``, ``extras["plant_kept"]`` and ``extras["plant_root_dz"]`` beside
        any extras it had.
    """
    opt = options or PlantOptions()
    opt.check()
    check_match(robot_motion, motion, emb)
    n, fps = robot_motion.num_frames, robot_motion.fps
    support = np.asarray(schedule(motion, emb, opt, targets) if support is None else support, bool)
    if support.shape != (n, 2):
        raise MotionError(f"support must be [T, 2] = [{n}, 2], got {list(support.shape)}", field="support")
    extras = dict(robot_motion.extras) | {"support": support}
    if not support.any():
        return RobotMotion(robot_motion.root_pos, robot_motion.root_quat, robot_motion.dof_pos, fps,
                           robot_motion.joint_names, robot_motion.robot, robot_motion.spec_sha256,
                           extras=extras | {"plant_root_dz": np.zeros(n, np.float32),
                                            "plant_kept": np.zeros((n, 2), bool)})
    pos = np.asarray(robot_motion.root_pos, np.float64).copy()
    rot = wxyz_to_matrix(np.asarray(robot_motion.root_quat, np.float64))
    q0 = np.asarray(robot_motion.dof_pos, np.float64)
    sides = soles(emb)
    sigma = opt.root_smoothing_s * fps
    world = np.empty((n, sum(emb.sole_counts), 3))
    for sole in sides:
        world[:, sole.index] = _points(emb, sole, pos, rot, q0)
    # 2. the planted targets of each foot's contact points, per support phase (a frame already planted: its own)
    ramp = max(1, round(opt.blend_s * fps))
    kept = already_planted(emb, world, support, opt, edge=ramp)
    ankles = _fk(emb, pos, rot, q0)[:, [KEYPOINT_INDEX[f"{side}_ankle"] for side in SIDES]]
    planted, shift = _planted_targets(emb, sides, world, ankles, support, kept)
    planted[kept.repeat(emb.sole_counts, axis=1)] = world[kept.repeat(emb.sole_counts, axis=1)]
    # 3. the root follows the support feet's ankles: the support legs keep their shape, the body moves
    move = _smooth_mean(shift, support, sigma)
    dxy, dz = move[:, :2], move[:, 2]
    q = q0
    for rnd in range(opt.rounds):
        last = rnd == opt.rounds - 1
        legs = _solve_legs(emb, sides, pos, rot, q0, q, np.c_[dxy, dz], world, planted, support, kept, ramp,
                           opt.iters, relax=last)
        q = legs.q
        if last:
            break
        # what the legs could not reach: the root follows (sideways: a leg at a joint limit, a hip roll, a
        # straight knee misses its foot sideways; vertically: a smooth envelope over time)
        miss = _smooth_mean(legs.side, support, sigma, fill=False)
        dxy = dxy - np.stack([smooth(fill_nan(miss[:, i]), sigma) for i in range(2)], 1)
        e = np.nan_to_num(legs.err, nan=0.0)
        down, up = e.max(1).clip(0), (-e.min(1)).clip(0)
        if max(down.max(), up.max(), np.nanmax(np.abs(miss), initial=0.0)) < 1e-4:
            break
        dz = dz + _envelope(up, sigma) - _envelope(down, sigma)
    lo, hi = (b.numpy().astype(np.float64) for b in emb.clamp_bounds())
    q = np.clip(q, lo, hi)
    pos[:, :2] += dxy
    pos[:, 2] += dz
    return RobotMotion(pos.astype(np.float32), robot_motion.root_quat, q.astype(np.float32), fps,
                       robot_motion.joint_names, robot_motion.robot, robot_motion.spec_sha256,
                       extras=extras | {"plant_root_dz": dz.astype(np.float32), "plant_kept": kept})


def already_planted(emb: Embodiment, world: np.ndarray, support: np.ndarray, options: PlantOptions,
                    edge: int = 0) -> np.ndarray:
    """bool [T, 2]: the support frames the method already planted: the sole within ``options.keep_tilt_deg`` of
    level, its lowest contact point within ``options.keep_height_m`` of the floor (z = 0) and its centre within
    ``options.keep_drift_m`` (horizontally) of where the phase's flat, grounded frames stand (their median) — in
    phases whose every frame but the first and last ``edge`` is (a touch-down or toe-off the resampling to the
    motion's rate rounded off is planted anew; a phase the method planted on some frames only is planted anew as a
    whole, so kept and re-planted frames do not alternate). ``world`` [T, P, 3] m the contact points, ``support``
    bool [T, 2]."""
    out = np.zeros(support.shape, bool)
    if options.keep_tilt_deg <= 0 or options.keep_drift_m <= 0 or options.keep_height_m <= 0:
        return out
    cos_tilt = np.cos(np.radians(options.keep_tilt_deg))
    for f, sole in enumerate(soles(emb)):
        if not support[:, f].any():
            continue
        R, centre = sole_poses(emb, world[:, sole.index], sole)
        low = world[:, sole.index, 2].min(1)
        for a, b in runs(support[:, f]):
            inner = slice(edge, b - a - edge) if b - a > 2 * edge else slice(None)
            ok = (R[a:b, 2, 2] >= cos_tilt) & (np.abs(low[a:b]) <= options.keep_height_m)
            if not ok[inner].all():
                continue
            ok &= np.linalg.norm(centre[a:b, :2] - np.median(centre[a:b][ok, :2], axis=0), axis=1) \
                <= options.keep_drift_m
            out[a:b, f] = ok & ok[inner].all()
    return out


SOLE_WEIGHT = 10.0
"""Squared weight of each support sole contact point in :func:`plant_keyframes` (the keypoints' are 1–4)."""
KEYFRAME_REACH = 5e-4
"""m: a support foot that :func:`plant_keyframes`' steps leave farther than this from its planted targets (half the
planted stage's ``keep_height_m``, so that stage keeps the phase) gets its leg solved alone (:func:`_solve`)."""
SOLE_ITERS = 10
"""Gauss-Newton steps at most of that leg solve (each frame stops at convergence)."""


def plant_keyframes(pos: np.ndarray, rot: np.ndarray, q: np.ndarray, y: np.ndarray, emb: Embodiment, iters: int,
                    support: np.ndarray, fps: float, weights: Weights | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A decoder's keyframe stage that plants its support feet: :func:`br_sdk.solve.kernels.gauss_newton` over the
    18 keypoints and the spec's sole contact points together, then each support leg alone where that left it short.

    On a frame where a foot supports (``support``), its contact points aim at this stage's planted targets (flat,
    lowest point on the floor, the phase's median place and heading: step 2 of the module docstring, from the
    start's own soles) with :data:`SOLE_WEIGHT`, and that foot's ankle and toe keypoints give way (weight 0). The
    root moves as the planted-feet stage moves it (step 3: the support ankles' shift, smoothed over
    ``PlantOptions.root_smoothing_s``; a root translation costs no MAMPJPE) and the keypoint targets with it; the
    joints alone are solved, since a root solved frame by frame would add its per-frame noise to the reference's
    accelerations (residual forces up by a third on some walks, and fewer of them executed).

    1. **The whole body, on every frame** (frames in blocks, one batch per combination of support feet). Keyframes
       with their corrections interpolated between, as the keypoint steps do, were 30 % faster here and up to 1.6 mm
       farther from the targets on mocap walks (the legs' interpolated corrections are not the solved ones).
    2. **The support legs, where needed.** A support foot farther than :data:`KEYFRAME_REACH` from its targets (a leg
       that started straight, where the steps cannot bend the knee) gets its leg solved alone, as the planted-feet
       stage solves it (:func:`_solve`: leg chain only, with its restart from the nominal angles), so that stage
       finds the frames planted (:func:`already_planted`) and keeps them.

    Args:
        pos: [T, 3] m, rot: [T, 3, 3], q: [T, d] rad: the start (the decoder's keypoint steps' output) in time
            order, at ``fps``;
        y: [T, 18, 3] m the keypoint targets; support: bool [T, 2] (left, right); iters: Gauss-Newton steps.

    Returns:
        (pos, rot, q) float64, joints within the clamp bounds.
    """
    wts = weights or Weights.of(emb)
    P, R, Q = (np.asarray(v, np.float64) for v in (pos, rot, q))
    Y = np.asarray(y, np.float64)
    support = np.asarray(support, bool)
    sides = soles(emb)
    world = np.empty((len(Q), sum(emb.sole_counts), 3))
    for sole in sides:
        world[:, sole.index] = _points(emb, sole, P, R, Q)
    ankles = _fk(emb, P, R, Q)[:, [KEYPOINT_INDEX[f"{side}_ankle"] for side in SIDES]]
    planted, shift = _planted_targets(emb, sides, world, ankles, support)
    move = _smooth_mean(shift, support, PlantOptions().root_smoothing_s * fps)
    goal = np.where(np.isnan(planted), world + move[:, None], planted)
    targets = np.concatenate([Y + move[:, None], goal], 1)
    tree = _keyframe_tree(emb)
    joints = np.r_[np.zeros(6, bool), np.ones(emb.dof, bool)]  # the root is where the shift puts it
    root = P + move
    out = Q.copy()
    for state in ((False, False), (True, False), (False, True), (True, True)):
        rows = np.flatnonzero((support[:, 0] == state[0]) & (support[:, 1] == state[1]))
        if not len(rows):
            continue
        w = np.concatenate([wts.w] + [np.full(len(sole.points), SOLE_WEIGHT if on else 0.0)
                                      for sole, on in zip(sides, state, strict=True)])
        for side, on in zip(SIDES, state, strict=True):
            if on:
                w[[KEYPOINT_INDEX[f"{side}_ankle"], KEYPOINT_INDEX[f"{side}_foot"]]] = 0.0
        wt = replace(wts, w=w)
        for part in blocks(len(rows)):
            r = rows[part]
            out[r] = kernels.gauss_newton(emb.fk, root[r], R[r], Q[r], targets[r], iters, wt, joints, tree=tree)[2]
    out = np.clip(out, wts.lo, wts.hi)
    for f, sole in enumerate(sides):
        on = np.flatnonzero(support[:, f])
        if not len(on):
            continue
        miss = np.abs(_points(emb, sole, root[on], R[on], out[on]) - goal[on][:, sole.index]).max((1, 2))
        fr = on[miss > KEYFRAME_REACH]
        if len(fr):
            out[fr] = _solve(emb, sole, root[fr], R[fr], out[fr], goal[fr][:, sole.index], SOLE_ITERS)
    return root, R, out


def _keyframe_tree(emb: Embodiment) -> kernels.Tree:
    """The robot's tree solving for the 18 keypoints then every sole contact point (left foot's, then right's, as
    :meth:`Embodiment.soles` orders them), cached on the embodiment."""
    cached = getattr(emb, "_plant_keyframe_tree", None)
    if cached is not None:
        return cached
    fk = emb.fk
    base = kernels.Tree.of(fk)
    nodes, offsets = [base.kp_node], [base.kp_off]
    rows = [np.stack([fk.dof_moving([k]).numpy() for k in range(len(base.kp_node))])]
    for sole in soles(emb):
        chain = np.zeros(emb.dof, bool)
        chain[sole.chain] = True
        nodes.append(fk._soles_nodes.numpy()[sole.index])
        offsets.append(fk._soles_offsets.numpy().astype(np.float64)[sole.index])
        rows.append(np.tile(chain, (len(sole.points), 1)))
    tree = base.with_points(np.concatenate(nodes), np.concatenate(offsets), np.concatenate(rows))
    emb._plant_keyframe_tree = tree
    return tree


def _smooth_mean(v: np.ndarray, support: np.ndarray, sigma: float, *, fill: bool = True) -> np.ndarray:
    """Per frame the mean of ``v`` [T, 2, k] over the support feet (bool ``support`` [T, 2]): [T, k], NaN where no
    foot is on support; with ``fill`` (default) interpolated over those frames and Gaussian-smoothed over time (σ
    ``sigma`` frames)."""
    count = support.sum(1)
    mean = np.where(count[:, None] > 0, v.sum(1) / np.maximum(count, 1)[:, None], np.nan)
    if not fill:
        return mean
    return np.stack([smooth(fill_nan(mean[:, i]), sigma) for i in range(mean.shape[1])], 1)


def _solve_legs(emb: Embodiment, sides: tuple[Sole, Sole], pos: np.ndarray, rot: np.ndarray, q0: np.ndarray,
                q_prev: np.ndarray, move: np.ndarray, world: np.ndarray, planted: np.ndarray, support: np.ndarray,
                kept: np.ndarray, ramp: int, iters: int, *, relax: bool) -> _Round:
    """One round (steps 4 and 5 of the module docstring): each leg solved towards its foot's targets, the root at
    ``pos + move``.

    Args:
        pos: [T, 3] m and rot: [T, 3, 3], the input's root; q0: [T, d], the input's angles (the frames no leg solve
            touches keep them); q_prev: [T, d], the previous round's angles (q0 in the first), each solve's start.
        move: [T, 3] m, the root's correction this round.
        world: [T, P, 3] m, the input's contact points; planted: [T, P, 3] m, the planted targets (NaN off support).
        support: bool [T, 2]; kept: bool [T, 2], the support frames the method already planted (their targets
            are their own points: held, not flattened); ramp: frames of a blend; iters: Gauss-Newton steps at most.
        relax: after the solve, give up a support foot's heading, then its place, where it is still not flat.
    """
    n = len(q0)
    p = pos + move
    q = q0.copy()
    out = _Round(q, np.full((n, 2), np.nan), np.zeros((n, 2, 2)))
    for f, sole in enumerate(sides):
        # swing: the foot moves with the root, lifted where that would put it under the floor; near a support
        # phase it blends into the planted pose (a frame already planted holds its own points, whatever the root does)
        swing = world[:, sole.index] + move[:, None]
        lift = np.maximum(-swing[..., 2].min(1), 0.0) * ~support[:, f]
        swing[..., 2] += lift[:, None]
        goal, blended = _blend_goals(planted[:, sole.index], swing, support[:, f], ramp, kept[:, f])
        fr = np.flatnonzero(support[:, f] | blended | (lift > 0))
        if not len(fr):
            continue
        cols = np.flatnonzero(sole.dofs)
        flat = support[fr, f] & ~kept[fr, f]
        q[np.ix_(fr, cols)] = _solve_needed(emb, sole, p[fr], rot[fr], q_prev[fr], goal[fr], flat, iters)[:, cols]
        on = np.flatnonzero(support[:, f] & ~kept[:, f])
        if not len(on):
            continue
        if relax:
            _relax(emb, sole, p[on], rot[on], q, on, goal[on], iters)
        res = (_points(emb, sole, p[on], rot[on], q[on]) - goal[on]).mean(1)
        out.err[on, f], out.side[on, f] = res[:, 2], res[:, :2]
    return out


def _solve_needed(emb: Embodiment, sole: Sole, pos: np.ndarray, rot: np.ndarray, q: np.ndarray, goal: np.ndarray,
                  flat: np.ndarray, iters: int) -> np.ndarray:
    """Angles [B, d] that put a foot's contact points on ``goal`` [B, P, 3] (m): ``q`` [B, d] kept on the frames
    already there (every point within :data:`REACH`, and where ``flat`` bool [B] the sole within :data:`FLAT_DEG`
    of level), :func:`_solve` from ``q`` on the others. Root pos [B, 3] m, rot [B, 3, 3]."""
    pts = _points(emb, sole, pos, rot, q)
    near = np.linalg.norm(pts - goal, axis=2).max(1) <= REACH
    if flat.any():
        near[flat] &= sole_poses(emb, pts[flat], sole)[0][:, 2, 2] >= np.cos(np.radians(FLAT_DEG))
    out = q.copy()
    todo = np.flatnonzero(~near)
    if len(todo):
        out[todo] = _solve(emb, sole, pos[todo], rot[todo], q[todo], goal[todo], iters)
    return out


def _relax(emb: Embodiment, sole: Sole, pos: np.ndarray, rot: np.ndarray, q: np.ndarray, on: np.ndarray,
           goal: np.ndarray, iters: int) -> None:
    """What no root move fixed (:data:`RELAX_PASSES`): on the support frames ``on`` [B] (int, frames of ``q``
    [T, d], updated in place) whose sole is still tilted more than :data:`FLAT_DEG`, the sole's centre and normal
    alone are solved for: the heading goes free, then (after the first pass) the place. ``pos`` [B, 3] m, ``rot``
    [B, 3, 3] the root and ``goal`` [B, P, 3] m the contact points' targets on those frames."""
    cols = np.flatnonzero(sole.dofs)
    for k in range(RELAX_PASSES):
        R, c = sole_poses(emb, _points(emb, sole, pos, rot, q[on]), sole)
        miss = R[:, 2, 2] < np.cos(np.radians(FLAT_DEG))
        if not miss.any():
            return
        fr = on[miss]
        xy = goal[miss].mean(1)[:, :2] if k == 0 else c[miss, :2]
        z = goal[miss].mean(1)[:, 2]
        axis = np.stack([np.c_[xy, z], np.c_[xy, z + AXIS]], 1)
        q[np.ix_(fr, cols)] = _solve(emb, sole, pos[miss], rot[miss], q[fr], axis, iters, axis=True)[:, cols]


def _planted_targets(emb: Embodiment, sides: tuple[Sole, Sole], world: np.ndarray, ankles: np.ndarray,
                     support: np.ndarray, kept: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Where each support phase puts its foot: flat, its heading the phase's circular mean, turned about the ankle
    held at its median horizontal position, the lowest contact point at z = 0 — over the phase's ``kept`` frames
    (already planted) where it has some, so that the frames planted anew stand where those stand.

    Args:
        world: [T, P, 3] the motion's contact points (m); ankles: [T, 2, 3] its ankle keypoints; support: bool [T, 2];
        kept: bool [T, 2] the support frames already planted (None = none): they get no target and no shift.

    Returns:
        (planted contact points [T, P, 3], NaN off support and on kept frames; shift [T, 2, 3]: planted ankle −
        current ankle on the support frames not kept, zeros elsewhere). A root that did not follow the edges a kept
        phase plants anew (their legs reaching alone) was 0.3-0.8 mm farther from the targets on mocap walks.
    """
    n = len(world)
    kept = np.zeros(support.shape, bool) if kept is None else kept
    planted = np.full(world.shape, np.nan)
    shift = np.zeros((n, 2, 3))
    for f, sole in enumerate(sides):
        R, _ = sole_poses(emb, world[:, sole.index], sole)
        yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
        local = (sole.points - sole.centre) @ sole.basis  # [P, 3] in the sole frame
        for a, b in runs(support[:, f]):
            new = a + np.flatnonzero(~kept[a:b, f])
            if not len(new):
                continue
            ref = a + np.flatnonzero(kept[a:b, f]) if kept[a:b, f].any() else new
            y = np.arctan2(np.sin(yaw[ref]).mean(), np.cos(yaw[ref]).mean())
            cy, sy = np.cos(y), np.sin(y)
            turn = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
            pts = local @ turn.T
            ankle = turn @ sole.ankle  # the flat sole turns about the ankle, held where it stood
            centre = np.r_[np.median(ankles[ref, f, :2], axis=0) - ankle[:2], -pts[:, 2].min()]
            planted[new, sole.index] = centre + pts
            shift[new, f] = centre + ankle - ankles[new, f]
    return planted, shift


def _solve(emb: Embodiment, sole: Sole, pos: np.ndarray, rot: np.ndarray, q: np.ndarray, goal: np.ndarray,
           iters: int, *, axis: bool = False) -> np.ndarray:
    """Joint angles [B, d]: Gauss-Newton steps on the leg's chain (``sole.tree``; its joints in ``sole.dofs`` the
    unknowns, root pos [B, 3] m / rotation [B, 3, 3] and every other joint fixed) towards the contact-point targets
    ``goal`` [B, P, 3] (m), from ``q`` [B, d], each frame stopping at convergence (:data:`STEP_TOL`); a frame that
    ends farther than :data:`REACH` from its goal is solved again from the leg's nominal angles (a straight knee is
    a singular start) and keeps whichever ends closer. ``axis``: the sole's normal axis instead (``goal`` [B, 2, 3],
    ``sole.axis_tree``). All frames of the foot in one batch, in :func:`br_sdk.core.timeseries.blocks` (the
    batch's copies and Jacobians per block)."""
    parts = blocks(len(q))
    if len(parts) > 1:
        return np.concatenate([_solve(emb, sole, pos[s], rot[s], q[s], goal[s], iters, axis=axis) for s in parts])
    tree = sole.axis_tree if axis else sole.tree
    w = replace(sole.weights, w=np.ones(len(tree.kp_node)))
    qc = q[:, sole.chain]
    out = kernels.gauss_newton(emb.fk, pos, rot, qc, goal, iters, w, sole.free, tree=tree, tol=STEP_TOL)[2]
    err = np.linalg.norm(kernels.keypoints(emb.fk, pos, rot, out, tree=tree) - goal, axis=2).max(1)
    again = np.flatnonzero(err > REACH)
    if len(again):  # the second start, with the leg at its nominal angles
        bent = qc[again]
        bent[:, sole.free[6:]] = sole.weights.q_nom[sole.free[6:]]
        other = kernels.gauss_newton(emb.fk, pos[again], rot[again], bent, goal[again], iters, w, sole.free,
                                     tree=tree, tol=STEP_TOL)[2]
        e1 = ((kernels.keypoints(emb.fk, pos[again], rot[again], out[again], tree=tree) - goal[again]) ** 2).sum((1, 2))
        e2 = ((kernels.keypoints(emb.fk, pos[again], rot[again], other, tree=tree) - goal[again]) ** 2).sum((1, 2))
        out[again] = np.where((e1 <= e2)[:, None], out[again], other)
    full = q.copy()
    full[:, sole.chain] = out
    return full


def _points(emb: Embodiment, sole: Sole, pos: np.ndarray, rot: np.ndarray, q: np.ndarray) -> np.ndarray:
    """[B, P, 3] world contact points (m) of one foot: root pos [B, 3], rotation [B, 3, 3], q [B, d] (the FK of the
    leg's chain alone, in blocks)."""
    return _fk(emb, pos, rot, q[:, sole.chain], sole.tree)


def _fk(emb: Embodiment, pos: np.ndarray, rot: np.ndarray, q: np.ndarray, tree: kernels.Tree | None = None
        ) -> np.ndarray:
    """:func:`br_sdk.solve.kernels.keypoints` ([B, K, 3] m; ``tree``'s points, default the 18 keypoints) in
    :func:`br_sdk.core.timeseries.blocks` of frames: its per-frame link transforms are kilobytes a frame."""
    parts = blocks(len(q))
    if len(parts) == 1:
        return kernels.keypoints(emb.fk, pos, rot, q, tree=tree)
    return np.concatenate([kernels.keypoints(emb.fk, pos[s], rot[s], q[s], tree=tree) for s in parts])


def _blend_goals(planted: np.ndarray, swing: np.ndarray, mask: np.ndarray, ramp: int, kept: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame targets [T, P, 3] of one foot's contact points: ``planted`` on ``mask`` (support) frames, ``swing``
    elsewhere, except within ``ramp`` frames of a support phase, where the phase's end pose blends into the swing
    pose (raised cosine; a gap between two phases no longer than ``2 · ramp`` blends from one phase's pose to the
    next). A phase that ends on a frame ``kept`` (bool [T], already planted: its pose is the method's own, which the
    swing continues) is no pose to blend from. Returns (targets, bool [T] the blended frames)."""
    goal = np.where(mask[:, None, None], planted, swing)
    blended = np.zeros(len(mask), bool)
    t = len(mask)
    for s, e in runs(~mask):
        gap = e - s
        left = planted[s - 1] if s > 0 and not kept[s - 1] else None
        right = planted[e] if e < t and not kept[e] else None
        if left is not None and right is not None and gap <= 2 * ramp:
            w = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, gap + 1) / (gap + 1))
            goal[s:e] = left * (1 - w[:, None, None]) + right * w[:, None, None]
            blended[s:e] = True
            continue
        fade = 0.5 + 0.5 * np.cos(np.pi * np.arange(1, ramp + 1) / (ramp + 1))  # [ramp] from ~1 to ~0
        k = min(ramp, gap)
        if left is not None:
            w = fade[:k, None, None]
            goal[s:s + k] = left * w + swing[s:s + k] * (1 - w)
            blended[s:s + k] = True
        if right is not None:
            w = fade[:k][::-1, None, None]
            goal[e - k:e] = right * w + swing[e - k:e] * (1 - w)
            blended[e - k:e] = True
    return goal, blended


def _envelope(need: np.ndarray, sigma: float) -> np.ndarray:
    """[T] smooth envelope of a non-negative need (m): a running maximum over ±2σ, Gaussian-smoothed, never below
    the need itself."""
    if not need.any():
        return need
    width = max(1, round(4 * sigma) + 1)
    return np.maximum(smooth(maximum_filter1d(need, width, mode="nearest"), sigma), need)
