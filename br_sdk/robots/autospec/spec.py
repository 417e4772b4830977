"""From a description to a proposed, rendered embodiment spec (the library side of ``br-sdk new-robot``)."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from br_sdk.core import paths
from br_sdk.core.errors import SpecError
from br_sdk.core.io import atomic_write_text
from br_sdk.core.keypoints import KEYPOINTS
from br_sdk.robots import assets
from br_sdk.robots.autospec.analysis import Analysis, Guess, Missing, Point
from br_sdk.robots.spec import EmbodimentSpec, SourceSpec

TEMPLATE = "embodiment.yaml.j2"


class PartialHumanoidError(SpecError):
    """The description is not a full humanoid: some of the 18 keypoints cannot be placed (``missing``)."""

    def __init__(self, missing: list[str], why: str, *, file: str | Path | None = None) -> None:
        self.missing = list(missing)
        super().__init__(f"cannot place {len(missing)} of the 18 keypoints ({', '.join(missing)}): {why}",
                         file=file, field="keypoints",
                         fix="give the description of a full humanoid (two legs, two arms), or write these "
                             "keypoints by hand from a spec of a similar robot")


def parse_source(text: str) -> SourceSpec:
    """A :class:`SourceSpec` from the CLI's SOURCE: a file path (urdf/xml/xacro) or ``package:DIST:PATH``."""
    if text.startswith("package:"):
        parts = text.split(":", 2)
        if len(parts) != 3 or not parts[1] or not parts[2]:
            raise SpecError(f"{text!r} is not package:DIST:PATH", field="SOURCE",
                            fix="e.g. package:example-robot-data:cmeel.prefix/share/.../robot.urdf")
        return _source(package=parts[1], path=parts[2])
    p = Path(text).expanduser().resolve()
    if not p.is_file():
        raise SpecError(f"description file {p} does not exist", file=p, field="SOURCE",
                        fix="give the path of a URDF, MJCF or xacro file, or package:DIST:PATH")
    return _source(file=str(p))


def _source(**kw: str) -> SourceSpec:
    try:
        return SourceSpec(**kw)
    except ValueError as e:
        msg = str(e).splitlines()[-1].strip().removeprefix("Value error, ")
        raise SpecError(msg, file=kw.get("file") or kw.get("path"), field="SOURCE",
                        fix="use a .urdf, .xml (MJCF) or .xacro file") from None


@dataclass
class Proposal:
    """A proposed spec: ``spec`` (validated model), every guess, the facing found and the rendered YAML ``text``."""

    spec: EmbodimentSpec
    guesses: list[Guess]
    facing: str
    description: Path
    text: str = ""
    comments: dict[str, str] = field(default_factory=dict)

    def review(self) -> list[Guess]:
        """The guesses a human should look at (confidence below high, or a note)."""
        return [g for g in self.guesses if g.needs_review]

    def to_dict(self) -> dict:
        return {"name": self.spec.name, "facing": self.facing, "description_file": str(self.description),
                "guesses": [g.to_dict() for g in self.guesses],
                "needs_review": [g.field for g in self.review()]}


def _provisional_model(source: SourceSpec, name: str):
    """Compile the description with the SDK's pipeline (free root, ground) on a minimal spec."""
    probe = {"name": name, "display_name": name, "source": source.model_dump(exclude_none=True), "root_link": "?",
             "keypoints": {k: {"link": "?"} for k in KEYPOINTS},
             "feet": {s: {"link": "?", "contact_points": [[0, 0, 0]]} for s in ("left", "right")},
             "nominal": {"root_height": 1.0}}
    spec = EmbodimentSpec.from_dict(probe)
    where = str(source.file or source.path)
    desc = assets.prepare_description(spec, spec_file=where)
    top = [b.name for b in assets._load_mjspec(desc).worldbody.bodies]  # the tree's root: the floating base
    probe["root_link"] = top[0] if top else "?"
    spec = EmbodimentSpec.from_dict(probe)
    ms = assets.build_mjspec(spec, desc, where=where)
    return assets.compile_spec(ms, where=where), desc, probe["root_link"]


def _r(v: np.ndarray | float, nd: int = 4) -> list[float] | float:
    if np.ndim(v) == 0:
        return round(float(v), nd) + 0.0
    return [round(float(x), nd) + 0.0 for x in v]


