"""What a run and a sweep record about themselves: the resolved scenario, the command, their own folder."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

from sim.scenario import load_scenario, parse_scenario, scenario_toml

ROOT = Path(__file__).resolve().parents[1]
HANDOVER = str(ROOT / "scenarios" / "handover.toml")


def _sim(*args, cwd):
    return subprocess.run([sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_scenario_round_trips_through_its_resolved_toml(path, skip_without_robot_file):
    skip_without_robot_file(path)
    scenario, _ = load_scenario(path)
    again, _ = parse_scenario(tomllib.loads(scenario_toml(scenario, seed=7)), "resolved")
    assert again.scenario.seed == 7
    assert again == load_scenario(path, {"scenario.seed": 7})[0], path.name


def test_a_run_with_overrides_gets_its_own_folder_and_its_scenario_repeats_it(tmp_path):
    proc = _sim("run", HANDOVER, "--seed", "3", "--set", "handover.timeout_s=2", "--set", "perception.burst_p=0.5",
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    run_dir = tmp_path / "runs" / "handover" / "timeout_s=2__burst_p=0.5" / "seed_0003"
    assert (run_dir / "metrics.json").is_file() and not (tmp_path / "runs" / "handover" / "seed_3").exists()
    command = (run_dir / "command.txt").read_text()
    assert command.startswith("unimask-sim run") and "perception.burst_p=0.5" in command
    report = (run_dir / "report.html").read_text()  # self-contained: figures inline, provenance included
    assert "perception.burst_p=0.5" in report and "[perception]" in report
    assert report.count("data:image/png;base64,") >= 3 and "<video" not in report
    resolved = tomllib.loads((run_dir / "scenario.toml").read_text())
    assert resolved["perception"]["burst_p"] == 0.5 and resolved["scenario"]["seed"] == 3
    again = _sim("run", str(run_dir / "scenario.toml"), "--out", str(tmp_path / "again"), cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    first, second = (json.loads((d / "metrics.json").read_text()) for d in (run_dir, tmp_path / "again"))
    for m in (first, second):
        m.pop("versions"), m.pop("scenario")  # the repeat reads another file, so its scenario path differs
    assert first == second


def test_sweep_keys_can_be_set_and_a_shadowed_override_is_refused(tmp_path):
    grid = 'sweep.grid={"predictor.name" = ["zero-velocity", "constant-velocity"]}'
    proc = _sim("sweep", HANDOVER, "--set", "sweep.seeds=1", "--set", grid, "--set", "handover.timeout_s=1",
                "--out", str(tmp_path / "sw"), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.parent.parent.name for p in (tmp_path / "sw" / "cells").glob("*/seed_*/metrics.json")) == \
        ["name=constant-velocity", "name=zero-velocity"]
    assert "sweep.seeds=1" in (tmp_path / "sw" / "command.txt").read_text()
    assert (tmp_path / "sw" / "sweep.png").stat().st_size > 10_000  # a categorical grid is plotted too
    report = (tmp_path / "sw" / "report.html").read_text()
    assert "constant-velocity" in report and "success_rate_ci95_low" in report and "data:image/png" in report
    assert tomllib.loads((tmp_path / "sw" / "scenario.toml").read_text())["sweep"]["seeds"] == 1
    shadowed = _sim("sweep", HANDOVER, "--set", "predictor.name=kalman", "--out", str(tmp_path / "sw2"), cwd=tmp_path)
    assert shadowed.returncode == 2 and "--set predictor.name: the sweep's grid sets it" in shadowed.stderr
    assert not (tmp_path / "sw2").exists()



def test_a_sweep_refuses_to_resume_cells_of_another_scenario(tmp_path):
    """Finished cells are skipped on a rerun, so a cell run with another scenario would slip its episode
    into the new table: the sweep stops first, naming the cell and the key, and rewrites nothing."""
    out = str(tmp_path / "sw")
    quick = ("--set", "sweep.seeds=1", "--set", "sweep.grid={}", "--set", "handover.timeout_s=1", "--out", out)
    assert _sim("sweep", HANDOVER, *quick, cwd=tmp_path).returncode == 0
    record = (tmp_path / "sw" / "scenario.toml").read_text()
    changed = _sim("sweep", HANDOVER, *quick, "--set", "perception.noise_m=0.01", cwd=tmp_path)
    assert changed.returncode == 2 and changed.stderr.count("\n") == 1
    assert "seed_0000: finished with another scenario (perception.noise_m is 0.005 there, 0.01 here)" in changed.stderr
    assert (tmp_path / "sw" / "scenario.toml").read_text() == record
    more = _sim("sweep", HANDOVER, *quick, "--set", "sweep.seeds=2", cwd=tmp_path)  # more seeds resume
    assert more.returncode == 0, more.stderr
    assert "ran 1 episodes" in more.stdout


def test_sweep_plot_axes_and_titles_are_words_not_column_names(tmp_path, monkeypatch):
    import matplotlib.figure

    from sim.plots import plot_sweep

    titles, labels = [], []
    real_save = matplotlib.figure.Figure.savefig

    def record(fig, *args, **kwargs):
        for ax in fig.axes:
            titles.append(ax.get_title())
            labels.extend([ax.get_xlabel(), ax.get_ylabel()])
        titles.append(fig.get_suptitle())
        return real_save(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", record)
    summary = [{"perception.burst_p": p, "n": 5, "success_rate": 0.5, "success_rate_ci95_low": 0.2,
                "success_rate_ci95_high": 0.8, "forecast_mm.400_mean": 60.0, "forecast_mm.400_ci95_low": 50.0,
                "forecast_mm.400_ci95_high": 70.0} for p in (0.0, 0.3)]
    plot_sweep(tmp_path / "sweep.png", summary, "perception.burst_p", None,
               [("success_rate", "success_rate"), ("forecast_mm.400_mean", "forecast_mm.400")])
    assert "success rate by burst p (perception)" in titles
    assert "forecast error at 400 ms [mm], 95 % CI" in labels and "sweep: 2 grid points, n = 10 episodes" in titles
    assert not any("_" in text for text in titles + labels)
