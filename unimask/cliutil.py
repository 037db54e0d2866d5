"""What both command lines (``unimask`` and ``unimask-sim``) share: one-line errors with exit status 2,
range-checked option types, output paths checked before any work, atomic JSON output.

Imported by the two CLI modules only (and re-exported by :mod:`unimask.cli` for older imports).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
import warnings
from collections.abc import Iterable
from pathlib import Path

from unimask.config import check_range
from unimask.fileio import atomic_write

__all__ = ["UsageError", "CliParser", "write_json_atomic", "run_cli", "int_option", "float_option",
           "check_output_file", "check_output_dir"]


class UsageError(Exception):
    """Bad input the user can fix; printed as one line, exit status 2."""


class CliParser(argparse.ArgumentParser):
    """argparse that reports errors in one line (no usage dump) and exits with status 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def write_json_atomic(path: str | Path, data: dict) -> None:
    """Write JSON through a temporary file and a rename, so a reader never sees half a file."""
    text = json.dumps(data, indent=2) + "\n"
    atomic_write(path, lambda tmp: tmp.write_text(text))


# --- option types: argparse names the option in the message ("argument --seed: must be >= 0, got -1") ---


def _option_type(kind: type, low: float | None, high: float | None):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, "
                                             f"got {text!r}") from None
        try:
            return check_range("value", value, low, high)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err).removeprefix("value ")) from None

    parse.__name__ = kind.__name__
    return parse


def int_option(low: int | None = None, high: int | None = None):
    """An argparse ``type`` for an integer in ``low .. high`` (either end open when None)."""
    return _option_type(int, low, high)


def float_option(low: float | None = None, high: float | None = None):
    """An argparse ``type`` for a finite number in ``low .. high`` (NaN and inf refused)."""
    return _option_type(float, low, high)


# --- output paths: checked before the work, so a long run never ends on an unwritable path -------------


def _writable_ancestor(path: Path, option: str) -> None:
    """The nearest existing folder above ``path`` must be a folder this process can create files in."""
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: {parent} is a file; expected a folder there")
    try:  # a real probe: os.access says yes to root on a read-only mount
        with tempfile.TemporaryFile(dir=parent, prefix=".unimask-probe-"):
            pass
    except OSError as err:
        raise UsageError(f"{option} {path}: cannot write in {parent} ({err.strerror or err}); expected a "
                         "writable folder") from None


def check_output_file(path: Path | None, option: str, inputs: Iterable[str | Path] = ()) -> None:
    """``path`` can be written as a file and is none of the command's ``inputs`` (None: not given)."""
    if path is None:
        return
    path = Path(path).expanduser()
    if path.is_dir():
        raise UsageError(f"{option} {path}: is a folder; expected a file name")
    if path.exists() and any(Path(i).expanduser().exists() and path.samefile(Path(i).expanduser()) for i in inputs):
        raise UsageError(f"{option} {path}: is also an input; expected a new file name (the input is kept)")
    _writable_ancestor(path, option)


def check_output_dir(path: Path | None, option: str) -> None:
    """``path`` is, or can be made, a folder to write in (None: the option was not given)."""
    if path is None:
        return
    path = Path(path).expanduser()
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: is a file; expected a folder")
    _writable_ancestor(path / "probe", option)


# --- dispatch ---------------------------------------------------------------------------------------------


def run_cli(prog: str, commands: dict, parser: argparse.ArgumentParser, argv: list[str] | None) -> int:
    """Parse, dispatch, and turn the user's errors into one line and exit status 2 (130 on Ctrl-C)."""
    args = parser.parse_args(argv)
    args.command_line = shlex.join([prog, *(sys.argv[1:] if argv is None else argv)])  # recorded with results
    warnings.formatwarning = lambda message, category, *a, **k: f"warning: {message}\n"
    try:
        commands[args.command](args)
    except (UsageError, OSError, ValueError, KeyError) as exc:  # ConfigError, DataError, CheckpointError: ValueError
        text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"{prog}: error: {text}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # e.g. training stopped on a non-finite loss: a message, not a traceback
        if type(exc).__name__ != "TrainingStopped":
            raise
        print(f"{prog}: stopped: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        print(f"{prog}: interrupted" + (f": {exc}" if str(exc) else ""), file=sys.stderr)
        return 130
    return 0
