import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from unimask.config import ConfigError
from unimask.model import UniMaskM
from unimask.online import CheckpointError, load_checkpoint
from unimask.skeleton import cmu_skeleton, h36m_skeleton
from unimask.train import TrainingStopped, load_train_config, to_toml, train
from unimask.training import load_initial_weights as _load_initial_weights
from unimask.training import read_initial_weights as _read_initial_weights

TINY = Path(__file__).parent / "data" / "tiny_train.toml"


def tiny_config(tmp_path, **changes):
    cfg = load_train_config(TINY)
    return dataclasses.replace(cfg, out=str(tmp_path), **changes)


@pytest.mark.parametrize("text, message", [
    ('name = "x"\n[optim]\nstepz = 3\n', r"bad.toml.*optim.stepz.*allowed keys"),
    ('[optim]\nsteps = "many"\n', r"optim.steps.*integer"),
    ('preset = "huge"\n', "tiny"),
    ('[optim]\nvelocity_weight = -1.0\n', r"bad.toml.*velocity_weight must be >= 0"),
    ('[optim]\nema_decay = 1.0\n', r"bad.toml.*ema_decay must be in \[0, 1\)"),
    ('[optim]\nhorizon_power = -0.5\n', r"bad.toml.*horizon_power must be in 0 .. 3"),
    ('[model]\ntemporal_mlp_input = "signal"\n', r"bad.toml.*temporal_mlp_input must be one of delta, motion"),
])
def test_strict_config_errors_name_file_and_key(tmp_path, text, message):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_train_config(bad)


def test_missing_config_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="no such config"):
        load_train_config(tmp_path / "absent.toml")


def test_resolved_config_round_trips(tmp_path):
    cfg = load_train_config(TINY)
    (tmp_path / "again.toml").write_text(to_toml(cfg))
    assert load_train_config(tmp_path / "again.toml") == cfg


def test_training_is_deterministic_and_resume_matches_uninterrupted(tmp_path):
    full = train(tiny_config(tmp_path / "full"), progress=False)
    again = train(tiny_config(tmp_path / "again"), progress=False)
    assert full["history"]["loss_mm"] == again["history"]["loss_mm"]
    part = tiny_config(tmp_path / "part")
    train(part, progress=False, until=4)
    resumed = train(part, progress=False, resume=True)
    assert resumed["history"]["loss_mm"] == full["history"]["loss_mm"]
    a = torch.load(tmp_path / "full" / "last.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "part" / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert (tmp_path / "full" / "config.toml").is_file() and (tmp_path / "full" / "best.pt").is_file()


def test_moving_average_is_saved_and_resumes_like_an_uninterrupted_run(tmp_path):
    def averaged(name):
        cfg = tiny_config(tmp_path / name)
        return dataclasses.replace(cfg, optim=dataclasses.replace(cfg.optim, ema_decay=0.5, horizon_power=0.5))

    train(averaged("full"), progress=False)
    train(averaged("part"), progress=False, until=4)
    train(averaged("part"), progress=False, resume=True)
    full = torch.load(tmp_path / "full" / "last.pt", weights_only=True)
    part = torch.load(tmp_path / "part" / "last.pt", weights_only=True)
    for key in ("model", "trained"):
        assert all(torch.equal(full[key][k], part[key][k]) for k in full[key])
    weights = [k for k in full["model"] if not k.startswith("data_")]
    assert any(not torch.equal(full["model"][k], full["trained"][k]) for k in weights)  # "model" is the average
    load_checkpoint(tmp_path / "full" / "best.pt")  # the averaged weights load as any checkpoint does


def test_checkpoint_records_its_provenance_and_refuses_mismatches(tmp_path):
    train(tiny_config(tmp_path), progress=False)
    model, meta = load_checkpoint(tmp_path / "best.pt")
    assert meta["frame"] == "world" and meta["window"] == 15 and meta["t_obs"] == 5
    assert meta["data"]["dataset"] == "synthetic" and meta["code_version"]
    assert meta["data"]["synthetic_handovers"] == 0  # every data option that shapes the windows is recorded
    assert "[optim]" in meta["train_config_toml"]
    with pytest.raises(CheckpointError, match="'world' frame.*'benchmark'"):
        load_checkpoint(tmp_path / "best.pt", frame="benchmark")
    with pytest.raises(CheckpointError, match="skeleton does not match"):
        load_checkpoint(tmp_path / "best.pt", skeleton=cmu_skeleton())
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="junk.pt"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(FileNotFoundError, match="shipped"):
        load_checkpoint(tmp_path / "absent.pt")


def test_non_finite_loss_stops_with_a_message(tmp_path):
    cfg = tiny_config(tmp_path)
    cfg = dataclasses.replace(cfg, optim=dataclasses.replace(cfg.optim, lr=float("inf")))
    with pytest.raises(TrainingStopped, match="non-finite loss"):
        train(cfg, progress=False)


def test_two_process_ddp_on_cpu(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29533",
         "-m", "unimask.cli", "train", str(TINY), "--out", str(tmp_path)],
        capture_output=True, text=True, env=env, timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.count("best validation MPJPE") == 1 and "inf mm" not in proc.stdout  # rank 0 reports
    state = torch.load(tmp_path / "last.pt", weights_only=True)
    assert state["step"] == 8 and "2 process" in state["hardware"]


def test_init_takes_a_checkpoint_from_before_an_option_and_refuses_another_model(tmp_path):
    cfg = tiny_config(tmp_path)
    source = UniMaskM(cfg.model, h36m_skeleton())
    old_config = {k: v for k, v in dataclasses.asdict(cfg.model).items() if k != "linear_skip_rank"}
    torch.save({"model": source.state_dict(), "model_config": old_config}, tmp_path / "old.pt")
    target = UniMaskM(cfg.model, h36m_skeleton())
    _load_initial_weights(target, *_read_initial_weights(str(tmp_path / "old.pt")))
    assert all(torch.equal(a, b) for a, b in zip(source.state_dict().values(), target.state_dict().values()))
    with pytest.raises(CheckpointError, match=r"old.pt: init checkpoint's model config differs"):
        _load_initial_weights(UniMaskM(cfg.model.replace(linear_skip_rank=4), h36m_skeleton()),
                              *_read_initial_weights(str(tmp_path / "old.pt")))


@pytest.mark.parametrize("path", sorted((Path(__file__).parents[1] / "configs").rglob("*.toml")),
                         ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_config_in_the_repository_loads(path):
    cfg = load_train_config(path)  # strict: an unknown key or a bad value raises
    assert cfg.optim.steps >= 1 and cfg.model.window == cfg.window
