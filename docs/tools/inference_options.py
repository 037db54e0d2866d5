"""What the options for running a shipped checkpoint faster on the CPU buy, measured side by side in one run
(issue: predictor ≤ 2 ms at batch 1): median time per forecast window at batch 1 and per window at batch 16,
and how far each option's output moves from the eager model's [mm], on forecast windows (10 observed frames
of 35) of the built-in motions.

    OMP_NUM_THREADS=1 python docs/tools/inference_options.py --json docs/results/inference_options.json
    OMP_NUM_THREADS=1 python docs/tools/inference_options.py --compile ...   # adds torch.compile (slow to build)

Options: ``eager`` (what the testbed runs), ``onnxruntime`` (the network exported to ONNX and run by ONNX
Runtime, :mod:`unimask.export`; the testbed's ``predictor.runtime = "onnxruntime"``), ``jit-trace``
(TorchScript trace of the forward; deprecated in torch 2.13), ``export`` (``torch.export`` program as a
module), ``bf16-autocast``, ``int8-dynamic`` (dynamic int8 quantisation of the transformer's linear layers),
``compile`` (``torch.compile``, inductor). The options are timed in turns, a slice of the repeats each, so
that the machine's drifting speed reaches them alike.
"""

from __future__ import annotations

import argparse
import copy
import json
import warnings
from pathlib import Path

import numpy as np
import torch

from unimask.bench import time_call
from unimask.checkpoints import load_checkpoint
from unimask.data.synthetic import make_clip
from unimask.export import OnnxPredictor, cached_onnx
from unimask.fileio import atomic_write

MOTIONS = ("walk", "reach_handover", "wave")


def forecast_windows(skeleton, window: int, t_obs: int, count: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(count, window, P, 3) windows of the built-in motions [m], relative to the root at the last observed
    frame, and their forecast mask (the first ``t_obs`` frames visible)."""
    clips = [make_clip(name, duration=12.0, seed=k) for k, name in enumerate(MOTIONS)]
    windows = []
    for k in range(count):
        positions = clips[k % len(clips)].positions()[:, list(skeleton.predicted)]
        start = (7 * k) % (len(positions) - window)
        chunk = positions[start:start + window]
        windows.append(chunk - chunk[t_obs - 1, :1])
    x = torch.tensor(windows, dtype=torch.float32)
    visible = torch.zeros(x.shape[:3], dtype=torch.bool)
    visible[:, :t_obs] = True
    return x, visible


def options(model, meta: dict, example: tuple[torch.Tensor, torch.Tensor], with_compile: bool) -> dict:
    """name → a callable (x, visible) → output, built for the example's shapes."""
    def autocast(x, visible):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return model(x, visible).float()

    quantised = copy.deepcopy(model)
    for name in ("encoder", "decoder"):
        setattr(quantised, name, torch.ao.quantization.quantize_dynamic(getattr(quantised, name), {torch.nn.Linear},
                                                                        dtype=torch.qint8))
    built = {"eager": model, "onnxruntime": OnnxPredictor(cached_onnx(model, meta)),
             "bf16-autocast": autocast, "int8-dynamic": quantised, "export": torch.export.export(model, example).module()}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        built["jit-trace"] = torch.jit.trace(model, example, check_trace=False)
    if with_compile:
        built["compile"] = torch.compile(model)
    return built


def median_ms_in_turns(built: dict, x, visible, repeats: int, turns: int = 5) -> dict[str, float]:
    """name → median ms per call, each option timed ``repeats // turns`` calls per turn, in turns."""
    samples: dict[str, list] = {name: [] for name in built}
    for _ in range(turns):
        for name, run in built.items():
            samples[name].extend(time_call(lambda run=run: run(x, visible), repeats // turns))
    return {name: 1e3 * float(np.median(s)) for name, s in samples.items()}


def measure(checkpoint: str, batch: int, repeats: int, with_compile: bool) -> dict:
    model, meta = load_checkpoint(checkpoint, frame="world")
    x, visible = forecast_windows(model.skeleton, int(meta["window"]), int(meta["t_obs"]), 64)
    rows = {}
    with torch.inference_mode():
        eager = model(x, visible)
        error_eager = torch.linalg.vector_norm(eager - x, dim=-1)[:, int(meta["t_obs"]):].mean()
    for size in (1, batch):
        built = options(model, meta, (x[:size], visible[:size]), with_compile)
        with torch.inference_mode():
            times = median_ms_in_turns(built, x[:size], visible[:size], repeats)
            for name, run in built.items():
                row = rows.setdefault(name, {})
                row[f"ms_per_window_batch{size}"] = round(times[name] / size, 3)
                if size == 1:  # accuracy on all windows, one at a time (the shapes the option was built for)
                    out = torch.cat([run(x[i:i + 1], visible[i:i + 1]).float() for i in range(len(x))])
                    forecast = torch.linalg.vector_norm(out - x, dim=-1)[:, int(meta["t_obs"]):].mean()
                    row["max_change_mm"] = round(1e3 * float((out - eager).abs().max()), 4)
                    row["forecast_mpjpe_change_mm"] = round(1e3 * float(forecast - error_eager), 4)
    base = rows["eager"]
    for row in rows.values():
        row["speedup_batch1"] = round(base["ms_per_window_batch1"] / row["ms_per_window_batch1"], 2)
    return {"checkpoint": checkpoint, "windows": len(x), "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__, "options": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", default="h36m-world")
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--compile", action="store_true", help="also torch.compile (about 30 s to build)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    result = measure(args.checkpoint, args.batch, args.repeats, args.compile)
    print(f"{'option':15s} {'ms b1':>8s} {'ms/w b' + str(args.batch):>9s} {'speedup':>8s} {'max Δ mm':>9s} "
          f"{'MPJPE Δ mm':>11s}")
    for name, row in result["options"].items():
        print(f"{name:15s} {row['ms_per_window_batch1']:8.2f} {row[f'ms_per_window_batch{args.batch}']:9.2f} "
              f"{row['speedup_batch1']:8.2f} {row['max_change_mm']:9.4f} {row['forecast_mpjpe_change_mm']:11.4f}")
    if args.json:
        atomic_write(args.json, lambda tmp: tmp.write_text(json.dumps(result, indent=2) + "\n"))


if __name__ == "__main__":
    main()
