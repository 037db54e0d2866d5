"""Tests for sim.human: the MJCF human compiles and round-trips through XML, replay equals unimask's FK."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from sim.clips import load_cmu_clip, load_h36m_clip, smooth_clip
from sim.human import (
    HUMAN_CONAFFINITY,
    HUMAN_CONTYPE,
    HUMAN_GEOM_GROUP,
    R_WORLD_FROM_SKEL,
    ROBOT_CONAFFINITY,
    ROBOT_CONTYPE,
    attach_human,
    build_human_spec,
    export_xml,
    pair_static_geoms_with_human,
    skel_to_world,
)
from sim.human_replay import HumanLayout, HumanReplay, human_contacts
from unimask.data.bvh import BVHMotion, read_bvh
from unimask.data.synthetic import Clip, idle, reach_handover
from unimask.skeleton import Skeleton, cmu_skeleton, fk, h36m_skeleton

CMU_BVH = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "bvh" / "cmu_01_01.bvh"
H36M_FILE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "h36m" / "dataset" / "S5" / "walking_1.txt"
TOL_M = 1e-6
PLACE = (np.array([0.7, -0.4, 0.0]), 0.6)  # position [m], yaw [rad]


@pytest.fixture(scope="module")
def bvh() -> BVHMotion:
    if not CMU_BVH.is_file():
        pytest.skip(f"CMU BVH fixture {CMU_BVH} is absent (it lives in the shared data folder, not the repo)")
    return read_bvh(CMU_BVH)


@pytest.fixture(scope="module")
def handover() -> Clip:
    return reach_handover(reach_start=0.5, reach_duration=0.6, hold=0.4, retract_duration=0.6, fps=25.0, seed=1)


KINDS = pytest.mark.parametrize("kinematic", [True, False], ids=["mocap", "jointed"])


def _model(skeleton: Skeleton, kinematic: bool = True) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = build_human_spec(skeleton, kinematic=kinematic).compile()
    return model, mujoco.MjData(model)


def _fk_world(skeleton: Skeleton, local_rot: np.ndarray, root_pos: np.ndarray) -> np.ndarray:
    return skel_to_world(fk(skeleton, local_rot, root_pos), *PLACE)


# --- building ------------------------------------------------------------------------------------


@KINDS
@pytest.mark.parametrize("skeleton", [h36m_skeleton(32), cmu_skeleton(38)], ids=["h36m", "cmu"])
def test_compiles_and_xml_round_trips(skeleton: Skeleton, kinematic: bool) -> None:
    spec = build_human_spec(skeleton, kinematic=kinematic)
    model = spec.compile()
    assert model.nbody == skeleton.num_joints + 1
    if kinematic:  # mocap bodies: nothing for the physics to integrate
        assert (model.nq, model.nv, model.nmocap) == (0, 0, skeleton.num_joints)
    else:
        assert model.nq == 7 + 4 * (skeleton.num_joints - 1) and model.nv == 6 + 3 * (skeleton.num_joints - 1)
    for name in skeleton.joint_names:
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"human/{name}") >= 0
    reloaded = mujoco.MjModel.from_xml_string(export_xml(spec))
    assert (reloaded.nbody, reloaded.ngeom, reloaded.nq) == (model.nbody, model.ngeom, model.nq)
    np.testing.assert_allclose(reloaded.geom_size, model.geom_size, atol=1e-6)
    np.testing.assert_allclose(reloaded.body_pos, model.body_pos, atol=1e-5)  # the XML keeps 6 digits
    np.testing.assert_allclose(reloaded.body_mass, model.body_mass, rtol=1e-4)


def test_bvh_skeleton_compiles(bvh: BVHMotion) -> None:
    spec = build_human_spec(bvh.skeleton)
    model = spec.compile()
    assert model.nbody == bvh.skeleton.num_joints + 1
    assert mujoco.MjModel.from_xml_string(export_xml(spec)).ngeom == model.ngeom


@KINDS
def test_rest_pose_bodies_are_world_aligned_offsets(kinematic: bool) -> None:
    skeleton = h36m_skeleton(32)
    model, data = _model(skeleton, kinematic)
    mujoco.mj_kinematics(model, data)  # qpos0: every joint at identity, root at its rest offset
    layout = HumanLayout.from_model(model, skeleton)
    rest = fk(skeleton, np.broadcast_to(np.eye(3), (skeleton.num_joints, 3, 3)))
    np.testing.assert_allclose(data.xpos[layout.body_ids], rest @ R_WORLD_FROM_SKEL.T, atol=TOL_M)


def test_geom_names_radii_groups_and_bits() -> None:
    model, _ = _model(h36m_skeleton(32))

    def geom(name: str) -> int:
        geom_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        assert geom_id >= 0, name
        return geom_id

    radii = {"human/right_leg/RightLeg": 0.06, "human/right_leg/RightFoot": 0.05,  # thigh, shin
             "human/right_arm/RightForeArm": 0.04, "human/right_arm/RightHand": 0.035,  # upper arm, forearm
             "human/trunk/Neck": 0.10, "human/trunk/Head_Site": 0.09}  # trunk, head
    for name, radius in radii.items():
        assert model.geom_size[geom(name), 0] == pytest.approx(radius)
    assert model.geom_type[geom("human/trunk/Head_Site")] == mujoco.mjtGeom.mjGEOM_SPHERE
    assert model.geom_type[geom("human/left_leg/LeftLeg")] == mujoco.mjtGeom.mjGEOM_CAPSULE
    # zero-length bones and the clavicle roots that repeat the spine-to-neck bone get no geom
    for name in ("human/right_arm/RightHandThumb", "human/trunk/RightShoulder", "human/trunk/LeftShoulder"):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) < 0
    assert set(model.geom_group) == {HUMAN_GEOM_GROUP}
    assert set(model.geom_contype) == {HUMAN_CONTYPE} and set(model.geom_conaffinity) == {HUMAN_CONAFFINITY}


def test_radius_scale_and_bad_arguments() -> None:
    skeleton = h36m_skeleton(32)
    base = build_human_spec(skeleton).compile()
    thick = build_human_spec(skeleton, radius_scale=1.5).compile()
    np.testing.assert_allclose(thick.geom_size[:, 0], 1.5 * base.geom_size[:, 0])
    with pytest.raises(ValueError, match="radius_scale"):
        build_human_spec(skeleton, radius_scale=0.0)
    with pytest.raises(ValueError, match="name_prefix"):
        build_human_spec(skeleton, name_prefix="a/b")


def _probe_scene(clip: Clip, probe_joints: list[str], t: float, kinematic: bool) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Floor, the human posed at ``t`` and one robot link (a sphere on a slide joint, as a robot's links
    move) at each named joint. A geom welded to the world never collides with a mocap body, so a robot
    link must hang from a joint to touch the kinematic human, as every robot's links do."""
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3.0, 3.0, 0.1])
    frame = min(int(round(t * clip.fps)), clip.num_frames - 1)
    for name in probe_joints:
        link = spec.worldbody.add_body(name=f"link_{name}", pos=skel_to_world(clip.positions()[frame, clip.skeleton.index(name)]))
        link.add_joint(name=f"slide_{name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, 0.0, 1.0])
        link.add_geom(name=f"robot_{name}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0],
                      contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY)
    attach_human(spec, clip.skeleton, kinematic=kinematic)
    model = spec.compile()
    data = mujoco.MjData(model)
    HumanReplay(model, data, clip.skeleton, clip).set_time(t)
    mujoco.mj_forward(model, data)
    return model, data


@KINDS
def test_a_static_link_touches_the_human_as_before(kinematic: bool) -> None:
    """A link welded to the world (a robot's base) and a mocap body never collide in MuJoCo: the explicit
    pairs of pair_static_geoms_with_human restore the contacts the jointed tree had."""
    clip = idle(duration=0.2, seed=0)
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3.0, 3.0, 0.1])
    fingertip_world = skel_to_world(clip.positions()[0, clip.skeleton.index("R_Wrist_End")])
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0], pos=fingertip_world,
                            contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY)  # unnamed, as in many MJCF files
    attach_human(spec, clip.skeleton, kinematic=kinematic)
    human_geoms = sum(1 for g in spec.geoms if g.name.startswith("human/"))
    assert pair_static_geoms_with_human(spec) == human_geoms  # every human geom with the link, not the floor
    model = spec.compile()
    data = mujoco.MjData(model)
    HumanReplay(model, data, clip.skeleton, clip).set_time(0.0)
    mujoco.mj_forward(model, data)
    contacts = human_contacts(model, data)
    assert ("human/right_arm/R_Wrist_End", "static_geom1") in contacts
    assert {other for _, other in contacts} == {"static_geom1"}  # no floor


