"""Hostile specs and descriptions: a spec or a xacro must not run commands, leave its folders or delete files.

Each bad case goes through the CLI in a new process: exit 2, one line on stderr naming the field, and nothing
written (no ``owned`` file, ``BR_SDK_HOME`` as it was). The payloads are live: the same xacro files run their
commands under ``--trust`` (and under plain xacro), so a refusal here is what stops them.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from minirobot import spec_dict, urdf_text, write_robot

from br_sdk.core.errors import AssetError, SpecError
from br_sdk.robots import assets
from br_sdk.robots.spec import EmbodimentSpec

XACRO_NS = 'xmlns:xacro="http://www.ros.org/wiki/xacro"'


def _cli(home: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "br_sdk.cli", *args], capture_output=True, text=True, timeout=300,
                          cwd=cwd, env={**os.environ, "BR_SDK_HOME": str(home)})


def _home_files(home: Path) -> dict[str, bytes]:
    """Every file under the home but the (shared) cache, with its bytes."""
    return {str(p.relative_to(home)): p.read_bytes() for p in home.rglob("*")
            if p.is_file() and "cache" not in p.relative_to(home).parts}


@pytest.fixture
def home(isolated_home: Path) -> Path:
    """The isolated home with a registered-decoder and a user file in it: what a bad spec must not touch."""
    (isolated_home / "decoders" / "keep").mkdir(parents=True)
    (isolated_home / "decoders" / "keep" / "decoder.safetensors").write_bytes(b"weights")
    (isolated_home / "embodiments" / "keep").mkdir(parents=True)
    (isolated_home / "embodiments" / "keep" / "notes.txt").write_text("user data")
    return isolated_home


def _refused(r: subprocess.CompletedProcess, home: Path, before: dict[str, bytes], field: str,
             *owned: Path) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert f": {field}: " in lines[0] and "fix:" in lines[0], lines[0]
    assert _home_files(home) == before, "a refused spec changed BR_SDK_HOME"
    for p in owned:
        assert not p.exists(), f"{p} was created: the payload ran"
    return lines[0]


def _git_spec(tmp_path: Path, git: str, commit: str) -> Path:
    d = spec_dict()
    d["source"] = {"git": git, "commit": commit, "path": "mini.urdf"}
    folder = tmp_path / "spec"
    folder.mkdir(exist_ok=True)
    (folder / "embodiment.yaml").write_text(yaml.safe_dump(d, sort_keys=False))
    return folder / "embodiment.yaml"


# ------------------------------------------------------------------------------------------------ git source
def test_commit_with_upload_pack_runs_nothing(tmp_path, home):
    owned = tmp_path / "owned"
    p = _git_spec(tmp_path, "https://example.invalid/robot.git", f"--upload-pack=touch {owned};:")
    before = _home_files(home)
    line = _refused(_cli(home, tmp_path, "register", str(p)), home, before, "source.commit", owned)
    assert "40-hex-digit" in line


def test_commit_climbing_out_of_the_cache_deletes_nothing(tmp_path, home):
    repo = tmp_path / "repo"
    repo.mkdir()
    p = _git_spec(tmp_path, str(repo), "-o/../../../x")
    before = _home_files(home)
    _refused(_cli(home, tmp_path, "register", str(p)), home, before, "source.commit")
    assert (home / "decoders" / "keep" / "decoder.safetensors").read_bytes() == b"weights"
    with pytest.raises(AssetError, match="refusing to delete"):  # and the fetch's deletions stay in the cache
        assets._rmtree_in_cache(home / "decoders")
    assert (home / "decoders" / "keep" / "decoder.safetensors").is_file()


def test_commit_of_the_wrong_length(tmp_path, home):
    p = _git_spec(tmp_path, "https://example.invalid/robot.git", "d32bcb2b35b9")
    before = _home_files(home)
    _refused(_cli(home, tmp_path, "register", str(p)), home, before, "source.commit")


@pytest.mark.parametrize("git", ["--upload-pack=touch owned", "-oProxyCommand=x", "ext::sh -c touch% owned"])
def test_git_values_that_read_as_options_or_helpers(git):
    d = spec_dict()
    d["source"] = {"git": git, "commit": "0" * 40, "path": "mini.urdf"}
    with pytest.raises(SpecError, match=re.escape("source.git")):
        EmbodimentSpec.from_dict(d)


def _git(*args: str, cwd: Path) -> str:
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@t"}
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True, env=env).stdout.strip()


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_a_pinned_local_repository_is_fetched_and_a_link_out_of_it_refused(tmp_path):
    """The hardened command line still fetches a commit; a repository link to a file outside it is refused."""
    repo = tmp_path / "repo"
    repo.mkdir()
    (repo / "mini.urdf").write_text(urdf_text())
    (tmp_path / "secret.urdf").write_text(urdf_text())
    (repo / "escape.urdf").symlink_to(tmp_path / "secret.urdf")
    _git("init", "-q", cwd=repo)
    _git("add", "-A", cwd=repo)
    _git("commit", "-qm", "robot", cwd=repo)
    sha = _git("rev-parse", "HEAD", cwd=repo)
    src = EmbodimentSpec.from_yaml(_git_spec(tmp_path, str(repo), sha)).source
    got = assets.resolve_source(src)
    assert got.read_text() == urdf_text() and got.is_relative_to(assets.paths.cache_dir("git").resolve())
    bad = src.model_copy(update={"path": "escape.urdf"})
    with pytest.raises(AssetError, match=re.escape("source.path")) as e:
        assets.resolve_source(bad)
    assert "outside" in str(e.value)


# --------------------------------------------------------------------------------------------- paths
def _binary_stl(path: Path) -> None:
    import trimesh

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(trimesh.creation.box((0.2, 0.08, 0.06)).export(file_type="stl"))


def test_mesh_path_escaping_the_spec_folder(tmp_path, home):
    """A valid mesh outside the spec's folder (`../outside/foot.stl`) would compile: it is refused instead."""
    _binary_stl(tmp_path / "outside" / "foot.stl")
    p = write_robot(tmp_path / "r", urdf=urdf_text(foot_mesh="../outside/foot.stl"))
    before = _home_files(home)
    line = _refused(_cli(home, tmp_path, "register", str(p)), home, before, "link[left_foot].visual.mesh")
    assert "outside" in line
    # climbing to / and down again (`../../etc/passwd`-style), and the same mesh given as a file:// URI
    climb = "../" * 40 + str((tmp_path / "outside" / "foot.stl").relative_to("/"))
    for uri in (climb, f"file://{tmp_path / 'outside' / 'foot.stl'}"):
        write_robot(tmp_path / "r", urdf=urdf_text(foot_mesh=uri))
        with pytest.raises(AssetError, match=re.escape("link[left_foot].visual.mesh")):
            assets.prepare_description(EmbodimentSpec.from_yaml(p))
    # inside the folder the same mesh is fine: the refusal is about where it is, not what it is
    _binary_stl(tmp_path / "r" / "meshes" / "foot.stl")
    write_robot(tmp_path / "r", urdf=urdf_text(foot_mesh="meshes/foot.stl"))
    assert assets.prepare_description(EmbodimentSpec.from_yaml(p)).format == "urdf"


