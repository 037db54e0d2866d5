"""Headless single runs of a scenario: ``unimask-sim run``.

A run writes into its folder: ``metrics.json`` (task metrics, scenario, seed, predictor, versions;
byte-identical for the same scenario and seed), ``steps.csv`` (one row per control step: truth of every
joint, observation mask, prediction errors, robot state), ``timing.json`` (wall-clock cost per step),
``error_over_time.png``, ``error_vs_horizon.png`` and with ``video`` ``video.mp4``.

A run writes ``metrics.json`` last (atomically, as every file): it is the run's completion marker, so a
folder with it holds every other output. Sweeps of runs: :mod:`sim.sweep`; their aggregation and paired
comparisons: :mod:`sim.sweep_report`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from sim.html_report import write_run_report
from sim.occlusion import limb_groups
from sim.plots import plot_run
from sim.report import VideoWriter, versions, write_csv, write_json, write_text
from sim.scenario import Scenario, build_task, scenario_toml
from sim.tasks.perceiver import perceive_together

__all__ = ["run_episodes", "run_scenario", "run_scenarios", "summary_table"]

_HORIZON_COLUMN_MS = 400  # the per-step forecast error column of steps.csv


def run_scenario(scenario: Scenario, seed: int, out_dir: str | Path, *, video: bool = False,
                 data_root: str | Path | None = None, progress: bool = True) -> dict:
    """Run one episode of ``scenario`` with ``seed`` and write its outputs into ``out_dir``; returns the metrics."""
    from tqdm import tqdm

    out_dir = Path(out_dir)
    task = build_task(scenario, seed, data_root)
    _write_scenario(out_dir, scenario, seed)
    cameras = task.perceiver.cameras.cameras if task.perceiver.cameras is not None else ()
    writer = VideoWriter(out_dir / "video.mp4", task.model, fps=task.control_hz, views=cameras) if video else None
    bar = tqdm(total=task.steps_total, desc=f"{scenario.name} seed {seed}", unit="step", disable=not progress,
               leave=False)

    def show(_: int, record) -> None:
        if writer is not None:
            p = record.percept
            writer.add_frame(task.data, p.now, forecast_shown(task, p), truth=p.truth, seen_by=p.seen_by,
                             caption=_caption(task, record))
        bar.update(1)

    try:
        (records,) = run_episodes([task], on_step=show)
    except BaseException:
        if writer is not None:
            writer.discard()  # no half-written temporary video left behind
        raise
    finally:
        bar.close()  # an error mid-episode leaves no half-drawn bar on the terminal line
    return _write_run(out_dir, scenario, seed, task, records, writer)


def run_scenarios(scenario: Scenario, seeds: list[int], out_dirs: list[str | Path], *,
                  data_root: str | Path | None = None) -> list[dict]:
    """Episodes of ``scenario`` for several seeds stepped together, with one batched predictor call per control
    step (:func:`run_episodes`); each writes what :func:`run_scenario` writes (no video) into its folder."""
    tasks = [build_task(scenario, seed, data_root) for seed in seeds]
    for out_dir, seed in zip(out_dirs, seeds):
        _write_scenario(Path(out_dir), scenario, seed)
    return [_write_run(Path(out_dir), scenario, seed, task, records, None)
            for out_dir, seed, task, records in zip(out_dirs, seeds, tasks, run_episodes(tasks))]


def run_episodes(tasks: list, on_step: Callable[[int, Any], None] | None = None) -> list[list]:
    """Step every task until it is done; returns each task's step records.

    The tasks perceive together (:func:`~sim.tasks.perceiver.perceive_together`: one batched predictor call
    when their predictors are one checkpoint or baseline), then each plans and steps its physics alone. One
    task is exactly ``task.step()`` repeated; several give each task's episode up to the batched arithmetic's
    rounding (about 1e-6 m in a prediction), which a closed loop can amplify. ``on_step(i, record)`` is
    called after each step of task ``i``.
    """
    records: list[list] = [[] for _ in tasks]
    while live := [i for i, task in enumerate(tasks) if not task.done]:
        for i, percept in zip(live, perceive_together([tasks[i] for i in live])):
            record = tasks[i].step(percept)
            records[i].append(record)
            if on_step is not None:
                on_step(i, record)
    return records


def _write_scenario(out_dir: Path, scenario: Scenario, seed: int) -> None:
    write_text(out_dir / "scenario.toml", scenario_toml(scenario, seed, "this episode's scenario, every default "
                                                        "explicit: unimask-sim run scenario.toml repeats it"))


def _write_run(out_dir: Path, scenario: Scenario, seed: int, task, records: list, writer) -> dict:
    """An episode's outputs, ``metrics.json`` last (atomically: the completion marker of a sweep cell)."""
    metrics = {"scenario": scenario.name, "task": scenario.scenario.task, "seed": seed,
               "predictor": scenario.predictor.name, "versions": versions(), **task.metrics()}
    rows = _step_rows(task, records)
    (out_dir / "metrics.json").unlink(missing_ok=True)  # an earlier run's marker must not vouch for these files
    write_csv(out_dir / "steps.csv", rows)
    plan_ms = [r.plan_ms for r in records]
    predictor_ms = [r.percept.predictor_ms for r in records]
    write_json(out_dir / "timing.json", _timing(plan_ms, predictor_ms, task.control_hz))
    plot_run(out_dir, rows, metrics)
    if writer is not None:
        writer.close()
    write_run_report(out_dir, metrics)
    write_json(out_dir / "metrics.json", metrics)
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


_SUMMARY_KEYS = {
    "handover": ("outcome", "object_shape", "object_mass_kg", "time_to_handover_s", "time_to_goal_s",
                 "min_robot_human_distance_m", "max_robot_speed_near_human_mps", "ssm_violation_s",
                 "pre_approach_object_contact_steps", "episode_s"),
    "handover_to_human": ("outcome", "time_to_transfer_s", "miss_distance_m", "min_robot_human_distance_m",
                          "max_robot_speed_near_human_mps", "ssm_violation_s", "hand_gripper_contact_steps",
                          "episode_s"),
    "teleop": ("tracking_error_mean_m", "tracking_error_p95_m", "tracking_error_root_relative_mean_m",
               "tracking_error_root_relative_p95_m", "residual_lag_s", "latency_s", "warmup_s", "episode_s"),
}


def summary_table(metrics: dict) -> str:
    """A few lines that say how the run went."""
    lines = [f"{metrics['scenario']} · task {metrics['task']} · seed {metrics['seed']} · predictor {metrics['predictor']}"]
    keys = _SUMMARY_KEYS[metrics["task"]]
    def show(value):
        return f"{value:.4g}" if isinstance(value, float) else value

    lines += [f"  {k:<34} {show(metrics.get(k))}" for k in keys]
    lines.append(f"  {'reconstruction_mm':<34} {show(metrics.get('reconstruction_mm'))}")
    forecast = metrics.get("forecast_mm", {})
    lines.append(f"  {'forecast_mm (80…1000 ms)':<34} " + " ".join(f"{show(v)}" for v in forecast.values()))
    return "\n".join(lines)