@KINDS
def test_attach_into_scene_and_contacts_only_with_robot(kinematic: bool) -> None:
    clip = idle(duration=0.2, seed=0)
    model, data = _probe_scene(clip, ["R_Wrist_End"], 0.0, kinematic)
    contacts = [(human, other.replace("robot_R_Wrist_End", "robot_link")) for human, other in human_contacts(model, data)]
    assert ("human/right_arm/R_Wrist_End", "robot_link") in contacts  # the hand capsule
    assert {other for _, other in contacts} == {"robot_link"}  # no floor, no self contacts
    assert all(name.startswith("human/right_arm/") for name, _ in contacts)


def test_kinematic_human_reports_the_contacts_of_the_jointed_one(handover: Clip) -> None:
    """Same geoms in the same places, the same contacts with the same depths, through a moving reach."""
    probes = ["R_Wrist_End", "RightForeArm", "Head", "LeftLeg", "Spine1"]
    for t in np.linspace(0.0, handover.duration, 7):
        got, want = (_probe_scene(handover, probes, float(t), kinematic) for kinematic in (True, False))
        human = [g for g in range(got[0].ngeom) if got[0].geom(g).name.startswith("human/")]
        names = [got[0].geom(g).name for g in human]
        assert names == [want[0].geom(g).name for g in human]
        np.testing.assert_allclose(got[1].geom_xpos[human], want[1].geom_xpos[human], atol=1e-12)
        np.testing.assert_allclose(got[1].geom_xmat[human], want[1].geom_xmat[human], atol=1e-12)
        contacts = human_contacts(*got)
        assert contacts == human_contacts(*want) and len(contacts) >= len(probes)
        np.testing.assert_allclose(sorted(got[1].contact.dist[: got[1].ncon]),
                                   sorted(want[1].contact.dist[: want[1].ncon]), atol=1e-12)


