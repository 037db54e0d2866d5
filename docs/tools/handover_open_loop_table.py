"""The open-loop table of docs/results.md, "Prediction that pays": the right hand's forecast error at 0.4 s and
1.0 s per role, and the spread's calibration, from the `unimask eval --dataset dynamic_handover` results in
docs/results/handover_open_loop/ (SPLIT_*.json).

    python docs/tools/handover_open_loop_table.py test
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

FOLDER = Path(__file__).resolve().parents[1] / "results" / "handover_open_loop"
HORIZONS = ("400", "1000")


def rows(split: str) -> list[tuple[str, dict]]:
    """(label, row) for every predictor of the split's files, each baseline once."""
    seen, out = set(), []
    for path in sorted(FOLDER.glob(f"{split}_*.json")):
        result = json.loads(path.read_text())
        index = {h: result["horizons_ms"].index(int(h)) for h in HORIZONS}
        for name, row in result["rows"].items():  # a checkpoint's rows are named by its file: SPLIT_NAME.json
            label = path.stem[len(split) + 1:] + name[len("model"):] if name.startswith("model") else name
            if label in seen:
                continue
            seen.add(label)
            out.append((label, {"row": row, "index": index}))
    return out


def _cells(values: list[float], index: dict[str, int]) -> str:
    return " / ".join(f"{values[index[h]]:.0f}" for h in HORIZONS)


def table(split: str) -> str:
    lines = ["| predictor | body 0.4 / 1.0 s | giver's hand 0.4 / 1.0 s | receiver's hand 0.4 / 1.0 s | "
             "hand 50 % / 90 % coverage, CRPS at 0.4 s |", "|---|---|---|---|---|"]
    for label, entry in rows(split):
        row, index = entry["row"], entry["index"]
        hand = row["right_hand"]["per_action"]

        spread = row.get("calibration", {}).get("right_hand", {}).get("400")
        calibration = (f"{spread['coverage50']:.2f} / {spread['coverage90']:.2f}, {spread['crps_mm']:.0f}"
                       if spread else "–")
        lines.append(f"| {label} | {_cells(row['average'], index)} | {_cells(hand['giver'], index)} | "
                     f"{_cells(hand['receiver'], index)} | "
                     f"{calibration} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table(sys.argv[1] if len(sys.argv) > 1 else "test"))
