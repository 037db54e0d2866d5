"""Tests for sim.occlusion: seeded statistics of each stage, the pipeline, and line of sight in a MuJoCo scene."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim.human import VISUAL_GEOM_GROUP, build_human_spec
from sim.human_replay import HumanReplay
from sim.occlusion import (
    Camera,
    Cameras,
    Delay,
    FrameDrops,
    GaussianNoise,
    JointDropout,
    LeftRightSwaps,
    LimbBursts,
    LineOfSight,
    NetworkJitter,
    OcclusionPipeline,
    Outliers,
    Stage,
    limb_groups,
    mirror_pairs,
)
from unimask.data.synthetic import idle
from unimask.skeleton import Skeleton, h36m_skeleton

DT = 0.04  # control period [s] (25 Hz)
SKELETON = h36m_skeleton(32)
J = SKELETON.num_joints
CAMERA_FRONT = np.array([2.5, 0.0, 1.3])  # in front of the human, who faces +x [m]
CAMERA_LEFT = np.array([0.0, 2.5, 1.3])  # on the human's left (+y) [m]


def _masks(pipeline: OcclusionPipeline, steps: int, positions: np.ndarray | None = None) -> np.ndarray:
    """(steps, J) visibility masks of a pipeline fed a constant pose."""
    positions = np.zeros((J, 3)) if positions is None else positions
    return np.array([pipeline(k * DT, positions).visible for k in range(steps)])


def _runs(hidden: np.ndarray) -> list[int]:
    """Lengths of the runs of True in a 1-D bool array, except a run cut off by the end."""
    padded = np.concatenate([[False], hidden, [False]]).astype(int)
    starts, ends = np.flatnonzero(np.diff(padded) == 1), np.flatnonzero(np.diff(padded) == -1)
    lengths = list(ends - starts)
    return lengths[:-1] if hidden[-1] else lengths


# --- random stages -------------------------------------------------------------------------------


def test_joint_dropout_rate() -> None:
    masks = _masks(OcclusionPipeline([JointDropout(0.3)], seed=1), 3000)
    assert abs((~masks).mean() - 0.3) < 0.01


def test_limb_bursts_rate_and_mean_burst_length() -> None:
    p, mean_burst_s = 0.2, 0.5
    groups = limb_groups(SKELETON)
    masks = _masks(OcclusionPipeline([LimbBursts(p, mean_burst_s, groups, DT)], seed=2), 20000)
    hidden_fraction, bursts = [], []
    for joints in groups.values():
        group_hidden = ~masks[:, joints]
        assert (group_hidden == group_hidden[:, :1]).all()  # a whole group at a time
        hidden_fraction.append(group_hidden[:, 0].mean())
        bursts += _runs(group_hidden[:, 0])
    assert abs(np.mean(hidden_fraction) - p) < 0.02
    assert np.mean(bursts) * DT == pytest.approx(mean_burst_s, rel=0.1)


def test_limb_bursts_transition_probabilities_and_limits() -> None:
    bursts = LimbBursts(0.2, 0.5, {"all": range(J)}, DT)
    assert bursts.p_end == pytest.approx(DT / 0.5)
    assert bursts.p_start / (bursts.p_start + bursts.p_end) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="at least dt"):
        LimbBursts(0.2, 0.01, {"all": range(J)}, DT)
    with pytest.raises(ValueError, match="use p <="):
        LimbBursts(0.95, DT, {"all": range(J)}, DT)
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        LimbBursts(1.0, 0.5, {"all": range(J)}, DT)


def test_same_seed_same_masks() -> None:
    def pipeline(seed: int) -> OcclusionPipeline:
        return OcclusionPipeline([JointDropout(0.1), LimbBursts(0.2, 0.3, limb_groups(SKELETON), DT),
                                  FrameDrops(0.05)], seed=seed)

    first = _masks(pipeline(7), 300)
    np.testing.assert_array_equal(first, _masks(pipeline(7), 300))
    assert (first != _masks(pipeline(8), 300)).any()
    again = pipeline(8)
    _masks(again, 50)
    again.reset(7)
    np.testing.assert_array_equal(first, _masks(again, 300))


def test_gaussian_noise_statistics() -> None:
    pipeline = OcclusionPipeline([GaussianNoise(0.02)], seed=3)
    truth = np.arange(J * 3, dtype=float).reshape(J, 3) / 10.0
    noise = np.array([pipeline(k * DT, truth).positions - truth for k in range(2000)])
    assert abs(noise.mean()) < 5e-4
    assert noise.std() == pytest.approx(0.02, rel=0.02)


def test_delay_shifts_by_whole_steps() -> None:
    delay = Delay(0.12, DT)
    assert delay.steps == 3
    pipeline = OcclusionPipeline([delay], seed=0)
    for k in range(10):
        positions = np.full((J, 3), float(k))
        visible = np.arange(J) % (k + 2) != 0  # a different mask every step
        out = pipeline(k * DT, positions, visible)
        if k < 3:
            assert not out.visible.any()
        else:
            expected_visible = np.arange(J) % (k - 3 + 2) != 0
            np.testing.assert_array_equal(out.visible, expected_visible)
            np.testing.assert_array_equal(out.positions[expected_visible], float(k - 3))


def test_frame_drops_rate_whole_frames() -> None:
    masks = _masks(OcclusionPipeline([FrameDrops(0.25)], seed=4), 6000)
    assert ((masks.all(1)) | (~masks).all(1)).all()
    assert abs((~masks[:, 0]).mean() - 0.25) < 0.02


def test_network_jitter_loses_frames_later_than_the_buffer() -> None:
    masks = _masks(OcclusionPipeline([NetworkJitter(0.02, 0.04)], seed=2), 8000)
    assert ((masks.all(1)) | (~masks).all(1)).all()  # whole frames
    assert abs((~masks[:, 0]).mean() - np.exp(-2.0)) < 0.015  # P(exponential jitter > buffer)
    with pytest.raises(ValueError, match="jitter_s"):
        NetworkJitter(0.0, 0.04)


def test_jitter_buffer_adds_to_the_delay() -> None:
    from sim.tasks.perception import PerceptionConfig

    assert PerceptionConfig(delay_s=0.1, jitter_s=0.02, jitter_buffer_s=0.04).total_delay_s == pytest.approx(0.14)
    assert PerceptionConfig(delay_s=0.1, jitter_buffer_s=0.04).total_delay_s == pytest.approx(0.1)  # no jitter


def test_pipeline_hides_with_nan_and_checks_input() -> None:
    out = OcclusionPipeline([JointDropout(0.5)], seed=5)(0.0, np.ones((J, 3)))
    assert np.isnan(out.positions[~out.visible]).all() and np.isfinite(out.positions[out.visible]).all()
    with pytest.raises(ValueError, match=r"\(J, 3\)"):
        OcclusionPipeline([])(0.0, np.ones(J))
    with pytest.raises(TypeError, match="expected Stage instances"):
        OcclusionPipeline([lambda t, p, v: (p, v)])  # type: ignore[list-item]
    with pytest.raises(RuntimeError, match="reset"):
        JointDropout(0.1)(0.0, np.ones((J, 3)), np.ones(J, bool))


# --- line of sight -------------------------------------------------------------------------------


def _descendants(skeleton: Skeleton, joint: int) -> list[int]:
    """The joint and every joint below it (parents precede children)."""
    below = [joint]
    for j in range(joint + 1, skeleton.num_joints):
        if skeleton.parents[j] in below:
            below.append(j)
    return below


def _scene(box: tuple[np.ndarray, np.ndarray, int] | None = None) -> tuple[LineOfSight, np.ndarray, HumanReplay]:
    """The idle clip's first pose at the origin, facing +x; optionally a static box (centre, half sizes, group)."""
    clip = idle(duration=0.2, seed=0)
    spec = build_human_spec(clip.skeleton)
    if box is not None:
        center, half, group = box
        bits = 0 if group == VISUAL_GEOM_GROUP else 1
        spec.worldbody.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, pos=center, size=half, group=group,
                                contype=bits, conaffinity=bits)
    model = spec.compile()
    data = mujoco.MjData(model)
    replay = HumanReplay(model, data, clip.skeleton, clip)
    replay.set_time(0.0)
    return LineOfSight(model, data, replay.layout, CAMERA_FRONT), replay.joint_positions_world(), replay


