"""``report.html`` for a run or a sweep folder: one self-contained page (figures embedded, no server, no
network) with the metrics, the figures, the video if recorded, the resolved scenario and the exact command.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from pathlib import Path

from sim.metric_glossary import GROUPS, describe
from sim.report import write_text

__all__ = ["write_run_report", "write_sweep_report"]

_STYLE = """body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1100px;color:#222}
table{border-collapse:collapse;font-size:13px;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;
text-align:right}th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
pre{background:#f7f7f7;padding:.6em;overflow-x:auto;font-size:12px}img{max-width:100%;margin:.3em 0}
.outcome{font-size:1.3em}"""


def _page(title: str, body: list[str]) -> str:
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>{''.join(body)}</body></html>\n")


def _figure(path: Path) -> str:
    if not path.is_file():
        return ""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f"<h3>{html.escape(path.name)}</h3><img alt='{html.escape(path.name)}' src='data:image/png;base64,{data}'>"


def _table(rows: Sequence[dict], columns: Sequence[str]) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    cells = ("".join(f"<td>{html.escape(_fmt(r.get(c, '')))}</td>" for c in columns) for r in rows)
    return f"<table><tr>{head}</tr>{''.join(f'<tr>{c}</tr>' for c in cells)}</table>"


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (dict, list)):
        return json.dumps(value)
    return str(value)


def _provenance(out_dir: Path) -> list[str]:
    parts = []
    command = out_dir / "command.txt"
    if command.is_file():
        parts.append(f"<h2>Command</h2><pre>{html.escape(command.read_text().strip())}</pre>")
    scenario = out_dir / "scenario.toml"
    if scenario.is_file():
        parts.append(f"<h2>Scenario (resolved)</h2><pre>{html.escape(scenario.read_text())}</pre>")
    return parts


def _grouped_metrics(metrics: dict) -> list[str]:
    """The run's metrics as one table per question (outcome, time, safety, forecast, ...), each with what it
    means (:mod:`sim.metric_glossary`)."""
    groups: dict[str, list[dict]] = {g: [] for g in GROUPS}
    for name, value in sorted(metrics.items()):
        if name != "versions":
            group, meaning = describe(name)
            groups[group].append({"metric": name, "value": value, "meaning": meaning})
    return [f"<h3>{html.escape(group)}</h3>" + _table(rows, ["metric", "value", "meaning"])
            for group, rows in groups.items() if rows]


def _video(path: Path) -> str:
    """The run's video, embedded (so the page stands alone) up to 25 MB, linked beyond."""
    if not path.is_file():
        return ""
    if path.stat().st_size > 25e6:
        return f"<h2>Video</h2><video controls width='640' src='{html.escape(path.name)}'></video>"
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f"<h2>Video</h2><video controls width='640' src='data:video/mp4;base64,{data}'></video>"


def write_run_report(out_dir: str | Path, metrics: dict) -> Path:
    """``out_dir/report.html`` from the run's metrics and the files beside it."""
    out_dir = Path(out_dir)
    body = [f"<p class='outcome'>outcome: <b>{html.escape(str(metrics.get('outcome', '-')))}</b></p>"
            if "outcome" in metrics else "",
            f"<p>predictor <b>{html.escape(str(metrics.get('predictor')))}</b>, seed {metrics.get('seed')}</p>",
            "<h2>Metrics</h2>", *_grouped_metrics(metrics)]
    body.append(_video(out_dir / "video.mp4"))
    body += [_figure(out_dir / name) for name in ("handover.png", "error_over_time.png", "error_vs_horizon.png")]
    body += _provenance(out_dir)
    body.append(f"<h2>Versions</h2><pre>{html.escape(json.dumps(metrics.get('versions', {}), indent=1))}</pre>")
    path = out_dir / "report.html"
    write_text(path, _page(f"{metrics.get('scenario', 'run')} · seed {metrics.get('seed', '')}", body))
    return path


_SUMMARY_SUFFIXES = ("_ci95_low", "_ci95_high", "_mean", "_n", "_km_median_s", "_rmst_s")


def _metric_of(column: str) -> str:
    """The metric a summary column is about: ``forecast_mm.400_ci95_low`` → ``forecast_mm.400``."""
    for suffix in _SUMMARY_SUFFIXES:
        if column.endswith(suffix):
            column = column[: -len(suffix)]
            break
    return {"success_rate": "success", "time_to_handover_rmst": "time_to_handover_s",
            "time_to_transfer_rmst": "time_to_transfer_s", "time_to_handover": "time_to_handover_s",
            "time_to_transfer": "time_to_transfer_s"}.get(column, column.replace("failure_rate.", "outcome."))


def _grouped_summary(summary: Sequence[dict], grid: Sequence[str]) -> list[str]:
    """The summary table split by question, each table with the grid values and n, then what its metrics
    mean."""
    columns = [c for c in dict.fromkeys(k for row in summary for k in row) if c not in grid and c != "n"]
    groups: dict[str, list[str]] = {g: [] for g in GROUPS}
    for column in columns:
        groups[describe(_metric_of(column))[0]].append(column)
    parts = []
    for group, shown in groups.items():
        if not shown:
            continue
        metrics = dict.fromkeys(_metric_of(c) for c in shown)
        meanings = "".join(f"<li><code>{html.escape(m)}</code>: {html.escape(describe(m)[1])}</li>"
                           for m in metrics if describe(m)[1])
        parts.append(f"<h3>{html.escape(group)}</h3>" + _table(summary, [*grid, "n", *shown]) +
                     (f"<ul>{meanings}</ul>" if meanings else ""))
    return parts


def write_sweep_report(out_dir: str | Path, name: str, summary: Sequence[dict], grid: Sequence[str],
                       phases: Sequence[dict] = ()) -> Path:
    """``out_dir/report.html``: the summary table (every metric with its interval columns), where the time
    goes (``phases``: per grid point, seconds per policy phase, :func:`sim.sweep_report.phase_rows`), the sweep
    plot, the comparison if ``compare.json`` is there, and the provenance."""
    out_dir = Path(out_dir)
    body = [f"<p>{len(summary)} grid points, {sum(int(r.get('n', 0)) for r in summary)} episodes; per-episode rows "
            "in <a href='episodes.csv'>episodes.csv</a>, the summary in <a href='summary.csv'>summary.csv</a>.</p>",
            "<h2>Summary</h2><p>Per grid point: n episodes; <i>X</i>_mean with its 95 % bootstrap interval "
            "(<i>X</i>_ci95_low, _high) for each per-episode metric; rates with Wilson intervals; the time to the "
            "task's event as a censored time (failures count as not yet at the timeout): its Kaplan–Meier "
            "median and its restricted mean (RMST, the mean time up to the timeout). Grouped by the question "
            "each answers; each metric's meaning below its table.</p>", *_grouped_summary(summary, grid)]
    if phases:
        body += ["<h2>Where the time goes</h2><p>Seconds an episode spent in each phase of the robot's policy, "
                 "mean [95 % interval], per grid point: a predictor that hands over sooner shows which phase it "
                 "shortens (for example less waiting because it sets off earlier).</p>",
                 _table(phases, list(phases[0]))]
    body.append(_figure(out_dir / "sweep.png"))
    compare = out_dir / "compare.json"
    if compare.is_file():
        body.append(f"<h2>Paired comparison</h2><pre>{html.escape(compare.read_text())}</pre>")
    body += _provenance(out_dir)
    path = out_dir / "report.html"
    write_text(path, _page(f"sweep {name}", body))
    return path