def propose(source: SourceSpec | str, name: str, *, display_name: str | None = None) -> Proposal:
    """Analyse a humanoid description and propose its embodiment spec (raises :class:`PartialHumanoidError`)."""
    src = parse_source(source) if isinstance(source, str) else source
    model, desc, root = _provisional_model(src, name)
    try:
        an = Analysis(model)
    except Missing as e:
        raise PartialHumanoidError(e.keypoints, e.why, file=desc.original) from None
    q, root_height, pose_guesses = an.solve_pose()
    an.nominal_points(q)
    z = an.z
    dof = an.dof_joints()
    allj = [j for j in range(1, model.njnt)]
    exclude = [z.joint_name(j) for j in allj if j not in dof]
    guesses = [g for g in an.guesses]
    comments: dict[str, str] = {}

    def note(fld: str, p: Point | Guess, value: object) -> None:
        g = p if isinstance(p, Guess) else Guess(fld, value, p.method, p.confidence, p.notes)
        g.field = fld
        guesses.append(g)
        comments[fld] = f"{g.method} [confidence: {g.confidence}]" + "".join(f"; {n}" for n in g.notes)

    note("root_link", Guess("root_link", root, "root of the kinematic tree (the floating base)"), root)
    excl_notes = []
    immobile = [z.joint_name(j) for j in allj if j not in dof and z.m.jnt_type[j] in (2, 3) and not z.is_movable(j)]
    if immobile:
        excl_notes.append(f"immobile (range < 0.01): {', '.join(immobile)}")
    note("joints.exclude", Guess("joints.exclude", exclude,
                                 f"welded at 0: joints off the limb and spine chains (head, fingers, toes, ...)"
                                 f"{'; ' + excl_notes[0] if excl_notes else ''}. DoF = the remaining {len(dof)}",
                                 "high" if len(exclude) < 0.5 * max(len(allj), 1) else "medium"), exclude)
    kps = {}
    for k in KEYPOINTS:
        p = an.points[k]
        kps[k] = {"link": p.link, "offset": _r(p.offset)}
        note(f"keypoints.{k}", p, kps[k])
    feet = {}
    for s in ("left", "right"):
        link, corners, p = an.feet[s]
        feet[s] = {"link": link, "contact_points": [_r(c) for c in corners]}
        note(f"feet.{s}", p, feet[s])
    joints = {}
    for j, v in q.items():  # rounded to 0.1 mrad towards the inside of the limits
        lo, hi = z.limits(j)
        r = min(max(_r(v), np.ceil(lo * 1e4) / 1e4), np.floor(hi * 1e4) / 1e4)
        if abs(r) > 0:
            joints[z.joint_name(j)] = float(r)
    for g in pose_guesses:
        note(g.field, g, g.value)
    nominal = {"root_height": _r(root_height), "root_quat": _r(an.root_quat, 6), "joints": joints}
    data = {"name": name, "display_name": display_name or name.replace("_", " ").title(), "version": "1",
            "source": src.model_dump(exclude_none=True, exclude_defaults=True) | {"format": src.format},
            "root_link": root, "joints": {"exclude": exclude} if exclude else {}, "keypoints": kps, "feet": feet,
            "nominal": nominal}
    spec = EmbodimentSpec.from_dict(data)
    prop = Proposal(spec, guesses, an.facing, desc.original, comments=comments)
    prop.text = render_yaml(prop, data)
    return prop


def _flow(v: object) -> str:
    """One-line YAML (JSON is YAML) for a value."""
    return json.dumps(v, ensure_ascii=False)


def render_yaml(prop: Proposal, data: dict) -> str:
    """The spec's YAML from ``templates/embodiment.yaml.j2``, a comment on each derived field."""
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(paths.TEMPLATES_DIR)), undefined=jinja2.StrictUndefined,
                             keep_trailing_newline=True, autoescape=False)
    env.filters["flow"] = _flow
    c = {k: " ".join(v.split()) for k, v in prop.comments.items()}
    text = env.get_template(TEMPLATE).render(d=data, c=c, facing=prop.facing, description=str(prop.description),
                                             review=[g.field for g in prop.review()])
    EmbodimentSpec.model_validate(__import__("yaml").safe_load(text))  # the template stays in step with the model
    return text


def write_spec(prop: Proposal, out_dir: str | Path) -> Path:
    """Write ``out_dir/embodiment.yaml`` atomically; returns its path."""
    return atomic_write_text(Path(out_dir) / "embodiment.yaml", prop.text)
