"""``br_sdk.retarget``: human motion → robot motion (DESIGN §5; this module is ``br_sdk.retargeting.pipeline``).

Methods:

- ``"ik"``: per-frame mink IK towards the robot-proportioned targets (:mod:`br_sdk.retargeting.ik`) — the oracle.
- ``"decoder"`` (default): the robot's decoder (:func:`br_sdk.load_decoder`; shipped under ``registry/decoders``).

``refine=True`` applies contact-aware refinement (paper §3.3) when :mod:`br_sdk.retargeting.refinement` is installed.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from br_sdk.core.errors import BrSdkError
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.human.loader import load_human_motion
from br_sdk.retargeting.decoder import KEYFRAME_STEPS, load_decoder
from br_sdk.retargeting.ik import IKOptions, ik_targets, retarget_ik
from br_sdk.retargeting.polish import polish as polish_ik
from br_sdk.retargeting.refinement import refine as refine_motion
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.registry import resolve_robot

METHODS = ("decoder", "ik")


def retarget(motion: HumanMotion | str | Path, robot: Embodiment | str, method: str = "decoder", refine: bool = False,
             *, polish: int = 0, ik_options: object | None = None, progress: Callable[[int], None] | None = None,
             polish_above_mm: float = 0.0, precision: str = "auto", keyframe_steps: int | None = None) -> RobotMotion:
    """Retarget a human motion onto a robot.

    Args:
        motion: HumanMotion (keypoints [T, 18, 3] m, Z-up) or a path to a ``.bvh`` / ``.npz``.
        robot: robot name or Embodiment.
        method: ``"decoder"`` (the robot's decoder) or ``"ik"`` (per-frame IK, :func:`br_sdk.retargeting.ik.retarget_ik`).
        refine: apply contact-aware refinement (:func:`br_sdk.retargeting.refinement.refine`: contact feet on the ground,
            support feet anchored by lower-body IK; the contacts and support frames are in ``extras``).
        polish: ``method="decoder"`` only: then this many batched Gauss-Newton steps from the decoder's
            output (:func:`br_sdk.retargeting.polish.polish`); 0 = the decoder alone.
        polish_above_mm: with ``polish``: polish only the frames the decoder misses by more than this
            (:func:`br_sdk.retargeting.polish.frames_above`); 0 = every frame.
        ik_options: :class:`br_sdk.retargeting.ik.IKOptions` for ``method="ik"`` (and the weights of ``polish``).
        progress: called with the number of frames done (1 per frame).
        precision: ``method="decoder"``: of the decoder's shared network (:data:`br_sdk.retargeting.decoder.PRECISIONS`).
        keyframe_steps: ``method="decoder"``: Gauss-Newton steps of the decoder's last stage (default
            :data:`br_sdk.retargeting.decoder.KEYFRAME_STEPS`; 0 = the network's output alone).

    Returns:
        RobotMotion [T frames, at the motion's fps] that MuJoCo replays as ``qpos = [root_pos, root_quat, dof_pos]``;
        for ``"ik"`` its ``extras`` hold the per-frame IK residual (m), iterations and iteration-cap flags.
    """
    if polish and method != "decoder":
        raise BrSdkError("polish starts from the decoder's output", field="polish",
                         fix="use method='decoder' with polish, or polish=0 with method='ik'")
    if polish_above_mm and not polish:
        raise BrSdkError("polish_above_mm selects the frames polish works on", field="polish_above_mm",
                         fix="give polish=N (e.g. 2) as well, or polish_above_mm=0")
    if method not in METHODS:
        raise BrSdkError(f"unknown method {method!r}", field="method", fix=f"use one of: {', '.join(METHODS)}")

    if ik_options is not None and not isinstance(ik_options, IKOptions):
        raise BrSdkError("ik_options must be a br_sdk.retargeting.ik.IKOptions", field="ik_options")
    emb = resolve_robot(robot)
    human = load_human_motion(motion)
    if method == "decoder":

        steps = KEYFRAME_STEPS if keyframe_steps is None else keyframe_steps
        out = load_decoder(emb.name, emb, precision=precision, keyframe_steps=steps).decode(human)
        if polish:

            out = polish_ik(out, ik_targets(human, emb), emb, polish, options=ik_options, above_mm=polish_above_mm)
        if progress:
            progress(human.num_frames)
    else:

        out = retarget_ik(human, emb, options=ik_options, progress=progress).motion
    if refine:

        out = refine_motion(out, human, emb)
    return out

