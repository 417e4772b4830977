"""The import contract of ``docs/design.md`` §Layout: each sub-package imports only those below it, no module
imports another in a cycle, and SDK imports sit at module top (``cli/`` alone defers them, to keep
``br-sdk --help`` fast)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "br_sdk"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("core",),
    ("human",),
    ("robots", "nets"),
    ("solve",),
    ("retargeting",),
    ("physics", "formats", "stream"),
    ("evaluation",),
    ("learn",),
    ("cli",),
)
"""Bottom to top. A package may import its own layer's package and any package of a lower layer; packages that
share a layer are independent of each other."""

RANK = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(ROOT.rglob("*.py")):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def _imports(path: Path) -> list[tuple[str, bool, int]]:
    """(imported br_sdk module, at module top?, line) for each SDK import of a file, TYPE_CHECKING blocks aside."""
    tree = ast.parse(path.read_text())
    type_checking = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            type_checking.update(range(node.lineno, node.end_lineno + 1))
    top = {id(n) for n in tree.body}
    out = []
    for node in ast.walk(tree):
        if node.__dict__.get("lineno") in type_checking:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "br_sdk":
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.split(".")[0] == "br_sdk"]
        else:
            continue
        out += [(n, id(node) in top, node.lineno) for n in names]
    return out


MODULES = _modules()


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for mod, path in MODULES.items():
        for name, _, _ in _imports(path):
            while name not in MODULES:  # `from pkg import name`: the name may be a function, not a module
                name = name.rpartition(".")[0]
            if name != mod and name != "br_sdk":
                graph[mod].add(name)
    return graph


def _package(mod: str) -> str | None:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else None


def test_every_subpackage_has_a_layer():
    pkgs = {_package(m) for m, p in MODULES.items() if p.name == "__init__.py" and m.count(".") == 1}
    assert pkgs <= set(RANK), f"sub-packages without a layer in LAYERS: {sorted(pkgs - set(RANK))}"


def test_no_upward_or_sideways_import():
    bad = []
    for mod, path in MODULES.items():
        src = _package(mod)
        if src is None:
            continue
        for name, _, line in _imports(path):
            dst = _package(name)
            if dst is None or dst == src or dst not in RANK:
                continue
            if RANK[dst] >= RANK[src]:
                bad.append(f"{path.relative_to(ROOT.parent)}:{line}: {src} (layer {RANK[src]}) imports {name} "
                           f"(layer {RANK[dst]})")
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def test_no_import_cycle():
    graph = _graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    # a package's __init__ re-exporting its own modules is not a cycle between stages
    cycles = [c for c in cycles if not all(m.startswith(c[0] + ".") or m == c[0] for m in c)]
    assert not cycles, f"import cycles: {cycles}"


def test_sdk_imports_at_module_top():
    deferred = [f"{p.relative_to(ROOT.parent)}:{line}: {name}"
                for mod, p in MODULES.items() if _package(mod) not in ("cli", None)
                for name, top, line in _imports(p) if not top]
    assert not deferred, "SDK imports inside functions (move them to the top):\n" + "\n".join(deferred)


@pytest.mark.parametrize("fixture", ["upward", "cycle"])
def test_contract_detects_violations(tmp_path, monkeypatch, fixture):
    """The checks above fail on a planted violation (so they cannot pass vacuously)."""
    pkg = tmp_path / "br_sdk"
    for sub in ("core", "human"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    if fixture == "upward":
        (pkg / "core" / "a.py").write_text("from br_sdk.human import b\n")
        (pkg / "human" / "b.py").write_text("")
    else:
        (pkg / "human" / "a.py").write_text("from br_sdk.human import b\n")
        (pkg / "human" / "b.py").write_text("from br_sdk.human.a import x\n")
    monkeypatch.setitem(globals(), "ROOT", pkg)
    monkeypatch.setitem(globals(), "MODULES", _modules())
    check = test_no_upward_or_sideways_import if fixture == "upward" else test_no_import_cycle
    with pytest.raises(AssertionError):
        check()
