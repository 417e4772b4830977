"""Streaming retargeting: push one human frame at a time, get robot frames back a fixed number of frames later.

``session = br_sdk.stream.open(robot, fps=30, lookahead=L)``; ``session.push(frame)`` with one frame of the 18
keypoints ([18, 3] m, Z-up, ground at z = 0) — or source joints [J, 3] with ``skeleton=`` (``smpl24``, …) — returns
the list of :class:`RobotFrame` that became ready: after the first ``L`` pushes, exactly one per push, the robot
frame of input frame ``n − L`` when frame ``n`` is pushed. :meth:`StreamSession.flush` returns the last ``L`` at the
end of a stream.

How a frame is decoded (the offline :meth:`br_sdk.retargeting.decoder.Decoder.decode`, step by step):

1. Input frames are resampled linearly to the model's rate (30 fps) as they arrive (identity at 30 fps), like
   :func:`br_sdk.human.loader.resample` does for a whole clip.
2. Each model frame gets its encoder input (the keypoints on the canonical body,
   :func:`br_sdk.nets.features.model_input`) and its robot targets (:meth:`br_sdk.robots.embodiment.Embodiment.targets`)
   once, with the clip statistics those need — median link lengths, the leg length, the feet's ground height —
   taken from the frames seen so far (running medians, frozen after :attr:`StreamOptions.stats_frames` frames) or
   from a calibration clip given to :func:`open`. The root's horizontal origin is the first frame's, as offline.
3. Features (:func:`br_sdk.nets.features.canonicalise`) are per frame but for the root velocity and yaw rate
   (central differences): the newest frame's are one-sided, as at the end of a clip, and recomputed once the
   next frame arrives; the encoder (per frame) runs on those two frames only.
4. The temporal module (dilated convolutions, :attr:`~br_sdk.retargeting.decoder.Decoder.temporal_span` frames
   of context each way: 7 and 7 for the shipped decoders) runs on a window of cached encoder outputs around the
   frame; frames beyond the newest are padded as at the end of a clip. With ``lookahead`` ≥ the future span the
   window holds every frame offline decoding uses; with less, the missing future is what offline decoding of the
   clip cut at the newest frame sees.
5. Heads, correction passes and the Gauss-Newton stage
   (:meth:`~br_sdk.retargeting.decoder.Decoder.decode_window`) run on that one frame: the stage solves every frame
   (offline solves every 4th and interpolates, which needs the future). The offline output smoothing (a Gaussian
   of about half a model frame) is applied when the lookahead reaches a model frame
   (:attr:`StreamOptions.smoothing`); each frame's output is then computed once, when it first enters the
   Gaussian's reach.
6. Output frames are resampled back to the input rate by a Catmull-Rom cubic through the four nearest model frames
   (quaternion components sign-aligned, renormalised; offline decoding fits a natural cubic spline through all of
   them), the model frames beyond the newest replaced by the newest (at L = 0 above 30 fps: the newest held).

Causal contact handling (:attr:`StreamOptions.ground`): with contacts detected on the robot targets from the past
(foot keypoint height and backward-difference speed), the root is raised or lowered so that the lowest sole point of
a contact foot is on the ground; the correction is an exponential moving average (time constant
:attr:`StreamOptions.ground_tau_s`) so that it does not jump. Support-foot anchoring and lower-body IK need the
whole support run and are not done in streaming.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from br_sdk.core.errors import BrSdkError
from br_sdk.core.keypoints import FEET, KEYPOINTS, LINK_NAMES
from br_sdk.core.motion_types import RobotMotion
from br_sdk.core.rotations import matrix_to_wxyz
from br_sdk.human.alignment import (
    MIN_LINK_LENGTH,
    align_morphology,
    conform_trunk,
    leg_scale,
    link_vectors,
    robot_lengths_array,
)
from br_sdk.human.npz import joints_to_keypoints
from br_sdk.nets.features import CANONICAL_LENGTHS, CANONICAL_TRUNK, canonicalise
from br_sdk.retargeting.clearance import CausalClearance
from br_sdk.retargeting.decoder import BF16_SMOOTHING_FRAMES, OUTPUT_SMOOTHING_FRAMES, Decoder, load_decoder
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.registry import resolve_robot

MAX_COORDINATE_M = 1000.0
"""Metres: the largest coordinate a frame may have (a larger one is not a body in metres; far below float32's
range, so nothing downstream overflows)."""


class StreamError(BrSdkError):
    """A frame or a setting a stream cannot use; the session's state is unchanged (but for a failure inside the
    pipeline, after the frame was checked: the session is then closed, :meth:`StreamSession.push_keypoints`)."""


def check_coordinates(a: np.ndarray, field: str = "frame") -> np.ndarray:
    """``a`` [..., 3] (m) as float64 if it is finite in float32 (the dtype the pipeline computes in) and every
    coordinate is within ±:data:`MAX_COORDINATE_M`; else StreamError."""
    a = np.asarray(a, np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        finite = np.isfinite(a.astype(np.float32)).all()
    if not finite:
        raise StreamError("the frame contains NaN or inf (in float32)", field=field,
                          fix="send only frames with every keypoint (fill gaps before)")
    big = float(np.abs(a).max(initial=0.0))
    if big > MAX_COORDINATE_M:
        raise StreamError(f"a coordinate is {big:.3g} m from the origin (more than {MAX_COORDINATE_M:g} m)",
                          field=field, fix="send metres, Z-up, near the origin")
    return a


@dataclass(frozen=True)
class StreamOptions:
    """Settings of a :class:`StreamSession`.

    Attributes:
        stats_frames: model frames (30 fps) over which the running clip statistics (link lengths, leg length, feet
            height) are gathered; after that they are frozen. Ignored with a calibration clip.
        ground: causal root-height correction from foot contacts (module docstring).
        ground_tau_s: time constant (s) of that correction's exponential moving average.
        contact_height: a foot keypoint (robot targets) below this height (m) may be in contact.
        contact_speed: ... and slower than this (m/s, backward difference).
        smoothing: σ (model frames) of the Gaussian over the outputs (:meth:`StreamSession._output`); None = the
            decoder's offline default (:data:`~br_sdk.retargeting.decoder.OUTPUT_SMOOTHING_FRAMES`, or
            :data:`~br_sdk.retargeting.decoder.BF16_SMOOTHING_FRAMES` where the decoder is ``smoothed_more``) when
            the lookahead reaches at least one model frame, else 0 (none).
        clearance: each robot frame through :class:`br_sdk.retargeting.clearance.CausalClearance` (limbs apart, every
            geom above the floor, frame by frame); off by default (its cost per frame: docs/live.md).
        threads: torch's intra-op threads during a push (restored after it); the per-frame products are small, and
            on a busy machine several threads waiting on each other made a push 20-30 times slower than one thread.
            None leaves torch's setting.
    """

    stats_frames: int = 300
    ground: bool = False
    ground_tau_s: float = 0.1
    contact_height: float = 0.05
    contact_speed: float = 0.3
    threads: int | None = 1
    smoothing: float | None = None
    clearance: bool = False


@dataclass
class RobotFrame:
    """One robot frame of a stream.

    Attributes:
        index: the input frame it belongs to (0-based, in pushes).
        time: ``index / fps`` (s).
        root_pos: float32 [3] m; root_quat: float32 [4] wxyz; dof_pos: float32 [d] rad (or m).
    """

    index: int
    time: float
    root_pos: np.ndarray
    root_quat: np.ndarray
    dof_pos: np.ndarray

    def to_dict(self) -> dict:
        """JSON-ready: ``{"index", "time", "root_pos", "root_quat", "dof_pos"}`` (lists of floats)."""
        return {"index": self.index, "time": self.time, "root_pos": self.root_pos.tolist(),
                "root_quat": self.root_quat.tolist(), "dof_pos": self.dof_pos.tolist()}


class _Running:
    """Running medians of per-frame values [K] over the first ``limit`` frames (then frozen)."""

    def __init__(self, k: int, limit: int, fixed: np.ndarray | None = None) -> None:
        self.rows = np.empty((max(limit, 1), k))
        self.n = 0
        self.limit = max(limit, 1)
        self.value = None if fixed is None else np.asarray(fixed, np.float64)
        self.fixed = fixed is not None

    def add(self, row: np.ndarray) -> np.ndarray:
        if self.fixed or self.n >= self.limit:
            return self.value
        self.rows[self.n] = row
        self.n += 1
        r = self.rows[:self.n]
        self.value = np.sort(r, axis=0)[(self.n - 1) // 2]  # the lower middle value, as the offline medians
        return self.value

    def __len__(self) -> int:
        return self.n


def _lengths(a: np.ndarray) -> np.ndarray:
    return np.linalg.norm(link_vectors(a), axis=-1)


class _Proportioner:
    """:func:`br_sdk.human.alignment.robot_targets` one frame at a time (clip medians → running medians)."""

    def __init__(self, robot_lengths: np.ndarray, trunk: object, limit: int, calibration: np.ndarray | None) -> None:
        self.lr = robot_lengths_array(robot_lengths)
        self.trunk = trunk
        lh = feet_a = feet_y = None
        if calibration is not None:
            a = conform_trunk(np.asarray(calibration, np.float64), trunk)
            lh = np.sort(_lengths(a), axis=0)[(len(a) - 1) // 2]
            y = np.stack([self._chain(f, lh, a[0, 0]) for f in a])
            feet_a = np.median(a[:, list(FEET), 2].min(-1))[None]
            feet_y = np.median(y[:, list(FEET), 2].min(-1))[None]
        self.lh = _Running(len(LINK_NAMES), limit, lh)
        self.feet_a = _Running(1, limit, feet_a)
        self.feet_y = _Running(1, limit, feet_y)
        self.origin: np.ndarray | None = None

    def _chain(self, a: np.ndarray, lh: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """Eq. 4 and the leg-scaled root of one conformed frame a [18, 3], before the clip's vertical shift."""
        s = leg_scale(self.lr, lh)
        y = align_morphology(a[None], self.lr, lh)[0].astype(np.float64)
        root = np.array([origin[0] + s * (a[0, 0] - origin[0]), origin[1] + s * (a[0, 1] - origin[1]), s * a[0, 2]])
        return y - y[0] + root

    def push(self, kp: np.ndarray) -> np.ndarray:
        a = conform_trunk(kp[None], self.trunk)[0]
        lh = self.lh.add(_lengths(a))
        if self.origin is None:
            self.origin = a[0].copy()
        y = self._chain(a, lh, self.origin)
        shift = self.feet_a.add(a[list(FEET), 2].min()[None])[0] - self.feet_y.add(y[list(FEET), 2].min()[None])[0]
        y[:, 2] += shift
        return y.astype(np.float32)