def _box_in_front_of(joints: list[int], positions: np.ndarray, x_box: float = 0.35) -> tuple[np.ndarray, np.ndarray]:
    """A thin box at x = x_box covering the camera's rays to ``joints`` with 1.5 cm to spare (centre, half sizes)."""
    fraction = (x_box - CAMERA_FRONT[0]) / (positions[joints, 0] - CAMERA_FRONT[0])
    crossings = CAMERA_FRONT + fraction[:, None] * (positions[joints] - CAMERA_FRONT)
    low, high = crossings.min(0) - 0.015, crossings.max(0) + 0.015
    center, half = (low + high) / 2.0, (high - low) / 2.0
    center[0], half[0] = x_box, 0.02
    return center, half


def test_line_of_sight_front_view_sees_everything() -> None:
    los, positions, _ = _scene()
    assert los.visible_from_camera(positions).all()


def test_box_hides_exactly_the_right_forearm() -> None:
    _, positions, _ = _scene()
    forearm = _descendants(SKELETON, SKELETON.index("RightForeArm"))  # elbow, wrist, hand, thumb
    center, half = _box_in_front_of(forearm, positions)
    los, positions_box, _ = _scene((center, half, 0))
    np.testing.assert_allclose(positions_box, positions)
    out = OcclusionPipeline([los])(0.0, positions_box)
    assert sorted(np.flatnonzero(~out.visible)) == sorted(forearm)
    # the same box as a visual-only geom occludes nothing
    los_visual, positions_visual, _ = _scene((center, half, VISUAL_GEOM_GROUP))
    assert los_visual.visible_from_camera(positions_visual).all()


