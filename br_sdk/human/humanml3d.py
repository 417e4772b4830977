"""HumanML3D / text-to-motion joint files: ``.npy`` [T, 22, 3].

HumanML3D's ``new_joints/*.npy`` (and what text-to-motion models write after recovering joint positions from the
263-dim features) hold SMPL's first 22 body joints in SMPL order (skeleton ``smpl22``), metres, in HumanML3D's
frame: Y-up, built from AMASS's Z-up joints by (x, y, z) → (−x, z, y)
(:func:`~br_sdk.human.npz.humanml3d_to_z_up`, its own inverse), at 20 fps. The files carry no frame rate: the
loader assumes :data:`HUMANML3D_FPS` unless told otherwise. Files are read with ``allow_pickle=False`` (the
pickled ``results.npy`` dictionaries some generators write are refused).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from br_sdk.core.errors import MotionError
from br_sdk.human.npz import UP_AXES, RawNpzMotion, joints_to_keypoints, to_z_up
from br_sdk.human.skeletons import JOINT_SKELETONS

HUMANML3D_FPS = 20.0
"""HumanML3D's frame rate (its AMASS clips are downsampled to 20 fps)."""

FEATURE_DIMS = (263, 251)
"""HumanML3D / KIT-ML feature-vector widths: not joint positions."""


def read_humanml3d_npy(path: str | Path, *, up: str | None = None) -> RawNpzMotion:
    """Read a HumanML3D-layout ``.npy`` ([T, 22, 3], or [T, 66] flattened) as 18 keypoints, Z-up.

    Args:
        path: the file.
        up: the source frame (:data:`~br_sdk.human.npz.UP_AXES`); default ``"humanml3d"``.

    Returns:
        RawNpzMotion with ``fps`` None (the file has none), ``layout`` ``"joints"``, ``root`` = SMPL joint 0.

    Raises:
        MotionError: unreadable or pickled file, a feature vector instead of joints, a shape other than [T, 22, 3].
    """
    path = Path(path)
    try:
        a = np.load(path, allow_pickle=False)
    except ValueError as e:
        if "pickle" in str(e).lower():
            raise MotionError("the .npy holds pickled Python objects, which are never loaded", file=path,
                              fix="save the joint positions alone: numpy.save(path, joints) with joints [T, 22, 3]"
                              ) from None
        raise MotionError(f"cannot read .npy ({e})", file=path) from None
    except (OSError, EOFError) as e:
        raise MotionError(f"cannot read .npy ({e})", file=path) from None
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiu":
        raise MotionError(f"expected a float array, got {getattr(a, 'dtype', type(a))}", file=path,
                          fix="a HumanML3D joints .npy holds float [T, 22, 3]")
    if a.ndim == 2 and a.shape[1] in FEATURE_DIMS:
        raise MotionError(f"this is a {a.shape[1]}-dim motion feature array, not joint positions", file=path,
                          field="shape", fix="recover the joint positions first (HumanML3D's recover_from_ric) and "
                                             "save them as [T, 22, 3]")
    if a.ndim == 2 and a.shape[1] == 66:
        a = a.reshape(len(a), 22, 3)
    if a.ndim != 3 or a.shape[1:] != (22, 3):
        raise MotionError(f"expected joints [T, 22, 3], got {list(a.shape)}", file=path, field="shape",
                          fix="a HumanML3D joints .npy holds SMPL's 22 body joints per frame")
    if len(a) == 0:
        raise MotionError("the motion has no frames", file=path, field="shape")
    up = "humanml3d" if up is None else up
    if up not in UP_AXES:
        raise MotionError(f"unknown up axis {up!r}", file=path, field="up", fix="use 'humanml3d', 'y' or 'z'")
    joints = np.asarray(a, dtype=np.float64)
    kp = joints_to_keypoints(joints, "smpl22", file=path)
    root = joints[:, JOINT_SKELETONS["smpl22"].indices[0]]
    return RawNpzMotion(keypoints=to_z_up(kp, up), fps=None, contacts=None, layout="joints",
                        meta={"skeleton": "smpl22", "up": up}, root=to_z_up(root, up))
