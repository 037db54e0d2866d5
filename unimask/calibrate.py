"""``unimask calibrate``: fit a world-frame checkpoint's hypotheses spread (:mod:`unimask.hypotheses`) on the
real handover takes and store it in the checkpoint. Its own module because it needs the loaders (checkpoints,
online predictors, the takes) that the spread itself must not import."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from unimask.checkpoints import read_checkpoint, save_checkpoint
from unimask.data.handover_motion import handover_sequences, handover_windows
from unimask.data.windows import PROTOCOL_CONTEXT
from unimask.hypotheses import HypothesesPredictor, calibration, fit_scale
from unimask.metrics import HORIZONS_MS, horizon_frames
from unimask.online import load_predictor
from unimask.skeleton import h36m_skeleton
from unimask.train import to_world_frame

__all__ = ["calibrate_checkpoint"]


def calibrate_checkpoint(checkpoint: str, root: str, out: str, *, split: str = "val", hypotheses: int = 8,
                         command: str = "") -> dict:
    """Fit the per-frame scale of ``checkpoint``'s hypotheses spread on the real handover takes of ``split``
    (every forecast window of both people, every joint, world frame; :mod:`unimask.data.handover_motion`)
    and write the checkpoint again to ``out`` with ``meta["spread"]`` (the weights unchanged).

    Returns:
        The stored record: method, hypotheses, scale per frame, the takes, the command, and the calibration
        (coverage and CRPS [mm] at the protocol horizons) before and after scaling on those takes.
    """
    skeleton = h36m_skeleton(22)
    model = load_predictor(checkpoint, frame="world", skeleton=skeleton)
    t_obs, t_pred = int(model.meta["t_obs"]), int(model.meta["t_pred"])
    raw = HypothesesPredictor(model, hypotheses)
    errors, sigmas = [], []
    predicted = list(skeleton.predicted)
    for group in handover_windows(handover_sequences(root, split), t_obs, t_pred):
        w = torch.from_numpy(group.windows[:, PROTOCOL_CONTEXT - t_obs :][:, :, predicted]).float()
        w = to_world_frame(w, t_obs, skeleton.reference_position())
        visible = torch.zeros(w.shape[:3], dtype=torch.bool)
        visible[:, :t_obs] = True
        for i in range(0, len(w), 256):
            mean, std = raw.with_spread(w[i : i + 256], visible[i : i + 256])
            errors.append((w[i : i + 256, t_obs:] - mean[:, t_obs:]).double().numpy())
            sigmas.append(std[:, t_obs:].double().numpy())
    error, sigma = np.concatenate(errors), np.concatenate(sigmas)
    scale = fit_scale(error, sigma)
    frames = [f for f in horizon_frames(HORIZONS_MS, 25.0) if f <= t_pred]

    def scored(k: np.ndarray) -> dict:
        return {str(h): {key: round(v * (1000.0 if key == "crps" else 1.0), 4) for key, v in
                         calibration(error[:, f - 1], k[f - 1] * sigma[:, f - 1]).items()}
                for h, f in zip(HORIZONS_MS, frames)}

    record = {"method": "yaw hypotheses", "hypotheses": hypotheses,
              "scale": np.concatenate([np.ones(t_obs), scale]).round(4).tolist(),
              "fitted_on": f"Dynamic Human-to-Human Handover Dataset, {split} split, {len(error)} forecast windows "
                           "(both people, every predicted joint); its authors state no licence: research use",
              "command": command, "raw": scored(np.ones(t_pred)), "calibrated": scored(scale)}
    path, state = read_checkpoint(checkpoint)
    save_checkpoint(Path(out), {**state, "spread": record})
    return record