def test_other_limbs_occlude_but_own_limb_does_not() -> None:
    los, positions, _ = _scene()
    los.camera_pos_world = CAMERA_LEFT  # the body's left side: the trunk and left arm are in front
    visible = los.visible_from_camera(positions)
    right_arm = [SKELETON.index(n) for n in ("RightArm", "RightForeArm", "RightHand", "R_Wrist_End")]
    assert not visible[right_arm].any()
    left_arm = [SKELETON.index(n) for n in ("LeftArm", "LeftForeArm", "LeftHand")]
    assert visible[left_arm].all()


def test_own_limb_hides_its_joints_unless_self_occlusion_is_off() -> None:
    los, positions, _ = _scene()
    fingertip = positions[SKELETON.index("R_Wrist_End")]
    below_the_hand = fingertip + np.array([0.0, 0.0, -0.4])  # looking up the hanging arm
    right_arm = [SKELETON.index(n) for n in ("RightArm", "RightForeArm", "RightHand")]
    los.camera_pos_world = below_the_hand
    assert not los.visible_from_camera(positions)[right_arm].any()  # behind the hand and forearm
    hit_limbs = {los.layout.limbs[los.layout.geom_limb[g]] for g in los._geom_id[right_arm]}
    assert hit_limbs == {"right_arm"}  # every ray first met the arm itself ...
    depth = np.linalg.norm(positions[right_arm] - los.camera_pos_world, axis=-1)
    assert (los._dist[right_arm] < depth - los.layout.joint_radius[right_arm] - 0.1).all()  # ... well before
    old_rule = LineOfSight(los.model, los.data, los.layout, below_the_hand, self_occlusion=False)
    assert old_rule.visible_from_camera(positions)[right_arm].all()