# --- replay --------------------------------------------------------------------------------------


@KINDS
def test_replay_equals_fk_every_frame(handover: Clip, kinematic: bool) -> None:
    model, data = _model(handover.skeleton, kinematic)
    replay = HumanReplay(model, data, handover.skeleton, handover, position_world=PLACE[0], yaw=PLACE[1])
    expected = _fk_world(handover.skeleton, handover.local_rot, handover.root_pos)  # (T, J, 3)
    for k, t in enumerate(handover.times()):
        replay.set_time(float(t))
        np.testing.assert_allclose(replay.joint_positions_world(), expected[k], atol=TOL_M)


def test_replay_at_50hz_control_of_25hz_clip(handover: Clip) -> None:
    model, data = _model(handover.skeleton)
    replay = HumanReplay(model, data, handover.skeleton, handover, position_world=PLACE[0], yaw=PLACE[1])
    expected = _fk_world(handover.skeleton, handover.local_rot, handover.root_pos)
    control_dt = 1.0 / 50.0
    steps = int(round((handover.num_frames - 1) * 2))
    for k in range(steps + 1):
        replay.set_time(k * control_dt)
        got = replay.joint_positions_world()
        if k % 2 == 0:  # an original frame time
            np.testing.assert_allclose(got, expected[k // 2], atol=TOL_M)
        else:  # half-way: close to the mean of the two neighbouring frames
            mean = 0.5 * (expected[k // 2] + expected[k // 2 + 1])
            assert np.abs(got - mean).max() < 0.01


@KINDS
@pytest.mark.parametrize("fps", [25.0, 30.0, 50.0, 120.0])
def test_replay_any_clip_rate(fps: float, kinematic: bool) -> None:
    clip = idle(duration=0.5, fps=fps, seed=2)
    model, data = _model(clip.skeleton, kinematic)
    replay = HumanReplay(model, data, clip.skeleton, clip, position_world=PLACE[0], yaw=PLACE[1])
    assert replay.duration == pytest.approx(clip.duration)
    expected = _fk_world(clip.skeleton, clip.local_rot, clip.root_pos)
    for k in range(0, clip.num_frames, 3):
        replay.set_time(k / fps)
        np.testing.assert_allclose(replay.joint_positions_world(), expected[k], atol=TOL_M)
    replay.set_time(10.0 * clip.duration)  # beyond the end: the last frame
    np.testing.assert_allclose(replay.joint_positions_world(), expected[-1], atol=TOL_M)
    replay.set_time(-1.0)  # before the start: the first frame
    np.testing.assert_allclose(replay.joint_positions_world(), expected[0], atol=TOL_M)


def test_bvh_clip_replays_at_120hz(bvh: BVHMotion) -> None:
    model, data = _model(bvh.skeleton)
    replay = HumanReplay(model, data, bvh.skeleton, bvh, position_world=PLACE[0], yaw=PLACE[1])
    assert replay.fps == pytest.approx(120.0, rel=1e-4)
    frames = range(0, bvh.num_frames, 97)
    expected = _fk_world(bvh.skeleton, bvh.local_rot[list(frames)], bvh.root_pos[list(frames)])
    for i, k in enumerate(frames):
        replay.set_time(k / bvh.fps)
        np.testing.assert_allclose(replay.joint_positions_world(), expected[i], atol=TOL_M)


def test_set_time_zeroes_human_qvel_and_placement_maps_frames() -> None:
    clip = idle(duration=0.3, seed=0)
    model, data = _model(clip.skeleton, kinematic=False)  # only the jointed tree has a qvel
    data.qvel[:] = 1.0
    replay = HumanReplay(model, data, clip.skeleton, clip)
    replay.set_time(0.1)
    assert not data.qvel.any()
    root = replay.joint_positions_world()[0]
    replay.place((1.0, 2.0, 0.0), yaw=math.pi / 2)
    replay.set_time(0.1)
    # yaw +90°: world +x (the body's forward at yaw 0) turns into +y
    np.testing.assert_allclose(replay.joint_positions_world()[0], [1.0 - root[1], 2.0 + root[0], root[2]], atol=TOL_M)


def test_replay_errors_name_the_problem() -> None:
    clip = idle(duration=0.2, seed=0)
    model, data = _model(cmu_skeleton(38))
    with pytest.raises(KeyError, match="human prefixes in the model: human"):
        HumanReplay(model, data, clip.skeleton, clip)
    model, data = _model(clip.skeleton)
    longer = Skeleton("long", clip.skeleton.joint_names, clip.skeleton.parents, 1.1 * clip.skeleton.offsets)
    with pytest.raises(ValueError, match="offsets differ"):
        HumanReplay(model, data, longer, clip)
    with pytest.raises(ValueError, match=r"needs \(T, 32, 3, 3\)"):
        HumanReplay(model, data, clip.skeleton, type("C", (), {"fps": 25.0, "local_rot": np.zeros((3, 5, 3, 3)),
                                                               "root_pos": np.zeros((3, 3))})())


# --- Human3.6M exp-map clips ---------------------------------------------------------------------


def test_h36m_clip_loader_matches_dataset_positions() -> None:
    if not H36M_FILE.is_file():
        pytest.skip(f"Human3.6M fixture {H36M_FILE} is absent (it lives in the shared data folder, not the repo)")
    from unimask.data.h36m import load_sequence

    clip = load_h36m_clip(H36M_FILE)
    sequence = load_sequence(H36M_FILE, frame="world")
    assert clip.name == "S5_walking_1" and clip.fps == 25.0 and clip.num_frames == sequence.num_frames
    shift = _assert_grounded_rigid_shift_and_replayed(clip, sequence.positions)
    np.testing.assert_allclose(shift[[0, 2]], 0.0, atol=1e-9)  # only a vertical shift


def _assert_grounded_rigid_shift_and_replayed(clip: Clip, dataset_positions: np.ndarray) -> np.ndarray:
    """The clip's lowest joint on the ground, its positions the dataset's moved by one rigid shift (returned),
    and the MJCF human replaying it at 2 s (frame 50 at 25 Hz) where forward kinematics puts it."""
    positions = clip.positions()
    assert positions[..., 1].min() == pytest.approx(0.0, abs=1e-9)  # lowest joint on the ground
    shift = positions[0, 0] - dataset_positions[0, 0]
    np.testing.assert_allclose(positions, dataset_positions + shift, atol=TOL_M)  # one rigid shift
    model, data = _model(clip.skeleton)
    replay = HumanReplay(model, data, clip.skeleton, clip)
    replay.set_time(2.0)
    np.testing.assert_allclose(replay.joint_positions_world(), skel_to_world(positions[50]), atol=TOL_M)
    return shift



def test_smooth_clip_removes_jitter_and_keeps_the_motion() -> None:
    """A seeded reach with its wrist angle jittered by 0.1 rad per frame: a 4 Hz low-pass takes most of the
    jitter out (second differences) and part of the error; on the clean reach it moves nothing by 2 mm."""
    clean = reach_handover(seed=0, duration=6.0)
    sk = clean.skeleton
    rng = np.random.default_rng(0)
    noisy_rot = clean.local_rot.copy()
    wrist = sk.index("RightHand")
    for frame in range(clean.num_frames):  # jitter the wrist angle by ~0.1 rad per frame
        axis = rng.normal(size=3)
        angle = 0.1 * rng.standard_normal()
        noisy_rot[frame, wrist] = noisy_rot[frame, wrist] @ _axis_angle(axis, angle)
    noisy = dataclasses.replace(clean, local_rot=noisy_rot)
    smooth = smooth_clip(noisy, 4.0)
    end = sk.index("R_Wrist_End")

    def jitter(clip: Clip) -> float:
        return float(np.median(np.linalg.norm(np.diff(clip.positions()[:, end], 2, axis=0), axis=-1)))

    assert jitter(smooth) < 0.25 * jitter(noisy)
    noise_left = np.linalg.norm(smooth.positions() - clean.positions(), axis=-1)[:, end]
    noise_added = np.linalg.norm(noisy.positions() - clean.positions(), axis=-1)[:, end]
    assert np.sqrt(np.mean(noise_left ** 2)) < 0.7 * np.sqrt(np.mean(noise_added ** 2))
    assert np.abs(smooth_clip(clean, 4.0).positions() - clean.positions()).max() < 0.002  # the reach itself stays
    assert smooth.meta["smooth_hz"] == 4.0 and smooth.num_frames == clean.num_frames
    np.testing.assert_allclose(np.linalg.det(smooth.local_rot), 1.0, atol=1e-9)  # still rotations



def test_smooth_clip_follows_a_rotation_through_180_degrees() -> None:
    """A joint turning steadily from 150 to 210 degrees: its quaternion's sign flips at 180 degrees as
    scipy writes it, which a filter on raw components would average into nonsense."""
    clip = idle(seed=0, duration=4.0)
    angles = np.radians(np.linspace(150.0, 210.0, clip.num_frames))
    local = clip.local_rot.copy()
    local[:, 1] = np.stack([_axis_angle(np.array([0.0, 1.0, 0.0]), a) for a in angles])
    smooth = smooth_clip(dataclasses.replace(clip, local_rot=local), 2.0)
    error = np.einsum("tij,tij->t", smooth.local_rot[:, 1], local[:, 1])  # trace(R_a^T R_b) = 1 + 2 cos(angle)
    assert np.degrees(np.arccos(np.clip((error - 1) / 2, -1, 1))).max() < 0.5

def test_smooth_clip_rejects_a_cutoff_above_nyquist() -> None:
    clip = idle(seed=0, duration=2.0)
    with pytest.raises(ValueError, match="cutoff must be in"):
        smooth_clip(clip, clip.fps / 2)


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


CMU_FILE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "cmu_mocap" / "test" / "walking" / "walking_1.txt"


def test_cmu_clip_loader_matches_dataset_positions() -> None:
    if not CMU_FILE.is_file():
        pytest.skip(f"CMU-Mocap fixture {CMU_FILE} is absent (it lives in the shared data folder, not the repo)")
    from unimask.data.cmu import load_sequence

    clip = load_cmu_clip(CMU_FILE)
    sequence = load_sequence(CMU_FILE, frame="world")
    assert clip.name == "cmu_walking_1" and clip.fps == 25.0 and clip.num_frames == sequence.num_frames
    np.testing.assert_allclose(clip.positions()[0, 0, [0, 2]], 0.0, atol=1e-9)  # starts above the origin
    _assert_grounded_rigid_shift_and_replayed(clip, sequence.positions)

def test_export_before_compiling_reloads() -> None:
    xml = export_xml(build_human_spec(h36m_skeleton(32)))
    assert mujoco.MjModel.from_xml_string(xml).nbody == 33
