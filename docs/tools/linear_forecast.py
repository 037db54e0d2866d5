"""How far a linear forecaster gets on Human3.6M: least squares from the last frames to the future.

Fits one ridge regression from the last ``--frames`` observed poses (every predicted joint, relative to
the last observed pose) to the 25 predicted poses on training-subject windows, then scores it on the S5
protocol windows beside zero-velocity, with the same evaluation as ``unimask eval``. It is the yardstick
for the short horizons: a model that cannot beat it at 80 ms has not learnt to extrapolate.

    python docs/tools/linear_forecast.py --root ~/datasets/mocap/h3.6m/dataset
"""

from __future__ import annotations

import argparse
import warnings

import torch

from unimask.baselines import ZeroVelocity
from unimask.data import h36m
from unimask.data.windows import WindowSource
from unimask.evaluate import EvalSpec, evaluate, format_table, load_test_sequences
from unimask.skeleton import h36m_skeleton

T_OBS, T_PRED = 10, 25


class LinearForecast:
    """Future poses as a linear function of the last ``frames`` observed ones (relative to the last)."""

    name = "linear least squares"
    uses_future = False

    def __init__(self, weights: torch.Tensor, frames: int) -> None:
        self.weights, self.frames = weights, frames

    def features(self, x: torch.Tensor) -> torch.Tensor:
        past = x[:, T_OBS - self.frames : T_OBS] - x[:, T_OBS - 1 : T_OBS]
        return torch.cat([past.flatten(1), torch.ones(len(x), 1, dtype=x.dtype)], dim=1)

    def __call__(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        if not bool(visible[:, :T_OBS].all()):
            raise ValueError("the linear forecaster needs every joint of the observed frames")
        future = (self.features(x.double()) @ self.weights).view(len(x), T_PRED, *x.shape[2:])
        out = x.clone()
        out[:, T_OBS:] = (future + x[:, T_OBS - 1 : T_OBS].double()).to(x.dtype)
        return out

    @classmethod
    def fit(cls, windows: torch.Tensor, frames: int, ridge: float) -> LinearForecast:
        """windows (N, T_OBS + T_PRED, J, 3) [m] from the training subjects."""
        model = cls(torch.empty(0), frames)
        a = model.features(windows.double())
        b = (windows[:, T_OBS:] - windows[:, T_OBS - 1 : T_OBS]).double().flatten(1)
        gram = a.T @ a + ridge * len(a) * torch.eye(a.shape[1], dtype=a.dtype)
        model.weights = torch.linalg.solve(gram, a.T @ b)
        return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="Human3.6M exp-map folder")
    parser.add_argument("--frames", type=int, default=3, help="observed frames the regression reads")
    parser.add_argument("--ridge", type=float, default=1e-6, help="ridge penalty per window")
    parser.add_argument("--windows", type=int, default=60000, help="training windows drawn (seed 0)")
    args = parser.parse_args()
    skeleton = h36m_skeleton()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the mirror's missing takes are listed by `unimask eval` already
        train = h36m.load_split(args.root, "train")
        test = load_test_sequences("h36m", args.root)
    source = WindowSource.from_sequences(train, skeleton, T_OBS + T_PRED, 1)
    windows = source.sample(args.windows, T_OBS + T_PRED, torch.Generator().manual_seed(0))
    linear = LinearForecast.fit(windows, args.frames, args.ridge)
    result = evaluate(EvalSpec(dataset="h36m"), test, {"zero-velocity": ZeroVelocity(), linear.name: linear})
    print(format_table(result))


if __name__ == "__main__":
    main()
