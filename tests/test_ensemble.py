"""Ensemble checkpoints: built from trained members, loaded like any checkpoint, refused when members differ."""

import dataclasses
from pathlib import Path

import pytest
import torch

from unimask.cli import main
from unimask.ensemble import Ensemble
from unimask.masks import forecast_mask
from unimask.online import CheckpointError, StreamingPredictor, load_checkpoint, load_predictor
from unimask.train import load_train_config, train

TINY = Path(__file__).parent / "data" / "tiny_train.toml"


@pytest.fixture(scope="module")
def members(tmp_path_factory) -> list[Path]:
    """Two tiny runs that differ only in their seed, and one of a narrower model."""
    root = tmp_path_factory.mktemp("members")
    cfg = load_train_config(TINY)
    runs = [dataclasses.replace(cfg, seed=seed, out=str(root / f"seed{seed}")) for seed in (0, 1)]
    narrow = dataclasses.replace(cfg, out=str(root / "narrow"), model=dataclasses.replace(cfg.model, dim=16))
    for run in [*runs, narrow]:
        train(run, progress=False, command=f"unimask train {TINY.name}")
    return [root / name / "best.pt" for name in ("seed0", "seed1", "narrow")]


def test_ensemble_forecast_is_the_members_mean(members, tmp_path):
    out = tmp_path / "ens.pt"
    assert main(["ensemble", str(members[0]), str(members[1]), "--out", str(out)]) == 0
    model, meta = load_checkpoint(out)
    assert isinstance(model, Ensemble) and len(model.members) == 2
    single = [load_checkpoint(p)[0] for p in members[:2]]
    x = torch.randn(3, meta["window"], model.skeleton.num_predicted, 3)
    visible = forecast_mask(3, meta["t_obs"], meta["t_pred"], model.skeleton.num_predicted)
    with torch.no_grad():
        torch.testing.assert_close(model(x, visible), 0.5 * (single[0](x, visible) + single[1](x, visible)))
    assert model.num_parameters() == 2 * single[0].num_parameters()
    # Provenance: the ensemble's own command, and each member's training command and history.
    assert meta["train_command"].startswith("unimask ensemble ") and str(members[1]) in meta["train_command"]
    assert [m["train_command"] for m in meta["member_info"]] == ["unimask train tiny_train.toml"] * 2
    assert all("history" in m and "optimizer" not in m for m in meta["member_info"])
    assert "members" not in meta and torch.load(out, weights_only=True)["format"] == "unimask-checkpoint/1"


def test_ensemble_runs_wherever_a_checkpoint_does(members, tmp_path):
    out = tmp_path / "ens.pt"
    main(["ensemble", str(members[0]), str(members[1]), "--out", str(out)])
    predictor = load_predictor(out, frame="world")
    stream = StreamingPredictor.from_checkpoint(out)
    joints = predictor.model.skeleton.num_predicted
    x = torch.randn(2, predictor.window, joints, 3)
    assert predictor(x, torch.ones(2, predictor.window, joints, dtype=torch.bool)).shape == x.shape
    assert stream.t_pred == predictor.meta["t_pred"]
    assert main(["curves", str(out), "--out", str(tmp_path / "curves.png")]) == 0
    assert (tmp_path / "curves.png").stat().st_size > 1000


def test_ensemble_refuses_members_that_differ(members, tmp_path, capsys):
    out = tmp_path / "ens.pt"
    assert main(["ensemble", str(members[0]), str(members[2]), "--out", str(out)]) == 2
    assert f"{members[2]}: 'model_config' differs" in capsys.readouterr().err and not out.exists()
    with pytest.raises(CheckpointError, match="at least two checkpoints"):
        _build([members[0]], out)
    _build(members[:2], out)
    with pytest.raises(CheckpointError, match="not a single-model unimask checkpoint"):
        _build([out, members[0]], tmp_path / "nested.pt")  # an ensemble is not a member
    assert main(["ensemble", str(members[0]), str(tmp_path / "absent.pt"), "--out", str(out)]) == 2
    assert "absent.pt: no such checkpoint" in capsys.readouterr().err


def _build(paths, out):
    from unimask.checkpoints import build_ensemble

    return build_ensemble(paths, out, "unimask ensemble ...")
