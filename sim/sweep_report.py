"""A sweep's folder read back and aggregated, and paired comparisons of its episodes.

A sweep (:mod:`sim.sweep`) runs each (grid point, seed) cell in ``DIR/cells/<cell>/`` (:func:`cell_name`);
a cell has finished when its ``metrics.json`` reads back as a JSON table (:func:`read_cell`).
:func:`aggregate_sweep` writes ``DIR/episodes.csv`` (one row per episode), ``DIR/summary.csv`` (per grid
point: n, every metric's mean with its 95 % bootstrap interval, success and failure rates with Wilson
intervals, the time to handover as a censored time: Kaplan–Meier median and restricted mean) and
``DIR/sweep.png``. :func:`compare_sweep` pairs the episodes by seed against a baseline predictor
(:mod:`sim.stats`).
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim.html_report import write_sweep_report
from sim.plots import plot_sweep
from sim.report import write_csv
from sim.scenario import SECTIONS, Scenario, sweep_cells, task_class
from sim.stats import censored_times, mean_ci, paired_diff, wilson_ci
from sim.tasks.handover import OUTCOMES
from sim.tasks.handover_to_human import OUTCOMES_TO_HUMAN

FAILURES = tuple(o for o in (*OUTCOMES, *OUTCOMES_TO_HUMAN) if o != "success")

__all__ = ["summary_markdown", "phase_markdown", "cell_name", "aggregate_sweep", "compare_sweep", "read_episodes"]


def cell_name(overrides: dict[str, Any], seed: int) -> str:
    """Folder name of a sweep cell, e.g. ``burst_p=0.3__name=h36m-world/seed_0003``."""
    parts = [f"{k.split('.')[-1]}={v}" for k, v in overrides.items()]
    slug = re.sub(r"[^A-Za-z0-9_.=+-]", "_", "__".join(parts)) or "base"
    return f"{slug}/seed_{seed:04d}"


def _flat_metrics(metrics: dict) -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in metrics.items():
        if key == "versions":
            continue
        if isinstance(value, dict):
            for sub, v in value.items():
                if isinstance(v, dict):
                    flat.update({f"{key}.{sub}.{k}": x for k, x in v.items()})
                else:
                    flat[f"{key}.{sub}"] = v
        elif not isinstance(value, list):
            flat[key] = value
    return flat


def read_cell(cell_dir: Path) -> dict | None:
    """A cell's metrics, or None when it has not finished; a metrics.json that does not read back as a
    JSON table (a truncated or foreign file) is warned about by path and counts as not finished."""
    from unimask.fileio import read_text

    path = Path(cell_dir) / "metrics.json"
    if not path.is_file():
        return None
    try:
        metrics = json.loads(read_text(path, "JSON file"))
    except (ValueError, OSError) as err:  # JSONDecodeError and TextFileError are ValueErrors
        warnings.warn(f"{path}: corrupt cell ({str(err).splitlines()[0]}); it is run again", stacklevel=2)
        return None
    if not isinstance(metrics, dict):
        warnings.warn(f"{path}: corrupt cell (a JSON {type(metrics).__name__}, not a table); it is run again",
                      stacklevel=2)
        return None
    return metrics


def read_episodes(scenario: Scenario, out_dir: Path) -> list[dict]:
    """One flat row per finished cell: its grid values, then every scalar metric (in the sweep's order)."""
    rows = []
    for overrides, seed in sweep_cells(scenario):
        metrics = read_cell(out_dir / "cells" / cell_name(overrides, seed))
        if metrics is not None:
            rows.append({**overrides, **_flat_metrics(metrics)})
    return rows


def aggregate_sweep(scenario: Scenario, out_dir: Path) -> list[dict]:
    """episodes.csv (one row per episode), summary.csv (per grid point, with intervals) and sweep.png."""
    rows = read_episodes(scenario, out_dir)
    if not rows:
        return []
    grid = list(scenario.sweep.grid)
    groups: dict[tuple, list[dict]] = {}
    for row in rows:  # keyed by the values' JSON text: a grid value may be a list (unhashable)
        groups.setdefault(json.dumps([row[k] for k in grid]), []).append(row)
    summary = [_summarise({k: cells[0][k] for k in grid}, cells, scenario) for cells in groups.values()]
    columns = list(dict.fromkeys(k for r in rows for k in r))
    write_csv(out_dir / "episodes.csv", [{c: r.get(c, "") for c in columns} for r in rows])
    write_csv(out_dir / "summary.csv", summary)
    if grid:  # every grid gets its plot: a numeric key on the x axis if there is one, else the first key
        numeric = [k for k in grid if all(_is_number(v) for v in scenario.sweep.grid[k])]
        x_key = (numeric or grid)[0]
        series = next((k for k in grid if k != x_key), None)
        y_keys = list(task_class(scenario.scenario.task).sweep_plot_keys)
        plot_sweep(out_dir / "sweep.png", summary, x_key, series, y_keys)
    write_sweep_report(out_dir, scenario.name, summary, grid, phase_rows(summary, grid, phase_order(scenario.scenario.task)))
    return summary


# Metrics known only for successful episodes: a mean of them would compare different episode sets, so the
# summary gives the censored-time statistics (time_to_handover_*) instead.
_SUCCESS_ONLY = ("time_to_handover_s", "time_to_goal_s", "handover_after_hand_arrived_s", "release_time_s",
                 "time_to_transfer_s")
_NOT_METRICS = ("seed", "steps")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)


