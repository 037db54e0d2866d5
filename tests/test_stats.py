"""Interval and censoring statistics of sim.stats against hand-computed cases."""

import numpy as np
import pytest

from sim.stats import censored_times, mean_ci, paired_diff, wilson_ci


def test_mean_ci_contains_the_mean_and_narrows_with_n():
    rng = np.random.default_rng(0)
    small = mean_ci(rng.normal(1.0, 1.0, 10))
    large = mean_ci(rng.normal(1.0, 1.0, 400))
    for mean, low, high, _ in (small, large):
        assert low < mean < high
    assert (large[2] - large[1]) < 0.5 * (small[2] - small[1])
    assert large[1] < 1.0 < large[2] and large[3] == 400
    assert mean_ci([2.0, 2.0, 2.0]) == (2.0, 2.0, 2.0, 3)
    assert mean_ci([5.0])[1:] == (None, None, 1) and mean_ci([None, float("nan")]) == (None, None, None, 0)
    assert mean_ci([1.0, 2.0, 3.0]) == mean_ci([1.0, 2.0, 3.0])  # seeded: reproducible


def test_wilson_interval_matches_the_closed_form():
    rate, low, high = wilson_ci(20, 20)
    z = 1.959964
    assert rate == 1.0 and high == pytest.approx(1.0) and low == pytest.approx(20 / (20 + z**2), abs=1e-4)
    rate, low, high = wilson_ci(7, 10)
    centre = (7 + z**2 / 2) / (10 + z**2)
    half = z / (10 + z**2) * np.sqrt(7 * 3 / 10 + z**2 / 4)
    assert (low, high) == pytest.approx((centre - half, centre + half), abs=1e-4)
    assert wilson_ci(0, 0) == (None, None, None)


def test_censored_times_count_failures_at_the_horizon():
    out = censored_times([1.0, 2.0, 3.0, None, None], tau=10.0)
    assert out["rmst"] == pytest.approx((1 + 2 + 3 + 10 + 10) / 5)  # failures count as the horizon
    assert out["km_median"] == 3.0 and out["events"] == 3 and out["n"] == 5
    assert censored_times([1.0, None, None], tau=5.0)["km_median"] is None  # half never hand over
    assert censored_times([1.0, 3.0], tau=5.0)["km_median"] == 1.0  # S(1) = 0.5 already
    lo, hi = censored_times([1.0, 1.5, 2.0, None], tau=10.0)["rmst_ci95_low"], \
        censored_times([1.0, 1.5, 2.0, None], tau=10.0)["rmst_ci95_high"]
    assert lo < (1 + 1.5 + 2 + 10) / 4 < hi


def test_paired_diff_uses_only_common_seeds():
    d = paired_diff({0: 1.0, 1: 2.0, 2: 4.0, 3: None}, {0: 0.5, 1: 1.0, 2: 3.0, 5: 9.0})
    assert d["n"] == 3 and d["diff_mean"] == pytest.approx((0.5 + 1.0 + 1.0) / 3)
    assert (d["lower"], d["higher"]) == (0, 3)
    low, high = d["ci95"]
    assert low <= d["diff_mean"] <= high
