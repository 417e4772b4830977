"""AMASS parameter files (``.npz`` with ``poses``, ``betas``, ``trans``, ``mocap_framerate``, ``gender``) → joints.

AMASS stores SMPL-H (``poses`` [T, 156]: root, 21 body, 15 + 15 hand joints, axis-angle) or SMPL-X (``poses``
[T, 165]: root, 21 body, jaw, two eyes, 15 + 15 hand joints) parameters, Z-up, metres. The joint positions come from
the body model through the ``smplx`` package (``pip install "br-sdk[amass]"``) and the model files the user obtained
from the model's site (their licence does not allow shipping them):

- ``--body-model DIR`` / ``body_model=DIR`` or the ``BR_SDK_BODY_MODELS`` environment variable;
- inside DIR, for family ``smplh`` / ``smplx`` and the file's gender: ``DIR/<family>/<gender>/model.npz`` (AMASS's
  layout), ``DIR/<family>/<FAMILY>_<GENDER>.npz`` or ``DIR/<FAMILY>_<GENDER>.npz`` (the ``smplx`` package's),
  ``DIR/<gender>/model.npz``; ``neutral`` when the file's gender has no model; DIR may also be the model file itself.

Model ``.npz`` files are read without pickle. A ``.pkl`` model is a pickle, which can run code when loaded: it is
refused, naming the ``.npz`` files to use instead.

The joints are what AMASS's own pipeline computes: the model's skeleton posed by ``poses`` with shape ``betas``,
plus ``trans``; AMASS hand poses are full axis-angle (no PCA, no mean hand pose added).
"""
from __future__ import annotations

import contextlib
import os
import sys
import zipfile
import zlib
from pathlib import Path

import numpy as np

from br_sdk.core.errors import MotionError
from br_sdk.core.io import open_npz
from br_sdk.human.npz import RawNpzMotion, joints_to_keypoints, to_z_up

BODY_MODELS_ENV = "BR_SDK_BODY_MODELS"
FAMILIES = {156: "smplh", 165: "smplx"}
"""AMASS ``poses`` width → body-model family."""
SKELETON_OF = {"smplh": "smplh52", "smplx": "smplx55"}
JOINTS_OF = {"smplh": 52, "smplx": 55}
WHERE_TO_GET = {
    "smplh": "https://mano.is.tue.mpg.de (Downloads: 'Extended SMPL+H model', the one AMASS uses)",
    "smplx": "https://smpl-x.is.tue.mpg.de (Downloads: SMPL-X model, npz)",
}
CHUNK_FRAMES = 512
"""Frames per body-model evaluation (bounds the memory of the vertex arrays)."""


def is_amass_npz(files: set[str] | list[str]) -> bool:
    """Whether an npz's array names are an AMASS parameter file (``poses`` and ``trans``, no joints/keypoints)."""
    f = set(files)
    return {"poses", "trans"} <= f and not f & {"keypoints", "joints"}


def _scalar(d: np.lib.npyio.NpzFile, key: str) -> str:
    v = np.asarray(d[key]).reshape(-1)
    if not v.size:
        return ""
    x = v[0]
    return x.decode() if isinstance(x, bytes) else str(x)


def body_model_candidates(root: Path, family: str, gender: str, ext: str = "npz") -> list[Path]:
    """Where a model file of ``family`` / ``gender`` may sit under ``root`` (module docstring)."""
    if root.is_file():
        return [root]
    out = []
    for g in dict.fromkeys((gender, "neutral")):
        out += [root / family / g / f"model.{ext}", root / family / f"{family.upper()}_{g.upper()}.{ext}",
                root / f"{family.upper()}_{g.upper()}.{ext}", root / g / f"model.{ext}"]
    return out


def find_body_model(family: str, gender: str, body_model: str | Path | None, *,
                    file: str | Path | None = None) -> Path:
    """The ``.npz`` model file for ``family`` (``smplh``/``smplx``) and ``gender``.

    Raises:
        MotionError: no folder given, nothing found there (names where to get the files), or only a pickled
            (``.pkl``) model.
    """
    where = WHERE_TO_GET[family]
    given = body_model if body_model is not None else os.environ.get(BODY_MODELS_ENV)
    if not given:
        raise MotionError(f"an AMASS file needs the {family.upper()} body model, which is not shipped", file=file,
                          field="body_model", fix=f"get the model files from {where}, unpack them to DIR and pass "
                                                  f"--body-model DIR or set {BODY_MODELS_ENV}=DIR")
    root = Path(given).expanduser()
    found = [p for p in body_model_candidates(root, family, gender) if p.is_file()]
    if found and found[0].suffix == ".npz":
        return found[0]
    pkl = (found if found else [p for p in body_model_candidates(root, family, gender, "pkl") if p.is_file()])
    if pkl:
        raise MotionError(f"{pkl[0].name} is a pickle, which br_sdk does not load (it can run code)", file=pkl[0],
                          field="body_model", fix=f"use the model's .npz files from {where}")
    raise MotionError(f"no {family.upper()} {gender} body model under {root}", file=file, field="body_model",
                      fix=f"get the model files from {where}; expected e.g. {root / family / gender / 'model.npz'}")


