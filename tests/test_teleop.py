"""Teleop: clean zero-latency tracking is close, the latency shows as lag, compensation cuts the error."""

import numpy as np
import pytest

from sim.tasks.common import PerceptionConfig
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
