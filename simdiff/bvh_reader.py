"""A BVH reader: hierarchy, channels in any order, position channels on any joint, and forward kinematics.

Semantics (FACTS.md section 7): a joint's local transform is Translate(t) x R1 x R2 x R3 with the rotation
channels applied in the order the CHANNELS line lists them (degrees), where t is the OFFSET with any position
channels of that joint replacing the matching components; world = parent x local. End Sites become joints named
``<parent>_End`` with no channels, so their positions (toe tips, head top) are available too.

Errors are MocapFormatError naming the file, the line and what was expected.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from simdiff import rotations as rot
from simdiff.errors import MocapFormatError

_POSITION = {"xposition": 0, "yposition": 1, "zposition": 2}
_ROTATION = {"xrotation": 0, "yrotation": 1, "zrotation": 2}


@dataclasses.dataclass(frozen=True)
class BvhClip:
    """A parsed BVH file: joints in file order (parents before children), raw channel values per frame."""

    path: str
    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray  # (J, 3) file units
    channels: tuple[tuple[str, ...], ...]  # per joint, lower case ("xposition", "zrotation", ...)
    values: np.ndarray  # (T, C) all channel values in file order
    frame_time: float

    @property
    def fps(self) -> float:
        """Frames per second; a frame time written with few digits (.0083333) snaps to its whole rate (120)."""
        fps = 1.0 / self.frame_time
        return float(round(fps)) if abs(fps - round(fps)) < 1e-4 * fps else fps

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])

    def _columns(self) -> list[range]:
        cols, start = [], 0
        for ch in self.channels:
            cols.append(range(start, start + len(ch)))
            start += len(ch)
        return cols

    def local_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per frame and joint: local rotation quaternions (T, J, 4) and translations (T, J, 3)."""
        frames, count = self.num_frames, len(self.names)
        quats = np.zeros((frames, count, 4))
        quats[..., 0] = 1.0
        trans = np.broadcast_to(self.offsets, (frames, count, 3)).copy()
        for j, (chans, cols) in enumerate(zip(self.channels, self._columns())):
            matrix = None
            for name, col in zip(chans, cols):
                if name in _POSITION:
                    trans[:, j, _POSITION[name]] = self.values[:, col]
                else:
                    axis_rot = rot.axis_matrix(_ROTATION[name], np.radians(self.values[:, col]))
                    matrix = axis_rot if matrix is None else matrix @ axis_rot
            if matrix is not None:
                quats[:, j] = rot.matrix_to_quat(matrix)
        return quats, trans

    def world_positions(self, quats: np.ndarray | None = None, trans: np.ndarray | None = None) -> np.ndarray:
        """(T, J, 3) joint positions in file units (from ``local_transforms`` unless given, e.g. resampled)."""
        if quats is None or trans is None:
            quats, trans = self.local_transforms()
        world_q = np.zeros_like(quats)
        pos = np.zeros(trans.shape)
        for j, p in enumerate(self.parents):
            if p < 0:
                world_q[:, j], pos[:, j] = quats[:, j], trans[:, j]
            else:
                world_q[:, j] = rot.quat_mul(world_q[:, p], quats[:, j])
                pos[:, j] = pos[:, p] + rot.quat_rotate(world_q[:, p], trans[:, j])
        return pos


class _Lines:
    """Whitespace tokens with their line numbers, for error messages that point into the file."""

    def __init__(self, path: str, lines: list[str]):
        self.path, self.lines, self.row, self.tokens = path, lines, 0, []

    def error(self, what: str) -> MocapFormatError:
        where = f"line {self.row}" if self.row <= len(self.lines) else "end of file"
        return MocapFormatError(f"{self.path}: malformed BVH at {where}: {what}")

    def next_line(self) -> list[str]:
        while self.row < len(self.lines):
            self.row += 1
            tokens = self.lines[self.row - 1].split()
            if tokens:
                return tokens
        raise MocapFormatError(f"{self.path}: truncated BVH: the file ends inside the HIERARCHY section")

    def floats(self, tokens: list[str], count: int, what: str) -> list[float]:
        if len(tokens) != count:
            raise self.error(f"expected {count} numbers after {what}, got {len(tokens)}")
        try:
            return [float(t) for t in tokens]
        except ValueError:
            raise self.error(f"expected numbers after {what}, got {' '.join(tokens)!r}") from None


