"""Handover rules: the built-in policy hands over on clean perception; contact, drop and timeout are caught."""

import mujoco
import numpy as np
import pytest

from sim.tasks.handover import HandoverConfig, HandoverTask
from sim.tasks.perception import PerceptionConfig
from unimask.data.synthetic import reach_handover

CLEAN = PerceptionConfig(line_of_sight=False)


def _task(config=None, perception=CLEAN, predictor="zero-velocity", seed=0, position=(0.0, 0.0)):
    clip = reach_handover(duration=13.5, seed=seed)
    return HandoverTask(clip, clip.skeleton, perception, predictor, config, seed=seed, human_position=position)


def _run(task):
    records = []
    while not task.done:
        records.append(task.step())
    return records


def test_clean_handover_succeeds_after_release_hold_and_carry_to_the_goal():
    task = _task()
    records = _run(task)
    m = task.metrics()
    assert m["outcome"] == "success" and m["success"]
    assert m["release_time_s"] < m["time_to_handover_s"] <= m["release_time_s"] + 0.1 + 0.04 + 1e-9
    assert m["time_to_goal_s"] >= m["time_to_handover_s"] + task.config.goal_hold_s
    assert records[-1].fingers_on_object == 2 and not records[-1].human_holds
    assert np.linalg.norm(task.data.body("handover_object").xpos - task.goal_point) <= task.config.goal_tolerance_m
    phases = [r.phase for r in records]
    assert phases[0] == "wait" and "approach" in phases and "close" in phases and phases[-1] == "carry"
    # Where the episode's time went: each phase's control periods, every built-in phase named, summing to it all.
    assert set(m["phase_s"]) == {"wait", "reach", "approach", "close", "carry"}
    assert m["phase_s"]["close"] == pytest.approx(phases.count("close") * task.dt)
    assert sum(m["phase_s"].values()) == pytest.approx(m["episode_s"])
    # The object stayed with the hand until the release: its true position tracked the hand end.
    held = [r for r in records if r.human_holds]
    object_at_release = task.hold_pose[0] - (task.carry_target - task.goal_point)
    assert np.linalg.norm(held[-1].object_true - object_at_release) < 0.05
    assert m["robot_human_contact_steps"] == 0 and m["min_gripper_hand_distance_m"] > 0.03


def test_timeout_when_the_robot_never_gets_there():
    task = _task(HandoverConfig(timeout_s=0.8))
    _run(task)
    assert task.outcome == "timeout" and task.metrics()["time_to_handover_s"] is None
    assert task.step_index == 20


def test_robot_touching_the_human_is_a_contact_failure():
    # the human one step closer to the table; without the IK's clearance the arm may be driven into them
    task = _task(HandoverConfig(ik_human_clearance_m=0.0), position=(0.45, 0.0))
    task.perceive()
    chest = task.data.xpos[task.replay.layout.body_ids[task.skeleton.index("Spine1")]].copy()
    for _ in range(40):  # drive the gripper into the chest (each solve moves the joints at most at their limits)
        task.act(task.arm.solve(chest).ctrl)
        if task.done:
            break
    assert task.outcome == "contact"
    assert task.first_contact[0].startswith("human/")


def test_without_carry_the_handover_itself_is_the_success():
    task = _task(HandoverConfig(carry=False))
    _run(task)
    m = task.metrics()
    assert m["success"] and m["time_to_goal_s"] == m["time_to_handover_s"]


@pytest.mark.parametrize("shape, mass", [("box", 1.5), ("capsule", 0.2), ("cylinder", 1.0)])
def test_every_object_shape_and_mass_is_carried(shape, mass):
    task = _task(HandoverConfig(object_shape=shape, object_mass_kg=(mass, mass)), seed=1)
    _run(task)
    body = task.model.body("handover_object").id
    assert task.outcome == "success" and task.object_shape == shape
    assert abs(task.model.body_mass[body] - mass) < 1e-9


