"""``report.html`` for a run or a sweep folder: one self-contained page (figures embedded, no server, no
network) with the metrics, the figures, the video if recorded, the resolved scenario and the exact command.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from pathlib import Path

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


def write_run_report(out_dir: str | Path, metrics: dict) -> Path:
    """``out_dir/report.html`` from the run's metrics and the files beside it."""
    out_dir = Path(out_dir)
    flat = [{"metric": k, "value": v} for k, v in sorted(metrics.items()) if k != "versions"]
    body = [f"<p class='outcome'>outcome: <b>{html.escape(str(metrics.get('outcome', '-')))}</b></p>"
            if "outcome" in metrics else "",
            f"<p>predictor <b>{html.escape(str(metrics.get('predictor')))}</b>, seed {metrics.get('seed')}</p>",
            "<h2>Metrics</h2>", _table(flat, ["metric", "value"])]
    body += [_figure(out_dir / name) for name in ("handover.png", "error_over_time.png", "error_vs_horizon.png")]
    if (out_dir / "video.mp4").is_file():
        body.append("<h2>Video</h2><video controls width='640' src='video.mp4'></video>")
    body += _provenance(out_dir)
    body.append(f"<h2>Versions</h2><pre>{html.escape(json.dumps(metrics.get('versions', {}), indent=1))}</pre>")
    path = out_dir / "report.html"
    write_text(path, _page(f"{metrics.get('scenario', 'run')} · seed {metrics.get('seed', '')}", body))
    return path


def write_sweep_report(out_dir: str | Path, name: str, summary: Sequence[dict], grid: Sequence[str],
                       phases: Sequence[dict] = ()) -> Path:
    """``out_dir/report.html``: the summary table (every metric with its interval columns), where the time
    goes (``phases``: per grid point, seconds per policy phase, :func:`sim.sweep_report.phase_rows`), the sweep
    plot, the comparison if ``compare.json`` is there, and the provenance."""
    out_dir = Path(out_dir)
    columns = list(dict.fromkeys(k for row in summary for k in row))
    shown = [*grid, "n", *[c for c in columns if c not in grid and c != "n"]]
    body = [f"<p>{len(summary)} grid points, {sum(int(r.get('n', 0)) for r in summary)} episodes; per-episode rows "
            "in <a href='episodes.csv'>episodes.csv</a>, the summary in <a href='summary.csv'>summary.csv</a>.</p>",
            "<h2>Summary (means with 95 % intervals, rates with Wilson intervals)</h2>", _table(summary, shown)]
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
