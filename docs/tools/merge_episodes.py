"""Merge the episodes.csv of several sweeps run on the same seeds into one table that `unimask-sim compare`
pairs by seed, each sweep's predictors relabelled (docs/results.md, "Prediction that pays").

A sweep's grid varies the predictor; variants that differ in another key (the policy's, the predictor's
parameters) are run as sweeps of their own and labelled here:

    python docs/tools/merge_episodes.py OUT.csv runs/a/episodes.csv runs/b/episodes.csv=+confidence ...

``PATH=SUFFIX`` appends SUFFIX to every predictor name of that file; ``PATH=OLD:NEW`` renames one. Columns
that only some files have are left empty in the others' rows.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path


def _relabel(name: str, rule: str) -> str:
    if not rule:
        return name
    if ":" in rule:
        old, new = rule.split(":", 1)
        return new if name == old else name
    return name + rule


def merge(out: Path, sources: list[str]) -> int:
    rows, columns = [], []
    for source in sources:
        path, _, rule = source.partition("=")
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                row["predictor"] = _relabel(row["predictor"], rule)
                rows.append(row)
                columns += [k for k in row if k not in columns]
    tmp = out.with_name(f".{out.name}.tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(out)
    return len(rows)


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    print(f"wrote {sys.argv[1]}: {merge(Path(sys.argv[1]), sys.argv[2:])} episodes")
