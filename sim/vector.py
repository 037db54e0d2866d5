"""Batched environments: N environments of one kind stepped together in this process, with one batched
predictor call per control step (the predictor is the costliest stage of a step; batching it across the
environments amortises its per-call overhead).

``gymnasium.make_vec("sim:unimask_sim/Handover-v0", num_envs=N, vectorization_mode="vector_entry_point")``
builds one (``workers=W`` as well: W processes, each stepping its share of the environments with its own
batched call, :class:`ShardedVectorEnv`, so that every core works); ``"sync"`` and ``"async"`` still give Gymnasium's own vector envs (one predictor call per
environment). Each environment is seeded independently, autoreset is Gymnasium's default (``NEXT_STEP``:
the step after an episode ends resets that environment), and every environment's trajectory equals the
same environment run alone with the same seed and actions (the observations' prediction up to the batched
arithmetic's rounding, ~1e-6 m).
"""

from __future__ import annotations

import multiprocessing

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array

from sim.envs import HandoverEnv, TeleopEnv
from sim.tasks.perceiver import perceive_together

__all__ = ["BatchedVectorEnv", "HandoverVectorEnv", "ShardedVectorEnv", "TeleopVectorEnv", "handover_vector",
           "teleop_vector"]


def _seeds(seed: int | list[int | None] | None, num_envs: int) -> list[int | None]:
    """One seed per environment: a list as given, an int s as s, s + 1, …, None for every one."""
    seeds = list(seed) if isinstance(seed, (list, tuple)) else [None if seed is None else seed + i for i in range(num_envs)]
    if len(seeds) != num_envs:
        raise ValueError(f"reset: {len(seeds)} seeds for {num_envs} environments")
    return seeds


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
        seeds = _seeds(seed, self.num_envs)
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


class ShardedVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` environments split over ``workers`` processes, each a :class:`BatchedVectorEnv` of its
    share (one batched predictor call per step in each process), stepped in parallel: the environments
    0 … k-1 in the first process, and so on. Seeds, autoreset and observations as :class:`BatchedVectorEnv`.
    """

    def __init__(self, vector_class: type[BatchedVectorEnv], num_envs: int, workers: int, **kwargs) -> None:
        if not 1 <= workers <= num_envs:
            raise ValueError(f"workers must be in 1 … num_envs ({num_envs}), got {workers}")
        sizes = [num_envs // workers + (w < num_envs % workers) for w in range(workers)]
        self._slices = [slice(sum(sizes[:w]), sum(sizes[:w + 1])) for w in range(workers)]
        context = multiprocessing.get_context("spawn")  # fork after torch or MuJoCo has started is unsafe
        self._pipes, self._processes = [], []
        for size in sizes:
            parent, child = context.Pipe()
            process = context.Process(target=_shard_worker, args=(child, vector_class, size, kwargs), daemon=True)
            process.start()
            child.close()
            self._pipes.append(parent)
            self._processes.append(process)
        spaces = [self._receive(pipe) for pipe in self._pipes]
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space, self.metadata, self.render_mode = spaces[0]
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        seeds = _seeds(seed, self.num_envs)
        for pipe, part in zip(self._pipes, self._slices):
            pipe.send(("reset", {"seed": list(seeds[part]), "options": options}))
        results = [self._receive(pipe) for pipe in self._pipes]
        return self._join([r[0] for r in results]), self._join_infos([r[1] for r in results])

    def step(self, actions):
        actions = np.asarray(actions)
        for pipe, part in zip(self._pipes, self._slices):
            pipe.send(("step", actions[part]))
        results = [self._receive(pipe) for pipe in self._pipes]
        observations, rewards, terminated, truncated, infos = zip(*results)
        return (self._join(observations), np.concatenate(rewards), np.concatenate(terminated),
                np.concatenate(truncated), self._join_infos(infos))

    def _join(self, observations):
        return _join_batches(list(observations))

    def _join_infos(self, parts: list[dict]) -> dict:
        infos: dict = {}
        for part, offset in zip(parts, (s.start for s in self._slices)):
            for i, info in enumerate(_split_infos(part)):
                infos = self._add_info(infos, info, offset + i)
        return infos

    @staticmethod
    def _receive(pipe):
        try:
            status, value = pipe.recv()
        except EOFError:
            raise RuntimeError("a ShardedVectorEnv worker exited before answering (see its traceback above)") from None
        if status == "error":
            raise RuntimeError(f"a ShardedVectorEnv worker failed: {value}")
        return value

    def close_extras(self, **kwargs) -> None:
        for pipe in self._pipes:
            try:
                pipe.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for process in self._processes:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()


def _join_batches(parts: list):
    """The shards' batched observations (arrays, or dicts of them) as one batch, in shard order."""
    if isinstance(parts[0], dict):
        return {key: _join_batches([part[key] for part in parts]) for key in parts[0]}
    return np.concatenate(parts)


def _split_infos(infos: dict) -> list[dict]:
    """A vector env's infos (arrays with ``_key`` masks) as one dict per environment."""
    sizes = [len(v) for k, v in infos.items() if not k.startswith("_") and not isinstance(v, dict)]
    if not sizes:
        return []
    out: list[dict] = [{} for _ in range(sizes[0])]
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get(f"_{key}", np.ones(sizes[0], bool))
        parts = _split_infos(value) if isinstance(value, dict) else list(value)
        for i, item in enumerate(parts):
            if mask[i]:
                out[i][key] = item
    return out


def _shard_worker(pipe, vector_class: type[BatchedVectorEnv], size: int, kwargs: dict) -> None:
    try:
        vector = vector_class(size, **kwargs)
        pipe.send(("ok", (vector.single_observation_space, vector.single_action_space, vector.metadata,
                          vector.render_mode)))
    except Exception as err:  # the parent raises it with this text
        pipe.send(("error", f"{type(err).__name__}: {err}"))
        return
    while True:
        command, payload = pipe.recv()
        if command == "close":
            vector.close()
            return
        try:
            result = vector.reset(**payload) if command == "reset" else vector.step(payload)
            pipe.send(("ok", result))
        except Exception as err:
            pipe.send(("error", f"{type(err).__name__}: {err}"))


def _vector(vector_class: type[BatchedVectorEnv], num_envs: int, workers: int, kwargs: dict) -> gym.vector.VectorEnv:
    """Batched in this process (one worker), or sharded over ``workers`` processes."""
    return vector_class(num_envs, **kwargs) if workers == 1 else ShardedVectorEnv(vector_class, num_envs, workers, **kwargs)


def handover_vector(num_envs: int, workers: int = 1, **kwargs) -> gym.vector.VectorEnv:
    """The Handover-v0 vector entry point: batched in this process, or sharded over ``workers`` processes."""
    return _vector(HandoverVectorEnv, num_envs, workers, kwargs)


def teleop_vector(num_envs: int, workers: int = 1, **kwargs) -> gym.vector.VectorEnv:
    """The Teleop-v0 vector entry point (see :func:`handover_vector`)."""
    return _vector(TeleopVectorEnv, num_envs, workers, kwargs)