def test_relative_source_file_escaping_the_spec_folder():
    d = spec_dict("../../etc/passwd")
    d["source"]["format"] = "urdf"
    with pytest.raises(SpecError, match=re.escape("source.file")):
        EmbodimentSpec.from_dict(d, file="/tmp/x/embodiment.yaml")


def test_mjcf_include_escaping_the_spec_folder(tmp_path):
    (tmp_path / "outside.xml").write_text("<mujoco><worldbody/></mujoco>")
    folder = tmp_path / "r"
    folder.mkdir()
    (folder / "robot.xml").write_text('<mujoco><include file="../outside.xml"/></mujoco>')
    d = spec_dict("robot.xml")
    spec = EmbodimentSpec.from_dict(d, file=folder / "embodiment.yaml")
    with pytest.raises(AssetError, match=re.escape("include.file")):
        assets.prepare_description(spec)
    (folder / "inside.xml").write_text("<mujoco><worldbody/></mujoco>")
    (folder / "robot.xml").write_text('<mujoco><include file="inside.xml"/></mujoco>')
    assert assets.prepare_description(spec).path == (folder / "robot.xml").resolve()


# ---------------------------------------------------------------------------------------------------- xacro
def _xacro_robot(folder: Path, inject: str) -> Path:
    """The mini humanoid as ``mini.xacro`` with ``inject`` (properties, elements) right after ``<robot>``."""
    folder.mkdir(parents=True, exist_ok=True)
    text = urdf_text().replace('<robot name="mini">', f'<robot {XACRO_NS} name="mini">{inject}')
    (folder / "mini.xacro").write_text(text)
    (folder / "embodiment.yaml").write_text(yaml.safe_dump(spec_dict("mini.xacro"), sort_keys=False))
    return folder / "embodiment.yaml"


