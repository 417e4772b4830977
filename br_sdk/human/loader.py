"""``load_motion``: any supported human-motion file → :class:`~br_sdk.core.motion_types.HumanMotion`.

Pipeline (BVH and joint ``.npz``): map the source joints to the 18 keypoints → scale to metres → Z-up →
check for NaN/inf (or fill gaps) → ground (lowest foot on z = 0) → resample to ``fps`` → foot contacts
(from the file, else :func:`~br_sdk.human.contacts.detect_contacts`).

A keypoints ``.npz`` is returned as stored (no scaling, axis change or grounding unless asked for); only
NaN/inf checks, optional resampling and contact detection apply.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from br_sdk.core.errors import MotionError
from br_sdk.core.keypoints import KEYPOINT_INDEX
from br_sdk.core.motion_types import HumanMotion, check_motion_size
from br_sdk.human.amass import is_amass_npz, read_amass
from br_sdk.human.bvh import bvh_positions, parse_bvh
from br_sdk.human.contacts import detect_contacts
from br_sdk.human.humanml3d import HUMANML3D_FPS, read_humanml3d_npy
from br_sdk.human.measure import estimate_standing_height
from br_sdk.human.npz import (
    MAX_VALUES_PER_FRAME,
    RawNpzMotion,
    npy_header,
    read_motion_npz,
    read_npz_header,
    y_up_to_z_up,
)
from br_sdk.human.skeletons import BVH_SKELETONS, apply_bvh_map, detect_bvh_skeleton, resolve_bvh_map
from br_sdk.human.video import DEFAULT_HEIGHT_M, load_video

UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.056444}
"""Metres per file unit. ``cmu`` is the CMU ASF length unit (1/0.45 inch = 0.056444 m)."""

_UNIT_ALIASES = {"meter": "m", "metre": "m", "meters": "m", "metres": "m", "in": "inch", "inches": "inch",
                 "centimeter": "cm", "centimetre": "cm", "millimeter": "mm", "millimetre": "mm"}

TYPICAL_HEIGHT_M = 1.70
PLAUSIBLE_HEIGHT_M = (1.0, 2.4)
"""Unit detection picks the unit whose implied standing height is closest (in log scale) to 1.70 m and
rejects the file when that height is outside 1.0–2.4 m (pass ``units=`` to override); whatever the units, the height
must then be within :data:`BODY_HEIGHT_M`."""

BVH_EXTENSIONS = (".bvh",)
NPZ_EXTENSIONS = (".npz",)
NPY_EXTENSIONS = (".npy",)
VIDEO_EXTENSIONS = (".mp4", ".mov", ".avi", ".mkv", ".webm")


def resolve_units(units: str | float) -> tuple[str, float]:
    """``"cm"`` → ``("cm", 0.01)``; a number is metres per unit. Raises MotionError for unknown names."""
    if isinstance(units, int | float) and not isinstance(units, bool):
        if not (math.isfinite(units) and units > 0):
            raise MotionError(f"units must be a positive number of metres per unit, got {units}", field="units")
        return f"{float(units):g} m", float(units)
    key = _UNIT_ALIASES.get(str(units).lower(), str(units).lower())
    if key not in UNITS:
        raise MotionError(f"unknown units {units!r}", field="units",
                          fix=f"use one of {', '.join(UNITS)} or a number of metres per unit")
    return key, UNITS[key]


def detect_units(height_in_units: float, *, file: str | Path | None = None) -> tuple[str, float]:
    """Pick the unit of :data:`UNITS` whose implied height is closest to 1.70 m (log scale)."""
    if not (math.isfinite(height_in_units) and height_in_units > 0):
        raise MotionError("cannot estimate the body size (zero-length legs or trunk)", file=file, field="units",
                          fix="pass units= (m, cm, mm, inch, cmu or metres per unit)")
    name = min(UNITS, key=lambda u: abs(math.log(height_in_units * UNITS[u] / TYPICAL_HEIGHT_M)))
    implied = height_in_units * UNITS[name]
    lo, hi = PLAUSIBLE_HEIGHT_M
    if not lo <= implied <= hi:
        raise MotionError(f"cannot tell the units: the closest guess ({name}) gives a {implied:.2f} m tall person",
                          file=file, field="units", fix="pass units= (m, cm, mm, inch, cmu or metres per unit)")
    return name, UNITS[name]


BODY_HEIGHT_M = (0.5, 2.5)
"""After unit conversion, every BVH / ``.npz`` / ``.npy`` motion must imply a standing height in this range (a small
humanoid to a tall adult), whatever the units were (detected, given or metres by default): otherwise it is refused,
naming the ``--units`` that makes it a body of that size when one of :data:`UNITS` does."""

MAX_COORD_M = 1e5
"""Largest magnitude (metres, after unit conversion) a keypoint coordinate may have (100 km from the origin)."""


def check_body_size(keypoints: np.ndarray, scale: float = 1.0, *, file: str | Path | None = None,
                    field: str = "keypoints", units: str = "m") -> float:
    """Refuse keypoints [T, 18, 3] (metres, after conversion by ``scale`` metres per file unit) whose implied standing
    height (:func:`~br_sdk.human.measure.estimate_standing_height` over the finite frames) is outside
    :data:`BODY_HEIGHT_M`; the error names the unit of :data:`UNITS` that would make it plausible, if any.

    Returns:
        The standing height, metres (NaN when no frame is finite: the NaN policy reports those).
    """
    kp = np.asarray(keypoints)
    finite = kp[np.isfinite(kp).all(axis=(1, 2))]
    if not len(finite):
        return float("nan")
    with np.errstate(over="ignore", invalid="ignore"):
        height = estimate_standing_height(finite)
    lo, hi = BODY_HEIGHT_M
    if math.isfinite(height) and lo <= height <= hi:
        return height
    if not (math.isfinite(height) and height > 0):
        raise MotionError("cannot estimate the body size (zero-length legs or trunk)", file=file, field=field,
                          fix="check the file holds one person's motion with the 18 keypoints apart")
    in_file_units = height / scale
    fits = [u for u in UNITS if lo <= in_file_units * UNITS[u] <= hi]
    shown = f"{height:.3g} m"
    if fits:
        best = min(fits, key=lambda u: abs(math.log(in_file_units * UNITS[u] / TYPICAL_HEIGHT_M)))
        fix = f"pass --units {best} (units='{best}'): it makes a {in_file_units * UNITS[best]:.2f} m tall body"
        raise MotionError(f"read as {units}, the motion implies a {shown} tall body (expected {lo:g}-{hi:g} m)",
                          file=file, field=field, fix=fix)
    raise MotionError(f"read as {units}, the motion implies a {shown} tall body (expected {lo:g}-{hi:g} m) and no "
                      f"unit of {', '.join(UNITS)} makes it one", file=file, field=field,
                      fix="check the file holds one person's motion, or pass --units as metres per file unit")


def nonfinite_frames(keypoints: np.ndarray) -> np.ndarray:
    """Indices of frames with any NaN/inf value."""
    return np.flatnonzero(~np.isfinite(keypoints).all(axis=(1, 2)))


def fill_nonfinite(keypoints: np.ndarray, *, file: str | Path | None = None) -> tuple[np.ndarray, int]:
    """Linearly interpolate NaN/inf values over time, per keypoint coordinate (ends hold the nearest value).

    Returns:
        (filled [T, 18, 3] float64, number of frames that had any non-finite value).

    Raises:
        MotionError: a keypoint coordinate is non-finite in every frame.
    """
    kp = np.array(keypoints, dtype=np.float64)
    bad = nonfinite_frames(kp)
    if len(bad) == 0:
        return kp, 0
    t = np.arange(len(kp))
    flat = kp.reshape(len(kp), -1)
    for c in range(flat.shape[1]):
        ok = np.isfinite(flat[:, c])
        if ok.all():
            continue
        if not ok.any():
            raise MotionError(f"keypoint {c // 3} is NaN/inf in every frame; nothing to interpolate from",
                              file=file, field="keypoints", fix="drop the clip or re-export it")
        flat[~ok, c] = np.interp(t[~ok], t[ok], flat[ok, c])
    return flat.reshape(kp.shape), len(bad)


def check_finite(keypoints: np.ndarray, fill_gaps: bool, *, file: str | Path | None,
                 field: str) -> tuple[np.ndarray, int]:
    """NaN/inf policy: error (default) naming the file and the frame count, or fill (``fill_gaps=True``)."""
    bad = nonfinite_frames(keypoints)
    if len(bad) and not fill_gaps:
        raise MotionError(f"{len(bad)} of {len(keypoints)} frames contain NaN or inf (first: frame {bad[0]})",
                          file=file, field=field, fix="pass --fill-gaps (API: fill_gaps=True) to interpolate them")
    if len(bad):
        return fill_nonfinite(keypoints, file=file)
    return np.asarray(keypoints, dtype=np.float64), 0


def ground_offset(keypoints: np.ndarray) -> float:
    """Height of the ground under a Z-up motion: the typical height of the lowest foot keypoint when it is down.

    ``m_t`` = min over the two foot keypoints of z at frame t; ground = median of the ``m_t`` within 3 cm of
    their 1st percentile (robust to a few glitch frames and to clips that spend time in the air).
    """
    kp = np.asarray(keypoints)
    if len(kp) == 0:
        return 0.0
    m = kp[:, [KEYPOINT_INDEX["left_foot"], KEYPOINT_INDEX["right_foot"]], 2].min(axis=1)
    low = np.percentile(m, 1)
    return float(np.median(m[m <= low + 0.03]))


MAX_GROUND_TILT_DEG = 3.0


def level_ground(keypoints: np.ndarray, fps: float) -> tuple[np.ndarray, float]:
    """Rotate a grounded Z-up motion so that its floor is level.

    Fits a plane ``z = a + b·x + c·y`` to the foot keypoints on detected contact frames (least squares, three
    passes keeping points within 3 cm of the plane). Applied only when there are ≥ 20 such points spread over
    ≥ 0.5 m and the tilt is below :data:`MAX_GROUND_TILT_DEG`; the rotation is about the horizontal axis through
    the points' centroid. Returns (keypoints, tilt in degrees that was removed, 0.0 when none).
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    c = detect_contacts(kp, fps)
    feet = [KEYPOINT_INDEX["left_foot"], KEYPOINT_INDEX["right_foot"]]
    pts = np.concatenate([kp[c[:, s], feet[s]] for s in range(2)], axis=0)
    if len(pts) < 20 or np.ptp(pts[:, :2], axis=0).max() < 0.5:
        return kp, 0.0
    keep = np.ones(len(pts), dtype=bool)
    coef = np.zeros(3)
    for _ in range(3):
        a = np.c_[np.ones(keep.sum()), pts[keep, 0], pts[keep, 1]]
        coef = np.linalg.lstsq(a, pts[keep, 2], rcond=None)[0]
        res = pts[:, 2] - (coef[0] + coef[1] * pts[:, 0] + coef[2] * pts[:, 1])
        keep = np.abs(res) < 0.03
        if keep.sum() < 20:
            return kp, 0.0
    normal = np.array([-coef[1], -coef[2], 1.0])
    normal /= np.linalg.norm(normal)
    tilt = math.degrees(math.acos(float(np.clip(normal[2], -1.0, 1.0))))
    if tilt < 1e-3 or tilt > MAX_GROUND_TILT_DEG:
        return kp, 0.0
    axis = np.cross(normal, [0.0, 0.0, 1.0])
    axis /= np.linalg.norm(axis)
    ang = math.radians(tilt)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + math.sin(ang) * k + (1 - math.cos(ang)) * (k @ k)
    centre = pts[keep].mean(axis=0)
    return (kp - centre) @ rot.T + centre, tilt


