"""``unimask-sim bench``: median cost per control step of each stage of the real tasks (the handover or
teleop episode users run, through :class:`~sim.tasks.handover.HandoverTask` /
:class:`~sim.tasks.teleop.TeleopTask`), the real-time factor and the machine's load beside them;
``unimask-sim bench --ik``: the handover's arm IK (iterations per second, how often the collision limit
is engaged)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import threadpoolctl
import torch

from sim.scenario import PredictorConfig, build_task, load_scenario

__all__ = ["STAGES", "TASK_SCENARIOS", "bench_ik", "bench_task", "bench_vector"]

_SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
_HANDOVER = _SCENARIOS / "handover.toml"
# What ``--task`` times: the README's main job, and teleoperation of the built-in walk across the link.
TASK_SCENARIOS = {"handover": (_HANDOVER, {}),
                  "teleop": (_SCENARIOS / "teleop_latency.toml", {"motion.name": "walk"})}
STAGES = ("replay", "occlusion", "predictor", "plan", "physics")


def bench_task(task: str = "handover", predictor: str = "h36m-world", steps: int = 250, warmup: int = 15,
               runtime: str | tuple[str, ...] = "torch", spread: bool = False) -> dict:
    """Time ``steps`` control steps of the task's scenario (episodes of seeds 0, 1, … back to back) and
    report per-stage medians [ms]: ``replay`` (posing the human, forward kinematics), ``occlusion`` (the
    perception models, ray casts included), ``predictor``, ``plan`` (policy and IK, or the avatar's
    retargeting), ``physics`` (the control period's MuJoCo steps and the task's rules), and ``total``, the
    median of whole steps (not the sum of the medians). ``runtime``: what runs a checkpoint's network; with
    several, each plays the same episodes and their steps alternate, so that the machine's drifting speed
    reaches them alike (``"runtimes"`` in the result: each one's medians). ``spread``: the checkpoint's plain
    forecast against the same with its calibrated spread (``predictor.params = {spread = true}``), their
    steps alternating likewise (``"spread"`` in the result: both one's medians and the ratios).

    Raises:
        ValueError: ``spread`` with a predictor that gives no calibrated spread, or with several runtimes.
    """
    runtimes = (runtime,) if isinstance(runtime, str) else tuple(runtime)
    path, overrides = TASK_SCENARIOS[task]
    variants = _predictor_variants(predictor, runtimes, spread)
    players = {label: _Episodes(load_scenario(path, {**overrides, **sets})[0]) for label, sets in variants.items()}
    state = machine()  # before the run, so that the run itself is not counted as load
    for k in range(warmup + steps):
        for player in players.values():
            player.step(record=k >= warmup)
    first = next(iter(players.values()))
    step_ms = first.medians()
    result = {"task": task, "scenario": path.name, "predictor": predictor, "runtime": runtimes[0],
              "control_hz": first.task.control_hz, "physics_substeps": first.task.substeps, "steps": steps,
              "episodes": first.seed, "step_ms": step_ms,
              "realtime_factor": round(1000.0 / first.task.control_hz / step_ms["total"], 2),
              "machine": {**state, "torch_threads": torch.get_num_threads()}}  # threads as the tasks set them
    if spread:
        result["spread"] = _spread_against_plain(players["plain"].medians(), players["spread"].medians())
    elif len(players) > 1:
        result["runtimes"] = {r: player.medians() for r, player in players.items()}
    return result


def _predictor_variants(predictor: str, runtimes: tuple[str, ...], spread: bool) -> dict[str, dict]:
    """The ``[predictor]`` settings of each player that :func:`bench_task` interleaves, by label: one per
    runtime, or with ``spread`` the plain forecast ("plain") and the one with its spread ("spread")."""
    plain = {"predictor.name": predictor, "predictor.runtime": runtimes[0]}
    if not spread:
        return {r: {**plain, "predictor.runtime": r} for r in runtimes}
    if runtimes != ("torch",):
        raise ValueError(f"--spread times a checkpoint on torch, its spread's only runtime; got --runtime "
                         f"{' '.join(runtimes)}")
    try:
        PredictorConfig(name=predictor, params={"spread": True})
    except ValueError as err:
        raise ValueError(f"--spread: predictor {predictor!r} gives no calibrated spread to time against its plain "
                         f"forecast ({err})") from None
    return {"plain": plain, "spread": {**plain, "predictor.params": {"spread": True}}}


def _spread_against_plain(plain: dict[str, float], spread: dict[str, float]) -> dict:
    """Both players' medians [ms] and the spread's cost as ratios of medians: the predictor stage's, a step's."""
    return {"plain_ms": plain, "spread_ms": spread,
            "predictor_ratio": round(spread["predictor"] / plain["predictor"], 2),
            "total_ratio": round(spread["total"] / plain["total"], 2)}


class _Episodes:
    """A scenario's episodes of seeds 0, 1, … back to back, each step timed by stage."""

    def __init__(self, scenario) -> None:
        self.scenario, self.seed, self.task = scenario, 0, None
        self.samples: dict[str, list[float]] = {stage: [] for stage in (*STAGES, "total")}

    def step(self, record: bool) -> None:
        if self.task is None or self.task.done:
            self.task, self.seed = _timed(build_task(self.scenario, self.seed)), self.seed + 1
        start = time.perf_counter()
        outcome = self.task.step()
        total = (time.perf_counter() - start) * 1e3
        if record:
            p, times = outcome.percept, self.task.bench_ms
            for stage, value in (("replay", times["perceive"] - p.occlusion_ms - p.predictor_ms),
                                 ("occlusion", p.occlusion_ms), ("predictor", p.predictor_ms),
                                 ("plan", outcome.plan_ms), ("physics", times["act"]), ("total", total)):
                self.samples[stage].append(value)

    def medians(self) -> dict[str, float]:
        return {stage: round(float(np.median(v)), 3) for stage, v in self.samples.items()}


def bench_vector(task: str = "handover", num_envs: int = 16, steps: int = 40, predictor: str = "h36m-world",
                 workers: int = 1, rounds: int = 5, runtime: str = "torch", threads: int = 1) -> dict:
    """Environment steps per second of the Gymnasium environment, ``num_envs`` of them in the batched vector
    env (one predictor call per step for all, or per process with ``workers`` > 1) against one environment
    alone, the same random actions (seeded) and seeds, episodes reset as they end. The two alternate for
    ``rounds`` rounds (``steps`` vector steps, then a third as many environment steps of the single one),
    so that the machine's drifting speed reaches both alike; the speed-up is the median of the rounds'
    ratios. Every process, this one and each worker, runs torch and BLAS on ``threads`` threads (1: what
    docs/results.md's figures ran with; an environment leaves a process's threads alone unless told,
    :mod:`sim.envs`); the result records them."""
    import gymnasium as gym

    env_id = {"handover": "sim:unimask_sim/Handover-v0", "teleop": "sim:unimask_sim/Teleop-v0"}[task]
    vector = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", predictor=predictor,
                          workers=workers, predictor_runtime=runtime, threads=threads)
    single = gym.make(env_id, predictor=predictor, predictor_runtime=runtime, threads=threads)
    space = vector.single_action_space
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (rounds * steps + 3, num_envs, *space.shape))
    actions = actions.astype(space.dtype)
    vector.reset(seed=list(range(num_envs)))
    single.reset(seed=0)
    for a in actions[:3]:
        vector.step(a)
        single.step(a[0])
    single_actions = iter(actions[3:].reshape(-1, *space.shape))
    single_steps = steps * num_envs // 3  # about as long as the vector's steps at a 3x speed-up
    vector_rates, single_rates = [], []
    for r in range(rounds):
        start = time.perf_counter()
        for a in actions[3 + r * steps: 3 + (r + 1) * steps]:
            vector.step(a)
        vector_rates.append(steps * num_envs / (time.perf_counter() - start))
        start = time.perf_counter()
        for _ in range(single_steps):
            _, _, terminated, truncated, _ = single.step(next(single_actions))
            if terminated or truncated:
                single.reset()
        single_rates.append(single_steps / (time.perf_counter() - start))
    vector.close()
    single.close()
    ratios = [v / s for v, s in zip(vector_rates, single_rates)]
    return {"envs": num_envs, "env_steps_per_s": round(float(np.median(vector_rates)), 1),
            "single_env_steps_per_s": round(float(np.median(single_rates)), 1),
            "speedup": round(float(np.median(ratios)), 2), "round_speedups": [round(x, 2) for x in ratios],
            "rounds": rounds, "workers": workers, "task": task, "predictor": predictor, "runtime": runtime,
            "threads_per_process": threads, "torch_threads": torch.get_num_threads(), "blas_threads": _blas_threads()}


