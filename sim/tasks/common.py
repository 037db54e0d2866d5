"""What every task shares: the predictor names, the forecast horizons, the range checks of configurations.

The perception chain is :mod:`sim.tasks.perception` (its configuration and the occlusion pipeline) and
:mod:`sim.tasks.perceiver` (sensor, then predictor, per control step); the open-loop forecast error is
:mod:`sim.tasks.forecast_log`.
"""

from __future__ import annotations

from unimask.baselines import BASELINES as _ALL_BASELINES
from unimask.config import check_range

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
    """:func:`unimask.config.check_range` (the one range check) for each field of ``config`` named in
    ``ranges`` (lo, hi, unit; None = open), each value of a tuple field alone; the first failure raises."""
    for name, (lo, hi, unit) in ranges.items():
        value = getattr(config, name)
        for v in value if isinstance(value, tuple) else (value,):
            check_range(name, v, lo, hi, unit)
