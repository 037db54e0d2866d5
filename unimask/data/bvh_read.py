"""Reading BVH text: the hierarchy, the MOTION header, the frame values (see :mod:`unimask.data.bvh`)."""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from unimask.data.bvh_format import (
    _CANONICAL_CHANNEL,
    CHANNEL_NAMES,
    MAX_DEPTH,
    BVHError,
    BVHMotion,
    _check_positive,
    _Layout,
    _values_to_motion,
    guess_scale,
)
from unimask.fileio import TextFileError, read_text
from unimask.skeleton import Skeleton

_TOKEN = re.compile(r"[{}]|[^\s{}]+")


def read_bvh(path: str | os.PathLike, scale: float | None = None) -> BVHMotion:
    """Read a BVH file.

    Args:
        path: the file.
        scale: metres per file unit; None guesses it from the skeleton's size (see :func:`guess_scale`).
            The scale used is ``motion.scale``.

    Returns:
        The motion, lengths in metres.

    Raises:
        BVHError: the file is missing, empty or malformed; the message names the file, the line and what
            was expected.
        ValueError: ``scale`` is not a positive number.
    """
    if scale is not None:
        _check_positive("scale", scale, "[m per file unit]")
    lines = _read_lines(path)
    motion_line = _find_motion_line(path, lines)
    hierarchy = _parse_hierarchy(_Tokens(path, lines[: motion_line - 1]))
    header = _parse_motion_header(path, lines, motion_line)
    layout = _Layout.build(hierarchy.channels, hierarchy.names, range(len(hierarchy.names)))
    values = _parse_frames(path, header, layout)
    skeleton_file = Skeleton(Path(path).stem, tuple(hierarchy.names), tuple(hierarchy.parents),
                             np.asarray(hierarchy.offsets, dtype=np.float64).reshape(-1, 3))
    scale = guess_scale(skeleton_file) if scale is None else float(scale)
    return _values_to_motion(values, layout, skeleton_file, tuple(hierarchy.channels), header.frame_time, scale)


# --- reading: text to hierarchy --------------------------------------------------------------------------


@dataclass
class _Hierarchy:
    """The HIERARCHY section, in file units; joints in file order."""

    names: list[str]
    parents: list[int]
    offsets: list[tuple[float, float, float]]
    channels: list[tuple[str, ...]]


class _Tokens:
    """The hierarchy's words and braces, each with its 1-based line number."""

    def __init__(self, path: str | os.PathLike, lines: Sequence[str]) -> None:
        self.path = path
        self.items = [(n, t) for n, line in enumerate(lines, 1) for t in _TOKEN.findall(line)]
        self.pos = 0
        self.last_line = max(len(lines), 1)

    def error(self, line: int, reason: str) -> BVHError:
        return BVHError(self.path, line, reason)

    def peek(self) -> tuple[int, str] | None:
        return self.items[self.pos] if self.pos < len(self.items) else None

    def take(self, expected: str) -> tuple[int, str]:
        """The next token; ``expected`` describes it for the error at the end of the hierarchy."""
        item = self.peek()
        if item is None:
            raise self.error(self.last_line, f"hierarchy ends early; expected {expected}")
        self.pos += 1
        return item

    def expect(self, word: str) -> int:
        """Consume ``word`` (case-insensitive) and return its line."""
        line, token = self.take(repr(word))
        if token.lower() != word.lower():
            raise self.error(line, f"found {token!r}; expected {word!r}")
        return line

    def rest_of_line(self, line: int) -> list[str]:
        """Consume the tokens left on ``line`` up to (not including) an opening brace."""
        words = []
        while (item := self.peek()) is not None and item[0] == line and item[1] != "{":
            words.append(item[1])
            self.pos += 1
        return words

    def number(self, what: str) -> float:
        line, token = self.take(what)
        try:
            value = float(token)
        except ValueError:
            raise self.error(line, f"found {token!r}; expected {what}") from None
        if not math.isfinite(value):
            raise self.error(line, f"found {token!r}; expected a finite {what}")
        return value


