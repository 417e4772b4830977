"""A small BVH (Biovision hierarchy) reader and forward kinematics.

``parse_bvh`` reads the HIERARCHY and MOTION sections into a :class:`BvhData`; ``bvh_positions`` runs the
forward kinematics and returns the world positions of every joint (and end site) in the file's own units
and axes. Mapping to the 18 shared keypoints, units and the Y-up → Z-up conversion live in
:mod:`br_sdk.human.loader` and :mod:`br_sdk.human.skeletons`.

Conventions handled:

- Rotation channels are applied in the order they are listed (intrinsic): for ``Zrotation Yrotation Xrotation``
  the local rotation is ``Rz @ Ry @ Rx``. Angles are degrees.
- A joint with position channels (normally the root) takes its translation from them, axis by axis; an axis
  without a position channel keeps the OFFSET value. (Exporters disagree on whether the root OFFSET should be
  added to the root position; replacing it is what LAFAN1 and Mixamo exports expect and is the same for CMU and
  SFU files, whose root OFFSET is zero.)
- ``End Site`` blocks become extra leaf points named ``<parent>/end``; a JOINT without children is allowed.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from br_sdk.core.errors import MotionError
from br_sdk.core.motion_types import check_motion_size

_ROT_AXES = {"xrotation": 0, "yrotation": 1, "zrotation": 2}
_POS_AXES = {"xposition": 0, "yposition": 1, "zposition": 2}


@dataclass
class BvhJoint:
    """One joint of the hierarchy.

    Attributes:
        name: joint name as written (``<parent>/end`` for an end site).
        parent: index of the parent joint, -1 for the root.
        offset: float64 [3], offset from the parent in the parent's frame, file units.
        channels: channel names in file order (empty for end sites).
        channel_start: column of the first channel in the MOTION rows.
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    channel_start: int = 0

    @property
    def is_end_site(self) -> bool:
        return self.name.endswith("/end")


@dataclass
class BvhData:
    """A parsed BVH file.

    Attributes:
        joints: joints in file order (parents before children), end sites included.
        frame_time: seconds per frame.
        motion: float64 [F, C] channel values, C = total number of channels.
        source: the file path (for error messages), or ``"<string>"``.
    """

    joints: list[BvhJoint]
    frame_time: float
    motion: np.ndarray
    source: str = "<string>"

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def num_frames(self) -> int:
        return len(self.motion)


MAX_DEPTH = 64
"""Deepest joint nesting a BVH hierarchy may have (a body with fingers is about 10 deep)."""
MAX_JOINTS = 256
"""Most joints (end sites included) a BVH hierarchy may have."""
MAX_CHANNELS_PER_JOINT = 6
"""At most three position and three rotation channels a joint."""
MAX_ABS_VALUE = 1e7
"""Largest magnitude an OFFSET or MOTION value may have (file units: 10 km in mm, or 10 million degrees)."""


class _Tokens:
    """Whitespace tokens with their line numbers, for error messages."""

    def __init__(self, text: str, source: str) -> None:
        self.items: list[tuple[str, int]] = []
        for lineno, line in enumerate(text.splitlines(), start=1):
            self.items.extend((tok, lineno) for tok in line.split())
        self.pos = 0
        self.source = source

    def error(self, problem: str, field: str = "HIERARCHY",
              fix: str = "check the file is a complete BVH export") -> MotionError:
        line = self.items[min(self.pos, len(self.items) - 1)][1] if self.items else 1
        return MotionError(f"line {line}: {problem}", file=self.source, field=field, fix=fix)

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def next(self) -> str:
        if self.pos >= len(self.items):
            raise self.error("unexpected end of file")
        tok = self.items[self.pos][0]
        self.pos += 1
        return tok

    def expect(self, word: str) -> None:
        tok = self.next()
        if tok.upper() != word.upper():
            self.pos -= 1
            raise self.error(f"expected {word!r}, found {tok!r}")

    def _next_float(self) -> tuple[str, float]:
        """The next token and its value as a float (NaN when it is not a number)."""
        tok = self.next()
        try:
            return tok, float(tok)
        except ValueError:
            return tok, float("nan")

    def number(self, field: str) -> float:
        """The next token as a finite float of magnitude at most :data:`MAX_ABS_VALUE`."""
        tok, value = self._next_float()
        if not math.isfinite(value) or abs(value) > MAX_ABS_VALUE:
            self.pos -= 1
            raise self.error(f"expected a finite number (|x| <= {MAX_ABS_VALUE:g}), found {tok!r}", field=field)
        return value

    def count(self, field: str, most: int) -> int:
        """The next token as an integer in ``0..most``."""
        tok, value = self._next_float()
        if not (math.isfinite(value) and value == int(value) and 0 <= value <= most):
            self.pos -= 1
            raise self.error(f"expected a whole number from 0 to {most}, found {tok!r}", field=field,
                             fix=f"a joint has at most {most} channels: CHANNELS N followed by N channel names")
        return int(value)


