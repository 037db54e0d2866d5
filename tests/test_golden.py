"""Golden metrics for the main jobs: the README's quick-start run and the teleoperation example, seed 0, against
the numbers committed in tests/data/golden_metrics.json.

A change that moves them is either a regression or a deliberate change of behaviour; for the second, rewrite
the file and say why in the commit: ``UNIMASK_UPDATE_GOLDEN=1 python -m pytest tests/test_golden.py``.

The tolerances allow what differs between machines and thread counts (float rounding carried through
contacts: a control step or two, a few millimetres, a few per cent of a forecast error), not a change of
outcome or behaviour.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from sim.cli import main

GOLDEN = Path(__file__).parent / "data" / "golden_metrics.json"
SCENARIOS = Path(__file__).parents[1] / "scenarios"

# metric -> (absolute tolerance, relative tolerance); a metric not listed must be equal.
TOLERANCES = {
    "time_to_handover_s": (0.081, 0.0), "time_to_goal_s": (0.081, 0.0), "episode_s": (0.081, 0.0),
    "min_robot_human_distance_m": (0.005, 0.0), "reconstruction_mm": (0.0, 0.03),
    "forecast_mm.400": (0.0, 0.03), "forecast_mm.1000": (0.0, 0.03),
    "tracking_error_mean_m": (0.0, 0.03), "tracking_error_p95_m": (0.0, 0.05), "residual_lag_s": (0.041, 0.0),
}
JOBS = {"handover": ("handover.toml", ("outcome", "object_shape", "time_to_handover_s", "time_to_goal_s",
                                       "min_robot_human_distance_m", "reconstruction_mm", "forecast_mm.400",
                                       "forecast_mm.1000")),
        "teleop_latency": ("teleop_latency.toml", ("episode_s", "tracking_error_mean_m", "tracking_error_p95_m",
                                                   "residual_lag_s", "reconstruction_mm", "forecast_mm.400"))}


def _metric(metrics: dict, key: str):
    name, _, horizon = key.partition(".")
    return metrics[name][horizon] if horizon else metrics[name]


@pytest.mark.parametrize("job", list(JOBS))
def test_the_main_jobs_give_their_golden_metrics(job, tmp_path):
    scenario, keys = JOBS[job]
    out = tmp_path / job
    assert main(["run", str(SCENARIOS / scenario), "--seed", "0", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    got = {key: _metric(metrics, key) for key in keys}
    golden = json.loads(GOLDEN.read_text()) if GOLDEN.is_file() else {}
    if os.environ.get("UNIMASK_UPDATE_GOLDEN"):
        golden[job] = got
        GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")
        return
    assert job in golden, f"{GOLDEN} has no entry {job!r}; write it with UNIMASK_UPDATE_GOLDEN=1"
    for key, want in golden[job].items():
        absolute, relative = TOLERANCES.get(key, (0.0, 0.0))
        if isinstance(want, str) or not (absolute or relative):
            assert got[key] == want, f"{job}: {key} is {got[key]!r}, golden {want!r}"
        else:
            assert got[key] == pytest.approx(want, abs=absolute, rel=relative), f"{job}: {key}"
