"""Batched environments: N environments of one kind stepped together in this process, with one batched
predictor call per control step (the predictor is the costliest stage of a step; batching it across the
environments amortises its per-call overhead).

``gymnasium.make_vec("sim:unimask_sim/Handover-v0", num_envs=N, vectorization_mode="vector_entry_point")``
builds one; ``"sync"`` and ``"async"`` still give Gymnasium's own vector envs (one predictor call per
environment). Each environment is seeded independently, autoreset is Gymnasium's default (``NEXT_STEP``:
the step after an episode ends resets that environment), and every environment's trajectory equals the
same environment run alone with the same seed and actions (the observations' prediction up to the batched
arithmetic's rounding, ~1e-6 m).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array

from sim.envs import HandoverEnv, TeleopEnv
from sim.tasks.perceiver import perceive_together

__all__ = ["BatchedVectorEnv", "HandoverVectorEnv", "TeleopVectorEnv"]


class BatchedVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies of ``env_class(**kwargs)``, stepped together (see the module docstring)."""

    env_class: type = HandoverEnv

    def __init__(self, num_envs: int, max_episode_steps: int | None = None, **kwargs) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.max_episode_steps = max_episode_steps  # as Gymnasium's TimeLimit: truncate after this many steps
        self._elapsed = np.zeros(num_envs, int)
        self.envs = [self.env_class(**kwargs) for _ in range(num_envs)]
        self.num_envs = num_envs
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.metadata = {**self.envs[0].metadata, "autoreset_mode": AutoresetMode.NEXT_STEP}
        self.render_mode = self.envs[0].render_mode
        self._ended = np.zeros(num_envs, bool)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        seeds = seed if isinstance(seed, (list, tuple)) else \
            [None if seed is None else seed + i for i in range(self.num_envs)]
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset: {len(seeds)} seeds for {self.num_envs} environments")
        observations, infos = [], {}
        for i, (env, s) in enumerate(zip(self.envs, seeds)):
            obs, info = env.reset(seed=s, options=options)
            observations.append(obs)
            infos = self._add_info(infos, info, i)
        self._ended[:] = False
        self._elapsed[:] = 0
        return self._stack(observations), infos

    def step(self, actions):
        actions = np.asarray(actions)
        results: list = [None] * self.num_envs
        stepping = []
        for i, env in enumerate(self.envs):
            if self._ended[i]:  # NEXT_STEP autoreset: this step only resets it
                obs, info = env.reset()
                results[i] = (obs, 0.0, False, False, info)
                self._elapsed[i] = 0
            else:
                env.act(actions[i])
                stepping.append(i)
        live = [i for i in stepping if not self.envs[i].task.done]
        for i, percept in zip(live, perceive_together([self.envs[i].task for i in live])):
            results[i] = self.envs[i].observe(percept)
        for i in stepping:
            if results[i] is None:  # the task ended in this step: nothing more to perceive
                results[i] = self.envs[i].observe(None)
        self._elapsed[stepping] += 1
        observations, rewards, terminated, truncated, infos = [], [], [], [], {}
        for i, (obs, reward, term, trunc, info) in enumerate(results):
            if self.max_episode_steps is not None and self._elapsed[i] >= self.max_episode_steps:
                trunc = trunc or not term
            observations.append(obs)
            rewards.append(reward)
            terminated.append(term)
            truncated.append(trunc)
            infos = self._add_info(infos, info, i)
        self._ended = np.array(terminated) | np.array(truncated)
        return (self._stack(observations), np.array(rewards, dtype=np.float64), np.array(terminated),
                np.array(truncated), infos)

    def _stack(self, observations):
        out = create_empty_array(self.single_observation_space, self.num_envs)
        return concatenate(self.single_observation_space, observations, out)

    def render(self):
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs) -> None:
        for env in self.envs:
            env.close()


class HandoverVectorEnv(BatchedVectorEnv):
    env_class = HandoverEnv


class TeleopVectorEnv(BatchedVectorEnv):
    env_class = TeleopEnv
