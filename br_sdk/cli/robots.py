"""Robot commands: ``list``, ``show``, ``check``, ``schema``, ``register``, ``index``.

Each handler imports what it needs: ``list`` reads the specs' names (:mod:`br_sdk.robots.discovery`) and loads no robot,
MuJoCo or torch; ``show`` loads the robot's compiled model (:mod:`br_sdk.robots.model`), not torch."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from br_sdk.cli import add_trust_option, emit_json
from br_sdk.core.errors import BrSdkError, RegistryError


def add_list_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("list", help="list the registered robots")
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.set_defaults(func=cmd_list)


def cmd_list(args: argparse.Namespace) -> int:
    from br_sdk.robots.discovery import discover

    entries = discover()
    rows = [{"name": n, "origin": e.origin, "spec": str(e.path)} for n, e in sorted(entries.items())]
    if args.json:
        emit_json({"robots": rows})
    else:
        for r in rows:
            print(f"{r['name']:<20} {r['origin']:<12} {r['spec']}")
    return 0


def add_show_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("show", help="DoF, joints and limits, keypoint map, scale table, source, spec hash")
    p.add_argument("name")
    p.add_argument("--json", action="store_true")
    p.add_argument("--mjcf", metavar="OUT.xml", help="write the compiled model as a standalone MJCF")
    p.set_defaults(func=cmd_show)


def cmd_show(args: argparse.Namespace) -> int:
    from br_sdk.robots.describe import robot_summary
    from br_sdk.robots.discovery import entry
    from br_sdk.robots.model import load_model

    e = entry(args.name)
    emb = load_model(e.path, trust=e.trusted)  # the checks of a robot load, without torch and the human stage
    doc = robot_summary(emb)
    if args.mjcf:
        doc["mjcf"] = str(emb.to_mjcf(args.mjcf))
    if args.json:
        emit_json(doc)
        return 0
    print(f"{doc['display_name']} ({doc['name']}): {doc['dof']} DoF, spec sha256 {doc['spec_sha256'][:16]}")
    print(f"source: {doc['source']}\n  file: {doc['description_file']}")
    print("joints (lower, upper rad; velocity rad/s; effort N·m; nominal):")
    for j in doc["joints"]:
        print(f"  {j['name']:<32} [{_s(j['lower'])}, {_s(j['upper'])}]  v {_s(j['velocity'])}  "
              f"e {_s(j['effort'])}  q0 {j['nominal']:+.3f}")
    print("keypoints (link + offset m):")
    for k, v in doc["keypoints"].items():
        print(f"  {k:<15} {v['link']:<32} [{', '.join(f'{x:+.3f}' for x in v['offset'])}]")
    print(f"scale table ({doc['scale_table_source']}, m):")
    for k, v in doc["scale_table"].items():
        print(f"  {k:<15} {v:.4f}")
    if args.mjcf:
        print(f"wrote {doc['mjcf']}")
    return 0


def _s(x: float | None) -> str:
    return "  —  " if x is None else f"{x:+.3f}"


def add_check_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="is each robot description sound (compile, FK parity, sides, pose, scale)")
    p.add_argument("names", nargs="*")
    p.add_argument("--all", action="store_true", help="every registered robot")
    p.add_argument("--json", action="store_true")
    p.add_argument("--write-scale-table", action="store_true",
                   help="store the FK-derived scale table in each robot's embodiment.yaml (comments kept)")
    p.set_defaults(func=cmd_check)


def cmd_check(args: argparse.Namespace) -> int:
    from br_sdk.evaluation.robot_checks import run_checks
    from br_sdk.robots import registry
    from br_sdk.robots.describe import write_scale_table

    names = registry.list_robots() if args.all else args.names
    if not names:
        raise RegistryError("no robot named", field="NAME", fix="give robot names or --all")
    report, ok_all = {}, True
    for name in names:
        try:
            emb = registry.get_robot(name)
            if args.write_scale_table:
                path = write_scale_table(emb)
                print(f"wrote the scale table of {emb.name} to {path}", file=sys.stderr)
                emb = registry.get_robot(name)
            results = [r.to_dict() for r in run_checks(emb)]
        except BrSdkError as e:
            results = [{"name": "compiles", "ok": False, "detail": e.line(), "value": None, "threshold": None}]
        ok = all(r["ok"] for r in results)
        ok_all &= ok
        report[name] = {"ok": ok, "checks": results}
        if not args.json:
            print(f"{'PASS' if ok else 'FAIL'}  {name}")
            for r in results:
                print(f"   {'ok ' if r['ok'] else 'BAD'} {r['name']:<22} {r['detail']}")
    if args.json:
        emit_json({"ok": ok_all, "robots": report})
    return 0 if ok_all else 1


def add_schema_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("schema", help="print the JSON schema of embodiment.yaml")
    p.set_defaults(func=cmd_schema)


def cmd_schema(args: argparse.Namespace) -> int:
    from br_sdk.robots.spec import schema

    print(json.dumps(schema(), indent=2))
    return 0


def add_register_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("register", help="validate an embodiment.yaml and add it to the user registry")
    p.add_argument("path", type=Path)
    p.add_argument("--overwrite", action="store_true")
    add_trust_option(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_register)


def cmd_register(args: argparse.Namespace) -> int:
    from br_sdk.robots import registry

    emb = registry.register_robot(args.path, overwrite=args.overwrite, trust=args.trust)
    doc = {"name": emb.name, "dof": emb.dof, "spec": emb.spec_file, "spec_sha256": emb.spec_sha256}
    if args.json:
        emit_json(doc)
    else:
        print(f"registered {emb.name} ({emb.dof} DoF) at {emb.spec_file}")
    return 0


def add_index_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("index", help="print, write or check registry/index.yaml")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--write", action="store_true")
    g.add_argument("--check", action="store_true")
    p.set_defaults(func=cmd_index)


def cmd_index(args: argparse.Namespace) -> int:
    from br_sdk.robots import registry

    text = registry.index_text()
    if args.write:
        missing = [n for n, r in registry.build_index()["robots"].items() if r["dof"] is None]
        if missing:
            raise RegistryError(f"cannot resolve the descriptions of {', '.join(missing)}", field="source",
                                fix="set BR_SDK_ASSET_PATH (see README) before writing the index")
        registry.INDEX_FILE.parent.mkdir(parents=True, exist_ok=True)
        from br_sdk.core.io import atomic_write_text

        atomic_write_text(registry.INDEX_FILE, text)
        print(f"wrote {registry.INDEX_FILE}")
        return 0
    if args.check:
        same = registry.INDEX_FILE.is_file() and registry.INDEX_FILE.read_text() == text
        print("index up to date" if same else "index out of date: run `br-sdk index --write`",
              file=sys.stdout if same else sys.stderr)
        return 0 if same else 1
    print(text, end="")
    return 0
