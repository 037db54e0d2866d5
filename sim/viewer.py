"""``unimask-sim view``: watch an episode in MuJoCo's interactive viewer (the passive viewer), with the
prediction drawn as a ghost (cyan: the reconstruction of now, violet: the forecast the task acts on) and
the hidden joints marked.

A scenario file runs its episode live; a run folder is replayed from its ``scenario.toml``, which repeats
the episode exactly (runs are deterministic per seed: the viewer re-simulates it rather than reading
positions back, so the robot, the human and the object are all there).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from sim.report import GHOST_AHEAD_RGBA, GHOST_NOW_RGBA

__all__ = ["display_problem", "ghost_markers", "scenario_file_of", "view"]

HIDDEN_RGBA = (0.95, 0.15, 0.15, 0.9)


def display_problem() -> str | None:
    """Why no window can open here (None when one can): the passive viewer needs a display."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display ($DISPLAY and $WAYLAND_DISPLAY are unset)"
    if os.environ.get("MUJOCO_GL", "glfw").lower() not in ("glfw", ""):
        return f"MUJOCO_GL={os.environ['MUJOCO_GL']} is an offscreen platform; the viewer needs glfw"
    return None


def ghost_markers(percept, ahead: np.ndarray | None) -> list[tuple[np.ndarray, tuple, float]]:
    """(position, rgba, radius) of every marker of one step: the ghost, and the hidden joints' truth."""
    markers = [(p, GHOST_NOW_RGBA, 0.03) for p in percept.now if np.isfinite(p).all()]
    if ahead is not None:
        markers += [(p, GHOST_AHEAD_RGBA, 0.04) for p in ahead if np.isfinite(p).all()]
    markers += [(p, HIDDEN_RGBA, 0.02) for p, seen in zip(percept.truth, percept.visible) if not seen]
    return markers


def _draw(scene, markers) -> None:
    import mujoco

    scene.ngeom = 0
    for pos, rgba, radius in markers[: scene.maxgeom]:
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius, 0, 0]),
                            np.asarray(pos, float), np.eye(3).reshape(-1), np.asarray(rgba, np.float32))
        scene.ngeom += 1


def scenario_file_of(target: str | Path) -> Path:
    """The scenario a viewer replays: the file itself, or a run folder's scenario.toml (FileNotFoundError
    naming the folder when it has none)."""
    target = Path(target)
    if not target.exists():
        raise FileNotFoundError(f"{target}: no such scenario file or run folder")
    if not target.is_dir():
        return target
    if not (target / "scenario.toml").is_file():
        raise FileNotFoundError(f"{target}: not a run folder (no scenario.toml; runs write one since this version)")
    return target / "scenario.toml"


def view(target: str | Path, seed: int | None = None, data_root: str | Path | None = None,
         speed: float = 1.0) -> None:
    """Open the viewer on a scenario file or a finished run's folder; ValueError when no window can open."""
    from sim.runner import forecast_shown
    from sim.scenario import build_task, load_scenario

    scenario, _ = load_scenario(scenario_file_of(target))
    problem = display_problem()
    if problem:
        raise ValueError(f"unimask-sim view needs a window and cannot open one: {problem}; "
                         "record a video instead: unimask-sim run SCENARIO --video")
    import mujoco.viewer

    task = build_task(scenario, scenario.scenario.seed if seed is None else seed, data_root)
    with mujoco.viewer.launch_passive(task.model, task.data) as viewer:
        while viewer.is_running() and not task.done:
            start = time.perf_counter()
            record = task.step()
            with viewer.lock():
                _draw(viewer.user_scn, ghost_markers(record.percept, forecast_shown(task, record.percept)))
            viewer.sync()
            time.sleep(max(0.0, 1.0 / (task.control_hz * speed) - (time.perf_counter() - start)))
        while viewer.is_running():  # the episode is over: keep the last frame up until the window closes
            time.sleep(0.05)
