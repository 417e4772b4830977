"""Scaffolding commands: ``new-robot`` (a checked spec from a description) and ``new-plugin`` (a robot package)."""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from br_sdk.cli import emit_json


def add_new_robot_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("new-robot", help="propose and check an embodiment spec from a URDF / MJCF / xacro file")
    p.add_argument("source", help="a .urdf, .xml (MJCF) or .xacro file, or package:DIST:PATH")
    p.add_argument("--name", required=True, help="the robot's snake_case id")
    p.add_argument("--display-name", help="human-readable name (default: from --name)")
    p.add_argument("--out", type=Path, help="folder for embodiment.yaml (default: ./NAME)")
    p.add_argument("--register", action="store_true", help="register it in the user registry when checks pass")
    p.add_argument("--overwrite", action="store_true", help="with --register: replace a robot of the same name")
    p.add_argument("--trust", action="store_true",
                   help="xacro is code; --trust runs it ($(eval ...), builtins in ${...}, includes anywhere)")
    p.add_argument("--json", action="store_true", help="one JSON document: guesses, review list, checks")
    p.set_defaults(func=cmd_new_robot)


def cmd_new_robot(args: argparse.Namespace) -> int:
    from br_sdk.core.io import atomic_write_text
    from br_sdk.evaluation.robot_checks import run_checks
    from br_sdk.robots import registry
    from br_sdk.robots.assets import trusting_code
    from br_sdk.robots.autospec import propose, write_spec
    from br_sdk.robots.embodiment import load_embodiment
    from br_sdk.robots.spec import with_scale_table_text

    out = args.out or Path.cwd() / args.name
    with warnings.catch_warnings(record=True) as caught, trusting_code(args.trust):
        warnings.simplefilter("always")
        prop = propose(args.source, args.name, display_name=args.display_name)
        path = write_spec(prop, out)
        emb = load_embodiment(path, trust=args.trust)
        atomic_write_text(path, with_scale_table_text(path.read_text(), emb.derived_scale_table()))
        emb = load_embodiment(path, trust=args.trust)
        results = run_checks(emb)
    ok = all(r.ok for r in results)
    doc = {"ok": ok, "spec": str(path), "dof": emb.dof, **prop.to_dict(),
           "checks": [r.to_dict() for r in results], "registered": False,
           "warnings": sorted({str(w.message) for w in caught})}
    if ok and args.register:
        reg = registry.register_robot(path, overwrite=args.overwrite, trust=args.trust)
        doc["registered"] = True
        doc["registered_spec"] = reg.spec_file
    if args.json:
        emit_json(doc)
    else:
        print(f"wrote {path} ({emb.dof} DoF; the description faces {prop.facing})")
        review = prop.review()
        if review:
            print(f"needs a human look ({len(review)}):")
            for g in review:
                extra = "; ".join(g.notes)
                print(f"   {g.confidence:<6} {g.field:<26} {g.method}" + (f" ({extra})" if extra else ""))
        print(f"{'PASS' if ok else 'FAIL'}  {args.name}")
        for r in results:
            print(f"   {'ok ' if r.ok else 'BAD'} {r.name:<22} {r.detail}")
        if doc["registered"]:
            print(f"registered {args.name} at {doc['registered_spec']}")
        elif args.register:
            print("not registered: the checks failed", file=sys.stderr)
    return 0 if ok else 1


def add_new_plugin_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("new-plugin", help="make a pip-installable package that ships embodiment specs")
    p.add_argument("name", help="distribution name, e.g. acme-robots")
    p.add_argument("--out", type=Path, default=Path.cwd(), help="parent folder (default: .)")
    p.add_argument("--robot", action="append", default=[], metavar="SPEC_DIR",
                   help="a robot's folder (or embodiment.yaml) to ship; repeatable")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_new_plugin, flags={"name": "NAME", "out_dir": "--out"})  # render_plugin's


def cmd_new_plugin(args: argparse.Namespace) -> int:
    from br_sdk.robots.autospec import render_plugin

    root = render_plugin(args.name, args.out, args.robot)
    files = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())
    if args.json:
        emit_json({"package": str(root), "files": files})
    else:
        print(f"wrote {root}: {', '.join(files)}\ninstall it with: pip install {root}")
    return 0
