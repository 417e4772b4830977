"""The robot as a Pinocchio model, for optimal control with Crocoddyl (:mod:`br_sdk.physics.trajopt`).

The model is parsed from the mesh-free MJCF of the robot's compiled MuJoCo model
(:func:`br_sdk.robots.standalone.kinematic_mjcf`: the same bodies, joint order and inertias), then:

- the free joint is renamed ``root_joint`` (Crocoddyl's floating-base actuation finds the base by that name);
- MuJoCo's joint armature and damping are copied into ``model.armature`` / ``model.damping``;
- one operational frame per sole (``left_sole``, ``right_sole``) is added on each foot link: at the centre of the
  spec's contact points, its z axis the normal of their plane (pointing from the sole into the foot), its x axis the
  robot's forward direction at the nominal pose projected onto that plane. A 6-D contact and a wrench cone live in it.

Conventions differ from MuJoCo's in two places, handled by the converters here: Pinocchio's free-flyer
configuration is ``[x y z, qx qy qz qw]`` (MuJoCo: ``[x y z, qw qx qy qz]``), and its free-flyer velocity is
``[linear, angular]`` both in the root frame (MuJoCo: linear in the world frame, angular in the root frame).

Pinocchio is the optional ``physics`` extra (``pip install 'br-sdk[physics]'``); it is imported by the functions that
need it.
"""
from __future__ import annotations

import tempfile
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from br_sdk.core.errors import BrSdkError, require_module
from br_sdk.core.rotations import wxyz_to_matrix
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.standalone import kinematic_mjcf

ROOT_JOINT = "root_joint"
"""The free joint's name in the Pinocchio model (the name Crocoddyl looks for)."""
SOLE_FRAMES = ("left_sole", "right_sole")
"""Names of the sole frames added to the model, left first."""


class PhysicsExtraError(BrSdkError):
    """Pinocchio or Crocoddyl is not installed."""


def import_pinocchio() -> Any:
    """``pinocchio``, or a one-line error naming the extra to install."""
    return require_module("pinocchio", PhysicsExtraError(
        "the dynamics stage needs pinocchio", field="physics",
        fix="pip install 'br-sdk[physics]' (crocoddyl==3.2.1, pin==4.0.0)"))


@dataclass
class Sole:
    """A foot's sole in its Pinocchio frame.

    Attributes:
        frame: the frame id in the model.
        link: the foot link.
        half_extent: float [2] m, half the contact points' extent along the frame's x (toe-heel) and y.
        points: float [P, 3] m, the spec's contact points in the sole frame (z ≈ 0).
    """

    frame: int
    link: str
    half_extent: np.ndarray
    points: np.ndarray


@dataclass
class PinRobot:
    """An embodiment's Pinocchio model and what the dynamics stage reads off it.

    Attributes:
        model: ``pinocchio.Model`` (nq = 7 + d, nv = 6 + d; joints in the embodiment's DoF order).
        gravity: m/s², the MuJoCo model's |g|.
        soles: (left, right) :class:`Sole`.
        mass: total mass, kg.
        leg_length: m, the nominal root height (the length scale of costs and residual moments).
    """

    model: Any
    gravity: float
    soles: tuple[Sole, Sole]
    mass: float
    leg_length: float

    @property
    def weight(self) -> float:
        """m·g, N."""
        return self.mass * self.gravity