def _parse_hierarchy(tok: _Tokens) -> tuple[list[BvhJoint], int]:
    """The joints of ``ROOT name { ... }`` (iterative: depth bounded by :data:`MAX_DEPTH`, no recursion) and the
    total number of channels."""
    joints: list[BvhJoint] = []
    nchan = 0
    stack: list[int] = []

    def open_joint(name: str, parent: int) -> None:
        if len(stack) >= MAX_DEPTH:
            raise tok.error(f"joints nested deeper than {MAX_DEPTH}", fix="a BVH body is a few joints deep; check "
                                                                         "the file is a BVH export")
        if len(joints) >= MAX_JOINTS:
            raise tok.error(f"more than {MAX_JOINTS} joints", fix="check the file is a BVH export of one body")
        tok.expect("{")
        joints.append(BvhJoint(name=name, parent=parent, offset=np.zeros(3)))
        stack.append(len(joints) - 1)

    open_joint(tok.next(), -1)
    while stack:
        index = stack[-1]
        joint = joints[index]
        word = tok.next()
        key = word.upper()
        if key == "OFFSET":
            joint.offset = np.array([tok.number("OFFSET") for _ in range(3)])
        elif key == "CHANNELS":
            if joint.channels:
                raise tok.error(f"joint {joint.name!r} has a second CHANNELS line", field="CHANNELS")
            count = tok.count("CHANNELS", MAX_CHANNELS_PER_JOINT)
            chans = [tok.next() for _ in range(count)]
            bad = [c for c in chans if c.lower() not in _ROT_AXES and c.lower() not in _POS_AXES]
            if bad:
                raise tok.error(f"unknown channel {bad[0]!r} in joint {joint.name!r}", field="CHANNELS")
            joint.channels = chans
            joint.channel_start = nchan
            nchan += count
        elif key == "JOINT":
            open_joint(tok.next(), index)
        elif key == "END":
            tok.expect("Site")
            tok.expect("{")
            tok.expect("OFFSET")
            off = np.array([tok.number("OFFSET") for _ in range(3)])
            tok.expect("}")
            if len(joints) >= MAX_JOINTS:
                raise tok.error(f"more than {MAX_JOINTS} joints", fix="check the file is a BVH export of one body")
            joints.append(BvhJoint(name=f"{joint.name}/end", parent=index, offset=off))
        elif key == "}":
            stack.pop()
        else:
            tok.pos -= 1
            raise tok.error(f"unexpected {word!r} in joint {joint.name!r}")
    return joints, nchan


_HEADER_FIX = "the MOTION section starts with 'Frames: N' and 'Frame Time: SECONDS'"


def _motion_header(lines: list[str], src: str) -> tuple[int, float]:
    """``Frames:`` and ``Frame Time:`` from the first two lines of the MOTION section, checked."""
    frames = frame_time = None
    for line in lines:
        low = line.strip().lower()
        if low.startswith("frames:"):
            text = low.split(":", 1)[1].strip()
            if not text.isdigit():
                raise MotionError(f"'Frames:' must be a whole number, found {text!r}", file=src, field="Frames",
                                  fix=_HEADER_FIX)
            frames = int(text)
        elif low.startswith("frame time:"):
            text = low.split(":", 1)[1].strip()
            try:
                frame_time = float(text)
            except ValueError:
                frame_time = float("nan")
            if not (math.isfinite(frame_time) and frame_time > 0):
                raise MotionError(f"'Frame Time:' must be a positive number of seconds, found {text!r}", file=src,
                                  field="Frame Time", fix=_HEADER_FIX)
    if frames is None or frame_time is None:
        raise MotionError("missing 'Frames:' / 'Frame Time:' lines", file=src, field="MOTION", fix=_HEADER_FIX)
    return frames, frame_time


