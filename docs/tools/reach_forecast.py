"""How much of a starting reach a predictor's forecast sees (docs/results.md, h36m-world section).

For each of the handover scenario's 20 seeds, the built-in reach-and-handover clip is streamed to the
predictor on clean input (every joint visible, no noise); 0.1 … 0.5 s after the reach onset, the
forecast's displacement of the right hand's end over the next 0.8 s is projected on the true one.
Printed: the median fraction covered (1 = the whole true displacement, 0 = none, as zero-velocity).

    python docs/tools/reach_forecast.py h36m-world
"""

import sys

import numpy as np

from sim.scenario import load_scenario, make_motion
from sim.tasks.perceiver import make_predictor
from unimask.skeleton import fk

AHEAD_FRAMES = 20  # 0.8 s at 25 Hz
DELAYS_S = (0.1, 0.2, 0.3, 0.4, 0.5)


def coverage(predictor_name: str, seeds: int = 20) -> dict[float, float]:
    scenario, _ = load_scenario("scenarios/handover.toml")
    fractions: dict[float, list[float]] = {d: [] for d in DELAYS_S}
    for seed in range(seeds):
        clip = make_motion(scenario, seed)
        skeleton = clip.skeleton
        predicted = list(skeleton.predicted)
        positions = fk(skeleton, clip.local_rot, clip.root_pos)[:, predicted]
        end = predicted.index(skeleton.index("R_Wrist_End"))
        stream = make_predictor(predictor_name, skeleton)
        onset = clip.events["reach_start"]
        for i, pose in enumerate(positions):
            t = i / clip.fps
            stream.observe(pose, np.ones(len(pose), bool), t)
            for delay in DELAYS_S:
                if abs(t - onset - delay) < 0.5 / clip.fps:
                    _, future, _ = stream.predict()
                    true = positions[min(i + AHEAD_FRAMES, len(positions) - 1), end] - pose[end]
                    forecast = future[AHEAD_FRAMES - 1, end] - pose[end]
                    fractions[delay].append(float(forecast @ true / (true @ true)))
            if t > onset + max(DELAYS_S):
                break
    return {d: float(np.median(v)) for d, v in fractions.items()}


if __name__ == "__main__":
    name = sys.argv[1] if len(sys.argv) > 1 else "h36m-world"
    for delay, fraction in coverage(name).items():
        print(f"{name}: {delay:.1f} s after the reach onset the forecast covers {fraction:.2f} of the hand's "
              f"true 0.8 s displacement (median, 20 seeds)")
