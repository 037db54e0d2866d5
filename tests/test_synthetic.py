"""Built-in synthetic motions: shapes, determinism, smoothness, joint ranges, ground contact, task facts."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from unimask.data.synthetic import (
    BUILTIN_MOTIONS,
    JERK_LIMIT,
    Clip,
    idle,
    make_clip,
    reach_handover,
    walk,
    wave,
)
from unimask.rotations import matrix_to_expmap

NAMES = tuple(BUILTIN_MOTIONS)
STANDING = ("idle", "wave", "reach_handover")
SEEDS = (0, 1, 7)
FEET = tuple(f"{side}{part}" for side in ("Left", "Right") for part in ("Foot", "ToeBase", "ToeBase_Site"))
HINGES = {"LeftLeg": 140.0, "RightLeg": 140.0, "LeftForeArm": 150.0, "RightForeArm": 150.0}  # max flexion [deg]


@cache
def clip(name: str, seed: int = 0, fps: float = 25.0) -> Clip:
    return make_clip(name, seed=seed, fps=fps)


@cache
def positions(name: str, seed: int = 0, fps: float = 25.0) -> np.ndarray:
    return clip(name, seed, fps).positions()


def max_jerk(pos: np.ndarray, fps: float) -> float:
    """Largest |third finite difference| / dt³ over all joints and frames [m/s³]."""
    return float(np.linalg.norm(np.diff(pos, 3, axis=0) * fps**3, axis=-1).max())


def joint(c: Clip, name: str) -> int:
    return c.skeleton.index(name)


# --- Every motion ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", SEEDS)
def test_shapes_and_finite(name: str, seed: int) -> None:
    c = clip(name, seed)
    frames, joints = c.num_frames, c.skeleton.num_joints
    assert c.name == name and c.fps == 25.0 and joints == 32 and frames == np.floor(c.duration * 25.0 + 0.5)
    assert c.local_rot.shape == (frames, joints, 3, 3) and c.root_pos.shape == (frames, 3)
    assert positions(name, seed).shape == (frames, joints, 3)
    assert np.isfinite(c.local_rot).all() and np.isfinite(positions(name, seed)).all()
    rot = c.local_rot
    assert np.allclose(rot @ np.swapaxes(rot, -1, -2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(rot), 1.0, atol=1e-9)
    assert not c.local_rot.flags.writeable and c.meta["seed"] == seed


@pytest.mark.parametrize("name", NAMES)
def test_seeded_determinism(name: str) -> None:
    a, b = make_clip(name, seed=3), make_clip(name, seed=3)
    assert np.array_equal(a.local_rot, b.local_rot) and np.array_equal(a.root_pos, b.root_pos)
    assert a.events == b.events and a.meta == b.meta
    other = make_clip(name, seed=4)
    assert not np.allclose(a.positions(), other.positions(), atol=1e-4)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", SEEDS)
def test_smooth(name: str, seed: int) -> None:
    assert max_jerk(positions(name, seed), 25.0) < JERK_LIMIT[name]


@pytest.mark.parametrize("name", NAMES)
def test_bone_lengths_constant(name: str) -> None:
    c, pos = clip(name), positions(name)
    for j, p in enumerate(c.skeleton.parents):
        if p >= 0:
            length = np.linalg.norm(pos[:, j] - pos[:, p], axis=-1)
            assert np.allclose(length, np.linalg.norm(c.skeleton.offsets[j]), atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", SEEDS)
def test_joint_angle_ranges(name: str, seed: int) -> None:
    c = clip(name, seed)
    expmap = matrix_to_expmap(c.local_rot)
    angle = np.degrees(np.linalg.norm(expmap, axis=-1))
    assert angle.max() < 175.0  # no joint turns near or past 180° from its rest frame
    for hinge, limit in HINGES.items():
        rotvec = expmap[:, joint(c, hinge)]
        assert np.abs(rotvec[:, 1:]).max() < 1e-9  # a pure hinge about local x
        flexion = np.degrees(rotvec[:, 0])
        assert flexion.min() >= 0.0 and flexion.max() <= limit, hinge
    # No flips: every local rotation changes by less than 20° between frames at 25 Hz.
    step = np.swapaxes(c.local_rot[:-1], -1, -2) @ c.local_rot[1:]
    assert np.degrees(np.linalg.norm(matrix_to_expmap(step), axis=-1)).max() < 20.0
    spine = [joint(c, n) for n in ("Spine", "Spine1", "Neck", "Head")]
    assert angle[:, spine].max() < 30.0


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("fps", (50.0, 120.0))
def test_other_frame_rates_sample_the_same_motion(name: str, fps: float) -> None:
    fast, slow = clip(name, 0, fps), clip(name)
    assert abs(fast.duration - slow.duration) <= 1.0 / 25.0 and fast.fps == fps
    every = {50.0: 2, 120.0: 24}[fps]  # frames of `fast` at the times of every (every * 25 / fps)-th slow frame
    stride = round(every * 25.0 / fps)
    n = min(len(fast.local_rot[::every]), len(slow.local_rot[::stride]))
    assert np.allclose(positions(name, 0, fps)[::every][:n], positions(name)[::stride][:n], atol=1e-9)
    assert fast.events == slow.events


def test_registry_and_errors() -> None:
    assert set(BUILTIN_MOTIONS) == {"idle", "walk", "wave", "reach_handover"}
    with pytest.raises(ValueError, match="idle, walk, wave, reach_handover"):
        make_clip("dance")
    with pytest.raises(ValueError, match=r"'sped'.*valid: duration, fps, speed, seed"):
        make_clip("walk", sped=1.0)
    with pytest.raises(ValueError, match="expected one of left, right"):
        wave(hand="middle")
    with pytest.raises(ValueError, match="fps"):
        idle(fps=0.0)
    with pytest.raises(ValueError, match="speed"):
        walk(speed=3.0)
    with pytest.raises(ValueError, match="4.6 s"):
        wave(duration=3.0)
    with pytest.raises(ValueError, match="expected"):
        Clip("bad", clip("idle").skeleton, 25.0, np.zeros((5, 3, 3, 3)), np.zeros((5, 3)))


# --- Standing motions ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", STANDING)
@pytest.mark.parametrize("seed", SEEDS)
def test_feet_on_the_ground(name: str, seed: int) -> None:
    c, pos = clip(name, seed), positions(name, seed)
    feet_y = pos[:, [joint(c, n) for n in FEET], 1]
    assert abs(feet_y.min()) < 0.02  # lowest foot point on the ground
    assert np.abs(feet_y.min(axis=1)).max() < 0.02  # ... in every frame
    assert np.ptp(pos[:, [joint(c, "LeftToeBase"), joint(c, "RightToeBase")]], axis=0).max() < 0.01  # planted
    assert 0.9 < c.root_pos[:, 1].min() and c.root_pos[:, 1].max() < 1.0  # about the leg length above it


def test_rest_pose_hangs_the_arms() -> None:
    c, pos = clip("idle"), positions("idle")
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        shoulder, wrist = pos[:, joint(c, f"{side}Arm")], pos[:, joint(c, f"{side}Hand")]
        assert (shoulder[:, 1] - wrist[:, 1]).min() > 0.45  # the wrist hangs below the shoulder
        assert (sign * wrist[:, 0]).min() > 0.15  # by the side, outside the hips
    head, hips = pos[:, joint(c, "Head")], pos[:, joint(c, "Hips")]
    assert (head[:, 1] - hips[:, 1]).min() > 0.5  # y is up


@pytest.mark.parametrize("hand", ("left", "right"))
def test_wave_raises_and_oscillates_one_hand(hand: str) -> None:
    c = wave(hand=hand, seed=2)
    pos, t, ev = c.positions(), c.times(), c.events
    side, other = ("Left", "Right") if hand == "left" else ("Right", "Left")
    waving = (t >= ev["wave_start"]) & (t <= ev["wave_end"])
    assert (pos[waving, joint(c, f"{side}Hand"), 1] > pos[waving, joint(c, "Neck"), 1]).all()
    assert (pos[:, joint(c, f"{other}Hand"), 1] < pos[:, joint(c, "Spine1"), 1]).all()
    elbow = np.degrees(matrix_to_expmap(c.local_rot[waving, joint(c, f"{side}ForeArm")])[:, 0])
    assert np.ptp(elbow) > 20.0
    assert c.meta["hand"] == hand and list(ev) == ["raise_start", "wave_start", "wave_end", "lower_end"]


# --- Walking ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("speed", (0.6, 1.2, 1.5))
def test_walk_moves_at_speed(speed: float) -> None:
    c = walk(speed=speed, seed=1)
    travelled = c.root_pos[-1, 2] - c.root_pos[0, 2]
    assert abs(travelled - speed * c.duration) < 0.1 * speed * c.duration
    assert np.abs(c.root_pos[:, 0]).max() < 0.05  # straight along +z
    assert c.meta["speed"] == speed


def test_walk_alternates_legs_and_swings_arms_in_counter_phase() -> None:
    c, pos = clip("walk"), positions("walk")

    def forward(name: str) -> np.ndarray:
        z = pos[:, joint(c, name), 2] - c.root_pos[:, 2]
        return z - z.mean()

    assert np.corrcoef(forward("LeftFoot"), forward("RightFoot"))[0, 1] < -0.8
    assert np.corrcoef(forward("LeftHand"), forward("RightFoot"))[0, 1] > 0.8
    assert np.corrcoef(forward("RightHand"), forward("LeftFoot"))[0, 1] > 0.8
    feet = pos[:, [joint(c, n) for n in FEET], 1]
    assert feet.min() > -0.01 and np.abs(feet.min(axis=1)).max() < 0.02  # always one foot on the ground
    for name in ("LeftToeBase", "RightToeBase"):
        speed = np.linalg.norm(np.diff(pos[:, joint(c, name)], axis=0), axis=-1) * c.fps
        assert (speed < 1e-6).mean() > 0.4  # planted during the stance, no sliding


# --- Handover --------------------------------------------------------------------------------------


def holding(c: Clip) -> np.ndarray:
    t = c.times()
    return (t >= c.events["hold_start"]) & (t <= c.events["release"])


@pytest.mark.parametrize("hand", ("left", "right"))
@pytest.mark.parametrize(
    "right_target", (None, (0.0, 1.30, 0.40), (-0.10, 1.20, 0.40), (-0.20, 1.25, 0.35), (0.05, 1.40, 0.30))
)
def test_handover_holds_the_target(hand: str, right_target: tuple[float, float, float] | None) -> None:
    # Targets are given for the right hand and mirrored (x → -x) for the left.
    sign = 1.0 if hand == "right" else -1.0
    target = None if right_target is None else (sign * right_target[0], right_target[1], right_target[2])
    c = reach_handover(target=target, hand=hand, seed=5)
    wrist = c.positions()[holding(c), joint(c, f"{hand.capitalize()}Hand")]
    goal = np.asarray(c.meta["target"])
    assert holding(c).sum() > 30
    assert np.linalg.norm(wrist - goal, axis=-1).max() < 0.02
    if target is not None:
        assert np.allclose(goal, target)


@pytest.mark.parametrize("seed", range(6))
def test_handover_random_target_in_front_at_chest_height(seed: int) -> None:
    for hand in ("left", "right"):
        c = reach_handover(hand=hand, seed=seed)
        pos, goal = c.positions()[0], np.asarray(c.meta["target"])
        assert goal[2] > 0.2  # in front of the body
        assert pos[joint(c, "Spine1"), 1] < goal[1] < pos[joint(c, f"{hand.capitalize()}Arm"), 1]
        wrist = c.positions()[holding(c), joint(c, f"{hand.capitalize()}Hand")]
        assert np.linalg.norm(wrist - goal, axis=-1).max() < 0.02


def test_handover_timing_and_return_to_rest() -> None:
    c = reach_handover(reach_start=0.8, reach_duration=1.2, hold=1.0, retract_duration=0.8, speed=2.0, seed=2)
    assert c.events == pytest.approx({"reach_start": 0.8, "hold_start": 1.4, "release": 1.9, "retract_end": 2.3})
    assert c.duration == pytest.approx(3.3, abs=1.0 / c.fps)  # auto: 1 s after the retract
    rest = idle(duration=c.duration, seed=2).positions()
    t = c.times()
    still = (t < c.events["reach_start"]) | (t > c.events["retract_end"])
    assert np.allclose(c.positions()[still], rest[still], atol=1e-9)  # the arm returns exactly to rest
    assert not np.allclose(c.positions()[~still], rest[~still], atol=1e-3)


def test_handover_rejects_bad_requests() -> None:
    with pytest.raises(ValueError, match="in front of the body"):
        reach_handover(target=(0.0, 1.3, -0.2))
    with pytest.raises(ValueError, match="reachable"):
        reach_handover(target=(0.0, 1.3, 1.0))
    with pytest.raises(ValueError, match="ends before the retract"):
        reach_handover(duration=2.0)
    with pytest.raises(ValueError, match="speed"):
        reach_handover(speed=0.0)
    with pytest.raises(ValueError, match="expected one of left, right"):
        reach_handover(hand="both")


def test_handover_sequences_vary_onset_speed_and_hand() -> None:
    from unimask.data.synthetic import handover_sequences, training_sequences
    from unimask.train import DataConfig

    seqs = handover_sequences(4, frame="world", seed=3)
    assert len(seqs) == 4 and len({s.num_frames for s in seqs}) > 1  # onset and speed change the length
    assert all(np.isfinite(s.positions).all() for s in seqs)
    again = handover_sequences(4, frame="world", seed=3)
    assert all(np.array_equal(a.positions, b.positions) for a, b in zip(seqs, again))
    assert len(training_sequences("world", seed=3, takes=2, handovers=4)) == len(training_sequences("world", 3, 2)) + 4
    with pytest.raises(ValueError, match="synthetic_handovers must be in 0 .. 10000"):
        DataConfig(synthetic_handovers=-1)
