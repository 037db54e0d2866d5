"""Time to handover paired by seed against the reactive robot (zero-velocity), from a handover sweep.

    python docs/tools/paired_handover.py runs/handover-sweep

Prints, per predictor: the mean difference [s] over the seeds where both succeeded, its standard error,
and in how many of them the predictor handed over sooner, later or at the same control step.
"""

import csv
import sys
from pathlib import Path

import numpy as np

REFERENCE = "zero-velocity"


def paired(sweep_dir: Path) -> dict[str, dict]:
    times: dict[str, dict[int, float]] = {}
    with (sweep_dir / "sweep.csv").open() as f:
        for row in csv.DictReader(f):
            value = row["time_to_handover_s"]
            times.setdefault(row["predictor.name"], {})[int(row["seed"])] = float(value) if value else np.nan
    if REFERENCE not in times:
        raise SystemExit(f"{sweep_dir}/sweep.csv: no {REFERENCE!r} cells to pair against")
    out = {}
    for name, by_seed in times.items():
        d = np.array([by_seed[s] - times[REFERENCE][s] for s in sorted(by_seed) if s in times[REFERENCE]])
        d = d[np.isfinite(d)]
        sem = float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
        out[name] = {"mean_s": float(d.mean()) if len(d) else np.nan, "sem_s": sem, "n": len(d),
                     "sooner": int((d < -1e-9).sum()), "later": int((d > 1e-9).sum()),
                     "equal": int((np.abs(d) <= 1e-9).sum())}
    return out


if __name__ == "__main__":
    for name, r in paired(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/handover-sweep")).items():
        print(f"{name:18s} {r['mean_s']:+.3f} ± {r['sem_s']:.3f} s against {REFERENCE} over {r['n']} seeds: "
              f"sooner {r['sooner']}, later {r['later']}, equal {r['equal']}")
