"""Metrics of what the task uses: robot to human, the forecast meeting point's error at the policy's decisions,
the set-off delay after the true hand comes in reach, and starts abandoned; human to robot, the set-off delay
after the true hand is held out (issue 31, item 4). The take is the
one tests/test_dynamic_handover.py writes in the dataset's format."""

from __future__ import annotations

import pytest
from test_dynamic_handover import _receiver_task, giver_take  # noqa: F401 - giver_take is a fixture


def _run(task):
    while not task.done:
        task.step()
    return task.metrics()


def test_the_oracle_decides_once_on_the_true_meeting_point(giver_take):  # noqa: F811
    metrics = _run(_receiver_task(giver_take))
    assert metrics["decisions"] >= 1 and metrics["abandoned_starts"] == 0
    # The oracle's forecast is the replay itself: its meeting point is where the hand is at that frame's time
    # (up to the perceiver's frame interpolation).
    assert metrics["meeting_error_m"] < 0.01 and metrics["meeting_error_at_setoff_m"] < 0.01
    assert metrics["setoff_delay_s"] == pytest.approx(metrics["setoff_s"] - metrics["hand_in_reach_s"])


def test_reacting_sets_off_no_earlier_than_the_hand_comes_in_reach(giver_take):  # noqa: F811
    from sim.scenario import build_task, parse_scenario

    data = {"scenario": {"name": "to_human", "task": "handover_to_human"},
            "motion": {"source": "dynamic_handover", "split": "test"}, "predictor": {"name": "zero-velocity"},
            "handover": {"object_offset_m": 0.15}}
    metrics = _run(build_task(parse_scenario(data, "to_human.toml")[0], 0, giver_take))
    if metrics["setoff_s"] is not None:  # reacting moves only for a hand that is in reach now
        assert metrics["setoff_delay_s"] >= -1e-9


def test_a_start_abandoned_is_counted(giver_take, monkeypatch):  # noqa: F811
    task = _receiver_task(giver_take)
    calls = {"n": 0}
    near = task.ready_position + [0.05, 0.0, 0.0]

    def flicker(percept):  # a meeting point for 5 steps, then none for 5, ...
        calls["n"] += 1
        return (0, near) if (calls["n"] // 5) % 2 == 0 else None

    monkeypatch.setattr(task, "meeting_frame", flicker)
    for _ in range(40):
        if task.done:
            break
        task.step()
    assert task.metrics()["abandoned_starts"] == 4  # on for calls 1-4, 10-14, 20-24, 30-34; off after each


@pytest.mark.parametrize("predictor", ["oracle", "zero-velocity"])
def test_human_to_robot_logs_when_the_robot_set_off_against_when_the_hand_was_held_out(predictor):
    """The built-in reach of seed 0: the oracle's future shows the offer (the hand at rest, held out) within
    its lookahead, so the robot sets off before the hand is held out; reacting sets off only once it sees
    the hand held out (here 0.28 s after: its hidden joints held where last seen; noise can move it a control
    step early)."""
    from sim.scenario import build_task, load_scenario

    scenario, _ = load_scenario("scenarios/handover.toml", {"predictor.name": predictor, "handover.timeout_s": 3.0})
    metrics = _run(build_task(scenario, 0))
    assert metrics["offered_s"] > 0.5  # the reach starts from the hands at the sides
    assert metrics["setoff_delay_s"] == pytest.approx(metrics["setoff_s"] - metrics["offered_s"])
    if predictor == "oracle":
        assert metrics["setoff_delay_s"] < -0.5
    else:
        assert metrics["setoff_delay_s"] >= -0.04 - 1e-9


def test_the_sweep_summary_and_report_show_where_the_time_goes(tmp_path):
    from sim.report import write_json
    from sim.scenario import parse_scenario
    from sim.sweep_report import aggregate_sweep, cell_name, summary_markdown

    grid = {"predictor.name": ["fast", "slow"]}
    scenario, _ = parse_scenario({"scenario": {"name": "m", "task": "handover_to_human"},
                                  "motion": {"source": "dynamic_handover", "split": "test"},
                                  "sweep": {"seeds": 2, "grid": grid}},
                                 "m.toml")
    for name, waits in (("fast", (1.0, 2.0)), ("slow", (3.0, 5.0))):
        for seed, wait in enumerate(waits):
            metrics = {"task": "handover_to_human", "seed": seed, "predictor": name, "outcome": "success",
                       "time_to_transfer_s": 2.0 + wait, "phase_s": {"wait": wait, "bring": 1.5, "retreat": 0.5}}
            write_json(tmp_path / "cells" / cell_name({"predictor.name": name}, seed) / "metrics.json", metrics)
    summary = aggregate_sweep(scenario, tmp_path)
    table = summary_markdown(summary, "handover_to_human", ["predictor.name"])
    phases = table.split("Where the time goes")[1]
    assert "| predictor.name | n | wait | bring | retreat |" in phases
    assert "| slow | 2 | 4.00 [" in phases and "| fast | 2 | 1.50 [" in phases  # the mean wait per predictor
    report = (tmp_path / "report.html").read_text()
    assert "Where the time goes" in report and "<td>4.00 [" in report
    for group in ("outcome", "time"):  # grouped by the question each metric answers
        assert f"<h3>{group}</h3>" in report
    assert "restricted mean (RMST" in report


def test_the_run_report_groups_the_metrics_with_their_meaning_and_embeds_the_video(tmp_path):
    import html

    from sim.html_report import write_run_report
    from sim.metric_glossary import describe

    (tmp_path / "video.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42")
    metrics = {"outcome": "success", "seed": 3, "predictor": "p", "min_robot_human_distance_m": 0.02,
               "forecast_mm": {"400": 50.0}, "my_own_metric": 1.0, "versions": {"mujoco": "3"}}
    report = write_run_report(tmp_path, metrics).read_text()
    safety = report.split("<h3>safety</h3>")[1].split("<h3>")[0]
    assert "min_robot_human_distance_m" in safety and html.escape(describe("min_robot_human_distance_m")[1]) in safety
    assert "<h3>other</h3>" in report and "my_own_metric" in report.split("<h3>other</h3>")[1]
    assert "src='data:video/mp4;base64," in report  # embedded: the page stands alone
