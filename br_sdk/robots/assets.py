"""Robot description assets: find the description, normalise it for MuJoCo, compile it with ``MjSpec``.

Flow: :func:`resolve_source` (file / installed package / pinned git, with ``BR_SDK_ASSET_PATH`` mirrors)
→ :func:`prepare_description` (xacro expansion; URDF mesh paths made absolute, DAE/ASCII-STL converted
to binary STL with trimesh and cached under ``$BR_SDK_HOME/cache``, missing visual meshes dropped with a
warning, missing collision meshes an error) → :func:`build_mjspec` (free joint on the root, joint
selection, limit overrides, ground plane, position actuators) → ``spec.compile()``.

Nothing is ever written next to the description: its folder may be read-only. A spec is data: every file it
leads to stays inside the source's root (:func:`locate_source`), git gets ``--`` before the URL and the commit,
and xacro, which is code, runs code only when trusted (:func:`expand_xacro`).
"""
from __future__ import annotations

import ast
import contextlib
import contextvars
import hashlib
import importlib.metadata
import os
import re
import shutil
import subprocess
import threading
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator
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
def is_inside(path: Path, root: Path) -> bool:
    """Whether ``path`` lies in ``root`` once both are resolved (links followed, '..' removed)."""
    try:
        Path(path).resolve().relative_to(Path(root).resolve())
    except ValueError:
        return False
    return True


def _confined(path: Path, root: Path, *, what: str, file: str | Path, field: str) -> Path:
    """``path`` resolved, or :class:`AssetError` when it leaves ``root`` (by '..', an absolute path or a link)."""
    if not is_inside(path, root):
        raise AssetError(f"{what} resolves to {Path(path).resolve()}, outside {Path(root).resolve()}", file=file,
                         field=field, fix=f"keep it inside {Path(root).resolve()} (no '..' or links leading out)")
    return Path(path).resolve()


def _rmtree_in_cache(path: Path) -> None:
    """``shutil.rmtree`` for a folder of the git cache only: anything else is a bug, never a deletion."""
    cache = paths.cache_dir("git")
    if Path(path).resolve().parent != cache.resolve():
        raise AssetError(f"refusing to delete {path}: it is not a folder of the git cache {cache}", field="source",
                         fix="report this: a checkout path left the cache")
    shutil.rmtree(path, ignore_errors=True)


def resolve_source(source: SourceSpec, *, base_dir: Path | None = None, spec_file: str | None = None) -> Path:
    """Local path of the robot description file named by ``source``.

    Raises :class:`AssetError` naming the source and how to make it available.
    """
    return locate_source(source, base_dir=base_dir, spec_file=spec_file)[0]


def locate_source(source: SourceSpec, *, base_dir: Path | None = None,
                  spec_file: str | None = None) -> tuple[Path, Path]:
    """``(description, root)``: the description file and the folder it and its meshes/includes must stay in.

    The root is the spec's folder for a relative ``file`` (for an absolute one, :func:`_absolute_file_root`),
    the distribution's install root for a ``package``, the ``BR_SDK_ASSET_PATH`` folder holding the ``mirror``,
    or the checkout in the git cache.
    """
    where = spec_file or "spec"
    if source.kind == "file":
        p = Path(source.file).expanduser()
        if not p.is_absolute():
            root = (base_dir or Path.cwd()).resolve()
            p = root / p
        else:
            root = _absolute_file_root(p.resolve())
        if not p.is_file():
            raise AssetError(f"description file {p} does not exist", file=where, field="source.file",
                             fix="give a path relative to the spec's folder or an absolute path")
        return _confined(p, root, what=f"description file {source.file}", file=where, field="source.file"), root
    if source.kind == "package":
        try:
            dist = importlib.metadata.distribution(source.package)
        except importlib.metadata.PackageNotFoundError:
            raise AssetError(f"package {source.package!r} is not installed", file=where, field="source.package",
                             fix=f"pip install {source.package}") from None
        root = Path(str(dist.locate_file(""))).resolve()
        p = Path(str(dist.locate_file(source.path)))
        if not p.is_file():
            raise AssetError(f"{source.path} is not in the installed package {source.package} {dist.version}",
                             file=where, field="source.path",
                             fix="check the path against the package's files (pip show -f " + source.package + ")")
        return _confined(p, root, what=f"{source.path}", file=where, field="source.path"), root
    return _resolve_git(source, where)