def _eval_payload(owned: Path) -> str:
    # xacro refuses '__' in $(eval) and its lexer stops at ')'; a property carries the call, exec the import
    return (f'<xacro:property name="cmd" value="exec(\'import os; os.system(&quot;touch {owned}&quot;)\', {{}})"/>'
            '<material name="m$(eval ${cmd})"/>')


def _builtins_payload(owned: Path) -> str:
    # no builtins in ${...}, but python.type and python.vars reach object's subclasses, a module and os
    expr = ("python.vars([c for c in python.vars(python.type)['__subclasses__'](python.type(0).mro()[-1]) "
            "if 'catch_warnings' in python.repr(c)][0]()._module)['sys'].modules['os']"
            f".system('touch {owned}')")
    return f'<material name="m${{{expr}}}"/>'


def _subscript_payload(owned: Path) -> str:
    # the same without a denied name in the source: names built from strings, subscripts, properties
    v, t = "python['va' + 'rs']", "python['ty' + 'pe']"
    subs = f"{v}({t})['_' + '_subclasses_' + '_']({v}({t})['mro']({t}(0))[-1])"
    cw = ("subs[python.list(python.map(python.repr, subs)).index("
          "&quot;&lt;class 'warnings.catch_warnings'&gt;&quot;)]()")
    run = f"{v}({v}(cw)['_module'])['sys'].modules['os'].system('touch {owned}')"
    return (f'<xacro:property name="subs" value="${{{subs}}}"/><xacro:property name="cw" value="${{{cw}}}"/>'
            f'<material name="m${{{run}}}"/>')


@pytest.mark.parametrize("payload", [_builtins_payload, _subscript_payload])
def test_xacro_expressions_reaching_builtins_run_in_plain_xacro_only(tmp_path, payload):
    import xacro

    owned = tmp_path / "owned"
    desc = _xacro_robot(tmp_path / "r", payload(owned)).with_name("mini.xacro")
    with pytest.raises(AssetError, match=r": xacro: .*(vars|python\.vars)"):
        assets.expand_xacro(desc, {})
    assert not owned.exists()
    with assets._XACRO_LOCK:
        xacro.process_file(str(desc))  # plain xacro runs it: the payload is live
    assert owned.exists()


def test_xacro_eval_refused_without_trust_and_run_with_it(tmp_path, home):
    owned = tmp_path / "owned"
    p = _xacro_robot(tmp_path / "r", _eval_payload(owned))
    literal = _xacro_robot(tmp_path / "lit", "<material name=\"m$(eval __import__('os').system('touch "
                                             f"{owned}'))\"/>")
    before = _home_files(home)
    line = _refused(_cli(home, tmp_path, "register", str(p)), home, before, "xacro", owned)
    assert "$(eval" in line and "--trust" in line
    with pytest.raises(AssetError, match="eval"):  # the literal `$(eval __import__(...))` (xacro refuses '__' too)
        assets.prepare_description(EmbodimentSpec.from_yaml(literal))
    from br_sdk.robots import registry

    assert registry.register_robot(p, trust=True).dof == 15  # (the CLI's --trust: the next test)
    assert owned.exists(), "the payload is inert: this test would pass without the refusal"


def test_xacro_expression_reaching_builtins_refused_by_new_robot(tmp_path, home):
    owned = tmp_path / "owned"
    desc = _xacro_robot(tmp_path / "r", _builtins_payload(owned)).with_name("mini.xacro")
    out = tmp_path / "out"
    before = _home_files(home)
    line = _refused(_cli(home, tmp_path, "new-robot", str(desc), "--name", "mini_x", "--out", str(out)), home, before,
                    "xacro", owned)
    assert "vars" in line
    assert not out.exists()


