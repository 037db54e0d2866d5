"""UNIMASK-M on LaFAN1 windows: what the model reads and writes per joint, and the inbetweening predictor.

Per joint the model sees C = 9 channels: the global position [m] (3) and the global rotation in 6D (6), in
the window's frame (root centred, facing unified at the last past frame). Its output is read back as
rotations: the global rotations from the 6D channels, the root position from the root's position channels,
and every other joint's position by forward kinematics of those rotations, so the scored positions always
have the skeleton's bone lengths. Quaternions get their signs from the last past frame onwards (the
ground truth's signs are continuous, and L2Q counts signs).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from unimask.checkpoints import CHECKPOINT_FORMAT, CheckpointError, model_config_of, read_checkpoint
from unimask.data.lafan1 import N_PAST, Windows, remove_quat_discontinuities
from unimask.lafan1_metrics import Transition
from unimask.masks import inbetween_mask
from unimask.model import UniMaskM
from unimask.rotations import matrix_to_quat, matrix_to_sixd, quat_to_matrix, sixd_to_matrix_torch
from unimask.skeleton import Skeleton

__all__ = ["CHANNELS", "TASK", "window_features", "features_to_pose", "InbetweenPredictor", "load_inbetween"]

CHANNELS = 9  # global position (3) + global rotation 6D (6)
TASK = "lafan1-inbetween"  # a checkpoint's "task": what load_inbetween accepts


def window_features(global_quat: np.ndarray, global_pos: np.ndarray) -> np.ndarray:
    """(N, T, J, 4) global quaternions and (N, T, J, 3) positions [m] → (N, T, J, 9) float32 channels."""
    return np.concatenate([global_pos, matrix_to_sixd(quat_to_matrix(global_quat))], -1).astype(np.float32)


def features_to_pose(feat: torch.Tensor, skeleton: Skeleton) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, T, J, 9) channels → global rotations (B, T, J, 3, 3) and positions (B, T, J, 3) [m] by forward
    kinematics from the root's position channels (differentiable)."""
    rot = sixd_to_matrix_torch(feat[..., 3:])
    offsets = torch.tensor(skeleton.offsets, dtype=feat.dtype, device=feat.device)
    pos: list[torch.Tensor] = []
    for j, p in enumerate(skeleton.parents):
        pos.append(feat[..., j, :3] if p < 0 else pos[p] + rot[..., p, :, :] @ offsets[j])
    return rot, torch.stack(pos, -2)


class InbetweenPredictor:
    """A trained model filling the transition of LaFAN1 windows.

    Args:
        model: a UniMaskM with ``config.channels == 9`` over the LaFAN1 skeleton.
        meta: the checkpoint's description (kept for reports).
    """

    def __init__(self, model: UniMaskM, meta: dict | None = None) -> None:
        if model.config.channels != CHANNELS:
            raise ValueError(f"a LaFAN1 inbetweening model has {CHANNELS} channels, got {model.config.channels}")
        self.model = model.eval()
        self.meta = meta or {}

    @property
    def skeleton(self) -> Skeleton:
        return self.model.skeleton

    @property
    def window(self) -> int:
        return self.model.config.window

    def inputs(self, windows: Windows, n: int, n_past: int = N_PAST) -> tuple[torch.Tensor, torch.Tensor]:
        """The model's input (N, T, J, 9), NaN wherever hidden (so a leak would show), and visibility."""
        if n_past + n + 1 > self.window:
            raise ValueError(f"a transition of {n} frames needs {n_past + n + 1} frames; the model holds "
                             f"{self.window}")
        f = slice(0, self.window)
        x = torch.from_numpy(window_features(windows.global_quat[:, f], windows.global_pos[:, f]))
        visible = inbetween_mask(len(x), n_past, n, x.shape[2], window=self.window)
        return x.masked_fill(~visible[..., None], float("nan")), visible

    @torch.inference_mode()
    def __call__(self, windows: Windows, n: int, n_past: int = N_PAST, batch_size: int = 256) -> Transition:
        """The ``n`` transition frames of every window."""
        x, visible = self.inputs(windows, n, n_past)
        out = torch.cat([self.model(x[i:i + batch_size], visible[i:i + batch_size])
                         for i in range(0, len(x), batch_size)])
        rot, pos = features_to_pose(out, self.skeleton)
        f = slice(n_past, n_past + n)
        quat = matrix_to_quat(rot[:, f].double().numpy())
        quat = np.concatenate([windows.global_quat[:, n_past - 1:n_past], quat], 1)  # signs from the last past frame
        return Transition(remove_quat_discontinuities(quat, axis=1)[:, 1:], pos[:, f].double().numpy())


def load_inbetween(path_or_name: str | Path) -> InbetweenPredictor:
    """A LaFAN1 inbetweening checkpoint (a file, or a shipped name such as "lafan1-inbetween").

    Raises:
        CheckpointError: the file is not a UNIMASK-M checkpoint for this task.
    """
    path, state = read_checkpoint(path_or_name, unimask_format=False)  # the guarded read: empty, truncated, NaN
    if state.get("format") != CHECKPOINT_FORMAT or state.get("task") != TASK:
        raise CheckpointError(f"{path}: not a {TASK} checkpoint (task {state.get('task')!r}); train one with "
                              "unimask train configs/lafan1-inbetween.toml")
    model = UniMaskM(model_config_of(path, state), Skeleton.from_dict(state["skeleton"]))
    model.load_state_dict(state["model"])
    meta = {k: v for k, v in state.items() if k not in ("model", "history")}
    return InbetweenPredictor(model, meta | {"checkpoint": str(path)})