def test_object_shape_and_mass_are_drawn_from_the_seed():
    draws = {(t.object_shape, round(t.object_mass_kg, 6)) for t in (_task(seed=s) for s in range(6))}
    assert len(draws) == 6 and len({shape for shape, _ in draws}) >= 2
    assert all(0.2 <= mass <= 1.5 for _, mass in draws)
    assert (_task(seed=2).object_shape, _task(seed=2).object_mass_kg) == (_task(seed=2).object_shape,
                                                                         _task(seed=2).object_mass_kg)
    with pytest.raises(ValueError, match="object_shape must be one of"):
        HandoverConfig(object_shape="torus")
    with pytest.raises(ValueError, match="lo <= hi"):
        HandoverConfig(object_mass_kg=(1.0, 0.5))


def test_the_waiting_arm_is_out_of_the_reach_path():
    for seed in range(4):
        task = _task(seed=seed)
        records = []
        while not task.done:
            records.append(task.step())
        assert np.linalg.norm(task.ready_position - task.ready_point) < 0.02  # it starts at the ready pose
        # While it waits, the offered object never comes near the gripper (the old ready pose was in its way).
        waiting = [r for r in records if r.phase == "wait"]
        assert min(np.linalg.norm(r.object_true - r.ee) for r in waiting) > 0.15


def test_an_object_striking_the_waiting_arm_is_reported():
    task = _task()
    task.perceive()
    # Move the held object onto the waiting gripper: the robot has not started its approach.
    task.data.mocap_pos[task.model.body("handover_holder").mocapid[0]] = task.data.geom("hand_c").xpos
    for _ in range(5):
        task.act(task.data.ctrl.copy())
    m = task.metrics()
    assert task.phase == "wait" and m["pre_approach_object_contact_steps"] >= 1
    assert m["first_pre_approach_contact_s"] is not None


def test_safety_metrics_see_every_robot_geom_not_only_the_gripper():
    task = _task(HandoverConfig(ik_human_clearance_m=0.0), position=(0.45, 0.0))
    task.perceive()
    chest = task.data.xpos[task.replay.layout.body_ids[task.skeleton.index("Spine1")]].copy()
    for _ in range(40):
        task.act(task.arm.solve(chest).ctrl)
        if task.done:
            break
    m = task.metrics()
    assert task.outcome == "contact" and m["min_robot_human_distance_m"] <= 1e-3
    assert m["max_robot_speed_near_human_mps"] > 0.05 and m["ssm_violation_s"] > 0
    # A robot far from the human never violates the protective distance.
    far = _task(HandoverConfig(timeout_s=0.4), position=(-1.5, 0.0))
    _run(far)
    assert far.metrics()["ssm_violation_s"] == 0 and far.metrics()["min_robot_human_distance_m"] > 1.0


def test_separation_equals_every_pair_measured():
    """The monitor skips pairs whose bounding spheres are farther apart than the nearest distance found: its
    distances equal those of every robot-human geom pair measured, far away and in contact alike."""
    task = _task(HandoverConfig(ik_human_clearance_m=0.0), position=(0.45, 0.0))
    task.perceive()
    chest = task.data.xpos[task.replay.layout.body_ids[task.skeleton.index("Spine1")]].copy()
    monitor, seen = task.safety, []
    for _ in range(40):
        every_pair = [min(monitor.horizon_m, *(mujoco.mj_geomDistance(task.model, task.data, int(g), int(h),
                                                                      monitor.horizon_m, None)
                                               for h in monitor.human_geoms)) for g in monitor.robot_geoms]
        np.testing.assert_array_equal(monitor.geom_distances(), every_pair)
        seen.append(min(every_pair))
        task.act(task.arm.solve(chest).ctrl)
        if task.done:
            break
    assert max(seen) > 0.2 and min(seen) < 0.01  # from apart to touching


def test_opening_the_gripper_after_release_is_a_drop():
    task = _task()
    while task.human_holds and not task.done:
        task.step()
    assert task.outcome is None  # released, not yet held long enough
    ctrl = task.arm.with_gripper(task.data.ctrl, "open")
    while not task.done:
        task.act(ctrl)
    assert task.outcome == "drop"