def test_harmless_xacro_eval_needs_trust_and_arithmetic_does_not(tmp_path, home):
    p = _xacro_robot(tmp_path / "r", '<xacro:property name="w" value="${0.1 * 2}"/>'
                                     '<material name="m$(eval 1 + 1)"><color rgba="${w} 0 0 1"/></material>')
    before = _home_files(home)
    _refused(_cli(home, tmp_path, "register", str(p)), home, before, "xacro")
    r = _cli(home, tmp_path, "register", str(p), "--trust")
    assert r.returncode == 0, r.stderr
    spec_dir = home / "embodiments" / "mini_humanoid"
    assert (spec_dir / "trusted").is_file()
    from br_sdk.robots import registry

    assert registry.get_robot("mini_humanoid").dof == 15  # the registration is remembered as trusted
    (spec_dir / "trusted").unlink()
    with pytest.raises(AssetError, match=re.escape("$(eval")):
        registry.get_robot("mini_humanoid")
    # plain ${...} arithmetic needs no trust
    q = _xacro_robot(tmp_path / "q", '<xacro:property name="w" value="${0.1 * 2}"/>'
                                     '<xacro:property name="y" value="${xacro.load_yaml(\'c.yaml\')}"/>'
                                     '<material name="m"><color rgba="${w} ${radians(0)} ${y[\'b\']} '
                                     '${\'%.1f\' % 1}"/></material>')
    (tmp_path / "q" / "c.yaml").write_text("b: 0.5\n")
    spec = EmbodimentSpec.from_yaml(q)
    urdf = assets.prepare_description(spec).path.read_text()
    assert 'rgba="0.2 0.0 0.5 1.0"' in urdf


def test_xacro_include_outside_the_spec_folder_needs_trust(tmp_path):
    (tmp_path / "outside.xacro").write_text(f'<robot {XACRO_NS}><xacro:property name="w" value="2"/></robot>')
    p = _xacro_robot(tmp_path / "r", '<xacro:include filename="../outside.xacro"/>')
    spec = EmbodimentSpec.from_yaml(p)
    with pytest.raises(AssetError, match=re.escape("xacro.include")):
        assets.prepare_description(spec)
    assert assets.prepare_description(spec, trust=True).format == "urdf"


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_listing_robots_expands_no_xacro_and_fetches_nothing(tmp_path, home):
    """`list` reads the `name:` line of each spec: a trusted xacro payload and a git source stay idle until loaded."""
    from br_sdk.robots import registry

    owned = tmp_path / "owned"
    user = home / "embodiments"
    p = _xacro_robot(user / "mini_humanoid", _eval_payload(owned))
    (p.parent / registry.TRUST_FILE).write_text("trusted\n")
    repo = tmp_path / "repo"
    repo.mkdir()
    (repo / "mini.urdf").write_text(urdf_text())
    _git("init", "-q", cwd=repo)
    _git("add", "-A", cwd=repo)
    _git("commit", "-qm", "robot", cwd=repo)
    sha = _git("rev-parse", "HEAD", cwd=repo)
    d = spec_dict(name="far_away")
    d["source"] = {"git": str(repo), "commit": sha, "path": "mini.urdf"}
    (user / "far_away").mkdir()
    (user / "far_away" / "embodiment.yaml").write_text(yaml.safe_dump(d, sort_keys=False))
    checkouts = home / "cache" / "git"
    assert {"mini_humanoid", "far_away"} <= set(registry.list_robots())
    assert not owned.exists()
    assert not list(checkouts.glob(f"*repo-{sha[:12]}"))
    registry.get_robot("mini_humanoid")  # loading is what runs the xacro and fetches the repository
    registry.get_robot("far_away")
    assert owned.exists() and list(checkouts.glob(f"*repo-{sha[:12]}"))


def test_a_registration_that_would_not_load_again_is_refused(tmp_path, home):
    """The registered copy names the description by its absolute path (root: the folder above the description's
    folder); meshes two folders up are inside the spec's folder but outside that root: refused, nothing written."""
    from br_sdk.core.errors import RegistryError
    from br_sdk.robots import registry

    spec_dir = tmp_path / "spec"
    _binary_stl(spec_dir / "meshes" / "foot.stl")
    (spec_dir / "urdf" / "v2").mkdir(parents=True)
    (spec_dir / "urdf" / "v2" / "mini.urdf").write_text(urdf_text(foot_mesh="../../meshes/foot.stl"))
    (spec_dir / "embodiment.yaml").write_text(yaml.safe_dump(spec_dict("urdf/v2/mini.urdf"), sort_keys=False))
    before = _home_files(home)
    with pytest.raises(RegistryError, match=re.escape("package.xml")):
        registry.register_robot(spec_dir / "embodiment.yaml")
    assert _home_files(home) == before
    (spec_dir / "package.xml").write_text("<package/>")  # a ROS package root widens it to the package
    assert registry.register_robot(spec_dir / "embodiment.yaml").dof == 15