def test_line_of_sight_is_deterministic_and_checks_groups() -> None:
    los, positions, _ = _scene()
    assert isinstance(los, Stage)
    first = OcclusionPipeline([los], seed=1)(0.0, positions).visible
    second = OcclusionPipeline([los], seed=2)(0.0, positions).visible
    np.testing.assert_array_equal(first, second)
    with pytest.raises(ValueError, match="geomgroup"):
        LineOfSight(los.model, los.data, los.layout, CAMERA_FRONT, geomgroup=(1, 1))


# --- cameras ---------------------------------------------------------------------------------------


def test_camera_field_of_view_and_range() -> None:
    los, positions, _ = _scene()
    head, foot = SKELETON.index("Head"), SKELETON.index("RightFoot")
    wide = Camera("wide", CAMERA_FRONT, positions[head])
    assert wide.in_view(positions, *wide.pose(los.data)).all()  # no limits: everything
    narrow = Camera("narrow", CAMERA_FRONT, positions[head], fov_deg=(10.0, 10.0))
    seen = narrow.in_view(positions, *narrow.pose(los.data))
    assert seen[head] and not seen[foot]  # the foot is ~28 deg below the axis
    away = Camera("away", CAMERA_FRONT, CAMERA_FRONT + [1.0, 0.0, 0.0], fov_deg=(90.0, 90.0))
    assert not away.in_view(positions, *away.pose(los.data)).any()  # looking away from the human
    near = Camera("near", CAMERA_FRONT, positions[head], range_m=(0.0, 1.0))
    assert not near.in_view(positions, *near.pose(los.data)).any()  # the human is 2.5 m away
    with pytest.raises(ValueError, match="fov_deg"):
        Camera("bad", CAMERA_FRONT, positions[head], fov_deg=(200.0, 10.0))
    with pytest.raises(ValueError, match="range_m"):
        Camera("bad", CAMERA_FRONT, positions[head], range_m=(2.0, 1.0))


def test_cameras_union_seen_by_and_depth() -> None:
    """The left camera sees nothing of the right arm, the front one all of it; together they see the union,
    and each joint's depth is the distance to the nearest camera that saw it."""
    los, positions, _ = _scene()
    chest = positions[SKELETON.index("Spine1")]
    cameras = Cameras([Camera("front", CAMERA_FRONT, chest), Camera("left", CAMERA_LEFT, chest)], los.data, los)
    out = OcclusionPipeline([cameras])(0.0, positions)
    right_arm = [SKELETON.index(n) for n in ("RightArm", "RightForeArm", "RightHand")]
    assert cameras.seen_by[0, right_arm].all() and not cameras.seen_by[1, right_arm].any()
    np.testing.assert_array_equal(out.visible, cameras.seen_by.any(axis=0))
    np.testing.assert_allclose(cameras.depth_m[right_arm], np.linalg.norm(positions[right_arm] - CAMERA_FRONT, axis=-1))
    left_only = Cameras([Camera("left", CAMERA_LEFT, chest)], los.data, los)
    assert not OcclusionPipeline([left_only])(0.0, positions).visible[right_arm].any()
    assert np.isnan(left_only.depth_m[right_arm]).all()


def test_a_mounted_camera_moves_with_its_body_and_sees_through_it() -> None:
    """A camera inside the head, looking forward: it moves with the head and the head's own geom does not
    block it (the mount body is excluded from its rays)."""
    los, positions, replay = _scene()
    head = los.model.body(f"{los.layout.name_prefix}/Head").id
    camera = Camera("eyes", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), body=head)
    origin, rotation = camera.pose(los.data)
    np.testing.assert_allclose(origin, los.data.xpos[head])
    np.testing.assert_allclose(rotation[:, 2], los.data.xmat[head].reshape(3, 3)[:, 0], atol=1e-12)
    assert Cameras([camera], los.data, los)(0.0, positions, np.ones(J, bool)).visible.any()


