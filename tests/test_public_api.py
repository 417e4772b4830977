"""``br_sdk``'s public names: what ``__all__`` lists resolves, and type checkers see the same names at the same
modules as run time does (``TYPE_CHECKING`` imports against the lazy table)."""
from __future__ import annotations

import ast
import importlib
from pathlib import Path

import br_sdk

INIT = Path(br_sdk.__file__)


def _type_checking_imports() -> dict[str, str]:
    tree = ast.parse(INIT.read_text())
    out = {}
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for imp in node.body:
                if isinstance(imp, ast.ImportFrom):
                    out |= {a.name: imp.module for a in imp.names}
    return out


def test_every_public_name_resolves_where_type_checkers_look():
    seen = _type_checking_imports()
    assert set(br_sdk.__all__) == set(seen) | {"KEYPOINTS"}
    for name in br_sdk.__all__:
        obj = getattr(br_sdk, name)
        if name != "KEYPOINTS":
            assert obj is getattr(importlib.import_module(seen[name]), name), name
    assert sorted(dir(br_sdk)) == sorted(br_sdk.__all__)


def test_retargeter_and_its_options_are_public():
    opt = br_sdk.RetargetOptions(method="ik")
    assert isinstance(br_sdk.Retargeter("unitree_g1", opt), br_sdk.Retargeter)


def test_retarget_takes_every_retarget_option_and_refuses_others(monkeypatch):
    """``br_sdk.retarget``'s keywords are RetargetOptions' fields by construction: each field given by name reaches
    the options the Retargeter runs with, and a name that is not a field is refused naming it."""
    import dataclasses

    import pytest

    from br_sdk.core.errors import BrSdkError
    from br_sdk.retargeting import pipeline

    seen = {}

    def fake_run(self, motion, progress=None):
        seen["opt"] = self.opt
        return ["out"]

    monkeypatch.setattr(pipeline.Retargeter, "__init__", lambda self, robot, opt: setattr(self, "opt", opt))
    monkeypatch.setattr(pipeline.Retargeter, "run", fake_run)
    defaults = pipeline.RetargetOptions()
    for f in dataclasses.fields(pipeline.RetargetOptions):
        marker = object()
        assert br_sdk.retarget("m.npz", "r", **{f.name: marker}) == "out"
        assert getattr(seen["opt"], f.name) is marker, f.name
        others = [g.name for g in dataclasses.fields(defaults) if g.name != f.name]
        assert all(getattr(seen["opt"], g) == getattr(defaults, g) for g in others), f.name
    with pytest.raises(BrSdkError, match="level_foot"):
        br_sdk.retarget("m.npz", "r", level_foot=True)
