"""Training engine: ``unimask train CONFIG.toml`` in one process, or under ``torchrun`` with DDP.

Determinism: every step draws its batch, masks and dropout from generators seeded by (seed, step, rank),
so a resumed run continues exactly as an uninterrupted one would, and CPU runs repeat bit for bit.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from unimask.checkpoints import RESUME_KEYS, read_checkpoint, save_checkpoint
from unimask.cliutil import check_output_dir
from unimask.config import (
    ConfigError,
)
from unimask.data import h36m
from unimask.data.windows import WindowSource, h36m_test_starts
from unimask.masks import forecast_mask, sample_training_mask
from unimask.metrics import HORIZONS_MS, horizon_frames, mpjpe_at
from unimask.model import UniMaskM
from unimask.readings import corrupt_readings
from unimask.skeleton import Skeleton, h36m_skeleton
from unimask.train_config import DataConfig, OptimConfig, TrainConfig, load_train_config, to_toml
from unimask.training import (
    TrainingInterrupted,
    TrainingStopped,
    backward_step,
    check_same_model,
    checkpoint_payload,
    hardware,
    load_initial_weights,
    lr_factor,
    read_initial_weights,
    resume_state,
    step_generator,
    stop_on_signals,
)

__all__ = ["DataConfig", "OptimConfig", "TrainConfig", "TrainingStopped", "TrainingInterrupted",
           "load_train_config", "train", "train_from_cli", "save_checkpoint", "to_toml"]


# --- data --------------------------------------------------------------------------------------------


def to_world_frame(x: torch.Tensor, t_obs: int, reference: int, yaw: torch.Tensor | None = None) -> torch.Tensor:
    """Positions relative to the reference joint in the last observed frame, optionally turned about the
    vertical (y) by ``yaw``.

    x (B, T, J, 3); reference: joint position (``Skeleton.reference_position()``); yaw (B,) [rad] or None.
    """
    x = x - x[:, t_obs - 1, reference][:, None, None, :]
    if yaw is None:
        return x
    c, s = torch.cos(yaw), torch.sin(yaw)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    rot = torch.stack([torch.stack([c, zero, s], -1), torch.stack([zero, one, zero], -1),
                       torch.stack([-s, zero, c], -1)], -2)  # (B, 3, 3)
    return torch.einsum("bij,btkj->btki", rot, x)


def load_sources(cfg: TrainConfig, skeleton: Skeleton) -> tuple[WindowSource | None, ...]:
    """(dataset source, synthetic source, real-handover source); any may be None."""
    frame = cfg.data.frame
    dataset = None
    if cfg.data.dataset == "h36m":
        if not cfg.data.root:
            raise ConfigError("data.root is empty: pass --root DIR or set data.root to the Human3.6M folder")
        phases = (0, 1) if cfg.data.every_phase else (0,)
        train_seqs = h36m.load_split(cfg.data.root, "train", frame=frame, phases=phases)
        dataset = WindowSource.from_sequences(train_seqs, skeleton, cfg.window, cfg.data.stride)
    synthetic = None
    if cfg.data.dataset == "synthetic" or cfg.data.synthetic_fraction > 0:
        from unimask.data.synthetic import training_sequences

        sequences = training_sequences(frame=frame, seed=cfg.seed, handovers=cfg.data.synthetic_handovers)
        synthetic = WindowSource.from_sequences(sequences, skeleton, cfg.window, 1)
    handover = None
    if cfg.data.handover_fraction > 0:
        from unimask.data.handover_motion import handover_sequences

        sequences = handover_sequences(cfg.data.handover_root, "train")
        handover = WindowSource.from_sequences(sequences, skeleton, cfg.window, 1)
    return dataset, synthetic, handover


def validation_windows(cfg: TrainConfig, skeleton: Skeleton) -> torch.Tensor:
    """S11 (or synthetic) protocol-style windows (N, T, J, 3) [m] in the training frame."""
    if cfg.data.dataset == "h36m":
        seqs = h36m.load_split(cfg.data.root, "val", frame=cfg.data.frame)
    else:
        from unimask.data.synthetic import training_sequences

        seqs = training_sequences(frame=cfg.data.frame, seed=cfg.seed + 10_000)
    windows = []
    start_in_window = 50 - cfg.masks.t_obs  # protocol layout: first predicted frame at start + 50
    for seq in seqs:
        if seq.num_frames < 150 + 75:
            continue
        starts, _ = h36m_test_starts(seq.num_frames, seq.num_frames, cfg.data.val_windows_per_take)
        for s in starts + start_in_window:
            windows.append(seq.positions[s : s + cfg.window, list(skeleton.predicted)])
    if not windows:
        raise ConfigError("no validation sequence is long enough for a protocol window")
    x = torch.from_numpy(np.stack(windows)).float()
    if cfg.data.frame == "world":
        x = to_world_frame(x, cfg.masks.t_obs, skeleton.reference_position())
    return x


# --- engine ------------------------------------------------------------------------------------------


def sample_batch(cfg: TrainConfig, sources, skeleton: Skeleton, step: int, rank: int, batch: int):
    """One step's windows (B, T, J, 3) and masks (B, T, J), fully determined by (seed, step, rank). The
    windows are clean; :func:`corrupt_readings` makes what the model is shown (``cfg.readings``)."""
    gen = step_generator(cfg.seed, step, rank)
    parts = [source.sample(count, cfg.window, gen) for source, count in zip(sources, batch_shares(cfg, batch, sources))
             if count]
    x = torch.cat(parts)
    if cfg.data.frame == "world":
        yaw = torch.rand(batch, generator=gen) * 2 * math.pi if cfg.data.random_yaw else None
        x = to_world_frame(x, cfg.masks.t_obs, skeleton.reference_position(), yaw)
    mask = sample_training_mask(batch, cfg.window, skeleton.partition(cfg.model.partition), step,
                                cfg.optim.steps, cfg.masks, generator=gen)
    return x, mask.visible


def batch_shares(cfg: TrainConfig, batch: int, sources) -> tuple[int, int, int]:
    """Windows per step from (dataset, synthetic, real handovers): the fractions' shares, the rest from the
    dataset (all of it from the synthetic motions when there is no dataset)."""
    dataset, _, _ = sources
    n_hand = round(batch * cfg.data.handover_fraction)
    n_synth = batch - n_hand if dataset is None else round(batch * cfg.data.synthetic_fraction)
    return batch - n_synth - n_hand, n_synth, n_hand


def hand_joint_weight(skeleton: Skeleton, hand_weight: float) -> torch.Tensor | None:
    """(J,) loss weight per predicted joint: ``hand_weight`` on both hands' joints (wrist, thumb, hand end),
    1 elsewhere; None when it is 1 (a plain mean)."""
    if hand_weight == 1.0:
        return None
    names = [skeleton.joint_names[j] for j in skeleton.predicted]
    hands = {"LeftHand", "LeftHandThumb_Site", "L_Wrist_End", "RightHand", "RightHandThumb_Site", "R_Wrist_End"}
    return torch.tensor([hand_weight if name in hands else 1.0 for name in names])


def normalisation_stats(sources, cfg: TrainConfig, skeleton: Skeleton) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-joint mean/std (J, 3) over a fixed sample of training windows, in the training frame."""
    gen = torch.Generator().manual_seed(cfg.seed)
    dataset, synthetic, _ = sources
    source = dataset if dataset is not None else synthetic
    x = source.sample(4096, cfg.window, gen)
    if cfg.data.frame == "world":
        x = to_world_frame(x, cfg.masks.t_obs, skeleton.reference_position())
    flat = x.reshape(-1, x.shape[-2], x.shape[-1])
    return flat.mean(0), flat.std(0).clamp(min=1e-3)


