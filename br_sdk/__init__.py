"""br_sdk: turn human motion into motion for any humanoid robot.

Public API (docs/design.md §5)::

    import br_sdk
    br_sdk.KEYPOINTS                       # the 18 shared keypoint names
    br_sdk.list_robots() -> list[str]
    br_sdk.get_robot(name) -> Embodiment
    br_sdk.register_robot(spec_or_path, overwrite=False) -> Embodiment
    br_sdk.load_motion(path) -> HumanMotion
    br_sdk.retarget(motion, robot, method="decoder" | "ik", **RetargetOptions fields) -> RobotMotion
    br_sdk.Retargeter(robot, br_sdk.RetargetOptions(...)).run(motion)   # one robot, many motions
    br_sdk.load_decoder(name_or_bundle_path) -> Decoder
    br_sdk.evaluate(robot_motion, motion, robot) -> dict[str, float]
    br_sdk.export_motion(robot_motion, robot, fmt, path, fps=None) -> Path   # tracker formats

Heavy modules (torch, MuJoCo) load on first use, so ``import br_sdk`` stays fast.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from br_sdk.core.keypoints import KEYPOINTS

if TYPE_CHECKING:  # what editors and type checkers see; at run time the names load on first use (_LAZY)
    from br_sdk.core.motion_types import HumanMotion, RobotMotion
    from br_sdk.evaluation.scores import evaluate
    from br_sdk.formats import export_motion
    from br_sdk.human import load_motion
    from br_sdk.retargeting.decoder import load_decoder
    from br_sdk.retargeting.pipeline import Retargeter, RetargetOptions, retarget
    from br_sdk.robots.embodiment import Embodiment
    from br_sdk.robots.registry import get_robot, list_robots, register_robot
    from br_sdk.robots.spec import EmbodimentSpec

__version__ = "0.1.0"

_LAZY = {
    "list_robots": "br_sdk.robots.registry",
    "get_robot": "br_sdk.robots.registry",
    "register_robot": "br_sdk.robots.registry",
    "Embodiment": "br_sdk.robots.embodiment",
    "EmbodimentSpec": "br_sdk.robots.spec",
    "HumanMotion": "br_sdk.core.motion_types",
    "RobotMotion": "br_sdk.core.motion_types",
    "load_motion": "br_sdk.human",
    "evaluate": "br_sdk.evaluation.scores",
    "retarget": "br_sdk.retargeting.pipeline",
    "Retargeter": "br_sdk.retargeting.pipeline",
    "RetargetOptions": "br_sdk.retargeting.pipeline",
    "load_decoder": "br_sdk.retargeting.decoder",
    "export_motion": "br_sdk.formats",
}

__all__ = [
    "KEYPOINTS",
    "Embodiment",
    "EmbodimentSpec",
    "HumanMotion",
    "RetargetOptions",
    "Retargeter",
    "RobotMotion",
    "evaluate",
    "export_motion",
    "get_robot",
    "list_robots",
    "load_decoder",
    "load_motion",
    "register_robot",
    "retarget",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module = importlib.import_module(_LAZY[name])
        if _LAZY[name] == "br_sdk.retargeting.pipeline":  # registers the dynamics stage (retarget physics=True)
            importlib.import_module("br_sdk.physics.trajopt")
        return getattr(module, name)
    raise AttributeError(f"module 'br_sdk' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
