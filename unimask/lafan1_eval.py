"""The LaFAN1 inbetweening table (the paper's Table 3): zero-velocity, interpolation and a model, scored in one
run on the same test windows with the benchmark's metrics (``unimask eval --dataset lafan1``).

Test windows: subject 5, 65 frames every 40. L2P statistics: subjects 1–4, 50-frame windows every 20.
Only the takes found are used; each missing one is warned about by name, and the result lists the takes
and the windows each gave.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from unimask.data.lafan1 import N_PAST, TEST_SUBJECTS, TRAIN_SUBJECTS, Windows, load_takes, make_windows, position_stats
from unimask.lafan1_metrics import interpolation, score, truth, zero_velocity

__all__ = ["TEST_WINDOW", "TEST_OFFSET", "PUBLISHED", "evaluate_lafan1", "time_batch1", "format_lafan1", "markdown_table"]

TEST_WINDOW, TEST_OFFSET = 65, 40
STATS_WINDOW, STATS_OFFSET = 50, 20
# Published rows (PROTOCOLS.md; the full 13-take test set) at 5/15/30/45 frames (UNIMASK-M: 5/15/30).
PUBLISHED = {
    "zero-velocity": {"L2Q": [0.56, 1.10, 1.51, 1.81], "L2P": [1.52, 3.69, 6.60, 9.33],
                      "NPSS": [0.0053, 0.0522, 0.2318, 0.4918]},
    "interpolation": {"L2Q": [0.22, 0.62, 0.98, 1.25], "L2P": [0.37, 1.25, 2.32, 3.45],
                      "NPSS": [0.0023, 0.0391, 0.2013, 0.4493]},
    "UNIMASK-M (paper)": {"L2Q": [0.12, 0.32, 0.57, None], "L2P": [0.14, 0.46, 0.97, None],
                          "NPSS": [0.0014, 0.0216, 0.1204, None]},
}
PUBLISHED_TRANSITIONS = (5, 15, 30, 45)


def _max_transition(window: int) -> int:
    return window - N_PAST - 1


def evaluate_lafan1(root: str | Path, transitions: Sequence[int], predictor=None) -> dict:
    """Score the baselines (and ``predictor``, an :class:`unimask.lafan1_model.InbetweenPredictor`) at each
    transition length [frames].

    Returns:
        {"rows": {name: {"L2Q": [...], "L2P": [...], "NPSS": [...]}}, "transitions", "test_takes",
        "windows", "train_takes", ...}; the model row also has "time_ms_batch1".

    Raises:
        ValueError: a transition length the windows (or the model) cannot hold.
    """
    limit = _max_transition(TEST_WINDOW if predictor is None else predictor.window)
    bad = [n for n in transitions if not 1 <= n <= limit]
    if bad:
        raise ValueError(f"--transition {','.join(map(str, bad))}: expected lengths from 1 to {limit} frames"
                         + ("" if predictor is None else f" (the model's window holds {predictor.window} frames)"))
    test = make_windows(load_takes(root, TEST_SUBJECTS), TEST_WINDOW, TEST_OFFSET)
    train_takes = load_takes(root, TRAIN_SUBJECTS)
    x_mean, x_std = position_stats(make_windows(train_takes, STATS_WINDOW, STATS_OFFSET))
    methods = {"zero-velocity": zero_velocity, "interpolation": interpolation}
    if predictor is not None:
        methods["model"] = predictor
    rows: dict[str, dict] = {name: {"L2Q": [], "L2P": [], "NPSS": []} for name in methods}
    for n in transitions:
        true = truth(test, n)
        for name, method in methods.items():
            for metric, value in score(method(test, n), true, x_mean, x_std).items():
                rows[name][metric].append(value)
    if predictor is not None:
        rows["model"]["time_ms_batch1"] = time_batch1(predictor, test, max(transitions))
        rows["model"]["checkpoint"] = predictor.meta.get("checkpoint", "")
    return {"dataset": "lafan1", "task": "inbetween", "transitions": list(transitions), "rows": rows,
            "test_takes": [list(c) for c in test.counts], "windows": len(test),
            "train_takes": [t.name for t in train_takes],
            "protocol": f"test: {', '.join(TEST_SUBJECTS)}, {TEST_WINDOW}-frame windows every {TEST_OFFSET}; "
                        f"L2P statistics: {', '.join(TRAIN_SUBJECTS)}, {STATS_WINDOW}-frame windows every "
                        f"{STATS_OFFSET}; {N_PAST} past frames, keyframe at {N_PAST} + n",
            "published": PUBLISHED, "published_transitions": list(PUBLISHED_TRANSITIONS)}


def time_batch1(predictor, windows: Windows, n: int, repeats: int = 100, warmup: int = 10) -> float:
    """Median wall time [ms] of one window's transition (model and read-out), batch 1, on this machine's
    current torch thread setting."""
    one = Windows(windows.local_quat[:1], windows.root_pos[:1], windows.global_quat[:1], windows.global_pos[:1],
                  windows.skeleton, ())
    times = []
    for i in range(warmup + repeats):
        start = time.perf_counter()
        predictor(one, n)
        if i >= warmup:
            times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e3)


def format_lafan1(result: dict) -> str:
    """The table as text: one line per method and metric, with the ratio to interpolation."""
    ns = result["transitions"]
    lines = [f"LaFAN1 inbetweening on {result['windows']} windows of "
             f"{', '.join(name for name, _ in result['test_takes'])}; transitions {ns}",
             f"{'method':<16} {'metric':<5} " + " ".join(f"{n:>14}" for n in ns)]
    interp = result["rows"]["interpolation"]
    for name, row in result["rows"].items():
        for metric in ("L2Q", "L2P", "NPSS"):
            cells = [f"{v:.4f} ({v / i:.2f})" for v, i in zip(row[metric], interp[metric])]
            lines.append(f"{name:<16} {metric:<5} " + " ".join(f"{c:>14}" for c in cells))
    if "time_ms_batch1" in result["rows"].get("model", {}):
        lines.append(f"model: {result['rows']['model']['time_ms_batch1']:.2f} ms per window at batch 1 "
                     f"({torch.get_num_threads()} torch thread(s))")
    return "\n".join(lines)


def markdown_table(result: dict) -> str:
    """The result beside the published rows, each cell "value (ratio to that table's interpolation)"."""
    ns = result["transitions"]
    cols = [PUBLISHED_TRANSITIONS.index(n) if n in PUBLISHED_TRANSITIONS else None for n in ns]
    lines = ["| method | metric | " + " | ".join(f"{n} frames" for n in ns) + " |",
             "|---|---|" + "---|" * len(ns)]

    def cells(row, interp, metric):
        out = []
        for v, i in zip(row[metric], interp[metric]):
            digits = 4 if metric == "NPSS" else 2
            out.append("—" if v is None or i is None else f"{v:.{digits}f} ({v / i:.2f})")
        return out

    interp = result["rows"]["interpolation"]
    for metric in ("L2Q", "L2P", "NPSS"):
        for name, row in result["rows"].items():
            lines.append(f"| {name} (here) | {metric} | " + " | ".join(cells(row, interp, metric)) + " |")
        pub_interp = {m: [None if c is None else PUBLISHED["interpolation"][m][c] for c in cols] for m in interp}
        for name, row in PUBLISHED.items():
            picked = {m: [None if c is None else row[m][c] for c in cols] for m in row}
            label = name if "(" in name else f"{name} (published)"
            lines.append(f"| {label} | {metric} | " + " | ".join(cells(picked, pub_interp, metric)) + " |")
    return "\n".join(lines)