def _summarise(overrides: dict, cells: list[dict], scenario: Scenario) -> dict:
    """One summary row: n, rates with Wilson intervals, censored times, every metric's mean and interval."""
    row: dict[str, Any] = {**overrides, "n": len(cells)}
    outcomes = [c["outcome"] for c in cells if "outcome" in c]  # a grid over scenario.task mixes tasks
    if outcomes:
        for name, count in [("success_rate", outcomes.count("success"))] + \
                [(f"failure_rate.{cause}", outcomes.count(cause)) for cause in FAILURES]:
            rate, low, high = wilson_ci(count, len(outcomes))
            row.update({name: rate, f"{name}_ci95_low": low, f"{name}_ci95_high": high})
        event = task_class(scenario.scenario.task).event_time  # e.g. "time_to_handover"
        times = censored_times([c.get(f"{event}_s") for c in cells if "outcome" in c], scenario.handover.timeout_s)
        row.update({f"{event}_km_median_s": times["km_median"], f"{event}_rmst_s": times["rmst"],
                    f"{event}_rmst_ci95_low": times["rmst_ci95_low"], f"{event}_rmst_ci95_high": times["rmst_ci95_high"]})
    keys = [k for k in dict.fromkeys(k for c in cells for k in c)
            if k not in _NOT_METRICS and k not in _SUCCESS_ONLY and k not in overrides
            and any(_is_number(c.get(k)) for c in cells)]
    for key in keys:
        mean, low, high, n = mean_ci([float(c[key]) for c in cells if _is_number(c.get(key))])
        row.update({f"{key}_mean": mean, f"{key}_ci95_low": low, f"{key}_ci95_high": high})
        if n != len(cells):
            row[f"{key}_n"] = n
    return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in row.items()}


def _metric(label: str, name: str) -> tuple[str, str, str]:
    """A table column of a per-episode metric: its mean, with the interval named after the metric."""
    return label, f"{name}_mean", name