def _absolute_file_root(description: Path) -> Path:
    """Root of a description named by an absolute path (what ``register`` and ``new-robot`` write): the folder
    above the ROS package holding it (nearest ancestor with a ``package.xml``; sibling packages are often
    named in ``package://`` URIs), else the folder above the description's (``urdf/`` beside ``meshes/``)."""
    for anc in description.parents:
        if (anc / "package.xml").is_file():
            return anc.parent
    return description.parent.parent


GIT_PROTOCOLS = "https:http:ssh:git:file"
"""Transports a ``git`` source may use (``GIT_ALLOW_PROTOCOL``): no ``ext::`` or other remote helpers."""


def _resolve_git(source: SourceSpec, where: str) -> tuple[Path, Path]:
    if source.mirror:
        for root in paths.asset_path():
            p = root / source.mirror
            if p.is_file():
                return _confined(p, root, what=f"mirror {source.mirror}", file=where,
                                 field="source.mirror"), root.resolve()
    cache = paths.cache_dir("git").resolve()
    slug = re.sub(r"[^A-Za-z0-9]+", "_", source.git.removesuffix(".git").split("://")[-1]).strip("_")
    commit = source.commit.lower()
    checkout = cache / f"{slug}-{commit[:12]}"
    if not re.fullmatch(r"[0-9a-f]{40}", commit) or checkout.parent != cache:
        raise AssetError(f"commit {source.commit!r} is not a 40-hex-digit commit id", file=where,
                         field="source.commit", fix="give the full SHA of the pinned commit (git rev-parse HEAD)")
    target = checkout / source.path
    if target.is_file():
        return _confined(target, checkout, what=f"{source.path}", file=where, field="source.path"), checkout
    hint = (f"set BR_SDK_ASSET_PATH to a folder that holds {source.mirror}, or " if source.mirror else "") + \
        f"clone {source.git} at {source.commit} into {checkout}"
    if shutil.which("git") is None:
        raise AssetError(f"cannot fetch {source.git}: git is not installed", file=where, field="source.git", fix=hint)
    tmp = checkout.with_name(checkout.name + ".partial")
    _rmtree_in_cache(tmp)
    # `--` ends the options: the URL and the commit can never be read as options (--upload-pack=...).
    safe = ["-c", "protocol.ext.allow=never", "-c", "core.hooksPath=/dev/null"]
    cmds = [["git", *safe, "init", "-q", "--", str(tmp)],
            ["git", *safe, "-C", str(tmp), "fetch", "-q", "--depth", "1", "--", source.git, commit],
            ["git", *safe, "-C", str(tmp), "-c", "advice.detachedHead=false", "checkout", "-q", "FETCH_HEAD"]]
    env = {**os.environ, "GIT_TERMINAL_PROMPT": "0", "GIT_ALLOW_PROTOCOL": GIT_PROTOCOLS,
           "GIT_PROTOCOL_FROM_USER": "0"}
    try:
        for cmd in cmds:
            subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=600, env=env)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as e:
        _rmtree_in_cache(tmp)
        said = (getattr(e, "stderr", "") or "").strip().splitlines()
        raise AssetError(f"cannot fetch {source.git} at {source.commit}" + (f" ({said[-1]})" if said else ""),
                         file=where, field="source.git", fix=hint) from None
    _rmtree_in_cache(checkout)
    tmp.rename(checkout)
    if not target.is_file():
        raise AssetError(f"{source.path} is not in {source.git} at {source.commit}", file=where,
                         field="source.path", fix="correct the path inside the repository")
    return _confined(target, checkout, what=f"{source.path}", file=where, field="source.path"), checkout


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


def _resolve_mesh_uri(uri: str, urdf_dir: Path, root: Path | None = None) -> Path:
    """Absolute path of a URDF mesh ``filename`` (``package://``, ``file://``, relative or absolute).

    A ``package://`` folder is looked for among the URDF's ancestors, up to ``root`` when one is given.
    """
    if uri.startswith("file://"):
        return Path(uri[len("file://"):])
    if uri.startswith("package://"):
        pkg, _, rel = uri[len("package://"):].partition("/")
        # A ROS package folder is an ancestor of the URDF named like the package, or holds `rel` itself.
        ancestors = [urdf_dir, *urdf_dir.parents]
        if root is not None:
            ancestors = [a for a in ancestors if is_inside(a, root)]
        for anc in ancestors:
            for cand in (anc / pkg / rel, anc / rel) if anc.name != pkg else (anc / rel,):
                if cand.exists():
                    return cand
        return urdf_dir.parent / rel
    p = Path(uri)
    return p if p.is_absolute() else urdf_dir / p


