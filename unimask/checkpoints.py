"""The checkpoint file: its format tag, where the shipped ones are, how a name resolves, how one is written.

Shared by training (:mod:`unimask.train` writes them), ensembles (:mod:`unimask.ensemble` combines them)
and loading (:mod:`unimask.online` reads them), so none of those imports another for it.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

__all__ = ["CHECKPOINT_FORMAT", "CheckpointError", "SHIPPED_DIR", "resolve_checkpoint", "save_checkpoint",
           "shipped_checkpoints"]

SHIPPED_DIR = Path(__file__).resolve().parents[1] / "assets" / "checkpoints"
CHECKPOINT_FORMAT = "unimask-checkpoint/1"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used as asked; the message names the file and what differs."""


def shipped_checkpoints() -> list[str]:
    return sorted(p.stem for p in SHIPPED_DIR.glob("*.pt"))


def resolve_checkpoint(path_or_name: str | Path) -> Path:
    """A file path, or the name of a shipped checkpoint (e.g. "h36m-forecast")."""
    path = Path(path_or_name).expanduser()
    if path.is_file():
        return path
    shipped = SHIPPED_DIR / f"{path_or_name}.pt"
    if shipped.is_file():
        return shipped
    raise FileNotFoundError(f"{path}: no such checkpoint; shipped ones: {', '.join(shipped_checkpoints()) or 'none'}")


def save_checkpoint(path: Path, payload: dict) -> None:
    """torch.save through a temporary file and a rename (atomic)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
