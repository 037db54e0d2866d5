"""``unimask-sim bench``: median cost per control step of each closed-loop stage, and the real-time factor."""

from __future__ import annotations

import numpy as np

from sim.loop import STAGES, ClosedLoop, LoopConfig

__all__ = ["bench_loop"]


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
