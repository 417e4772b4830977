"""``br_sdk.evaluate``: the metrics of docs/design.md §8 for a robot motion against the human motion it came from.

The robot's FK keypoints x [T, 18, 3] are compared with the robot-proportioned targets y of the human motion
(:func:`br_sdk.retargeting.ik.ik_targets`: the source given the robot's trunk geometry, paper eq. 4, the pelvis
trajectory scaled to the robot's leg length — the same targets the IK oracle solves for) by
:func:`br_sdk.evaluation.metrics.compute_all`. Contacts are the human's (``motion.contacts``; detected on y when
absent); foot heights for Viol are the robot's lowest sole contact point per foot.

MAMPJPE, TDE and EDE are also reported against the paper's targets (``targets="paper"`` of
:func:`~br_sdk.retargeting.ik.ik_targets`: eq. 4 on the source joints as they are, from the source's root joint), as
``mampjpe_paper_mm``, ``tde_paper_deg`` and ``ede_paper_deg``, whichever targets the motion was made with: those are
the numbers to set beside the paper's tables.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from br_sdk.core.errors import BrSdkError
from br_sdk.core.io import finite_or_none
from br_sdk.core.motion_types import HumanMotion, RobotMotion
from br_sdk.core.progress import Phases
from br_sdk.evaluation import metrics
from br_sdk.human.contacts import support_schedule
from br_sdk.human.loader import load_human_motion, load_motion
from br_sdk.physics.tracker import execute_clips
from br_sdk.retargeting.ik import ik_targets
from br_sdk.retargeting.pipeline import RetargetOptions, load_and_retarget
from br_sdk.robots.embodiment import Embodiment
from br_sdk.robots.motion_checks import check_match, foot_heights, robot_keypoints
from br_sdk.robots.registry import resolve_robot

METRIC_UNITS: dict[str, str] = {
    "mampjpe_mm": "mm", "rte_mm": "mm", "tde_deg": "deg", "ede_deg": "deg", "jitter_10m_s3": "10 m/s³",
    "accel_mm_frame2": "mm/frame²", "fs_mm_frame": "mm/frame", "viol_pct": "%", "fail65_pct": "%",
    "fail100_pct": "%", "mampjpe_paper_mm": "mm", "tde_paper_deg": "deg", "ede_paper_deg": "deg",
    "sole_tilt_median_deg": "deg", "sole_tilt_p90_deg": "deg", "sole_tilt_over5_pct": "%",
    "sole_speed_median_m_s": "m/s", "sole_speed_p90_m_s": "m/s",
}
PAPER_KEYS = {"mampjpe_paper_mm": "mampjpe_mm", "tde_paper_deg": "tde_deg", "ede_paper_deg": "ede_deg"}
"""The metrics reported under both conventions: paper-convention key → the default (conformed) key."""


def evaluate(robot_motion: RobotMotion | str | Path, motion: HumanMotion | str | Path,
             robot: Embodiment | str) -> dict[str, float]:
    """Metrics of a robot motion against the human motion it was made from.

    Args:
        robot_motion: RobotMotion or path to its ``.npz`` (docs/design.md §7).
        motion: HumanMotion or path (``.bvh`` / ``.npz``); same frames and fps as the robot motion.
        robot: robot name or Embodiment.

    Returns:
        :func:`br_sdk.evaluation.metrics.compute_all`'s dict against the conformed targets, plus
        ``mampjpe_paper_mm``, ``tde_paper_deg`` and ``ede_paper_deg`` against the paper's, and the support-sole
        tilt and speed (:func:`br_sdk.evaluation.metrics.support_sole_metrics` over the support schedule of the
        targets, :func:`br_sdk.human.contacts.support_schedule`) (keys in :data:`METRIC_UNITS`; NaN where
        undefined).
    """

    emb = resolve_robot(robot)
    rm = robot_motion if isinstance(robot_motion, RobotMotion) else RobotMotion.load(robot_motion)
    human = load_human_motion(motion)
    check_match(rm, human, emb)
    x = robot_keypoints(rm, emb)
    y = ik_targets(human, emb)
    out = metrics.compute_all(x, y, human.fps, contacts=human.contacts, foot_heights=foot_heights(rm, emb))
    out |= metrics.pose_errors(x, ik_targets(human, emb, targets="paper"), suffix="_paper")
    soles = emb.soles(rm.root_pos, rm.root_quat, rm.dof_pos)
    nl, _ = emb.sole_counts
    return out | metrics.support_sole_metrics(soles[:, :nl], soles[:, nl:], support_schedule(human, y), human.fps)


def frame_weighted_mean(rows: list[dict[str, float]], frames: list[int]) -> dict[str, float]:
    """Each metric's mean over ``rows`` weighted by ``frames``, over the rows where it is defined: a NaN (e.g. FS on
    a clip without support frames) leaves that row out of that metric's mean instead of counting as 0."""
    w = np.asarray(frames, float)
    out = {}
    for k in (rows[0] if rows else {}):
        v = np.array([r[k] if r[k] is not None else np.nan for r in rows], float)
        ok = np.isfinite(v)
        out[k] = float((v[ok] * w[ok]).sum() / w[ok].sum()) if ok.any() else float("nan")
    return out


