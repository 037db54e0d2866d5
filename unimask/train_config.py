"""Training configuration: the TOML file ``unimask train`` reads (``[model]``, ``[data]``, ``[optim]``,
``[masks]``), checked key by key, and written back with every default (``config.toml`` beside a run)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from unimask.config import (
    PRESETS,
    ConfigError,
    ModelConfig,
    check_range,
    load_dataclass,
    load_toml,
)
from unimask.masks import TrainingMaskConfig
from unimask.readings import ReadingErrors

__all__ = ["DATASETS", "FRAMES", "DataConfig", "OptimConfig", "TrainConfig", "load_train_config", "to_toml"]

DATASETS = ("h36m", "synthetic", "lafan1")
FRAMES = ("benchmark", "world")


@dataclass(frozen=True)
class DataConfig:
    """Where windows come from.

    Attributes:
        dataset: "h36m" (needs ``root``), "synthetic" (built-in motions only) or "lafan1" (BVH inbetweening,
            needs ``root``; trained by :mod:`unimask.lafan1_train`).
        root: Human3.6M exp-map folder (LaFAN1: the BVH folder); ``--root`` on the command line overrides it.
        frame: "benchmark" (root zeroed) or "world" (positions relative to the last observed root).
        t_pred: predicted frames; the window is ``masks.t_obs + t_pred`` frames.
        stride: frames between consecutive training window starts.
        synthetic_fraction: share of each batch drawn from built-in synthetic motions (co-training).
        synthetic_handovers: extra short reach-and-handover takes among the synthetic motions (more reach
            onsets to learn from; see ``unimask.data.synthetic.handover_sequences``).
        handover_fraction: share of each batch drawn from the real handover takes' ``train`` split (both
            people of each take, :func:`unimask.data.handover_motion.handover_sequences`); needs
            ``handover_root``, world frame.
        handover_root: the Dynamic Human-to-Human Handover Dataset's ``data/whole_motions`` folder;
            ``--handover-root`` on the command line overrides it.
        random_yaw: rotate world-frame windows about the vertical by a random angle (augmentation).
        every_phase: also train on Human3.6M's other 25 Hz phase, the recorded frames between the protocol's
            (1, 3, 5, ...): twice the windows of the same motions (validation and tests keep phase 0).
        val_windows_per_take: protocol windows per S11 take for validation.
    """

    dataset: str = "h36m"
    root: str = ""
    frame: str = "benchmark"
    t_pred: int = 25
    stride: int = 1
    synthetic_fraction: float = 0.0
    synthetic_handovers: int = 0
    handover_fraction: float = 0.0
    handover_root: str = ""
    random_yaw: bool = True
    every_phase: bool = False
    val_windows_per_take: int = 32

    def __post_init__(self) -> None:
        if self.dataset not in DATASETS:
            raise ValueError(f"dataset must be one of {', '.join(DATASETS)}, got {self.dataset!r}")
        if self.frame not in FRAMES:
            raise ValueError(f"frame must be one of {', '.join(FRAMES)}, got {self.frame!r}")
        if not 0.0 <= self.synthetic_fraction <= 1.0:
            raise ValueError(f"synthetic_fraction must be in [0, 1], got {self.synthetic_fraction}")
        if not 0.0 <= self.handover_fraction <= 1.0 - self.synthetic_fraction:
            raise ValueError(f"handover_fraction must be in [0, 1 - synthetic_fraction] = [0, "
                             f"{1.0 - self.synthetic_fraction:g}], got {self.handover_fraction}")
        if self.handover_fraction and self.frame != "world":
            raise ValueError("handover_fraction needs frame = \"world\": the takes' people walk, their root motion is "
                             "the point")
        if self.t_pred < 1 or self.stride < 1:
            raise ValueError("t_pred and stride must be >= 1")
        if not 0 <= self.synthetic_handovers <= 10_000:
            raise ValueError(f"synthetic_handovers must be in 0 .. 10000, got {self.synthetic_handovers}")


@dataclass(frozen=True)
class OptimConfig:
    """Optimisation: AdamW, linear warm-up then cosine decay to ``final_lr_ratio`` × lr; the loss is MPJPE on
    ``loss_on`` entries plus ``velocity_weight`` × the same error on frame-to-frame differences, each entry
    weighted by (frames to the nearest visible one)^-``horizon_power``. With ``ema_decay`` > 0, validation and
    the saved weights are an exponential moving average of the trained ones. ``hand_weight`` multiplies the
    weight of both hands' joints (wrist, thumb and hand end): what a handover robot acts on."""

    steps: int = 20000
    batch_size: int = 128
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 500
    final_lr_ratio: float = 0.05
    grad_clip: float = 1.0
    loss_on: str = "all"
    velocity_weight: float = 0.0
    horizon_power: float = 0.0
    ema_decay: float = 0.0
    hand_weight: float = 1.0

    def __post_init__(self) -> None:
        if not 0 < self.hand_weight <= 100:
            raise ValueError(f"hand_weight must be in (0, 100], got {self.hand_weight}")
        if not 0 <= self.horizon_power <= 3:
            raise ValueError(f"horizon_power must be in 0 .. 3, got {self.horizon_power}")
        if not 0 <= self.ema_decay < 1:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if self.velocity_weight < 0:
            raise ValueError(f"velocity_weight must be >= 0, got {self.velocity_weight}")
        if self.steps < 1 or self.batch_size < 1:
            raise ValueError("steps and batch_size must be >= 1")
        if self.loss_on not in ("all", "hidden"):
            raise ValueError(f"loss_on must be 'all' or 'hidden', got {self.loss_on!r}")


