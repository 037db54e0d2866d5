import dataclasses
import math

import pytest
import torch

from unimask.config import PRESETS, ConfigError, ModelConfig, load_dataclass, load_toml, preset
from unimask.masks import completion_mask, forecast_mask
from unimask.model import UniMaskM, dct_matrix, frames_to_visible
from unimask.skeleton import PARTITIONS, cmu_skeleton, h36m_skeleton

SKELETON = h36m_skeleton(22)
VARIANTS = {
    "default": {},
    "no_pd": {"use_pose_decomposition": False},
    "no_pa": {"use_pose_aggregation": False},
    "no_dct": {"use_dct": False},
    "no_temporal_mlp": {"use_temporal_mlp": False},
    "temporal_mlp_on_motion": {"temporal_mlp_input": "motion"},
    "linear_skip": {"linear_skip_rank": 8},
    "relative_input": {"relative_input_gain": 10.0, "linear_skip_rank": 8},
    "spatial_temporal_mlp": {"temporal_mlp_input": "motion", "temporal_mlp_spatial": "per_frame",
                             "use_dct": False},
    "causal": {"causal": True, "use_dct": False},
    "no_encoder": {"encoder_depth": 0},
    "no_decoder": {"decoder_depth": 0},
    "no_emb_kin": {"use_emb_kin": False},
}


@pytest.fixture(autouse=True)
def _two_threads():
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(threads)


def _small(**overrides) -> ModelConfig:
    small = {"dim": 32, "heads": 2, "encoder_depth": 1, "decoder_depth": 1, "window": 12}
    return preset("tiny", **{**small, **overrides})


