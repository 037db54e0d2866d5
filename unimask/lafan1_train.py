"""Training on LaFAN1 (``unimask train`` with ``data.dataset = "lafan1"``): the engine of :mod:`unimask.train`
with LaFAN1 windows, 9 channels per joint (:mod:`unimask.lafan1_model`) and a forward-kinematics loss.

Every step draws 65-frame slices of subjects 1–4 at random starts (a take weighted by its number of
starts), prepares them exactly as the benchmark's test windows (centred, turned at frame 9), keeps the
model's first ``window`` frames and masks them with the unified task mix and curriculum of
:func:`unimask.masks.sample_training_mask`. The loss on the hidden entries (an inbetweening window's transition only,
:func:`scored_entries`) is the channels' per-joint L2 error plus :data:`FK_POSITION_WEIGHT` × the per-joint L2 error of the positions by forward kinematics,
normalised by the benchmark's L2P statistics (so the loss sees what L2P scores). Validation (monitoring
only, on subject 1–4 windows: the test subject is never looked at) reports L2P at 15 and 30 frames as a
ratio to interpolation.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from unimask.checkpoints import RESUME_KEYS, read_checkpoint, save_checkpoint
from unimask.config import ConfigError
from unimask.data.lafan1 import (
    LICENSE,
    N_PAST,
    TRAIN_SUBJECTS,
    Take,
    Windows,
    load_takes,
    make_windows,
    position_stats,
    prepare_windows,
    window_starts,
)
from unimask.lafan1_metrics import interpolation, l2p, truth
from unimask.lafan1_model import CHANNELS, TASK, InbetweenPredictor, features_to_pose, window_features
from unimask.masks import TASKS, sample_training_mask
from unimask.model import UniMaskM
from unimask.train_config import to_toml
from unimask.training import (
    TrainingInterrupted,
    backward_step,
    checkpoint_payload,
    hardware,
    load_initial_weights,
    lr_factor,
    read_initial_weights,
    resume_state,
    step_generator,
    stop_on_signals,
)

__all__ = ["FK_POSITION_WEIGHT", "SLICE", "WindowSampler", "lafan1_loss", "scored_entries", "train_lafan1"]

FK_POSITION_WEIGHT = 1.0
SLICE = 65  # frames of a benchmark test window: training slices are prepared the same way
VAL_WINDOWS = 256
VAL_TRANSITIONS = (15, 30)


class WindowSampler:
    """Random 65-frame slices of the training takes, prepared as benchmark windows."""

    def __init__(self, takes: list[Take], stride: int) -> None:
        self.takes = takes
        self.starts = [window_starts(t.num_frames, SLICE, stride) for t in takes]
        sizes = np.array([len(s) for s in self.starts], dtype=np.float64)
        if not sizes.sum():
            raise ConfigError(f"no LaFAN1 training take holds more than {SLICE} frames")
        self.cumulative = np.cumsum(sizes) / sizes.sum()

    @property
    def num_windows(self) -> int:
        return int(sum(len(s) for s in self.starts))

    def sample(self, batch: int, gen: torch.Generator) -> Windows:
        u = torch.rand(batch, generator=gen, dtype=torch.float64).numpy()
        v = torch.rand(batch, generator=gen, dtype=torch.float64).numpy()
        take_of = np.minimum(np.searchsorted(self.cumulative, u, side="right"), len(self.takes) - 1)
        quats, roots = [], []
        for k, r in zip(take_of, v):
            start = self.starts[k][int(r * len(self.starts[k]))]
            quats.append(self.takes[k].local_quat[start:start + SLICE])
            roots.append(self.takes[k].root_pos[start:start + SLICE])
        return prepare_windows(np.stack(quats), np.stack(roots), self.takes[0].skeleton)


def _batch(windows: Windows, window: int) -> torch.Tensor:
    f = slice(0, window)
    return torch.from_numpy(window_features(windows.global_quat[:, f], windows.global_pos[:, f]))


def scored_entries(visible: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
    """(B, T, J) bool: the hidden entries the loss scores. An inbetweening window scores its transition only
    (the frames before its keyframe, the last frame with a visible joint): the frames after the keyframe are
    hidden but no part of the task, and would otherwise outnumber a short transition's frames."""
    frame = torch.arange(visible.shape[1], device=visible.device)
    keyframe = torch.where(visible.any(-1), frame, 0).amax(1)  # (B,)
    inbetween = (task == TASKS.index("inbetween")).unsqueeze(1)
    return ~visible & ((frame < keyframe.unsqueeze(1)) | ~inbetween).unsqueeze(-1)


def lafan1_loss(model: UniMaskM, pred: torch.Tensor, x: torch.Tensor, scored: torch.Tensor,
                x_std: torch.Tensor, optim=None) -> torch.Tensor:
    """Channel error (with ``optim``'s velocity term and horizon weighting) plus the normalised
    forward-kinematics position error, on the ``scored`` entries (B, T, J)."""
    extra = {} if optim is None else {"velocity_weight": optim.velocity_weight, "horizon_power": optim.horizon_power}
    loss = UniMaskM.loss(pred, x, ~scored, "hidden", **extra)
    _, pos_pred = features_to_pose(pred, model.skeleton)
    err = torch.linalg.vector_norm((pos_pred - x[..., :3]) / x_std, dim=-1)  # (B, T, J)
    weight = scored.to(err.dtype)
    return loss + FK_POSITION_WEIGHT * (err * weight).sum() / weight.sum().clamp(min=1.0)


