"""Human motion ``.npz`` files (docs/design.md §7).

Two layouts are read:

- ``keypoints`` float [T, 18, 3] (metres, Z-up, the shared keypoint order) and ``fps``;
- ``joints`` float [T, J, 3] with ``skeleton`` in :data:`~br_sdk.human.skeletons.JOINT_SKELETONS`
  (``smpl22``, ``smpl24``, ``smplh52``, ``smplx55``) and ``fps`` (``mocap_framerate`` is accepted too, as in AMASS).
  Joint positions are metres; the up axis comes from the ``up`` argument, else an ``up`` entry in the file
  (``"z"``, ``"y"`` or ``"humanml3d"``), else ``"humanml3d"`` for ``smpl22`` (HumanML3D's joint set and frame,
  :func:`humanml3d_to_z_up`) and ``"z"`` for the others (AMASS joint positions are Z-up; SMPL's canonical frame and
  most SMPL-estimation outputs are Y-up — pass ``up="y"`` for those).

Both may carry ``contacts`` bool [T, 2] (left, right). Files are read with ``allow_pickle=False``.
Writing (:func:`save_motion_npz`) produces the ``keypoints`` layout atomically.
"""
from __future__ import annotations

import io
import math
import tokenize
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from br_sdk.core.errors import MotionError
from br_sdk.core.io import atomic_write_bytes, open_npz
from br_sdk.core.keypoints import KEYPOINTS
from br_sdk.core.motion_types import MAX_FRAMES, HumanMotion
from br_sdk.human.skeletons import HAND_FROM_FOREARM, JOINT_SKELETONS, extrapolate_hand, pelvis_at_hip_centre

UP_AXES = ("z", "y", "humanml3d")
"""Source frames: Z-up, Y-up (a +90° rotation about x from Z-up), or HumanML3D's (:func:`humanml3d_to_z_up`)."""


@dataclass
class RawNpzMotion:
    """What a motion ``.npz`` holds, mapped to the 18 keypoints but not yet post-processed.

    Attributes:
        keypoints: float64 [T, 18, 3] in file units, Z-up (converted from Y-up when ``up == "y"``).
        fps: the file's frame rate, or None when it has none.
        contacts: bool [T, 2] or None.
        layout: ``"keypoints"`` or ``"joints"``.
        meta: skeleton, up axis, ...
        root: float64 [T, 3] the source's pelvis/root joint (``joints``: the layout's pelvis joint, SMPL 0;
            ``keypoints``: an optional ``root`` entry), or None.
    """

    keypoints: np.ndarray
    fps: float | None
    contacts: np.ndarray | None
    layout: str
    meta: dict = field(default_factory=dict)
    root: np.ndarray | None = None


def y_up_to_z_up(points: np.ndarray) -> np.ndarray:
    """Rotate Y-up coordinates to Z-up: (x, y, z) → (x, −z, y).

    A proper rotation (+90° about x, det = +1), so handedness and left/right are preserved; a Y-up forward
    axis +z becomes −y.
    """
    p = np.asarray(points)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def humanml3d_to_z_up(points: np.ndarray) -> np.ndarray:
    """HumanML3D's frame → Z-up: (x, y, z) → (−x, z, y).

    HumanML3D builds its joints from AMASS (Z-up) by ``joints @ [[1, 0, 0], [0, 0, 1], [0, 1, 0]]`` (swap y and z:
    Y-up, a reflection) and then ``x *= −1`` (a second reflection), so AMASS (x, y, z) becomes (−x, z, y): a proper
    rotation (180° about (0, 1, 1)/√2), left and right preserved. The map is its own inverse.
    """
    p = np.asarray(points)
    return np.stack([-p[..., 0], p[..., 2], p[..., 1]], axis=-1)


z_up_to_humanml3d = humanml3d_to_z_up
"""Z-up → HumanML3D's frame: the same map (it is its own inverse)."""


def to_z_up(points: np.ndarray, up: str | None) -> np.ndarray:
    """Points in the source frame ``up`` (:data:`UP_AXES`; None = Z-up) → Z-up."""
    if up == "y":
        return y_up_to_z_up(points)
    if up == "humanml3d":
        return humanml3d_to_z_up(points)
    return np.asarray(points)


