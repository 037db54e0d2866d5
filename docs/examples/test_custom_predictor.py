"""Closed-loop tests of your own predictor, with the ``closed_loop`` fixture of unimask-sim's pytest plugin
(active once the package is installed). From the repository root:

    python -m pytest docs/examples/test_custom_predictor.py

The predictor is ``docs/examples/custom_predictor.py``; its folder is put on ``sys.path`` here, as
``PYTHONPATH=docs/examples`` would.
"""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
HANDOVER = HERE.parents[1] / "scenarios" / "handover.toml"
SHORT = {"handover.timeout_s": 4.0}  # short episodes: the forecast is scored over the reach


def test_without_noise_it_forecasts_better_than_holding_the_pose(closed_loop):
    clean = {**SHORT, "perception.noise_m": 0.0}
    mine = closed_loop(HANDOVER, "custom_predictor:Predictor", seeds=3, overrides=clean)
    holding = closed_loop(HANDOVER, "zero-velocity", seeds=3, overrides=clean)
    diff = mine.paired(holding, "forecast_mm.160")
    assert diff["n"] == 3 and diff["lower"] == 3  # better on every seed
    assert diff["ci95"][1] < 0


def test_with_the_testbeds_5_mm_noise_it_does_not(closed_loop):
    """Fitting an acceleration to three frames' worth of noise amplifies it: a result, asserted as one."""
    mine = closed_loop(HANDOVER, "custom_predictor:Predictor", seeds=3, overrides=SHORT)
    holding = closed_loop(HANDOVER, "zero-velocity", seeds=3, overrides=SHORT)
    assert mine.paired(holding, "forecast_mm.160")["higher"] == 3


def test_it_never_strikes_the_human(closed_loop):
    mine = closed_loop(HANDOVER, "custom_predictor:Predictor", seeds=3, overrides=SHORT)
    assert mine.success_rate()["outcomes"].get("contact", 0) == 0
    assert mine.mean("min_robot_human_distance_m")["ci95"][0] > 0.0