_LEG_LINKS = [LINK_NAMES.index(n) for n in ("left_knee", "left_ankle", "right_knee", "right_ankle")]


@dataclass
class _ModelFrame:
    mi: np.ndarray  # [18, 3] encoder input keypoints (canonical body or as is)
    y: torch.Tensor  # [18, 3] robot targets
    H: torch.Tensor | None = None
    B: torch.Tensor | None = None
    enc: torch.Tensor | None = None
    out: dict = field(default_factory=dict)  # (window end, end is the newest) → (pos, quat, q)
    latest: tuple | None = None  # the last of them computed


class StreamSession:
    """A causal decoder over a stream of human frames (module docstring). Made by :func:`open`."""

    def __init__(self, decoder: Decoder, fps: float, lookahead: int, *, skeleton: str | None = None,
                 calibration: np.ndarray | None = None, options: StreamOptions | None = None) -> None:
        if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
            raise StreamError(f"fps must be a positive number, got {fps!r}", field="fps")
        if not isinstance(lookahead, int | np.integer) or lookahead < 0:
            raise StreamError(f"lookahead must be an integer ≥ 0 (input frames), got {lookahead!r}",
                              field="lookahead", fix="e.g. lookahead=4")
        self.decoder = decoder
        self.robot: Embodiment = decoder.robot
        self.fps = float(fps)
        self.lookahead = int(lookahead)
        self.skeleton = skeleton
        self.options = opt = options or StreamOptions()
        if (opt.stats_frames < 1 or (opt.smoothing is not None and not opt.smoothing >= 0) or opt.ground_tau_s <= 0
                or (opt.threads is not None and opt.threads < 1)):
            raise StreamError(f"stream options out of range: {opt}", field="options",
                              fix="stats_frames ≥ 1, smoothing ≥ 0 (or None), ground_tau_s > 0, threads ≥ 1 (or None)")
        self.model_fps = float(decoder.cfg.fps)
        self.past, self.future = decoder.temporal_span
        cal = None
        if calibration is not None:
            cal = np.asarray(calibration, np.float64)
            if cal.ndim != 3 or cal.shape[1:] != (18, 3) or len(cal) < 1 or not np.isfinite(cal).all():
                raise StreamError(f"calibration must be finite keypoints [T, 18, 3], got {list(cal.shape)}",
                                  field="calibration")
        limit = self.options.stats_frames
        self._targets = _Proportioner(self.robot.scale_vector(), self.robot.trunk, limit, cal)
        self._canonical = (_Proportioner(CANONICAL_LENGTHS, CANONICAL_TRUNK, limit, cal)
                           if decoder.cfg.canonical_body else None)
        legs = None
        if cal is not None:
            mi = np.stack([self._model_input_fixed(f) for f in cal]) if self._canonical else cal
            legs = np.sort(_lengths(mi)[:, _LEG_LINKS], axis=0)[(len(mi) - 1) // 2]
        self._legs = _Running(4, limit, legs)
        sigma = self.options.smoothing
        if sigma is None:  # without a future frame the Gaussian only lags (L = 0: +1 mm MAMPJPE on the BVH clips)
            ahead = self.lookahead * self.model_fps / self.fps >= 1
            sigma = (BF16_SMOOTHING_FRAMES if decoder.smoothed_more else OUTPUT_SMOOTHING_FRAMES) if ahead else 0.0
        self.sigma = float(sigma)
        self._radius = int(4 * self.sigma + 0.5)
        self._gauss = np.exp(-0.5 * (np.arange(-self._radius, self._radius + 1) / max(self.sigma, 1e-9)) ** 2)
        self._bounds = tuple(b.numpy().astype(np.float64) for b in self.robot.clamp_bounds())
        self._keep = self.past + self.future + math.ceil(self.lookahead * self.model_fps / self.fps) + 4 + self._radius
        self._inputs: dict[int, np.ndarray] = {}
        self._frames: dict[int, _ModelFrame] = {}
        self._n_in = 0  # input frames pushed
        self._n_model = 0  # model frames formed
        self._next_out = 0
        self._last_quat: np.ndarray | None = None
        self._ground = 0.0
        self._prev_feet: np.ndarray | None = None
        self._clearance = CausalClearance(self.robot, self.fps) if opt.clearance else None
        self.closed = False

    def _model_input_fixed(self, kp: np.ndarray) -> np.ndarray:
        """Encoder input of a calibration frame (the calibration's medians; used only to get its leg length)."""
        c = self._canonical
        a = conform_trunk(kp[None], c.trunk)[0]
        return c._chain(a, c.lh.value, a[0]) if c.lh.value is not None else a

    # ------------------------------------------------------------------------------------------ public
    @property
    def frames_in(self) -> int:
        """Input frames pushed so far."""
        return self._n_in

    @property
    def frames_out(self) -> int:
        """Robot frames returned so far."""
        return self._next_out

    def push(self, frame: np.ndarray) -> list[RobotFrame]:
        """Add input frame ``frames_in``; returns the robot frames that are ready (after the first ``lookahead``
        pushes exactly one: input frame ``frames_in − 1 − lookahead``).

        Args:
            frame: [18, 3] keypoints (m, Z-up), or [J, 3] joints of the session's ``skeleton``.

        Raises:
            StreamError: wrong shape, NaN/inf in float32, a coordinate beyond ±:data:`MAX_COORDINATE_M`, a link of
                zero length, or a closed session (the session is unchanged).
        """
        return self.push_keypoints(self.check_frame(frame))

    def push_keypoints(self, keypoints: np.ndarray) -> list[RobotFrame]:
        """:meth:`push` of a frame already given as the 18 keypoints [18, 3] (m), whatever the session's skeleton
        (e.g. from :meth:`check_frame`).

        A frame that passes the checks but fails inside the pipeline (not expected; the checks are there so that it
        does not happen) closes the session: its state may be half-changed, so :meth:`flush` then returns nothing.
        """
        kp = self._check_keypoints(np.asarray(keypoints, np.float64))
        threads, want = torch.get_num_threads(), self.options.threads
        if want is not None and want != threads:
            torch.set_num_threads(want)
        try:
            return self._push(kp)
        except BrSdkError as e:  # past the checks the state may be half-changed: nothing more comes from it
            self.closed = True
            raise StreamError(f"the session failed on this frame and was closed ({e.line()})", field="push",
                              fix="open a new session") from e
        except Exception:
            self.closed = True
            raise
        finally:
            if want is not None and want != threads:
                torch.set_num_threads(threads)

    def _push(self, kp: np.ndarray) -> list[RobotFrame]:
        j = self._n_in
        self._inputs[j] = kp
        self._inputs.pop(j - 2, None)
        self._n_in += 1
        self._form_model_frames(j)
        out = []
        while self._next_out + self.lookahead < self._n_in:
            out.append(self._emit(self._next_out))
        return out

    @property
    def last_frame(self) -> np.ndarray | None:
        """The newest input frame as pushed ([18, 3] keypoints), None before the first."""
        return self._inputs.get(self._n_in - 1)

    def flush(self) -> list[RobotFrame]:
        """End of the stream: the robot frames not yet returned (the clip's end, as offline decoding treats it).
        The session is closed afterwards."""
        out = [self._emit(i) for i in range(self._next_out, self._n_in)] if not self.closed else []
        self.closed = True
        return out

    # ---------------------------------------------------------------------------------------- internals
    def check_frame(self, frame: np.ndarray) -> np.ndarray:
        """The frame as the session would push it: float64 [18, 3] keypoints (joints mapped with the session's
        skeleton); raises StreamError for what :meth:`push` refuses."""
        if self.closed:
            raise StreamError("the stream was flushed", field="push", fix="open a new session")
        try:
            a = np.asarray(frame, dtype=np.float64)
        except (TypeError, ValueError):
            raise StreamError("a frame must be an array of numbers", field="frame") from None
        if self.skeleton is not None:
            if a.ndim != 2 or a.shape[1] != 3:
                raise StreamError(f"a {self.skeleton} frame must have shape [J, 3], got {list(a.shape)}",
                                  field="frame")
            a = check_coordinates(a)
            try:
                a = joints_to_keypoints(a[None], self.skeleton)[0]
            except BrSdkError as e:
                raise StreamError(e.problem, field="frame", fix=e.fix) from None
        return self._check_keypoints(a)

    def _check_keypoints(self, a: np.ndarray) -> np.ndarray:
        if self.closed:
            raise StreamError("the stream was flushed", field="push", fix="open a new session")
        if a.shape != (len(KEYPOINTS), 3):
            raise StreamError(f"a frame must have shape [18, 3] (the 18 keypoints, m), got {list(a.shape)}",
                              field="frame", fix="send the 18 keypoints, or open the session with skeleton=")
        a = check_coordinates(a)
        f = a.astype(np.float32).astype(np.float64)  # as the model frames see it
        trunks = [self.robot.trunk] + ([CANONICAL_TRUNK] if self._canonical is not None else [])
        for trunk in trunks:
            short = np.flatnonzero(~(_lengths(conform_trunk(f[None], trunk)[0]) > MIN_LINK_LENGTH))
            if len(short):
                raise StreamError(f"link(s) {', '.join(LINK_NAMES[i] for i in short)} have zero length (their "
                                  "keypoints coincide)", field="frame", fix="send a body with every keypoint placed")
        return a

    def _form_model_frames(self, j: int) -> None:
        """Model frames k whose time k / model_fps is covered by input frames up to j (linear interpolation)."""
        ratio = self.fps / self.model_fps
        while True:
            k = self._n_model
            u = k * ratio
            if u > j + 1e-9:
                break
            i0 = min(math.floor(u + 1e-9), j)
            w = u - i0
            kp = self._inputs[i0] if w < 1e-9 or i0 + 1 > j else (1 - w) * self._inputs[i0] + w * self._inputs[i0 + 1]
            self._add_model_frame(k, kp)
            self._n_model += 1

    def _add_model_frame(self, k: int, kp: np.ndarray) -> None:
        kp = kp.astype(np.float32).astype(np.float64)  # offline decoding sees float32 keypoints
        y = self._targets.push(kp)
        mi = self._canonical.push(kp) if self._canonical is not None else kp.astype(np.float32)
        self._legs.add(_lengths(mi[None].astype(np.float64))[0, _LEG_LINKS])
        self._frames[k] = _ModelFrame(mi.astype(np.float32), torch.from_numpy(y))
        self._frames.pop(k - self._keep, None)
        self._encode(max(k - 1, 0), k)

    def _encode(self, first: int, last: int) -> None:
        """Features and encoder outputs of model frames first..last (last = the newest, one-sided velocity)."""
        lo = max(first - 1, 0)
        mi = np.stack([self._frames[k].mi for k in range(lo, last + 1)])
        leg = self._legs.value
        leg_len = float((leg[0] + leg[1] + leg[2] + leg[3]) / 2)
        feats, H, B = canonicalise(torch.from_numpy(mi), self.model_fps, torch.tensor(leg_len, dtype=torch.float64))
        enc = self.decoder.encode_frames(feats[first - lo:])
        for i, k in enumerate(range(first, last + 1)):
            f = self._frames[k]
            f.H, f.B, f.enc = H[first - lo + i], B[first - lo + i], enc[i]
            f.out.clear()

    def _model_output(self, k: int, once: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pos [3], quat [4] wxyz, q [d]) of model frame k with the frames there are now (cached per window end);
        with ``once`` the first one computed for that frame."""
        f = self._frames[k]
        if once and f.latest is not None:
            return f.latest
        end = min(self._n_model - 1, k + self.future)
        key = (end, end == self._n_model - 1)  # the newest frame's encoding changes with the next frame
        if key not in f.out:
            start = max(0, k - self.past)
            enc = torch.stack([self._frames[i].enc for i in range(start, end + 1)])
            pos, rot, q = self.decoder.decode_window(enc, k - start, f.y, f.H, f.B)
            f.out[key] = (pos.numpy().astype(np.float64), matrix_to_wxyz(rot.numpy()[None])[0].astype(np.float64),
                          q.numpy().astype(np.float64))
        f.latest = f.out[key]
        return f.latest

    def _output(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Model frame k's output, smoothed over time like offline decoding's outputs (Gaussian of σ =
        :attr:`sigma` model frames, radius 4σ, indices clamped to the frames there are): each frame's output is
        then computed once, when first needed (so one new frame per push), and the smoothing reaches the frames
        up to the newest."""
        if self.sigma <= 0:
            return self._model_output(k)
        last = self._n_model - 1
        idx = [min(max(k + j, 0), last) for j in range(-self._radius, self._radius + 1)]
        vals = [self._model_output(i, once=True) for i in idx]
        w = self._gauss / self._gauss.sum()
        centre = vals[self._radius][1]
        quats = np.stack([v[1] if v[1] @ centre >= 0 else -v[1] for v in vals])
        quat = w @ quats
        return w @ np.stack([v[0] for v in vals]), quat / np.linalg.norm(quat), w @ np.stack([v[2] for v in vals])

    def _emit(self, i: int) -> RobotFrame:
        u = i * self.model_fps / self.fps
        last = self._n_model - 1
        k0 = min(math.floor(u + 1e-9), last)
        w = u - k0
        pos, quat, q = self._output(k0)
        if w > 1e-9 and k0 < last:  # Catmull-Rom through model frames k0 − 1 … k0 + 2 (indices clamped)
            pts = [self._output(min(max(k, 0), last)) if k != k0 else (pos, quat, q)
                   for k in (k0 - 1, k0, k0 + 1, k0 + 2)]
            quats = [p[1] if p[1] @ quat >= 0 else -p[1] for p in pts]
            pos = catmull_rom([p[0] for p in pts], w)
            q = catmull_rom([p[2] for p in pts], w)
            quat = catmull_rom(quats, w)
            quat /= np.linalg.norm(quat)
        lo, hi = self._bounds
        q = np.clip(q, lo, hi)  # a cubic can overshoot a limit
        if self._last_quat is not None and quat @ self._last_quat < 0:
            quat = -quat
        self._last_quat = quat
        pos = pos.copy()
        if self.options.ground:
            pos[2] += self._ground_correction(pos, quat, q, k0)
        if self._clearance is not None:
            qpos = self._clearance.step(np.concatenate([pos, quat, q]))
            pos, q = qpos[:3], qpos[7:]
        self._next_out = i + 1
        return RobotFrame(i, i / self.fps, pos.astype(np.float32), quat.astype(np.float32), q.astype(np.float32))

    def _ground_correction(self, pos: np.ndarray, quat: np.ndarray, q: np.ndarray, k: int) -> float:
        """Causal root-height correction (module docstring): contacts from the targets' feet (height and backward
        speed), target = −(lowest sole point of the lowest contact foot), exponential moving average."""
        opt = self.options
        feet = self._frames[k].y.numpy()[list(FEET)].astype(np.float64)
        dt = 1.0 / self.fps
        speed = (np.zeros(2) if self._prev_feet is None
                 else np.linalg.norm((feet - self._prev_feet)[:, :2], axis=1) / dt)
        self._prev_feet = feet
        contact = (feet[:, 2] < opt.contact_height) & (speed < opt.contact_speed)
        if contact.any():
            soles = self.robot.soles(pos[None].astype(np.float32), quat[None].astype(np.float32),
                                     q[None].astype(np.float32))[0]
            ns = self.robot.sole_counts
            heights = [soles[:ns[0], 2].min(), soles[ns[0]:, 2].min()]
            low = min(h for h, c in zip(heights, contact, strict=True) if c)
            a = 1.0 - math.exp(-dt / max(opt.ground_tau_s, 1e-6))
            self._ground += a * (-float(low) - self._ground)
        return self._ground


def catmull_rom(points: list[np.ndarray], w: float) -> np.ndarray:
    """The Catmull-Rom cubic through p0, p1, p2, p3 (equally spaced) at fraction ``w`` ∈ [0, 1] between p1 and p2."""
    p0, p1, p2, p3 = points
    return 0.5 * (2 * p1 + (p2 - p0) * w + (2 * p0 - 5 * p1 + 4 * p2 - p3) * w ** 2
                  + (3 * (p1 - p2) + p3 - p0) * w ** 3)


def open(robot: Embodiment | str, fps: float = 30.0, lookahead: int = 4, *, skeleton: str | None = None,
         decoder: Decoder | str | None = None, calibration: np.ndarray | None = None,
         options: StreamOptions | None = None, precision: str = "auto") -> StreamSession:
    """A streaming session for ``robot`` (module docstring).

    Args:
        robot: robot name or Embodiment (its shipped decoder is used unless ``decoder`` is given).
        fps: input frame rate (frames per second).
        lookahead: L, input frames of delay: the robot frame of input frame n comes back from the push of frame
            n + L. 0 is allowed; accuracy grows with L up to the decoder's future context (7 model frames).
        skeleton: frames are [J, 3] joints of this skeleton (:data:`br_sdk.human.skeletons.JOINT_SKELETONS`).
        decoder: a :class:`~br_sdk.retargeting.decoder.Decoder` or bundle path (default: the robot's).
        calibration: keypoints [T, 18, 3] of the same person (e.g. a few seconds recorded before): the clip
            statistics come from them instead of the running medians.
        options: :class:`StreamOptions`.
        precision: of the decoder's networks (:data:`br_sdk.retargeting.decoder.PRECISIONS`).
    """
    emb = resolve_robot(robot)
    if decoder is None or not isinstance(decoder, Decoder):
        decoder = load_decoder(decoder or emb.name, emb, precision=precision)
    if decoder.robot.name != emb.name:
        raise StreamError(f"the decoder is for {decoder.robot.name!r}, not {emb.name!r}", field="decoder")
    return StreamSession(decoder, fps, lookahead, skeleton=skeleton, calibration=calibration, options=options)


def frames_to_motion(frames: list[RobotFrame], robot: Embodiment, fps: float) -> RobotMotion:
    """Robot frames (in order) → a :class:`~br_sdk.core.motion_types.RobotMotion` at ``fps``."""
    if not frames:
        raise StreamError("no robot frames to save", field="frames", fix="push at least one frame and flush")
    return RobotMotion(np.stack([f.root_pos for f in frames]), np.stack([f.root_quat for f in frames]),
                       np.stack([f.dof_pos for f in frames]), fps, robot.joint_names, robot.name, robot.spec_sha256)
