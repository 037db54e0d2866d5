"""Find recorded segments that a handover scenario can replay: a hand that comes forward and stays out.

Human3.6M has no handover action. This lists, per file of a subject, the segments in which a hand's end
(``R_Wrist_End`` / ``L_Wrist_End``) is at least ``--offer-m`` in front of the chest (``Spine1``, along the
horizontal normal of the hip line) for at least ``--min-s``, after at least 1.5 s with the hand in, while
the root moves little. The positions are low-passed as the scenario's ``motion.smooth_hz`` does; "resting"
is the share of the offered frames at which the hand's end moves slower than 0.1 m/s. A scenario replays a
segment with ``start_s`` a couple of seconds before the offer (``scenarios/handover_recorded.toml``).

    python docs/tools/find_offers.py --root ~/datasets/mocap/h3.6m/dataset --subject S5
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sim.clips import load_h36m_clip, smooth_clip


def offers(path: Path, side: str, offer_m: float, min_s: float, smooth_hz: float) -> list[dict]:
    clip = smooth_clip(load_h36m_clip(path), smooth_hz)
    sk, joints = clip.skeleton, clip.positions()
    chest, end = joints[:, sk.index("Spine1")], joints[:, sk.index(f"{side[0]}_Wrist_End")]
    across = joints[:, sk.index("LeftUpLeg")] - joints[:, sk.index("RightUpLeg")]
    forward = np.cross(across, [0.0, 1.0, 0.0])
    forward[:, 1] = 0.0
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    out = np.einsum("ti,ti->t", end - chest, forward) >= offer_m
    speed = np.linalg.norm(np.gradient(end, axis=0), axis=1) * clip.fps
    lead = int(1.5 * clip.fps)
    found, start = [], None
    for i, offered in enumerate([*out, False]):
        if offered and start is None:
            start = i
        elif not offered and start is not None:
            if i - start >= min_s * clip.fps and start >= lead and not out[start - lead:start].any():
                root = joints[start - lead:i, 0][:, [0, 2]]
                found.append({"file": f"{path.parent.name}/{path.name}", "hand": side, "offer_s": start / clip.fps,
                              "out_s": (i - start) / clip.fps,
                              "root_moves_m": float(np.linalg.norm(root - root[0], axis=1).max()),
                              "resting": float((speed[start:i] < 0.1).mean())})
            start = None
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="Human3.6M dataset folder (holds S1 ... S11)")
    parser.add_argument("--subject", default="S5")
    parser.add_argument("--offer-m", type=float, default=0.35, help="the handover task's offer_distance_m")
    parser.add_argument("--min-s", type=float, default=2.0)
    parser.add_argument("--smooth-hz", type=float, default=4.0)
    args = parser.parse_args()
    folder = Path(args.root).expanduser() / args.subject
    files = sorted(folder.glob("*.txt"))
    if not files:
        parser.error(f"--root: no Human3.6M files in {folder}")
    print("| file | hand | offered from [s] | out for [s] | root moves [m] | resting |")
    print("|---|---|---|---|---|---|")
    for path in files:
        for side in ("Right", "Left"):
            for row in offers(path, side, args.offer_m, args.min_s, args.smooth_hz):
                print(f"| {row['file']} | {side} | {row['offer_s']:.1f} | {row['out_s']:.1f} | "
                      f"{row['root_moves_m']:.2f} | {100 * row['resting']:.0f} % |")


if __name__ == "__main__":
    main()
