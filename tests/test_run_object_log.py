"""A run's steps.csv tells where the object is (issue 33, item 3): one whole built-in handover run through
the runner, every logged object position against the simulation's object body at that step."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

import sim.runner
from sim.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "handover.toml"


def test_steps_csv_object_columns_are_the_simulations_object_at_every_step(tmp_path, monkeypatch):
    """The built-in motion (no dataset), the oracle predictor (so that the run goes through the grasp, the
    release and the carry): each row's object_x/y/z is the object body's position when that step sensed;
    after the release it is in the gripper, not in the withdrawing hand."""
    scenario, _ = load_scenario(SCENARIO, overrides={"predictor.name": "oracle"})
    truth: list[np.ndarray] = []
    build_task = sim.runner.build_task

    def recording_task(*args, **kwargs):
        task = build_task(*args, **kwargs)
        sense = task.sense

        def sense_and_record():
            sensed = sense()
            truth.append(task.data.body("handover_object").xpos.copy())
            return sensed

        task.sense = sense_and_record
        return task

    monkeypatch.setattr(sim.runner, "build_task", recording_task)
    metrics = sim.runner.run_scenario(scenario, 0, tmp_path / "run", progress=False)
    with open(tmp_path / "run" / "steps.csv") as file:
        rows = list(csv.DictReader(file))
    assert metrics["outcome"] == "success" and len(rows) == len(truth) > 50
    logged = np.array([[float(row[f"object_{axis}"]) for axis in "xyz"] for row in rows])
    np.testing.assert_allclose(logged, truth, rtol=1e-5, atol=1e-6)  # steps.csv keeps 6 significant digits
    ee = np.array([[float(row[f"ee_{axis}"]) for axis in "xyz"] for row in rows])
    released = np.array([row["human_holds"] == "0" for row in rows])
    assert released.sum() > 10 and np.linalg.norm(logged - ee, axis=1)[released].max() < 0.06