# (label, value column, interval prefix: "<prefix>_ci95_low" / "_high"; None: no interval)
_TABLE_METRICS = {
    "handover": [("success", "success_rate", "success_rate"),
                 *((cause, f"failure_rate.{cause}", f"failure_rate.{cause}") for cause in ("drop", "timeout", "contact")),
                 ("handover RMST [s]", "time_to_handover_rmst_s", "time_to_handover_rmst"),
                 ("handover KM median [s]", "time_to_handover_km_median_s", None),
                 _metric("success time, restricted [s]", "time_to_success_restricted_s"),
                 _metric("min robot–human [m]", "min_robot_human_distance_m"),
                 _metric("SSM violation [s]", "ssm_violation_s"),
                 _metric("object strikes [steps]", "pre_approach_object_contact_steps"),
                 _metric("MPJPE 400 ms [mm]", "forecast_mm.400"), _metric("hand 400 ms [mm]", "hand_forecast_mm.400")],
    "handover_to_human": [("success", "success_rate", "success_rate"),
                          *((cause, f"failure_rate.{cause}", f"failure_rate.{cause}") for cause in ("missed", "contact")),
                          ("transfer RMST [s]", "time_to_transfer_rmst_s", "time_to_transfer_rmst"),
                          _metric("transfer time, restricted [s]", "time_to_transfer_restricted_s"),
                          _metric("miss distance [m]", "miss_distance_m"),
                          _metric("min robot–human [m]", "min_robot_human_distance_m"),
                          _metric("speed near human [m/s]", "max_robot_speed_near_human_mps"),
                          _metric("MPJPE 400 ms [mm]", "forecast_mm.400"),
                          _metric("hand 400 ms [mm]", "hand_forecast_mm.400")],
    "teleop": [_metric("error [m]", "tracking_error_mean_m"), _metric("p95 [m]", "tracking_error_p95_m"),
               _metric("root-relative [m]", "tracking_error_root_relative_mean_m"),
               _metric("root-relative p95 [m]", "tracking_error_root_relative_p95_m"),
               _metric("residual lag [s]", "residual_lag_s"), _metric("MPJPE 400 ms [mm]", "forecast_mm.400")],
}


def summary_markdown(summary: list[dict], task: str, grid: list[str]) -> str:
    """A Markdown table of a sweep's summary: the grid values, n, and the main metrics as
    ``mean [ci95 low, ci95 high]`` (rates with their Wilson interval, the restricted mean time with its)."""
    columns = _TABLE_METRICS[task]
    lines = ["| " + " | ".join([*grid, "n", *(label for label, _, _ in columns)]) + " |",
             "|" + "---|" * (len(grid) + 1 + len(columns))]
    for row in summary:
        cells = [str(row.get(k, "")) for k in grid] + [str(row["n"])]
        for _, key, interval in columns:
            value = row.get(key)
            low, high = (row.get(f"{interval}_ci95_{end}") for end in ("low", "high")) if interval else (None, None)
            if not _is_number(value):  # absent from these cells (or not a number)
                cells.append("—" if value in (None, "") else str(value))
                continue
            interval = f" [{low:.3g}, {high:.3g}]" if _is_number(low) and _is_number(high) else ""
            cells.append(f"{value:.3g}{interval}")
        lines.append("| " + " | ".join(cells) + " |")
    phases = phase_markdown(summary, grid, phase_order(task))
    return "\n".join(lines) + (f"\n\nWhere the time goes (seconds per policy phase, mean [95 %]):\n\n{phases}"
                               if phases else "")


def phase_order(task: str) -> tuple[str, ...]:
    """The built-in policy's phases of ``task`` in the order it goes through them (a plug-in's come
    alphabetically)."""
    return getattr(getattr(task_class(task), "default_policy", None), "PHASES", ())


def phase_rows(summary: Sequence[dict], grid: Sequence[str], order: Sequence[str] = ()) -> list[dict]:
    """Per grid point, the mean seconds an episode spent in each policy phase (``phase_s.<phase>_mean``) as
    "mean [95 % interval]": where a predictor wins or loses time. The phases in ``order`` first (the policy's
    own order), then any others. Empty when the policy reports no phases."""
    keys = dict.fromkeys(k for row in summary for k in row)
    found = [m.group(1) for k in keys if (m := re.fullmatch(r"phase_s\.(.+)_mean", k))]
    phases = [p for p in order if p in found] + sorted(set(found) - set(order))
    if not phases:
        return []
    rows = []
    for row in summary:
        cells = {**{k: row.get(k, "") for k in grid}, "n": row["n"]}
        for phase in phases:
            mean, low, high = (row.get(f"phase_s.{phase}_{end}") for end in ("mean", "ci95_low", "ci95_high"))
            cells[phase] = f"{mean:.2f} [{low:.2f}, {high:.2f}]" if all(map(_is_number, (mean, low, high))) else "—"
        rows.append(cells)
    return rows


def phase_markdown(summary: Sequence[dict], grid: Sequence[str], order: Sequence[str] = ()) -> str:
    """:func:`phase_rows` as a Markdown table (``""`` when the policy reports no phases)."""
    rows = phase_rows(summary, grid, order)
    if not rows:
        return ""
    lines = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    return "\n".join(lines + ["| " + " | ".join(str(v) for v in r.values()) + " |" for r in rows])