# --- tracker errors --------------------------------------------------------------------------------


def test_default_noise_is_the_iid_noise_and_correlation_keeps_sigma() -> None:
    truth = np.zeros((J, 3))
    rng = np.random.default_rng(np.random.SeedSequence(3).spawn(1)[0])
    first = OcclusionPipeline([GaussianNoise(0.02)], seed=3)(0.0, truth).positions
    np.testing.assert_allclose(first, rng.normal(0.0, 1.0, (J, 3)) * 0.02)  # one draw per coordinate
    pipeline = OcclusionPipeline([GaussianNoise(0.02, correlation_s=0.2, dt=DT)], seed=3)
    noise = np.array([pipeline(k * DT, truth).positions for k in range(4000)])[:, :, 0]  # (T, J)
    assert noise.std() == pytest.approx(0.02, rel=0.05)
    lag1 = np.mean(noise[1:] * noise[:-1]) / noise.var()
    assert lag1 == pytest.approx(np.exp(-DT / 0.2), abs=0.03)


def test_noise_grows_with_the_observing_cameras_depth() -> None:
    los, positions, _ = _scene()
    chest = positions[SKELETON.index("Spine1")]
    cameras = Cameras([Camera("front", CAMERA_FRONT, chest, fov_deg=(90.0, 90.0), pixel_noise_px=2.0,
                              width_px=640)], los.data, los)
    noise = GaussianNoise(0.005, per_m=0.01, depth_source=cameras)
    OcclusionPipeline([cameras, noise])(0.0, positions)
    pixel = cameras.depth_m * 2.0 * 2.0 * np.tan(np.radians(45.0)) / 640
    depth = np.nan_to_num(cameras.depth_m)  # 0 where no camera saw the joint (it is hidden anyway)
    np.testing.assert_allclose(noise.sigma(J), 0.005 + 0.01 * depth + np.nan_to_num(pixel))
    with pytest.raises(ValueError, match="depth_source"):
        GaussianNoise(0.005, per_m=0.01)


def test_outliers_rate_and_distance() -> None:
    pipeline = OcclusionPipeline([Outliers(0.1, 0.3)], seed=1)
    offsets = np.array([np.linalg.norm(pipeline(k * DT, np.zeros((J, 3))).positions, axis=-1) for k in range(2000)])
    moved = offsets > 0
    assert moved.mean() == pytest.approx(0.1, abs=0.01)
    np.testing.assert_allclose(offsets[moved], 0.3)


def test_left_right_swaps_exchange_whole_limbs() -> None:
    pairs = mirror_pairs(SKELETON)
    left, right = (np.array(x) for x in pairs["arms"])
    assert [SKELETON.joint_names[j] for j in right[:4]] == ["RightShoulder", "RightArm", "RightForeArm", "RightHand"]
    assert SKELETON.joint_names[left[list(right).index(SKELETON.index("R_Wrist_End"))]] == "L_Wrist_End"
    positions = np.arange(J * 3, dtype=float).reshape(J, 3)
    always = OcclusionPipeline([LeftRightSwaps(1.0, pairs)], seed=0)(0.0, positions).positions
    np.testing.assert_array_equal(always[left], positions[right])
    np.testing.assert_array_equal(always[right], positions[left])
    trunk = [SKELETON.index(n) for n in ("Hips", "Spine1", "Head")]
    np.testing.assert_array_equal(always[trunk], positions[trunk])
    rate = np.mean([(OcclusionPipeline([LeftRightSwaps(0.2, pairs)], seed=k)(0.0, positions).positions[left]
                     != positions[left]).any() for k in range(2000)])
    assert rate == pytest.approx(1 - 0.8 * 1.0, abs=0.03)  # the arms pair: p
