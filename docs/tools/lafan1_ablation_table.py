"""The LaFAN1 Table 5 ablation as a markdown table, from the eval JSONs of configs/experiments/lafan1-ablation/*.toml.

    python docs/tools/lafan1_ablation_table.py docs/results/lafan1_ablation_*.json

Each cell is "value (ratio to interpolation on the same windows)" at 5 and 30 transition frames, beside the
paper's Table 5 row (PROTOCOLS.md) for the same variant.
"""

import json
import sys
from pathlib import Path

# The paper's Table 5 (5 / 30 frames): L2Q, L2P, NPSS.
PAPER = {
    "noPD": ((0.13, 0.59), (0.15, 1.03), (0.0015, 0.1263)),
    "noPA": ((0.13, 0.60), (0.15, 1.05), (0.0015, 0.1271)),
    "DCT": ((0.17, 0.68), (0.23, 1.33), (0.0019, 0.1503)),
    "TempMLP": ((0.12, 0.60), (0.14, 1.04), (0.0014, 0.1280)),
    "noKin": ((0.13, 0.58), (0.15, 0.98), (0.0014, 0.1216)),
    "causal": ((0.13, 0.59), (0.15, 1.02), (0.0015, 0.1243)),
    "noEnc": ((0.12, 0.58), (0.14, 0.99), (0.0014, 0.1248)),
    "noDec": ((0.13, 0.60), (0.16, 1.05), (0.0015, 0.1282)),
    "light": ((0.12, 0.59), (0.14, 1.00), (0.0014, 0.1248)),
    "full": ((0.12, 0.57), (0.14, 0.97), (0.0014, 0.1204)),
}
LABELS = {"full": "full", "full-seed1": "full, seed 1", "noPD": "w/o PD", "noPA": "w/o PA", "DCT": "w/ DCT",
          "TempMLP": "w/ TempMLP", "noKin": "w/o emb_kin", "causal": "w/ causal attention mask",
          "noEnc": "w/o encoder", "noDec": "w/o decoder", "light": "light"}
METRICS = ("L2Q", "L2P", "NPSS")


def row(variant: str, result: dict) -> str:
    model, interp = result["rows"]["model"], result["rows"]["interpolation"]
    cells = []
    for metric in METRICS:
        digits = 4 if metric == "NPSS" else 3
        cells += [f"{v:.{digits}f} ({v / i:.2f})" for v, i in zip(model[metric], interp[metric])]
    paper = PAPER.get(variant.removesuffix("-seed1"))
    published = " / ".join(f"{a:g} {b:g}" for a, b in paper) if paper else "—"
    return f"| {LABELS[variant]} | " + " | ".join(cells) + f" | {model['time_ms_batch1']:.1f} | {published} |"


def main(paths: list[str]) -> None:
    results = {Path(p).stem.removeprefix("lafan1_ablation_"): json.loads(Path(p).read_text()) for p in paths}
    order = [v for v in LABELS if v in results]
    first = results[order[0]]
    assert first["transitions"] == [5, 30], first["transitions"]
    interp = first["rows"]["interpolation"]
    print("| variant | L2Q 5 | L2Q 30 | L2P 5 | L2P 30 | NPSS 5 | NPSS 30 | ms / window (batch 1) | paper: L2Q / L2P / "
          "NPSS at 5 30 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for variant in order:
        print(row(variant, results[variant]))
    print("| interpolation | " + " | ".join(f"{v:.{4 if m == 'NPSS' else 3}f}" for m in METRICS for v in interp[m])
          + " | | 0.22 0.98 / 0.37 2.32 / 0.0023 0.2013 |")


if __name__ == "__main__":
    main(sys.argv[1:])