def validate(predictor: InbetweenPredictor, val: Windows, x_mean: np.ndarray, x_std: np.ndarray) -> list[float]:
    """L2P of the model over L2P of interpolation at :data:`VAL_TRANSITIONS` (monitoring windows)."""
    predictor.model.eval()
    ratios = []
    for n in VAL_TRANSITIONS:
        true = truth(val, n)
        ours = l2p(predictor(val, n).global_pos, true.global_pos, x_mean, x_std)
        ratios.append(ours / l2p(interpolation(val, n).global_pos, true.global_pos, x_mean, x_std))
    predictor.model.train()
    return ratios


def _data(cfg) -> tuple[list[Take], np.ndarray, np.ndarray, Windows]:
    if not cfg.data.root:
        raise ConfigError("data.root is empty: pass --root DIR or set data.root to the LaFAN1 BVH folder")
    takes = load_takes(cfg.data.root, TRAIN_SUBJECTS)
    x_mean, x_std = position_stats(make_windows(takes, 50, 20))  # the benchmark's statistics
    val = make_windows(takes, SLICE, 40)
    pick = np.random.RandomState(0).permutation(len(val))[:VAL_WINDOWS]  # one monitoring set for every run
    val = Windows(val.local_quat[pick], val.root_pos[pick], val.global_quat[pick], val.global_pos[pick],
                  val.skeleton, ())
    return takes, x_mean, x_std, val


def _check_config(cfg) -> None:
    if cfg.model.channels != CHANNELS:
        raise ConfigError(f"LaFAN1 training needs model.channels = {CHANNELS} (position + 6D), got "
                          f"{cfg.model.channels}")
    if cfg.masks.t_past != N_PAST or cfg.window > SLICE:
        raise ConfigError(f"LaFAN1 inbetweening needs masks.t_past = {N_PAST} and a window of at most {SLICE} "
                          f"frames, got t_past {cfg.masks.t_past} and window {cfg.window}")


def train_lafan1(cfg, *, device: str = "cpu", precision: str = "fp32", resume: bool = False, command: str = "",
                 progress: bool = True, until: int | None = None) -> dict:
    """Run (or resume) a LaFAN1 training; the same contract as :func:`unimask.train.train`."""
    if precision != "fp32":
        raise ConfigError("LaFAN1 training runs in fp32 only")
    _check_config(cfg)
    out = cfg.out_dir
    # Checkpoints are read before the data, so a bad file fails in a second, not after the loading.
    init = read_initial_weights(cfg.init) if cfg.init else None
    resumed = _resume_source(cfg, device) if resume else None
    takes, x_mean, x_std, val = _data(cfg)
    sampler = WindowSampler(takes, cfg.data.stride)
    skeleton = takes[0].skeleton
    torch.manual_seed(cfg.seed)
    model = UniMaskM(cfg.model, skeleton)
    if init is not None:  # fine-tuning: the same architecture's weights and normalisation
        load_initial_weights(model, *init)
    else:
        stats_x = _batch(sampler.sample(4096, torch.Generator().manual_seed(cfg.seed)), cfg.window).flatten(0, 1)
        model.set_normalisation(stats_x.mean(0), stats_x.std(0).clamp(min=1e-3))
    model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    std_t = torch.as_tensor(x_std.reshape(-1, 3), dtype=torch.float32, device=device)  # (J, 3)
    history: dict[str, list] = {"step": [], "loss": [], "lr": [], "val_step": [], "val_l2p_ratio": []}
    start, best = 0, float("inf")
    if resumed is not None and "optimizer" in resumed[1]:
        start, best, history = resume_state(model, opt, None, *resumed)
    elif resumed is not None:  # the published best weights: the optimiser's moments start afresh
        load_initial_weights(model, *resumed)
        start, best, history = int(resumed[1]["step"]), float(resumed[1]["best_val"]), resumed[1]["history"]
    counts = [[t.name, t.num_frames] for t in takes]
    data_desc = {"dataset": "lafan1", "init": cfg.init, "train_subjects": list(TRAIN_SUBJECTS), "train_takes": counts,
                 "train_frames": int(sum(c for _, c in counts)), "licence": LICENSE,
                 "windows": f"{SLICE}-frame slices at random starts (stride {cfg.data.stride}), centred, facing "
                            f"unified at frame {N_PAST - 1}; the model reads the first {cfg.window}",
                 "channels": "per joint: global position [m] (3) + global rotation 6D (6)",
                 "l2p_mean": x_mean.tolist(), "l2p_std": x_std.tolist()}
    stop_at = cfg.optim.steps if until is None else min(until, cfg.optim.steps)
    bar = tqdm(range(start, stop_at), initial=start, total=cfg.optim.steps, disable=not progress, unit="step")
    meta = {"task": TASK, "fps": 30.0, "frame": "lafan1-window", "t_obs": N_PAST, "data": data_desc,
            "train_command": command, "step": start, "hardware": hardware(device, 1), "history": history}
    last_saved = time.monotonic()

    def save_last(step_done: int) -> None:
        nonlocal last_saved
        payload = checkpoint_payload(model, cfg, skeleton, {**meta, "step": step_done})
        save_checkpoint(out / "last.pt", {**payload, "optimizer": opt.state_dict(), "best_val": best})
        last_saved = time.monotonic()

    t_start = time.perf_counter()
    with stop_on_signals() as stop:  # from here on a signal stops the run after a step, saved
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.toml").write_text(to_toml(cfg))
        for step in bar:
            loss, lr = _optimise(cfg, model, opt, sampler, skeleton, std_t, step, device)
            if step % cfg.log_every == 0:
                history["step"].append(step)
                history["loss"].append(loss)
                history["lr"].append(lr)
                bar.set_postfix(loss=f"{loss:.4f}", lr=f"{lr:.2e}")
            if (step + 1) % cfg.val_every == 0 or step == stop_at - 1:
                ratios = validate(InbetweenPredictor(model), val, x_mean, x_std)
                history["val_step"].append(step + 1)
                history["val_l2p_ratio"].append([round(r, 4) for r in ratios])
                meta.update(step=step + 1, val_l2p_ratio_to_interpolation=dict(zip(map(str, VAL_TRANSITIONS), ratios)))
                if float(np.mean(ratios)) < best:
                    best = float(np.mean(ratios))
                    _save_best(cfg, checkpoint_payload(model, cfg, skeleton, {**meta, "best_val": best}))
                save_last(step + 1)
                # the weights at this step, without optimiser state
                save_checkpoint(out / "final.pt", checkpoint_payload(model, cfg, skeleton, meta))
                bar.write(f"step {step + 1}: L2P / interpolation at {VAL_TRANSITIONS} frames (training subjects) "
                          f"{np.round(ratios, 3).tolist()}")
            elif stop["signal"] or time.monotonic() - last_saved >= cfg.checkpoint_every_s:
                save_last(step + 1)
            if stop["signal"]:
                name = signal.Signals(stop["signal"]).name
                raise TrainingInterrupted(f"{name} after step {step + 1}: saved {out / 'last.pt'}; continue with "
                                          "--resume")
    wall = time.perf_counter() - t_start
    return {"best_val_mean_mm": best, "history": history, "wall_s": wall, "out": str(out),
            "rank": 0, "summary": f"L2P / interpolation on training-subject windows: {best:.3f} (mean over "
                       f"{VAL_TRANSITIONS} frames); checkpoints in {out}"}