def test_same_seed_same_episode_and_bad_config_errors():
    a, b = _task(perception=PerceptionConfig(burst_p=0.3), seed=4), _task(perception=PerceptionConfig(burst_p=0.3), seed=4)
    ra, rb = _run(a), _run(b)
    assert len(ra) == len(rb) and all(np.array_equal(x.ee, y.ee) for x, y in zip(ra, rb))
    with pytest.raises(ValueError, match="grasp_distance_m must be in"):
        HandoverConfig(grasp_distance_m=0.0)
    with pytest.raises(ValueError, match="hand must be"):
        HandoverConfig(hand="middle")


def test_weld_follows_the_holder_mocap():
    task = _task()
    task.data.mocap_pos[task.model.body("handover_holder").mocapid[0]] += [0.05, 0.0, 0.0]
    target = task.data.mocap_pos[task.model.body("handover_holder").mocapid[0]].copy()
    for _ in range(50):
        mujoco.mj_step(task.model, task.data)
    assert np.linalg.norm(task.data.body("handover_object").xpos - target) < 0.005


def test_gripper_setpoint_respects_the_speed_limit():
    config = HandoverConfig(max_speed_mps=0.3)
    task = _task(config)
    records = _run(task)
    steps = np.linalg.norm(np.diff([task.ready_position] + [r.target for r in records], axis=0), axis=1)
    assert steps.max() <= 0.3 * task.dt + 1e-9
    assert steps.max() > 0.9 * 0.3 * task.dt  # it did move at the limit somewhere
    with pytest.raises(ValueError, match="max_speed_mps must be in"):
        HandoverConfig(max_speed_mps=0.0)


def _percept_with_future(task, hand_shifts):
    """A percept of the clip's first pose whose forecast moves the hand (wrist and end) by ``hand_shifts`` (H, 3)."""
    percept = task.perceive()
    future = np.repeat(percept.now[None], len(hand_shifts), axis=0)
    hand = list(task.predicted_hand.values())
    future[:, hand] += np.asarray(hand_shifts)[:, None, :]
    return percept._replace(future=future)


def test_meeting_point_is_where_the_forecast_hand_comes_to_rest():
    task = _task(HandoverConfig(offer_distance_m=0.25, rest_speed_mps=0.1, lookahead_s=1.0), predictor="oracle")
    towards_robot = np.array([1.0, 0.0, 0.0])  # the human at the origin faces +x, the arm
    # Forecast: moving towards the robot at 1 m/s for 10 frames (0.4 m), then at rest.
    shifts = np.array([towards_robot * min(k, 10) * 0.04 for k in range(1, 26)])
    percept = _percept_with_future(task, shifts)
    assert not task.offered(percept.now)
    meeting = task.meeting_point(percept)
    rest = task.object_point(percept.future[9], task.predicted_hand)
    assert meeting is not None and np.allclose(meeting, rest)
    # Reactive (no anticipation): nothing is offered yet, so no meeting point.
    reactive = _task(HandoverConfig(anticipation=False), predictor="oracle")
    assert reactive.meeting_point(_percept_with_future(reactive, shifts)) is None
    # A forecast that never rests says nothing of where the hand stops: no guess while nothing is offered now.
    moving = np.array([towards_robot * k * 0.04 for k in range(1, 26)])
    percept = _percept_with_future(task, moving)
    assert task.meeting_point(percept) is None
    # Offered now and still moving at the horizon: meet the object where it is now (the reactive choice).
    offered_now = percept._replace(now=percept.future[12], future=percept.future[13:] + 0.0)
    assert task.offered(offered_now.now)
    now_point = task.object_point(offered_now.now, task.predicted_hand)
    assert np.allclose(task.meeting_point(offered_now), now_point)


