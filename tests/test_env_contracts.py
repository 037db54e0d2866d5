"""Gymnasium's contracts the environments keep (issue 34, item 3): no step after the episode's end, before
reset, or after close, so an agent is never paid twice for one outcome."""

from __future__ import annotations

import numpy as np
import pytest

from sim.envs import HandoverEnv, TeleopEnv

FAST = {"predictor": "zero-velocity"}


@pytest.mark.parametrize("make", [lambda: HandoverEnv(**FAST), lambda: TeleopEnv(**FAST)], ids=["handover", "teleop"])
def test_no_step_before_reset_after_the_end_or_after_close(make):
    env = make()
    action = np.zeros(env.action_space.shape, np.float32)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(action)
    env.reset(seed=0)
    env.step(action)  # a running episode steps
    if isinstance(env, HandoverEnv):
        env.unwrapped.task.outcome = "success"  # the episode ends here, as a handover would
        *_, terminated, truncated, _ = env.step(action)
        assert terminated and not truncated
    else:
        env.unwrapped.task.step_index = env.unwrapped.task.steps_total  # the clip's end
        *_, terminated, truncated, _ = env.step(action)
        assert truncated and not terminated
    with pytest.raises(RuntimeError, match="episode ended"):
        env.step(action)
    env.reset(seed=1)
    env.step(action)  # a new episode steps again
    env.close()
    with pytest.raises(RuntimeError, match="after close"):
        env.step(action)
