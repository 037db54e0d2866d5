"""Tests for training and scoring predictors on the real handover takes: unimask.data.handover_motion, the
[data] handover keys and the hand weight of `unimask train`, and `unimask eval --dataset dynamic_handover`.

Takes are written here in the dataset's format (the writer of tests/test_dynamic_handover.py)."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
import torch
from test_dynamic_handover import _keypoints_from_joints, _take_dict, _write

from unimask.cli import main
from unimask.data import handover_motion as hm
from unimask.data.synthetic import make_clip
from unimask.data.windows import PROTOCOL_CONTEXT
from unimask.model import UniMaskM
from unimask.skeleton import fk, h36m_skeleton
from unimask.train import batch_shares, hand_joint_weight
from unimask.train_config import DataConfig, OptimConfig, TrainConfig


@pytest.fixture(scope="module")
def take_root(tmp_path_factory):
    """Two takes (810, 811: the first of the test split) whose giver and receiver reach, 5 s at 30 Hz."""
    root = tmp_path_factory.mktemp("whole_motions")
    for index, seed in ((810, 0), (811, 1)):
        reach = make_clip("reach_handover", seed=seed, duration=5.0, hand="right")
        joints = fk(reach.skeleton, reach.local_rot, reach.root_pos)
        _write(root / f"motion_normal_{index}.pkl", _take_dict(_keypoints_from_joints(reach.skeleton, joints)))
    return root


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("UNIMASK_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_resampling_is_linear_and_keeps_the_time_span():
    t = np.arange(31) / 30.0  # 1 s at 30 Hz
    positions = np.stack([t, 2 * t, -t], -1)[:, None, :]  # (31, 1, 3), linear in time
    out = hm.resample(positions, 30.0, 25.0)
    assert out.shape == (26, 1, 3)  # 0 .. 1 s at 25 Hz
    np.testing.assert_allclose(out[:, 0, 0], np.arange(26) / 25.0, atol=1e-12)
    np.testing.assert_allclose(out[:, 0, 1], 2 * np.arange(26) / 25.0, atol=1e-12)


def test_sequences_are_fitted_once_then_read_from_the_cache(take_root, cache, monkeypatch):
    path = take_root / "motion_normal_810.pkl"
    first = hm.person_positions(path, "receiver")
    assert first.shape[1:] == (32, 3) and first.dtype == np.float32
    assert len(list(cache.rglob("*.npy"))) == 1

    def no_fit(*_args, **_kw):
        raise AssertionError("fitted again although cached")

    monkeypatch.setattr(hm, "take_clip", no_fit)
    np.testing.assert_array_equal(hm.person_positions(path, "receiver"), first)
    os.utime(path, ns=(1, 1))  # a changed file is fitted again
    with pytest.raises(AssertionError, match="fitted again"):
        hm.person_positions(path, "receiver")


def test_sequences_are_both_people_at_25_hz(take_root, cache, monkeypatch):
    from unimask.data import dynamic_handover as dh

    monkeypatch.setitem(dh.SPLITS, "test", ["motion_normal_810.pkl", "motion_normal_811.pkl"])
    sequences = hm.handover_sequences(take_root, "test")
    assert [(s.action, s.subaction) for s in sequences] == [
        ("giver", 810), ("receiver", 810), ("giver", 811), ("receiver", 811)]
    assert {s.fps for s in sequences} == {25.0} and {s.frame for s in sequences} == {"world"}
    receiver_30 = hm.person_positions(take_root / "motion_normal_810.pkl", "receiver")
    assert sequences[1].num_frames == (len(receiver_30) - 1) * 25 // 30 + 1  # the same time span
    np.testing.assert_allclose(sequences[1].positions[25], receiver_30[30], atol=1e-6)  # both at t = 1 s


def test_handover_windows_put_the_origin_where_the_protocol_slice_expects_it():
    positions = np.arange(40, dtype=np.float32)[:, None, None] * np.ones((1, 32, 3), np.float32)
    from unimask.data.expmap import Sequence

    seq = Sequence("dynamic_handover/test", "receiver", 810, positions, 25.0, "world", None)
    (windows,) = hm.handover_windows([seq], t_obs=10, t_pred=25, stride=5)
    assert windows.action == "receiver" and list(windows.starts) == [10, 15]  # origins: 10 .. 40 - 25
    for origin, window in zip(windows.starts, windows.windows):
        observed = window[PROTOCOL_CONTEXT - 10 : PROTOCOL_CONTEXT, 0, 0]
        future = window[PROTOCOL_CONTEXT:, 0, 0]
        np.testing.assert_array_equal(observed, np.arange(origin - 10, origin))
        np.testing.assert_array_equal(future, np.arange(origin, origin + 25))


def test_unknown_roles_are_refused(take_root, cache):
    from unimask.data.dynamic_handover import TakeFileError

    with pytest.raises(TakeFileError, match="unknown role 'robot'"):
        hm.handover_sequences(take_root, "test", roles=("robot",))


# --- training keys ---------------------------------------------------------------------------------


def test_batch_shares_keep_the_old_split_and_add_the_takes():
    data = DataConfig(frame="world", synthetic_fraction=0.3, handover_fraction=0.3)
    cfg = TrainConfig(data=data)
    assert batch_shares(cfg, 64, ("h36m", "synthetic", "takes")) == (26, 19, 19)
    assert batch_shares(TrainConfig(data=dataclasses.replace(data, handover_fraction=0.0)), 64,
                        ("h36m", "synthetic", None)) == (45, 19, 0)  # as before the takes existed
    assert batch_shares(cfg, 64, (None, "synthetic", "takes")) == (0, 45, 19)


@pytest.mark.parametrize("keys, message", [
    ({"handover_fraction": 0.8, "synthetic_fraction": 0.3, "frame": "world"}, "handover_fraction must be in"),
    ({"handover_fraction": 0.2, "frame": "benchmark"}, "needs frame"),
])
def test_bad_handover_keys_are_refused(keys, message):
    with pytest.raises(ValueError, match=message):
        DataConfig(**keys)


def test_hand_weight_weighs_the_hands_only():
    skeleton = h36m_skeleton(22)
    assert hand_joint_weight(skeleton, 1.0) is None
    weight = hand_joint_weight(skeleton, 3.0)
    names = [skeleton.joint_names[j] for j in skeleton.predicted]
    assert {names[j] for j in np.flatnonzero(weight.numpy() == 3.0)} == {
        "LeftHand", "LeftHandThumb_Site", "L_Wrist_End", "RightHand", "RightHandThumb_Site", "R_Wrist_End"}
    with pytest.raises(ValueError, match="hand_weight"):
        OptimConfig(hand_weight=0.0)


def test_the_loss_counts_the_weighted_joints_more():
    target = torch.zeros(2, 4, 3, 3)
    pred = target.clone()
    pred[..., 0, :] = 1.0  # only joint 0 is wrong, by sqrt(3)
    visible = torch.zeros(2, 4, 3, dtype=torch.bool)
    plain = UniMaskM.loss(pred, target, visible, "all")
    heavy = UniMaskM.loss(pred, target, visible, "all", joint_weight=torch.tensor([3.0, 1.0, 1.0]))
    np.testing.assert_allclose(plain.item(), 3**0.5 / 3, rtol=1e-6)
    np.testing.assert_allclose(heavy.item(), 3 * 3**0.5 / 5, rtol=1e-6)  # weighted mean: 3 of 5


def test_train_refuses_takes_without_a_folder_before_any_work(tmp_path, capsys):
    config = tmp_path / "c.toml"
    config.write_text('name = "x"\n[data]\ndataset = "synthetic"\nframe = "world"\nhandover_fraction = 0.3\n')
    assert main(["train", str(config), "--out", str(tmp_path / "run")]) == 2
    assert "data.handover_root is empty" in capsys.readouterr().err
    assert main(["train", str(config), "--out", str(tmp_path / "run"), "--handover-root", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--handover-root" in err and "motion_normal_0.pkl" in err
    assert not (tmp_path / "run").exists()


# --- scoring -----------------------------------------------------------------------------------------


def test_eval_scores_the_right_hand_per_role(take_root, cache, tmp_path, monkeypatch, capsys):
    from unimask.data import dynamic_handover as dh

    monkeypatch.setitem(dh.SPLITS, "test", ["motion_normal_810.pkl", "motion_normal_811.pkl"])
    out = tmp_path / "r.json"
    assert main(["eval", "--dataset", "dynamic_handover", "--root", str(take_root), "--frame", "world",
                 "--predictor", "zero-velocity", "--predictor", "constant-velocity", "--json", str(out)]) == 0
    import json

    result = json.loads(out.read_text())
    assert result["actions"] == ["giver", "receiver"] and result["frame"] == "world"
    for row in result["rows"].values():
        hand = row["right_hand"]
        assert set(hand["per_action"]) == {"giver", "receiver"}
        assert len(hand["average"]) == len(result["horizons_ms"]) and min(hand["average"]) >= 0
    # The reach moves the hand more than the body's average joint: its error is the larger one at 1 s.
    zero = result["rows"]["zero-velocity"]
    assert zero["right_hand"]["average"][-1] > zero["average"][-1] > 0
    assert "right hand, receiver" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--frame", "benchmark"], "--frame world"),
    (["--frame", "world", "--split", "val"], "split 'val' needs 90 files"),
])
def test_eval_refuses_bad_real_handover_options(take_root, args, message, capsys):
    assert main(["eval", "--dataset", "dynamic_handover", "--root", str(take_root), *args]) == 2
    assert message in capsys.readouterr().err


def test_split_is_only_for_the_real_handovers(capsys):
    assert main(["eval", "--dataset", "synthetic", "--split", "test"]) == 2
    assert "--split is for --dataset dynamic_handover" in capsys.readouterr().err


# --- a spread from hypotheses ------------------------------------------------------------------------


class _Turning:
    """A window predictor whose forecast depends on the heading: every future frame is the last observed one
    plus 0.1 m along the window's +x axis, so turned copies disagree by a known amount."""

    name = "turning"

    def __call__(self, x, visible):
        out = x.clone()
        out[:, 10:] = x[:, 9:10] + torch.tensor([0.1, 0.0, 0.0])
        return out


