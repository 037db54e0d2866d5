"""Headless runs and sweeps of scenarios: ``unimask-sim run`` and ``unimask-sim sweep``.

A run writes into its folder: ``metrics.json`` (task metrics, scenario, seed, predictor, versions;
byte-identical for the same scenario and seed), ``steps.csv`` (one row per control step: truth of every
joint, observation mask, prediction errors, robot state), ``timing.json`` (wall-clock cost per step),
``error_over_time.png``, ``error_vs_horizon.png`` and with ``video`` ``video.mp4``.

A run writes ``metrics.json`` last (atomically, as every file): it is the run's completion marker, so a
folder with it holds every other output. A sweep runs each (grid point, seed) cell as an independent run
in ``DIR/cells/<cell>/``, in parallel processes (or on Ray), skips cells whose ``metrics.json`` exists and
reads back as a JSON table (so a killed sweep resumes; a corrupt one is reported by path and run again), then
aggregates ``DIR/episodes.csv`` (one row per episode), ``DIR/summary.csv`` (per grid point: n, every metric's
mean with its 95 % bootstrap interval, success and failure rates with Wilson intervals, the time to handover
as a censored time: Kaplan–Meier median and restricted mean) and ``DIR/sweep.png``. :func:`compare_sweep`
pairs the episodes by seed against a baseline predictor (:mod:`sim.stats`).
"""

from __future__ import annotations

import json
import os
import re
import warnings
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from sim.html_report import write_run_report, write_sweep_report
from sim.occlusion import limb_groups
from sim.plots import plot_run, plot_sweep
from sim.report import VideoWriter, versions, write_csv, write_json, write_text
from sim.scenario import SECTIONS, Scenario, build_task, parse_scenario, scenario_toml, sweep_cells, task_class
from sim.stats import censored_times, mean_ci, paired_diff, wilson_ci
from sim.tasks.handover import OUTCOMES

FAILURES = tuple(o for o in OUTCOMES if o != "success")

__all__ = ["run_scenario", "run_sweep", "summary_table", "summary_markdown", "cell_name", "aggregate_sweep",
           "compare_sweep", "read_episodes"]

_HORIZON_COLUMN_MS = 400  # the per-step forecast error column of steps.csv


def run_scenario(scenario: Scenario, seed: int, out_dir: str | Path, *, video: bool = False,
                 data_root: str | Path | None = None, progress: bool = True) -> dict:
    """Run one episode of ``scenario`` with ``seed`` and write its outputs into ``out_dir``; returns the metrics."""
    from tqdm import tqdm

    out_dir = Path(out_dir)
    task = build_task(scenario, seed, data_root)
    write_text(out_dir / "scenario.toml", scenario_toml(scenario, seed, "this episode's scenario, every default "
                                                        "explicit: unimask-sim run scenario.toml repeats it"))
    total = task.steps_total
    cameras = task.perceiver.cameras.cameras if task.perceiver.cameras is not None else ()
    writer = VideoWriter(out_dir / "video.mp4", task.model, fps=task.control_hz, views=cameras) if video else None
    records, plan_ms, predictor_ms = [], [], []
    bar = tqdm(total=total, desc=f"{scenario.name} seed {seed}", unit="step", disable=not progress, leave=False)
    try:
        while not task.done:
            record = task.step()
            records.append(record)
            plan_ms.append(record.plan_ms)
            predictor_ms.append(record.percept.predictor_ms)
            if writer is not None:
                p = record.percept
                writer.add_frame(task.data, p.now, forecast_shown(task, p), truth=p.truth, seen_by=p.seen_by,
                                 caption=_caption(task, record))
            bar.update(1)
    except BaseException:
        if writer is not None:
            writer.discard()  # no half-written temporary video left behind
        raise
    bar.close()
    metrics = {"scenario": scenario.name, "task": scenario.scenario.task, "seed": seed,
               "predictor": scenario.predictor.name, "versions": versions(), **task.metrics()}
    rows = _step_rows(task, records)
    (out_dir / "metrics.json").unlink(missing_ok=True)  # an earlier run's marker must not vouch for these files
    write_csv(out_dir / "steps.csv", rows)
    write_json(out_dir / "timing.json", _timing(plan_ms, predictor_ms, task.control_hz))
    plot_run(out_dir, rows, metrics)
    if writer is not None:
        writer.close()
    write_run_report(out_dir, metrics)
    write_json(out_dir / "metrics.json", metrics)  # last: the completion marker of a sweep cell
    return metrics


def _caption(task, record) -> list[str]:
    """The video's overlay: time, phase, outcome so far, the limbs wholly hidden from the sensor."""
    visible = record.percept.visible
    hidden = [limb.replace("_", " ") for limb, joints in limb_groups(task.skeleton).items()
              if not visible[list(joints)].any()]
    status = task.status(record)
    return [f"t {record.percept.t:5.2f} s" + (f"   {status}" if status else ""),
            f"{100 * (1 - visible.mean()):.0f} % of joints hidden; whole limbs: {', '.join(hidden) or 'none'}",
            "ghost: cyan = now, violet = forecast"]