def _read_model_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of a body-model ``.npz``, read without pickle (object arrays are refused)."""
    try:
        with np.load(path, allow_pickle=False) as d:
            return {k: d[k] for k in d.files}
    except ValueError as e:
        raise MotionError(f"the body model holds pickled objects ({e})", file=path, field="body_model",
                          fix="use the model files as distributed (plain arrays)") from None
    except (OSError, zipfile.BadZipFile, EOFError) as e:
        raise MotionError(f"cannot read the body model ({e})", file=path, field="body_model") from None


def _pinned_vertex_ids(family: str) -> dict[str, int]:
    """smplx's extra vertex keypoints, all pinned to vertex 0: only the skeleton joints are used here."""
    from smplx.vertex_ids import vertex_ids

    return dict.fromkeys(vertex_ids[family], 0)


def _smplx():
    try:
        import smplx
        import smplx.vertex_joint_selector
    except ModuleNotFoundError:
        raise MotionError("reading AMASS files needs the smplx package", field="body_model",
                          fix='pip install "br-sdk[amass]"') from None
    return smplx


def body_model(family: str, path: Path, num_betas: int, gender: str):
    """An ``smplx`` SMPL-H / SMPL-X module (float64, full axis-angle hands, no mean hand pose) for ``path``."""
    import torch

    smplx = _smplx()
    common = {"gender": gender, "use_pca": False, "flat_hand_mean": True, "num_betas": num_betas,
              "dtype": torch.float64}
    try:
        model = _construct(smplx, family, path, common)
    except (KeyError, AttributeError, ValueError, RuntimeError, IndexError) as e:
        raise MotionError(f"not a usable {family.upper()} model ({type(e).__name__}: {e})", file=path,
                          field="body_model", fix=f"use the model files from {WHERE_TO_GET[family]}") from None
    # smplx appends keypoints taken from fixed vertex ids after the skeleton; only the skeleton is used here, so
    # they are pinned to vertex 0 (which every model has)
    model.vertex_joint_selector = smplx.vertex_joint_selector.VertexJointSelector(
        vertex_ids=_pinned_vertex_ids(family)).to(torch.float64)
    return model


def _construct(smplx, family: str, path: Path, common: dict):
    """The smplx module for a model file: SMPL-H from arrays read here (its npz without pickle), SMPL-X through
    smplx's own loader after the file is proven free of object arrays."""
    if family == "smplh":  # the model's arrays read here (npz without pickle), handed to smplx as a Struct
        data = _read_model_npz(path)
        for side in "lr":  # AMASS's SMPL-H files carry no hand PCA; unused with full axis-angle hands
            data.setdefault(f"hands_components{side}", np.eye(45))
            data.setdefault(f"hands_mean{side}", np.zeros(45))
        sd = data["shapedirs"]
        if sd.ndim == 3 and sd.shape[-1] < smplx.SMPLH.SHAPE_SPACE_DIM:  # else smplx keeps only 10 betas
            data["shapedirs"] = np.concatenate(
                [sd, np.zeros((*sd.shape[:2], smplx.SMPLH.SHAPE_SPACE_DIM - sd.shape[-1]), sd.dtype)], -1)
        with contextlib.redirect_stdout(sys.stderr):  # smplx prints notes; stdout may carry --json
            return smplx.SMPLH(model_path=str(path), data_struct=smplx.utils.Struct(**data), ext="npz", **common)
    if path.suffix == ".npz":
        _read_model_npz(path)  # proves the file has no object arrays before smplx opens it (allow_pickle=True)
    with contextlib.redirect_stdout(sys.stderr):
        return smplx.SMPLX(model_path=str(path), ext=path.suffix[1:], num_expression_coeffs=10, **common)


