"""Robot description assets: find the description, normalise it for MuJoCo, compile it with ``MjSpec``.

Flow: :func:`resolve_source` (file / installed package / pinned git, with ``BR_SDK_ASSET_PATH`` mirrors)
→ :func:`prepare_description` (xacro expansion; URDF mesh paths made absolute, DAE/ASCII-STL converted
to binary STL with trimesh and cached under ``$BR_SDK_HOME/cache``, missing visual meshes dropped with a
warning, missing collision meshes an error) → :func:`build_mjspec` (free joint on the root, joint
selection, limit overrides, ground plane, position actuators) → ``spec.compile()``.

Nothing is ever written next to the description: its folder may be read-only.
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import os
import re
import shutil
import subprocess
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco

from br_sdk.core import paths
from br_sdk.core.errors import AssetError
from br_sdk.core.io import atomic_write_bytes, atomic_write_text
from br_sdk.robots.spec import EmbodimentSpec, SourceSpec

MUJOCO_MESH_FORMATS = {".stl", ".obj", ".msh"}
"""Mesh formats MuJoCo reads itself; everything else is converted to binary STL."""

GROUND_NAME = "ground"
ROOT_JOINT_NAME = "root"


class AssetWarning(UserWarning):
    """Something in a description was repaired (e.g. a missing visual mesh dropped)."""


# --------------------------------------------------------------------------------------------- sources
def resolve_source(source: SourceSpec, *, base_dir: Path | None = None, spec_file: str | None = None) -> Path:
    """Local path of the robot description file named by ``source``.

    Raises :class:`AssetError` naming the source and how to make it available.
    """
    where = spec_file or "spec"
    if source.kind == "file":
        p = Path(source.file).expanduser()
        if not p.is_absolute():
            p = (base_dir or Path.cwd()) / p
        if not p.is_file():
            raise AssetError(f"description file {p} does not exist", file=where, field="source.file",
                             fix="give a path relative to the spec's folder or an absolute path")
        return p.resolve()
    if source.kind == "package":
        try:
            dist = importlib.metadata.distribution(source.package)
        except importlib.metadata.PackageNotFoundError:
            raise AssetError(f"package {source.package!r} is not installed", file=where, field="source.package",
                             fix=f"pip install {source.package}") from None
        p = Path(str(dist.locate_file(source.path)))
        if not p.is_file():
            raise AssetError(f"{source.path} is not in the installed package {source.package} {dist.version}",
                             file=where, field="source.path",
                             fix="check the path against the package's files (pip show -f " + source.package + ")")
        return p.resolve()
    return _resolve_git(source, where)


def _resolve_git(source: SourceSpec, where: str) -> Path:
    if source.mirror:
        for root in paths.asset_path():
            p = root / source.mirror
            if p.is_file():
                return p.resolve()
    slug = re.sub(r"[^A-Za-z0-9]+", "_", source.git.removesuffix(".git").split("://")[-1]).strip("_")
    checkout = paths.cache_dir("git") / f"{slug}-{source.commit[:12]}"
    target = checkout / source.path
    if target.is_file():
        return target.resolve()
    hint = (f"set BR_SDK_ASSET_PATH to a folder that holds {source.mirror}, or " if source.mirror else "") + \
        f"clone {source.git} at {source.commit} into {checkout}"
    if shutil.which("git") is None:
        raise AssetError(f"cannot fetch {source.git}: git is not installed", file=where, field="source.git", fix=hint)
    tmp = checkout.with_name(checkout.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    cmds = [["git", "init", "-q", str(tmp)],
            ["git", "-C", str(tmp), "remote", "add", "origin", source.git],
            ["git", "-C", str(tmp), "fetch", "-q", "--depth", "1", "origin", source.commit],
            ["git", "-C", str(tmp), "checkout", "-q", "FETCH_HEAD"]]
    try:
        for cmd in cmds:
            subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=600,
                           env={**os.environ, "GIT_TERMINAL_PROMPT": "0"})
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as e:
        shutil.rmtree(tmp, ignore_errors=True)
        said = (getattr(e, "stderr", "") or "").strip().splitlines()
        raise AssetError(f"cannot fetch {source.git} at {source.commit}" + (f" ({said[-1]})" if said else ""),
                         file=where, field="source.git", fix=hint) from None
    shutil.rmtree(checkout, ignore_errors=True)
    tmp.rename(checkout)
    if not target.is_file():
        raise AssetError(f"{source.path} is not in {source.git} at {source.commit}", file=where,
                         field="source.path", fix="correct the path inside the repository")
    return target.resolve()


# ------------------------------------------------------------------------------------------ normalising
def _digest(*parts: object) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(str(p).encode())
        h.update(b"\0")
    return h.hexdigest()[:16]


def _is_ascii_stl(path: Path) -> bool:
    with path.open("rb") as f:
        head = f.read(84)
    if not head.lower().startswith(b"solid"):
        return False
    if len(head) < 84:
        return True
    n = int.from_bytes(head[80:84], "little")
    return path.stat().st_size != 84 + 50 * n


def _convert_mesh(src: Path) -> Path:
    """Binary STL copy of a mesh MuJoCo cannot read (DAE, ASCII STL, PLY, ...), cached by path and mtime."""
    import trimesh

    st = src.stat()
    out = paths.cache_dir("meshes") / f"{src.stem}-{_digest(src, st.st_mtime_ns, st.st_size)}.stl"
    if out.is_file():
        return out
    try:
        mesh = trimesh.load(src, force="mesh", process=False)
    except Exception as e:
        raise AssetError(f"cannot convert mesh {src} ({e})", field="mesh",
                         fix="re-export the mesh as binary STL or OBJ") from None
    if isinstance(mesh, trimesh.Scene):
        mesh = mesh.dump(concatenate=True)
    if len(getattr(mesh, "faces", [])) == 0:
        raise AssetError(f"mesh {src} has no faces", field="mesh", fix="re-export the mesh with its triangles")
    atomic_write_bytes(out, mesh.export(file_type="stl"))
    return out


def _resolve_mesh_uri(uri: str, urdf_dir: Path) -> Path:
    """Absolute path of a URDF mesh ``filename`` (``package://``, ``file://``, relative or absolute)."""
    if uri.startswith("file://"):
        return Path(uri[len("file://"):])
    if uri.startswith("package://"):
        pkg, _, rel = uri[len("package://"):].partition("/")
        # A ROS package folder is an ancestor of the URDF named like the package, or holds `rel` itself.
        for anc in [urdf_dir, *urdf_dir.parents]:
            for cand in (anc / pkg / rel, anc / rel) if anc.name != pkg else (anc / rel,):
                if cand.exists():
                    return cand
        return urdf_dir.parent / rel
    p = Path(uri)
    return p if p.is_absolute() else urdf_dir / p


def normalise_urdf(text: str, urdf_path: Path) -> str:
    """URDF text that MuJoCo compiles: absolute mesh paths, converted meshes, and a ``<mujoco>`` compiler block.

    Missing visual meshes are dropped (warning); a missing collision mesh raises :class:`AssetError`.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise AssetError(f"malformed XML ({e})", file=urdf_path, field="xml",
                         fix="fix the XML syntax at the line and column given") from None
    if root.tag != "robot":
        raise AssetError(f"root element is <{root.tag}>, not <robot>", file=urdf_path, field="robot",
                         fix="give a URDF file, or set source.format: mjcf for MJCF")
    urdf_dir = urdf_path.parent
    for link in root.findall("link"):
        for kind in ("visual", "collision"):
            for elem in list(link.findall(kind)):
                mesh = elem.find("geometry/mesh")
                if mesh is None:
                    continue
                uri = mesh.get("filename", "")
                p = _resolve_mesh_uri(uri, urdf_dir)
                if not p.is_file():
                    if kind == "visual":
                        warnings.warn(f"{urdf_path}: link {link.get('name')}: visual mesh {uri} not found; "
                                      "the visual is dropped", AssetWarning, stacklevel=2)
                        link.remove(elem)
                        continue
                    raise AssetError(f"link {link.get('name')!r}: collision mesh {uri} not found (looked at {p})",
                                     file=urdf_path, field=f"link[{link.get('name')}].collision.mesh",
                                     fix="restore the mesh file, correct its path, or replace the collision "
                                         "geometry with a primitive")
                if p.suffix.lower() not in MUJOCO_MESH_FORMATS or (p.suffix.lower() == ".stl" and _is_ascii_stl(p)):
                    p = _convert_mesh(p)
                mesh.set("filename", str(p.resolve()))
    for old in root.findall("mujoco"):
        root.remove(old)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", strippath="false", discardvisual="false", fusestatic="false",
                  balanceinertia="true", boundmass="1e-4", boundinertia="1e-8")
    return ET.tostring(root, encoding="unicode")


def expand_xacro(path: Path, args: dict[str, str]) -> str:
    """URDF text of a xacro file (no ROS needed unless the file uses ``$(find ...)``)."""
    import xacro

    try:
        doc = xacro.process_file(str(path), mappings=dict(args))
    except Exception as e:
        raise AssetError(f"xacro expansion failed ({str(e).splitlines()[0] if str(e) else type(e).__name__})",
                         file=path, field="source", fix="check the xacro file and source.xacro_args") from None
    return doc.toxml()


@dataclass(frozen=True)
class PreparedDescription:
    """A description MuJoCo can load: ``path`` and its ``format`` (``urdf`` or ``mjcf``)."""

    path: Path
    format: str
    original: Path


def prepare_description(spec: EmbodimentSpec, *, spec_file: str | None = None) -> PreparedDescription:
    """Resolve and normalise the spec's description; URDF/xacro results are cached under ``$BR_SDK_HOME``."""
    src = resolve_source(spec.source, base_dir=spec.base_dir, spec_file=spec_file)
    fmt = spec.source.format
    if fmt == "mjcf":
        return PreparedDescription(src, "mjcf", src)
    text = expand_xacro(src, spec.source.xacro_args) if fmt == "xacro" else src.read_text(errors="replace")
    out_text = normalise_urdf(text, src)
    out = paths.cache_dir("descriptions") / f"{spec.name}-{_digest(src, out_text)}.urdf"
    if not out.is_file():
        atomic_write_text(out, out_text)
    return PreparedDescription(out, "urdf", src)


# ------------------------------------------------------------------------------------------- compiling
def _load_mjspec(desc: PreparedDescription) -> mujoco.MjSpec:
    try:
        ms = mujoco.MjSpec.from_file(str(desc.path))
    except Exception as e:
        raise AssetError(f"MuJoCo cannot parse the description ({str(e).strip().splitlines()[0]})",
                         file=desc.original, field="description",
                         fix="fix the element the message names") from None
    if desc.format == "mjcf":
        # Make asset folders absolute so the exported MJCF stands alone.
        base = desc.path.parent
        ms.meshdir = str((base / (ms.meshdir or "")).resolve())
        ms.texturedir = str((base / (ms.texturedir or "")).resolve())
    return ms


def build_mjspec(spec: EmbodimentSpec, desc: PreparedDescription, *, where: str = "spec") -> mujoco.MjSpec:
    """The ``MjSpec`` of the embodiment: free root, selected joints, limits, ground plane, position actuators."""
    ms = _load_mjspec(desc)
    bodies = {b.name: b for b in ms.bodies if b.name}
    top = [b for b in ms.worldbody.bodies]
    if spec.root_link not in bodies:
        raise AssetError(f"root link {spec.root_link!r} is not a link of the description", file=where,
                         field="root_link", fix=f"use the tree's root link ({', '.join(b.name for b in top)})")
    root = bodies[spec.root_link]
    if root not in top:
        raise AssetError(f"root link {spec.root_link!r} is not the root of the kinematic tree", file=where,
                         field="root_link", fix=f"use the tree's root link ({', '.join(b.name for b in top)})")
    if len(top) != 1:
        raise AssetError(f"the description has {len(top)} separate trees ({', '.join(b.name for b in top)})",
                         file=desc.original, field="worldbody", fix="describe one robot per file")

    # free joint on the root (MJCFs may already have one)
    free = [j for j in root.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    if not free:
        for j in list(root.joints):
            raise AssetError(f"root link {spec.root_link!r} carries joint {j.name!r}", file=where,
                             field="root_link", fix="make the floating base the root link")
        root.add_freejoint(name=ROOT_JOINT_NAME)

    # joint selection: drop what is not a DoF (welded at zero)
    names = [j.name for j in ms.joints if j.type != mujoco.mjtJoint.mjJNT_FREE]
    unknown = [n for n in (spec.joints.include or []) + spec.joints.exclude if n not in names]
    if unknown:
        raise AssetError(f"unknown joint(s) {', '.join(unknown)}", file=where, field="joints",
                         fix="use joint names of the description (br-sdk show NAME lists them)")
    keep = set(spec.joints.include) if spec.joints.include is not None else set(names)
    keep -= set(spec.joints.exclude)
    # actuators, sensors, keyframes, tendons, equalities refer to joints and qpos: rebuild what we need
    for coll in (ms.actuators, ms.sensors, ms.keys, ms.equalities, ms.tendons):
        for el in list(coll):
            ms.delete(el)
    for j in list(ms.joints):
        if j.type == mujoco.mjtJoint.mjJNT_FREE:
            continue
        if j.name not in keep:
            ms.delete(j)
        elif j.type not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            raise AssetError(f"joint {j.name!r} is a ball joint; only hinge and slide joints are DoF", file=where,
                             field="joints", fix="exclude it or split it into hinges")

    joints = {j.name: j for j in ms.joints if j.type != mujoco.mjtJoint.mjJNT_FREE}
    for name, lim in spec.limits.items():
        if name not in joints:
            raise AssetError(f"limit override for unknown joint {name!r}", file=where, field=f"limits.{name}",
                             fix="use a DoF joint name (br-sdk show NAME lists them)")
        lo, hi = joints[name].range
        if lim.lower is not None or lim.upper is not None:
            joints[name].range = [lim.lower if lim.lower is not None else lo,
                                  lim.upper if lim.upper is not None else hi]
            joints[name].limited = mujoco.mjtLimited.mjLIMITED_TRUE

    if not any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in ms.worldbody.geoms):
        ms.worldbody.add_geom(name=GROUND_NAME, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                              rgba=[0.8, 0.8, 0.8, 1])
    if not list(ms.worldbody.lights):
        ms.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    return ms


def add_position_actuators(ms: mujoco.MjSpec, efforts: dict[str, float], kp: float = 200.0, kv: float = 5.0) -> None:
    """One position actuator per DoF joint: ``ctrlrange`` inherits the joint's range, ``forcerange`` its effort."""
    for j in ms.joints:
        if j.type == mujoco.mjtJoint.mjJNT_FREE:
            continue
        act = ms.add_actuator(name=j.name, target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, kv=kv)
        limited = j.limited == mujoco.mjtLimited.mjLIMITED_TRUE or (
            j.limited == mujoco.mjtLimited.mjLIMITED_AUTO and j.range[0] < j.range[1])
        if limited:
            act.inheritrange = 1.0
        eff = efforts.get(j.name) or (j.actfrcrange[1] if j.actfrclimited == mujoco.mjtLimited.mjLIMITED_TRUE
                                      else None)
        if eff:
            act.forcerange = [-eff, eff]
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE


def compile_spec(ms: mujoco.MjSpec, *, where: str = "spec") -> mujoco.MjModel:
    try:
        return ms.compile()
    except Exception as e:
        raise AssetError(f"MuJoCo cannot compile the model ({str(e).strip().splitlines()[0]})", file=where,
                         field="description", fix="fix the element the message names") from None


def description_limits(desc: PreparedDescription, attr: str) -> dict[str, float]:
    """Positive ``<limit attr="...">`` values by joint name from a URDF (``effort`` N·m or N, ``velocity`` rad/s
    or m/s); empty for MJCF, whose actuators are rebuilt."""
    if desc.format != "urdf":
        return {}
    out = {}
    for j in ET.parse(desc.path).getroot().findall("joint"):
        lim = j.find("limit")
        if lim is not None and lim.get(attr) and float(lim.get(attr)) > 0:
            out[j.get("name")] = float(lim.get(attr))
    return out