def published_fallback(cfg) -> Path | None:
    """The committed best weights (``publish``) that ``--resume`` takes when OUT/last.pt is gone, as on a
    fresh clone; None when last.pt is there or nothing is published."""
    if (cfg.out_dir / "last.pt").exists() or not cfg.publish or not Path(cfg.publish).exists():
        return None
    return Path(cfg.publish)


def _resume_source(cfg, device: str) -> tuple[Path, dict]:
    """OUT/last.pt (weights, optimiser, history) when it exists, else :func:`published_fallback`."""
    last = cfg.out_dir / "last.pt"
    published = published_fallback(cfg)
    if published is None:
        return read_checkpoint(last, require=RESUME_KEYS, device=device)
    path, state = read_checkpoint(published, require=("model", "step", "best_val", "history"), device=device)
    print(f"{last}: not found; resuming from the published best weights {path} (step {state['step']}), "
          "with a fresh optimiser state")
    return path, state


def _save_best(cfg, payload: dict) -> None:
    """Weights only: OUT/best.pt and, when set, the committed copy (the same path each time)."""
    save_checkpoint(cfg.out_dir / "best.pt", payload)
    if cfg.publish:
        Path(cfg.publish).parent.mkdir(parents=True, exist_ok=True)
        save_checkpoint(Path(cfg.publish), payload)


def _optimise(cfg, model: UniMaskM, opt, sampler: WindowSampler, skeleton, std_t: torch.Tensor, step: int,
              device: str) -> tuple[float, float]:
    """One optimiser step on a freshly sampled batch; (loss, learning rate)."""
    lr = cfg.optim.lr * lr_factor(step, cfg.optim)
    for group in opt.param_groups:
        group["lr"] = lr
    gen = step_generator(cfg.seed, step, 0)
    x = _batch(sampler.sample(cfg.optim.batch_size, gen), cfg.window)
    mask = sample_training_mask(len(x), cfg.window, skeleton.partition(cfg.model.partition), step,
                                cfg.optim.steps, cfg.masks, generator=gen)
    torch.manual_seed(cfg.seed * 7919 + step * 31)  # dropout, reproducible on resume
    x, visible = x.to(device), mask.visible.to(device)
    loss = lafan1_loss(model, model(x, visible), x, scored_entries(visible, mask.task.to(device)), std_t, cfg.optim)
    backward_step(model, opt, loss, step, cfg.optim.grad_clip)
    return loss.item(), lr