def parse_bvh(source: str | Path, *, text: str | None = None, max_frames: int | None = None) -> BvhData:
    """Parse a BVH file (or ``text`` when given, with ``source`` used only in messages).

    The declared frame count and frame time are checked (:func:`~br_sdk.core.motion_types.check_motion_size`:
    rate within :data:`~br_sdk.core.motion_types.FPS_RANGE`, at most ``max_frames`` frames, default
    :data:`~br_sdk.core.motion_types.MAX_FRAMES`) before any frame row is read; the hierarchy is bounded by
    :data:`MAX_DEPTH`, :data:`MAX_JOINTS` and :data:`MAX_CHANNELS_PER_JOINT`, values by :data:`MAX_ABS_VALUE`.

    Raises:
        MotionError: malformed hierarchy, missing or invalid MOTION header, a frame row with the wrong number of
            values or a value out of range, a size over the limits.
    """
    src = str(source)
    if text is None:
        try:
            text = Path(source).read_text(errors="replace")
        except OSError as e:
            raise MotionError(f"cannot read BVH file ({e.strerror or e})", file=src) from None
    head, sep, tail = text.partition("MOTION")
    if not sep:
        raise MotionError("no MOTION section", file=src, field="MOTION", fix="check the file is a complete BVH export")
    tok = _Tokens(head, src)
    tok.expect("HIERARCHY")
    tok.expect("ROOT")
    joints, nchan = _parse_hierarchy(tok)
    if tok.peek() is not None:
        raise tok.error(f"unexpected {tok.peek()!r} after the root joint (only one ROOT is supported)")

    parts = re.split(r"\r\n|\r|\n", tail.lstrip(), maxsplit=2)
    frames, frame_time = _motion_header(parts[:2], src)
    check_motion_size(frames, 1.0 / frame_time, max_frames=max_frames, file=src, field="Frames",
                      fps_field="Frame Time")
    body = parts[2] if len(parts) > 2 else ""
    rows = [r for r in body.splitlines() if r.strip()]
    if len(rows) < frames:
        raise MotionError(f"header says {frames} frames but the file has {len(rows)}", file=src, field="MOTION",
                          fix="the file may be truncated; re-export it")
    rows = rows[:frames]
    try:
        values = [np.array(r.split(), dtype=np.float64) for r in rows]
    except ValueError as e:
        raise MotionError(f"non-numeric value in the MOTION section ({e})", file=src, field="MOTION",
                          fix="each frame row holds one number per channel") from None
    bad = [i for i, r in enumerate(values) if len(r) != nchan]
    if bad:
        raise MotionError(f"frame {bad[0]} has {len(values[bad[0]])} values, the hierarchy declares "
                          f"{nchan} channels", file=src, field="MOTION", fix="the file may be damaged; re-export it")
    data = np.stack(values) if values else np.zeros((0, nchan))
    with np.errstate(invalid="ignore"):  # NaN/inf are gaps, handled by the loader (fill_gaps)
        big = np.flatnonzero((np.isfinite(data) & (np.abs(data) > MAX_ABS_VALUE)).any(axis=1))
    if len(big):
        raise MotionError(f"frame {big[0]} has a value beyond {MAX_ABS_VALUE:g} ({len(big)} such frames)", file=src,
                          field="MOTION", fix="the file may be damaged; re-export it")
    return BvhData(joints=joints, frame_time=frame_time, motion=data, source=src)


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """[F] radians → [F, 3, 3] rotation about x (0), y (1) or z (2)."""
    c, s = np.cos(angle), np.sin(angle)
    r = np.zeros((len(angle), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r[:, axis, axis] = 1.0
    r[:, i, i] = c
    r[:, j, j] = c
    r[:, i, j] = -s
    r[:, j, i] = s
    return r


def bvh_positions(data: BvhData, *, rest: bool = False) -> np.ndarray:
    """World positions of every joint and end site.

    Args:
        data: a parsed file.
        rest: when True, ignore the MOTION rows and return the rest pose (all channels zero, root at its OFFSET)
            as one frame.

    Returns:
        float64 [F, J, 3] in file units and axes, J = ``len(data.joints)`` (file order). Computed in blocks of
        :data:`FK_BLOCK_FRAMES` frames, so the rotations held at once stay small whatever F is.
    """
    motion = np.zeros((1, data.motion.shape[1])) if rest else data.motion
    pos = np.zeros((len(motion), len(data.joints), 3))
    with np.errstate(invalid="ignore", over="ignore"):  # NaN/inf rows stay NaN/inf: the loader's gap policy
        for s in range(0, len(motion), FK_BLOCK_FRAMES):
            pos[s:s + FK_BLOCK_FRAMES] = _block_positions(data.joints, motion[s:s + FK_BLOCK_FRAMES], rest)
    return pos


FK_BLOCK_FRAMES = 4096
"""Frames per block of :func:`bvh_positions`."""


def _block_positions(joints: list[BvhJoint], motion: np.ndarray, rest: bool) -> np.ndarray:
    """[F, C] channel values → [F, J, 3] positions (file units)."""
    nf, nj = len(motion), len(joints)
    pos = np.zeros((nf, nj, 3))
    rot = np.zeros((nf, nj, 3, 3))
    for k, j in enumerate(joints):
        local_t = np.broadcast_to(j.offset, (nf, 3)).copy()
        local_r = np.broadcast_to(np.eye(3), (nf, 3, 3)).copy()
        for c, name in enumerate(j.channels):
            col = motion[:, j.channel_start + c]
            low = name.lower()
            if low in _POS_AXES:
                if not rest:
                    local_t[:, _POS_AXES[low]] = col
            else:
                local_r = local_r @ _axis_rotation(_ROT_AXES[low], np.deg2rad(col))
        if j.parent < 0:
            pos[:, k] = local_t
            rot[:, k] = local_r
        else:
            pr = rot[:, j.parent]
            pos[:, k] = pos[:, j.parent] + np.einsum("fij,fj->fi", pr, local_t)
            rot[:, k] = pr @ local_r
    return pos
