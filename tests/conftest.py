"""Shared fixtures: the real-data fixtures live in ../shared/data beside the project root."""

from __future__ import annotations

import os
from pathlib import Path

# Headless rendering for the video tests; MuJoCo picks its OpenGL platform when first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def shared_path(*parts: str) -> Path:
    """A fixture path; the test is skipped with a reason when the shared data folder is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real-data fixture {path} is absent (a fresh clone has no ../shared/data)")
    return path


@pytest.fixture
def h36m_root() -> Path:
    return shared_path("h36m", "dataset")


@pytest.fixture
def cmu_root() -> Path:
    return shared_path("cmu_mocap")


@pytest.fixture
def offscreen_gl() -> None:
    """Skip when this machine cannot render offscreen (no EGL or OSMesa)."""
    import mujoco

    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
    try:
        mujoco.Renderer(model, 16, 16).close()
    except Exception as err:  # noqa: BLE001 - any GL failure means: no offscreen rendering here
        pytest.skip(f"no offscreen OpenGL (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {err}")
