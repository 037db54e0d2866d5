"""Your own robot policy in the handover: the protocol, the documented example, the errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.scenario import parse_scenario
from sim.tasks.handover import HandoverConfig, HandoverTask
from sim.tasks.handover_policy import HandoverPolicy, load_policy
from sim.tasks.perception import PerceptionConfig
from unimask.config import ConfigError
from unimask.data.synthetic import reach_handover

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "docs" / "examples"
BASE = {"scenario": {"name": "t", "task": "handover"}, "perception": {"line_of_sight": False}}


class JunkPolicy:
    """Returns a target with a NaN in it."""

    def __init__(self, task) -> None:
        self.phase = "junk"

    def reset(self) -> None:
        pass

    def __call__(self, percept, ee):
        return np.array([0.0, np.nan, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]), "open"


class NoReset:
    def __init__(self, task) -> None:
        pass

    def __call__(self, percept, ee):
        return None


def test_the_built_in_policy_is_the_default_and_the_task_reads_its_phase():
    clip = reach_handover(seed=0)
    task = HandoverTask(clip, clip.skeleton, PerceptionConfig(line_of_sight=False), "oracle",
                        HandoverConfig(timeout_s=3.0))
    assert type(task.policy) is HandoverPolicy and task.phase == "wait"
    phases = {task.step().phase for _ in range(60)}
    assert "reach" in phases and task.phase == task.policy.phase
    assert task.metrics()["policy"] == "built-in"
    task.reset(0)  # a new episode resets the policy too
    assert task.phase == "wait"


def test_the_documented_example_policy_runs_from_the_command_line(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(EXAMPLES), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "sim.cli", "run", str(ROOT / "scenarios" / "handover.toml"),
                           "--seed", "1", "--set", 'handover.policy="custom_policy:Policy"', "--set",
                           "predictor.name=oracle", "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, env=env, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["policy"] == "custom_policy:Policy" and metrics["outcome"] == "success"
    phases = {line.split(",")[7] for line in (tmp_path / "run" / "steps.csv").read_text().splitlines()[1:]}
    assert {"wait", "reach", "close", "carry"} <= phases  # the example's own phases are recorded


@pytest.mark.parametrize("spec, message", [
    ("custom_policy", r'expected "package.module:Class"'),
    ("no_such_module:Policy", "cannot import module 'no_such_module'"),
    ("sim.tasks.handover_policy:Nothing", "module 'sim.tasks.handover_policy' has no 'Nothing'"),
    ("sim.tasks.handover_policy:GRIPPER_COMMANDS", r"GRIPPER_COMMANDS is not a class \(it is a tuple\)"),
    (f"{__name__}:NoReset", "class NoReset has no reset method"),
])
def test_a_bad_policy_fails_when_the_scenario_loads_naming_it(spec, message):
    with pytest.raises(ConfigError, match=rf"bad.toml: invalid \[handover\]: handover.policy .*{message}"):
        parse_scenario({**BASE, "handover": {"policy": spec}}, "bad.toml")


def test_a_policy_returning_nonsense_is_named_with_what_was_expected():
    assert load_policy(f"{__name__}:JunkPolicy") is JunkPolicy
    clip = reach_handover(seed=0)
    task = HandoverTask(clip, clip.skeleton, PerceptionConfig(line_of_sight=False), "oracle",
                        HandoverConfig(policy=f"{__name__}:JunkPolicy"))
    with pytest.raises(ValueError, match="policy JunkPolicy: target must be 3 finite numbers"):
        task.step()
