"""What every task shares: the predictor names, the forecast horizons, the range checks of configurations.

The perception chain is :mod:`sim.tasks.perception` (its configuration and the occlusion pipeline) and
:mod:`sim.tasks.perceiver` (sensor, then predictor, per control step); the open-loop forecast error is
:mod:`sim.tasks.forecast_log`.
"""

from __future__ import annotations

import numpy as np

from unimask.baselines import BASELINES as _ALL_BASELINES

__all__ = ["BASELINES", "ORACLE", "ORACLE_NOW", "ORACLES", "PREDICTOR_NAMES", "HORIZONS_MS", "check_ranges"]

# Baselines that run online: those that need no future frames (interpolation does).
BASELINES = tuple(name for name, cls in _ALL_BASELINES.items() if not cls.uses_future)
# The simulation's ground truth as the predictor: the upper bound on what prediction can buy a task.
ORACLE = "oracle"
# The true present pose, its forecast the present held: perfect perception and no prediction. The gap from
# zero-velocity to it is what perception repair can buy; from it to "oracle", what prediction can buy.
ORACLE_NOW = "oracle-now"
ORACLES = (ORACLE, ORACLE_NOW)
PREDICTOR_NAMES = (*BASELINES, *ORACLES)
HORIZONS_MS = (80, 160, 320, 400, 560, 1000)


def check_ranges(config, ranges: dict[str, tuple[float, float, str]]) -> None:
    """Raise ValueError naming the first field of ``config`` outside its range (lo, hi, unit); None = open."""
    for name, (lo, hi, unit) in ranges.items():
        value = getattr(config, name)
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if not (np.isfinite(v) and (lo is None or v >= lo) and (hi is None or v <= hi)):
                bounds = f"{'-inf' if lo is None else lo} .. {'inf' if hi is None else hi}"
                raise ValueError(f"{name} must be in {bounds} {unit}, got {value}")