# --- paired comparisons ---------------------------------------------------------------------------------


def compare_sweep(out_dir: str | Path, baseline: str | None = None, *, against: str | Path | None = None,
                  seeds: int | None = None) -> dict:
    """Paired-by-seed differences in a finished sweep's episodes: every predictor against the predictor
    ``baseline`` of the same sweep, or (``against``) every predictor against the same predictor in another
    sweep (another robot, scenario or code version), on the seeds both ran.

    ``out_dir`` and ``against`` are sweep folders or their episodes.csv files; ``seeds`` keeps seeds 0 …
    seeds − 1 only (to pair with a sweep that ran fewer). Episodes are paired when they
    share the seed and every other grid value; a predictor is keyed by its name, followed by
    ``@section.key=value`` for the other grid values when the grid has more than the predictor.
    Returns ``{"baseline", "episodes", "metrics": {metric: {predictor: {"diff_mean", "ci95": [lo, hi], "n",
    "lower", "higher"}}}}``.
    """
    if (baseline is None) == (against is None):
        raise ValueError("compare against either a predictor of the sweep (--baseline) or another sweep (--against)")
    path, rows = _episode_rows(out_dir, seeds)
    if against is None:
        names = sorted({r["predictor"] for r in rows})
        if baseline not in names:
            raise ValueError(f"--baseline {baseline!r} is not in {path}; its predictors: {', '.join(names)}")
        base_path, base_rows = path, rows
    else:
        base_path, base_rows = _episode_rows(against, seeds)
    context_keys = [k for k in rows[0] if "." in k and k.split(".")[0] in SECTIONS and k not in _FIXED
                    and k != "predictor.name" and (against is None or k in base_rows[0])]
    metrics = [k for k in rows[0] if k not in _FIXED and k not in context_keys and k not in _NOT_METRICS
               and k not in _SUCCESS_ONLY and k in base_rows[0] and any(_number(r[k]) is not None for r in rows)]

    def by_key(table: list[dict]) -> dict[tuple, dict[int, dict]]:
        grouped: dict[tuple, dict[int, dict]] = {}
        for r in table:
            grouped.setdefault((r["predictor"], *(r.get(k, "") for k in context_keys)), {})[int(r["seed"])] = r
        return grouped

    episodes, base_episodes = by_key(rows), by_key(base_rows)
    result: dict[str, dict] = {}
    for metric in (["success"] if "success" in rows[0] else []) + metrics:
        table = {}
        for (name, *context), runs in sorted(episodes.items()):
            if name == baseline:
                continue
            base = base_episodes.get((baseline or name, *context), {})
            label = name + "".join(f" @{k}={v}" for k, v in zip(context_keys, context))
            table[label] = paired_diff({s: _number(e[metric]) for s, e in runs.items()},
                                       {s: _number(e[metric]) for s, e in base.items()})
        result[metric] = table
    return {"baseline": baseline or f"the same predictor in {base_path}", "episodes": str(path),
            "metrics": result}


_FIXED = {"seed", "predictor", "predictor.name", "scenario", "task", "outcome", "first_contact"}


def _episode_rows(sweep: str | Path, seeds: int | None = None) -> tuple[Path, list[dict]]:
    """A finished sweep's episodes (its folder or its episodes.csv), seeds below ``seeds`` only when given:
    (the file, its rows)."""
    import csv
    import io

    from unimask.fileio import read_text

    path = Path(sweep)
    path = path / "episodes.csv" if path.is_dir() or path.suffix != ".csv" else path
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file; run `unimask-sim sweep` into {path.parent} first")
    rows = list(csv.DictReader(io.StringIO(read_text(path, "CSV file"), newline="")))
    missing = [c for c in ("predictor", "seed") if not rows or c not in rows[0]]
    if missing:
        raise ValueError(f"{path}: no episodes with column(s) {', '.join(missing)}; expected the episodes.csv "
                         "of `unimask-sim sweep`")
    if seeds is not None:
        rows = [r for r in rows if int(r["seed"]) < seeds]
    return path, rows


def _number(text: str) -> float | None:
    """A CSV cell as a number (True/False as 1/0), None when empty or not numeric."""
    if text in ("True", "False"):
        return float(text == "True")
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if np.isfinite(value) else None
