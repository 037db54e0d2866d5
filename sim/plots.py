"""The figures a run and a sweep write (matplotlib, headless): what happened in an episode, and how the
grid points of a sweep compare, intervals and n beside every point.

- every run: ``error_over_time.png`` (handover: reconstruction error and hidden share; teleop: the avatar's
  tracking error in all and per limb, the warm-up the metrics leave out shaded) and
  ``error_vs_horizon.png`` (the open-loop forecast error against its baseline in the same run: the same
  reconstruction held, i.e. no forecast);
- a handover: ``handover.png``, the phase timeline with the grasp, release and goal, the distances that
  decide it (gripper–object, gripper–aim, robot–human separation) and a top view of the hand, gripper
  and aim paths;
- a sweep: ``sweep.png``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sim.report import save_figure

__all__ = ["plot_run", "plot_handover", "plot_sweep"]

PHASE_COLOURS = {"wait": "0.85", "reach": "#9ecae1", "approach": "#fdd0a2", "close": "#fdae6b",
                 "carry": "#a1d99b"}
LIMBS = ("trunk", "left_arm", "right_arm", "left_leg", "right_leg")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _column(rows: Sequence[dict], key: str) -> np.ndarray:
    return np.array([np.nan if r.get(key, "") in ("", None) else r[key] for r in rows], dtype=float)


def _title(metrics: dict) -> str:
    return f"{metrics.get('scenario', '')} · seed {metrics.get('seed', '')} · {metrics.get('predictor', '')}"


def plot_run(out_dir: str | Path, rows: Sequence[dict], metrics: dict) -> list[Path]:
    """Every figure of one run (see the module docstring); returns their paths."""
    out_dir = Path(out_dir)
    handover = metrics.get("task") == "handover"
    paths = [_error_over_time(out_dir / "error_over_time.png", rows, metrics, handover)]
    if metrics.get("forecast_mm"):
        paths.append(_error_vs_horizon(out_dir / "error_vs_horizon.png", metrics))
    if handover:
        paths.append(plot_handover(out_dir / "handover.png", rows, metrics))
    return paths


def _error_over_time(path: Path, rows, metrics, handover: bool) -> Path:
    plt = _pyplot()
    t = _column(rows, "t")
    fig, ax = plt.subplots(figsize=(7, 3.2))
    if handover:
        ax.plot(t, _column(rows, "recon_error_m") * 1e3, lw=1.2, label="reconstruction error (predicted joints)")
        hidden = ax.twinx()
        hidden.fill_between(t, 0, 1 - _column(rows, "visible_fraction"), color="0.6", alpha=0.3, step="mid")
        hidden.set_ylim(0, 1)
        hidden.set_ylabel("hidden share of joints")
    else:
        ax.plot(t, _column(rows, "tracking_error_m") * 1e3, lw=1.6, color="k", label="all sites")
        for limb in LIMBS:
            if f"error_{limb}_m" in rows[0]:
                ax.plot(t, _column(rows, f"error_{limb}_m") * 1e3, lw=0.9, label=limb.replace("_", " "))
        warmup = float(metrics.get("warmup_s") or 0.0)
        if warmup > 0:
            ax.axvspan(t[0], warmup, color="0.85", zorder=0, label="warm-up (not scored)")
            scored = np.concatenate([_column(rows, k)[t >= warmup] for k in rows[0] if k.startswith(("error_",
                                                                                                   "tracking_error"))])
            if np.isfinite(scored).any():  # the start-up transient would flatten what is scored
                ax.set_ylim(0, 1.15e3 * np.nanmax(scored))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("error [mm]")
    ax.set_title(_title(metrics), fontsize=9)
    ax.legend(loc="upper left", fontsize=7, ncol=2)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def _error_vs_horizon(path: Path, metrics: dict) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(4.8, 3.2))
    for key, label, style in (("forecast_mm", f"forecast ({metrics.get('predictor', '')})", "o-"),
                              ("forecast_held_mm", "no forecast (its reconstruction held)", "s--")):
        points = sorted((int(h), v) for h, v in (metrics.get(key) or {}).items() if v is not None)
        if points:
            ax.plot(*zip(*points), style, label=label)
    ax.set_xlabel("horizon [ms]")
    ax.set_ylabel("MPJPE [mm]")
    ax.set_title("open-loop forecast error, this run", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def _events(rows, metrics) -> dict[str, float]:
    """Times [s] of the grasp (both fingers first on the object), the release and the goal, where they happened."""
    events = {}
    fingers = _column(rows, "fingers_on_object")
    if (fingers >= 2).any():
        events["grasp"] = float(_column(rows, "t")[np.argmax(fingers >= 2)])
    for name, key in (("release", "release_time_s"), ("goal", "time_to_goal_s")):
        if isinstance(metrics.get(key), (int, float)):
            events[name] = float(metrics[key])
    return events


def plot_handover(path: str | Path, rows: Sequence[dict], metrics: dict) -> Path:
    """handover.png: phase timeline + events, the deciding distances, and a top view of the paths."""
    plt = _pyplot()
    t = _column(rows, "t")
    fig = plt.figure(figsize=(11, 5.2))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.7, 1), height_ratios=(1, 2.2))
    timeline, distances, top = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[:, 1])
    _phase_timeline(timeline, t, [r["phase"] for r in rows])
    xyz = {name: np.stack([_column(rows, f"{name}_{a}") for a in "xyz"], axis=1) for name in ("ee", "object", "aim")}
    distances.plot(t, np.linalg.norm(xyz["ee"] - xyz["object"], axis=1), label="gripper – object (true)")
    distances.plot(t, np.linalg.norm(xyz["ee"] - xyz["aim"], axis=1), lw=0.9, label="gripper – aim (meeting point)")
    if "separation_m" in rows[0]:
        distances.plot(t, _column(rows, "separation_m"), color="tab:red", label="robot – human separation")
    distances.set_xlabel("time [s]")
    distances.set_ylabel("distance [m]")
    distances.set_ylim(bottom=0)
    distances.grid(alpha=0.3)
    events = _events(rows, metrics)
    for ax in (timeline, distances):
        ax.set_xlim(t[0], t[-1])
        for k, (name, when) in enumerate(events.items()):
            ax.axvline(when, color="k", lw=0.8, ls=":")
            if ax is timeline:  # labels staggered: the grasp and the release are often a fraction apart
                ax.text(when, 1.03 + 0.14 * (k % 2), name, fontsize=7, ha="center", transform=ax.get_xaxis_transform())
    distances.legend(fontsize=7, loc="upper right")
    _top_view(top, xyz, t, events)
    outcome = metrics.get("outcome", "?")
    fig.suptitle(f"{_title(metrics)} · outcome: {outcome}", fontsize=9)
    fig.tight_layout()
    save_figure(fig, Path(path))
    plt.close(fig)
    return Path(path)


def _phase_timeline(ax, t: np.ndarray, phases: list[str]) -> None:
    start = 0
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.04
    for i in range(1, len(phases) + 1):
        if i == len(phases) or phases[i] != phases[start]:
            ax.axvspan(t[start], t[i - 1] + dt, color=PHASE_COLOURS.get(phases[start], "0.7"))
            if t[i - 1] + dt - t[start] > 0.06 * (t[-1] - t[0] + dt):
                ax.text((t[start] + t[i - 1] + dt) / 2, 0.5, phases[start], ha="center", va="center", fontsize=7)
            start = i
    ax.set_yticks([])
    ax.set_ylabel("phase", fontsize=8)


def _top_view(ax, xyz: dict[str, np.ndarray], t: np.ndarray, events: dict[str, float]) -> None:
    for name, label, style in (("object", "hand / object (true)", "-"), ("ee", "gripper", "-"),
                               ("aim", "aim (meeting point)", ":")):
        ax.plot(xyz[name][:, 0], xyz[name][:, 1], style, lw=1.2, label=label)
    for (name, when), marker in zip(events.items(), "o^s"):
        i = int(np.argmin(np.abs(t - when)))
        ax.plot(*xyz["ee"][i, :2], marker, color="k", ms=6, label=f"{name} ({when:.2f} s)")
    ax.plot(*xyz["ee"][0, :2], "x", color="k", label="gripper at start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("top view", fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="best")


def plot_sweep(path: str | Path, summary: Sequence[dict], x_key: str, series_key: str | None,
               y_keys: Sequence[tuple[str, str]]) -> Path:
    """One panel per metric: its mean with the 95 % interval as an error bar against ``x_key`` (a numeric
    axis when every value is a number, categories otherwise), one series per ``series_key`` value, each
    point labelled with its n. ``y_keys``: (summary column, prefix of its ``_ci95_low``/``_high`` columns)."""
    plt = _pyplot()
    xs = list(dict.fromkeys(r[x_key] for r in summary))
    numeric = all(_is_real(x) for x in xs)
    position = {x: (float(x) if numeric else i) for i, x in enumerate(xs)}
    series = list(dict.fromkeys(str(r.get(series_key, "")) for r in summary)) if series_key else [""]
    width = 0.0 if numeric else 0.8 / len(series)  # categorical points side by side within a category
    fig, axes = plt.subplots(1, len(y_keys), figsize=(max(4.2, 0.5 * len(xs) * len(series)) * len(y_keys), 3.6),
                             squeeze=False)
    for ax, (y_key, ci) in zip(axes[0], y_keys):
        for s_index, name in enumerate(series):
            rows = sorted((r for r in summary if (not series_key or str(r.get(series_key)) == name)
                           and _is_real(r.get(y_key))), key=lambda r: position[r[x_key]])
            if rows:
                _errorbar(ax, rows, [position[r[x_key]] + (s_index - (len(series) - 1) / 2) * width for r in rows],
                          y_key, ci, "o-" if numeric else "o", name)
        if not numeric:
            ax.set_xticks(range(len(xs)), [str(x) for x in xs], rotation=30, ha="right", fontsize=7)
            ax.set_xlim(-0.6, len(xs) - 0.4)
        ax.set_xlabel(_axis_words(x_key))
        ax.set_ylabel(f"{_axis_words(y_key)}, 95 % CI", fontsize=8)
        ax.set_title(f"{_axis_words(y_key)} by {_axis_words(x_key)}", fontsize=9)
        ax.grid(alpha=0.3)
    if series_key:
        axes[0][0].legend(fontsize=7, title=_axis_words(series_key), title_fontsize=7)
    fig.suptitle(f"sweep: {len(summary)} grid points, n = {sum(int(r.get('n', 0)) for r in summary)} episodes",
                 fontsize=9)
    fig.tight_layout()
    save_figure(fig, Path(path))
    plt.close(fig)
    return Path(path)


_AXIS_WORDS = {"success_rate": "success rate", "time_to_handover_rmst_s": "time to handover, restricted mean [s]",
               "time_to_transfer_rmst_s": "time to transfer, restricted mean [s]",
               "tracking_error_mean_m_mean": "tracking error [m]", "residual_lag_s_mean": "residual lag [s]"}


def _axis_words(key: str) -> str:
    """A summary column or grid key in words: ``forecast_mm.400_mean`` → "forecast error at 400 ms [mm]",
    ``perception.burst_p`` → "burst p (perception)"."""
    if key in _AXIS_WORDS:
        return _AXIS_WORDS[key]
    if match := re.fullmatch(r"(hand_)?forecast_mm\.(\d+)_mean", key):
        return f"{'hand ' if match.group(1) else ''}forecast error at {match.group(2)} ms [mm]"
    section, _, name = key.rpartition(".")
    if key == "predictor.name":
        return "predictor"
    words = name.removesuffix("_mean").replace("_", " ")
    return f"{words} ({section})" if section in ("perception", "handover", "motion", "robot", "teleop") else words


def _errorbar(ax, rows, x, y_key: str, ci: str, fmt: str, label: str) -> None:
    y = [float(r[y_key]) for r in rows]
    low = [v - float(r[f"{ci}_ci95_low"]) if _is_real(r.get(f"{ci}_ci95_low")) else 0.0 for v, r in zip(y, rows)]
    high = [float(r[f"{ci}_ci95_high"]) - v if _is_real(r.get(f"{ci}_ci95_high")) else 0.0 for v, r in zip(y, rows)]
    ax.errorbar(x, y, yerr=[low, high], fmt=fmt, capsize=3, label=label or None)
    for x_i, y_i, r in zip(x, y, rows):
        ax.annotate(f"n={r.get('n', '?')}", (x_i, y_i), textcoords="offset points", xytext=(3, 3), fontsize=6,
                    alpha=0.7)


def _is_real(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
