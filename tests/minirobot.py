"""A small box-geometry humanoid written on the fly, so registry/asset/CLI tests need no robot package.

Faces +x, left is +y; legs straight at q = 0 with the soles at z = -0.91 m below the pelvis origin.
"""
from __future__ import annotations

from pathlib import Path

import yaml

ROOT_HEIGHT = 0.91


def _box(size: tuple[float, float, float], xyz: tuple[float, float, float], mesh: str | None = None) -> str:
    geom = f'<mesh filename="{mesh}"/>' if mesh else f'<box size="{size[0]} {size[1]} {size[2]}"/>'
    origin = f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}"/>'
    return (f"<visual>{origin}<geometry>{geom}</geometry></visual>"
            f"<collision>{origin}<geometry>{geom}</geometry></collision>")


def _link(name: str, body: str = "") -> str:
    return (f'<link name="{name}"><inertial><mass value="1.0"/><origin xyz="0 0 0"/>'
            f'<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>{body}</link>')


def _joint(name: str, parent: str, child: str, xyz: tuple[float, float, float], axis: str = "0 1 0",
           lo: float = -1.5, hi: float = 1.5, kind: str = "revolute") -> str:
    lim = f'<limit lower="{lo}" upper="{hi}" effort="50" velocity="10"/>' if kind == "revolute" else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}"/><axis xyz="{axis}"/>{lim}</joint>')


def urdf_text(foot_mesh: str | None = None, visual_mesh: str | None = None) -> str:
    parts = [_link("pelvis", _box((0.2, 0.3, 0.1), (0, 0, 0))),
             _link("torso", _box((0.2, 0.3, 0.4), (0, 0, 0.2))),
             _joint("waist_yaw", "pelvis", "torso", (0, 0, 0.1), "0 0 1")]
    for side, s in (("left", 1), ("right", -1)):
        sh, el, wr, ha = (f"{side}_{n}" for n in ("upper_arm", "forearm", "wrist_link", "hand"))
        hip, th, sk, ft = (f"{side}_{n}" for n in ("hip_roll_link", "thigh", "shank", "foot"))
        parts += [
            _link(sh, _box((0.06, 0.06, 0.28), (0, 0, -0.14))), _link(el, _box((0.05, 0.05, 0.25), (0, 0, -0.125))),
            _link(wr), _link(ha, _box((0.04, 0.08, 0.1), (0, 0, -0.05))),
            _joint(f"{side}_shoulder_pitch", "torso", sh, (0, s * 0.18, 0.35)),
            _joint(f"{side}_elbow", sh, el, (0, 0, -0.28), lo=-2.0, hi=0.2),
            _joint(f"{side}_wrist", el, wr, (0, 0, -0.25), "0 0 1"),
            _joint(f"{side}_hand_fixed", wr, ha, (0, 0, 0), kind="fixed"),
            _link(hip), _link(th, _box((0.08, 0.08, 0.4), (0, 0, -0.2))),
            _link(sk, _box((0.07, 0.07, 0.4), (0, 0, -0.2))),
            _link(ft, _box((0.2, 0.08, 0.06), (0.05, 0, -0.03), mesh=foot_mesh if side == "left" else None)
                  if not visual_mesh else _box((0.2, 0.08, 0.06), (0.05, 0, -0.03)).replace(
                      "<visual>", f'<visual><geometry><mesh filename="{visual_mesh}"/></geometry></visual><visual>',
                      1)),
            _joint(f"{side}_hip_roll", "pelvis", hip, (0, s * 0.1, -0.05), "1 0 0", -0.5, 0.5),
            _joint(f"{side}_hip_pitch", hip, th, (0, 0, 0), "0 1 0", -2.0, 1.0),
            _joint(f"{side}_knee", th, sk, (0, 0, -0.4), "0 1 0", 0.0, 2.2),
            _joint(f"{side}_ankle", sk, ft, (0, 0, -0.4), "0 1 0", -0.8, 0.8),
        ]
    return '<?xml version="1.0"?>\n<robot name="mini">' + "".join(parts) + "</robot>\n"


def spec_dict(urdf_file: str = "mini.urdf", name: str = "mini_humanoid") -> dict:
    kp = {"pelvis": ("pelvis", (0, 0, -0.05)), "torso": ("torso", (0, 0, 0.25))}
    for side in ("left", "right"):
        kp |= {f"{side}_shoulder": (f"{side}_upper_arm", (0, 0, 0)), f"{side}_elbow": (f"{side}_forearm", (0, 0, 0)),
               f"{side}_wrist": (f"{side}_wrist_link", (0, 0, 0)), f"{side}_hand": (f"{side}_hand", (0, 0, -0.08)),
               f"{side}_hip": (f"{side}_thigh", (0, 0, 0)), f"{side}_knee": (f"{side}_shank", (0, 0, 0)),
               f"{side}_ankle": (f"{side}_foot", (0, 0, 0)), f"{side}_foot": (f"{side}_foot", (0.15, 0, -0.06))}
    from br_sdk.core.keypoints import KEYPOINTS

    return {
        "name": name, "display_name": "Mini humanoid", "version": "1",
        "source": {"file": urdf_file}, "root_link": "pelvis",
        "keypoints": {k: {"link": kp[k][0], "offset": list(kp[k][1])} for k in KEYPOINTS},
        "feet": {side: {"link": f"{side}_foot", "contact_points": [[0.15, 0.04, -0.06], [0.15, -0.04, -0.06],
                                                                  [-0.05, 0.04, -0.06], [-0.05, -0.04, -0.06]]}
                 for side in ("left", "right")},
        "nominal": {"root_height": ROOT_HEIGHT, "joints": {"left_elbow": -0.2, "right_elbow": -0.2}},
    }


def write_robot(folder: Path, *, urdf: str | None = None, spec: dict | None = None,
                name: str = "mini_humanoid") -> Path:
    """Write ``mini.urdf`` and ``embodiment.yaml`` into ``folder``; returns the spec path."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "mini.urdf").write_text(urdf if urdf is not None else urdf_text())
    p = folder / "embodiment.yaml"
    p.write_text(yaml.safe_dump(spec if spec is not None else spec_dict(name=name), sort_keys=False))
    return p


def mini_networks(emb):
    """A small randomly initialised (seed 0) shared model and head for ``emb``: (config, shared, head)."""
    import torch

    from br_sdk.nets.model import ModelConfig, SharedModel
    from br_sdk.retargeting.decoder import new_head

    cfg = ModelConfig(hidden=32, head_hidden=32, dilations=(1, 2), corrections=1)
    torch.manual_seed(0)
    shared, head = SharedModel(cfg), new_head(cfg, emb)
    for p in [*shared.parameters(), *head.orientation.parameters(), *head.joints.parameters(),
              *head.correctors.parameters()]:
        p.data.normal_(0, 0.05)
    return cfg, shared, head
