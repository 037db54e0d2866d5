"""Retargeting: arm IK reaches, clamps and rejects bad input; the avatar follows clean synthetic motion.

The mean keypoint errors of the clip test are printed; see them with
``python -m pytest tests/test_retarget.py -q -s -k clip``.
"""

from __future__ import annotations

import dataclasses
import time

import mujoco
import numpy as np
import pytest

from sim.assets import avatar_spec, load_scene_spec
from sim.retarget import (
    H36M_AVATAR_MAP,
    ArmRetargeter,
    AvatarRetargeter,
    avatar_segment_lengths,
    keypoint_error,
    scale_keypoints,
)
from unimask.data.synthetic import reach_handover, walk
from unimask.skeleton import Skeleton, h36m_skeleton

R_WORLD_FROM_SKEL = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # world = (z, x, y)
REACHABLE_WORLD = [  # in front of the robot, over the human area and beside the table [m]
    (0.50, -0.20, 1.10),
    (0.60, 0.30, 1.30),
    (0.90, 0.45, 0.95),
    (0.40, 0.00, 0.90),
    (1.10, -0.50, 1.40),
]
PHYSICS_S = 1.0


@pytest.fixture
def arm_sim() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = load_scene_spec("arm7").compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.fixture(scope="module")
def avatar_model() -> mujoco.MjModel:
    return avatar_spec().compile()


def _world(points_skel: np.ndarray) -> np.ndarray:
    return points_skel @ R_WORLD_FROM_SKEL.T


