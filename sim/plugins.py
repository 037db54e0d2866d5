"""Classes named by "package.module:Class": how a scenario plugs in a predictor or a robot policy of its own.

:func:`load_class` imports the module, finds the class (a dotted path inside the module works too) and
checks that it has the methods of its protocol; every failure is one line naming the key, the spec and what
is missing, before any episode runs.
"""

from __future__ import annotations

import importlib
import inspect
import re
from typing import Any

__all__ = ["CLASS_PATH", "load_class"]

CLASS_PATH = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")  # "package.module:Class"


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
    return obj
