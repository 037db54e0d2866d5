"""Ensembles: the mean prediction of independently trained checkpoints of one architecture.

Members trained from different seeds make different errors, so their mean is more accurate than any one
of them (two seeds of the h36m-forecast recipes: 1-4 % at every S5 horizon, docs/results.md) at the cost
of one forward pass each. An ensemble checkpoint holds every member's weights and provenance;
``load_checkpoint`` builds it like any other checkpoint, so predictors, the testbed, ``unimask eval`` and
``unimask bench`` take it unchanged. Writing one (``build_ensemble``) lives with the rest of the checkpoint
format in :mod:`unimask.checkpoints`.

    unimask ensemble runs/h36m-forecast/best.pt runs/h36m-forecast-seed1/best.pt --out ensemble.pt
"""

from __future__ import annotations

import torch
from torch import nn

from unimask.model import UniMaskM

__all__ = ["Ensemble"]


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
