import json
import warnings

import numpy as np
import pytest

from unimask.baselines import ZeroVelocity
from unimask.data import h36m
from unimask.evaluate import EvalSpec, evaluate, expand_to_full
from unimask.skeleton import h36m_skeleton


@pytest.fixture
def s5(h36m_root):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return h36m.load_split(h36m_root, "test")


def test_zero_velocity_on_fixture_matches_a_direct_computation(s5):
    result = evaluate(EvalSpec(dataset="h36m"), s5, {"zero-velocity": ZeroVelocity()})
    assert result["actions"] == ["walking", "greeting"] and result["windows"] == 256
    assert result["horizons_ms"] == [80, 160, 320, 400, 560, 1000] and result["joints"] == 32
    # direct: repeat frame 49 of each protocol window, error over all 32 joints, in mm
    from unimask.data.windows import protocol_windows

    walking = protocol_windows("h36m", s5, 75)[0].windows * 1000
    err = np.linalg.norm(walking[:, 50:] - walking[:, 49:50], axis=-1).mean(-1).mean(0)
    assert np.allclose(result["rows"]["zero-velocity"]["per_action"]["walking"],
                       err[[1, 3, 7, 9, 13, 24]], atol=0.01)
    json.dumps(result)  # serialisable


def test_22_joint_scores_exceed_32_joint_scores(s5):
    """The 32-joint average includes exact constant joints, so it is lower than the 22-joint one."""
    r32 = evaluate(EvalSpec(dataset="h36m"), s5, {"zv": ZeroVelocity()})
    r22 = evaluate(EvalSpec(dataset="h36m", joints=22), s5, {"zv": ZeroVelocity()})
    assert all(a > b for a, b in zip(r22["rows"]["zv"]["average"], r32["rows"]["zv"]["average"]))


def test_occluded_task_is_seeded_and_worse(s5):
    base = evaluate(EvalSpec(dataset="h36m"), s5, {"zv": ZeroVelocity()})["rows"]["zv"]["average"]
    occ = [evaluate(EvalSpec(dataset="h36m", task="occluded", occlusion=0.5), s5, {"zv": ZeroVelocity()})
           for _ in range(2)]
    assert occ[0]["rows"] == occ[1]["rows"]
    assert occ[0]["rows"]["zv"]["average"][0] > base[0]


def test_expand_to_full_copies_twins_and_constants():
    skel = h36m_skeleton(22)
    truth = np.random.default_rng(0).normal(size=(2, 5, 32, 3))
    pred = truth[:, :, list(skel.predicted)] + 1.0
    full = expand_to_full(pred, truth, skel, last_observed=1)
    assert np.allclose(full[:, :, 16], full[:, :, 13]) and np.allclose(full[:, :, 31], full[:, :, 30])
    assert np.allclose(full[:, :, 0], truth[:, 1:2, 0])


def test_bad_spec_names_the_options():
    with pytest.raises(ValueError, match="forecast, occluded"):
        EvalSpec(task="dance")
    with pytest.raises(ValueError, match="h36m, cmu"):
        EvalSpec(dataset="kitti")


def test_world_frame_keeps_root_motion():
    from unimask.evaluate import load_test_sequences

    spec_b, spec_w = EvalSpec(dataset="synthetic"), EvalSpec(dataset="synthetic", frame="world")
    bench = evaluate(spec_b, load_test_sequences("synthetic", None), {"zv": ZeroVelocity()})
    world = evaluate(spec_w, load_test_sequences("synthetic", None, frame="world"), {"zv": ZeroVelocity()})
    assert world["joints"] == 22 and world["frame"] == "world"
    walk_b, walk_w = bench["rows"]["zv"]["per_action"]["walk"], world["rows"]["zv"]["per_action"]["walk"]
    assert walk_w[-1] > 3 * walk_b[-1]  # 1 s of walking forward is far from the last pose
    idle_w = world["rows"]["zv"]["per_action"]["idle"]
    assert idle_w[0] < 5.0  # standing still: zero-velocity is nearly exact in either frame