def forecast_shown(task, percept) -> np.ndarray:
    return percept.future[min(max(task.ghost_frames, 1), len(percept.future)) - 1]


def _timing(plan_ms: list[float], predictor_ms: list[float], control_hz: float) -> dict:
    total = np.add(plan_ms, predictor_ms)
    return {"steps": len(plan_ms), "control_period_ms": 1000.0 / control_hz,
            "predictor_ms": {"median": float(np.median(predictor_ms)), "p95": float(np.percentile(predictor_ms, 95))},
            "planning_ms": {"median": float(np.median(plan_ms)), "p95": float(np.percentile(plan_ms, 95))},
            "predictor_plus_planning_ms": {"median": float(np.median(total)), "p95": float(np.percentile(total, 95))}}


def _step_rows(task, records) -> list[dict]:
    """steps.csv rows: time, visibility, errors, robot state, then the true position of every joint."""
    recon = task.log.per_step_reconstruction_mm()
    forecast = task.log.per_step_forecast_mm(_HORIZON_COLUMN_MS)
    names = task.skeleton.joint_names
    rows = []
    for i, r in enumerate(records):
        p = r.percept
        row: dict[str, Any] = {"step": i, "t": round(p.t, 6), "obs_time": round(p.obs_time, 6),
                               "visible_fraction": round(float(p.visible.mean()), 6),
                               "mask": "".join("1" if v else "0" for v in p.visible),
                               "recon_error_m": _mm_to_m(recon[i]),
                               f"forecast_{_HORIZON_COLUMN_MS}ms_error_m": _mm_to_m(forecast[i])}
        for camera, seen in (p.seen_by or {}).items():  # what each camera saw when the frame was taken
            row[f"seen_by_{camera}"] = "".join("1" if v else "0" for v in seen)
        row.update(task.step_columns(r))
        for j, name in enumerate(names):
            for axis, value in zip("xyz", p.truth[j]):
                row[f"{name}_{axis}"] = round(float(value), 6)
        rows.append(row)
    return rows


def _mm_to_m(value: float) -> float | str:
    return "" if value is None or not np.isfinite(value) else round(value / 1000.0, 6)


# --- summary ---------------------------------------------------------------------------------------------


def summary_table(metrics: dict) -> str:
    """A few lines that say how the run went."""
    lines = [f"{metrics['scenario']} · task {metrics['task']} · seed {metrics['seed']} · predictor {metrics['predictor']}"]
    if metrics["task"] == "handover":
        keys = ("outcome", "object_shape", "object_mass_kg", "time_to_handover_s", "time_to_goal_s",
                "min_robot_human_distance_m", "max_robot_speed_near_human_mps", "ssm_violation_s",
                "pre_approach_object_contact_steps", "episode_s")
    else:
        keys = ("tracking_error_mean_m", "tracking_error_p95_m", "tracking_error_root_relative_mean_m",
                "tracking_error_root_relative_p95_m", "residual_lag_s", "latency_s", "warmup_s", "episode_s")
    def show(value):
        return f"{value:.4g}" if isinstance(value, float) else value

    lines += [f"  {k:<34} {show(metrics.get(k))}" for k in keys]
    lines.append(f"  {'reconstruction_mm':<34} {show(metrics.get('reconstruction_mm'))}")
    forecast = metrics.get("forecast_mm", {})
    lines.append(f"  {'forecast_mm (80…1000 ms)':<34} " + " ".join(f"{show(v)}" for v in forecast.values()))
    return "\n".join(lines)


# --- sweeps ------------------------------------------------------------------------------------------


def cell_name(overrides: dict[str, Any], seed: int) -> str:
    """Folder name of a sweep cell, e.g. ``burst_p=0.3__name=h36m-world/seed_0003``."""
    parts = [f"{k.split('.')[-1]}={v}" for k, v in overrides.items()]
    slug = re.sub(r"[^A-Za-z0-9_.=+-]", "_", "__".join(parts)) or "base"
    return f"{slug}/seed_{seed:04d}"


def _run_cell(data: dict, source: str, overrides: dict, seed: int, out_dir: str, data_root: str | None) -> dict:
    import torch

    torch.set_num_threads(1)  # one process per core
    scenario, _ = parse_scenario(data, source, overrides)
    return run_scenario(scenario, seed, out_dir, data_root=data_root, progress=False)