@torch.no_grad()
def validate(model: UniMaskM, windows: torch.Tensor, t_obs: int, t_pred: int, fps: float = 25.0) -> np.ndarray:
    """Forecast MPJPE [mm] at the protocol horizons on the validation windows (predicted joints)."""
    model.eval()
    visible = forecast_mask(len(windows), t_obs, t_pred, windows.shape[2])
    preds = torch.cat([model(windows[i : i + 256], visible[i : i + 256]) for i in range(0, len(windows), 256)])
    model.train()
    future = slice(t_obs, t_obs + t_pred)
    frames = tuple(f for f in horizon_frames(HORIZONS_MS, fps) if f <= t_pred)  # the horizons the window holds
    return mpjpe_at(preds[:, future], windows[:, future], frames) * 1000.0


def _distributed() -> tuple[int, int]:
    """(rank, world size); initialises the process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() and os.environ.get("UNIMASK_DEVICE") == "cuda"
                                else "gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def train(cfg: TrainConfig, *, device: str = "cpu", precision: str = "fp32", resume: bool = False,
          command: str = "", progress: bool = True, until: int | None = None) -> dict:
    """Run (or resume) training; returns a summary with the best validation error.

    ``until`` stops after that many steps (a time-boxed run; resume later), while the schedule still
    follows ``optim.steps``.

    Raises:
        TrainingStopped: on a non-finite loss.
    """
    if cfg.data.dataset == "lafan1":  # its own windows, channels and loss
        from unimask.lafan1_train import train_lafan1

        return train_lafan1(cfg, device=device, precision=precision, resume=resume, command=command,
                            progress=progress, until=until)
    rank, world = _distributed()
    if device == "cuda":
        device = f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
        torch.cuda.set_device(device)
    skeleton = h36m_skeleton(22)
    out = cfg.out_dir
    # Checkpoints are read before the data, so a bad file fails in a second, not after the loading.
    init_state = read_initial_weights(cfg.init) if cfg.init else None
    state = read_checkpoint(out / "last.pt", require=RESUME_KEYS, device=device) if resume else None
    for role, checkpoint in (("init", init_state), ("resumed", state)):
        if checkpoint is not None:
            check_same_model(*checkpoint, cfg.model, role)
    sources = load_sources(cfg, skeleton)
    val = validation_windows(cfg, skeleton)
    torch.manual_seed(cfg.seed)
    model = UniMaskM(cfg.model, skeleton)
    if init_state is not None:
        load_initial_weights(model, *init_state)
    model.set_normalisation(*normalisation_stats(sources, cfg, skeleton))  # of this run's data and frame
    model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    ema = _moving_average(model, cfg.optim.ema_decay)
    history: dict[str, list] = {"step": [], "loss_mm": [], "lr": [], "val_step": [], "val_mpjpe_mm": []}
    start, best = 0, float("inf")
    if state is not None:
        start, best, history = resume_state(model, opt, ema, *state)
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[device] if "cuda" in device else None)
    per_rank = cfg.optim.batch_size // world
    subjects = ({"train_subjects": list(h36m.SPLITS["train"]), "val_subjects": list(h36m.SPLITS["val"])}
                if cfg.data.dataset == "h36m" else {"train_subjects": "built-in synthetic motions"})
    data_desc = {"dataset": cfg.data.dataset, **subjects, "frame": cfg.data.frame,
                 "synthetic_fraction": cfg.data.synthetic_fraction,
                 "synthetic_handovers": cfg.data.synthetic_handovers,
                 **({"handover_fraction": cfg.data.handover_fraction,
                     "handover_takes": "Dynamic Human-to-Human Handover Dataset (Kim et al., ICRA 2025), train split "
                                       "(normal takes 0-719), both people; its authors state no licence: research use"}
                    if cfg.data.handover_fraction else {}),
                 "train_windows": int(sum(len(s.starts) for s in sources if s is not None))}
    autocast = (torch.autocast(device_type=device.split(":")[0], dtype=torch.bfloat16) if precision == "bf16"
                else contextlib.nullcontext())
    stop_at = cfg.optim.steps if until is None else min(until, cfg.optim.steps)
    bar = tqdm(range(start, stop_at), initial=start, total=cfg.optim.steps, disable=not progress or rank,
               dynamic_ncols=True, unit="step")
    t_start, windows_done = time.perf_counter(), 0
    meta = {"data": data_desc, "train_command": command, "step": start, "hardware": hardware(device, world),
            "history": history}
    last_saved = time.monotonic()

    def save_last(scored, step_done: int) -> None:
        nonlocal last_saved
        resume_state = {"optimizer": opt.state_dict(), "best_val": best}
        if ema is not None:  # "model" holds the average; resuming needs the trained weights too
            resume_state.update(ema=ema.state_dict(), trained=model.state_dict())
        payload = checkpoint_payload(scored, cfg, skeleton, {**meta, "step": step_done})
        save_checkpoint(out / "last.pt", {**payload, **resume_state})
        last_saved = time.monotonic()

    scored = model if ema is None else ema.module  # the weights that are saved
    with stop_on_signals() as stop:
        if rank == 0:  # from here on a signal stops the run after a step, saved
            out.mkdir(parents=True, exist_ok=True)
            (out / "config.toml").write_text(to_toml(cfg))
        for step in bar:
            lr = cfg.optim.lr * lr_factor(step, cfg.optim)
            loss = _optimise(cfg, net, model, opt, ema, sample_batch(cfg, sources, skeleton, step, rank, per_rank),
                             step, rank, lr, device, autocast)
            windows_done += per_rank * world
            if step % cfg.log_every == 0 or step == cfg.optim.steps - 1:
                history["step"].append(step)
                history["loss_mm"].append(loss * 1000.0)
                history["lr"].append(lr)
                rate = windows_done / max(time.perf_counter() - t_start, 1e-9)
                bar.set_postfix(loss_mm=f"{loss * 1000:.1f}", lr=f"{lr:.2e}", win_s=f"{rate:.0f}")
            if rank == 0 and ((step + 1) % cfg.val_every == 0 or step == stop_at - 1):
                errors = validate(scored, val.to(device), cfg.masks.t_obs, cfg.data.t_pred)
                score = float(errors.mean())
                history["val_step"].append(step + 1)
                history["val_mpjpe_mm"].append(errors.round(2).tolist())
                meta.update(step=step + 1, val_mpjpe_mm=errors.tolist())
                if score < best:
                    best = score
                    save_checkpoint(out / "best.pt", checkpoint_payload(scored, cfg, skeleton, meta))
                save_last(scored, step + 1)
                bar.write(f"step {step + 1}: val MPJPE [mm] {np.round(errors, 1).tolist()} (best mean {best:.1f})")
            elif rank == 0 and (stop["signal"] or time.monotonic() - last_saved >= cfg.checkpoint_every_s):
                save_last(scored, step + 1)
            if stop["signal"]:
                name = signal.Signals(stop["signal"]).name
                raise TrainingInterrupted(f"{name} after step {step + 1}: saved {out / 'last.pt'}; continue with "
                                          "--resume")
            if world > 1:
                dist.barrier()
        if rank == 0 and stop_at == cfg.optim.steps and stop_at > start:  # the schedule's end, weights only
            save_checkpoint(out / "final.pt", checkpoint_payload(scored, cfg, skeleton, meta))
    wall = time.perf_counter() - t_start
    if world > 1:
        dist.destroy_process_group()
    return {"best_val_mean_mm": best, "history": history, "wall_s": wall, "out": str(out), "rank": rank}


def _optimise(cfg: TrainConfig, net, model: UniMaskM, opt, ema, batch, step: int, rank: int, lr: float,
              device: str, autocast) -> float:
    """One optimisation step on ``batch`` (windows, visible); returns the loss [m]."""
    x, visible = batch
    for group in opt.param_groups:
        group["lr"] = lr
    readings = corrupt_readings(x, cfg.readings, step_generator(cfg.seed + 1, step, rank))
    torch.manual_seed(cfg.seed * 7919 + step * 31 + rank)  # dropout, reproducible on resume
    x, readings, visible = x.to(device), readings.to(device), visible.to(device)
    with autocast:
        pred = net(readings, visible)  # through the DDP wrapper, so gradients are all-reduced
    loss = UniMaskM.loss(pred.float(), x, visible, cfg.optim.loss_on, cfg.optim.velocity_weight,
                         cfg.optim.horizon_power, hand_joint_weight(model.skeleton, cfg.optim.hand_weight))
    backward_step(model, opt, loss, step, cfg.optim.grad_clip)
    if ema is not None:
        ema.update_parameters(model)
    return loss.item()


def _moving_average(model: UniMaskM, decay: float) -> torch.optim.swa_utils.AveragedModel | None:
    """An exponential moving average of ``model``'s weights (None when ``decay`` is 0); its buffers (the
    normalisation) follow the model's."""
    if not decay:
        return None
    swa = torch.optim.swa_utils
    return swa.AveragedModel(model, multi_avg_fn=swa.get_ema_multi_avg_fn(decay), use_buffers=True)