def amass_joints(poses: np.ndarray, betas: np.ndarray, trans: np.ndarray, model, family: str) -> np.ndarray:
    """[T, J, 3] joint positions (m, the file's Z-up frame) of AMASS parameters through an ``smplx`` module."""
    import torch

    n_betas = model.num_betas
    b = np.zeros(n_betas)
    b[:min(n_betas, len(betas))] = betas[:n_betas]
    out = []
    with torch.no_grad():
        for s in range(0, len(poses), CHUNK_FRAMES):
            p = torch.as_tensor(poses[s:s + CHUNK_FRAMES], dtype=torch.float64)
            n = len(p)
            kw = {"global_orient": p[:, :3], "body_pose": p[:, 3:66],
                  "betas": torch.as_tensor(b, dtype=torch.float64).expand(n, -1),
                  "transl": torch.as_tensor(trans[s:s + CHUNK_FRAMES], dtype=torch.float64)}
            if family == "smplh":
                kw |= {"left_hand_pose": p[:, 66:111], "right_hand_pose": p[:, 111:156]}
            else:
                z = torch.zeros(n, 10, dtype=torch.float64)
                kw |= {"jaw_pose": p[:, 66:69], "leye_pose": p[:, 69:72], "reye_pose": p[:, 72:75],
                       "left_hand_pose": p[:, 75:120], "right_hand_pose": p[:, 120:165], "expression": z}
            out.append(model(**kw).joints[:, :JOINTS_OF[family]].numpy())
    return np.concatenate(out, axis=0)


def read_amass(path: str | Path, *, body_model_dir: str | Path | None = None,
               up: str | None = None) -> RawNpzMotion:
    """Read an AMASS ``.npz`` as 18 keypoints (m, Z-up) through the body model (module docstring).

    Returns:
        RawNpzMotion with the file's ``mocap_framerate`` (or ``mocap_frame_rate``), layout ``"joints"``, ``root`` =
        the model's root joint, meta ``skeleton`` (``smplh52`` / ``smplx55``), ``gender``, ``body_model``.

    Raises:
        MotionError: missing fields, bad shapes, an unknown ``poses`` width, or no usable body model.
    """
    path = Path(path)
    d = open_npz(path, "AMASS npz", "an AMASS npz holds poses, betas, trans, mocap_framerate, gender")
    try:
        with d:
            files = set(d.files)
            for key in ("poses", "trans"):
                if key not in files:
                    raise MotionError(f"no {key!r} array", file=path, field=key, fix="an AMASS npz holds poses, betas, "
                                                                               "trans, mocap_framerate, gender")
            poses = np.asarray(d["poses"], dtype=np.float64)
            trans = np.asarray(d["trans"], dtype=np.float64)
            betas = np.asarray(d["betas"], dtype=np.float64).reshape(-1) if "betas" in files else np.zeros(10)
            gender = _scalar(d, "gender").lower() if "gender" in files else "neutral"
            fps = None
            for key in ("mocap_framerate", "mocap_frame_rate", "fps"):
                if key in files:
                    fps = float(np.asarray(d[key]).reshape(-1)[0])
                    if not (np.isfinite(fps) and fps > 0):
                        raise MotionError(f"{key} must be positive, got {fps}", file=path, field=key)
                    break
            family = _scalar(d, "surface_model_type").lower() if "surface_model_type" in files else ""
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as e:  # a damaged member
        raise MotionError(f"cannot read an array ({e})", file=path, fix="the file is damaged; save it again"
                          ) from None
    if poses.ndim != 2 or poses.shape[1] not in FAMILIES:
        raise MotionError(f"poses must be [T, 156] (SMPL-H) or [T, 165] (SMPL-X), got {list(poses.shape)}", file=path,
                          field="poses", fix="an AMASS SMPL-H or SMPL-X file")
    family = family if family in SKELETON_OF else FAMILIES[poses.shape[1]]
    if trans.shape != (len(poses), 3):
        raise MotionError(f"trans must be [T, 3] = [{len(poses)}, 3], got {list(trans.shape)}", file=path,
                          field="trans")
    if len(poses) == 0:
        raise MotionError("the motion has no frames", file=path, field="poses")
    if gender not in ("male", "female", "neutral"):
        gender = "neutral"
    model_path = find_body_model(family, gender, body_model_dir, file=path)
    model = body_model(family, model_path, num_betas=max(1, min(len(betas), _num_shape_dirs(model_path))),
                       gender=gender)
    joints = amass_joints(poses, betas, trans, model, family)
    skeleton = SKELETON_OF[family]
    kp = joints_to_keypoints(joints, skeleton, file=path)
    up = up or "z"
    meta = {"skeleton": skeleton, "up": up, "gender": gender, "body_model": str(model_path), "format": "amass"}
    return RawNpzMotion(keypoints=to_z_up(kp, up), fps=fps, contacts=None, layout="joints", meta=meta,
                        root=to_z_up(joints[:, 0], up))


def _num_shape_dirs(path: Path) -> int:
    """How many shape components a model file has (``shapedirs`` [V, 3, S]); a large number when unknown."""
    if path.suffix != ".npz":
        return 16
    with np.load(path, allow_pickle=False) as d:
        return int(d["shapedirs"].shape[-1]) if "shapedirs" in d.files else 16