@dataclass(frozen=True)
class TrainConfig:
    """A training run. ``preset`` names the model; ``[model]`` overrides its fields.

    ``val_every`` steps: validate, keep best.pt, save last.pt. ``checkpoint_every_s`` [s]: also save last.pt
    when that much wall time has passed since the last save, so a killed run loses at most that much
    (SIGINT and SIGTERM lose nothing: the step in progress is finished and saved). ``publish``: a path
    (relative to the working directory) that also receives each new best weights-only checkpoint, to be
    committed; ``--resume`` falls back to it when OUT/last.pt is gone (LaFAN1 runs)."""

    name: str = "run"
    preset: str = "tiny"
    seed: int = 0
    out: str = ""
    init: str = ""  # checkpoint (file or shipped name) whose weights start the run (fine-tuning)
    val_every: int = 500
    log_every: int = 50
    checkpoint_every_s: float = 300.0
    publish: str = ""
    model: ModelConfig = field(default_factory=lambda: PRESETS["tiny"])
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    masks: TrainingMaskConfig = field(default_factory=TrainingMaskConfig)
    readings: ReadingErrors = field(default_factory=ReadingErrors)

    def __post_init__(self) -> None:
        check_range("seed", self.seed, 0)
        check_range("val_every", self.val_every, 1)
        check_range("log_every", self.log_every, 1)
        check_range("checkpoint_every_s", self.checkpoint_every_s, 0.001, unit="[s]")
        # Degenerate values the nested tables' own checks let through, refused before any data is read.
        check_range("masks.t_obs", self.masks.t_obs, 1, unit="[frames]")
        check_range("masks.t_past", self.masks.t_past, 1, unit="[frames]")
        check_range("data.val_windows_per_take", self.data.val_windows_per_take, 1)
        check_range("optim.warmup_steps", self.optim.warmup_steps, 0)
        if not self.optim.lr > 0 or not self.optim.grad_clip > 0:
            raise ValueError(f"optim.lr and optim.grad_clip must be > 0, got {self.optim.lr} and {self.optim.grad_clip}")

    @property
    def window(self) -> int:
        return self.masks.t_obs + self.data.t_pred

    @property
    def out_dir(self) -> Path:
        return Path(self.out or f"runs/{self.name}")


def load_train_config(path: str | Path) -> TrainConfig:
    """Strict TOML → :class:`TrainConfig`; errors name the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file")
    raw = dict(load_toml(path))
    preset_name = raw.get("preset", "tiny")
    if not isinstance(preset_name, str) or preset_name not in PRESETS:
        raise ConfigError(f"{path}: key 'preset' must be one of {', '.join(map(repr, PRESETS))}, got {preset_name!r}")
    overrides = raw.pop("model", {})
    if not isinstance(overrides, dict):
        raise ConfigError(f"{path}: key 'model' must be a table ([model] with ModelConfig fields), got "
                          f"{type(overrides).__name__} {overrides!r}")
    model_table = {**dataclasses.asdict(PRESETS[preset_name]), **overrides}
    cfg = load_dataclass(TrainConfig, raw, str(path))
    model = load_dataclass(ModelConfig, model_table, str(path), prefix="model")
    cfg = dataclasses.replace(cfg, model=model)
    if cfg.model.window != cfg.window:
        raise ConfigError(f"{path}: model.window ({cfg.model.window}) must equal masks.t_obs + data.t_pred "
                          f"({cfg.window})")
    return cfg


def to_toml(cfg) -> str:
    """Write a (nested) config dataclass as TOML: scalars first, then one table per nested dataclass."""
    scalars, tables = [], []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            body = "\n".join(f"{k.name} = {_toml_value(getattr(value, k.name))}" for k in dataclasses.fields(value))
            tables.append(f"[{f.name}]\n{body}")
        else:
            scalars.append(f"{f.name} = {_toml_value(value)}")
    return "\n".join(scalars) + "\n\n" + "\n\n".join(tables) + "\n"


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)
