"""Shared fixtures: the real-data fixtures live in ../shared/data beside the project root."""

from __future__ import annotations

import os
from pathlib import Path

# Headless rendering for the video tests; MuJoCo picks its OpenGL platform when first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
SLOW_TESTS = Path(__file__).with_name("slow_tests.txt")


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "slow: takes a second or more (tests/slow_tests.txt); -m 'not slow' skips them")


def pytest_collection_modifyitems(config, items) -> None:
    """Mark the tests listed in tests/slow_tests.txt as slow (every parametrisation of each; a file's path
    alone marks all its tests, for modules whose shared fixtures are the slow part)."""
    slow = {line.strip() for line in SLOW_TESTS.read_text().splitlines() if line.strip() and not line.startswith("#")}
    for item in items:
        if item.nodeid.split("[")[0] in slow or item.nodeid.split("::")[0] in slow:
            item.add_marker(pytest.mark.slow)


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

    from sim.offscreen import renderer

    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
    try:
        renderer(model, 16, 16).close()
    except Exception as err:  # noqa: BLE001 - any GL failure means: no offscreen rendering here
        pytest.skip(f"no offscreen OpenGL (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {err}")


@pytest.fixture
def skip_without_robot_file():
    """A function that skips the test when a shipped scenario runs a robot or avatar file that is not on
    this machine (a fresh clone has none; each scenario's header says where to get its file)."""
    return _skip_without_robot_file


def _skip_without_robot_file(scenario_path: Path) -> None:
    import tomllib

    data = tomllib.loads(Path(scenario_path).read_text())
    robot_file = data.get("robot", {}).get("mjcf") or data.get("teleop", {}).get("avatar_mjcf")
    if robot_file and not Path(os.path.expandvars(robot_file)).expanduser().is_file():
        pytest.skip(f"{Path(scenario_path).name} runs the robot file {robot_file}, absent here (see the scenario's "
                    "comments)")
