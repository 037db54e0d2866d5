"""The Task protocol: what the runner, the environments, the reports, the viewers and the bench use of a
task, so that none of them branches on which task it is. :class:`~sim.tasks.handover.HandoverTask` and
:class:`~sim.tasks.teleop.TeleopTask` implement it; a new task that does can be run by all of them.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import mujoco
import numpy as np

from sim.tasks.perceiver import Percept
from unimask.skeleton import Skeleton

__all__ = ["Task", "StepRecord"]


class StepRecord(Protocol):
    """What one control step returns: at least its time, its percept and the planning time."""

    t: float  # control time [s]
    percept: Percept
    plan_ms: float  # the policy and the IK (or retargeting) of this step [ms]


@runtime_checkable
class Task(Protocol):
    """One episode of a closed-loop task on a compiled MuJoCo scene.

    Attributes:
        model, data: the scene (the human, the robot or avatar, task bodies).
        skeleton: the predictor's skeleton (``Percept`` rows follow its predicted joints).
        control_hz: control rate [Hz].
        steps_total: the most control steps an episode can take (its time limit).
        ghost_frames: the forecast frame the videos and viewers draw (what the task acts on).
        sweep_plot_keys: (summary column, label) pairs that a sweep of this task plots.
        event_time: the censored time a sweep summarises (Kaplan–Meier median, restricted mean) from each
            episode's ``<event_time>_s`` ("time_to_handover", "time_to_transfer").
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    skeleton: Skeleton
    control_hz: float
    steps_total: int
    ghost_frames: int
    sweep_plot_keys: tuple[tuple[str, str], ...]
    event_time: str

    @property
    def done(self) -> bool:
        """Whether the episode is over."""

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (the same one again for the same seed)."""

    def step(self) -> StepRecord:
        """One control step: perceive, predict, act, simulate."""

    def metrics(self) -> dict[str, Any]:
        """The episode's metrics (deterministic for a seed)."""

    def step_columns(self, record: StepRecord) -> dict[str, Any]:
        """The task's own steps.csv columns for one step (scalars, rounded)."""

    def status(self, record: StepRecord) -> str:
        """One short line on the task's state at that step, for video captions ("" when nothing to say)."""


def xyz_columns(prefix: str, v: np.ndarray) -> dict[str, float]:
    """``{prefix}_x``, ``_y``, ``_z`` columns of a point, rounded to micrometres."""
    return {f"{prefix}_{a}": round(float(x), 6) for a, x in zip("xyz", v)}
