"""``br-sdk new-plugin``: render ``templates/plugin/`` into a pip-installable package that ships embodiments."""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import yaml

from br_sdk.core import paths
from br_sdk.core.errors import SpecError
from br_sdk.core.io import atomic_write_text
from br_sdk.robots.spec import EmbodimentSpec

_DIST = re.compile(r"^[A-Za-z][A-Za-z0-9._-]*$")


def render_plugin(name: str, out_dir: str | Path, robots: list[str | Path] = ()) -> Path:
    """Write the package ``out_dir/<name>/`` (pyproject with the ``br_sdk.embodiments`` entry point, a module
    returning its embodiments folder, README) holding a copy of each robot spec folder (or ``embodiment.yaml``).

    A relative ``source.file`` is made absolute (it would not resolve from the installed package). Returns the
    package folder. Raises :class:`SpecError` for a bad name, an existing folder or an invalid spec.
    """
    if not _DIST.match(name):
        raise SpecError(f"{name!r} is not a valid distribution name", field="name",
                        fix="use letters, digits, '-', '_' or '.', starting with a letter")
    module = re.sub(r"[^a-z0-9_]", "_", name.lower())
    root = Path(out_dir) / name
    if root.exists() and any(root.iterdir()):
        raise SpecError(f"{root} already exists and is not empty", file=root, field="out_dir",
                        fix="choose another folder or remove it")
    specs = []
    for r in robots:
        p = Path(r)
        f = p / "embodiment.yaml" if p.is_dir() else p
        spec = EmbodimentSpec.from_yaml(f)
        specs.append((spec, f))
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(paths.TEMPLATES_DIR / "plugin")),
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True, autoescape=False)
    absolute = []
    emb_dir = root / module / "embodiments"
    emb_dir.mkdir(parents=True, exist_ok=True)
    for spec, f in specs:
        dest = emb_dir / spec.name
        dest.mkdir(parents=True, exist_ok=True)
        text = f.read_text()
        if spec.source.kind == "file" and not Path(spec.source.file).is_absolute():
            data = yaml.safe_load(text)
            data["source"]["file"] = str((f.parent / spec.source.file).resolve())
            text = yaml.safe_dump(data, sort_keys=False)
        if spec.source.kind == "file":
            absolute.append(spec.name)
        atomic_write_text(dest / "embodiment.yaml", text)
        if (f.parent / "README.md").is_file():
            shutil.copyfile(f.parent / "README.md", dest / "README.md")
    ctx = {"dist": name, "module": module, "robots": [s.name for s, _ in specs], "absolute": absolute}
    atomic_write_text(root / "pyproject.toml", env.get_template("pyproject.toml.j2").render(**ctx))
    atomic_write_text(root / "README.md", env.get_template("README.md.j2").render(**ctx))
    atomic_write_text(root / module / "__init__.py", env.get_template("package/__init__.py.j2").render(**ctx))
    return root
