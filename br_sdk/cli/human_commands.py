"""``br-sdk generate``: write a synthetic human-motion library (one keypoints ``.npz`` per clip)."""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from br_sdk.core.errors import BrSdkError


def run_generate(args: argparse.Namespace) -> int:
    """Handler of ``br-sdk generate``."""
    from br_sdk.cli import progress_bar
    from br_sdk.human.library import write_library

    if not (math.isfinite(args.minutes) and args.minutes > 0):
        raise BrSdkError(f"--minutes must be positive, got {args.minutes}", field="--minutes")
    if not (math.isfinite(args.fps) and args.fps > 0):
        raise BrSdkError(f"--fps must be positive, got {args.fps}", field="--fps")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise BrSdkError("exists and is not a directory", file=out, field="--out", fix="choose a directory path")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise BrSdkError(f"cannot create the directory ({e.strerror})", file=out, field="--out") from None
    total = round(args.minutes * 60 * args.fps)
    start = time.perf_counter()
    with progress_bar(total, "generate", show=not args.json) as progress:
        files = write_library(out, args.minutes, seed=args.seed, fps=args.fps, progress=progress)
    elapsed = time.perf_counter() - start
    frames = sum(f["frames"] for f in files)
    if args.json:
        print(json.dumps({"out": str(out), "clips": len(files), "frames": frames, "seconds": frames / args.fps,
                          "seed": args.seed, "fps": args.fps, "elapsed_s": round(elapsed, 3),
                          "files": [f["file"] for f in files]}))
    else:
        kinds = sorted({f["name"].split("_", 1)[1] for f in files})
        print(f"wrote {len(files)} clips ({frames / args.fps / 60:.2f} min at {args.fps:g} fps) to {out} "
              f"in {elapsed:.1f} s")
        print(f"kinds: {', '.join(kinds)}")
    return 0


def add_generate_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``generate --out DIR --minutes M --seed S [--fps F] [--json]``."""
    p = subparsers.add_parser("generate", help="write synthetic human motion clips (keypoints .npz) to a folder",
                              description="Generate a deterministic library of synthetic human motions "
                                          "(walking, turning, reaching, squats, jumps, ...) on random subjects.")
    p.add_argument("--out", required=True, help="output directory (created if missing)")
    p.add_argument("--minutes", type=float, default=10.0, help="total minutes of motion (default 10)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run_generate)
    return p
