"""Reach and handover: the human offers an object with one hand, holds it, and withdraws."""

from __future__ import annotations

import math

import numpy as np

from unimask.data.synthetic._common import (
    _ARM_REF,
    _HOLD_PROBES,
    _MIN_FORWARD,
    _REACH_LIMITS,
    _SIDE_SIGN,
    _check_hand,
    _frame_times,
    _min_jerk,
    _rotate,
    _swivel_of,
    _two_link,
    _ypr,
)
from unimask.data.synthetic.clip import Clip
from unimask.data.synthetic.rig import _assemble, _global_rotations, _Rig, _set_limb, _standing
from unimask.skeleton import fk

# --- Reach and handover ----------------------------------------------------------------------------


def _handover_events(
    reach_start: float, reach_duration: float, hold: float, retract_duration: float, speed: float
) -> dict[str, float]:
    """Event times [s]; ``speed`` divides the durations of reach, hold and retract (not the onset)."""
    for name, value in (("reach_duration", reach_duration), ("retract_duration", retract_duration), ("speed", speed)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, got {value}")
    for name, value in (("reach_start", reach_start), ("hold", hold)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a non-negative number [s], got {value}")
    hold_start = reach_start + reach_duration / speed
    release = hold_start + hold / speed
    return {
        "reach_start": reach_start,
        "hold_start": hold_start,
        "release": release,
        "retract_end": release + retract_duration / speed,
    }


def _draw_target(rng: np.random.Generator, shoulder: np.ndarray, hand: str, arm_length: float) -> np.ndarray:
    """A seeded target [m] in front of the chest: below the shoulder, towards the midline, within reach."""
    sign = _SIDE_SIGN[hand]
    lo, hi = _REACH_LIMITS
    for _ in range(1000):
        offset = np.array([-sign * rng.uniform(0.0, 0.25), -rng.uniform(0.1, 0.3), rng.uniform(0.25, 0.45)])
        if lo + 0.05 <= np.linalg.norm(offset) / arm_length <= hi - 0.05:
            return shoulder + offset
    raise RuntimeError("could not draw a reachable handover target")  # pragma: no cover - the box is mostly valid


def _check_target(target: np.ndarray, shoulder: np.ndarray, hand: str, arm_length: float) -> None:
    """Raise if ``target`` is behind the body or out of the arm's comfortable reach during the hold."""
    if target.shape != (3,) or not np.isfinite(target).all():
        raise ValueError(f"target must be three finite numbers (x, y, z) [m], got {target}")
    if target[2] < _MIN_FORWARD:
        raise ValueError(f"target {target.tolist()} must be in front of the body: z >= {_MIN_FORWARD} m")
    dist = np.linalg.norm(target - shoulder, axis=-1)
    lo, hi = (f * arm_length for f in _REACH_LIMITS)
    if dist.min() < lo or dist.max() > hi:
        raise ValueError(
            f"target {target.tolist()} is {dist.min():.3f}..{dist.max():.3f} m from the {hand} shoulder during "
            f"the hold; reachable: {lo:.3f}..{hi:.3f} m"
        )


def _reach_arm(
    rig: _Rig, rot: np.ndarray, root_pos: np.ndarray, hand: str, target: np.ndarray, s: np.ndarray, swivel: float
) -> None:
    """Move the ``hand`` arm of pose (``rot``, ``root_pos``) to ``target`` by fraction ``s`` (T,) with two-link IK.

    The wrist goes along the straight line from its resting position to the target and the elbow swivel
    from its resting value to ``swivel`` [rad]; at s = 0 the resting arm is reproduced exactly.
    """
    sk = rig.skeleton
    arm = rig.arms[hand]
    glob = _global_rotations(sk, rot)
    pos = fk(sk, rot, root_pos)
    shoulder, elbow, wrist = pos[:, arm.root], pos[:, arm.middle], pos[:, arm.end]
    ref = _rotate(glob[:, rig.chest], _ARM_REF)
    rest_swivel = _swivel_of(shoulder, elbow, wrist, ref)
    turn = np.angle(np.exp(1j * (swivel - rest_swivel)))  # shortest way round
    goal = wrist + s[:, None] * (target - wrist)
    direction, bend, flex = _two_link(shoulder, goal, arm.lengths, ref, rest_swivel + s * turn)
    _set_limb(rot, glob, arm, direction, bend, flex)


def reach_handover(
    target: tuple[float, float, float] | None = None,
    reach_start: float = 1.0,
    reach_duration: float = 1.0,
    hold: float = 1.5,
    retract_duration: float = 1.0,
    hand: str = "right",
    speed: float = 1.0,
    duration: float | None = None,
    fps: float = 25.0,
    seed: int = 0,
    hesitation: float = 0.0,
    hesitation_fraction: float = 0.5,
    withdraw: bool = False,
) -> Clip:
    """Standing, one hand reaches a point in front of the body, holds it (a handover), and returns to rest.

    With ``hesitation`` > 0 the reach stops part-way (``hesitation_fraction`` of the way) for that long, then
    goes on to the target; with ``withdraw`` as well, the hand goes back to rest after the pause and the
    reach starts over (an offer withdrawn and made again). Neither is in the co-training data of the shipped
    checkpoints (:func:`handover_sequences`), so scenarios use them as held-out motion.

    The wrist ("RightHand"/"LeftHand" joint) follows a straight line with minimum-jerk timing, solved by
    analytic two-link IK with a seeded elbow swivel; during the hold it is on the target (exactly, up to the
    IK's precision). The chest leans slightly forward while reaching.

    Args:
        target: (x, y, z) wrist target in the body frame [m] (origin on the ground beneath the hips, y up,
            z forward); None draws one in front of the chest, below the shoulder, within reach.
        reach_start: onset of the reach [s].
        reach_duration: duration of the reach [s] (divided by ``speed``).
        hold: time the hand stays on the target [s] (divided by ``speed``).
        retract_duration: duration of the return to rest [s] (divided by ``speed``).
        hand: "right" or "left".
        speed: time-scale factor; 2 makes reach, hold and retract twice as fast.
        duration: clip length [s]; None ends the clip 1 s after the retract.
        fps: frame rate [Hz].
        seed: seeds the posture, idle motion, lean, elbow swivel and (if ``target`` is None) the target.
        hesitation: pause of the reach part-way [s] (0: none).
        hesitation_fraction: where the pause happens, as a fraction of the way to the target.
        withdraw: after the pause, return to rest and reach again.

    Returns:
        The clip, with events "reach_start", "hold_start", "release", "retract_end" [s] and ``meta`` with
        "hand", "target" [m] and "swivel_deg".
    """
    _check_hand(hand)
    if not (math.isfinite(hesitation) and hesitation >= 0) or not 0.05 <= hesitation_fraction <= 0.95:
        raise ValueError(f"hesitation must be >= 0 [s] and hesitation_fraction in 0.05 .. 0.95, got {hesitation}, "
                         f"{hesitation_fraction}")
    events = _handover_events(reach_start, reach_duration, hold, retract_duration, speed)
    if hesitation > 0:  # the final reach starts later; hold and retract follow it
        delay = hesitation + (2 * hesitation_fraction * reach_duration / speed if withdraw else 0.0)
        events = {"reach_start": reach_start, "hesitation_start": reach_start + hesitation_fraction * reach_duration
                  / speed, **{k: v + delay for k, v in events.items() if k != "reach_start"}}
    duration = events["retract_end"] + 1.0 if duration is None else duration
    t = _frame_times(duration, fps)
    if duration < events["retract_end"]:
        raise ValueError(f"duration {duration} s ends before the retract does ({events['retract_end']:g} s)")
    # Probe instants across the hold, appended to the frames, judge reach independently of fps.
    times = np.concatenate([t, np.linspace(events["hold_start"], events["release"], _HOLD_PROBES)])
    rng = np.random.default_rng(seed)
    rig = _Rig.build()
    motion = _standing(rig, times, rng)
    s = _reach_fraction(times, events, reach_duration / speed, hesitation, hesitation_fraction, withdraw) - \
        _min_jerk((times - events["release"]) / (retract_duration / speed))
    motion.spine[0] = motion.spine[0] @ _ypr(0.0, math.radians(rng.uniform(3.0, 6.0)) * s, 0.0)  # lean forward
    swivel = _SIDE_SIGN[hand] * math.radians(rng.uniform(15.0, 35.0))
    rot = _assemble(rig, motion)
    frames = len(t)
    goal = _handover_target(rig, rot[frames:], motion.root_pos[frames:], hand, target, rng)
    rot, root = rot[:frames], motion.root_pos[:frames]
    _reach_arm(rig, rot, root, hand, goal, s[:frames], swivel)
    meta = {
        "seed": seed,
        "hand": hand,
        "target": goal.tolist(),
        "swivel_deg": math.degrees(abs(swivel)),
        "speed": speed,
        "hesitation": hesitation,
        "withdraw": withdraw,
    }
    return Clip("reach_handover", rig.skeleton, fps, rot, root, events, meta)


def _reach_fraction(times: np.ndarray, events: dict[str, float], reach_s: float, hesitation: float,
                    fraction: float, withdraw: bool) -> np.ndarray:
    """(T,) fraction of the way from rest to the target, up to the hold: one minimum-jerk reach, or a reach
    that pauses at ``fraction`` for ``hesitation`` s and goes on (or, ``withdraw``, goes back and starts over)."""
    start = events["reach_start"]
    if hesitation <= 0:
        return _min_jerk((times - start) / reach_s)
    part = fraction * reach_s
    first = fraction * _min_jerk((times - start) / part)
    resume = start + part + hesitation
    if withdraw:
        back = fraction * _min_jerk((times - resume) / part)
        return first - back + _min_jerk((times - (resume + part)) / reach_s)
    return first + (1.0 - fraction) * _min_jerk((times - resume) / ((1.0 - fraction) * reach_s))


def _handover_target(
    rig: _Rig,
    rot: np.ndarray,
    root_pos: np.ndarray,
    hand: str,
    target: tuple[float, float, float] | None,
    rng: np.random.Generator,
) -> np.ndarray:
    """The given target, or a drawn one, checked against the shoulder in the hold poses (``rot``, ``root_pos``).

    Returns:
        (3,) target [m].
    """
    arm = rig.arms[hand]
    shoulder = fk(rig.skeleton, rot, root_pos)[:, arm.root]
    length = sum(arm.lengths)
    if target is None:
        point = _draw_target(rng, shoulder.mean(0), hand, length)
    else:
        point = np.asarray(target, dtype=np.float64)
    _check_target(point, shoulder, hand, length)
    return point
