"""The checkpoints shipped in assets/checkpoints: loadable, self-describing, and better than a baseline."""

from pathlib import Path

import pytest
import torch

from unimask.baselines import ZeroVelocity
from unimask.config import model_config_from_dict
from unimask.evaluate import EvalSpec, evaluate, load_test_sequences
from unimask.online import SHIPPED_DIR, load_predictor, shipped_checkpoints
from unimask.train import load_train_config

SHIPPED = shipped_checkpoints()


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_checkpoint_is_small_and_self_describing(name):
    path = SHIPPED_DIR / f"{name}.pt"
    assert path.stat().st_size < 20 * 2**20
    state = torch.load(path, weights_only=True)
    for key in ("model_config", "train_config_toml", "skeleton", "frame", "fps", "t_obs", "t_pred", "data",
                "train_command", "code_version", "hardware"):
        assert key in state, key
    assert "optimizer" not in state
    for member in _trained_parts(state):
        assert member["train_command"].startswith("unimask train configs/")
    if "members" in state:  # an ensemble: rebuilt from its members' runs by the recorded command
        assert state["train_command"].startswith("unimask ensemble runs/")


@pytest.mark.skipif("h36m-forecast" not in SHIPPED, reason="h36m-forecast is not shipped")
def test_h36m_forecast_beats_zero_velocity_on_builtin_motion():
    model = load_predictor("h36m-forecast", frame="benchmark")
    result = evaluate(EvalSpec(dataset="synthetic"), load_test_sequences("synthetic", None),
                      {"zero-velocity": ZeroVelocity(), "model": model})
    zv, ours = result["rows"]["zero-velocity"]["average"], result["rows"]["model"]["average"]
    assert ours[3] < 0.8 * zv[3]  # 400 ms


@pytest.mark.parametrize("name", [n for n in ("h36m-world", "h36m-world-fast", "h36m-world-handover") if n in SHIPPED])
def test_h36m_world_beats_zero_velocity_in_the_world_frame_and_keeps_idle_still(name):
    model = load_predictor(name, frame="world")
    spec = EvalSpec(dataset="synthetic", frame="world")
    result = evaluate(spec, load_test_sequences("synthetic", None, frame="world"),
                      {"zero-velocity": ZeroVelocity(), "model": model})
    zv, ours = result["rows"]["zero-velocity"], result["rows"]["model"]
    assert ours["average"][3] < 0.5 * zv["average"][3]  # 400 ms
    assert ours["per_action"]["idle"][0] < 2.0  # co-trained on the built-in motions: a still pose stays still


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_checkpoint_names_a_repo_config_with_its_architecture(name):
    """The recorded command must stay runnable: its config is in configs/ and builds the same model."""
    state = torch.load(SHIPPED_DIR / f"{name}.pt", weights_only=True)
    for member in _trained_parts(state):
        config_path = Path(__file__).resolve().parents[1] / member["train_command"].split()[2]
        assert config_path.is_file(), f"{name} was trained by {member['train_command']!r}, but {config_path} is gone"
        cfg = load_train_config(config_path)
        # Built as load_checkpoint builds it: an option newer than the checkpoint takes its default.
        assert model_config_from_dict(member["model_config"]) == cfg.model
        assert cfg.optim.steps >= member["step"]


def _trained_parts(state: dict) -> list[dict]:
    """The trained runs a checkpoint holds: itself, or an ensemble's members."""
    return state.get("member_info", [state])


@pytest.mark.skipif("h36m-world-handover" not in SHIPPED, reason="h36m-world-handover is not shipped")
def test_the_handover_checkpoint_says_its_data_has_no_licence_and_carries_its_spread():
    state = torch.load(SHIPPED_DIR / "h36m-world-handover.pt", weights_only=True)
    assert "no licence" in state["data"]["handover_takes"] and "no licence" in state["spread"]["fitted_on"]
    scale = state["spread"]["scale"]
    assert len(scale) == state["window"] and all(s > 0 for s in scale)
    assert state["spread"]["command"].startswith("unimask calibrate ")
