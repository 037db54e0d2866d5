"""The pytest plugin: its fixture as a user's CI meets it (the documented example test, run as pytest runs it)."""

import subprocess
import sys
from pathlib import Path

from sim.pytest_plugin import ClosedLoopResult

ROOT = Path(__file__).resolve().parents[1]


def test_the_documented_example_tests_pass_through_the_installed_plugin():
    proc = subprocess.run([sys.executable, "-m", "pytest", "-o", "addopts=", "-q", "-p", "no:cacheprovider",
                           str(ROOT / "docs" / "examples" / "test_custom_predictor.py")],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "3 passed" in proc.stdout


def test_result_statistics_pair_by_seed_and_count_outcomes():
    a = ClosedLoopResult("s", "a", {0: {"outcome": "success", "t": 1.0}, 1: {"outcome": "contact", "t": 3.0},
                                    2: {"outcome": "success", "t": 2.0, "nested": {"x": 5}}})
    b = ClosedLoopResult("s", "b", {0: {"outcome": "success", "t": 2.0}, 1: {"outcome": "success", "t": 4.0},
                                    3: {"outcome": "success", "t": 9.0}})
    assert a.success_rate()["outcomes"] == {"contact": 1, "success": 2} and a.success_rate()["n"] == 3
    diff = a.paired(b, "t")
    assert diff["n"] == 2 and diff["diff_mean"] == -1.0 and diff["lower"] == 2  # seeds 0 and 1 only
    assert a.values("nested.x") == {0: None, 1: None, 2: 5}
    assert a.mean("t")["n"] == 3 and a.mean("t")["ci95"][0] <= 2.0 <= a.mean("t")["ci95"][1]