def joints_to_keypoints(joints: np.ndarray, skeleton: str, *, file: str | Path | None = None) -> np.ndarray:
    """[T, J, 3] joint positions in a known layout → [T, 18, 3] keypoints (same units and axes).

    Raises:
        MotionError: unknown skeleton (lists the known ones) or J not matching it.
    """
    if skeleton not in JOINT_SKELETONS:
        raise MotionError(f"unknown skeleton {skeleton!r}", file=file, field="skeleton",
                          fix=f"use one of {', '.join(JOINT_SKELETONS)}, or save 18 'keypoints' instead")
    sk = JOINT_SKELETONS[skeleton]
    joints = np.asarray(joints)
    if joints.ndim != 3 or joints.shape[1:] != (sk.num_joints, 3):
        raise MotionError(f"joints must have shape [T, {sk.num_joints}, 3] for skeleton {skeleton}, got "
                          f"{list(joints.shape)}", file=file, field="joints",
                          fix="check the skeleton name matches the joint array")
    kp = joints[:, [max(i, 0) for i in sk.indices], :].copy()
    for k, i in enumerate(sk.indices):
        if i == HAND_FROM_FOREARM:
            kp[:, k] = extrapolate_hand(kp, KEYPOINTS[k].split("_")[0])
    return pelvis_at_hip_centre(kp)


TIME_ARRAYS = ("keypoints", "joints", "root", "contacts", "poses", "trans")
"""Arrays with one row per frame that the readers load (checked from their headers first)."""
SMALL_ARRAYS = ("fps", "mocap_framerate", "mocap_frame_rate", "up", "skeleton", "name", "gender",
                "surface_model_type", "betas")
"""Small entries the readers load (at most :data:`MAX_SMALL_VALUES` values of at most :data:`MAX_ITEM_BYTES`)."""
FPS_KEYS = ("fps", "mocap_framerate", "mocap_frame_rate")
MAX_VALUES_PER_FRAME = 512
"""Most values one frame of a time array may hold (SMPL-X ``poses`` hold 165)."""
MAX_SMALL_VALUES = 1024
MAX_ITEM_BYTES = 4096
REAL_KINDS = "fiu"
DAMAGED = (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)
"""What reading a damaged or foreign archive raises (bad CRC, truncated or corrupt compressed data, ...)."""


@dataclass
class NpzHeader:
    """What an ``.npz`` holds, read from the archive's directory and each loaded array's ``.npy`` header only.

    Attributes:
        names: the array names.
        shapes: name → shape, for the entries of :data:`TIME_ARRAYS` and :data:`SMALL_ARRAYS` present.
        dtypes: name → dtype, for the same entries.
        frames: the first axis of the layout's main array (``keypoints``, ``joints`` or ``poses``), or None.
        fps: the file's rate (first of :data:`FPS_KEYS`), checked to be one positive finite real number, or None.
        fps_key: which entry it came from, or None.
    """

    names: set[str]
    shapes: dict[str, tuple[int, ...]]
    dtypes: dict[str, np.dtype]
    frames: int | None
    fps: float | None
    fps_key: str | None = None


def _read_header(f) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) from an open ``.npy`` stream positioned at its start; ValueError when it is not one."""
    version = np.lib.format.read_magic(f)
    try:
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"unsupported .npy format version {version}")
    except (SyntaxError, TypeError, KeyError, tokenize.TokenError) as e:  # numpy parses the header as a literal
        raise ValueError(f"broken .npy header ({type(e).__name__})") from None
    return tuple(int(n) for n in shape), dtype


def _member_header(zf: zipfile.ZipFile, member: str, path: Path) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype from the ``.npy`` header of one archive member, without reading its data."""
    try:
        with zf.open(member) as f:
            return _read_header(f)
    except (*DAMAGED, RuntimeError, NotImplementedError) as e:
        raise MotionError(f"cannot read the array header ({e})", file=path, field=member.removesuffix(".npy"),
                          fix="save the arrays with numpy.savez") from None


def npy_header(path: str | Path) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of a ``.npy`` file from its header alone.

    Raises:
        MotionError: unreadable file or header.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            return _read_header(f)
    except (ValueError, OSError, EOFError) as e:
        raise MotionError(f"cannot read the .npy header ({e})", file=path, fix="save the array with numpy.save"
                          ) from None