def test_hypotheses_turn_back_and_spread_where_they_disagree():
    from unimask.hypotheses import HypothesesPredictor

    x = torch.randn(3, 35, 22, 3) * 0.1
    visible = torch.zeros(3, 35, 22, dtype=torch.bool)
    visible[:, :10] = True
    mean, std = HypothesesPredictor(_Turning(), 4).with_spread(x, visible)
    # The four turned answers are 0.1 m along +x, +z, -x, -z of the window: their mean is the last frame.
    torch.testing.assert_close(mean[:, 10:], x[:, 9:10].expand(-1, 25, -1, -1), atol=1e-6, rtol=0)
    torch.testing.assert_close(mean[:, :10], x[:, :10], atol=1e-6, rtol=0)  # observed frames: no disagreement
    assert std[:, :10].abs().max() < 1e-6 and std[:, 10:, :, 1].abs().max() < 1e-6  # none vertically
    expected = torch.tensor([0.1, 0.0, -0.1, 0.0]).std()  # x offsets of the four answers
    torch.testing.assert_close(std[:, 10:, :, 0], torch.full((3, 25, 22), float(expected)), atol=1e-6, rtol=0)
    scaled = HypothesesPredictor(_Turning(), 4, scale=np.full(35, 2.0)).with_spread(x, visible)[1]
    torch.testing.assert_close(scaled, 2 * std)