def _sole_placement(emb: Embodiment, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rotation [3, 3] link → sole frame, origin [3] in the link frame, points [P, 3] in the sole frame)."""
    import mujoco

    pts = np.asarray(emb.spec.feet[side].contact_points, dtype=np.float64)
    centre = pts.mean(axis=0)
    m = emb.model
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, emb.spec.feet[side].link)
    data = emb.nominal_data(m)
    r_link = data.xmat[body].reshape(3, 3)
    if len(pts) >= 3:
        normal = np.linalg.svd(pts - centre)[2][2]
    else:
        normal = r_link.T @ np.array([0.0, 0.0, 1.0])
    if (r_link @ normal)[2] < 0:  # point up at the nominal pose
        normal = -normal
    fwd = r_link.T @ np.array([1.0, 0.0, 0.0])
    x = fwd - normal * (fwd @ normal)
    x /= np.linalg.norm(x)
    rot = np.stack([x, np.cross(normal, x), normal], axis=1)  # columns: sole axes in the link frame
    local = (pts - centre) @ rot
    return rot, centre, local


_CACHE: weakref.WeakKeyDictionary[Embodiment, PinRobot] = weakref.WeakKeyDictionary()


def build_pin_robot(emb: Embodiment) -> PinRobot:
    """The :class:`PinRobot` of ``emb`` (module docstring), built once per embodiment object.

    Raises:
        PhysicsExtraError: pinocchio is not installed.
        BrSdkError: the parsed model does not have the embodiment's joints in its order.
    """
    if emb in _CACHE:
        return _CACHE[emb]
    pin = import_pinocchio()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{emb.name}.xml"
        path.write_text(kinematic_mjcf(emb))
        model = pin.buildModelFromMJCF(str(path))
    names = [model.names[i] for i in range(2, model.njoints)]
    if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer" or names != list(emb.joint_names):
        raise BrSdkError("the Pinocchio model does not match the MuJoCo model (free root, then the DoF in order)",
                         field="model", fix="report this robot; the dynamics stage cannot run on it")
    model.names[1] = ROOT_JOINT
    m = emb.model
    model.armature = np.asarray(m.dof_armature, dtype=np.float64).copy()
    model.damping = np.asarray(m.dof_damping, dtype=np.float64).copy()
    soles = []
    for side, frame_name in zip(("left", "right"), SOLE_FRAMES, strict=True):
        link = emb.spec.feet[side].link
        parent_frame = model.getFrameId(link, pin.FrameType.BODY)
        if parent_frame >= model.nframes:
            raise BrSdkError(f"foot link {link!r} is not a body of the Pinocchio model", field=f"feet.{side}.link")
        parent = model.frames[parent_frame]
        rot, centre, local = _sole_placement(emb, side)
        placement = parent.placement * pin.SE3(rot, centre)
        fid = model.addFrame(pin.Frame(frame_name, parent.parentJoint, parent_frame, placement,
                                       pin.FrameType.OP_FRAME))
        half = 0.5 * (local[:, :2].max(axis=0) - local[:, :2].min(axis=0))
        soles.append(Sole(frame=int(fid), link=link, half_extent=half, points=local))
    mass = float(pin.computeTotalMass(model))
    rob = PinRobot(model=model, gravity=float(np.linalg.norm(m.opt.gravity)), soles=(soles[0], soles[1]), mass=mass,
                   leg_length=float(emb.nominal_qpos()[2]))
    _CACHE[emb] = rob
    return rob


# --------------------------------------------------------------------------------------------- conversions
def q_from_mujoco(qpos: np.ndarray) -> np.ndarray:
    """MuJoCo qpos [..., 7 + d] (quaternion wxyz) → Pinocchio q [..., 7 + d] (xyzw)."""
    qpos = np.asarray(qpos, dtype=np.float64)
    return np.concatenate([qpos[..., :3], qpos[..., 4:7], qpos[..., 3:4], qpos[..., 7:]], axis=-1)


def q_to_mujoco(q: np.ndarray) -> np.ndarray:
    """Pinocchio q [..., 7 + d] (xyzw) → MuJoCo qpos [..., 7 + d] (wxyz)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., :3], q[..., 6:7], q[..., 3:6], q[..., 7:]], axis=-1)


def _root_rotation(qpos: np.ndarray) -> np.ndarray:
    """[..., 3, 3] root rotation (root → world) of MuJoCo qpos rows."""
    return wxyz_to_matrix(np.asarray(qpos, dtype=np.float64)[..., 3:7])


def v_from_mujoco(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """MuJoCo qvel [..., 6 + d] (world linear velocity) → Pinocchio v [..., 6 + d] (root-frame linear velocity)."""
    r = _root_rotation(qpos)
    v = np.array(qvel, dtype=np.float64)
    v[..., :3] = np.einsum("...ji,...j->...i", r, v[..., :3])
    return v


def v_to_mujoco(qpos: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Pinocchio v [..., 6 + d] → MuJoCo qvel [..., 6 + d] (``qpos``: MuJoCo rows giving the root rotation)."""
    r = _root_rotation(qpos)
    out = np.array(v, dtype=np.float64)
    out[..., :3] = np.einsum("...ij,...j->...i", r, out[..., :3])
    return out


def velocity_map(qpos: np.ndarray) -> np.ndarray:
    """[6 + d, 6 + d] T with MuJoCo qvel = T · Pinocchio v at the configuration ``qpos`` (MuJoCo row): the root's
    rotation on the linear block, identity elsewhere. Generalised forces map the other way: τ_pin = Tᵀ τ_mj."""
    qpos = np.asarray(qpos, dtype=np.float64)
    t = np.eye(len(qpos) - 1)
    t[:3, :3] = _root_rotation(qpos)
    return t
