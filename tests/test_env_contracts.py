"""Gymnasium's contracts the environments keep (issue 34, item 3): no step after the episode's end, before
reset, or after close, so an agent is never paid twice for one outcome; reset options refused by name; one
info contract; ``reset_mask`` in every vector mode; ``render_fps`` at the control rate; a worker's errors
with their traceback; the process's threads left alone unless asked (item 5)."""

from __future__ import annotations

import logging
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import threadpoolctl
import torch

import sim.envs
from sim.envs import HandoverEnv, TeleopEnv

FAST = {"predictor": "zero-velocity"}
HANDOVER, TELEOP = "sim:unimask_sim/Handover-v0", "sim:unimask_sim/Teleop-v0"
SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "handover.toml"
BOTH = pytest.mark.parametrize("make", [lambda **kw: HandoverEnv(**FAST, **kw), lambda **kw: TeleopEnv(**FAST, **kw)],
                               ids=["handover", "teleop"])


@BOTH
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


@BOTH
def test_reset_options_are_documented_and_unknown_ones_refused_by_name(make):
    env = make()
    assert "options" in type(env).reset.__doc__ and "refused by name" in type(env).reset.__doc__
    env.reset(seed=0, options=None)
    env.reset(seed=0, options={})
    name = type(env).__name__
    with pytest.raises(ValueError, match=rf"^{name}.reset: unknown option 'burst_p'; it takes none"):
        env.reset(seed=0, options={"burst_p": 0.9})
    with pytest.raises(ValueError, match=rf"^{name}.reset: options must be a dict or None, got str"):
        env.reset(seed=0, options="burst_p=0.9")
    with pytest.raises(ValueError, match="unknown option 'a', 'b'"):
        gym.make(HANDOVER if name == "HandoverEnv" else TELEOP, **FAST).reset(options={"a": 1, "b": 2})


@BOTH
def test_one_info_contract_at_reset_and_every_step(make):
    """Reset's info has exactly the keys of every step's, the end's included; ``outcome`` None until the end;
    the ``reward_*`` terms sum to the reward (0 at reset)."""
    env = make()
    _, reset_info = env.reset(seed=2)
    assert reset_info["outcome"] is None
    assert all(reset_info[k] == 0.0 for k in reset_info if k.startswith("reward_"))
    rng = np.random.default_rng(0)
    for step in range(6):
        if step == 5:  # the last step: the episode ends on it
            if isinstance(env, HandoverEnv):
                env.task.outcome = "drop"
            else:
                env.task.step_index = env.task.steps_total
        _, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        assert info.keys() == reset_info.keys(), step
        assert reward == pytest.approx(sum(v for k, v in info.items() if k.startswith("reward_")), abs=1e-12)
        assert (info["outcome"] is None) == (step < 5)
    assert info["outcome"] == ("drop" if isinstance(env, HandoverEnv) else "timeout")
    assert terminated != truncated


def test_render_fps_is_the_control_rate(tmp_path):
    assert HandoverEnv(**FAST).metadata["render_fps"] == TeleopEnv(**FAST).metadata["render_fps"] == 25.0
    env = HandoverEnv(scenario=str(SCENARIO))
    assert env.metadata["render_fps"] == env.task.control_hz == 25.0
    faster = SCENARIO.read_text().replace("seed = 0\n", "seed = 0\ncontrol_hz = 50.0\n", 1)
    assert "control_hz = 50.0" in faster
    (tmp_path / "fast.toml").write_text(faster.replace('name = "h36m-world"', 'name = "zero-velocity"', 1))
    env = HandoverEnv(scenario=str(tmp_path / "fast.toml"))
    assert env.metadata["render_fps"] == env.task.control_hz == 50.0
    assert HandoverEnv.metadata["render_fps"] == 25  # the class's stays as it was: the instance's follows


def _blas_threads() -> list[tuple[str, int]]:
    return [(lib["filepath"], lib["num_threads"]) for lib in threadpoolctl.threadpool_info()
            if lib["user_api"] == "blas"]


def test_an_env_leaves_the_process_threads_alone_unless_asked(caplog):
    """Building a scene limits the process to one torch and one BLAS thread (for the runner's control
    loop); an environment puts them back, and sets them only when ``threads`` asks, saying so once."""
    from sim.tasks import scene

    torch_before, blas_before = torch.get_num_threads(), threadpoolctl.threadpool_info()
    try:
        torch.set_num_threads(2)
        threadpoolctl.threadpool_limits(2, user_api="blas")
        blas = _blas_threads()
        assert blas and all(n == 2 for _, n in blas)
        scene.limit_threads.cache_clear()  # so that the scene built below limits the threads once more
        handover = HandoverEnv(**FAST)
        handover.reset(seed=4)
        assert len(handover._scenes) == 2  # seed 4's object needed a scene of its own: built inside reset
        TeleopEnv(**FAST)
        assert scene.limit_threads.cache_info().currsize == 1  # it ran, and was undone
        assert torch.get_num_threads() == 2 and _blas_threads() == blas
        sim.envs._say_threads_set.cache_clear()
        with caplog.at_level(logging.INFO, logger="sim.envs"):
            TeleopEnv(threads=1, **FAST)
            TeleopEnv(threads=1, **FAST)
        assert torch.get_num_threads() == 1 and all(n == 1 for _, n in _blas_threads())
        assert caplog.text.count("runs torch and BLAS on 1 thread(s)") == 1
        for bad in (0, 1.5, True, "2"):
            with pytest.raises(ValueError, match=r"^threads must be None \(leave the process's threads\) or an integer"):
                HandoverEnv(threads=bad, **FAST)
    finally:
        torch.set_num_threads(torch_before)
        threadpoolctl.threadpool_limits(blas_before)
