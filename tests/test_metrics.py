import numpy as np
import pytest

from unimask.metrics import horizon_frames, l2p, l2q, mpjpe_at, npss, per_frame_mpjpe


def test_horizon_frames_at_25hz():
    assert horizon_frames() == (2, 4, 8, 10, 14, 25)


def test_mpjpe_hand_computed():
    target = np.zeros((1, 3, 2, 3))
    pred = target.copy()
    pred[0, 1, 0] = [3.0, 4.0, 0.0]  # 5 mm on one of two joints at frame 2
    assert np.allclose(per_frame_mpjpe(pred, target), [[0.0, 2.5, 0.0]])
    assert np.allclose(mpjpe_at(pred, target, (1, 2)), [0.0, 2.5])
    assert np.allclose(mpjpe_at(target, target, (1, 2, 3)), 0.0)
    with pytest.raises(ValueError, match="beyond"):
        mpjpe_at(pred, target, (4,))


def test_l2q_ignores_quaternion_sign_and_l2p_normalises():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(4, 5, 3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    assert l2q(-q, q) == pytest.approx(0.0)
    assert l2q(q, q) == 0.0
    p = rng.normal(size=(4, 5, 3, 3))
    assert l2p(p, p, np.zeros(9), np.ones(9)) == 0.0
    # one unit error on one coordinate, std 2 → 0.5
    shifted = p.copy()
    shifted[..., 0, 0] += 1.0
    assert l2p(shifted, p, np.zeros(9), np.full(9, 2.0)) == pytest.approx(0.5)


def test_npss_grows_with_spectral_difference():
    t = np.arange(64) / 30.0
    base = np.sin(2 * np.pi * 1.0 * t)[None, :, None]
    near = np.sin(2 * np.pi * 1.5 * t)[None, :, None]
    far = np.sin(2 * np.pi * 6.0 * t)[None, :, None]
    assert npss(base, base) == pytest.approx(0.0)
    assert 0 < npss(near, base) < npss(far, base)


def test_forecast_log_scores_the_tasks_hand_alone_beside_the_body():
    """Two predicted joints; the forecast is 10 mm off at joint 0 and 30 mm off at the hand (joint 1) at every
    horizon: the body's MPJPE is 20 mm, the hand's error 30 mm."""
    from sim.tasks.forecast_log import ForecastLog
    from sim.tasks.perceiver import Percept

    log = ForecastLog(np.array([0, 1]), control_hz=25.0, fps=25.0, hand=1)
    truth = np.zeros((2, 3))
    future = np.tile(np.array([[0.010, 0, 0], [0, 0.030, 0]]), (25, 1, 1))
    for step in range(40):
        log.add(Percept(step / 25, step / 25, truth, truth, np.ones(2, bool), truth.copy(), future, 0.0, 0.0))
    summary = log.summary((80, 400))
    assert summary["forecast_mm"] == {"80": 20.0, "400": 20.0}
    assert summary["hand_forecast_mm"] == {"80": 30.0, "400": 30.0} and summary["hand_reconstruction_mm"] == 0.0
    assert "hand_forecast_mm" not in ForecastLog(np.array([0, 1]), 25.0, 25.0).summary((80,))