def evaluate_decoder(decoder, motions: list[HumanMotion]) -> dict[str, float]:
    """:func:`frame_weighted_mean` of :func:`evaluate` over ``motions``, each decoded by ``decoder`` at its rate."""
    rows = [evaluate(decoder.decode(m), m, decoder.robot) for m in motions]
    return frame_weighted_mean(rows, [m.num_frames for m in motions])


EXEC_UNITS: dict[str, str] = {"exec_sr_pct": "%", "exec_mampjpe_mm": "mm"}
"""Units of :func:`exec_scores`'s headline numbers."""


def exec_scores(robot_motion: RobotMotion | str | Path, robot: Embodiment | str, *, clip_frames: int = 600,
                progress=None) -> dict:
    """Exec SR and Exec MAMPJPE of a robot motion (the paper's protocol): the closed-loop tracker
    (:func:`br_sdk.physics.tracker.execute_clips`) runs each ``clip_frames``-frame clip of the motion in MuJoCo.

    Returns:
        ``{"exec_sr_pct": % of clips executed to the end, "exec_mampjpe_mm": mean Exec MAMPJPE of those (NaN when
        none), "exec_clips": [per clip: start, frames, success, executed, mampjpe_mm, failure]}``.
    """
    emb = resolve_robot(robot)
    rm = robot_motion if isinstance(robot_motion, RobotMotion) else RobotMotion.load(robot_motion)
    res = execute_clips(rm, emb, clip_frames=clip_frames, **({"progress": progress} if progress else {}))

    return {"exec_sr_pct": float(res["exec_sr_pct"]), "exec_mampjpe_mm": float(res["exec_mampjpe_mm"]),
            "exec_clips": [finite_or_none(c) for c in res["clips"]]}


def evaluate_file(human: str | Path, robot: Embodiment | str, *, motion: str | Path | None = None,
                  options: RetargetOptions | None = None, execute: bool = False, out: str | Path | None = None,
                  load: dict[str, Any] | None = None, progress: Phases | None = None) -> dict:
    """``br-sdk evaluate FILE``: the metrics (:func:`evaluate`) of a robot motion against the human motion ``human``.

    Args:
        human: the human motion file (:func:`br_sdk.human.loader.load_motion` with ``load``'s keywords).
        robot: the robot (name or embodiment).
        motion: a robot motion ``.npz`` to judge; None: retarget ``human`` with ``options`` first (and save it to
            ``out`` when given).
        execute: add Exec SR / Exec MAMPJPE (:func:`exec_scores`).
        progress: the retargeting's progress (:func:`br_sdk.retargeting.pipeline.load_and_retarget`).

    Returns:
        ``{"robot", "input", "motion" | ("method", <method>: the retarget summary, "retarget_seconds"[, "out"]),
        "frames", "fps", "metrics"}`` + :func:`exec_scores`' keys with ``execute``.
    """
    doc: dict = {"robot": robot if isinstance(robot, str) else robot.name, "input": str(human)}
    if motion is not None:
        path = Path(motion)
        if not path.exists():
            raise BrSdkError("no such file", file=path, field="motion", fix="check the path")
        emb = resolve_robot(robot)
        human_motion = load_motion(Path(human), **(load or {}))
        robot_motion = RobotMotion.load(path)
        doc |= {"motion": str(path), "method": "file"}
    else:
        t0 = time.perf_counter()
        retargeter, human_motion, robot_motion, summary = load_and_retarget(
            human, robot, options=options, load=load, progress=progress, label="evaluate")
        emb, method = retargeter.emb, retargeter.options.method
        doc |= {"method": method, method: summary, "retarget_seconds": round(time.perf_counter() - t0, 3)}
        if out is not None:
            robot_motion.save(Path(out))
            doc["out"] = str(out)
    doc |= {"frames": human_motion.num_frames, "fps": human_motion.fps,
            "metrics": evaluate(robot_motion, human_motion, emb)}
    if execute:
        doc |= exec_scores(robot_motion, emb)
    return doc