def normalise_urdf(text: str, urdf_path: Path, within: Path | None = None) -> str:
    """URDF text that MuJoCo compiles: absolute mesh paths, converted meshes, and a ``<mujoco>`` compiler block.

    Missing visual meshes are dropped (warning); a missing collision mesh raises :class:`AssetError`, and so
    does a mesh path that leaves ``within`` (the description's root, :func:`locate_source`) when one is given.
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
                p = _resolve_mesh_uri(uri, urdf_dir, within)
                if within is not None:
                    _confined(p, within, what=f"link {link.get('name')!r}: {kind} mesh {uri}", file=urdf_path,
                              field=f"link[{link.get('name')}].{kind}.mesh")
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


_TRUST: contextvars.ContextVar[bool] = contextvars.ContextVar("br_sdk_trust_code", default=False)
_XACRO_LOCK = threading.Lock()


@contextlib.contextmanager
def trusting_code(trust: bool = True) -> Iterator[None]:
    """Within the block, descriptions are expanded with ``trust`` (as if each call passed ``trust=trust``).

    For callers that reach :func:`prepare_description` through code that has no ``trust`` keyword
    (``br-sdk new-robot --trust`` around :func:`br_sdk.robots.autospec.propose`).
    """
    token = _TRUST.set(bool(trust))
    try:
        yield
    finally:
        _TRUST.reset(token)


class _Refused(Exception):
    """Raised inside xacro's evaluation to stop it; carries the user-facing :class:`AssetError`."""

    def __init__(self, error: AssetError) -> None:
        super().__init__(error.line())
        self.error = error


_XACRO_NODES = (ast.Expression, ast.Constant, ast.Name, ast.Attribute, ast.Load, ast.BinOp, ast.UnaryOp, ast.BoolOp,
                ast.Compare, ast.IfExp, ast.Call, ast.keyword, ast.Subscript, ast.Slice, ast.Tuple, ast.List,
                ast.Dict, ast.Set, ast.JoinedStr, ast.FormattedValue, ast.operator, ast.unaryop, ast.boolop,
                ast.cmpop)
"""Syntax an untrusted ``${...}`` may use: arithmetic, comparisons, calls, indexing, literals. No lambdas,
comprehensions or generators (a generator's frame leads to globals)."""
_XACRO_DENIED = frozenset({"vars", "type", "getattr", "setattr", "delattr", "eval", "exec", "compile", "open",
                           "globals", "locals", "breakpoint", "input", "help", "format_map", "mro",
                           "import", "exit", "quit", "memoryview", "object", "super", "classmethod",
                           "staticmethod", "property", "dir", "id", "print"})
"""Names an untrusted ``${...}`` may not use. xacro's ``${...}`` has no builtins, but it exposes ``python.type``
and ``python.vars``, from which a string such as ``'__subclasses__'`` reaches every class, modules and ``os``."""


class _Removed:
    """Stands in for ``type``/``vars`` in an untrusted xacro's namespace: calling it is a refusal."""

    __slots__ = ("_name", "_path")

    def __init__(self, name: str, path: Path) -> None:
        self._name, self._path = name, path

    def __call__(self, *args: object, **kwargs: object) -> None:
        raise _Refused(AssetError(
            f"xacro expression calls python.{self._name}, which reaches Python's internals (classes, modules, os); "
            "xacro is code", file=self._path, field="xacro",
            fix="rewrite the expression, or pass --trust (API: trust=True) if you trust this file to run code"))


_XACRO_UNSAFE_SYMBOLS = ("type", "vars")
"""Replaced by :class:`_Removed` in xacro's namespace and its ``python`` namespace for an untrusted file (the
AST check alone does not see ``python['ty' + 'pe']``)."""


def _check_xacro_expression(expr: str, path: Path) -> None:
    """Raise :class:`_Refused` unless ``expr`` (the text of a ``${...}``) only computes with what it is given."""
    def refuse(what: str) -> None:
        shown = " ".join(expr.split())
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        raise _Refused(AssetError(
            f"xacro expression ${{{shown}}} {what}; xacro is code and untrusted xacro may only compute "
            "with numbers, strings, properties and math", file=path, field="xacro",
            fix="rewrite the expression, or pass --trust (API: trust=True) if you trust this file to run code"))

    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError:
        return  # xacro itself reports the syntax error
    for node in ast.walk(tree):
        if not isinstance(node, _XACRO_NODES):
            refuse(f"uses {type(node).__name__}")
        name = node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute) else None
        if name is not None and (name.startswith("_") or name in _XACRO_DENIED or (
                isinstance(node, ast.Attribute) and name.startswith(("gi_", "f_", "tb_", "cr_", "ag_")))):
            refuse(f"uses {name!r}")
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and "__" in node.value:
            refuse("holds a double-underscore string")


