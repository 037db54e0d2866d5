"""Offscreen rendering that a CUDA build of torch survives in the same process.

Mesa's software OpenGL (EGL with llvmpipe, what a machine without a GPU renders with) loads the system's
libLLVM, whose symbols then take precedence over the LLVM built into triton (the compiler a CUDA build of
torch ships, imported the first time an optimiser or ``torch.compile`` needs it). Importing triton after a
context exists crashes the process with a segmentation fault (issue 33: the test suite died about 95 tests
in, at AdamW's first import of ``torch._dynamo``). Imported before the first context, triton binds its own
LLVM and both work. So every renderer the package makes comes from :func:`renderer`.
"""

from __future__ import annotations

import importlib.util

__all__ = ["renderer", "load_triton_first"]


def load_triton_first() -> None:
    """Import triton when it is installed (a CUDA build of torch), before any OpenGL context; a no-op
    otherwise (the CPU build has no triton). About 0.5 s, once per process."""
    if importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401 - imported for its side effect: its LLVM loaded before Mesa's


def renderer(model, height: int, width: int):
    """``mujoco.Renderer(model, height, width)``, triton loaded first (module docstring)."""
    import mujoco

    load_triton_first()
    return mujoco.Renderer(model, height, width)