def _read_lines(path: str | os.PathLike) -> list[str]:
    try:
        text = read_text(path, "BVH file")
    except FileNotFoundError:
        raise BVHError(path, None, "cannot read the file (no such file); expected a readable BVH file") from None
    except TextFileError as err:
        raise BVHError(path, err.line, err.reason) from None
    if not text.strip():
        raise BVHError(path, 1, "the file is empty; expected 'HIERARCHY'")
    return text.splitlines()


def _find_motion_line(path: str | os.PathLike, lines: Sequence[str]) -> int:
    """1-based number of the 'MOTION' line."""
    for n, line in enumerate(lines, 1):
        if line.strip().upper() == "MOTION":
            return n
    raise BVHError(path, len(lines), "no MOTION section; expected a line 'MOTION' after the hierarchy")


def _parse_hierarchy(tokens: _Tokens) -> _Hierarchy:
    tokens.expect("HIERARCHY")
    tokens.expect("ROOT")
    hierarchy = _Hierarchy([], [], [], [])
    _parse_joint(tokens, hierarchy, parent=-1, keyword="ROOT", depth=0)
    if (item := tokens.peek()) is not None:
        raise tokens.error(item[0], f"found {item[1]!r} after the root joint; expected 'MOTION' "
                                    "(one ROOT per file)")
    return hierarchy


def _parse_joint(tokens: _Tokens, hierarchy: _Hierarchy, parent: int, keyword: str, depth: int) -> None:
    """A ROOT or JOINT block, its keyword already consumed; ``depth``: joints above it."""
    keyword_line = tokens.items[tokens.pos - 1][0]
    if depth > MAX_DEPTH:
        raise tokens.error(keyword_line, f"joints nested {depth} deep; expected at most {MAX_DEPTH}")
    name = " ".join(tokens.rest_of_line(keyword_line))
    if not name:
        raise tokens.error(keyword_line, f"{keyword} without a name; expected '{keyword} <name>'")
    index = len(hierarchy.names)
    hierarchy.names.append(name)
    hierarchy.parents.append(parent)
    tokens.expect("{")
    hierarchy.offsets.append(_parse_offset(tokens))
    hierarchy.channels.append(_parse_channels(tokens))
    while True:
        line, token = tokens.take("'JOINT', 'End Site' or '}'")
        if token == "}":
            return
        if token.upper() == "JOINT":
            _parse_joint(tokens, hierarchy, index, "JOINT", depth + 1)
        elif token.lower() == "end":
            tokens.expect("Site")
            _parse_end_site(tokens, hierarchy, index)
        else:
            raise tokens.error(line, f"found {token!r} in joint {name!r}; expected 'JOINT', 'End Site' or '}}'")


def _parse_offset(tokens: _Tokens) -> tuple[float, float, float]:
    tokens.expect("OFFSET")
    return (tokens.number("an X offset"), tokens.number("a Y offset"), tokens.number("a Z offset"))


def _parse_channels(tokens: _Tokens) -> tuple[str, ...]:
    """An optional 'CHANNELS n name...' line; a joint without one has no channels."""
    item = tokens.peek()
    if item is None or item[1].upper() != "CHANNELS":
        return ()
    tokens.pos += 1
    line, count = tokens.take("a channel count")
    if not count.isdigit() or int(count) > len(CHANNEL_NAMES):
        raise tokens.error(line, f"channel count {count!r}; expected a whole number from 0 to {len(CHANNEL_NAMES)}")
    names = tuple(_channel_name(tokens) for _ in range(int(count)))
    if len(set(names)) != len(names):
        raise tokens.error(line, f"repeated channel in {' '.join(names)}; expected each channel at most once")
    return names


def _channel_name(tokens: _Tokens) -> str:
    line, token = tokens.take("a channel name")
    name = _CANONICAL_CHANNEL.get(token.lower())
    if name is None:
        raise tokens.error(line, f"unknown channel {token!r}; expected one of {', '.join(CHANNEL_NAMES)}")
    return name