def _inputs(cfg: ModelConfig, skeleton=SKELETON, batch=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(batch, cfg.window, skeleton.num_predicted, cfg.channels, generator=g)
    visible = forecast_mask(batch, cfg.window // 3, cfg.window - cfg.window // 3, skeleton.num_predicted)
    visible[:, 0, 3] = False  # an occluded observed joint too
    return x, visible


# --- the model ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_hidden_values_cannot_leak(variant):
    torch.manual_seed(0)
    cfg = _small(**VARIANTS[variant])
    model = UniMaskM(cfg, SKELETON).eval()
    with torch.no_grad():  # non-trivial weights everywhere, heads and normalisation included
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    model.set_normalisation(torch.tensor([0.1, -0.2, 0.3]), torch.tensor([2.0, 0.5, 1.5]))
    x, visible = _inputs(cfg)
    corrupted = x.clone()
    corrupted[~visible] = 1e4 * torch.randn(int((~visible).sum()), cfg.channels)
    corrupted[0, -1, 0] = float("nan")
    with torch.no_grad():
        assert torch.equal(model(corrupted, visible), model(x, visible))


@pytest.mark.parametrize("kind", PARTITIONS + ("no_pd",))
def test_patchify_round_trip_is_exact(kind):
    cfg = _small(use_pose_decomposition=False) if kind == "no_pd" else _small(partition=kind)
    model = UniMaskM(cfg, SKELETON)
    x, _ = _inputs(cfg)
    parts = model.patchify(x)
    assert len(parts) == model.num_patches
    assert [p.shape[-1] for p in parts] == [len(j) * cfg.channels for _, j in model.patches]
    assert torch.equal(model.unpatchify(parts), x)


@pytest.mark.parametrize("kind", PARTITIONS)
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_output_shapes(variant, kind):
    cfg = _small(partition=kind, **VARIANTS[variant])
    model = UniMaskM(cfg, SKELETON)
    x, visible = _inputs(cfg)
    loss, pred = model.forward_loss(x, visible)
    assert pred.shape == x.shape and loss.ndim == 0 and math.isfinite(loss.item())
    loss.backward()


def test_other_skeletons_and_channels():
    skeleton = cmu_skeleton()
    cfg = _small(channels=6)
    x, visible = _inputs(cfg, skeleton)
    model = UniMaskM(cfg, skeleton)
    pred = model(x, visible)
    assert pred.shape == (2, cfg.window, skeleton.num_predicted, 6) and torch.isfinite(pred).all()
    # The output reads the input: a visible frame changed changes the prediction of the hidden ones.
    moved = x.clone()
    moved[:, 0] += 1.0
    hidden = ~visible[0].all(dim=1)  # the forecast frames (and frame 0, one joint hidden)
    assert not torch.allclose(model(moved, visible)[:, hidden], pred[:, hidden])


@pytest.mark.parametrize("variant", ["default", "temporal_mlp_on_motion", "spatial_temporal_mlp", "linear_skip",
                                     "relative_input"])
def test_untrained_model_predicts_reference_and_keeps_units(variant):
    cfg = _small(**VARIANTS[variant])
    model = UniMaskM(cfg, SKELETON)
    x, visible = _inputs(cfg)
    scale, offset = torch.tensor([1000.0, 10.0, 1.0]), torch.tensor([5.0, -3.0, 0.5])
    model.set_normalisation(offset, scale)
    with torch.no_grad():
        pred = model(x * scale + offset, visible)
    # Zero-initialised heads and identity Temporal-MLP: the prediction is X_fill, in input units.
    torch.testing.assert_close(pred[visible], (x * scale + offset)[visible], rtol=1e-5, atol=1e-3)
    last = (x * scale + offset)[:, cfg.window // 3 - 1]
    torch.testing.assert_close(pred[:, -1], last, rtol=1e-5, atol=1e-3)


def test_normalisation_is_equivariant():
    torch.manual_seed(1)
    cfg = _small()
    plain = UniMaskM(cfg, SKELETON).eval()
    with torch.no_grad():
        for p in plain.parameters():
            p.add_(0.05 * torch.randn_like(p))
    scaled = UniMaskM(cfg, SKELETON).eval()
    scaled.load_state_dict(plain.state_dict())
    mean = torch.randn(SKELETON.num_predicted, 3)
    std = 1.0 + torch.rand(SKELETON.num_predicted, 3)
    scaled.set_normalisation(mean, std)
    x, visible = _inputs(cfg)
    with torch.no_grad():
        torch.testing.assert_close(scaled(x * std + mean, visible), plain(x, visible) * std + mean,
                                   rtol=1e-4, atol=1e-4)
    assert {"data_mean", "data_std"} <= set(scaled.state_dict())
    with pytest.raises(ValueError, match="std"):
        scaled.set_normalisation(torch.zeros(3), torch.zeros(3))


def test_velocity_loss_scores_the_step_from_the_observation():
    target = torch.randn(1, 4, 1, 3)
    visible = torch.tensor([[[True], [True], [False], [False]]])
    offset = torch.tensor([0.3, 0.0, 0.4])  # |offset| = 0.5
    pred = target + offset  # wrong everywhere by the same offset: no velocity error inside the forecast
    torch.testing.assert_close(UniMaskM.loss(pred, target, visible), torch.tensor(0.5))
    # Differences at hidden frames 2 and 3: the jump from the observed frame 1 is off by 0.5, frame 3 by 0.
    torch.testing.assert_close(UniMaskM.loss(pred, target, visible, velocity_weight=2.0), torch.tensor(0.5 + 0.5))
    # With loss_on="all" every difference counts, frame 1's included (both frames visible there: 0).
    torch.testing.assert_close(UniMaskM.loss(pred, target, visible, "all", velocity_weight=3.0),
                               torch.tensor(0.5 + 3.0 * 0.5 / 3))


def test_frames_to_visible_counts_to_the_nearest_visible_frame():
    visible = torch.zeros(1, 7, 3, dtype=torch.bool)
    visible[0, :2, 0] = True  # joint 0: a forecast after two observed frames
    visible[0, [0, 5], 1] = True  # joint 1: a gap between frames 0 and 5, and one frame after the last
    assert frames_to_visible(visible)[0, :, 0].tolist() == [0, 0, 1, 2, 3, 4, 5]
    assert frames_to_visible(visible)[0, :, 1].tolist() == [0, 1, 2, 2, 1, 0, 1]
    assert frames_to_visible(visible)[0, :, 2].tolist() == [7] * 7  # never visible: the window length


def test_horizon_power_weights_the_near_horizon_more():
    target = torch.zeros(1, 4, 1, 3)
    visible = torch.tensor([[[True], [True], [False], [False]]])  # hidden frames 2, 3 at 1 and 2 frames
    near, far = target.clone(), target.clone()
    near[0, 2, 0, 0] = 1.0  # an error of 1 at the first forecast frame only
    far[0, 3, 0, 0] = 1.0  # ... at the second only
    for pred in (near, far):
        torch.testing.assert_close(UniMaskM.loss(pred, target, visible), torch.tensor(0.5))
    # Weights 1^-1 and 2^-1: the weighted mean is 1 / 1.5 for the near error, 0.5 / 1.5 for the far one.
    torch.testing.assert_close(UniMaskM.loss(near, target, visible, horizon_power=1.0), torch.tensor(2 / 3))
    torch.testing.assert_close(UniMaskM.loss(far, target, visible, horizon_power=1.0), torch.tensor(1 / 3))
    assert UniMaskM.loss(target, target, torch.ones_like(visible), horizon_power=1.0).item() == 0.0


def test_loss_on_hidden_and_all():
    cfg = _small()
    model = UniMaskM(cfg, SKELETON)
    x, visible = _inputs(cfg)
    hidden_loss, pred = model.forward_loss(x, visible, loss_on="hidden")
    err = (pred - x).norm(dim=-1)
    torch.testing.assert_close(hidden_loss, err[~visible].mean())
    all_loss, _ = model.forward_loss(x, visible, loss_on="all")
    torch.testing.assert_close(all_loss, err.mean())
    torch.testing.assert_close(UniMaskM.loss(pred, x, visible), hidden_loss)  # scoring a wrapped model's output
    nothing_hidden = torch.ones_like(visible)
    assert model.forward_loss(x, nothing_hidden).loss.item() == 0.0
    with pytest.raises(ValueError, match="loss_on"):
        model.forward_loss(x, visible, loss_on="visible")


def test_input_checks_name_the_expected_shape():
    cfg = _small()
    model = UniMaskM(cfg, SKELETON)
    x, visible = _inputs(cfg)
    with pytest.raises(ValueError, match="window"):
        model(x[:, :-1], visible[:, :-1])
    with pytest.raises(ValueError, match="visible"):
        model(x, visible.float())


def test_tiny_model_overfits_one_batch():
    torch.manual_seed(0)
    cfg = preset("tiny")
    model = UniMaskM(cfg, SKELETON)
    B, T, J, C = 4, cfg.window, SKELETON.num_predicted, cfg.channels
    g = torch.Generator().manual_seed(0)
    t = torch.arange(T, dtype=torch.float32).view(1, T, 1, 1)
    freq = 0.05 + 0.2 * torch.rand(B, 1, J, C, generator=g)
    phase = 2 * math.pi * torch.rand(B, 1, J, C, generator=g)
    x = torch.sin(freq * t + phase)  # smooth, memorisable motion
    visible = completion_mask(B, 10, T - 10, model.patches, 0.1, generator=0)
    optimizer = torch.optim.AdamW(model.parameters(), lr=2e-3, weight_decay=0.0)
    first = last = None
    for _ in range(250):
        loss, _ = model.forward_loss(x, visible)
        first = loss.item() if first is None else first
        last = loss.item()
        if last < first / 10:
            break
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert last < first / 10, f"loss {first:.4f} → {last:.4f}"


def test_dct_matrix_is_orthonormal():
    d = dct_matrix(35, dtype=torch.float64)
    torch.testing.assert_close(d @ d.T, torch.eye(35, dtype=torch.float64))
    assert torch.allclose(d[0], torch.full((35,), 1 / math.sqrt(35), dtype=torch.float64))


@pytest.mark.parametrize(("name", "paper"), [("base", 41.4e6), ("light", 12.4e6)])
def test_parameter_counts_match_the_paper(name, paper):
    count = UniMaskM(PRESETS[name], SKELETON).num_parameters()
    assert abs(count - paper) / paper < 0.15, f"{name}: {count / 1e6:.2f}M vs {paper / 1e6:.1f}M"


# --- configuration -----------------------------------------------------------------------------------


def test_presets_and_overrides():
    assert set(PRESETS) == {"base", "light", "tiny"}
    assert PRESETS["base"].use_dct and PRESETS["base"].use_temporal_mlp
    assert PRESETS["light"].use_dct and PRESETS["light"].use_temporal_mlp
    assert preset("tiny", partition="S5").partition == "S5"
    with pytest.raises(ConfigError, match="base, light, tiny"):
        preset("huge")
    with pytest.raises(ConfigError, match="fields"):
        preset("tiny", width=3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        PRESETS["tiny"].dim = 3  # type: ignore[misc]
    with pytest.raises(ValueError, match="S1, S2, S3, S4, S5"):
        ModelConfig(partition="S9")
    with pytest.raises(ValueError, match="causal"):
        ModelConfig(causal=True, use_dct=True)
    with pytest.raises(ValueError, match="divide"):
        ModelConfig(dim=100, heads=8)
    with pytest.raises(ValueError, match="temporal_mlp_input must be one of delta, motion, got 'signal'"):
        ModelConfig(temporal_mlp_input="signal")
    with pytest.raises(ValueError, match="temporal_mlp_spatial must be one of none, shared, per_frame"):
        ModelConfig(temporal_mlp_spatial="yes")


@dataclasses.dataclass(frozen=True)
class _Inner:
    lr: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.999)


@dataclasses.dataclass(frozen=True)
class _Outer:
    name: str
    steps: int = 10
    tag: str | None = None
    inner: _Inner = _Inner()


def test_load_dataclass_is_strict(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('[model]\ndim = 64\nheads = 4\nmlp_ratio = 2\npartition = "S5"\n'
                    '[train]\nname = "x"\n[train.inner]\nlr = 1\nbetas = [0.8, 0.9]\n')
    data = load_toml(path)
    cfg = load_dataclass(ModelConfig, data["model"], str(path), prefix="model")
    assert (cfg.dim, cfg.heads, cfg.mlp_ratio, cfg.partition) == (64, 4, 2.0, "S5")
    outer = load_dataclass(_Outer, data["train"], str(path), prefix="train")
    assert outer == _Outer(name="x", inner=_Inner(lr=1.0, betas=(0.8, 0.9)))

    with pytest.raises(ConfigError, match=r"run\.toml.*'model\.widht'.*allowed keys: dim"):
        load_dataclass(ModelConfig, {"widht": 3}, str(path), prefix="model")
    with pytest.raises(ConfigError, match=r"'model\.dim' must be integer, got float"):
        load_dataclass(ModelConfig, {"dim": 3.5}, str(path), prefix="model")
    with pytest.raises(ConfigError, match="'model.causal' must be boolean"):
        load_dataclass(ModelConfig, {"causal": 1}, str(path), prefix="model")
    with pytest.raises(ConfigError, match="'model.dim' must be integer, got boolean"):
        load_dataclass(ModelConfig, {"dim": True}, str(path), prefix="model")
    with pytest.raises(ConfigError, match=r"run\.toml: invalid \[model\]: partition must be one of"):
        load_dataclass(ModelConfig, {"partition": "S7"}, str(path), prefix="model")
    with pytest.raises(ConfigError, match=r"'train\.inner\.betas' must be array of 2"):
        load_dataclass(_Outer, {"name": "x", "inner": {"betas": [1.0]}}, "f.toml", prefix="train")
    with pytest.raises(ConfigError, match=r"unknown key 'train\.inner\.eps'"):
        load_dataclass(_Outer, {"name": "x", "inner": {"eps": 1.0}}, "f.toml", prefix="train")
    with pytest.raises(ConfigError, match="missing required key 'train.name'"):
        load_dataclass(_Outer, {}, "f.toml", prefix="train")
    assert load_dataclass(_Outer, {"name": "a", "tag": "b"}, "f.toml").tag == "b"
    with pytest.raises(ConfigError, match="'tag' must be string"):
        load_dataclass(_Outer, {"name": "a", "tag": 3}, "f.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("dim = = 3\n")
    with pytest.raises(ConfigError, match="bad.toml"):
        load_toml(bad)


def test_a_checkpoint_recording_a_removed_option_loads_only_at_its_neutral_value(tmp_path):
    """anchor_observed and temporal_mlp_norm left ModelConfig (no shipped recipe or paper ablation used
    them); the shipped checkpoints record them at the neutral values and load, another value is refused."""
    from unimask.config import REMOVED_MODEL_OPTIONS, model_config_from_dict

    record = {**dataclasses.asdict(_small()), **REMOVED_MODEL_OPTIONS}
    assert model_config_from_dict(record) == _small()
    with pytest.raises(ValueError, match="model option anchor_observed = True was removed; .*commit ca88e48"):
        model_config_from_dict({**record, "anchor_observed": True})
    with pytest.raises(ValueError, match="unknown field"):
        model_config_from_dict({**record, "wings": 2})
