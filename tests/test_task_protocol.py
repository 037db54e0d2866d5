"""Both tasks implement the one Task protocol the runner, envs, reports and viewers use."""

from pathlib import Path

import pytest

from sim.scenario import build_task, load_scenario
from sim.tasks.protocol import Task

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.mark.parametrize("name, steps_total, columns", [
    ("handover.toml", 325, {"phase", "ee_x", "gripper_m", "separation_m"}),  # the 13 s timeout at 25 Hz
    ("teleop_latency.toml", 200, {"tracking_error_m", "error_right_arm_m", "avatar_pelvis_x"}),  # 8 s
])
def test_each_task_implements_the_protocol(name, steps_total, columns):
    scenario, _ = load_scenario(SCENARIOS / name)
    task = build_task(scenario, 0)
    assert isinstance(task, Task) and task.steps_total == steps_total
    record = task.step()
    assert columns <= set(task.step_columns(record)) and isinstance(task.status(record), str)
    assert task.sweep_plot_keys and all(isinstance(k, str) and isinstance(label, str)
                                        for k, label in task.sweep_plot_keys)
    assert not task.done
