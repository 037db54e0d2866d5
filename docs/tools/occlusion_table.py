"""The occlusion sweep's table in docs/results.md: success, restricted mean time to handover and the 400 ms
forecast error per predictor and burst level, from the sweep's ``summary.csv``.

    python docs/tools/occlusion_table.py docs/results/closed_loop/occlusion_summary.csv
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

ROWS = (("success", "success_rate", "{:.2f}"), ("handover RMST [s]", "time_to_handover_rmst_s", "{:.2f}"),
        ("MPJPE 400 ms [mm]", "forecast_mm.400_mean", "{:.1f}"))


def table(rows: list[dict]) -> list[str]:
    levels = sorted({float(r["perception.burst_p"]) for r in rows})
    predictors = list(dict.fromkeys(r["predictor.name"] for r in rows))
    cell = {(r["predictor.name"], float(r["perception.burst_p"])): r for r in rows}
    lines = ["| p | " + " | ".join(f"{p:g}" for p in levels) + " |", "|---" * (len(levels) + 1) + "|"]
    for label, key, form in ROWS:
        for name in predictors:
            values = [form.format(float(cell[(name, p)][key])) for p in levels]
            lines.append(f"| {label}: {name} | " + " | ".join(values) + " |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("summary_csv", type=Path)
    args = parser.parse_args()
    with args.summary_csv.open() as f:
        print("\n".join(table(list(csv.DictReader(f)))))


if __name__ == "__main__":
    main()
