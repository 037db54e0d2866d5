"""The paired table of a handover comparison (``unimask-sim compare SWEEP --baseline B --json FILE``) as
docs/results.md prints it: each predictor's paired difference from the baseline in the restricted time to
handover (with the seeds where it was sooner / later), in success, and in the restricted time to success.

    python docs/tools/paired_table.py docs/results/closed_loop/handover_heldout_compare.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

COLUMNS = ("time_to_handover_restricted_s", "success", "time_to_success_restricted_s")


def _interval(entry: dict, digits: int) -> str:
    low, high = entry["ci95"]
    return f"{entry['diff_mean']:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]"


def paired_rows(compare: dict, order: list[str] | None = None) -> list[str]:
    metrics = compare["metrics"]
    handover = metrics["time_to_handover_restricted_s"]
    names = order or list(handover)
    rows = [f"| predictor | time to handover, restricted: Δ [s] | sooner / later (of {handover[names[0]]['n']}) | "
            "success: Δ | time to success, restricted: Δ [s] |", "|---|---|---|---|---|"]
    for name in names:
        time, success, total = (metrics[key][name] for key in COLUMNS)
        rows.append(f"| {name} | {_interval(time, 2)} | {time['lower']} / {time['higher']} | "
                    f"{_interval(success, 2)} | {_interval(total, 2)} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("compare_json", type=Path)
    parser.add_argument("--order", nargs="+", help="predictors in this order (default: the file's)")
    args = parser.parse_args()
    print("\n".join(paired_rows(json.loads(args.compare_json.read_text()), args.order)))


if __name__ == "__main__":
    main()
