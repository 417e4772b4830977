"""An embodiment without its description files: the mesh-free MJCF of its compiled model, as a decoder bundle
carries it.

:func:`kinematic_mjcf` writes the compiled model of an :class:`~br_sdk.robots.embodiment.Embodiment` as MJCF text
that needs no other file: bodies, joints (with their ranges), the free root, position actuators, sites, collision
primitives and materials (colours) are kept; mesh geoms and every mesh, texture, height field and skin are dropped,
and each body's mass and inertia are written out explicitly (the compiled values), so the model compiles to the
same kinematics and inertias without the meshes it was computed from. :class:`StandaloneEmbodiment` is the
embodiment compiled back from that text and the spec: its keypoint FK, limits, nominal pose and targets are the
registered robot's.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from br_sdk.core.errors import AssetError
from br_sdk.core.io import finite_or_none
from br_sdk.robots.assets import PreparedDescription
from br_sdk.robots.embodiment import Embodiment, JointLimits
from br_sdk.robots.spec import EmbodimentSpec

_DROPPED_ASSETS = ("mesh", "hfield", "skin", "texture")
_DROPPED_GEOM_TYPES = ("mesh", "hfield", "sdf")


def kinematic_mjcf(emb: Embodiment) -> str:
    """Mesh-free MJCF text of ``emb``'s compiled model (module docstring): it compiles on its own, with the same
    bodies, joints, joint order and inertias."""
    ms = emb.mjspec.copy()
    m = emb.model
    for body in ms.bodies:
        if body.name == "world":
            continue
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body.name) if body.name else -1
        if i < 0:
            raise AssetError(f"{emb.name}: a body without a name cannot be written out", field="model",
                             fix="name every body of the description")
        body.explicitinertial = True
        body.mass = float(m.body_mass[i])
        body.ipos = m.body_ipos[i].copy()
        body.iquat = m.body_iquat[i].copy()
        body.inertia = m.body_inertia[i].copy()
        body.fullinertia = [math.nan] * 6
    ms.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    root = ET.fromstring(ms.to_xml())  # editing the XML: MjSpec.delete is slow on large models
    for parent in list(root.iter()):
        for child in list(parent):
            if (child.tag in _DROPPED_ASSETS and parent.tag == "asset") or (child.tag == "geom" and (
                    child.get("mesh") or child.get("hfield") or child.get("type") in _DROPPED_GEOM_TYPES)):
                parent.remove(child)
            elif child.tag == "material":
                child.attrib.pop("texture", None)
                for layer in list(child):
                    child.remove(layer)
    if not any(True for _ in root.iter("frame")):
        _exact_numbers(root, m)
    for compiler in root.iter("compiler"):
        for k in ("meshdir", "texturedir", "assetdir"):
            compiler.attrib.pop(k, None)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def _fmt(values: np.ndarray) -> str:
    return " ".join(format(float(v), ".17g") for v in np.ravel(values))


def _exact_numbers(root: ET.Element, m: mujoco.MjModel) -> None:
    """Body, inertial and joint numbers of the XML at full precision, from the compiled model (MuJoCo's XML writer
    keeps 6 significant digits)."""
    for body in root.iter("body"):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body.get("name", ""))
        if b < 0:
            continue
        for k in ("euler", "axisangle", "xyaxes", "zaxis"):
            body.attrib.pop(k, None)
        body.set("pos", _fmt(m.body_pos[b]))
        body.set("quat", _fmt(m.body_quat[b]))
        inertial = body.find("inertial")
        if inertial is not None:
            inertial.attrib.pop("fullinertia", None)
            inertial.set("pos", _fmt(m.body_ipos[b]))
            inertial.set("quat", _fmt(m.body_iquat[b]))
            inertial.set("mass", _fmt(m.body_mass[b]))
            inertial.set("diaginertia", _fmt(m.body_inertia[b]))
    for joint in root.iter("joint"):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint.get("name", ""))
        if j < 0 or m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            continue
        joint.set("pos", _fmt(m.jnt_pos[j]))
        joint.set("axis", _fmt(m.jnt_axis[j]))
        joint.set("ref", _fmt(m.qpos0[m.jnt_qposadr[j]]))
        if m.jnt_limited[j]:
            joint.set("range", _fmt(m.jnt_range[j]))


def limits_doc(emb: Embodiment) -> dict[str, list[float | None]]:
    """The velocity and effort limits [d] (``None`` where unknown), which the MJCF text does not hold."""
    lim = emb.limits
    return {k: finite_or_none([float(v) for v in getattr(lim, k)]) for k in ("velocity", "effort")}


class StandaloneEmbodiment(Embodiment):
    """An :class:`Embodiment` compiled from :func:`kinematic_mjcf` text and its spec, no description files needed.

    Args:
        spec: the robot's spec (its hash identifies the robot version, as for a registered robot).
        model_xml: :func:`kinematic_mjcf` of the registered robot.
        limits: :func:`limits_doc` of the registered robot (velocity and effort are nan when absent).
        where: what to name in messages (the bundle file).
    """

    def __init__(self, spec: EmbodimentSpec, model_xml: str, limits: dict | None = None, *,
                 where: str | Path = "bundle") -> None:
        self.spec = spec
        self.spec_file = None
        self.description = PreparedDescription(Path(where), "mjcf", Path(where))
        try:
            self.mjspec = mujoco.MjSpec.from_string(model_xml)
        except Exception as e:
            raise AssetError(f"the embedded model is not valid MJCF ({str(e).strip().splitlines()[0]})",
                             file=where, field="model_xml", fix="re-export the bundle (br-sdk export)") from None
        self._stored_limits = limits or {}
        self._compile(str(where))

    @cached_property
    def limits(self) -> JointLimits:
        base = super().limits  # position limits from the model, the spec's velocity overrides
        out = {}
        for k in ("velocity", "effort"):
            stored = self._stored_limits.get(k)
            if stored is not None and len(stored) == self.dof:
                out[k] = np.array([np.nan if v is None else v for v in stored], dtype=float)
            else:
                out[k] = getattr(base, k)
        return JointLimits(base.lower, base.upper, out["velocity"], out["effort"])
