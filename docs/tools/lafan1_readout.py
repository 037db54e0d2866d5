"""Is the LaFAN1 model's pose readout what holds its L2P back? The shipped ``lafan1-inbetween`` scored on
the test windows here two ways, each as a ratio to interpolation's L2P: positions by forward kinematics of
its predicted rotations (what the table scores) and its position channels read directly; and the same two
readouts of its input fill (the channels linearly interpolated across the transition, what the network
corrects).

    OMP_NUM_THREADS=1 python docs/tools/lafan1_readout.py --root ~/datasets/lafan1
"""

from __future__ import annotations

import argparse
import warnings

import torch

from unimask.data.lafan1 import N_PAST, TEST_SUBJECTS, TRAIN_SUBJECTS, load_takes, make_windows, position_stats
from unimask.fill import fill_missing
from unimask.lafan1_eval import STATS_OFFSET, STATS_WINDOW, TEST_OFFSET, TEST_WINDOW
from unimask.lafan1_metrics import interpolation, l2p, truth
from unimask.lafan1_model import features_to_pose, load_inbetween


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", required=True, help="the LaFAN1 BVH folder")
    parser.add_argument("--checkpoint", default="lafan1-inbetween")
    args = parser.parse_args()
    torch.set_num_threads(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the missing takes, warned about by unimask eval
        test = make_windows(load_takes(args.root, TEST_SUBJECTS), TEST_WINDOW, TEST_OFFSET)
        x_mean, x_std = position_stats(make_windows(load_takes(args.root, TRAIN_SUBJECTS), STATS_WINDOW, STATS_OFFSET))
    predictor = load_inbetween(args.checkpoint)
    print("| transition | model: FK positions | model: position channels | input fill: FK | input fill: channels |")
    print("|---|---|---|---|---|")
    for n in (5, 15, 30, 45):
        x, visible = predictor.inputs(test, n)
        with torch.inference_mode():
            out = predictor.model(x, visible)
        fill = fill_missing(torch.nan_to_num(x), visible)
        true = truth(test, n).global_pos
        base = l2p(interpolation(test, n).global_pos, true, x_mean, x_std)
        cells = []
        for feat, via_fk in ((out, True), (out, False), (fill, True), (fill, False)):
            pos = features_to_pose(feat, predictor.skeleton)[1] if via_fk else feat[..., :3]
            score = l2p(pos[:, N_PAST:N_PAST + n].double().numpy(), true, x_mean, x_std)
            cells.append(f"{score / base:.3f}")
        print(f"| {n} | {' | '.join(cells)} |")


if __name__ == "__main__":
    main()
