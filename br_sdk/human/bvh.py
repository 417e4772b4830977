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

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from br_sdk.core.errors import MotionError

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


class _Tokens:
    """Whitespace tokens with their line numbers, for error messages."""

    def __init__(self, text: str, source: str) -> None:
        self.items: list[tuple[str, int]] = []
        for lineno, line in enumerate(text.splitlines(), start=1):
            self.items.extend((tok, lineno) for tok in line.split())
        self.pos = 0
        self.source = source

    def error(self, problem: str) -> MotionError:
        line = self.items[min(self.pos, len(self.items) - 1)][1] if self.items else 1
        return MotionError(f"line {line}: {problem}", file=self.source, field="HIERARCHY",
                           fix="check the file is a complete BVH export")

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

    def number(self) -> float:
        tok = self.next()
        try:
            return float(tok)
        except ValueError:
            self.pos -= 1
            raise self.error(f"expected a number, found {tok!r}") from None


def _parse_joint(tok: _Tokens, name: str, parent: int, joints: list[BvhJoint], nchan: list[int]) -> None:
    tok.expect("{")
    index = len(joints)
    joint = BvhJoint(name=name, parent=parent, offset=np.zeros(3))
    joints.append(joint)
    while True:
        word = tok.next()
        key = word.upper()
        if key == "OFFSET":
            joint.offset = np.array([tok.number() for _ in range(3)])
        elif key == "CHANNELS":
            count = int(tok.number())
            chans = [tok.next() for _ in range(count)]
            bad = [c for c in chans if c.lower() not in _ROT_AXES and c.lower() not in _POS_AXES]
            if bad:
                raise tok.error(f"unknown channel {bad[0]!r} in joint {name!r}")
            joint.channels = chans
            joint.channel_start = nchan[0]
            nchan[0] += count
        elif key == "JOINT":
            _parse_joint(tok, tok.next(), index, joints, nchan)
        elif key == "END":
            tok.expect("Site")
            tok.expect("{")
            tok.expect("OFFSET")
            off = np.array([tok.number() for _ in range(3)])
            tok.expect("}")
            joints.append(BvhJoint(name=f"{name}/end", parent=index, offset=off))
        elif key == "}":
            return
        else:
            tok.pos -= 1
            raise tok.error(f"unexpected {word!r} in joint {name!r}")


def parse_bvh(source: str | Path, *, text: str | None = None) -> BvhData:
    """Parse a BVH file (or ``text`` when given, with ``source`` used only in messages).

    Raises:
        MotionError: malformed hierarchy, missing MOTION section, or a frame row with the wrong number of values.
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
    joints: list[BvhJoint] = []
    nchan = [0]
    _parse_joint(tok, tok.next(), -1, joints, nchan)
    if tok.peek() is not None:
        raise tok.error(f"unexpected {tok.peek()!r} after the root joint (only one ROOT is supported)")

    lines = tail.strip().splitlines()
    frames = frame_time = None
    body_start = 0
    for i, line in enumerate(lines[:4]):
        low = line.strip().lower()
        if low.startswith("frames:"):
            frames = int(float(low.split(":", 1)[1]))
            body_start = i + 1
        elif low.startswith("frame time:"):
            frame_time = float(low.split(":", 1)[1])
            body_start = i + 1
    if frames is None or frame_time is None or not frame_time > 0:
        raise MotionError("missing or invalid 'Frames:' / 'Frame Time:' lines", file=src, field="MOTION",
                          fix="the MOTION section starts with 'Frames: N' and 'Frame Time: SECONDS'")
    rows = [r for r in lines[body_start:] if r.strip()]
    if len(rows) < frames:
        raise MotionError(f"header says {frames} frames but the file has {len(rows)}", file=src, field="MOTION",
                          fix="the file may be truncated; re-export it")
    rows = rows[:frames]
    try:
        values = [np.array(r.split(), dtype=np.float64) for r in rows]
    except ValueError as e:
        raise MotionError(f"non-numeric value in the MOTION section ({e})", file=src, field="MOTION") from None
    bad = [i for i, r in enumerate(values) if len(r) != nchan[0]]
    if bad:
        raise MotionError(f"frame {bad[0]} has {len(values[bad[0]])} values, the hierarchy declares "
                          f"{nchan[0]} channels", file=src, field="MOTION")
    data = np.stack(values) if values else np.zeros((0, nchan[0]))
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
        float64 [F, J, 3] in file units and axes, J = ``len(data.joints)`` (file order).
    """
    nf = 1 if rest else data.num_frames
    motion = np.zeros((1, data.motion.shape[1])) if rest else data.motion
    nj = len(data.joints)
    pos = np.zeros((nf, nj, 3))
    rot = np.zeros((nf, nj, 3, 3))
    for k, j in enumerate(data.joints):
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