def test_the_fitted_scale_calibrates_a_too_narrow_gaussian():
    from unimask.hypotheses import calibration, fit_scale

    rng = np.random.default_rng(0)
    error = rng.normal(0.0, 3.0, (4000, 2, 5))  # the truth spreads 3 x what the raw sigma says
    raw = np.ones_like(error)
    scale = fit_scale(error, raw)
    np.testing.assert_allclose(scale, 3.0, rtol=0.07)
    assert calibration(error, raw)["coverage90"] < 0.5
    assert abs(calibration(error, scale[None, :, None] * raw)["coverage90"] - 0.9) < 0.02


def test_calibrate_writes_the_spread_and_eval_scores_it(take_root, cache, tmp_path, monkeypatch, capsys):
    from unimask.data import dynamic_handover as dh
    from unimask.online import load_predictor

    monkeypatch.setitem(dh.SPLITS, "val", ["motion_normal_810.pkl", "motion_normal_811.pkl"])
    monkeypatch.setitem(dh.SPLITS, "test", ["motion_normal_810.pkl"])
    out = tmp_path / "calibrated.pt"
    assert main(["calibrate", "h36m-world", "--root", str(take_root), "--hypotheses", "4", "--out", str(out)]) == 0
    meta = load_predictor(out, frame="world").meta
    spread = meta["spread"]
    assert spread["hypotheses"] == 4 and len(spread["scale"]) == meta["window"] and "no licence" in spread["fitted_on"]
    assert spread["calibrated"]["1000"]["crps"] <= spread["raw"]["1000"]["crps"]  # fitted to minimise it
    result_path = tmp_path / "r.json"
    assert main(["eval", "--dataset", "dynamic_handover", "--root", str(take_root), "--frame", "world",
                 "--predictor", "kalman", "--checkpoint", str(out), "--hypotheses", "4",
                 "--json", str(result_path)]) == 0
    import json

    rows = json.loads(result_path.read_text())["rows"]
    assert "calibration" not in rows["model"]  # a point forecast
    for name in ("kalman", "model+4 hypotheses"):
        cells = rows[name]["calibration"]["right_hand"]["400"]
        assert 0 <= cells["coverage50"] <= cells["coverage90"] <= 1 and cells["crps_mm"] > 0


def test_a_checkpoint_without_a_spread_says_how_to_make_one():
    from unimask.hypotheses import from_checkpoint
    from unimask.online import load_predictor

    with pytest.raises(ValueError, match="unimask calibrate"):
        from_checkpoint(load_predictor("h36m-world", frame="world"))


def test_hypotheses_need_a_world_frame_checkpoint(capsys):
    assert main(["eval", "--hypotheses", "4"]) == 2
    assert "--hypotheses needs --checkpoint" in capsys.readouterr().err


def test_a_finished_run_writes_its_final_weights_alone(tmp_path):
    from unimask.checkpoints import read_checkpoint
    from unimask.train import train

    cfg = TrainConfig(name="tiny-final", out=str(tmp_path / "run"), val_every=2,
                      data=DataConfig(dataset="synthetic", frame="world"),
                      optim=OptimConfig(steps=2, batch_size=4, warmup_steps=0))
    train(cfg, progress=False)
    _, state = read_checkpoint(tmp_path / "run" / "final.pt")
    assert state["step"] == 2 and "optimizer" not in state and "model" in state
