"""``unimask-sim view TARGET --rerun OUT.rrd``: an episode as a Rerun recording, for people who inspect
runs in the Rerun viewer (``rerun OUT.rrd``). Needs the optional ``rerun-sdk`` (``pip install
'unimask-sim[rerun]'``); no display is needed to write it.

The episode is re-simulated from its scenario (runs are deterministic per seed), and every control step
logs, on the timeline ``sim_time`` [s], in the world frame [m]:

- ``world/human/true``: the human's joints and bones, true (grey); ``world/human/hidden``: the joints the
  robot could not see (red);
- ``world/prediction/now`` (cyan, the reconstruction of now) and ``world/prediction/ahead`` (violet, the
  forecast the task acts on), the same colours as the videos and the interactive viewer;
- ``world/robot``: the position of every body that is not the human's (the robot or avatar, the object);
- ``metrics/...``: the visible fraction, the predictor's time, and the task's scalars (separation, error);
- ``phase``: a text log entry whenever the handover's phase changes.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from sim.report import GHOST_AHEAD_RGBA, GHOST_NOW_RGBA
from sim.viewer import HIDDEN_RGBA, scenario_file_of

__all__ = ["record_rerun"]

TRUE_RGBA = (0.75, 0.75, 0.75, 1.0)
ROBOT_RGBA = (0.95, 0.6, 0.1, 1.0)


def _rerun():
    try:
        import rerun
    except ImportError as err:
        raise ValueError("--rerun needs the Rerun SDK: pip install 'unimask-sim[rerun]' (or rerun-sdk)") from err
    return rerun


def record_rerun(target: str | Path, out: str | Path, seed: int | None = None,
                 data_root: str | Path | None = None) -> int:
    """Write the episode of a scenario file or a run folder to ``out`` (.rrd); returns the steps logged.

    The file appears complete or not at all (written beside it, then renamed)."""
    from sim.runner import forecast_shown
    from sim.scenario import build_task, load_scenario

    rr = _rerun()
    out = Path(out)
    scenario, _ = load_scenario(scenario_file_of(target))
    seed = scenario.scenario.seed if seed is None else seed
    task = build_task(scenario, seed, data_root)
    bones = _bones(task.skeleton.parents)
    others = [b for b in range(1, task.model.nbody) if not task.model.body(b).name.startswith("human/")]
    partial = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    recording = rr.RecordingStream("unimask-sim", recording_id=f"{scenario.name}-seed{seed}")
    recording.save(str(partial))
    steps, phase, finished = 0, None, False
    try:
        while not task.done:
            record = task.step()
            recording.set_time("sim_time", duration=float(record.t))
            _log_step(rr, recording, record, forecast_shown(task, record.percept), bones,
                      task.data.xpos[others])
            if getattr(record, "phase", None) not in (None, phase):
                phase = record.phase
                recording.log("phase", rr.TextLog(f"phase: {phase}"))
            steps += 1
        recording.flush()
        finished = True
    finally:
        recording.disconnect()
        if not finished:
            partial.unlink(missing_ok=True)
    os.replace(partial, out)
    return steps


def _bones(parents) -> list[tuple[int, int]]:
    return [(p, j) for j, p in enumerate(parents) if p >= 0]


def _log_step(rr, recording, record, ahead: np.ndarray, bones: list[tuple[int, int]], others: np.ndarray) -> None:
    percept = record.percept
    truth = percept.truth
    recording.log("world/human/true", rr.Points3D(truth, colors=[TRUE_RGBA], radii=0.015))
    recording.log("world/human/bones", rr.LineStrips3D([truth[[p, j]] for p, j in bones], colors=[TRUE_RGBA],
                                                       radii=0.005))
    recording.log("world/human/hidden", rr.Points3D(truth[~percept.visible], colors=[HIDDEN_RGBA], radii=0.025))
    for name, points, rgba in (("now", percept.now, GHOST_NOW_RGBA), ("ahead", ahead, GHOST_AHEAD_RGBA)):
        shown = points[np.isfinite(points).all(axis=1)]
        recording.log(f"world/prediction/{name}", rr.Points3D(shown, colors=[rgba], radii=0.02))
    recording.log("world/robot", rr.Points3D(others, colors=[ROBOT_RGBA], radii=0.02))
    recording.log("metrics/visible_fraction", rr.Scalars(float(percept.visible.mean())))
    recording.log("metrics/predictor_ms", rr.Scalars(float(percept.predictor_ms)))
    for field in ("separation_m", "error_m"):  # the task's own scalars, where its record has them
        value = getattr(record, field, None)
        if value is not None and np.isfinite(value):
            recording.log(f"metrics/{field}", rr.Scalars(float(value)))