def _blas_threads() -> int | None:
    """The threads numpy's BLAS runs on in this process now (None: no BLAS found)."""
    counts = [pool["num_threads"] for pool in threadpoolctl.threadpool_info() if pool["user_api"] == "blas"]
    return max(counts) if counts else None


def _timed(task):
    """The task with its ``perceive`` and ``act`` timed into ``task.bench_ms`` [ms], per call."""
    task.bench_ms = {}
    for name in ("perceive", "act"):
        setattr(task, name, _stopwatch(getattr(task, name), task.bench_ms, name))
    return task


def _stopwatch(call, into: dict, name: str):
    def timed(*args, **kwargs):
        start = time.perf_counter()
        out = call(*args, **kwargs)
        into[name] = (time.perf_counter() - start) * 1e3
        return out
    return timed


def machine() -> dict:
    """What else the figures depend on: CPUs, torch's threads, the 1-minute load average and the share of
    the machine that other processes kept busy over half a second before the run (``busy`` above 25 %:
    the timings will be slower and noisier than idle)."""
    cpus = os.cpu_count() or 1
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    busy = _cpu_busy_fraction(0.5)
    return {"cpus": cpus, "load_1min": None if load is None else round(load, 2),
            "cpu_busy_before": None if busy is None else round(busy, 3), "torch_threads": torch.get_num_threads(),
            "busy": busy is not None and busy > 0.25}