def read_npz_header(path: str | Path, *, max_frames: int | None = None) -> NpzHeader:
    """Check an ``.npz``'s loaded entries from their headers, before any array is read.

    The time arrays (:data:`TIME_ARRAYS`) must be real numbers with at most ``max_frames`` rows (default
    :data:`~br_sdk.core.motion_types.MAX_FRAMES`) of at most :data:`MAX_VALUES_PER_FRAME` values; ``keypoints``,
    ``joints``, ``root``, ``poses`` and ``trans`` floats; the small entries bounded; the rate one positive finite
    real number (read last, a few bytes).

    Raises:
        MotionError: not an npz, an entry of the wrong kind or size, a bad rate.
    """
    path = Path(path)
    limit = MAX_FRAMES if max_frames is None else max_frames
    try:
        zf = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile, ValueError) as e:
        raise MotionError(f"not an npz archive ({e})", file=path,
                          fix="a motion npz holds 'keypoints' + 'fps' or 'joints' + 'skeleton' + 'fps' "
                              "(numpy.savez)") from None
    shapes: dict[str, tuple[int, ...]] = {}
    dtypes: dict[str, np.dtype] = {}
    with zf:
        members = {m.removesuffix(".npy"): m for m in zf.namelist() if m.endswith(".npy")}
        for name in (*TIME_ARRAYS, *SMALL_ARRAYS):
            if name not in members:
                continue
            shape, dtype = _member_header(zf, members[name], path)
            shapes[name], dtypes[name] = shape, dtype
            if any(n < 0 for n in shape):
                raise MotionError(f"negative array shape {list(shape)}", file=path, field=name,
                                  fix="save the arrays with numpy.savez")
            values = math.prod(shape)
            if dtype.hasobject:
                raise MotionError("holds Python objects, which are never unpickled", file=path, field=name,
                                  fix="save plain numeric or string arrays")
            if name in TIME_ARRAYS:
                if not shape:
                    raise MotionError("must have one row per frame, got a scalar", file=path, field=name,
                                      fix="an array [T, ...] with time first")
                per_frame = math.prod(shape[1:])
                if shape[0] > limit:
                    raise MotionError(f"{shape[0]} frames exceed the limit of {limit}", file=path, field=name,
                                      fix=f"pass --max-frames {shape[0]} (max_frames={shape[0]}) if the file is "
                                          "meant to be that long, or trim it")
                if per_frame > MAX_VALUES_PER_FRAME:
                    raise MotionError(f"{per_frame} values a frame (shape {list(shape)}) is not a motion array",
                                      file=path, field=name, fix="store [T, 18, 3] keypoints or [T, J, 3] joints")
                kinds = "biuf" if name == "contacts" else "f"
                if dtype.kind not in kinds:
                    what = "booleans or numbers" if name == "contacts" else "floating-point numbers (real)"
                    raise MotionError(f"must hold {what}, got dtype {dtype}", file=path, field=name,
                                      fix="save float32 (or float64) values" if name != "contacts"
                                      else "save bool [T, 2]")
            elif values > MAX_SMALL_VALUES or dtype.itemsize > MAX_ITEM_BYTES:
                raise MotionError(f"too large for a {name!r} entry (shape {list(shape)}, dtype {dtype})", file=path,
                                  field=name, fix="a scalar or a short array")
        fps = fps_key = None
        for key in FPS_KEYS:
            if key not in shapes:
                continue
            fps_key = key
            if dtypes[key].kind not in REAL_KINDS or dtypes[key].kind == "b" or math.prod(shapes[key]) != 1:
                raise MotionError(f"must be one positive number (frames per second), got shape "
                                  f"{list(shapes[key])} of {dtypes[key]}", file=path, field=key,
                                  fix=f"save {key}=30.0 (a scalar)")
            with zf.open(members[key]) as f:
                try:
                    fps = float(np.lib.format.read_array(f, allow_pickle=False).reshape(-1)[0])
                except DAMAGED as e:
                    raise MotionError(f"cannot read ({e})", file=path, field=key,
                                      fix="the file is damaged; save it again") from None
            if not (math.isfinite(fps) and fps > 0):
                raise MotionError(f"must be a positive finite number of frames per second, got {fps}", file=path,
                                  field=key, fix=f"save {key}=30.0 (a scalar)")
            break
    main = next((k for k in ("keypoints", "joints", "poses") if k in shapes), None)
    return NpzHeader(names=set(members), shapes=shapes, dtypes=dtypes,
                     frames=shapes[main][0] if main is not None else None, fps=fps, fps_key=fps_key)


def _scalar_str(d: np.lib.npyio.NpzFile, key: str) -> str:
    return str(np.asarray(d[key]).reshape(-1)[0]) if np.asarray(d[key]).size else ""


