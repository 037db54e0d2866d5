"""A pytest plugin (entry point ``pytest11``, active once the package is installed): assert the closed-loop
behaviour of your own predictor in your own CI.

The fixture ``closed_loop`` runs a scenario for N seeds with a predictor and returns a
:class:`ClosedLoopResult`: every metric's mean with its 95 % interval and n, the success rate with its
Wilson interval, and paired-by-seed differences against another result::

    def test_my_predictor_hands_over_no_later_than_reacting(closed_loop):
        mine = closed_loop("scenarios/handover.toml", "my_pkg.model:Predictor", seeds=10)
        reacting = closed_loop("scenarios/handover.toml", "zero-velocity", seeds=10)
        diff = mine.paired(reacting, "time_to_handover_restricted_s")
        assert diff["ci95"][1] <= 0.5          # not more than 0.5 s later, with 95 % confidence

Episodes run in this process, one after another, into pytest's temporary folders.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from sim.stats import mean_ci, paired_diff, wilson_ci

__all__ = ["ClosedLoopResult", "closed_loop"]


@dataclass
class ClosedLoopResult:
    """Per-seed metrics of one predictor on one scenario (``episodes[seed]`` is that episode's metrics.json)."""

    scenario: str
    predictor: str
    episodes: dict[int, dict[str, Any]] = field(default_factory=dict)

    def values(self, metric: str) -> dict[int, float | None]:
        """``metric`` per seed; a dotted name reaches into nested tables (``"forecast_mm.400"``)."""
        return {seed: _lookup(m, metric) for seed, m in self.episodes.items()}

    def mean(self, metric: str) -> dict[str, Any]:
        """{"mean", "ci95": [low, high], "n"} over the seeds where ``metric`` is a finite number."""
        mean, low, high, n = mean_ci([v for v in self.values(metric).values() if isinstance(v, (int, float))])
        return {"mean": mean, "ci95": [low, high], "n": n}

    def success_rate(self) -> dict[str, Any]:
        """{"rate", "ci95", "n", "outcomes"}: the handover's success rate with its Wilson interval."""
        outcomes = [m.get("outcome") for m in self.episodes.values()]
        rate, low, high = wilson_ci(sum(o == "success" for o in outcomes), len(outcomes))
        return {"rate": rate, "ci95": [low, high], "n": len(outcomes),
                "outcomes": {o: outcomes.count(o) for o in sorted(set(map(str, outcomes)))}}

    def paired(self, baseline: ClosedLoopResult, metric: str) -> dict[str, Any]:
        """Mean of this minus ``baseline`` over the seeds both ran, its 95 % interval, n, and the counts of
        seeds lower and higher (:func:`sim.stats.paired_diff`)."""
        return paired_diff(self.values(metric), baseline.values(metric))


def _lookup(metrics: dict, dotted: str):
    value: Any = metrics
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


@pytest.fixture
def closed_loop(tmp_path_factory):
    """``closed_loop(scenario, predictor, seeds=5, first_seed=None, overrides=None) -> ClosedLoopResult``:
    run ``scenario`` (a TOML path) with ``predictor`` (any scenario predictor name, plug-ins included) for
    ``seeds`` episodes, from the scenario's seed or ``first_seed``; ``overrides`` as ``--set`` takes them."""
    from sim.runner import run_scenario
    from sim.scenario import load_scenario

    def run(scenario: str | Path, predictor: str, seeds: int = 5, first_seed: int | None = None,
            overrides: dict[str, Any] | None = None, data_root: str | Path | None = None) -> ClosedLoopResult:
        loaded, _ = load_scenario(scenario, {**(overrides or {}), "predictor.name": predictor})
        start = loaded.scenario.seed if first_seed is None else first_seed
        out = tmp_path_factory.mktemp("closed_loop")
        result = ClosedLoopResult(str(scenario), predictor)
        for seed in range(start, start + seeds):
            result.episodes[seed] = run_scenario(loaded, seed, out / f"seed_{seed}", data_root=data_root,
                                                 progress=False)
        return result

    return run