def drop_rest_frame(keypoints: np.ndarray) -> tuple[np.ndarray, bool]:
    """Drop a leading reference pose (some BVH exports store the rest/T-pose as frame 0).

    Frame 0 is dropped when its mean keypoint distance to frame 1 exceeds 5 cm and 20× the median of the
    following frame-to-frame distances.
    """
    kp = np.asarray(keypoints)
    if len(kp) < 4:
        return kp, False
    step = np.linalg.norm(np.diff(kp, axis=0), axis=-1).mean(axis=1)
    if not np.isfinite(step[0]):
        return kp, False
    rest = np.median(step[1:])
    if step[0] > 0.05 and step[0] > 20 * rest:
        return kp[1:], True
    return kp, False


def resample(keypoints: np.ndarray, fps_in: float, fps_out: float,
             contacts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Resample [T, 18, 3] from ``fps_in`` to ``fps_out`` (linear in position; contacts nearest frame).

    Output frames are at ``k / fps_out`` for ``k = 0 … floor((T − 1) · fps_out / fps_in + 1e-9)``: the output never
    extrapolates past the last input frame.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    t_in = len(kp)
    if t_in == 0 or math.isclose(fps_in, fps_out, rel_tol=1e-9):
        return kp, contacts
    n_out = math.floor((t_in - 1) * fps_out / fps_in + 1e-9) + 1
    u = np.arange(n_out) * (fps_in / fps_out)  # fractional input frame index
    i0 = np.clip(np.floor(u).astype(int), 0, t_in - 1)
    i1 = np.minimum(i0 + 1, t_in - 1)
    w = (u - i0)[:, None, None]
    out = (1.0 - w) * kp[i0] + w * kp[i1]
    new_contacts = None
    if contacts is not None:
        new_contacts = np.asarray(contacts)[np.clip(np.rint(u).astype(int), 0, t_in - 1)]
    return out, new_contacts


def _finish(kp: np.ndarray, src_fps: float, *, path: Path, fps: float | None, fill_gaps: bool, ground: bool,
            contacts: np.ndarray | None, meta: dict, field: str, root: np.ndarray | None = None,
            max_frames: int | None = None) -> HumanMotion:
    if root is not None:  # the source root joint rides along as a 19th point through every transform below
        kp = np.concatenate([kp, np.asarray(root, dtype=kp.dtype)[:, None]], axis=1)
    with np.errstate(invalid="ignore"):
        far = np.flatnonzero((np.isfinite(kp) & (np.abs(kp) > MAX_COORD_M)).any(axis=(1, 2)))
    if len(far):
        raise MotionError(f"{len(far)} frames have coordinates beyond {MAX_COORD_M:g} m (first: frame {far[0]})",
                          file=path, field=field, fix="check the units and the file")
    kp, filled = check_finite(kp, fill_gaps, file=path, field=field)
    if fill_gaps:
        meta["filled_frames"] = int(filled)
    if ground:
        off = ground_offset(kp)
        kp = kp.copy()
        kp[..., 2] -= off
        kp, tilt = level_ground(kp, src_fps)
        if tilt:
            off2 = ground_offset(kp)
            kp[..., 2] -= off2
            off += off2
        meta["ground_offset_m"] = off
        meta["ground_tilt_deg"] = tilt
    out_fps = src_fps
    if fps is not None:
        check_motion_size(len(kp), src_fps, out_fps=fps, max_frames=max_frames, file=path, field=field)
        kp, contacts = resample(kp, src_fps, float(fps), contacts)
        out_fps = float(fps)
    meta["source_fps"] = float(src_fps)
    if root is not None:
        kp, root = kp[:, :18], kp[:, 18].astype(np.float32)
    if contacts is None:
        contacts = detect_contacts(kp, out_fps)
        meta["contacts"] = "detected"
    else:
        meta["contacts"] = "file"
    return HumanMotion(keypoints=kp.astype(np.float32), fps=out_fps, contacts=contacts, name=path.stem, meta=meta,
                       root=root)


def load_bvh(path: str | Path, *, fps: float | None = None, units: str | float | None = None,
             fill_gaps: bool = False, up: str = "y", skeleton: str | None = None,
             ground: bool = True, max_frames: int | None = None) -> HumanMotion:
    """Load a BVH file as 18 keypoints (metres, Z-up, grounded).

    Args:
        path: ``.bvh`` file.
        fps: resample to this rate (default: the file's rate).
        units: file units (:data:`UNITS` name or metres per unit); default: detected from the body size.
        fill_gaps: interpolate NaN/inf frames instead of raising.
        up: the file's up axis, ``"y"`` (BVH convention) or ``"z"``.
        skeleton: a :data:`~br_sdk.human.skeletons.BVH_SKELETONS` name; default: detected from joint names.
        ground: shift z so the lowest foot keypoint is on z = 0.
        max_frames: the most frames the file may hold and the motion may have after resampling (default
            :data:`~br_sdk.core.motion_types.MAX_FRAMES`), checked from the header before the rows are read.

    The implied standing height must be within :data:`BODY_HEIGHT_M` whatever ``units`` is.
    ``motion.meta`` records source, skeleton, units, unit_scale, standing_height_m, ground_offset_m,
    source_fps and where the contacts came from.
    """
    path = Path(path)
    data = parse_bvh(path, max_frames=max_frames)
    if data.num_frames == 0:
        raise MotionError("the file has no frames", file=path, field="MOTION", fix="export at least one frame")
    check_motion_size(data.num_frames, data.fps, out_fps=fps, max_frames=max_frames, file=path, field="Frames",
                      fps_field="Frame Time")
    names = data.names
    if skeleton is None:
        sk = detect_bvh_skeleton(names)
    elif skeleton in BVH_SKELETONS:
        sk = BVH_SKELETONS[skeleton]
    else:
        raise MotionError(f"unknown BVH skeleton {skeleton!r}", file=path, field="skeleton",
                          fix=f"use one of {', '.join(BVH_SKELETONS)}")
    mapping = resolve_bvh_map(names, sk, file=str(path))
    positions = bvh_positions(data)
    kp = apply_bvh_map(positions, mapping)
    root = positions[:, int(mapping[KEYPOINT_INDEX["pelvis"]])]  # the pelvis keypoint's own joint (e.g. Hips)
    if up not in ("y", "z"):
        raise MotionError(f"unknown up axis {up!r}", file=path, field="up", fix="use 'y' or 'z'")
    if up == "y":
        kp = y_up_to_z_up(kp)
        root = y_up_to_z_up(root)
    finite = kp[np.isfinite(kp).all(axis=(1, 2))]
    height_units = estimate_standing_height(finite) if len(finite) else float("nan")
    if units is None:
        unit_name, scale = detect_units(height_units, file=path)
    else:
        unit_name, scale = resolve_units(units)
    kp = kp * scale
    root = root * scale
    check_body_size(kp, scale, file=path, field="units", units=unit_name)
    kp, dropped = drop_rest_frame(kp)
    root = root[1:] if dropped else root
    meta = {"source": str(path), "format": "bvh", "dropped_rest_frame": dropped, "skeleton": sk.name,
            "units": unit_name, "unit_scale": scale,
            "standing_height_m": float(height_units * scale), "up": up}
    return _finish(kp, data.fps, path=path, fps=fps, fill_gaps=fill_gaps, ground=ground, contacts=None,
                   meta=meta, field="MOTION", root=root, max_frames=max_frames)


def load_npz(path: str | Path, *, fps: float | None = None, units: str | float | None = None,
             fill_gaps: bool = False, up: str | None = None, ground: bool | None = None,
             body_model: str | Path | None = None, max_frames: int | None = None) -> HumanMotion:
    """Load a motion ``.npz`` (layouts in :mod:`br_sdk.human.npz`; AMASS parameters in :mod:`br_sdk.human.amass`).

    ``keypoints`` layout: returned as stored unless ``units``, ``up``, ``ground`` or ``fps`` ask otherwise.
    ``joints`` layout: metres unless ``units`` says otherwise (checked: the implied standing height must be within
    :data:`BODY_HEIGHT_M`, as for every layout), Z-up unless ``up``/the file say ``"y"``, grounded by default. An
    AMASS file (``poses``, ``trans``, ...) becomes joints through the body model in ``body_model`` (or
    ``$BR_SDK_BODY_MODELS``).

    Sizes and the rate are checked from the arrays' headers before any is read
    (:func:`~br_sdk.human.npz.read_npz_header`, ``max_frames``); every layout's implied standing height must be
    within :data:`BODY_HEIGHT_M` after ``units``.
    """
    path = Path(path)
    header = read_npz_header(path, max_frames=max_frames)
    src_fps = header.fps if header.fps is not None else fps
    if header.frames is not None and src_fps is not None:
        check_motion_size(header.frames, src_fps, out_fps=fps, max_frames=max_frames, file=path,
                          field=next(k for k in ("keypoints", "joints", "poses") if k in header.shapes),
                          fps_field=header.fps_key or "fps")
    if is_amass_npz(header.names):
        raw = read_amass(path, body_model_dir=body_model, up=up)
    else:
        raw = read_motion_npz(path, up=up, max_frames=max_frames)
    return _load_raw(raw, path, "npz", fps=fps, units=units, fill_gaps=fill_gaps, ground=ground,
                     max_frames=max_frames)


def load_humanml3d(path: str | Path, *, fps: float | None = None, units: str | float | None = None,
                   fill_gaps: bool = False, up: str | None = None, ground: bool | None = None,
                   max_frames: int | None = None) -> HumanMotion:
    """Load a HumanML3D-layout joints ``.npy`` (:mod:`br_sdk.human.humanml3d`): metres, HumanML3D's frame unless
    ``up`` says otherwise, grounded by default. The file has no rate: ``fps`` is its rate, default 20."""
    path = Path(path)
    shape, _ = npy_header(path)
    if shape:  # the reader refuses scalars, naming the shape
        check_motion_size(shape[0], HUMANML3D_FPS if fps is None else fps, max_frames=max_frames, file=path,
                          field="shape")
        if math.prod(shape[1:]) > MAX_VALUES_PER_FRAME:
            raise MotionError(f"expected joints [T, 22, 3], got {list(shape)}", file=path, field="shape",
                              fix="a HumanML3D joints .npy holds SMPL's 22 body joints per frame")
    raw = read_humanml3d_npy(path, up=up)
    return _load_raw(raw, path, "humanml3d", fps=fps, units=units, fill_gaps=fill_gaps, ground=ground,
                     default_fps=HUMANML3D_FPS, max_frames=max_frames)


def _load_raw(raw: RawNpzMotion, path: Path, fmt: str, *, fps: float | None, units: str | float | None,
              fill_gaps: bool, ground: bool | None, default_fps: float | None = None,
              max_frames: int | None = None) -> HumanMotion:
    """The shared part of :func:`load_npz` and :func:`load_humanml3d`: units, body-size check, grounding, rate."""
    meta = {"source": str(path), "format": fmt, "layout": raw.layout, **raw.meta}
    kp = raw.keypoints
    if len(kp) == 0:
        raise MotionError("the motion has no frames", file=path, field=raw.layout)
    src_fps = raw.fps if raw.fps is not None else fps if fps is not None else default_fps
    if src_fps is None:
        raise MotionError("no frame rate", file=path, field="fps", fix="add an 'fps' entry or pass fps=")
    check_motion_size(len(kp), float(src_fps), out_fps=fps, max_frames=max_frames, file=path, field=raw.layout)
    root = raw.root
    unit_name, scale = resolve_units(units) if units is not None else ("m", 1.0)
    if units is not None:
        meta["units"] = unit_name
        kp = kp * scale
        root = None if root is None else root * scale
    height = check_body_size(kp, scale, file=path, field=raw.layout, units=unit_name)
    if raw.layout == "joints":
        meta["standing_height_m"] = float(height)
    do_ground = (raw.layout == "joints") if ground is None else ground
    return _finish(kp, float(src_fps), path=path, fps=fps, fill_gaps=fill_gaps, ground=do_ground,
                   contacts=raw.contacts, meta=meta, field=raw.layout, root=root, max_frames=max_frames)


def load_motion(path: str | Path, *, fps: float | None = None, units: str | float | None = None,
                fill_gaps: bool = False, up: str | None = None, skeleton: str | None = None,
                ground: bool | None = None, body_model: str | Path | None = None,
                height: float | None = None, max_frames: int | None = None) -> HumanMotion:
    """Load human motion from ``.bvh``, ``.npz`` (keypoints, joints or AMASS parameters), HumanML3D ``.npy`` or video.

    Args:
        path: the file.
        fps: output frame rate (resampled linearly); default: the file's.
        units: source units (``m``, ``cm``, ``mm``, ``inch``, ``cmu`` or metres per unit). BVH default: detected
            from the body size; ``.npz`` default: as stored (metres).
        fill_gaps: interpolate NaN/inf frames linearly (count in ``meta["filled_frames"]``); default: raise
            MotionError naming the file and the number of bad frames.
        up: source up axis (``"y"``, ``"z"`` or ``"humanml3d"``). BVH default ``"y"``; joints ``.npz`` default: the
            file's ``up`` entry, else ``"humanml3d"`` for skeleton ``smpl22`` and ``"z"`` otherwise (AMASS);
            HumanML3D ``.npy`` default ``"humanml3d"``; keypoints ``.npz`` default: as stored.
        skeleton: BVH skeleton family (default: detected from the joint names).
        ground: put the lowest foot on z = 0 (default: yes for BVH and joints, no for keypoints).
        body_model: AMASS only: the folder (or file) of the SMPL-H / SMPL-X body model; default
            ``$BR_SDK_BODY_MODELS`` (:mod:`br_sdk.human.amass`).
        height: video only: the person's height in metres (default 1.70; :func:`br_sdk.human.video.load_video`).
        max_frames: the most frames the file may hold and the motion may have after resampling; also bounds the
            duration to ``max_frames / 30`` s (default :data:`~br_sdk.core.motion_types.MAX_FRAMES`, 2 h at
            30 fps). Checked from the file's header before its frames are read; rates must be within
            :data:`~br_sdk.core.motion_types.FPS_RANGE`.

    A file without a frame rate (HumanML3D ``.npy``: 20 fps by default) takes ``fps`` as its rate.

    Returns:
        HumanMotion with keypoints float32 [T, 18, 3] metres Z-up, fps, contacts bool [T, 2].

    Raises:
        MotionError: unsupported file type or any problem with the file (one line: file, field, fix).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if not path.exists():
        raise MotionError("no such file", file=path, fix="check the path")
    check_motion_size(0, 30.0, out_fps=fps, max_frames=max_frames, file=path)  # the arguments themselves
    if suffix in BVH_EXTENSIONS:
        return load_bvh(path, fps=fps, units=units, fill_gaps=fill_gaps, up=up or "y", skeleton=skeleton,
                        ground=True if ground is None else ground, max_frames=max_frames)
    if suffix in NPZ_EXTENSIONS:
        return load_npz(path, fps=fps, units=units, fill_gaps=fill_gaps, up=up, ground=ground, body_model=body_model,
                        max_frames=max_frames)
    if suffix in NPY_EXTENSIONS:
        return load_humanml3d(path, fps=fps, units=units, fill_gaps=fill_gaps, up=up, ground=ground,
                              max_frames=max_frames)
    if suffix in VIDEO_EXTENSIONS:  # one person, MediaPipe Pose (br-sdk[video], br_sdk.human.video)
        motion = load_video(path, fps=fps, height=DEFAULT_HEIGHT_M if height is None else height)
        check_motion_size(motion.num_frames, motion.fps, max_frames=max_frames, file=path)
        return motion
    raise MotionError(f"unsupported motion file type {suffix or '(none)'!r}", file=path,
                      fix="use .bvh, .npz (keypoints, joints + skeleton, AMASS), HumanML3D .npy or a video")


def load_human_motion(motion: HumanMotion | str | Path, units: str | float | None = None,
                      fps: float | None = None, height: float | None = None,
                      max_frames: int | None = None, fill_gaps: bool = False,
                      body_model: str | Path | None = None) -> HumanMotion:
    """A HumanMotion as is, or loaded from a path (:func:`load_motion`, with ``units`` and ``fps`` when given: ``fps``
    is the rate of a file that has none, such as a HumanML3D ``.npy``, and the output rate of the others; ``height``
    the person's in a video, m; ``max_frames`` the size limit, :data:`~br_sdk.core.motion_types.MAX_FRAMES`;
    ``fill_gaps`` interpolates NaN/inf frames instead of refusing them; ``body_model`` the SMPL-H / SMPL-X folder
    of AMASS files, default ``$BR_SDK_BODY_MODELS``)."""
    if isinstance(motion, HumanMotion):
        return motion
    return load_motion(Path(motion), units=units, fps=fps, height=height, max_frames=max_frames, fill_gaps=fill_gaps,
                       body_model=body_model)
