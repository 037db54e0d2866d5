"""Tune the online baselines' parameters once, on training motions, as the closed-loop benchmark uses them.

Human3.6M training subjects (S1, S6, S7, S8, S9; never S5 or S11) in the world frame, 10 observed frames
with the testbed's perception: 5 mm Gaussian noise on every reading and 20 % of the observed joints hidden
at random. Each candidate is scored by MPJPE at 80 … 1000 ms, and the one with the lowest mean over those
six horizons is the default in ``unimask/baselines.py``.

    python docs/tools/tune_baselines.py --root ~/datasets/mocap/h3.6m/dataset
"""

from __future__ import annotations

import argparse
import warnings

import torch

from unimask.baselines import Kalman, LsqVelocity
from unimask.data import h36m
from unimask.data.windows import WindowSource
from unimask.metrics import HORIZONS_MS
from unimask.skeleton import h36m_skeleton

T_OBS, T_PRED, FPS = 10, 25, 25.0


def score(predictor, windows: torch.Tensor, observed: torch.Tensor, visible: torch.Tensor) -> list[float]:
    out = predictor(observed, visible)
    err = (out[:, T_OBS:] - windows[:, T_OBS:]).norm(dim=-1).mean(dim=(0, 2))  # (T_PRED,)
    return [round(1e3 * float(err[round(h * FPS / 1000) - 1]), 1) for h in HORIZONS_MS]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="Human3.6M exp-map folder")
    parser.add_argument("--windows", type=int, default=4000)
    parser.add_argument("--noise", type=float, default=0.005, help="reading noise σ [m]")
    parser.add_argument("--hidden", type=float, default=0.2, help="share of observed joints hidden")
    args = parser.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the mirror's missing takes are listed by `unimask eval` already
        train = h36m.load_split(args.root, "train", frame="world")
    skeleton = h36m_skeleton()
    source = WindowSource.from_sequences(train, skeleton, T_OBS + T_PRED, 1)
    gen = torch.Generator().manual_seed(0)
    windows = source.sample(args.windows, T_OBS + T_PRED, gen).double()
    observed = windows + args.noise * torch.randn(windows.shape, generator=gen, dtype=windows.dtype)
    visible = torch.rand(windows.shape[:3], generator=gen) >= args.hidden
    visible[:, T_OBS:] = False
    print(f"{len(windows)} windows from {len(train)} training takes; noise {args.noise} m, {args.hidden:.0%} hidden")
    print("horizons [ms]:", HORIZONS_MS)
    results = []
    for window in (2, 3, 4, 5, 6, 8, 10):
        results.append((f"lsq-velocity window={window}", score(LsqVelocity(window), windows, observed, visible)))
    for accel in (0.5, 1.0, 2.0, 4.0, 6.0, 10.0, 20.0):
        results.append((f"kalman accel_std={accel}", score(Kalman(accel, args.noise), windows, observed, visible)))
    for name, errors in results:
        print(f"{name:<28} {' '.join(f'{e:6.1f}' for e in errors)}   mean {sum(errors) / len(errors):6.1f}")


if __name__ == "__main__":
    main()
