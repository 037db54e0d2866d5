import numpy as np
import pytest

from unimask.config import preset
from unimask.model import UniMaskM
from unimask.online import StreamingPredictor
from unimask.skeleton import h36m_skeleton

J = 22


def walk_frames(n, rng):
    base = rng.normal(size=(J, 3))
    return [base + [0.05 * k, 0.0, 0.0] for k in range(n)]


def test_zero_velocity_stream_repeats_the_latest_pose():
    stream = StreamingPredictor.baseline("zero-velocity", J, t_obs=10, t_pred=5)
    frames = walk_frames(12, np.random.default_rng(0))
    for k, pose in enumerate(frames):
        stream.observe(pose, np.ones(J, bool), k / 25)
    now, future, latency = stream.predict()
    assert np.allclose(now, frames[-1]) and future.shape == (5, J, 3)
    assert np.allclose(future, frames[-1]) and latency > 0


def test_constant_velocity_stream_keeps_walking_and_copes_with_start_up():
    stream = StreamingPredictor.baseline("constant-velocity", J, t_obs=10, t_pred=5)
    frames = walk_frames(3, np.random.default_rng(1))  # fewer frames than the window
    for k, pose in enumerate(frames):
        stream.observe(pose, np.ones(J, bool), k / 25)
    _, future, _ = stream.predict()
    assert np.allclose(future[0], frames[-1] + [0.05, 0, 0])


def test_hidden_and_nan_joints_are_filled_from_the_buffer():
    stream = StreamingPredictor.baseline("zero-velocity", J, t_obs=10, t_pred=5)
    frames = walk_frames(10, np.random.default_rng(2))
    for k, pose in enumerate(frames[:-1]):
        stream.observe(pose, np.ones(J, bool), k / 25)
    last = frames[-1].copy()
    last[3] = np.nan  # a NaN reading counts as hidden
    mask = np.ones(J, bool)
    mask[5] = False
    stream.observe(last, mask, 0.5)
    now, _, _ = stream.predict()
    assert np.allclose(now[3], frames[-2][3]) and np.allclose(now[5], frames[-2][5])
    stream.observe(np.zeros((J, 3)), np.zeros(J, bool), 0.6)  # a wholly hidden frame
    now, future, _ = stream.predict()
    assert np.isfinite(future).all() and np.allclose(now[0], last[0])


def test_bad_observations_are_clear_errors():
    stream = StreamingPredictor.baseline("zero-velocity", J)
    with pytest.raises(RuntimeError, match="before any observe"):
        stream.predict()
    with pytest.raises(ValueError, match=r"expected positions \(22, 3\)"):
        stream.observe(np.zeros((21, 3)), np.ones(21, bool), 0.0)
    stream.observe(np.zeros((J, 3)), np.ones(J, bool), 1.0)
    with pytest.raises(ValueError, match="does not increase"):
        stream.observe(np.zeros((J, 3)), np.ones(J, bool), 1.0)


def test_model_stream_is_translation_invariant():
    """World positions are taken relative to the reference joint, so shifting the whole scene shifts the output."""
    model = UniMaskM(preset("tiny", dim=32, heads=2, encoder_depth=1, decoder_depth=1, window=15), h36m_skeleton(22))
    outs = []
    for shift in (0.0, 3.0):
        stream = StreamingPredictor.from_model(model.eval(), t_obs=5, t_pred=10)
        for k, pose in enumerate(walk_frames(6, np.random.default_rng(3))):
            stream.observe(pose + shift, np.ones(J, bool), k / 25)
        outs.append(stream.predict().future)
    assert np.allclose(outs[0] + 3.0, outs[1], atol=1e-4)
