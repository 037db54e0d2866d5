"""One sweep's grid key folded into the predictor's name, so that `unimask-sim compare` pairs its values by
seed against each other (docs/results.md, "Prediction that pays"):

    python docs/tools/grid_as_predictors.py runs/x/episodes.csv handover.hedge_sigmas OUT.csv
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path


def fold(source: Path, key: str, out: Path) -> int:
    rows = list(csv.DictReader(source.open(newline="")))
    if not rows or key not in rows[0]:
        raise SystemExit(f"{source}: no column {key!r}")
    for row in rows:
        row["predictor"] = f"{row['predictor']} {key.split('.')[-1]}={row.pop(key)}"
    with out.open("w", newline="") as f:
        writer = csv.DictWriter(f, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {out}: {len(rows)} episodes")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    sys.exit(fold(Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3])))
