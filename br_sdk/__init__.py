"""br_sdk: turn human motion into motion for any humanoid robot.

Public API (docs/design.md §5)::

    import br_sdk
    br_sdk.KEYPOINTS                       # the 18 shared keypoint names
    br_sdk.list_robots() -> list[str]
    br_sdk.get_robot(name) -> Embodiment
    br_sdk.register_robot(spec_or_path, overwrite=False) -> Embodiment
    br_sdk.load_motion(path) -> HumanMotion
    br_sdk.retarget(motion, robot, method="decoder" | "ik") -> RobotMotion
    br_sdk.load_decoder(name_or_bundle_path) -> Decoder
    br_sdk.evaluate(robot_motion, motion, robot) -> dict[str, float]
    br_sdk.export_motion(robot_motion, robot, fmt, path, fps=None) -> Path   # tracker formats

Heavy modules (torch, MuJoCo) load on first use, so ``import br_sdk`` stays fast.
"""
from __future__ import annotations

import importlib
from typing import Any

from br_sdk.core.keypoints import KEYPOINTS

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
    "load_decoder": "br_sdk.retargeting.decoder",
    "export_motion": "br_sdk.formats",
}

__all__ = ["KEYPOINTS", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module = importlib.import_module(_LAZY[name])
        if _LAZY[name] == "br_sdk.retargeting.pipeline":  # registers the dynamics stage (retarget physics=True)
            importlib.import_module("br_sdk.physics.trajopt")
        return getattr(module, name)
    raise AttributeError(f"module 'br_sdk' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