def run_sweep(data: dict, source: str, out_dir: str | Path, *, workers: int = 1, backend: str = "process",
              data_root: str | Path | None = None, on_cell: Callable[[str], None] | None = None) -> list[dict]:
    """Run every cell not yet finished, then aggregate; returns the summary rows."""
    from tqdm import tqdm

    scenario, _ = parse_scenario(data, source)
    cells = sweep_cells(scenario)
    out_dir = Path(out_dir)
    todo = check_resumable(data, source, out_dir)
    root = None if data_root is None else str(data_root)
    jobs = [(data, source, o, s, str(out_dir / "cells" / cell_name(o, s)), root) for o, s in todo]
    bar = tqdm(total=len(cells), initial=len(cells) - len(todo), desc=f"sweep {scenario.name}", unit="cell")
    if backend == "ray":
        _run_ray(jobs, workers, bar, on_cell)
    elif workers <= 1:
        for job in jobs:
            _run_cell(*job)
            _done(bar, on_cell, job)
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(_run_cell, *job): job for job in jobs}
            for future in as_completed(futures):
                future.result()
                _done(bar, on_cell, futures[future])
    bar.close()
    return aggregate_sweep(scenario, out_dir)


def check_resumable(data: dict, source: str, out_dir: str | Path) -> list[tuple[dict, int]]:
    """Check a sweep before anything runs and return its cells still to run (grid values, seed).

    Every cell's scenario is parsed (a bad grid value fails here), and a finished cell in ``out_dir`` must
    have run the scenario this sweep's cell of the same name would (``[sweep]`` aside, so adding seeds
    resumes): skipping it would mix episodes of two scenarios in one table, so that is a ValueError. Cells
    from before scenario.toml was recorded cannot be checked and are kept."""
    import tomllib

    scenario, _ = parse_scenario(data, source)
    todo = []
    for overrides, seed in sweep_cells(scenario):
        cell_scenario, _ = parse_scenario(data, source, overrides)
        cell = Path(out_dir) / "cells" / cell_name(overrides, seed)
        if read_cell(cell) is None:
            todo.append((overrides, seed))
            continue
        recorded = cell / "scenario.toml"
        if not recorded.is_file():
            continue
        expected = tomllib.loads(scenario_toml(cell_scenario, seed))
        try:
            found = tomllib.loads(recorded.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as err:
            raise ValueError(f"{recorded}: unreadable ({str(err).splitlines()[0]}); delete the cell to run it "
                             "again") from None
        difference = _first_difference({k: v for k, v in expected.items() if k != "sweep"},
                                        {k: v for k, v in found.items() if k != "sweep"})
        if difference:
            raise ValueError(f"{cell}: finished with another scenario ({difference}); sweep into a new --out, "
                             f"or delete {out_dir} to run it again")
    return todo


def _first_difference(expected: dict, found: dict, prefix: str = "") -> str:
    """The first key whose value differs between two TOML tables, described; "" when they are equal. A key
    the recorded table lacks is one added to the code since (its run had that key's default) and is skipped."""
    for key in sorted(set(expected) | set(found)):
        name = f"{prefix}{key}"
        if key not in found:
            continue
        a, b = expected.get(key), found.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            inner = _first_difference(a, b, f"{name}.")
            if inner:
                return inner
        elif a != b:
            return f"{name} is {b!r} there, {a!r} here"
    return ""


def _done(bar, on_cell, job) -> None:
    bar.update(1)
    if on_cell is not None:
        on_cell(job[4])


def _run_ray(jobs: list[tuple], workers: int, bar, on_cell) -> None:
    try:
        import ray
    except ImportError as err:
        raise ValueError("--backend ray needs Ray: pip install 'unimask-sim[ray]'") from err
    started = not ray.is_initialized()
    if started and os.environ.get("RAY_ADDRESS"):  # an existing cluster: its own CPUs, not --workers
        ray.init(address=os.environ["RAY_ADDRESS"], log_to_driver=False)
    elif started:  # a local Ray instance with --workers CPUs
        ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(_run_cell)
        pending = {remote.remote(*job): job for job in jobs}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            ray.get(ready[0])
            _done(bar, on_cell, pending.pop(ready[0]))
    finally:
        if started:
            ray.shutdown()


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
    write_sweep_report(out_dir, scenario.name, summary, grid)
    return summary


# Metrics known only for successful episodes: a mean of them would compare different episode sets, so the
# summary gives the censored-time statistics (time_to_handover_*) instead.
_SUCCESS_ONLY = ("time_to_handover_s", "time_to_goal_s", "handover_after_hand_arrived_s", "release_time_s")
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
        times = censored_times([c.get("time_to_handover_s") for c in cells if "outcome" in c],
                               scenario.handover.timeout_s)
        row.update({"time_to_handover_km_median_s": times["km_median"], "time_to_handover_rmst_s": times["rmst"],
                    "time_to_handover_rmst_ci95_low": times["rmst_ci95_low"],
                    "time_to_handover_rmst_ci95_high": times["rmst_ci95_high"]})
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
                 _metric("MPJPE 400 ms [mm]", "forecast_mm.400")],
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
    return "\n".join(lines)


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
