"""Classes named by "package.module:Class": how a scenario plugs in a predictor or a robot policy of its own.

:func:`load_class` imports the module, finds the class (a dotted path inside the module works too) and
checks that it has the methods of its protocol; every failure is one line naming the key, the spec and what
is missing, before any episode runs. Once loaded, an exception raised inside a plug-in's own code is the
user's to fix, not a crash of the testbed: :func:`call_plugin` turns one into an error naming the plug-in,
the method and when, and :func:`plugin_blame` finds the plug-in in any exception's traceback (the command
lines report it in one line, exit status 2).
"""

from __future__ import annotations

import importlib
import inspect
import re
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["CLASS_PATH", "load_class", "call_plugin", "plugin_blame", "exception_text"]

CLASS_PATH = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")  # "package.module:Class"
# Source file of every plug-in module loaded in this process -> (key, spec) of each class loaded from it.
_LOADED: dict[str, list[tuple[str, str]]] = {}


def load_class(spec: str, key: str, methods: tuple[str, ...], protocol: str,
               error: type[Exception] = ValueError) -> type:
    """The class ``spec`` ("package.module:Class") names, with every one of ``methods``.

    Args:
        spec: the module and the class, separated by a colon.
        key: what names it in a scenario, for the messages (e.g. ``predictor``, ``handover.policy``).
        methods: the protocol's methods the class must have.
        protocol: the protocol in words, for the message of a class that lacks a method.
        error: the exception raised.

    Raises:
        error: a spec of another form, a module that cannot be imported (any error in it, in one line), no
            such attribute, an attribute that is not a class, or a missing method.
    """
    if not CLASS_PATH.match(spec):
        raise error(f"{key} {spec!r}: expected \"package.module:Class\"")
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # the user's module: any error in it is theirs to see, in one line
        raise error(f"{key} {spec!r}: cannot import module {module_name!r} ({type(exc).__name__}: {exc}); "
                    "is it on PYTHONPATH or installed?") from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise error(f"{key} {spec!r}: module {module_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    if not inspect.isclass(obj):
        raise error(f"{key} {spec!r}: {attr} is not a class (it is a {type(obj).__name__})")
    missing = [m for m in methods if not callable(getattr(obj, m, None))]
    if missing:
        raise error(f"{key} {spec!r}: class {obj.__qualname__} has no {' or '.join(missing)} method; "
                    f"the protocol is {protocol}")
    _remember(module, key, spec)
    return obj


def _remember(module, key: str, spec: str) -> None:
    source = getattr(module, "__file__", None)
    if source:
        entries = _LOADED.setdefault(str(Path(source).resolve()), [])
        if (key, spec) not in entries:
            entries.append((key, spec))


def exception_text(exc: BaseException) -> str:
    """``Type: message`` of an exception, its first line only (a KeyError's repr, an empty message left out)."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def call_plugin(name: str, method: str, call: Callable[[], Any], when: str, error: type[Exception]) -> Any:
    """``call()``, a plug-in's ``method``; any exception it raises becomes ``error`` naming the plug-in
    ``name`` ("module:Class"), the method and ``when`` (e.g. "at step 12, t = 0.480 s")."""
    try:
        return call()
    except Exception as exc:  # the user's code: any error in it is theirs to see, in one line
        raise error(f"{name}: {method} raised {exception_text(exc)} {when}".rstrip()) from exc


def plugin_blame(exc: BaseException) -> str | None:
    """The plug-in an exception came from, as one line (``handover.policy 'mine:Policy' raised IndexError:
    ... in Policy.__call__ (mine.py:14)``), or None when no frame of its traceback is in a loaded plug-in's
    module."""
    frames = [(frame.f_code, line) for frame, line in traceback.walk_tb(exc.__traceback__)
              if str(Path(frame.f_code.co_filename).resolve()) in _LOADED]
    if not frames:
        return None
    code, line = frames[-1]  # the innermost: where the plug-in's code failed
    entries = _LOADED[str(Path(code.co_filename).resolve())]
    qualname = getattr(code, "co_qualname", code.co_name)
    key, spec = next((e for e in entries if qualname.startswith(e[1].partition(":")[2] + ".")), entries[0])
    return f"{key} {spec!r} raised {exception_text(exc)} in {qualname} ({Path(code.co_filename).name}:{line})"
