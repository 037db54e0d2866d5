"""Confidence in the predictor protocol: the Kalman filter's spread, its way through the stream and the
perceiver, the plug-in's optional ``spread()``, and calibration scored against the truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sim.predictors import CheckedPredictor, PredictorError
from sim.tasks.forecast_log import ForecastLog
from sim.tasks.perceiver import Percept
from unimask.baselines import Kalman
from unimask.hypotheses import gaussian_crps
from unimask.online import StreamingPredictor
from unimask.skeleton import h36m_skeleton


def _walking_window(batch: int = 2, t_obs: int = 10, t_pred: int = 25, joints: int = 4):
    t = torch.arange(t_obs + t_pred, dtype=torch.float64) / 25.0
    x = (t[None, :, None, None] * torch.tensor([1.0, 0.0, 0.5])).expand(batch, -1, joints, 3).clone()
    visible = torch.zeros(batch, t_obs + t_pred, joints, dtype=torch.bool)
    visible[:, :t_obs] = True
    visible[0, 3:t_obs, 1] = False  # joint 1 hidden for the last 7 observed frames of the first window
    return x, visible


def test_the_kalman_spread_grows_through_the_forecast_and_is_zero_where_seen():
    x, visible = _walking_window()
    kalman = Kalman()
    mean, std = kalman.with_spread(x, visible)
    torch.testing.assert_close(mean, kalman(x, visible))
    assert (std[visible[..., None].expand_as(std)] == 0).all()
    forecast = std[:, 10:]
    assert (forecast[:, 1:] > forecast[:, :-1]).all()  # more uncertain the further ahead
    assert (std[0, 9, 1] > std[1, 9, 1]).all() and (std[0, 9, 1] > 0).all()  # a hidden joint is less certain


def test_a_stream_gives_the_spread_of_its_predictor_batched_as_alone():
    joints = 3
    streams = [StreamingPredictor.baseline("kalman", joints) for _ in range(2)]
    alone = StreamingPredictor.baseline("kalman", joints)
    rng = np.random.default_rng(0)
    for k in range(12):
        readings = [rng.normal(size=(joints, 3)) * 0.01 + k * 0.02 for _ in streams]
        for stream, reading in zip(streams, readings):
            stream.observe(reading, np.ones(joints, bool), k / 25)
        alone.step(readings[1], np.ones(joints, bool), k / 25)
        StreamingPredictor.predict_many(streams)
    assert streams[1].spread().shape == (25, joints, 3)
    np.testing.assert_allclose(streams[1].spread(), alone.spread(), rtol=1e-6)
    held = StreamingPredictor.baseline("zero-velocity", joints)
    held.step(np.zeros((joints, 3)), np.ones(joints, bool), 0.0)
    assert held.spread() is None


class _Plugin:
    def __init__(self, spread):
        self._spread = spread

    def reset(self, skeleton, fps, t_pred):
        self.joints, self.t_pred = skeleton.num_predicted, t_pred

    def step(self, positions, visible, t):
        return np.zeros((self.joints, 3)), np.zeros((self.t_pred, self.joints, 3))

    def spread(self):
        return self._spread


def test_a_plugins_spread_is_optional_and_checked():
    skeleton = h36m_skeleton(22)
    p = skeleton.num_predicted
    good = CheckedPredictor(_Plugin(np.full((25, p, 3), 0.02)), "mine:Good")
    good.reset(skeleton, 25.0, 25)
    good.step(np.zeros((p, 3)), np.ones(p, bool), 0.0)
    assert good.spread().shape == (25, p, 3)
    none = CheckedPredictor(_Plugin(None), "mine:None")
    none.reset(skeleton, 25.0, 25)
    assert none.spread() is None
    for bad in (np.full((25, p), 0.02), np.full((25, p, 3), -0.01), np.full((25, p, 3), np.nan)):
        checked = CheckedPredictor(_Plugin(bad), "mine:Bad")
        checked.reset(skeleton, 25.0, 25)
        checked.step(np.zeros((p, 3)), np.ones(p, bool), 0.4)
        with pytest.raises(PredictorError, match=r"predictor 'mine:Bad': spread\(\) at t = 0.400 s returned"):
            checked.spread()


def test_gaussian_crps_known_values():
    assert gaussian_crps(np.array([0.3]), np.array([0.0]))[0] == pytest.approx(0.3)  # no spread: the error
    standard = 2 / np.sqrt(2 * np.pi) - 1 / np.sqrt(np.pi)  # N(0, 1) scored at its mean
    assert gaussian_crps(np.array([0.0]), np.array([1.0]))[0] == pytest.approx(standard)
    assert gaussian_crps(np.array([0.0]), np.array([2.0]))[0] == pytest.approx(2 * standard)


@pytest.mark.parametrize(("scale", "calibrated"), [(1.0, True), (0.3, False)])
def test_calibration_is_scored_per_horizon(scale, calibrated):
    """Forecast errors drawn from N(0, 0.02 m) per axis: a spread of 0.02 m covers 50 % and 90 %, one of
    0.006 m covers far less."""
    rng = np.random.default_rng(1)
    log = ForecastLog(np.arange(20), control_hz=25.0, fps=25.0)
    truth = np.zeros((20, 3))
    for step in range(300):
        future = rng.normal(scale=0.02, size=(25, 20, 3))
        log.add(Percept(step / 25, step / 25, truth, truth, np.ones(20, bool), truth, future, 0.0, 0.0,
                        future_std=np.full((25, 20, 3), 0.02 * scale)))
    summary = log.summary((80, 400))
    for h in ("80", "400"):
        if calibrated:
            assert summary["coverage50"][h] == pytest.approx(0.5, abs=0.02)
            assert summary["coverage90"][h] == pytest.approx(0.9, abs=0.02)
        else:
            assert summary["coverage50"][h] < 0.25 and summary["coverage90"][h] < 0.5
    assert "coverage50" not in ForecastLog(np.arange(2), 25.0, 25.0).summary((80,))  # no spread, no score


@pytest.fixture(scope="module")
def calibrated_checkpoint(tmp_path_factory):
    """The shipped h36m-world with a spread record (2 hypotheses, scale 1.5), as `unimask calibrate` writes."""
    from unimask.checkpoints import read_checkpoint, save_checkpoint

    _, state = read_checkpoint("h36m-world")
    path = tmp_path_factory.mktemp("ckpt") / "calibrated.pt"
    save_checkpoint(path, {**state, "spread": {"method": "yaw hypotheses", "hypotheses": 2,
                                               "scale": [1.5] * int(state["window"])}})
    return path


def test_a_calibrated_checkpoint_streams_its_spread(calibrated_checkpoint):
    from sim.tasks.perceiver import make_predictor

    skeleton = h36m_skeleton(22)
    stream = make_predictor(str(calibrated_checkpoint), skeleton, params={"spread": True})
    plain = make_predictor(str(calibrated_checkpoint), skeleton)
    rng = np.random.default_rng(0)
    pose = rng.normal(0.0, 0.2, (22, 3)) + [0.0, 1.0, 0.0]
    for i in range(10):
        for s in (stream, plain):
            s.step(pose + 0.01 * i, np.ones(22, bool), i / 25.0)
    std = stream.spread()
    assert std.shape == (25, 22, 3) and np.isfinite(std).all() and std.max() > 0
    assert plain.spread() is None


@pytest.mark.parametrize("params, message", [
    ({"spread": True}, "has no calibrated spread"),  # the shipped h36m-world has none
    ({"spread": 1}, "a checkpoint takes spread = true"),
    ({"hypotheses": 8}, "a checkpoint takes spread = true"),
])
def test_checkpoint_params_are_checked_when_the_scenario_loads(params, message):
    from sim.scenario import PredictorConfig

    with pytest.raises(ValueError, match=message):
        PredictorConfig(name="h36m-world", params=params)


def test_a_calibrated_checkpoint_takes_spread_in_a_scenario(calibrated_checkpoint):
    from sim.scenario import PredictorConfig

    PredictorConfig(name=str(calibrated_checkpoint), params={"spread": True})  # accepted
    with pytest.raises(ValueError, match="torch runtime"):
        PredictorConfig(name=str(calibrated_checkpoint), params={"spread": True}, runtime="onnxruntime")


class _FakeReceiverTask:
    """What GivingPolicy reads of the robot-to-human task: a meeting frame 10 ahead at (1, 0, 1), the hand
    now at (0.5, 0, 1), and a forecast spread of the receiving hand set by the test."""

    ready_position = np.array([0.3, 0.0, 1.0])
    taken = False

    def __init__(self, commit_sigma_m: float = 0.0, replan_m: float = 0.0, sigma: float | None = 0.05,
                 hedge_sigmas: float = 0.0) -> None:
        from sim.tasks.handover_config import HandoverConfig

        self.config = HandoverConfig(commit_sigma_m=commit_sigma_m, replan_m=replan_m, hedge_sigmas=hedge_sigmas)
        self.sigma, self.point = sigma, np.array([1.0, 0.0, 1.0])

    def approach_rotation(self, _point):
        return np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])

    def meeting_frame(self, _percept):
        return 10, self.point

    def reacting_point(self, _percept):
        return np.array([0.5, 0.0, 1.0])

    def hand_spread(self, _percept, frame):
        return None if self.sigma is None else (0.0 if frame == 0 else self.sigma)


@pytest.mark.parametrize("sigma, share", [(0.0, 1.0), (0.05, 0.5), (0.5, 0.05 ** 2 / (0.05 ** 2 + 0.25)),
                                          (None, 1.0)])
def test_the_giving_policy_commits_as_far_as_the_spread_allows(sigma, share):
    from sim.tasks.handover_to_human import GivingPolicy

    policy = GivingPolicy(_FakeReceiverTask(commit_sigma_m=0.05, sigma=sigma))
    target, _, gripper = policy(None, np.zeros(3))
    # From reacting's point (0.5, 0, 1) the share `share` of the way to the forecast point (1, 0, 1).
    np.testing.assert_allclose(target, [0.5 + 0.5 * share, 0.0, 1.0], atol=1e-12)
    assert gripper == "open" and policy.phase == "bring"


def test_an_uninformative_forecast_leaves_the_giving_policy_reacting():
    from sim.tasks.handover_to_human import GivingPolicy

    policy = GivingPolicy(_FakeReceiverTask(commit_sigma_m=0.05, sigma=10.0))  # a spread of 10 m: no information
    target, _, _ = policy(None, np.zeros(3))
    np.testing.assert_allclose(target, [0.5, 0.0, 1.0], atol=1e-4)  # where reacting goes


@pytest.mark.parametrize("sigma, x", [(0.0, 1.0), (0.1, 0.8), (0.2, 0.6), (0.3, 0.5), (10.0, 0.5), (None, 1.0)])
def test_the_giving_policy_hedges_within_the_forecast_likely_region(sigma, x):
    from sim.tasks.handover_to_human import GivingPolicy

    policy = GivingPolicy(_FakeReceiverTask(hedge_sigmas=2.0, sigma=sigma))
    target, _, _ = policy(None, np.zeros(3))
    # The point of the 2-sigma ball about the forecast (1, 0, 1) nearest reacting's (0.5, 0, 1), and reacting's
    # own point once the ball holds it (2 sigma >= 0.5 m).
    np.testing.assert_allclose(target, [x, 0.0, 1.0], atol=1e-12)


def test_the_two_hedging_rules_are_refused_together():
    from sim.tasks.handover_config import HandoverConfig

    with pytest.raises(ValueError, match="commit_sigma_m and hedge_sigmas"):
        HandoverConfig(commit_sigma_m=0.1, hedge_sigmas=1.0)


def test_the_giving_policy_keeps_its_target_within_the_replanning_distance():
    from sim.tasks.handover_to_human import GivingPolicy

    task = _FakeReceiverTask(commit_sigma_m=0.0, replan_m=0.05)
    policy = GivingPolicy(task)
    first = policy(None, np.zeros(3))[0].copy()
    task.point = task.point + [0.03, 0.0, 0.0]  # jitter under 5 cm: kept
    np.testing.assert_array_equal(policy(None, np.zeros(3))[0], first)
    task.point = task.point + [0.03, 0.0, 0.0]  # now 6 cm away: replanned
    np.testing.assert_allclose(policy(None, np.zeros(3))[0], task.point)