def _cpu_busy_fraction(seconds: float) -> float | None:
    """Share of all CPUs' time spent non-idle over ``seconds`` (Linux ``/proc/stat``; None elsewhere)."""
    def sample() -> tuple[int, int] | None:
        try:
            fields = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
        except (OSError, ValueError, IndexError):
            return None
        idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
        return sum(fields), idle

    first = sample()
    time.sleep(seconds)
    second = sample()
    if first is None or second is None or second[0] == first[0]:
        return None
    return 1.0 - (second[1] - first[1]) / (second[0] - first[0])


def bench_ik(robot: str = "panda", seeds: int = 5, human_clearance_m: float = 0.05) -> dict:
    """Time every arm IK call of ``seeds`` default handover episodes (``scenarios/handover.toml``, oracle
    predictor, so every episode reaches and grasps): milliseconds per call (median), iterations per call
    (mean), iterations per second, and the share of calls with a collision pair in the QP."""

    scenario, _ = load_scenario(_HANDOVER, {"robot.name": robot, "predictor.name": "oracle",
                                            "handover.ik_human_clearance_m": human_clearance_m})
    seconds, iterations, engaged = [], [], []
    for seed in range(seeds):
        task = build_task(scenario, seed)

        def timed(*args, solve=task.arm.solve, **kwargs):
            start = time.perf_counter()
            command = solve(*args, **kwargs)
            seconds.append(time.perf_counter() - start)
            iterations.append(command.iterations)
            engaged.append(command.collision_engaged)
            return command

        task.arm.solve = timed
        while not task.done:
            task.step()
    return {"robot": robot, "episodes": seeds, "human_clearance_m": human_clearance_m, "calls": len(seconds),
            "ms_per_call": round(1e3 * float(np.median(seconds)), 3),
            "iterations_per_call": round(float(np.mean(iterations)), 2),
            "iterations_per_s": round(float(np.sum(iterations) / np.sum(seconds))),
            "collision_engaged_fraction": round(float(np.mean(engaged)), 3)}
