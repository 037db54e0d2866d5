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

``reset(options={"reset_mask": mask})`` resets only the environments where the bool array ``mask`` is True,
the others keeping their episode and last observation, as Gymnasium's own vector envs do; other options
go to each environment's ``reset``, which takes none. A worker's exception reaches the caller as the same
type where it can be rebuilt (else a RuntimeError), its message ending with the worker's traceback.
"""

from __future__ import annotations

import multiprocessing
import pickle
import traceback

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array, iterate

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


def _split_reset_mask(options, num_envs: int) -> tuple[np.ndarray | None, dict | None]:
    """(``options["reset_mask"]`` checked, the other options); (None, options) without a mask."""
    if not isinstance(options, dict) or "reset_mask" not in options:
        return None, options
    mask = np.asarray(options["reset_mask"])
    if mask.dtype != np.bool_ or mask.shape != (num_envs,) or not mask.any():
        raise ValueError(f"reset: options['reset_mask'] must be a bool array of shape ({num_envs},) with at least one "
                         f"True, got {options['reset_mask']!r}")
    return mask, {key: value for key, value in options.items() if key != "reset_mask"}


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
        # Each environment's last observation (zeros before its first reset), for a masked reset.
        self._observations = list(iterate(self.observation_space, create_empty_array(self.single_observation_space, num_envs)))

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset every environment, or those ``options["reset_mask"]`` selects (the module docstring)."""
        mask, options = _split_reset_mask(options, self.num_envs)
        self.env_class.check_reset_options(options)  # before any environment is reset
        mask = np.ones(self.num_envs, bool) if mask is None else mask
        seeds = _seeds(seed, self.num_envs)
        infos: dict = {}
        for i in np.flatnonzero(mask):
            self._observations[i], info = self.envs[i].reset(seed=seeds[i], options=options)
            infos = self._add_info(infos, info, i)
        self._ended[mask] = False
        self._elapsed[mask] = 0
        return self._stack(self._observations), infos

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
        self._observations = observations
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
    0 … k-1 in the first process, and so on. Seeds, autoreset, ``reset_mask`` and observations as
    :class:`BatchedVectorEnv`. Each worker runs torch and BLAS on ``threads`` threads (default 1: one
    process per core, as the sweep's workers; these processes are the vector env's own).
    """

    def __init__(self, vector_class: type[BatchedVectorEnv], num_envs: int, workers: int, **kwargs) -> None:
        if not 1 <= workers <= num_envs:
            raise ValueError(f"workers must be in 1 … num_envs ({num_envs}), got {workers}")
        kwargs = {"threads": 1, **kwargs}
        self._env_class = vector_class.env_class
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
        try:
            spaces = [self._receive(pipe) for pipe in self._pipes]
        except BaseException:
            self.close_extras()  # the workers that did start are not left waiting
            raise
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space, self.metadata, self.render_mode = spaces[0]
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._observations = [create_empty_array(self.single_observation_space, part.stop - part.start)
                              for part in self._slices]  # each shard's last, for a masked reset

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset every environment, or those ``options["reset_mask"]`` selects (the module docstring)."""
        mask, options = _split_reset_mask(options, self.num_envs)
        self._env_class.check_reset_options(options)  # here, before any worker resets
        seeds = _seeds(seed, self.num_envs)
        infos: list[dict] = [{} for _ in self._pipes]
        resetting = [w for w, part in enumerate(self._slices) if mask is None or mask[part].any()]
        for w in resetting:
            part = self._slices[w]
            shard_options = options if mask is None else {**(options or {}), "reset_mask": mask[part]}
            self._pipes[w].send(("reset", {"seed": list(seeds[part]), "options": shard_options}))
        for w in resetting:
            self._observations[w], infos[w] = self._receive(self._pipes[w])
        return self._join(self._observations), self._join_infos(infos)

    def step(self, actions):
        actions = np.asarray(actions)
        for pipe, part in zip(self._pipes, self._slices):
            pipe.send(("step", actions[part]))
        results = [self._receive(pipe) for pipe in self._pipes]
        observations, rewards, terminated, truncated, infos = zip(*results)
        self._observations = list(observations)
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
            raise _raised_here(*value) from None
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


def _worker_error(err: Exception) -> tuple[Exception, str]:
    """What a worker sends its parent of an exception: the exception (a RuntimeError with its text if it does
    not pickle) and its traceback's text."""
    try:
        pickle.dumps(err)
    except Exception:  # noqa: BLE001 - whatever stops it pickling, its text still travels
        err = RuntimeError(f"{type(err).__name__}: {err}")
    return err, traceback.format_exc()


def _raised_here(err: Exception, worker_traceback: str) -> Exception:
    """A worker's exception to raise in the caller: its own type where a message rebuilds it, else a
    RuntimeError; the message ends with the worker's traceback."""
    message = f"{err} (in a ShardedVectorEnv worker; its traceback follows)\n{worker_traceback}"
    try:
        return type(err)(message)
    except Exception:  # noqa: BLE001 - an exception type that takes other arguments
        return RuntimeError(f"{type(err).__name__}: {message}")


def _shard_worker(pipe, vector_class: type[BatchedVectorEnv], size: int, kwargs: dict) -> None:
    try:
        vector = vector_class(size, **kwargs)
        pipe.send(("ok", (vector.single_observation_space, vector.single_action_space, vector.metadata,
                          vector.render_mode)))
    except Exception as err:  # the parent raises it with the worker's traceback
        pipe.send(("error", _worker_error(err)))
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
            pipe.send(("error", _worker_error(err)))


def _vector(vector_class: type[BatchedVectorEnv], num_envs: int, workers: int, kwargs: dict) -> gym.vector.VectorEnv:
    """Batched in this process (one worker), or sharded over ``workers`` processes."""
    return vector_class(num_envs, **kwargs) if workers == 1 else ShardedVectorEnv(vector_class, num_envs, workers, **kwargs)


def handover_vector(num_envs: int, workers: int = 1, **kwargs) -> gym.vector.VectorEnv:
    """The Handover-v0 vector entry point: batched in this process, or sharded over ``workers`` processes."""
    return _vector(HandoverVectorEnv, num_envs, workers, kwargs)


def teleop_vector(num_envs: int, workers: int = 1, **kwargs) -> gym.vector.VectorEnv:
    """The Teleop-v0 vector entry point (see :func:`handover_vector`)."""
    return _vector(TeleopVectorEnv, num_envs, workers, kwargs)