def test_oracle_forecast_is_the_truth_and_anticipation_hands_over_sooner():
    anticipating = _task(HandoverConfig(anticipation=True, lookahead_s=1.0), predictor="oracle", seed=3)
    reactive = _task(HandoverConfig(anticipation=False), predictor="oracle", seed=3)
    _run(anticipating), _run(reactive)
    a, r = anticipating.metrics(), reactive.metrics()
    assert a["success"] and r["success"]
    assert a["reconstruction_mm"] < 0.1 and max(a["forecast_mm"].values()) < 0.1
    assert a["time_to_handover_s"] <= r["time_to_handover_s"] - 0.2


def test_the_task_names_robot_parts_only_through_the_adapter():
    import dataclasses

    from sim.assets import ARM7

    clip = reach_handover(duration=13.5, seed=0)
    with pytest.raises(ValueError, match="robot 'arm7': ee_site 'tool0' is not in the model; sites: .*ee"):  # the adapter's name is the one used
        HandoverTask(clip, clip.skeleton, CLEAN, "zero-velocity", robot=dataclasses.replace(ARM7, ee_site="tool0"))
    task = HandoverTask(clip, clip.skeleton, CLEAN, "zero-velocity", robot=ARM7)
    assert task.robot is ARM7 and len(task.robot_geoms) > 5
    _run(task)
    m = task.metrics()  # arm7 declares no joint velocity limits: the peak speed alone
    assert m["peak_joint_speed_rad_s"] > 0 and m["peak_joint_speed_fraction"] is None


def _arm_human_distance(task) -> float:
    arm, human, _ = task.avoided_pairs()[0]
    fromto = np.zeros(6)
    return min(mujoco.mj_geomDistance(task.model, task.data, int(a), int(h), 1.0, fromto) for a in arm for h in human)


@pytest.mark.parametrize("clearance", [0.0, 0.05])
def test_collision_aware_ik_keeps_the_arm_links_off_the_human(clearance):
    task = _task(HandoverConfig(ik_human_clearance_m=clearance), position=(0.45, 0.0))
    task.perceive()
    beside = task.data.xpos[task.replay.layout.body_ids[task.skeleton.index("Spine1")]] + [0.0, 0.3, -0.3]
    closest, engaged = np.inf, 0
    while not task.done and task.step_index < 60:  # aim the gripper past the human: the links follow it in
        command = task.arm.solve(beside)
        engaged += command.collision_engaged
        task.act(command.ctrl)
        closest = min(closest, _arm_human_distance(task))
    if clearance:
        assert engaged > 10 and closest > clearance - 0.01, closest
    else:
        assert engaged == 0 and closest < clearance + 0.02, closest


def test_steps_csv_object_columns_are_the_simulations_object_at_every_step():
    """The logged object position is the object body's at that step's sensing, through the offer, the grasp,
    the release and the carry: after the release it is with the gripper, not with the withdrawing hand."""
    from sim.tasks.handover_metrics import step_columns

    task = _task()
    seen = []
    set_time = task.replay.set_time

    def recording(t):
        set_time(t)
        seen.append(task.data.xpos[task._object_body].copy())

    task.replay.set_time = recording
    records = _run(task)
    assert task.outcome == "success" and len(seen) == len(records)
    for record, position in zip(records, seen):
        row = step_columns(record)
        np.testing.assert_array_equal([row["object_x"], row["object_y"], row["object_z"]], np.round(position, 6))
    carried = [r for r in records if r.phase == "carry"]
    assert carried and all(np.linalg.norm(r.object_true - r.ee) < 0.06 for r in carried)


# -- the approach's pitch and the grasp point (the real givers' handover height) --

def test_grasp_raise_keeps_the_palm_clear_of_the_objects_top_and_the_grasp_on_the_object():
    from sim.tasks.handover import grasp_raise_m

    half_width, half_height, palm = 0.025, 0.08, 0.0284  # the default object and the built-in Panda's palm
    assert grasp_raise_m(0.0, half_width, half_height, palm) == 0.0  # horizontal: the palm clears the side
    for pitch_deg in (10.0, 30.0, 45.0):
        pitch = np.radians(pitch_deg)
        raised = grasp_raise_m(pitch, half_width, half_height, palm)
        assert 0.0 < raised <= half_height  # the fingers stay on the object, below its top
        # the top edge on the robot's side, seen along the approach axis from the raised grasp point, is
        # exactly at the palm's plane
        top_edge = half_width * np.cos(pitch) + half_height * np.sin(pitch) - raised * np.sin(pitch)
        assert top_edge == pytest.approx(palm)
    assert grasp_raise_m(np.radians(30.0), 0.01, 0.01, palm) == 0.0  # a small object needs no raise