def _ee_pos(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    return data.site_xpos[model.site("ee").id]


# --- Arm -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("target", REACHABLE_WORLD)
def test_arm_reaches_target_in_ik_and_in_physics(arm_sim, target) -> None:
    model, data = arm_sim
    ik = ArmRetargeter(model, data)
    command = ik.solve(target, iterations=60)
    assert not command.clamped
    assert command.position_error < 0.01
    assert command.position_error < 1e-3  # converged IK is far better than the 1 cm budget
    data.ctrl[:] = command.ctrl
    for _ in range(round(PHYSICS_S / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert np.linalg.norm(_ee_pos(model, data) - np.asarray(target)) < 0.01


def test_arm_tracks_a_moving_target_with_few_iterations(arm_sim) -> None:
    model, data = arm_sim
    ik = ArmRetargeter(model, data, iterations=3)
    ik.solve(REACHABLE_WORLD[0], iterations=60)
    errors, iterations, start = [], 0, time.perf_counter()
    for k in range(100):  # a 1 Hz circle of 10 cm radius sampled at 100 Hz
        angle = 2.0 * np.pi * k / 100.0
        target = np.asarray(REACHABLE_WORLD[0]) + 0.1 * np.array([0.0, np.cos(angle) - 1.0, np.sin(angle)])
        command = ik.solve(target)
        errors.append(command.position_error)
        iterations += command.iterations
    rate = iterations / (time.perf_counter() - start)
    print(f"\narm IK: {rate:.0f} iterations/s, max tracking error {max(errors) * 1000:.2f} mm")
    assert max(errors) < 0.01


def test_arm_orientation_target(arm_sim) -> None:
    model, data = arm_sim
    q_goal = data.qpos.copy()
    q_goal[:7] = [0.4, 0.7, -0.3, 1.2, 0.5, 0.6, -0.4]  # a reachable pose defines a reachable (pos, quat)
    goal = mujoco.MjData(model)
    goal.qpos[:] = q_goal
    mujoco.mj_kinematics(model, goal)
    pos = goal.site_xpos[model.site("ee").id].copy()
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, goal.site_xmat[model.site("ee").id])
    ik = ArmRetargeter(model, data)
    command = ik.solve(pos, quat, iterations=100)
    assert command.position_error < 1e-3
    reached = np.empty(4)
    mujoco.mju_mat2Quat(reached, ik.configuration.data.site_xmat[ik.ik_model.site("ee").id])
    angle = 2.0 * np.arccos(min(1.0, abs(float(np.dot(reached, quat)))))
    assert angle < 0.01  # [rad]


def test_arm_clamps_unreachable_target(arm_sim) -> None:
    model, data = arm_sim
    ik = ArmRetargeter(model, data)
    far = np.array([-2.0, 0.5, 1.2])
    command = ik.solve(far, iterations=100)
    assert command.clamped
    radius = np.linalg.norm(command.target_pos_world - ik.reach_center_world())
    assert radius == pytest.approx(ik.reach_margin * ik.reach, rel=1e-6)
    direction = (far - ik.reach_center_world()) / np.linalg.norm(far - ik.reach_center_world())
    np.testing.assert_allclose(command.target_pos_world, ik.reach_center_world() + radius * direction, atol=1e-9)
    assert command.position_error < 0.01
    assert 0.95 < ik.reach < 1.05  # the arm's stretched length [m]


def test_arm_gripper_commands(arm_sim) -> None:
    model, data = arm_sim
    ik = ArmRetargeter(model, data)
    assert ik.gripper_joints == ("finger_left_joint", "finger_right_joint")
    np.testing.assert_allclose(ik.solve(REACHABLE_WORLD[0], gripper="open").gripper_targets, [0.04, 0.04])
    np.testing.assert_allclose(ik.solve(REACHABLE_WORLD[0], gripper="closed").gripper_targets, [0.0, 0.0])
    command = ik.solve(REACHABLE_WORLD[0], gripper=0.5)
    np.testing.assert_allclose(command.gripper_targets, [0.02, 0.02])
    data.ctrl[:] = command.ctrl
    for _ in range(1000):  # the fingers are damped to close at about 0.2 m/s
        mujoco.mj_step(model, data)
    fingers = [data.qpos[model.joint(n).qposadr[0]] for n in ik.gripper_joints]
    np.testing.assert_allclose(fingers, [0.02, 0.02], atol=1e-3)
    with pytest.raises(ValueError, match="open, closed"):
        ik.solve(REACHABLE_WORLD[0], gripper="half")
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        ik.solve(REACHABLE_WORLD[0], gripper=1.5)


@pytest.mark.parametrize("bad", [(np.nan, 0.0, 1.0), (0.5, np.inf, 1.0), (0.5, 0.0)])
def test_arm_rejects_bad_targets(arm_sim, bad) -> None:
    model, data = arm_sim
    ik = ArmRetargeter(model, data)
    with pytest.raises(ValueError, match="target_pos_world"):
        ik.solve(bad)
    with pytest.raises(ValueError, match="quaternion"):
        ik.solve(REACHABLE_WORLD[0], (np.nan, 0.0, 0.0, 1.0))


def test_arm_unknown_site_lists_sites(arm_sim) -> None:
    model, data = arm_sim
    with pytest.raises(ValueError, match=r"no site 'gripper'.*\bee\b"):
        ArmRetargeter(model, data, ee_site="gripper")


# --- Avatar ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("make_clip", [walk, reach_handover], ids=["walk", "reach_handover"])
def test_avatar_follows_clean_clip(avatar_model, make_clip, record_property) -> None:
    clip = make_clip()
    joints_world = _world(clip.positions())  # (T, J, 3) [m]
    ik = AvatarRetargeter(avatar_model, mujoco.MjData(avatar_model), skeleton=clip.skeleton)
    errors, iterations, start = [], 0, time.perf_counter()
    lo, hi = avatar_model.jnt_range[[avatar_model.joint(n).id for n in ik.actuated_joints]].T
    for frame in joints_world:
        command = ik.retarget(frame)
        errors.append(command.error)
        iterations += command.iterations
        assert np.all(command.joint_targets >= lo - 1e-6) and np.all(command.joint_targets <= hi + 1e-6)
    rate = iterations / (time.perf_counter() - start)
    mean_error = float(np.mean(errors))
    record_property("mean_keypoint_error_m", mean_error)
    print(f"\navatar {clip.name}: mean keypoint error {mean_error * 1000:.2f} mm (max {max(errors) * 1000:.2f} mm) "
          f"over {clip.num_frames} frames, {iterations} IK iterations, {rate:.0f} iterations/s")
    assert mean_error <= 0.03


def test_avatar_tracks_retargeted_handover_under_physics() -> None:
    model = load_scene_spec("avatar").compile()
    data = mujoco.MjData(model)
    clip = reach_handover(fps=25.0)
    ik = AvatarRetargeter(model, data, skeleton=clip.skeleton)
    steps = round(1.0 / clip.fps / model.opt.timestep)
    anchor = model.body("avatar_anchor").mocapid[0]
    errors = []
    for f, frame in enumerate(_world(clip.positions())):
        command = ik.retarget(frame)
        data.ctrl[:] = command.ctrl
        data.mocap_pos[anchor], data.mocap_quat[anchor] = command.pelvis_pos_world, command.pelvis_quat_world
        if f == 0:
            data.qpos[:] = command.qpos
            mujoco.mj_forward(model, data)
        for _ in range(steps):
            mujoco.mj_step(model, data)
        errors.append(keypoint_error(model, data, {s: command.targets_world[s] for s in ik.mapping.error_sites}))
    assert np.isfinite(data.qpos).all()
    assert float(np.mean(errors)) < 0.02


def test_scaling_gives_avatar_bone_lengths_and_root_height(avatar_model) -> None:
    clip = walk(duration=1.0)
    frame = dict(zip(clip.skeleton.joint_names, _world(clip.positions()[10])))
    lengths = avatar_segment_lengths(avatar_model)
    targets = scale_keypoints(frame, lengths)
    for (parent, child), length in lengths.items():
        assert np.linalg.norm(targets[child] - targets[parent]) == pytest.approx(length, rel=1e-9)
        human = frame[child] - frame[parent]
        scaled = targets[child] - targets[parent]
        assert np.dot(human, scaled) / (np.linalg.norm(human) * np.linalg.norm(scaled)) == pytest.approx(1.0)
    legs = H36M_AVATAR_MAP.leg_bones
    ratio = sum(lengths[b] for b in legs) / sum(np.linalg.norm(frame[c] - frame[p]) for p, c in legs)
    assert targets["Hips"][2] == pytest.approx(ratio * frame["Hips"][2])
    np.testing.assert_allclose(targets["Hips"][:2], frame["Hips"][:2])
    moved = scale_keypoints(frame, lengths, offset_world=(0.0, 1.5, 0.0))
    np.testing.assert_allclose(moved["LeftHand"] - targets["LeftHand"], [0.0, 1.5, 0.0], atol=1e-12)


def test_keypoint_error_is_mean_site_distance(avatar_model) -> None:
    data = mujoco.MjData(avatar_model)
    mujoco.mj_kinematics(avatar_model, data)
    head = data.site_xpos[avatar_model.site("head").id]
    hand = data.site_xpos[avatar_model.site("left_hand").id]
    targets = {"head": head + [0.03, 0.0, 0.0], "left_hand": hand + [0.0, 0.0, 0.01]}
    assert keypoint_error(avatar_model, data, targets) == pytest.approx(0.02)
    with pytest.raises(ValueError, match=r"no site 'nose'.*left_hand"):
        keypoint_error(avatar_model, data, {"nose": head})


def test_avatar_accepts_dict_keypoints(avatar_model) -> None:
    clip = reach_handover()
    frame = _world(clip.positions()[0])
    ik = AvatarRetargeter(avatar_model, mujoco.MjData(avatar_model))
    command = ik.retarget(dict(zip(clip.skeleton.joint_names, frame)))
    assert command.error < 0.03
    assert command.joint_targets.shape == (len(ik.actuated_joints),) == (avatar_model.nu,)
    np.testing.assert_allclose(command.pelvis_pos_world, command.targets_world["pelvis"], atol=0.02)


def test_avatar_input_errors(avatar_model) -> None:
    clip = reach_handover()
    frame = _world(clip.positions()[0])
    points = dict(zip(clip.skeleton.joint_names, frame))
    ik = AvatarRetargeter(avatar_model, mujoco.MjData(avatar_model), skeleton=h36m_skeleton(32))
    with pytest.raises(ValueError, match="lack joints.*LeftHand"):
        ik.retarget({k: v for k, v in points.items() if k != "LeftHand"})
    with pytest.raises(ValueError, match="finite.*RightFoot"):
        ik.retarget({**points, "RightFoot": np.array([np.nan, 0.0, 0.0])})
    bad = frame.copy()
    bad[clip.skeleton.index("Head")] = np.inf
    with pytest.raises(ValueError, match="finite.*Head"):
        ik.retarget(bad)
    with pytest.raises(ValueError, match=r"shape \(32, 3\)"):
        ik.retarget(frame[:10])
    with pytest.raises(ValueError, match="needs a skeleton"):
        AvatarRetargeter(avatar_model, mujoco.MjData(avatar_model)).retarget(frame)


def test_avatar_skeleton_lacking_joints_is_named(avatar_model) -> None:
    tiny = Skeleton("tiny", ("Hips", "Spine1", "Head"), (-1, 0, 1), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="skeleton 'tiny' lacks joints.*Neck.*LeftArm"):
        AvatarRetargeter(avatar_model, mujoco.MjData(avatar_model), skeleton=tiny)


def test_avatar_unknown_names_list_valid_ones(avatar_model) -> None:
    data = mujoco.MjData(avatar_model)
    with pytest.raises(ValueError, match=r"no body 'hips'.*pelvis"):
        AvatarRetargeter(avatar_model, data, root_body="hips")
    sites = tuple((j, "left_palm" if s == "left_hand" else s) for j, s in H36M_AVATAR_MAP.sites)
    costs = tuple((s if s != "left_hand" else "left_palm", c) for s, c in H36M_AVATAR_MAP.costs)
    errors = tuple(s if s != "left_hand" else "left_palm" for s in H36M_AVATAR_MAP.error_sites)
    mapping = dataclasses.replace(H36M_AVATAR_MAP, sites=sites, costs=costs, error_sites=errors)
    with pytest.raises(ValueError, match=r"no site 'left_palm'.*left_hand"):
        AvatarRetargeter(avatar_model, data, mapping=mapping)


def _scene_with_extra_tree(robot: str) -> mujoco.MjModel:
    """The scene and ``robot`` plus an unrelated free-floating chain of ball joints (like a replayed human)."""
    spec = load_scene_spec(robot)
    body = spec.worldbody.add_body(name="extra_root", pos=[-1.0, 1.0, 1.0])
    body.add_freejoint(name="extra_free")
    for k in range(20):
        body.add_geom(size=[0.02, 0.0, 0.0], contype=0, conaffinity=0)
        body = body.add_body(name=f"extra_{k}", pos=[0.0, 0.0, 0.05])
        body.add_joint(name=f"extra_ball_{k}", type=mujoco.mjtJoint.mjJNT_BALL)
    body.add_geom(size=[0.02, 0.0, 0.0], contype=0, conaffinity=0)
    return spec.compile()


def test_arm_ik_runs_on_the_simulated_model_and_moves_only_the_arm() -> None:
    model = _scene_with_extra_tree("arm7")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    ik = ArmRetargeter(model, data)
    assert ik.ik_model is model and model.nv > 60
    command = ik.solve(REACHABLE_WORLD[1], iterations=60)
    assert command.position_error < 1e-3
    moved = np.flatnonzero(np.abs(ik.configuration.q - data.qpos) > 1e-9)
    arm_qpos = model.jnt_qposadr[[model.joint(name).id for name in ik.arm_joints]]
    assert set(moved) <= set(arm_qpos.tolist()) and len(moved) >= 3  # the extra tree and fingers stay put
    data.ctrl[:] = command.ctrl
    for _ in range(round(PHYSICS_S / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert np.linalg.norm(_ee_pos(model, data) - np.asarray(REACHABLE_WORLD[1])) < 0.01


def test_avatar_copy_matches_the_simulation_model() -> None:
    model = _scene_with_extra_tree("avatar")
    data = mujoco.MjData(model)
    ik = AvatarRetargeter(model, data)
    assert ik.ik_model.nq == 36 and model.nq > 100
    rng = np.random.default_rng(0)
    q_copy = np.array(ik.ik_model.qpos0)
    q_copy[:3] += rng.uniform(-0.3, 0.3, 3)
    lo, hi = ik.ik_model.jnt_range[1:].T
    q_copy[7:] = rng.uniform(lo, hi)
    for j in range(ik.ik_model.njnt):  # map by joint name, independently of the copy's own index maps
        width = 7 if j == 0 else 1
        src, dst = ik.ik_model.jnt_qposadr[j], model.joint(ik.ik_model.joint(j).name).qposadr[0]
        data.qpos[dst:dst + width] = q_copy[src:src + width]
    mujoco.mj_kinematics(model, data)
    copy_data = mujoco.MjData(ik.ik_model)
    copy_data.qpos[:] = q_copy
    mujoco.mj_kinematics(ik.ik_model, copy_data)
    for site in H36M_AVATAR_MAP.error_sites:
        np.testing.assert_allclose(copy_data.site_xpos[ik.ik_model.site(site).id],
                                   data.site_xpos[model.site(site).id], atol=1e-12)


def test_arm_ik_step_equals_mink_with_the_other_dofs_frozen() -> None:
    """The reduced QP (arm dofs only) gives mink's solution with a DofFreezingTask on everything else."""
    import mink

    from sim.ik import IK_DT, IK_SOLVER
    from sim.ik import solve_on_dofs as _solve_on_dofs

    model = _scene_with_extra_tree("arm7")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    ik = ArmRetargeter(model, data, velocity_limits=[1.0] * 7, control_dt=0.04)
    tasks = ik.tasks
    tasks[0].set_target(mink.SE3.from_translation(np.asarray(REACHABLE_WORLD[1])))
    frozen = [d for d in range(model.nv) if d not in set(ik.arm_dofs.tolist())]
    reference = mink.solve_ik(ik.configuration, tasks, IK_DT, IK_SOLVER, damping=ik.damping, limits=ik.limits,
                              constraints=[mink.DofFreezingTask(model, dof_indices=frozen)])
    reduced = _solve_on_dofs(ik.configuration, tasks, ik.limits, ik.damping, ik.arm_dofs)
    np.testing.assert_allclose(reduced, reference, atol=1e-7)
    assert np.abs(reduced[ik.arm_dofs]).max() > 1e-3 and not reduced[frozen].any()
