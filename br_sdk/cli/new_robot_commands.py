"""Scaffolding commands: ``new-robot`` (a checked spec from a description) and ``new-plugin`` (a robot package)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from br_sdk.cli import add_trust_option, emit_json


def add_new_robot_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("new-robot", help="propose and check an embodiment spec from a URDF / MJCF / xacro file")
    p.add_argument("source", help="a .urdf, .xml (MJCF) or .xacro file, or package:DIST:PATH")
    p.add_argument("--name", required=True, help="the robot's snake_case id")
    p.add_argument("--display-name", help="human-readable name (default: from --name)")
    p.add_argument("--out", type=Path, help="folder for embodiment.yaml (default: ./NAME)")
    p.add_argument("--register", action="store_true", help="register it in the user registry when checks pass")
    p.add_argument("--overwrite", action="store_true", help="with --register: replace a robot of the same name")
    add_trust_option(p)
    p.add_argument("--json", action="store_true", help="one JSON document: guesses, review list, checks")
    p.set_defaults(func=cmd_new_robot)


def cmd_new_robot(args: argparse.Namespace) -> int:
    """Handler of ``br-sdk new-robot``: :func:`br_sdk.robots.autospec.new_robot` with the robot checks of
    ``br-sdk check``."""
    from br_sdk.evaluation.robot_checks import run_checks
    from br_sdk.robots.autospec import new_robot

    done = new_robot(args.source, args.name, run_checks, out=args.out, display_name=args.display_name,
                     register=args.register, overwrite=args.overwrite, trust=args.trust)
    if args.json:
        emit_json(done.to_dict())
    else:
        prop = done.proposal
        print(f"wrote {done.spec} ({done.embodiment.dof} DoF; the description faces {prop.facing})")
        review = prop.review()
        if review:
            print(f"needs a human look ({len(review)}):")
            for g in review:
                extra = "; ".join(g.notes)
                print(f"   {g.confidence:<6} {g.field:<26} {g.method}" + (f" ({extra})" if extra else ""))
        print(f"{'PASS' if done.ok else 'FAIL'}  {args.name}")
        for r in done.checks:
            print(f"   {'ok ' if r.ok else 'BAD'} {r.name:<22} {r.detail}")
        if done.registered_spec is not None:
            print(f"registered {args.name} at {done.registered_spec}")
        elif args.register:
            print("not registered: the checks failed", file=sys.stderr)
    return 0 if done.ok else 1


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