def test_a_pitched_approach_points_down_at_the_human_with_the_fingers_closing_horizontally():
    task = _task(HandoverConfig(approach_pitch_deg=30.0))
    away, quat = task.approach_rotation(np.array([0.5, -0.05, 1.1]))
    rotation = np.empty(9)
    mujoco.mju_quat2Mat(rotation, quat)
    x, y, z = rotation.reshape(3, 3).T
    assert z @ away == pytest.approx(-1.0)  # the fingertips point along the approach, at the object
    assert np.degrees(np.arcsin(-z[2])) == pytest.approx(30.0)  # tilted down by the pitch
    assert y[2] == pytest.approx(0.0, abs=1e-12)  # finger travel horizontal: they close on an upright object
    # the palm measured on the model (the built-in Panda: the hand's box 2.84 cm behind the grasp site)
    assert task.grasp_point(np.zeros(3))[2] == pytest.approx(0.0665, abs=1e-3)


def test_the_panda_cannot_hold_a_horizontal_grasp_at_its_shoulder_height_but_a_pitched_one():
    # Where the real givers hold the object (seed 0 of the test takes: 0.46 m in front of the mount, 0.37 m
    # above it), the horizontal approach runs the Panda's joints into their limits (joint 5's, with joint 1
    # or 4's) and its IK ends centimetres off; tilted 30 deg down, onto the raised grasp point, it gets there.
    object_centre = np.array([0.639, -0.055, 1.123])
    errors = {}
    for pitch in (0.0, 30.0):
        task = _task(HandoverConfig(approach_pitch_deg=pitch))
        _, quat = task.approach_rotation(object_centre)
        command = task.arm.solve(task.grasp_point(object_centre), quat, gripper="open", iterations=400)
        errors[pitch] = command.position_error
    assert errors[0.0] > 0.008 and errors[30.0] < 0.003


def test_a_grasp_depth_lowers_the_grasp_point_and_still_clears_the_palm():
    # Held grasp_depth_m nearer the fingertips, the object's top edge (robot's side) stays in the palm's plane with
    # the grasp point depth / sin(pitch) lower on the object; 0 leaves the grasp point where it was.
    pitch, depth, centre = 30.0, 0.01, np.array([0.6, -0.05, 1.1])
    plain = _task(HandoverConfig(approach_pitch_deg=pitch))
    deep = _task(HandoverConfig(approach_pitch_deg=pitch, grasp_depth_m=depth))
    away, _ = deep.approach_rotation(centre)
    lowered = plain._grasp_raise - deep._grasp_raise
    assert lowered == pytest.approx(depth / np.sin(np.radians(pitch)))
    np.testing.assert_allclose(deep.grasp_point(centre), centre + np.array([0, 0, deep._grasp_raise]) + away * depth)
    cfg = deep.config
    towards_robot = np.append(away[:2], 0.0) / np.linalg.norm(away[:2])
    top_edge = centre + towards_robot * cfg.object_radius_m + np.array([0, 0, cfg.object_height_m / 2])
    # along the approach, the top edge is as far behind the grasp point as the palm is, raised or held deeper
    # (the deep grasp point is the gripper's site, so its palm is depth further from the object's axis)
    assert (top_edge - plain.grasp_point(centre)) @ away == pytest.approx((top_edge - deep.grasp_point(centre)) @ away)
    assert np.array_equal(_task(HandoverConfig(approach_pitch_deg=pitch, grasp_depth_m=0.0)).grasp_point(centre),
                          plain.grasp_point(centre))
