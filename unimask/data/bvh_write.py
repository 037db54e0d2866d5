"""Writing BVH text (see :mod:`unimask.data.bvh`)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

from unimask.data.bvh_format import BVHMotion, _Layout, _motion_to_values

_NUMBER_FORMAT = "%.9f"


def write_bvh(path: str | os.PathLike, motion: BVHMotion) -> None:
    """Write a motion as BVH, atomically (a temporary file in the same folder, then ``os.replace``).

    The hierarchy and channel layout are ``motion``'s; a leaf joint without channels is written as an End Site.
    Lengths are written in file units (divided by ``motion.scale``) and angles in degrees, with 9 decimals.

    Raises:
        ValueError: a rotation or position needs a channel the joint lacks (e.g. a non-identity rotation on
            a joint without rotation channels).
    """
    roots = [j for j, p in enumerate(motion.skeleton.parents) if p < 0]
    if roots != [0]:
        raise ValueError(f"{path}: BVH holds one tree; the skeleton has roots {roots}, expected joint 0 only")
    order = _depth_first(motion.skeleton.parents)
    layout = _Layout.build(motion.channels, motion.skeleton.joint_names, order)
    values = _motion_to_values(path, motion, layout)  # (T, C)

    def write(fh: TextIO) -> None:
        fh.write("HIERARCHY\n")
        fh.writelines(f"{line}\n" for line in _hierarchy_lines(motion, 0, 0))
        fh.write(f"MOTION\nFrames: {motion.num_frames}\nFrame Time: {motion.frame_time!r}\n")
        if values.size:
            np.savetxt(fh, values, fmt=_NUMBER_FORMAT, delimiter=" ")

    _write_atomic(Path(path), write)


# --- writing ---------------------------------------------------------------------------------------------


def _depth_first(parents: Sequence[int]) -> list[int]:
    """Joints in the order the hierarchy is written: each joint, then its children's subtrees in index order."""
    children: dict[int, list[int]] = {}
    for j, p in enumerate(parents):
        children.setdefault(p, []).append(j)
    order: list[int] = []
    stack = list(reversed(children.get(-1, [])))
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children.get(j, [])))
    return order


def _hierarchy_lines(motion: BVHMotion, j: int, depth: int) -> list[str]:
    """The ROOT/JOINT/End Site block of joint ``j`` and its subtree, in file units."""
    pad = "\t" * depth
    children = motion.skeleton.children(j)
    offset = " ".join(_NUMBER_FORMAT % v for v in motion.skeleton.offsets[j] / motion.scale)
    name = motion.skeleton.joint_names[j]
    if not children and not motion.channels[j] and depth > 0:
        return [f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET {offset}", f"{pad}}}"]
    channels = motion.channels[j]
    lines = [f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}", f"{pad}{{", f"{pad}\tOFFSET {offset}",
             f"{pad}\tCHANNELS {len(channels)} {' '.join(channels)}".rstrip()]
    for child in children:
        lines += _hierarchy_lines(motion, child, depth + 1)
    return lines + [f"{pad}}}"]


def _write_atomic(path: Path, write: Callable[[TextIO], None]) -> None:
    """Call ``write(file)`` on a temporary file next to ``path``, then move it onto ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            write(fh)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
