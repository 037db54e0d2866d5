"""``unimask-sim bench``: median cost per control step of each closed-loop stage, and the real-time factor;
``unimask-sim bench --ik``: the handover's arm IK (iterations per second, how often the collision limit
is engaged)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from sim.loop import STAGES, ClosedLoop, LoopConfig

__all__ = ["bench_ik", "bench_loop"]

_HANDOVER = Path(__file__).resolve().parents[1] / "scenarios" / "handover.toml"


def bench_loop(predictor: str = "h36m-world", steps: int = 250, warmup: int = 15) -> dict:
    """Run the default closed loop (reach-and-handover, bursty occlusion, line of sight, arm following the hand)
    for ``steps`` control steps and report per-stage medians [ms].

    The clip restarts when it ends, so any number of steps can be timed.
    """
    loop = ClosedLoop(LoopConfig(predictor=predictor))
    per_clip = int(loop.duration * loop.config.control_hz)
    samples: dict[str, list[float]] = {stage: [] for stage in (*STAGES, "total")}
    for k in range(warmup + steps):
        if loop.step_index >= per_clip:
            loop.reset()
        record = loop.step()
        if k >= warmup:
            for stage in STAGES:
                samples[stage].append(record.stage_ms[stage])
            samples["total"].append(sum(record.stage_ms.values()))
    step_ms = {stage: round(float(np.median(v)), 3) for stage, v in samples.items()}
    period_ms = 1000.0 / loop.config.control_hz
    return {
        "predictor": predictor,
        "control_hz": loop.config.control_hz,
        "physics_substeps": loop.substeps,
        "steps": steps,
        "step_ms": step_ms,
        "realtime_factor": round(period_ms / step_ms["total"], 2),
    }


def bench_ik(robot: str = "panda", seeds: int = 5, human_clearance_m: float = 0.05) -> dict:
    """Time every arm IK call of ``seeds`` default handover episodes (``scenarios/handover.toml``, oracle
    predictor, so every episode reaches and grasps): milliseconds per call (median), iterations per call
    (mean), iterations per second, and the share of calls with a collision pair in the QP."""
    from sim.scenario import build_task, load_scenario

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
