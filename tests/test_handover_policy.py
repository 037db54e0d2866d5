"""Your own robot policy in the handover: the protocol, the documented example, the errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_dynamic_handover import _receiver_task, giver_take  # noqa: F401 - giver_take is a fixture

from sim.scenario import parse_scenario
from sim.tasks.handover import HandoverConfig, HandoverTask
from sim.tasks.handover_policy import HandoverPolicy, TaskView, load_policy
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


def test_a_policy_sees_the_task_through_a_read_only_view_that_names_what_it_may_read():
    clip = reach_handover(seed=0)
    task = HandoverTask(clip, clip.skeleton, PerceptionConfig(line_of_sight=False), "oracle",
                        HandoverConfig(timeout_s=3.0))
    view = task.policy.task
    assert isinstance(view, TaskView) and view.config is task.config and view.dt == task.dt
    assert np.array_equal(view.ready_position, task.ready_position)  # read through at each use
    with pytest.raises(AttributeError, match=r"no '_object_true'; it reads config, control_hz, .*meeting_point"):
        _ = view._object_true  # the truth: where the object really is
    with pytest.raises(AttributeError, match="no 'replay'"):
        _ = view.replay
    with pytest.raises(AttributeError, match="read-only"):
        view.hold_pose = None


def test_the_robot_to_human_view_adds_the_receivers_side(giver_take):  # noqa: F811
    from sim.tasks.handover_to_human import GivingView

    task = _receiver_task(giver_take)
    view = task.policy.task
    assert isinstance(view, GivingView) and view.taken is False and callable(view.meeting_frame)
    with pytest.raises(AttributeError, match="no '_hand_point'"):
        _ = view._hand_point  # the receiving hand's true point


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
    with pytest.raises(ValueError, match=r"handover.policy '.*:JunkPolicy' at step 1 \(t = 0.000 s\): target must be 3 finite"):
        task.step()


# -- closing only on an object at rest (handover.close_rest_s) --

def test_rest_velocity_passes_a_still_object_seen_with_5_mm_noise_and_fails_one_moving_at_0_2_mps():
    from sim.tasks.handover_policy import rest_velocity

    dt, frames, rest_speed = 0.04, 9, 0.1  # close_rest_s 0.32 at 25 Hz: 9 estimates, rest_speed_mps 0.1
    rng = np.random.default_rng(0)
    line = np.outer(np.arange(frames) * dt, [0.2, 0.0, 0.0])  # 0.2 m/s towards the robot
    still, moving, diffs = [], [], []
    for _ in range(500):
        noise = rng.normal(0.0, 0.005, (frames, 3))
        still.append(np.linalg.norm(rest_velocity(noise, dt)))
        moving.append(np.linalg.norm(rest_velocity(line + noise, dt)))
        diffs.append(np.linalg.norm(noise[-1] - noise[-2]) / dt)  # a frame difference, for comparison
    np.testing.assert_allclose(rest_velocity(line, dt), [0.2, 0.0, 0.0], atol=1e-12)  # exact on a line
    assert np.mean(np.array(still) < rest_speed) > 0.99 and np.mean(np.array(moving) > rest_speed) > 0.99
    assert np.mean(np.array(diffs) < rest_speed) < 0.1  # the frame difference would call the still object moving


def _offered_percept(task):
    """The first percept of the synthetic reach with the hand offered (the task stepped on in time only)."""
    while True:
        percept = task.perceive()
        if task.offered(percept.now) and task.meeting_point(percept) is not None:
            return percept
        task.step_index += 1


def _offered_task(**config):
    """The synthetic reach's task with ``config``, its first percept with the hand offered, and its policy."""
    clip = reach_handover(seed=0)
    task = HandoverTask(clip, clip.skeleton, PerceptionConfig(line_of_sight=False), "oracle",
                        HandoverConfig(**config))
    return task, _offered_percept(task), task.policy


def _shifted(percept, offset):
    return percept._replace(now=percept.now + offset, future=percept.future + offset)


