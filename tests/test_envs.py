"""Gymnasium environments: check_env passes, the same seed gives the same trajectory."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim.envs  # noqa: F401  (registers the environments)


@pytest.mark.parametrize("env_id", ["unimask_sim/Handover-v0", "unimask_sim/Teleop-v0"])
def test_check_env_and_seeded_determinism(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(6)]

    def rollout():
        obs, _ = env.reset(seed=11)
        out = [obs["keypoints"]]
        for a in actions:
            obs, reward, terminated, truncated, info = env.step(a)
            out.append(obs["keypoints"])
            assert "reward_terms" in info and np.isclose(reward, sum(info["reward_terms"].values()))
            if terminated:
                break
        return out

    first, second = rollout(), rollout()
    assert all(np.array_equal(a, b) for a, b in zip(first, second))
    obs, _ = env.reset(seed=12)
    assert not np.array_equal(obs["keypoints"], first[0]) or env_id.endswith("Teleop-v0")
    with pytest.raises(ValueError, match="action must be"):
        env.unwrapped.step(np.zeros(3))
    env.close()
