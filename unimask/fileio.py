"""Reading text files and writing any file atomically: the one reader every parser uses, the one writer
every output goes through.

The reader turns an undecodable byte into an error naming the file and its line, so that a Latin-1 config,
scenario or data file is never a bare codec traceback. The writer writes to a temporary file beside the
target and renames it, so a reader never sees half a file and a failure (or Ctrl-C) leaves no temporary
file behind.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from pathlib import Path

__all__ = ["TextFileError", "read_text", "atomic_write"]


class TextFileError(ValueError):
    """A text file that cannot be read; the message starts with ``path:line:`` (or ``path:``).

    Attributes:
        path: the file.
        line: 1-based line of the problem, or None when it concerns the whole file.
        reason: the message without the location.
    """

    def __init__(self, path: str | os.PathLike, line: int | None, reason: str) -> None:
        super().__init__(f"{path}{'' if line is None else f':{line}'}: {reason}")
        self.path, self.line, self.reason = str(path), line, reason

    def __reduce__(self):  # picklable across worker processes
        return type(self), (self.path, self.line, self.reason)


def read_text(path: str | os.PathLike, what: str = "text file") -> str:
    """The file decoded as UTF-8 (a leading byte-order mark is dropped).

    Args:
        what: what the file should be, for the message (e.g. "TOML scenario").

    Raises:
        FileNotFoundError: no such file.
        TextFileError: a folder, an unreadable file, or bytes that are not UTF-8 (the line is named).
    """
    path = Path(path)
    if path.is_dir():
        raise TextFileError(path, None, f"is a folder; expected a {what}")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file; expected a {what}") from None
    except OSError as err:
        raise TextFileError(path, None, f"cannot read ({err.strerror or err}); expected a readable {what}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise TextFileError(path, line, f"byte 0x{data[err.start]:02x} is not UTF-8; expected a UTF-8 {what}") from None


def atomic_write(path: str | os.PathLike, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a temporary path beside ``path``, then rename it onto ``path``. The temporary
    name holds the process id: two processes writing one path (sweep workers filling a cache) never share it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    return path
