"""What every training engine of this project shares (:mod:`unimask.train` for Human3.6M and the built-in
motions, :mod:`unimask.lafan1_train` for LaFAN1): the learning-rate schedule, per-step random generators,
the optimiser step, signal handling, resuming, initial weights, and the checkpoint payload."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import signal
import subprocess
import threading
from pathlib import Path

import torch

from unimask import __version__
from unimask.checkpoints import CHECKPOINT_FORMAT, CheckpointError, read_checkpoint
from unimask.config import ModelConfig, model_config_from_dict
from unimask.model import UniMaskM
from unimask.skeleton import Skeleton
from unimask.train_config import OptimConfig, TrainConfig, to_toml

__all__ = ["TrainingStopped", "TrainingInterrupted", "backward_step", "checkpoint_payload", "check_same_model",
           "code_version", "hardware", "load_initial_weights", "lr_factor", "read_initial_weights", "resume_state",
           "step_generator", "stop_on_signals"]


class TrainingStopped(RuntimeError):
    """Training cannot go on (e.g. a non-finite loss); the message says where and why."""


class TrainingInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; the step in progress was finished and saved to last.pt."""


def lr_factor(step: int, cfg: OptimConfig) -> float:
    if step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    progress = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.final_lr_ratio + (1 - cfg.final_lr_ratio) * 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))


def step_generator(seed: int, step: int, rank: int) -> torch.Generator:
    return torch.Generator().manual_seed((seed * 1_000_003 + step) * 97 + rank)


def code_version() -> str:
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                                cwd=Path(__file__).resolve().parent).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return f"{__version__}+{commit}" if commit else __version__


def checkpoint_payload(model: UniMaskM, cfg: TrainConfig, skeleton: Skeleton, meta: dict) -> dict:
    """Everything a user needs to load and trust a model; plain data, loadable with weights_only=True."""
    return {
        "format": CHECKPOINT_FORMAT,
        "model": model.state_dict(),
        "model_config": dataclasses.asdict(cfg.model),
        "train_config_toml": to_toml(cfg),
        "skeleton": skeleton.to_dict(),
        "frame": cfg.data.frame,
        "fps": 25.0,
        "t_obs": cfg.masks.t_obs,
        "t_pred": cfg.data.t_pred,
        "window": cfg.window,
        "code_version": code_version(),
        **meta,
    }


@contextlib.contextmanager
def stop_on_signals():
    """While inside: SIGINT and SIGTERM set ``stop["signal"]`` instead of killing the process, so the loop
    can finish its step, save last.pt and stop (the main thread only; elsewhere signals are left alone)."""
    stop = {"signal": 0}
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in previous:
        signal.signal(sig, lambda signum, frame: stop.update(signal=signum))
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def resume_state(model: UniMaskM, opt, ema, path: Path, state: dict) -> tuple[int, float, dict]:
    """Load a last.pt's weights and optimiser state; (steps done, best validation score, history)."""
    try:
        model.load_state_dict(state.get("trained", state["model"]))
        opt.load_state_dict(state["optimizer"])
        if ema is not None:
            if "ema" not in state:
                raise CheckpointError(f"{path}: checkpoint lacks 'ema', which optim.ema_decay > 0 needs")
            ema.load_state_dict(state["ema"])
    except (RuntimeError, ValueError, KeyError, TypeError) as err:
        if isinstance(err, CheckpointError):
            raise
        first = str(err).strip().splitlines()[0][:300] if str(err).strip() else type(err).__name__
        raise CheckpointError(f"{path}: cannot resume this run from it (its model or optimiser differs from the "
                              f"config's): {first}") from None
    return int(state["step"]), float(state["best_val"]), state["history"]


def read_initial_weights(init: str) -> tuple[Path, dict]:
    """The init checkpoint (a file of this project, or an older one with just the weights and config)."""
    return read_checkpoint(init, require=("model",), unimask_format=False)


def check_same_model(path: Path, state: dict, config: ModelConfig, role: str) -> None:
    """The checkpoint's model config must equal ``config`` (a checkpoint from before an option existed has
    that option's default)."""
    try:
        same = model_config_from_dict(state.get("model_config", {})) == config
    except (TypeError, ValueError):
        same = False
    if not same:
        raise CheckpointError(f"{path}: {role} checkpoint's model config differs from this run's [model]")


def load_initial_weights(model: UniMaskM, path: Path, state: dict) -> None:
    """Start from a checkpoint's weights; its model config must equal this run's."""
    check_same_model(path, state, model.config, "init")
    try:
        model.load_state_dict(state["model"])
    except (RuntimeError, TypeError, AttributeError) as err:
        raise CheckpointError(f"{path}: init weights do not fit the model config: "
                              f"{str(err).strip().splitlines()[0][:300]}") from None


def hardware(device: str, world: int) -> str:
    if "cuda" in device:
        return f"{world}× {torch.cuda.get_device_name(device)}"
    return f"{world} process(es) × {torch.get_num_threads()} CPU thread(s)"

def backward_step(model, opt, loss: torch.Tensor, step: int, grad_clip: float) -> None:
    """Back-propagate ``loss`` and step the optimiser with the gradient norm clipped; a non-finite loss
    stops the run (:class:`TrainingStopped`) before it reaches the weights."""
    if not math.isfinite(loss.item()):
        raise TrainingStopped(f"non-finite loss ({loss.item()}) at step {step}; lower optim.lr or check the data")
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    opt.step()
