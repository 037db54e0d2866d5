"""UNIMASK-M: one masked autoencoder over body-part tokens (Mascaro, Ahn & Lee, AAAI 2024).

Pipeline of :meth:`UniMaskM.forward` (shapes: B windows, T frames, J predicted joints, C channels,
L body-part patches, D token width)::

    x (B,T,J,C), visible (B,T,J)  ── normalise ── X_fill = fill_missing(·)    X_ref = reference_motion(·)
      └─ DCT along T (optional) ── patchify: L × (B,T,J_l·C) ── embed: one Linear per patch → (B,T·L,D)
         + emb_mix = sinusoidal emb_pos(t) + emb_kin(l) + emb_mask · [token hidden]
      └─ forward_encoder ── forward_decoder (+ emb_mix again) ── aggregate → (B,T,J,C) delta
      └─ + linear_skip(X_fill) (optional, a low-rank linear map of the whole window)
      └─ Temporal-MLP (optional) ── + X_ref ── inverse DCT ── de-normalise ──► prediction (B,T,J,C)
         (with ``temporal_mlp_input = "motion"`` the Temporal-MLP refines delta + X_ref instead)

The paper's Eq. 1: ``Y = f(X_fill) + X_ref``. Tokens are ordered frame-major: token ``t·L + l`` is patch
``l`` of frame (or DCT coefficient) ``t``. A token is visible only if all its joints are visible in that
frame; hidden tokens stay in the encoder carrying filled values and get ``emb_mask`` added.
Masks follow :mod:`unimask.masks`: True = visible.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import torch
from torch import nn

from .config import ModelConfig
from .fill import fill_missing, reference_motion
from .layers import TemporalMLP, Transformer
from .skeleton import Skeleton

__all__ = ["UniMaskM", "LossResult", "Embedded", "TemporalMLP", "dct_matrix", "sinusoidal_embedding"]


def dct_matrix(n: int, *, dtype: torch.dtype = torch.float32, device: torch.device | str | None = None) -> torch.Tensor:
    """Orthonormal DCT-II matrix (n, n): ``coefficients = D @ signal``, ``signal = D.T @ coefficients``."""
    k = torch.arange(n, dtype=torch.float64).unsqueeze(1)
    t = torch.arange(n, dtype=torch.float64).unsqueeze(0)
    d = torch.cos(math.pi * (2 * t + 1) * k / (2 * n)) * math.sqrt(2.0 / n)
    d[0] /= math.sqrt(2.0)
    return d.to(dtype=dtype, device=device)


def sinusoidal_embedding(positions: int, dim: int) -> torch.Tensor:
    """(positions, dim) sine/cosine position embedding of the Transformer (sin in even, cos in odd columns)."""
    pos = torch.arange(positions, dtype=torch.float64).unsqueeze(1)
    freq = torch.exp(-math.log(10000.0) * torch.arange(0, dim, 2, dtype=torch.float64) / dim)
    emb = torch.zeros(positions, dim + dim % 2, dtype=torch.float64)
    emb[:, 0::2] = torch.sin(pos * freq)
    emb[:, 1::2] = torch.cos(pos * freq)
    return emb[:, :dim].float()


class Embedded(NamedTuple):
    """Output of :meth:`UniMaskM.embed`: ``tokens`` (B, T·L, D) with emb_mix added, and ``emb_mix`` itself."""

    tokens: torch.Tensor
    emb_mix: torch.Tensor


class LossResult(NamedTuple):
    """Output of :meth:`UniMaskM.forward_loss`: scalar ``loss`` (input units) and ``pred`` (B, T, J, C)."""

    loss: torch.Tensor
    pred: torch.Tensor


def _transformer(cfg: ModelConfig, depth: int) -> Transformer | None:
    """Pre-norm ViT blocks (self-attention + MLP) with a final LayerNorm; None for depth 0."""
    return Transformer(cfg, depth) if depth else None


def _mean_error(pred: torch.Tensor, target: torch.Tensor, where: torch.Tensor | None,
                weight: torch.Tensor | None = None) -> torch.Tensor:
    """Mean L2 error over the last axis, over all entries or those where ``where`` (B, T, J) is True;
    with ``weight`` (B, T, J), the weighted mean."""
    err = torch.linalg.vector_norm(pred - target, dim=-1)  # (B, T, J)
    if weight is None:
        if where is None:
            return err.mean()
        weight = torch.ones_like(err)
    if where is not None:
        weight = torch.where(where, weight, torch.zeros((), dtype=err.dtype, device=err.device))
    return (weight * err).sum() / weight.sum().clamp(min=1e-12)


def frames_to_visible(visible: torch.Tensor) -> torch.Tensor:
    """For each entry of ``visible`` (B, T, J), the number of frames to the nearest visible frame of the same
    joint (0 where visible; T for a joint never visible): how far a forecast or gap fill reaches."""
    B, T, J = visible.shape
    frame = torch.arange(T, device=visible.device).view(1, T, 1).expand(B, T, J)
    far = torch.full_like(frame, 2 * T)
    last = torch.where(visible, frame, -far).cummax(dim=1).values  # latest visible frame at or before t
    after = torch.where(visible, frame, far).flip(1).cummin(dim=1).values.flip(1)  # earliest at or after t
    return torch.minimum(frame - last, after - frame).clamp(max=T)


class UniMaskM(nn.Module):
    """UNIMASK-M over the predicted joints of ``skeleton``.

    Args:
        config: architecture; ``config.window`` and ``config.channels`` fix the input's T and C.
        skeleton: gives J = ``skeleton.num_predicted`` and the body-part partition.
    """

    def __init__(self, config: ModelConfig, skeleton: Skeleton) -> None:
        super().__init__()
        self.config, self.skeleton = config, skeleton
        J, C, T, D = skeleton.num_predicted, config.channels, config.window, config.dim
        if config.use_pose_decomposition:
            self.patches = skeleton.partition(config.partition)
        else:
            self.patches = (("pose", tuple(range(J))),)
        L = len(self.patches)
        self.patch_sizes = [len(joints) for _, joints in self.patches]
        order = torch.tensor([j for _, joints in self.patches for j in joints])
        self.register_buffer("patch_order", order, persistent=False)  # patch-ordered position → joint
        self.register_buffer("patch_inverse", order.argsort(), persistent=False)
        C_in = 2 * C if config.relative_input_gain else C  # absolute and relative channels
        self.patch_embed = nn.ModuleList(nn.Linear(n * C_in, D) for n in self.patch_sizes)

        self.register_buffer("emb_pos", sinusoidal_embedding(T, D).view(T, 1, D), persistent=False)
        self.emb_kin = nn.Parameter(torch.zeros(L, D)) if config.use_emb_kin else None
        self.emb_mask = nn.Parameter(torch.zeros(D))
        self.embed_dropout = nn.Dropout(config.dropout)
        self.encoder = _transformer(config, config.encoder_depth)
        self.decoder = _transformer(config, config.decoder_depth)
        frame_of_token = torch.arange(T * L) // L
        may_attend = frame_of_token.unsqueeze(0) <= frame_of_token.unsqueeze(1)  # (query, key): key not later
        self.register_buffer("attn_mask", may_attend if config.causal else None, persistent=False)

        if config.use_pose_aggregation:
            self.aggregation = nn.Sequential(nn.Linear(L * D, D), nn.GELU(), nn.Linear(D, D), nn.GELU())
            self.head = nn.Linear(D, J * C)
            self.patch_heads = None
        else:
            self.aggregation, self.head = None, None
            self.patch_heads = nn.ModuleList(nn.Linear(D, n * C) for n in self.patch_sizes)
        self.temporal_mlp = (TemporalMLP(T, J * C, config.temporal_mlp_depth, config.causal,
                                         config.temporal_mlp_spatial)
                             if config.use_temporal_mlp else None)
        self.linear_skip = (nn.Sequential(nn.Linear(T * J * C_in, config.linear_skip_rank, bias=False),
                                          nn.Linear(config.linear_skip_rank, T * J * C))
                            if config.linear_skip_rank else None)
        self.register_buffer("dct", dct_matrix(T) if config.use_dct else None, persistent=False)
        self.register_buffer("data_mean", torch.zeros(J, C))
        self.register_buffer("data_std", torch.ones(J, C))
        self._init_weights()

    def _init_weights(self) -> None:
        for module in self.modules():
            if isinstance(module, nn.Linear):
                nn.init.xavier_uniform_(module.weight)
                if module.bias is not None:
                    nn.init.zeros_(module.bias)
        for param in (self.emb_kin, self.emb_mask):
            if param is not None:
                nn.init.normal_(param, std=0.02)
        zero_at_start = [self.head] if self.head is not None else list(self.patch_heads)
        if self.linear_skip is not None:
            zero_at_start.append(self.linear_skip[1])
        for head in zero_at_start:
            nn.init.zeros_(head.weight)  # the untrained model predicts X_ref

    # --- sizes, normalisation ------------------------------------------------------------------------

    @property
    def num_patches(self) -> int:
        return len(self.patches)

    def num_parameters(self, trainable_only: bool = True) -> int:
        """Number of (trainable) parameters."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad or not trainable_only)

    def set_normalisation(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Statistics of the data in input units: (C,) or (J, C) each; std must be > 0."""
        shape = tuple(self.data_mean.shape)
        mean, std = torch.as_tensor(mean, dtype=torch.float32), torch.as_tensor(std, dtype=torch.float32)
        for name, value in (("mean", mean), ("std", std)):
            if value.shape not in (shape[1:], shape):
                raise ValueError(f"{name} must be (C,) = {shape[1:]} or (J, C) = {shape}, got {tuple(value.shape)}")
        if not bool((std > 0).all()) or not bool(torch.isfinite(mean).all()):
            raise ValueError("std must be > 0 and mean finite")
        self.data_mean.copy_(mean.expand(shape))
        self.data_std.copy_(std.expand(shape))

    # --- stages --------------------------------------------------------------------------------------

    def patchify(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(B, T, J, C) → L tensors (B, T, J_l·C), one per body-part patch."""
        grouped = x.index_select(2, self.patch_order)
        return tuple(part.flatten(2) for part in grouped.split(self.patch_sizes, dim=2))

    def unpatchify(self, parts: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """L tensors (B, T, J_l·C) → (B, T, J, C); inverse of :meth:`patchify`."""
        B, T = parts[0].shape[:2]
        C = self.config.channels
        grouped = torch.cat([p.reshape(B, T, n, C) for p, n in zip(parts, self.patch_sizes)], dim=2)
        return grouped.index_select(2, self.patch_inverse)

    def token_visibility(self, visible: torch.Tensor) -> torch.Tensor:
        """(B, T, J) bool → (B, T, L) bool: a patch is visible in a frame only if all its joints are."""
        grouped = visible.index_select(2, self.patch_order).split(self.patch_sizes, dim=2)
        return torch.stack([g.all(dim=2) for g in grouped], dim=2)

    def embed(self, parts: tuple[torch.Tensor, ...], token_visible: torch.Tensor) -> Embedded:
        """Patch embeddings plus the mixed embeddings emb_mix = emb_pos + emb_kin + emb_mask · hidden.

        With DCT on, token t is coefficient t, and the hidden indicator is transformed by the same DCT:
        emb_mask is added in the time domain and the sum carried into the coefficient domain.

        Args:
            parts: L tensors (B, T, J_l·C) from :meth:`patchify` (DCT coefficients when ``use_dct``).
            token_visible: (B, T, L) bool, per frame.

        Returns:
            Embedded(tokens (B, T·L, D), emb_mix (B, T·L, D)).
        """
        tokens = torch.stack([proj(p) for proj, p in zip(self.patch_embed, parts)], dim=2)  # (B, T, L, D)
        hidden = (~token_visible).to(tokens.dtype)  # (B, T, L)
        if self.dct is not None:
            hidden = torch.einsum("kt,btl->bkl", self.dct, hidden)
        emb_mix = self.emb_pos + hidden.unsqueeze(-1) * self.emb_mask  # (B, T, L, D)
        if self.emb_kin is not None:
            emb_mix = emb_mix + self.emb_kin
        return Embedded((tokens + emb_mix).flatten(1, 2), emb_mix.flatten(1, 2))

    def forward_encoder(self, tokens: torch.Tensor) -> torch.Tensor:
        """(B, T·L, D) → (B, T·L, D); identity without an encoder."""
        tokens = self.embed_dropout(tokens)
        return tokens if self.encoder is None else self.encoder(tokens, self.attn_mask)

    def forward_decoder(self, latent: torch.Tensor, emb_mix: torch.Tensor) -> torch.Tensor:
        """(B, T·L, D) latent, re-informed by the shared emb_mix → (B, T·L, D); identity without a decoder."""
        return latent if self.decoder is None else self.decoder(latent + emb_mix, self.attn_mask)

    def aggregate(self, decoded: torch.Tensor) -> torch.Tensor:
        """(B, T·L, D) → (B, T, J, C) delta. Pose Aggregation fuses a frame's L tokens into one pose;
        without it each patch token is projected back to its own joints."""
        B = decoded.shape[0]
        T, J, C = self.config.window, self.skeleton.num_predicted, self.config.channels
        per_frame = decoded.reshape(B, T, self.num_patches, -1)  # (B, T, L, D)
        if self.aggregation is not None:
            return self.head(self.aggregation(per_frame.flatten(2))).view(B, T, J, C)
        return self.unpatchify(tuple(head(per_frame[:, :, i]) for i, head in enumerate(self.patch_heads)))

    def forward(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        """Reconstruct every entry of a window from its visible entries.

        Args:
            x: (B, T, J, C) motion in input units; hidden entries are never read (they may be NaN).
            visible: (B, T, J) bool, True = observed.

        Returns:
            (B, T, J, C) prediction in input units.
        """
        self._check_inputs(x, visible)
        return self.network(fill_missing((x - self.data_mean) / self.data_std, visible), visible)

    def network(self, x_fill: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        """All of :meth:`forward` after X_fill: the filled, normalised window (B, T, J, C) and ``visible``
        → the prediction in input units. The part :mod:`unimask.export` writes to ONNX (whose operators
        have no cumulative maximum for the fill)."""
        x_ref = reference_motion(x_fill, visible)
        net_input = self._network_input(x_fill, visible)
        coefficients = self._to_coefficients(net_input)
        tokens, emb_mix = self.embed(self.patchify(coefficients), self.token_visibility(visible))
        delta = self.aggregate(self.forward_decoder(self.forward_encoder(tokens), emb_mix))  # (B, T, J, C)
        if self.linear_skip is not None:
            delta = delta + self.linear_skip(coefficients.flatten(1)).view_as(delta)
        y = self._to_frames(self._refine(delta, self._to_coefficients(x_ref)))
        return y * self.data_std + self.data_mean

    def forward_loss(
        self, x: torch.Tensor, visible: torch.Tensor, loss_on: Literal["hidden", "all"] = "hidden"
    ) -> LossResult:
        """Predict from the visible entries of ``x`` and score the prediction with :meth:`loss`.

        Args:
            x: (B, T, J, C) ground truth (complete).
            visible: (B, T, J) bool, True = given to the model.
            loss_on: "hidden" (entries to predict) or "all".
        """
        pred = self(x, visible)
        return LossResult(self.loss(pred, x, visible, loss_on), pred)

    @staticmethod
    def loss(
        pred: torch.Tensor, target: torch.Tensor, visible: torch.Tensor, loss_on: Literal["hidden", "all"] = "hidden",
        velocity_weight: float = 0.0, horizon_power: float = 0.0, joint_weight: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Mean per-joint L2 error (MPJPE-style, input units) on the hidden entries, or on all entries.

        A separate function so that a wrapped model (DDP, autocast) can be scored on its own output.

        Args:
            pred: (B, T, J, C) the model's output.
            target: (B, T, J, C) the truth.
            visible: (B, T, J) bool, True = given to the model.
            loss_on: "hidden" (0 when nothing is hidden) or "all".
            velocity_weight: weight of siMLPe's velocity term, the same error on frame-to-frame differences;
                visible entries count as given, so a forecast's first step is scored from the observation.
            horizon_power: weight each entry by d^-horizon_power, d the frames to the joint's nearest visible
                frame (``frames_to_visible``, at least 1): the near horizons, whose errors are small, count
                more than the far ones. 0 = a plain mean.
            joint_weight: (J,) weight of each joint's entries (multiplies the horizon weight); None = equal.

        Returns:
            Scalar loss.
        """
        if loss_on not in ("hidden", "all"):
            raise ValueError(f"loss_on must be 'hidden' or 'all', got {loss_on!r}")
        weight = None
        if horizon_power:
            reach = frames_to_visible(visible).clamp(min=1).to(pred.dtype)
            weight = reach.pow(-horizon_power)
        if joint_weight is not None:
            per_joint = joint_weight.to(pred.dtype).expand(visible.shape)
            weight = per_joint if weight is None else weight * per_joint
        loss = _mean_error(pred, target, None if loss_on == "all" else ~visible, weight)
        if velocity_weight:
            given = torch.where(visible.unsqueeze(-1), target, pred)
            hidden = None if loss_on == "all" else ~visible[:, 1:]
            step_weight = None if weight is None else weight[:, 1:]
            loss = loss + velocity_weight * _mean_error(given.diff(dim=1), target.diff(dim=1), hidden, step_weight)
        return loss

    def _network_input(self, x_fill: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        """X_fill, with ``relative_input_gain`` also each joint's motion relative to its last visible value.

        Normalised poses are large next to a frame's motion, so velocities are small differences of large
        inputs; the relative channels give them to the network at a usable scale.
        """
        gain = self.config.relative_input_gain
        if not gain:
            return x_fill
        T = x_fill.shape[1]
        frame = torch.arange(T, device=x_fill.device).view(1, T, 1)
        last = torch.where(visible, frame, 0).amax(dim=1)  # (B, J); 0 for a never-visible joint (filled 0)
        anchor = x_fill.gather(1, last[:, None, :, None].expand(-1, 1, -1, x_fill.shape[-1]))
        return torch.cat([x_fill, gain * (x_fill - anchor)], dim=-1)

    def _refine(self, delta: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """delta + reference, with the Temporal-MLP applied to the delta or to the sum (``temporal_mlp_input``)."""
        if self.temporal_mlp is None:
            return delta + reference
        if self.config.temporal_mlp_input == "delta":
            return self.temporal_mlp(delta.flatten(2)).view_as(delta) + reference
        motion = delta + reference
        return self.temporal_mlp(motion.flatten(2)).view_as(motion)

    # --- helpers -------------------------------------------------------------------------------------

    def _to_coefficients(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, J, C) frames → DCT coefficients along T (identity without DCT)."""
        return x if self.dct is None else torch.einsum("kt,btjc->bkjc", self.dct, x)

    def _to_frames(self, y: torch.Tensor) -> torch.Tensor:
        """(B, T, J, C) DCT coefficients → frames (identity without DCT)."""
        return y if self.dct is None else torch.einsum("kt,bkjc->btjc", self.dct, y)

    def _check_inputs(self, x: torch.Tensor, visible: torch.Tensor) -> None:
        expected = (self.config.window, self.skeleton.num_predicted, self.config.channels)
        if x.ndim != 4 or tuple(x.shape[1:]) != expected:
            raise ValueError(f"x must be (B, T, J, C) with (T, J, C) = {expected} (window, predicted joints of "
                             f"{self.skeleton.name!r}, channels), got {tuple(x.shape)}")
        if visible.shape != x.shape[:3] or visible.dtype != torch.bool:
            raise ValueError(f"visible must be a bool tensor {tuple(x.shape[:3])}, got {visible.dtype} "
                             f"{tuple(visible.shape)}")