def read_motion_npz(path: str | Path, *, up: str | None = None, max_frames: int | None = None) -> RawNpzMotion:
    """Read and map a motion ``.npz`` (layouts in the module docstring).

    Args:
        path: the file.
        up: ``"z"`` or ``"y"``; overrides the file's ``up`` entry. For the ``keypoints`` layout the default is
            no conversion (``keypoints`` are Z-up by contract).
        max_frames: the most frames the file may hold (:func:`read_npz_header`, checked before reading).

    Raises:
        MotionError: unreadable file, missing/ill-shaped arrays, unknown skeleton, bad fps or contacts.
    """
    path = Path(path)
    header = read_npz_header(path, max_frames=max_frames)
    d = open_npz(path, "motion npz", "a motion npz holds 'keypoints' + 'fps' or 'joints' + 'skeleton' + 'fps' "
                 "(numpy.savez)")
    with d:
        files = set(d.files)
        meta: dict = {}
        root = None
        if up is None and "up" in files:
            up = _scalar_str(d, "up").lower()
        if up is not None and up not in UP_AXES:
            raise MotionError(f"unknown up axis {up!r}", file=path, field="up", fix="use 'z', 'y' or 'humanml3d'")
        try:
            if "keypoints" in files:
                layout = "keypoints"
                kp = np.asarray(d["keypoints"], dtype=np.float64)
                if kp.ndim != 3 or kp.shape[1:] != (18, 3):
                    raise MotionError(f"keypoints must have shape [T, 18, 3], got {list(kp.shape)}", file=path,
                                      field="keypoints", fix="store the 18 keypoints in br_sdk.KEYPOINTS order")
                if "root" in files:
                    root = np.asarray(d["root"], dtype=np.float64)
                    if root.shape != (len(kp), 3):
                        raise MotionError(f"root must have shape [T, 3], got {list(root.shape)}", file=path,
                                          field="root", fix="one source root position per frame, or leave it out")
            elif "joints" in files:
                layout = "joints"
                if "skeleton" not in files:
                    raise MotionError("a 'joints' array needs a 'skeleton' entry", file=path, field="skeleton",
                                      fix=f"add skeleton= one of {', '.join(JOINT_SKELETONS)}")
                skeleton = _scalar_str(d, "skeleton").lower()
                joints = np.asarray(d["joints"], dtype=np.float64)
                kp = joints_to_keypoints(joints, skeleton, file=path)
                root = joints[:, JOINT_SKELETONS[skeleton].indices[0]]
                meta["skeleton"] = skeleton
                if up is None:
                    up = "humanml3d" if skeleton == "smpl22" else "z"
            else:
                raise MotionError("no 'keypoints' or 'joints' array", file=path, field="keypoints",
                                  fix="a motion npz holds 'keypoints' + 'fps' or 'joints' + 'skeleton' + 'fps'")
            fps = header.fps
            contacts = None
            if "contacts" in files:
                contacts = np.asarray(d["contacts"])
                if contacts.shape != (len(kp), 2):
                    raise MotionError(f"contacts must have shape [T, 2] = [{len(kp)}, 2], got "
                                      f"{list(contacts.shape)}", file=path, field="contacts",
                                      fix="one (left, right) pair per frame")
                contacts = contacts.astype(bool)
        except ValueError as e:  # e.g. a string where numbers are expected
            raise MotionError(f"bad array ({e})", file=path) from None
        except DAMAGED as e:  # a damaged member (bad CRC, truncated or corrupt compressed data)
            raise MotionError(f"cannot read an array ({e})", file=path, fix="the file is damaged; save it again"
                              ) from None
    kp = to_z_up(kp, up)
    root = None if root is None else to_z_up(root, up)
    meta["up"] = up or "z"
    return RawNpzMotion(keypoints=kp, fps=fps, contacts=contacts, layout=layout, meta=meta, root=root)


def save_motion_npz(motion: HumanMotion, path: str | Path) -> Path:
    """Write ``motion`` as a keypoints ``.npz`` atomically: ``keypoints`` float32 [T, 18, 3], ``fps`` float64,
    ``contacts`` bool [T, 2] and ``root`` float32 [T, 3] when present, ``name`` string."""
    buf = io.BytesIO()
    arrays: dict[str, np.ndarray] = {"keypoints": np.asarray(motion.keypoints, dtype=np.float32),
                                     "fps": np.float64(motion.fps), "name": np.array(motion.name)}
    if motion.contacts is not None:
        arrays["contacts"] = np.asarray(motion.contacts, dtype=bool)
    if motion.root is not None:
        arrays["root"] = np.asarray(motion.root, dtype=np.float32)
    np.savez(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())
