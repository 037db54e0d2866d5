"""Which open-loop measure ranks the predictors the way the closed loop does (issue 31 item 4).

For each episodes file (one distribution), the Spearman rank correlation, over the predictors, between each
predictor's mean open-loop measure and its mean closed-loop time (the restricted time to the handover or the
transfer: failures counted at the timeout, lower is better). Its 95 % interval comes from resampling the seeds
(paired: one draw of seeds for every predictor) 2,000 times. A positive rho: the predictor that forecasts
better (a lower error) also hands over sooner. The oracles (perfect perception) are left out: they would
agree with any measure. Human3.6M is the world-frame 400 ms MPJPE from docs/results (no per-seed value: it is
fixed across the resamples).

    python docs/tools/rank_agreement.py heldout=docs/results/closed_loop/handover_heldout_episodes.csv ...
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from pathlib import Path

import numpy as np
from scipy.stats import rankdata

RESULTS = Path(__file__).resolve().parents[1] / "results"
MEASURES = {"Human3.6M 400 ms": "h36m", "body 400 ms": "forecast_mm.400", "hand 400 ms": "hand_forecast_mm.400",
            "meeting point": "meeting_error_m", "reconstruction": "reconstruction_mm"}
TIMES = ("time_to_handover_restricted_s", "time_to_transfer_restricted_s")
ORACLES = ("oracle", "oracle-now")
RESAMPLES = 2000


def h36m_mpjpe_400() -> dict[str, float]:
    """World-frame Human3.6M MPJPE at 400 ms per predictor name, from the committed eval files."""
    table = {name: row["average"][3] for name, row in
             json.loads((RESULTS / "h36m_world_baselines.json").read_text())["rows"].items()}
    for path in RESULTS.glob("h36m_world*.json"):
        rows = json.loads(path.read_text())["rows"]
        if "model" in rows:
            table[path.stem.replace("_", "-")] = rows["model"]["average"][3]
    return table


def predictor_name(raw: str) -> str:
    """`runs/NAME/final.pt` and other checkpoint paths as the name of their run."""
    match = re.fullmatch(r"(?:.*/)?([^/]+)/(?:final|best|calibrated)\.pt", raw)
    return match.group(1) if match else raw


def read_episodes(path: Path) -> tuple[list[str], list[int], dict[str, np.ndarray], str]:
    """(predictors, seeds, {column: array [predictor, seed]}, time column) of one episodes file."""
    rows = list(csv.DictReader(path.open()))
    key = "predictor.name" if "predictor.name" in rows[0] else "predictor"
    time = next(t for t in TIMES if t in rows[0])
    predictors = sorted({predictor_name(r[key]) for r in rows} - set(ORACLES))
    seeds = sorted({int(r["seed"]) for r in rows})
    columns = {}
    for column in [time, *[c for c in MEASURES.values() if c in rows[0]]]:
        grid = np.full((len(predictors), len(seeds)), np.nan)
        for r in rows:
            name = predictor_name(r[key])
            if name in predictors and r.get(column) not in (None, "", "nan"):
                grid[predictors.index(name), seeds.index(int(r["seed"]))] = float(r[column])
        columns[column] = grid
    return predictors, seeds, columns, time


def spearman(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Spearman's rho of each column pair of a and b [predictor, resample] (ties ranked by their mean)."""
    ra, rb = (rankdata(x, axis=0) for x in (a, b))
    ra, rb = ra - ra.mean(0), rb - rb.mean(0)
    with np.errstate(invalid="ignore"):  # a column of ties has no rank correlation: NaN
        return (ra * rb).sum(0) / np.sqrt((ra**2).sum(0) * (rb**2).sum(0))


def agreement(measure: np.ndarray, time: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float, int]:
    """(rho, lo, hi, predictors): Spearman over the predictors that have the measure on most seeds (a
    predictor that never set off has no meeting error), on the seeds where all of them have it, resampled."""
    keep = np.isfinite(measure).mean(axis=1) >= 0.9
    measure, time = measure[keep], time[keep]
    seeds = np.isfinite(measure).all(axis=0) & np.isfinite(time).all(axis=0)
    measure, time = measure[:, seeds], time[:, seeds]
    if len(measure) < 3:
        return np.nan, np.nan, np.nan, int(keep.sum())
    rho = spearman(measure.mean(1, keepdims=True), time.mean(1, keepdims=True))[0]
    draws = rng.integers(time.shape[1], size=(RESAMPLES, time.shape[1]))
    boot = spearman(measure[:, draws].mean(2), time[:, draws].mean(2))
    lo, hi = np.nanpercentile(boot, [2.5, 97.5])
    return float(rho), float(lo), float(hi), len(measure)


def table(named_files: list[tuple[str, Path]]) -> str:
    h36m = h36m_mpjpe_400()
    lines = ["| distribution | predictors, seeds | " + " | ".join(MEASURES) + " |",
             "|---|---|" + "---|" * len(MEASURES)]
    for label, path in named_files:
        predictors, seeds, columns, time = read_episodes(path)
        columns["h36m"] = np.array([[h36m.get(p, np.nan)] * len(seeds) for p in predictors])
        cells, counts = [], set()
        for column in MEASURES.values():
            if column not in columns:
                cells.append("–")
                continue
            rho, lo, hi, used = agreement(columns[column], columns[time], np.random.default_rng(0))
            counts.add(used)
            cells.append("–" if np.isnan(rho) else f"{rho:+.2f} [{lo:+.2f}, {hi:+.2f}] ({used})")
        lines.append(f"| {label} | {max(counts)}, {len(seeds)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", help="label=episodes.csv, one per distribution")
    args = parser.parse_args(argv)
    named = []
    for item in args.files:
        label, sep, path = item.partition("=")
        if not sep or not Path(path).is_file():
            parser.error(f"expected label=episodes.csv with an existing file, got {item!r}")
        named.append((label, Path(path)))
    print(table(named))
    return 0


if __name__ == "__main__":
    sys.exit(main())