def read_bvh(path: str | Path) -> BvhClip:
    """Parse a BVH file. Raises MocapFormatError for a missing, truncated or malformed file."""
    path = str(path)
    try:
        text = Path(path).read_text(errors="replace")
    except OSError as exc:
        raise MocapFormatError(f"{path}: cannot read BVH file: {exc}") from exc
    lines = text.splitlines()
    src = _Lines(path, lines)
    head = src.next_line()
    if head[0].upper() != "HIERARCHY":
        raise src.error(f"expected 'HIERARCHY' as the first word, got {head[0]!r}")

    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    stack: list[int] = []  # open joints; -2 marks an End Site block
    pending: tuple[str, int] | None = None  # a joint declared, waiting for its "{"
    while True:
        tokens = src.next_line()
        word = tokens[0].upper()
        if word in ("ROOT", "JOINT"):
            if word == "ROOT" and (stack or names):
                raise src.error("only one ROOT per file is supported" if not stack else "ROOT inside a joint")
            if word == "JOINT" and not stack:
                raise src.error("JOINT outside of any ROOT")
            rest = [t for t in tokens[1:] if t != "{"]
            if not rest:
                raise src.error(f"{tokens[0]} without a name")
            parent = next((s for s in reversed(stack) if s >= 0), -1)
            if parent >= 0 and stack[-1] == -2:
                raise src.error("JOINT inside an End Site")
            pending = (" ".join(rest), parent)
            if tokens[-1] == "{":
                stack.append(_add(names, parents, offsets, channels, pending))
                pending = None
        elif word == "END":
            pending = ("", -2)
            if tokens[-1] == "{":
                stack.append(_add_end(names, parents, offsets, channels, stack, src))
                pending = None
        elif word == "{":
            if pending is None:
                raise src.error("'{' without a ROOT, JOINT or End Site before it")
            if pending[1] == -2:
                stack.append(_add_end(names, parents, offsets, channels, stack, src))
            else:
                stack.append(_add(names, parents, offsets, channels, pending))
            pending = None
        elif word == "}":
            if not stack:
                raise src.error("unbalanced '}'")
            stack.pop()
            if not stack:
                break
        elif word == "OFFSET":
            if not stack:
                raise src.error("OFFSET outside of a joint")
            idx = stack[-1] if stack[-1] >= 0 else len(names) - 1
            offsets[idx] = src.floats(tokens[1:], 3, "OFFSET")
        elif word == "CHANNELS":
            if not stack or stack[-1] < 0:
                raise src.error("CHANNELS outside of a joint")
            try:
                count = int(tokens[1])
            except (IndexError, ValueError):
                raise src.error("CHANNELS must be followed by a channel count") from None
            chans = tuple(t.lower() for t in tokens[2:])
            if len(chans) != count or any(c not in _POSITION and c not in _ROTATION for c in chans):
                raise src.error(f"expected {count} channel names from Xposition..Zrotation, got {tokens[2:]}")
            channels[stack[-1]] = chans
        else:
            raise src.error(f"unexpected {tokens[0]!r} in HIERARCHY")
    if not names:
        raise src.error("no ROOT joint")
    values, frame_time = _read_motion(src, sum(len(c) for c in channels))
    return BvhClip(path, tuple(names), tuple(parents), np.array(offsets, dtype=np.float64), tuple(channels),
                   values, frame_time)


def _add(names, parents, offsets, channels, pending) -> int:
    names.append(pending[0])
    parents.append(pending[1])
    offsets.append([0.0, 0.0, 0.0])
    channels.append(())
    return len(names) - 1


def _add_end(names, parents, offsets, channels, stack, src) -> int:
    parent = next((s for s in reversed(stack) if s >= 0), -1)
    if parent < 0:
        raise src.error("End Site outside of a joint")
    _add(names, parents, offsets, channels, (f"{names[parent]}_End", parent))
    return -2


def _read_motion(src: _Lines, num_channels: int) -> tuple[np.ndarray, float]:
    try:
        tokens = src.next_line()
    except MocapFormatError:
        raise MocapFormatError(f"{src.path}: truncated BVH: no MOTION section after the HIERARCHY") from None
    if tokens[0].upper() != "MOTION":
        raise src.error(f"expected 'MOTION', got {tokens[0]!r}")
    header = {}
    for key in ("FRAMES:", "FRAME"):
        try:
            tokens = src.next_line()
        except MocapFormatError:
            raise MocapFormatError(f"{src.path}: truncated BVH: the MOTION header is incomplete") from None
        if tokens[0].upper() != key:
            raise src.error(f"expected {'Frames:' if key == 'FRAMES:' else 'Frame Time:'}, got {' '.join(tokens)!r}")
        value = tokens[1] if key == "FRAMES:" else (tokens[2] if len(tokens) > 2 else "")
        try:
            header[key] = float(value)
        except ValueError:
            raise src.error(f"expected a number in {' '.join(tokens)!r}") from None
    frames, frame_time = int(header["FRAMES:"]), header["FRAME"]
    if frames < 1 or not np.isfinite(frame_time) or frame_time <= 0:
        raise src.error(f"expected a positive frame count and frame time, got {frames} and {frame_time}")
    body = src.lines[src.row:]
    rows = [line.split() for line in body if line.strip()]
    bad = next((i for i, r in enumerate(rows) if len(r) != num_channels), None)
    if bad is not None and bad < frames:
        if bad == len(rows) - 1 or len(rows) < frames:
            raise MocapFormatError(f"{src.path}: truncated BVH: frame {bad} has {len(rows[bad])} of {num_channels} "
                                   f"values ({len(rows)} of {frames} frames present)")
        raise MocapFormatError(f"{src.path}: malformed BVH: frame {bad} has {len(rows[bad])} values, expected "
                               f"{num_channels}")
    if len(rows) < frames:
        raise MocapFormatError(f"{src.path}: truncated BVH: the header declares {frames} frames, the file has "
                               f"{len(rows)}")
    try:
        values = np.array(rows[:frames], dtype=np.float64)
    except ValueError:
        raise MocapFormatError(f"{src.path}: malformed BVH: non-numeric value in the MOTION data") from None
    if not np.isfinite(values).all():
        frame = int(np.argwhere(~np.isfinite(values))[0, 0])
        raise MocapFormatError(f"{src.path}: BVH frame {frame} contains NaN or inf")
    return values, frame_time
