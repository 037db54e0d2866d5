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


def _check_reset_mask(vector, mode: str) -> None:
    """``options={"reset_mask": m}``: the masked environments start the seed's episode (as a fresh one
    would), the others keep their episode and last observation; other keys are refused by name."""
    vector.reset(seed=[10, 11, 12])
    actions = np.zeros((3, *vector.single_action_space.shape), np.float32)
    for _ in range(3):
        before, *_ = vector.step(actions)
    mask = np.array([True, False, False])
    obs, info = vector.reset(seed=[20, 21, 22], options={"reset_mask": mask})
    fresh, _ = TeleopEnv(**FAST).reset(seed=20)
    for key in obs:
        np.testing.assert_array_equal(obs[key][0], fresh[key], err_msg=key)
        np.testing.assert_array_equal(obs[key][1:], before[key][1:], err_msg=key)
    np.testing.assert_array_equal(info["_outcome"], mask)  # infos of the reset environments only
    obs, *_ = vector.step(actions)
    np.testing.assert_allclose(obs["time"][:, 0] * 250, [1, 4, 4])  # the others' episodes went on
    if mode == "vector_entry_point":  # Gymnasium's own modes check the mask themselves
        with pytest.raises(ValueError, match=r"options\['reset_mask'\] must be a bool array of shape \(3,\)"):
            vector.reset(options={"reset_mask": np.array([1, 0, 0])})
    with pytest.raises(ValueError, match="unknown option 'latency_s'"):
        vector.reset(options={"reset_mask": mask, "latency_s": 0.1})


@pytest.mark.parametrize("mode", ["sync", "vector_entry_point"])
def test_reset_mask_in_the_in_process_vector_modes(mode):
    vector = gym.make_vec(TELEOP, num_envs=3, vectorization_mode=mode, **FAST)
    try:
        _check_reset_mask(vector, mode)
    finally:
        vector.close()


@pytest.mark.parametrize("mode, extra", [("async", {"vector_kwargs": {"context": "spawn"}}),
                                         ("vector_entry_point", {"workers": 2})], ids=["async", "sharded"])
def test_reset_mask_in_the_worker_process_vector_modes(mode, extra):
    """Sharded over two processes (2 + 1 environments), the mask resets part of the first shard and none of
    the second."""
    vector = gym.make_vec(TELEOP, num_envs=3, vectorization_mode=mode, **FAST, **extra)
    try:
        _check_reset_mask(vector, mode)
    finally:
        vector.close()


def test_a_sharded_workers_exception_reaches_the_caller_with_its_traceback():
    vector = gym.make_vec(TELEOP, num_envs=2, workers=2, vectorization_mode="vector_entry_point", **FAST)
    try:
        vector.reset(seed=0)
        wrong = np.zeros((2, 3), np.float32)  # not the avatar's action shape: the workers' envs refuse it
        with pytest.raises(ValueError, match="action must be") as raised:
            vector.step(wrong)
        message = str(raised.value)
        assert "in a ShardedVectorEnv worker" in message and "Traceback (most recent call last)" in message
        assert "in _check_action" in message  # the worker's frames, not the parent's
    finally:
        vector.close()
    with pytest.raises(Exception, match=r"(?s)in a ShardedVectorEnv worker.*Traceback") as raised:
        gym.make_vec(TELEOP, num_envs=2, workers=2, vectorization_mode="vector_entry_point", predictor="no-such")
    assert "no-such" in str(raised.value)


# --- the PPO example ----------------------------------------------------------------------------------------


def _ppo_example():
    import importlib.util

    pytest.importorskip("stable_baselines3", reason="Stable-Baselines3 is not installed (pip install -e '.[rl]')")
    path = Path(__file__).parents[1] / "docs" / "examples" / "train_ppo.py"
    spec = importlib.util.spec_from_file_location("train_ppo", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("warm_start", ["0", "1"])
def test_the_ppo_example_trains_and_writes_its_curve(tmp_path, warm_start):
    """A few seconds of docs/examples/train_ppo.py, from scratch and from one cloned expert episode: PPO
    steps the environment, a row per rollout lands in curve.csv (steps rising), and the agent and the plot
    are written."""
    import csv

    example = _ppo_example()
    with threadpoolctl.threadpool_limits(1), _torch_threads_kept():
        assert example.main(["--minutes", "0.01", "--envs", "1", "--warm-start", warm_start,
                             "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader((tmp_path / "curve.csv").open()))
    steps = [int(r["env_steps"]) for r in rows]
    assert steps and steps == sorted(steps) and steps[0] == 256
    assert (tmp_path / "ppo.zip").stat().st_size > 0 and (tmp_path / "curve.png").is_file()


def test_the_ppo_example_refuses_a_bad_budget_before_any_work(tmp_path, capsys):
    example = _ppo_example()
    with pytest.raises(SystemExit) as stop:
        example.main(["--minutes", "0", "--out", str(tmp_path / "run")])
    assert stop.value.code == 2 and "--minutes must be > 0" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


class _torch_threads_kept:
    """The example sets one torch thread for its process; a test puts the count back."""

    def __enter__(self):
        self.threads = torch.get_num_threads()

    def __exit__(self, *exc):
        torch.set_num_threads(self.threads)
