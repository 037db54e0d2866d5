"""Teleop: clean zero-latency tracking is close, the latency shows as lag, compensation cuts the error."""

from pathlib import Path

import numpy as np
import pytest

from sim.tasks.perception import PerceptionConfig
from sim.tasks.teleop import TeleopConfig, TeleopTask, TrunkCompletion
from unimask.data.synthetic import walk

CLEAN = PerceptionConfig(line_of_sight=False)


def _metrics(predictor, latency, compensate, duration=4.0):
    clip = walk(duration, seed=0)
    task = TeleopTask(clip, clip.skeleton, CLEAN, predictor, TeleopConfig(latency_s=latency, compensate=compensate,
                                                                            duration_s=duration))
    while not task.done:
        task.step()
    return task.metrics()


def test_zero_latency_tracks_within_a_few_centimetres():
    m = _metrics("zero-velocity", 0.0, False)
    assert m["tracking_error_mean_m"] < 0.03
    assert m["residual_lag_s"] == pytest.approx(0.0, abs=0.041)
    assert set(m["tracking_error_per_limb"]) == {"trunk", "left_arm", "right_arm", "left_leg", "right_leg"}


def test_latency_lags_and_constant_velocity_compensation_cuts_it():
    late = _metrics("zero-velocity", 0.2, False)
    assert late["residual_lag_s"] == pytest.approx(0.2, abs=0.05)
    compensated = _metrics("constant-velocity", 0.2, True)
    assert compensated["tracking_error_mean_m"] < 0.85 * late["tracking_error_mean_m"]
    assert compensated["residual_lag_s"] < late["residual_lag_s"]


def test_warmup_root_relative_error_and_the_link():
    clip = walk(4.0, seed=0)

    def run(config, predictor="zero-velocity"):
        task = TeleopTask(clip, clip.skeleton, CLEAN, predictor, config)
        records = [task.step() for _ in range(task.steps_total)]
        return task, records, task.metrics()

    task, records, m = run(TeleopConfig(latency_s=0.2, compensate=False, duration_s=4.0, warmup_s=1.0))
    after = [r.error_m for r in records[25:]]
    assert m["tracking_error_mean_m"] == pytest.approx(np.mean(after), abs=1e-6) and m["warmup_s"] == 1.0
    # On a walk the late avatar trails the whole body: the root-relative error leaves that translation out.
    assert m["tracking_error_root_relative_mean_m"] < 0.7 * m["tracking_error_mean_m"]
    _, _, lossy = run(TeleopConfig(latency_s=0.2, compensate=True, duration_s=4.0, jitter_s=0.03,
                                   jitter_buffer_s=0.04, packet_loss_p=0.2), "oracle-now")
    assert lossy["latency_s"] == pytest.approx(0.24)  # the jitter buffer adds to the latency
    with pytest.raises(ValueError, match="packet_loss_p must be in"):
        TeleopConfig(packet_loss_p=1.0)


def test_trunk_completion_is_exact_on_a_rigid_trunk():
    clip = walk(2.0, seed=1)
    joints = clip.positions()
    completion = TrunkCompletion(clip.skeleton)
    completion.update(joints[0], np.ones(clip.skeleton.num_joints, bool))
    predicted = list(clip.skeleton.predicted)
    full = completion.complete(joints[0][predicted])
    assert np.allclose(full, joints[0], atol=1e-9)
    later = completion.complete(joints[20][predicted])
    hips = clip.skeleton.index("Hips")
    assert np.linalg.norm(later[hips] - joints[20][hips]) < 0.05  # walking bends the trunk a little


def test_a_kinematic_avatar_takes_the_retargeted_pose_within_its_joint_limits():
    from sim.scenario import build_task, parse_scenario

    data = {"scenario": {"name": "k", "task": "teleop"}, "motion": {"name": "walk"}, "predictor": {"name": "constant-velocity"},
            "perception": {"line_of_sight": False}, "teleop": {"duration_s": 3.0, "avatar_kinematic": True}}
    task = build_task(parse_scenario(data, "k.toml")[0], 0)
    while not task.done:
        record = task.step()
    command = task.avatar.retarget(task.drive_pose(record.percept))
    metrics = task.metrics()
    assert metrics["joint_limit_violation_steps"] == 0 and metrics["max_joint_limit_excess_rad"] == 0.0
    assert metrics["tracking_error_mean_m"] > 0.0 and command.qpos.shape == task.data.qpos.shape


CMU_WALK = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "cmu_mocap" / "test" / "walking" / "walking_1.txt"


def test_a_cmu_clip_is_mapped_onto_the_predictors_joints():
    """A human on the CMU tree, a predictor on Human3.6M's: what the perceiver reports is the human's joints
    mapped by name (or alias), so the oracle reconstructs and forecasts it exactly and the avatar follows."""
    if not CMU_WALK.is_file():
        pytest.skip(f"CMU-Mocap fixture {CMU_WALK} is absent (it lives in the shared data folder, not the repo)")
    from sim.clips import load_cmu_clip
    from unimask.skeleton import h36m_skeleton, joint_map

    clip = load_cmu_clip(CMU_WALK)
    predictor = h36m_skeleton(22)
    task = TeleopTask(clip, predictor, CLEAN, "oracle", TeleopConfig(latency_s=0.0, duration_s=2.0))
    assert task.replay.skeleton.name == "cmu" and task.replay.layout is not None
    step = task.step()
    truth = task.replay.joint_positions_world()[joint_map(clip.skeleton, predictor)]
    np.testing.assert_allclose(step.percept.truth, truth, atol=1e-9)
    assert step.percept.truth.shape == (32, 3) and step.percept.now.shape == (22, 3)
    while not task.done:
        task.step()
    metrics = task.metrics()
    assert metrics["reconstruction_mm"] == 0.0 and metrics["forecast_mm"]["400"] == 0.0
    assert metrics["tracking_error_mean_m"] < 0.1