@pytest.mark.parametrize("rest_s", [0.0, 0.32])
def test_the_gripper_closes_on_a_still_object_and_with_close_rest_s_not_on_a_moving_one(rest_s):
    task, percept, policy = _offered_task(close_rest_s=rest_s)
    rng = np.random.default_rng(1)

    def run(velocity, steps):
        policy.reset()
        policy.phase = "approach"
        commands = []
        for k in range(steps):
            seen = _shifted(percept, np.asarray(velocity) * k * task.dt + rng.normal(0.0, 0.005, 3))
            ee = task.grasp_point(task.object_point(seen.now, task.predicted_hand))  # on the grasp point
            commands.append(policy(seen, ee)[2])
        return commands

    moving = run([-0.2, 0.0, 0.0], 15)  # the hand still moving towards the robot at 0.2 m/s
    still = run([0.0, 0.0, 0.0], 15)
    if rest_s == 0.0:  # without the rule the gripper closes at once, moving or not
        assert moving[0] == "closed" and still[0] == "closed"
    else:
        assert "closed" not in moving
        assert still.index("closed") == round(rest_s / task.dt)  # after the window's estimates, no sooner


@pytest.mark.parametrize("replan_m", [0.0, 0.05])
def test_the_reach_target_is_kept_within_the_replanning_distance(replan_m):
    task, percept, policy = _offered_task(replan_m=replan_m)
    policy.reset()
    ee = np.zeros(3)  # far from the pre-grasp point: the policy stays in "reach"
    first = policy(percept, ee)[0].copy()
    jittered = policy(_shifted(percept, np.array([0.0, 0.03, 0.0])), ee)[0]  # the estimate 3 cm aside
    assert policy.phase == "reach"
    # The pre-grasp point is the meeting point backed off along the approach, whose direction follows the
    # object's estimate now: kept, the target turns with it by a few mm; replanned, it follows the 3 cm.
    if replan_m:  # under 5 cm: kept
        assert np.linalg.norm(jittered - first) < 0.005
        moved = policy(_shifted(percept, np.array([0.0, 0.06, 0.0])), ee)[0]  # 6 cm: replanned
        assert np.linalg.norm(moved - first - [0.0, 0.06, 0.0]) < 0.01
    else:
        assert np.linalg.norm(jittered - first - [0.0, 0.03, 0.0]) < 0.005


def _hidden_hand(task, percept, drift):
    """``percept`` with the offering hand's joints hidden and its reconstruction drifted by ``drift``."""
    rows = list(task._joints.values())
    visible, observed = percept.visible.copy(), percept.observed.copy()
    visible[rows], observed[rows] = False, np.nan
    return _shifted(percept, drift)._replace(visible=visible, observed=observed)


@pytest.mark.parametrize("hidden_hand", ["predicted", "last_seen"])
def test_a_hidden_hand_is_held_where_last_seen_or_taken_as_reconstructed(hidden_hand):
    task, percept, policy = _offered_task(hidden_hand=hidden_hand)
    policy.reset()
    policy.phase = "approach"
    seen = task.grasp_point(task.object_point(percept.now, task.predicted_hand))
    away, _ = task.approach_rotation(task.object_point(percept.now, task.predicted_hand))
    ee = seen + away * 0.05  # 5 cm back along the approach: not yet closing, still approaching
    np.testing.assert_allclose(policy(percept, ee)[0], seen, atol=1e-9)  # seen: where it is
    drift = np.array([0.0, 0.04, 0.0])
    target = policy(_hidden_hand(task, percept, drift), ee)[0]  # hidden, the reconstruction 4 cm aside
    np.testing.assert_allclose(target, seen if hidden_hand == "last_seen" else seen + drift, atol=1e-9)


def test_the_meeting_point_settles_on_the_present_once_the_hand_rests():
    task, percept, policy = _offered_task(settle_s=0.2)
    policy.reset()
    # The forecast says the hand will come to rest 10 cm further on, while the present estimate stays still.
    ahead = percept._replace(future=percept.future + np.array([0.0, 0.10, 0.0]))
    present = task.grasp_point(task.object_point(percept.now, task.predicted_hand))
    away, _ = task.approach_rotation(task.object_point(percept.now, task.predicted_hand))
    ee = np.zeros(3)
    targets = [policy(ahead, ee)[0] for _ in range(round(0.2 * task.control_hz) + 1)]
    assert policy.phase == "reach"
    assert np.linalg.norm(targets[0] - (present + away * task.config.pregrasp_m)) > 0.05  # the forecast's
    np.testing.assert_allclose(targets[-1], present + away * task.config.pregrasp_m, atol=1e-9)  # settled