def train_from_cli(args) -> None:
    cfg = load_train_config(args.config)
    overrides = {}
    if args.root is not None:
        overrides["data"] = dataclasses.replace(cfg.data, root=str(args.root.expanduser()))
    if args.handover_root is not None:
        overrides["data"] = dataclasses.replace(overrides.get("data", cfg.data),
                                                handover_root=str(args.handover_root.expanduser()))
    if args.steps is not None:
        overrides["optim"] = dataclasses.replace(cfg.optim, steps=args.steps)
    if args.out is not None:
        overrides["out"] = str(args.out)
    cfg = dataclasses.replace(cfg, **overrides)
    if args.device == "cuda":
        os.environ["UNIMASK_DEVICE"] = "cuda"
        if not torch.cuda.is_available():
            raise ValueError("--device cuda: no CUDA device is available")
    check_output_dir(cfg.out_dir, "--out" if args.out is not None else f"{args.config}: out")
    root = cfg.data.root and Path(cfg.data.root).expanduser()
    if cfg.data.dataset == "h36m" and not (root and root.is_dir()):
        where = "--root" if args.root is not None else f"{args.config}: data.root"
        raise ConfigError(f"{where} {cfg.data.root!r} is not a folder; expected the Human3.6M exp-map folder "
                          "(pass --root DIR)")
    if cfg.data.handover_fraction:
        from unimask.data.dynamic_handover import split_files

        where = "--handover-root" if args.handover_root is not None else f"{args.config}: data.handover_root"
        if not cfg.data.handover_root:
            raise ConfigError(f"{args.config}: data.handover_fraction is {cfg.data.handover_fraction:g} but "
                              "data.handover_root is empty; pass --handover-root DIR (the dataset's data/whole_motions)")
        try:
            split_files(Path(cfg.data.handover_root).expanduser(), "train")
        except ValueError as err:
            raise ConfigError(f"{where}: {err}") from None
    if args.resume and not (cfg.out_dir / "last.pt").is_file():
        from unimask.lafan1_train import published_fallback  # the one engine that falls back

        lafan1 = cfg.data.dataset == "lafan1"
        if not (lafan1 and published_fallback(cfg)):
            also = f", nor do its committed best weights {cfg.publish}" if lafan1 and cfg.publish else ""
            raise FileNotFoundError(f"--resume: {cfg.out_dir / 'last.pt'} does not exist{also}")
    command = "unimask " + " ".join(sys.argv[1:]) if sys.argv and "unimask" in sys.argv[0] else ""
    summary = train(cfg, device=args.device, precision=args.precision, resume=args.resume, command=command,
                    until=args.until)
    if summary["rank"] == 0:  # only rank 0 validates; the others know no score
        print(summary.get("summary") or f"best validation MPJPE (mean over horizons): "
              f"{summary['best_val_mean_mm']:.1f} mm; checkpoints in {summary['out']}")