@contextlib.contextmanager
def _restricted_xacro(xacro_mod: object, path: Path, root: Path) -> Iterator[None]:
    """Run xacro with ``$(eval ...)`` refused, ``type``/``vars`` replaced (:class:`_Removed`), ``${...}`` checked
    by :func:`_check_xacro_expression` and includes and ``xacro.load_yaml`` files kept inside ``root``. Patches
    the module's hooks (xacro looks them up at call time) and restores them; the caller holds ``_XACRO_LOCK``."""
    orig_eval, orig_ext, orig_abs = xacro_mod.safe_eval, xacro_mod.eval_extension, xacro_mod.abs_filename_spec
    orig_symbols = xacro_mod._global_symbols
    # Without type and vars (reachable by subscript too: python['ty' + 'pe']) nothing in xacro's namespace
    # leads from a value to its class's subclasses, a module or a function's globals.
    symbols = xacro_mod.create_global_symbols()
    for ns in (symbols, symbols.get("python", {})):
        for name in _XACRO_UNSAFE_SYMBOLS:
            if name in ns:
                dict.__setitem__(ns, name, _Removed(name, path))

    def safe_eval(expr: str, globals: dict, locals: dict | None = None) -> object:
        _check_xacro_expression(str(expr), path)
        return orig_eval(expr, globals, locals)

    def eval_extension(s: str) -> object:
        if re.match(r"\$\(\s*eval\b", s) or re.search(r"\$\(\s*eval\s", s):
            raise _Refused(AssetError(
                f"{' '.join(s.split())[:60]}: $(eval ...) runs Python with all of its builtins (imports, files, "
                "commands)",
                file=path, field="xacro", fix="replace it with ${...} arithmetic, or pass --trust (API: "
                                               "trust=True) if you trust this file to run code"))
        return orig_ext(s)

    def abs_filename_spec(spec: str) -> str:
        p = orig_abs(spec)
        if not is_inside(Path(p), root):
            raise _Refused(AssetError(f"xacro include or yaml file {spec} resolves to {Path(p).resolve()}, outside "
                                      f"{root}", file=path, field="xacro.include",
                                      fix=f"keep included files inside {root}, or pass --trust (API: trust=True)"))
        return p

    xacro_mod.safe_eval, xacro_mod.eval_extension = safe_eval, eval_extension
    xacro_mod.abs_filename_spec, xacro_mod._global_symbols = abs_filename_spec, symbols
    try:
        yield
    finally:
        xacro_mod.safe_eval, xacro_mod.eval_extension = orig_eval, orig_ext
        xacro_mod.abs_filename_spec, xacro_mod._global_symbols = orig_abs, orig_symbols


def _refusal_in(e: BaseException) -> AssetError | None:
    """The :class:`AssetError` of a :class:`_Refused` somewhere in xacro's wrapping of ``e``."""
    seen: set[int] = set()
    todo: list[BaseException | None] = [e]
    while todo:
        x = todo.pop()
        if x is None or id(x) in seen:
            continue
        seen.add(id(x))
        if isinstance(x, _Refused):
            return x.error
        todo += [getattr(x, "exc", None), x.__cause__, x.__context__]
    return None


def expand_xacro(path: Path, args: dict[str, str], *, trust: bool | None = None, root: Path | None = None) -> str:
    """URDF text of a xacro file (no ROS needed unless the file uses ``$(find ...)``).

    xacro is code: ``$(eval ...)`` runs Python with its builtins, and ``${...}`` reaches them through what xacro
    exposes. Unless ``trust`` (default: :func:`trusting_code`'s setting), ``$(eval ...)`` is refused, each
    ``${...}`` may only compute (:func:`_check_xacro_expression`) and included files stay inside ``root``
    (default: the xacro's folder); a refusal is an :class:`AssetError` naming the construct.
    """
    import xacro

    trust = _TRUST.get() if trust is None else trust
    guard = contextlib.nullcontext() if trust else _restricted_xacro(xacro, path, Path(root or path.parent).resolve())
    try:
        with _XACRO_LOCK, guard:  # xacro keeps its state in module globals: one expansion at a time
            doc = xacro.process_file(str(path), mappings=dict(args))
    except Exception as e:
        refused = _refusal_in(e)
        if refused is not None:
            raise refused from None
        raise AssetError(f"xacro expansion failed ({str(e).splitlines()[0] if str(e) else type(e).__name__})",
                         file=path, field="source", fix="check the xacro file and source.xacro_args") from None
    return doc.toxml()


