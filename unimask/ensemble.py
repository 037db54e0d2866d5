"""Ensembles: the mean prediction of independently trained checkpoints of one architecture.

Members trained from different seeds make different errors, so their mean is more accurate than any one
of them (two seeds of the h36m-forecast recipes: 1-4 % at every S5 horizon, docs/results.md) at the cost
of one forward pass each. An ensemble checkpoint holds every member's weights and provenance;
``load_checkpoint`` builds it like any other checkpoint, so predictors, the testbed, ``unimask eval`` and
``unimask bench`` take it unchanged.

    unimask ensemble runs/h36m-forecast/best.pt runs/h36m-forecast-seed1/best.pt --out ensemble.pt
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from unimask.checkpoints import CHECKPOINT_FORMAT, CheckpointError, resolve_checkpoint, save_checkpoint
from unimask.model import UniMaskM

# Keys that must agree between members: they fix what the model reads and returns.
SHARED_KEYS = ("model_config", "skeleton", "frame", "fps", "t_obs", "t_pred", "window")
# Per-member provenance kept in the ensemble checkpoint (everything but the weights and the optimiser).
_NOT_PROVENANCE = ("model", "optimizer", "trained", "ema", "best_val")


class Ensemble(nn.Module):
    """The mean output of ``members`` (same config and skeleton); a drop-in for :class:`UniMaskM`."""

    def __init__(self, members: list[UniMaskM]) -> None:
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one member")
        self.members = nn.ModuleList(members)
        self.config = members[0].config
        self.skeleton = members[0].skeleton

    def forward(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        return torch.stack([member(x, visible) for member in self.members]).mean(0)

    def num_parameters(self, trainable_only: bool = True) -> int:
        return sum(member.num_parameters(trainable_only) for member in self.members)


def ensemble_payload(paths: list[str | Path], command: str) -> dict:
    """An ensemble checkpoint of the checkpoints at ``paths``, which must agree on ``SHARED_KEYS``.

    Raises:
        CheckpointError: fewer than two members, a member that is itself an ensemble, or a key that differs.
    """
    if len(paths) < 2:
        raise CheckpointError(f"an ensemble needs at least two checkpoints, got {len(paths)}")
    states = []
    for path in map(resolve_checkpoint, paths):
        state = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT or "model" not in state:
            raise CheckpointError(f"{path}: not a single-model unimask checkpoint (expected format {CHECKPOINT_FORMAT!r})")
        states.append((path, state))
    (first_path, first), *others = states
    for path, state in others:
        if key := next((k for k in SHARED_KEYS if state[k] != first[k]), None):
            raise CheckpointError(f"{path}: {key!r} differs from {first_path}'s; members must share it")
    return {
        "format": CHECKPOINT_FORMAT,
        **{key: first[key] for key in SHARED_KEYS},
        "members": [state["model"] for _, state in states],
        "member_info": [{"path": str(path), **{k: v for k, v in state.items() if k not in _NOT_PROVENANCE}}
                        for path, state in states],
        "train_command": command,
        "train_config_toml": first["train_config_toml"],
        "data": first["data"],
        "code_version": first["code_version"],
        "hardware": "; ".join(sorted({state["hardware"] for _, state in states})),
        "step": max(state["step"] for _, state in states),
    }


def build_ensemble(paths: list[str | Path], out: str | Path, command: str) -> Path:
    """Write the ensemble of ``paths`` to ``out`` (atomically); returns ``out``."""
    out = Path(out)
    save_checkpoint(out, ensemble_payload(paths, command))
    return out
