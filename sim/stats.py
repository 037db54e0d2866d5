"""Statistics for closed-loop comparisons: intervals on means and rates, censored times, paired differences.

Everything a sweep reports goes through here, so that every number carries its uncertainty:

- :func:`mean_ci`: mean with a 95 % bootstrap interval (``scipy.stats.bootstrap``, BCa, fixed seed, so a
  summary is reproducible byte for byte).
- :func:`wilson_ci`: a rate with its 95 % Wilson score interval (``scipy.stats.binomtest``), which stays
  inside [0, 1] and is honest at 20/20 (a 20/20 success rate is 0.84 … 1.00, not 1 ± 0).
- :func:`censored_times`: time to an event when some episodes never reach it. Failed episodes are censored
  at the horizon ``tau`` (the episode's timeout: the handover had not happened by then); the Kaplan–Meier
  estimate (``scipy.stats.ecdf`` on ``CensoredData``) gives the median, and the restricted mean time
  (the area under the survival curve up to ``tau``, equal here to the mean of min(T, tau)) summarises the
  whole curve, failures included, instead of a mean over the successes only.
- :func:`paired_diff`: per-seed differences against a baseline run on the same seeds, mean and 95 %
  bootstrap interval: seeds share the motion and the occlusion draws, so pairing removes that variance.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import stats

__all__ = ["CONFIDENCE", "mean_ci", "wilson_ci", "censored_times", "paired_diff"]

CONFIDENCE = 0.95
_RESAMPLES = 2000
_SEED = 0


def mean_ci(values: Sequence[float]) -> tuple[float | None, float | None, float | None, int]:
    """(mean, ci95 low, ci95 high, n) of the finite ``values``; the interval is None below two values."""
    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if len(x) == 0:
        return None, None, None, 0
    mean = float(x.mean())
    if len(x) < 2:
        return mean, None, None, 1
    if np.ptp(x) == 0:  # no spread: the bootstrap distribution is a point (BCa would divide by zero)
        return mean, mean, mean, len(x)
    result = stats.bootstrap((x,), np.mean, confidence_level=CONFIDENCE, n_resamples=_RESAMPLES, method="BCa",
                             rng=np.random.default_rng(_SEED))
    low, high = result.confidence_interval
    if not (np.isfinite(low) and np.isfinite(high)):  # BCa degenerates on near-constant data
        low, high = np.percentile(result.bootstrap_distribution, [2.5, 97.5])
    return mean, float(low), float(high), len(x)


def wilson_ci(successes: int, n: int) -> tuple[float | None, float | None, float | None]:
    """(rate, ci95 low, ci95 high) of ``successes`` out of ``n`` (Wilson score interval)."""
    if n == 0:
        return None, None, None
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(confidence_level=CONFIDENCE, method="wilson")
    return successes / n, float(ci.low), float(ci.high)


def censored_times(times: Sequence[float | None], tau: float) -> dict[str, float | None]:
    """Kaplan–Meier summary of event times with failures censored at ``tau``.

    Args:
        times: the event time of each episode [s], None where the event never happened (a failure).
        tau: the horizon [s]: failures are censored there, and the restricted mean integrates up to it.

    Returns:
        ``km_median`` (None when half or more never reach the event), ``rmst`` (restricted mean time) with
        ``rmst_ci95_low`` / ``rmst_ci95_high`` (bootstrap over episodes), ``events`` and ``n``.
    """
    events = np.asarray([min(t, tau) for t in times if t is not None], dtype=float)
    censored = len(times) - len(events)
    out: dict[str, float | None] = {"km_median": None, "rmst": None, "rmst_ci95_low": None, "rmst_ci95_high": None,
                                    "events": len(events), "n": len(times)}
    if not len(times):
        return out
    if len(events):
        survival = stats.ecdf(stats.CensoredData(uncensored=events, right=np.full(censored, tau))).sf
        below = np.flatnonzero(survival.probabilities <= 0.5)
        out["km_median"] = float(survival.quantiles[below[0]]) if len(below) else None
    restricted = [min(t, tau) if t is not None else tau for t in times]
    out["rmst"], out["rmst_ci95_low"], out["rmst_ci95_high"], _ = mean_ci(restricted)
    return out


def paired_diff(values: dict[int, float], baseline: dict[int, float]) -> dict[str, object]:
    """Mean of ``values[seed] - baseline[seed]`` over the seeds both have (finite), its 95 % interval, n,
    and how many of the pairs are lower and higher than the baseline (the rest are ties)."""
    seeds = sorted(s for s in values.keys() & baseline.keys()
                   if values[s] is not None and baseline[s] is not None
                   and np.isfinite(values[s]) and np.isfinite(baseline[s]))
    diffs = np.array([values[s] - baseline[s] for s in seeds])
    mean, low, high, n = mean_ci(diffs)
    # How many pairs went each way: robust to the few censored failures that dominate a restricted mean.
    return {"diff_mean": mean, "ci95": [low, high], "n": n, "lower": int((diffs < -1e-9).sum()),
            "higher": int((diffs > 1e-9).sum())}