@dataclass(frozen=True)
class PreparedDescription:
    """A description MuJoCo can load: ``path`` and its ``format`` (``urdf`` or ``mjcf``)."""

    path: Path
    format: str
    original: Path
    root: Path | None = None
    """The folder the description's files must stay in (:func:`locate_source`); None: not checked."""


def prepare_description(spec: EmbodimentSpec, *, spec_file: str | None = None,
                        trust: bool | None = None) -> PreparedDescription:
    """Resolve and normalise the spec's description; URDF/xacro results are cached under ``$BR_SDK_HOME``.

    ``trust`` lets a xacro run code (:func:`expand_xacro`; default: :func:`trusting_code`'s setting). Every
    file the description names (meshes, MJCF includes and assets, xacro includes) must stay inside its root.
    """
    src, root = locate_source(spec.source, base_dir=spec.base_dir, spec_file=spec_file)
    fmt = spec.source.format
    if fmt == "mjcf":
        check_mjcf_files(src, root)
        return PreparedDescription(src, "mjcf", src, root)
    text = expand_xacro(src, spec.source.xacro_args, trust=trust, root=root) if fmt == "xacro" else \
        src.read_text(errors="replace")
    out_text = normalise_urdf(text, src, root)
    out = paths.cache_dir("descriptions") / f"{spec.name}-{_digest(src, out_text)}.urdf"
    if not out.is_file():
        atomic_write_text(out, out_text)
    return PreparedDescription(out, "urdf", src, root)


_MJCF_FILE_TAGS = ("include", "model")
"""MJCF elements whose ``file`` MuJoCo reads while parsing (before any asset check on the parsed spec)."""


def check_mjcf_files(path: Path, root: Path) -> None:
    """Raise :class:`AssetError` when an MJCF ``<include file>`` / ``<model file>`` (followed recursively) leaves
    ``root``. Include paths are relative to the main file's folder, as MuJoCo reads them. The mesh and texture
    files of an attached ``<model>`` are not checked here (those of the main model are, after parsing)."""
    todo: list[tuple[Path, Path]] = [(path, path.parent)]  # (file, the folder its includes are relative to)
    seen: set[Path] = set()
    while todo:
        f, base = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        try:
            tree = ET.parse(f)
        except (ET.ParseError, OSError):
            continue  # MuJoCo reports what it cannot read
        for el in tree.iter():
            if el.tag in _MJCF_FILE_TAGS and el.get("file"):
                p = Path(el.get("file"))
                p = _confined(p if p.is_absolute() else base / p, root, what=f"<{el.tag} file={el.get('file')!r}>",
                              file=f, field=f"{el.tag}.file")
                # an attached <model> is a model of its own: its includes are relative to its folder
                todo.append((p, base if el.tag == "include" else p.parent))


def _check_mjcf_assets(ms: mujoco.MjSpec, desc: PreparedDescription) -> None:
    """Mesh, texture, height-field and skin files of a parsed MJCF, and its asset folders, stay in the root."""
    root = desc.root
    meshdir, texturedir = Path(ms.meshdir), Path(ms.texturedir)
    for d, name in ((meshdir, "compiler.meshdir"), (texturedir, "compiler.texturedir")):
        _confined(d, root, what=f"{name} {d}", file=desc.original, field=name)
    # MuJoCo reads mesh, height-field and skin files from meshdir, textures from texturedir
    for kind, items, d in (("mesh", ms.meshes, meshdir), ("hfield", ms.hfields, meshdir),
                           ("skin", ms.skins, meshdir), ("texture", ms.textures, texturedir)):
        for el in items:
            files = [el.file] + (list(el.cubefiles) if kind == "texture" else [])
            for f in (f for f in files if f):
                _confined(d / f, root, what=f"{kind} {el.name or ''} file {f}", file=desc.original,
                          field=f"{kind}.file")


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
        if desc.root is not None:
            _check_mjcf_assets(ms, desc)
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
