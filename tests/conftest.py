"""Shared fixtures: the real-data fixtures live in ../shared/data beside the project root."""

from __future__ import annotations

from pathlib import Path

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