def _parse_end_site(tokens: _Tokens, hierarchy: _Hierarchy, parent: int) -> None:
    name = f"{hierarchy.names[parent]}_Site"
    suffix = 2
    while name in hierarchy.names:
        name, suffix = f"{hierarchy.names[parent]}_Site{suffix}", suffix + 1
    hierarchy.names.append(name)
    hierarchy.parents.append(parent)
    tokens.expect("{")
    hierarchy.offsets.append(_parse_offset(tokens))
    hierarchy.channels.append(())
    tokens.expect("}")


# --- reading: text to frame values -----------------------------------------------------------------------


@dataclass(frozen=True)
class _MotionHeader:
    frames_line: int  # 1-based line of 'Frames:'
    num_frames: int
    frame_time: float  # [s]
    rows: list[tuple[int, str]]  # (1-based line, text) of every non-blank line after 'Frame Time:'


def _next_content_line(lines: Sequence[str], after: int) -> int:
    """1-based number of the first non-blank line after line ``after`` (len(lines) + 1 if none)."""
    n = after + 1
    while n <= len(lines) and not lines[n - 1].strip():
        n += 1
    return n


def _header_field(path: str | os.PathLike, lines: Sequence[str], n: int, pattern: str, expected: str) -> str:
    text = lines[n - 1].strip() if n <= len(lines) else ""
    match = re.fullmatch(pattern, text, flags=re.IGNORECASE)
    if match is None:
        found = f"found {text!r}" if text else "found nothing"
        raise BVHError(path, min(n, len(lines)), f"{found}; expected {expected}")
    return match[1]


def _parse_motion_header(path: str | os.PathLike, lines: Sequence[str], motion_line: int) -> _MotionHeader:
    frames_line = _next_content_line(lines, motion_line)
    count = _header_field(path, lines, frames_line, r"Frames\s*:\s*(\S+)", "'Frames: <count>'")
    if not count.isdigit():
        raise BVHError(path, frames_line, f"frame count {count!r}; expected a whole number")
    time_line = _next_content_line(lines, frames_line)
    time_text = _header_field(path, lines, time_line, r"Frame\s+Time\s*:\s*(\S+)", "'Frame Time: <seconds>'")
    try:
        frame_time = float(time_text)
    except ValueError:
        frame_time = math.nan
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise BVHError(path, time_line, f"Frame Time {time_text!r}; expected a positive number of seconds")
    rows = [(n, lines[n - 1]) for n in range(time_line + 1, len(lines) + 1) if lines[n - 1].strip()]
    return _MotionHeader(frames_line, int(count), frame_time, rows)


def _parse_frames(path: str | os.PathLike, header: _MotionHeader, layout: _Layout) -> np.ndarray:
    """(T, C) channel values in file units and degrees; every value checked to be a finite number."""
    num_columns = len(layout.labels)
    values = np.empty((len(header.rows), num_columns))
    for i, (n, text) in enumerate(header.rows):
        fields = text.split()
        if len(fields) != num_columns:
            raise BVHError(path, n, f"frame row has {len(fields)} values; expected {num_columns} (one per channel)")
        try:
            values[i] = np.asarray(fields, dtype=np.float64)
        except ValueError:
            column = next(c for c, f in enumerate(fields) if not _is_float(f))
            raise _bad_value(path, n, column, fields[column], layout) from None
    rows, columns = np.nonzero(~np.isfinite(values))
    if rows.size:
        row, column = int(rows[0]), int(columns[0])
        raise _bad_value(path, header.rows[row][0], column, header.rows[row][1].split()[column], layout)
    if len(header.rows) != header.num_frames:
        raise BVHError(path, header.frames_line, f"Frames: {header.num_frames} but {len(header.rows)} frame rows "
                                                 f"follow; expected {header.num_frames} rows of {num_columns} values")
    return values


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _bad_value(path: str | os.PathLike, line: int, column: int, text: str, layout: _Layout) -> BVHError:
    return BVHError(path, line, f"column {column + 1} ({layout.labels[column]}) is {text!r}; expected a finite "
                                "number")
