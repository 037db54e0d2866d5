"""The layers UNIMASK-M is built of: the pre-norm transformer (:class:`Block`, :class:`Transformer`) and the
siMLPe-style :class:`TemporalMLP` that refines the output along time."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .config import ModelConfig

__all__ = ["Block", "PerFrameLinear", "TemporalMLP", "Transformer"]


class PerFrameLinear(nn.Module):
    """A separate linear map over the features for every frame: (B, T, F) → (B, T, F).

    One shared map can only scale a single spatial pattern over the horizon; a forecast's best linear
    correction differs per horizon (how far the arm swing is extrapolated at 80 ms versus 1 s).
    """

    def __init__(self, frames: int, features: int) -> None:
        super().__init__()
        bound = math.sqrt(3.0 / features)
        self.weight = nn.Parameter(torch.empty(frames, features, features).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.zeros(frames, features))

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        return torch.einsum("tfg,btg->btf", self.weight, y) + self.bias


def _spatial_mixer(kind: str, frames: int, features: int) -> nn.Module:
    """The joint mixing of one Temporal-MLP block: none (identity, no parameters), shared or per frame."""
    mixers = {"none": nn.Identity, "shared": lambda: nn.Linear(features, features),
              "per_frame": lambda: PerFrameLinear(frames, features)}
    return mixers[kind]()


class TemporalMLP(nn.Module):
    """siMLPe-style refinement: residual blocks ``y ← y + LayerNorm(W_t y)`` mixing along time (and with
    ``spatial``, ``y ← y + LayerNorm(W_s(W_t y))``: along time, then across features, with one W_s for all
    frames ("shared") or one per frame ("per_frame")).

    The LayerNorm gains start at zero, so every block starts as the identity. With ``causal`` the time
    mixing is lower-triangular (frame t reads frames ≤ t).
    """

    def __init__(self, frames: int, features: int, depth: int, causal: bool, spatial: str = "none") -> None:
        super().__init__()
        self.mix = nn.ModuleList(nn.Linear(frames, frames) for _ in range(depth))
        self.spatial = nn.ModuleList(_spatial_mixer(spatial, frames, features) for _ in range(depth))
        self.norm = nn.ModuleList(nn.LayerNorm(features) for _ in range(depth))
        for norm in self.norm:
            nn.init.zeros_(norm.weight)
        self.register_buffer("time_mask", torch.ones(frames, frames).tril() if causal else None, persistent=False)

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        """(B, T, F) → (B, T, F)."""
        for mix, spatial, norm in zip(self.mix, self.spatial, self.norm):
            weight = mix.weight if self.time_mask is None else mix.weight * self.time_mask
            z = torch.einsum("st,btf->bsf", weight, y) + mix.bias.view(1, -1, 1)
            y = y + norm(spatial(z))
        return y


class Block(nn.Module):
    """Pre-norm ViT block: x + Attn(LN(x)), then x + MLP(LN(x)).

    Written out rather than nn.TransformerEncoderLayer: its packed q/k/v selection costs a full-size
    zero-fill and copy per projection in the backward pass on the CPU (about a third of a training step).
    """

    def __init__(self, dim: int, heads: int, mlp_ratio: float, dropout: float) -> None:
        super().__init__()
        hidden = round(dim * mlp_ratio)
        self.heads, self.dropout = heads, dropout
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(hidden, dim),
                                 nn.Dropout(dropout))
        self.proj_dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, may_attend: torch.Tensor | None = None) -> torch.Tensor:
        """(B, N, D) → (B, N, D); ``may_attend`` (N, N) bool, True = query may attend to key."""
        B, N, D = x.shape
        q, k, v = self.qkv(self.norm1(x)).view(B, N, 3, self.heads, D // self.heads).permute(2, 0, 3, 1, 4).unbind(0)
        attended = F.scaled_dot_product_attention(q, k, v, attn_mask=may_attend,
                                                  dropout_p=self.dropout if self.training else 0.0)
        x = x + self.proj_dropout(self.proj(attended.transpose(1, 2).reshape(B, N, D)))
        return x + self.mlp(self.norm2(x))


class Transformer(nn.Module):
    """A stack of :class:`Block` with a final LayerNorm."""

    def __init__(self, cfg: ModelConfig, depth: int) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(Block(cfg.dim, cfg.heads, cfg.mlp_ratio, cfg.dropout) for _ in range(depth))
        self.norm = nn.LayerNorm(cfg.dim)

    def forward(self, x: torch.Tensor, may_attend: torch.Tensor | None = None) -> torch.Tensor:
        for block in self.blocks:
            x = block(x, may_attend)
        return self.norm(x)
