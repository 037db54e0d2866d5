"""The checkpoints shipped in assets/checkpoints: loadable, self-describing, and better than a baseline."""

import pytest
import torch

from unimask.baselines import ZeroVelocity
from unimask.evaluate import EvalSpec, evaluate, load_test_sequences
from unimask.online import SHIPPED_DIR, load_predictor, shipped_checkpoints

SHIPPED = shipped_checkpoints()


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_checkpoint_is_small_and_self_describing(name):
    path = SHIPPED_DIR / f"{name}.pt"
    assert path.stat().st_size < 20 * 2**20
    state = torch.load(path, weights_only=True)
    for key in ("model_config", "train_config_toml", "skeleton", "frame", "fps", "t_obs", "t_pred", "data",
                "train_command", "code_version", "hardware"):
        assert key in state, key
    assert state["train_command"].startswith("unimask train configs/")
    assert "optimizer" not in state


@pytest.mark.skipif("h36m-forecast" not in SHIPPED, reason="h36m-forecast is not shipped")
def test_h36m_forecast_beats_zero_velocity_on_builtin_motion():
    model = load_predictor("h36m-forecast", frame="benchmark")
    result = evaluate(EvalSpec(dataset="synthetic"), load_test_sequences("synthetic", None),
                      {"zero-velocity": ZeroVelocity(), "model": model})
    zv, ours = result["rows"]["zero-velocity"]["average"], result["rows"]["model"]["average"]
    assert ours[3] < 0.8 * zv[3]  # 400 ms
