"""Headless runs and sweeps of scenarios: ``unimask-sim run`` and ``unimask-sim sweep``.

A run writes into its folder: ``metrics.json`` (task metrics, scenario, seed, predictor, versions;
byte-identical for the same scenario and seed), ``steps.csv`` (one row per control step: truth of every
joint, observation mask, prediction errors, robot state), ``timing.json`` (wall-clock cost per step),
``error_over_time.png``, ``error_vs_horizon.png`` and with ``video`` ``video.mp4``.

A sweep runs each (grid point, seed) cell as an independent run in ``DIR/cells/<cell>/``, in parallel
processes (or on Ray), skips cells whose ``metrics.json`` exists (so a killed sweep resumes), then
aggregates ``DIR/sweep.csv`` (one row per cell), ``DIR/summary.csv`` (means over seeds per grid point,
with success and failure rates for the handover) and ``DIR/sweep.png``.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from sim.report import VideoWriter, plot_run, plot_sweep, versions, write_csv, write_json
from sim.scenario import Scenario, build_task, parse_scenario, sweep_cells

__all__ = ["run_scenario", "run_sweep", "summary_table", "cell_name"]

_HORIZON_COLUMN_MS = 400  # the per-step forecast error column of steps.csv


def run_scenario(scenario: Scenario, seed: int, out_dir: str | Path, *, video: bool = False,
                 data_root: str | Path | None = None, progress: bool = True) -> dict:
    """Run one episode of ``scenario`` with ``seed`` and write its outputs into ``out_dir``; returns the metrics."""
    from tqdm import tqdm

    out_dir = Path(out_dir)
    task = build_task(scenario, seed, data_root)
    is_handover = scenario.scenario.task == "handover"
    total = int(round(scenario.handover.timeout_s * task.control_hz)) if is_handover else task.steps_total
    writer = VideoWriter(out_dir / "video.mp4", task.model, fps=task.control_hz) if video else None
    records, plan_ms, predictor_ms = [], [], []
    bar = tqdm(total=total, desc=f"{scenario.name} seed {seed}", unit="step", disable=not progress, leave=False)
    while not task.done:
        record = task.step()
        records.append(record)
        plan_ms.append(record.plan_ms)
        predictor_ms.append(record.percept.predictor_ms)
        if writer is not None:
            writer.add_frame(task.data, record.percept.now, _ahead(task, record.percept))
        bar.update(1)
    bar.close()
    metrics = {"scenario": scenario.name, "task": scenario.scenario.task, "seed": seed,
               "predictor": scenario.predictor.name, "versions": versions(), **task.metrics()}
    rows = _step_rows(task, records)
    write_json(out_dir / "metrics.json", metrics)
    write_csv(out_dir / "steps.csv", rows)
    write_json(out_dir / "timing.json", _timing(plan_ms, predictor_ms, task.control_hz))
    error_key, label = ("recon_error_m", "reconstruction error (predicted joints)") if is_handover else \
        ("tracking_error_m", "avatar tracking error")
    plot_run(out_dir, rows, metrics, error_key, label)
    if writer is not None:
        writer.close()
    return metrics


def _ahead(task, percept) -> np.ndarray:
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
        row.update(_robot_columns(r))
        for j, name in enumerate(names):
            for axis, value in zip("xyz", p.truth[j]):
                row[f"{name}_{axis}"] = round(float(value), 6)
        rows.append(row)
    return rows


def _robot_columns(r) -> dict[str, Any]:
    if hasattr(r, "phase"):  # handover
        return {"phase": r.phase, **_xyz("ee", r.ee), **_xyz("target", r.target), **_xyz("object", r.object_true),
                "gripper_m": round(r.gripper, 6), "fingers_on_object": r.fingers_on_object,
                "human_holds": int(r.human_holds), "robot_human_contacts": r.human_contacts}
    return {"tracking_error_m": round(r.error_m, 6), **_xyz("avatar_pelvis", r.avatar_sites[0]),
            **_xyz("reference_pelvis", r.reference_sites[0])}


def _xyz(prefix: str, v: np.ndarray) -> dict[str, float]:
    return {f"{prefix}_{a}": round(float(x), 6) for a, x in zip("xyz", v)}


def _mm_to_m(value: float) -> float | str:
    return "" if value is None or not np.isfinite(value) else round(value / 1000.0, 6)


# --- summary ---------------------------------------------------------------------------------------------


def summary_table(metrics: dict) -> str:
    """A few lines that say how the run went."""
    lines = [f"{metrics['scenario']} · task {metrics['task']} · seed {metrics['seed']} · predictor {metrics['predictor']}"]
    if metrics["task"] == "handover":
        keys = ("outcome", "time_to_handover_s", "handover_after_hand_arrived_s", "min_gripper_hand_distance_m",
                "robot_human_contact_steps", "episode_s")
    else:
        keys = ("tracking_error_mean_m", "tracking_error_p95_m", "residual_lag_s", "latency_s", "episode_s")
    lines += [f"  {k:<32} {metrics.get(k)}" for k in keys]
    lines.append(f"  {'reconstruction_mm':<32} {metrics.get('reconstruction_mm')}")
    forecast = metrics.get("forecast_mm", {})
    lines.append(f"  {'forecast_mm (80…1000 ms)':<32} " + " ".join(f"{v}" for v in forecast.values()))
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
    for overrides, _ in cells:
        parse_scenario(data, source, overrides)  # every grid value checked before anything runs
    out_dir = Path(out_dir)
    todo = [(o, s) for o, s in cells if not (out_dir / "cells" / cell_name(o, s) / "metrics.json").is_file()]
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
    if started:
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


def aggregate_sweep(scenario: Scenario, out_dir: Path) -> list[dict]:
    """sweep.csv, summary.csv and sweep.png from the finished cells."""
    import json

    rows, groups = [], {}
    for overrides, seed in sweep_cells(scenario):
        path = out_dir / "cells" / cell_name(overrides, seed) / "metrics.json"
        if not path.is_file():
            continue
        flat = _flat_metrics(json.loads(path.read_text()))
        rows.append({**overrides, **flat})
        groups.setdefault(tuple(overrides.items()), []).append(flat)
    summary = [_summarise(dict(key), cells, scenario.scenario.task) for key, cells in groups.items()]
    if not rows:
        return summary
    columns = list(dict.fromkeys(k for r in rows for k in r))
    write_csv(out_dir / "sweep.csv", [{c: r.get(c, "") for c in columns} for r in rows])
    write_csv(out_dir / "summary.csv", summary)
    grid = list(scenario.sweep.grid)
    numeric = [k for k in grid if all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                      for v in scenario.sweep.grid[k])]
    if numeric:
        x_key = numeric[0]
        series = next((k for k in grid if k != x_key), None)
        y_keys = ["success_rate", "time_to_handover_s", "forecast_mm.400"] if scenario.scenario.task == "handover" \
            else ["tracking_error_mean_m", "residual_lag_s", "forecast_mm.400"]
        plot_sweep(out_dir / "sweep.png", summary, x_key, series, y_keys)
    return summary


def _summarise(overrides: dict, cells: list[dict], task: str) -> dict:
    row: dict[str, Any] = {**overrides, "seeds": len(cells)}
    if task == "handover":
        outcomes = [c["outcome"] for c in cells]
        row["success_rate"] = round(outcomes.count("success") / len(cells), 4)
        for cause in ("contact", "drop", "timeout"):
            row[f"failure_rate.{cause}"] = round(outcomes.count(cause) / len(cells), 4)
    def is_number(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    numeric = [k for k in dict.fromkeys(k for c in cells for k in c) if k != "seed"
               and any(is_number(c.get(k)) for c in cells)]
    for key in numeric:  # means over the cells that have a value (handover times: successful episodes only)
        values = [c[key] for c in cells if is_number(c.get(key))]
        row[key] = round(float(np.mean(values)), 6)
    return row
