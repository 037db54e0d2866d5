"""Sweeps of a scenario: ``unimask-sim sweep``.

A sweep runs each (grid point, seed) cell as an independent run (:func:`sim.runner.run_scenario`) in
``DIR/cells/<cell>/``, in parallel processes (or on Ray; ``batch`` steps several seeds of a grid point
together, :func:`sim.runner.run_scenarios`), skips cells whose ``metrics.json`` exists and
reads back as a JSON table (so a killed sweep resumes; a corrupt one is reported by path and run again), then
aggregates ``DIR/episodes.csv``, ``DIR/summary.csv`` and ``DIR/sweep.png`` (:mod:`sim.sweep_report`).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

from sim.plugins import plugin_blame
from sim.runner import run_scenario, run_scenarios
from sim.scenario import parse_scenario, scenario_toml, sweep_cells
from sim.sweep_report import aggregate_sweep, cell_name, read_cell

__all__ = ["run_sweep", "check_resumable"]

GRID_CELL = "[sweep.grid] cell"  # what a cell's error is blamed on: the grid's values, not --set


def _run_cells(data: dict, source: str, overrides: dict, seeds: list[int], out_dirs: list[str],
               data_root: str | None) -> list[dict]:
    """One job: the cells of one grid point for ``seeds``, one episode alone or several stepped together."""
    import torch

    torch.set_num_threads(1)  # one process per core
    scenario, _ = parse_scenario(data, source, overrides, GRID_CELL)
    try:
        if len(seeds) == 1:
            return [run_scenario(scenario, seeds[0], out_dirs[0], data_root=data_root, progress=False)]
        return run_scenarios(scenario, seeds, out_dirs, data_root=data_root)
    except Exception as exc:  # in a worker process: its traceback does not reach the command line
        blame = plugin_blame(exc)
        if blame is None:
            raise
        raise ValueError(f"{', '.join(out_dirs)}: {blame}") from None


def _jobs(data: dict, source: str, todo: list[tuple[dict, int]], out_dir: Path, batch: int,
          data_root: str | None) -> list[tuple]:
    """The cells still to run as jobs: up to ``batch`` seeds of one grid point each (they share a predictor)."""
    points: dict[str, tuple[dict, list[int]]] = {}
    for overrides, seed in todo:
        points.setdefault(repr(sorted(overrides.items())), (overrides, []))[1].append(seed)
    jobs = []
    for overrides, seeds in points.values():
        for k in range(0, len(seeds), batch):
            chunk = seeds[k:k + batch]
            jobs.append((data, source, overrides, chunk, [str(out_dir / "cells" / cell_name(overrides, s)) for s in chunk],
                         data_root))
    return jobs


def run_sweep(data: dict, source: str, out_dir: str | Path, *, workers: int = 1, backend: str = "process",
              data_root: str | Path | None = None, on_cell: Callable[[str], None] | None = None,
              batch: int = 1) -> list[dict]:
    """Run every cell not yet finished, then aggregate; returns the summary rows.

    ``batch`` > 1 steps up to that many seeds of a grid point together in one process, with one batched
    predictor call per control step (:func:`sim.runner.run_scenarios`): faster where the predictor is a
    checkpoint, and each episode equals its single run only up to the batched arithmetic's rounding."""
    from tqdm import tqdm

    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    scenario, _ = parse_scenario(data, source)
    cells = sweep_cells(scenario)
    out_dir = Path(out_dir)
    todo = check_resumable(data, source, out_dir)
    root = None if data_root is None else str(data_root)
    jobs = _jobs(data, source, todo, out_dir, batch, root)
    # In a log, a bar's carriage returns would run into an error's line: plain lines there instead.
    bar = (tqdm(total=len(cells), initial=len(cells) - len(todo), desc=f"sweep {scenario.name}", unit="cell")
           if sys.stderr.isatty() else _ProgressLines(f"sweep {scenario.name}", len(cells), len(cells) - len(todo)))
    if backend == "ray":
        _run_ray(jobs, workers, bar, on_cell)
    elif workers <= 1:
        for job in jobs:
            _run_cells(*job)
            _done(bar, on_cell, job)
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(_run_cells, *job): job for job in jobs}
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
        cell_scenario, _ = parse_scenario(data, source, overrides, GRID_CELL)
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


class _ProgressLines:
    """A sweep's progress for a log (stderr not a terminal): one line per tenth of its cells."""

    def __init__(self, name: str, total: int, done: int) -> None:
        self.name, self.total, self.done, self.start = name, total, done, time.monotonic()

    def update(self, cells: int) -> None:
        tenth = max(1, self.total // 10)
        before, self.done = self.done, self.done + cells
        if self.done // tenth > before // tenth or self.done == self.total:
            print(f"{self.name}: {self.done}/{self.total} cells, {time.monotonic() - self.start:.0f} s",
                  file=sys.stderr, flush=True)

    def close(self) -> None:
        pass


def _done(bar, on_cell, job) -> None:
    bar.update(len(job[4]))
    if on_cell is not None:
        for cell in job[4]:
            on_cell(cell)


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
        remote = ray.remote(num_cpus=1)(_run_cells)
        pending = {remote.remote(*job): job for job in jobs}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            ray.get(ready[0])
            _done(bar, on_cell, pending.pop(ready[0]))
    finally:
        if started:
            ray.shutdown()
