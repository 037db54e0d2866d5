"""Visibility masks for every task UNIMASK-M solves, and the training curriculum.

Mask convention — the one used everywhere in this project:
    a mask is a bool tensor ``visible`` of shape (B, T, J); True = visible (observed, given to the model),
    False = hidden (missing, to be predicted). J indexes the predicted joints (``Skeleton.predicted``).

A *token* is one body-part patch in one frame; a partition is ``Skeleton.partition(kind)``, i.e.
``((patch_name, joint_positions), ...)`` covering every predicted joint once.

Randomness comes only from the ``generator`` argument: a ``torch.Generator``, an ``int`` seed, or None for
torch's global generator. Random numbers are drawn on the generator's device and then moved to ``device``,
so a seed gives the same mask on every device.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch

__all__ = [
    "TASKS",
    "Partition",
    "TrainingMask",
    "TrainingMaskConfig",
    "forecast_mask",
    "inbetween_mask",
    "completion_mask",
    "joint_dropout",
    "limb_bursts",
    "curriculum_probability",
    "sample_training_mask",
    "tokens_to_joints",
]

TASKS = ("forecast", "inbetween", "completion", "occluded_forecast")
Partition = Sequence[tuple[str, Sequence[int]]]
GeneratorLike = torch.Generator | int | None


# --- helpers -----------------------------------------------------------------------------------------


def _as_generator(generator: GeneratorLike) -> torch.Generator | None:
    if isinstance(generator, int) and not isinstance(generator, bool):
        return torch.Generator().manual_seed(generator)
    if generator is None or isinstance(generator, torch.Generator):
        return generator
    raise TypeError(f"generator must be a torch.Generator, an int seed or None, got {type(generator).__name__}")


def _rand(shape: tuple[int, ...], generator: torch.Generator | None, device: torch.device | str | None) -> torch.Tensor:
    """Uniform [0, 1) numbers drawn on the generator's device, returned on ``device``."""
    source = generator.device if generator is not None else device
    return torch.rand(shape, generator=generator, device=source).to(device)


def _num_joints(partition: Partition) -> int:
    positions = sorted(j for _, joints in partition for j in joints)
    if positions != list(range(len(positions))):
        raise ValueError("partition must cover joints 0..J-1 exactly once (use Skeleton.partition)")
    return len(positions)


def _check_visible(visible: torch.Tensor) -> None:
    if visible.ndim != 3 or visible.dtype != torch.bool:
        raise ValueError(f"visible must be a bool tensor (B, T, J), got {visible.dtype} {tuple(visible.shape)}")


def tokens_to_joints(token_mask: torch.Tensor, partition: Partition) -> torch.Tensor:
    """Expand a per-token mask to joints.

    Args:
        token_mask: (B, T, L) bool, one entry per patch of ``partition`` (in its order).
        partition: L patches over J joints.

    Returns:
        (B, T, J) bool: each joint takes its patch's value.
    """
    num_joints = _num_joints(partition)
    patch_of_joint = torch.empty(num_joints, dtype=torch.long)
    for patch, (_, joints) in enumerate(partition):
        patch_of_joint[list(joints)] = patch
    return token_mask[..., patch_of_joint.to(token_mask.device)]


def _frames(batch: int, frames_visible: torch.Tensor, num_joints: int) -> torch.Tensor:
    """(B or 1, T) per-frame visibility → (B, T, J)."""
    return frames_visible.expand(batch, -1).unsqueeze(-1).expand(-1, -1, num_joints).clone()


# --- task masks --------------------------------------------------------------------------------------


def forecast_mask(
    batch: int, t_obs: int, t_pred: int, num_joints: int, *, device: torch.device | str | None = None
) -> torch.Tensor:
    """Forecasting: the first ``t_obs`` frames visible, the next ``t_pred`` hidden.

    The Human3.6M protocol at 25 Hz observes 10 frames (400 ms) and predicts 25 (1 s).

    Returns:
        (B, t_obs + t_pred, J) bool, True = visible.
    """
    if t_obs < 0 or t_pred < 0 or num_joints <= 0 or batch <= 0:
        raise ValueError(f"need batch, num_joints > 0 and t_obs, t_pred >= 0; got {batch}, {num_joints}, {t_obs}, {t_pred}")
    frames = torch.arange(t_obs + t_pred, device=device) < t_obs
    return _frames(batch, frames.unsqueeze(0), num_joints)


def _inbetween_frames(t_past: int, transition: torch.Tensor, window: int) -> torch.Tensor:
    """(B,) transition lengths → (B, window) per-frame visibility."""
    frame = torch.arange(window, device=transition.device).unsqueeze(0)  # (1, T)
    return (frame < t_past) | (frame == t_past + transition.unsqueeze(1))


def inbetween_mask(
    batch: int,
    t_past: int,
    transition: int,
    num_joints: int,
    *,
    window: int | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Inbetweening: ``t_past`` past frames and one keyframe at ``t_past + transition`` visible.

    The ``transition`` frames in between are hidden, and so is every frame after the keyframe when
    ``window`` is longer than ``t_past + transition + 1`` (the default length).

    Returns:
        (B, window, J) bool, True = visible.
    """
    length = t_past + transition + 1
    window = length if window is None else window
    if t_past < 0 or transition < 0 or window < length:
        raise ValueError(f"inbetween needs t_past, transition >= 0 and window >= {length}; "
                         f"got t_past={t_past}, transition={transition}, window={window}")
    transitions = torch.full((batch,), transition, dtype=torch.long, device=device)
    return _frames(batch, _inbetween_frames(t_past, transitions, window), num_joints)


def _reveal_exact(
    hidden_tokens: torch.Tensor, fraction: torch.Tensor, generator: torch.Generator | None
) -> torch.Tensor:
    """Pick exactly round(fraction · n) of each window's n candidate tokens, uniformly at random.

    Args:
        hidden_tokens: (B, T, L) bool, the candidates.
        fraction: (B,) in [0, 1].

    Returns:
        (B, T, L) bool, True = picked.
    """
    B = hidden_tokens.shape[0]
    flat = hidden_tokens.reshape(B, -1)
    scores = _rand(tuple(flat.shape), generator, flat.device).masked_fill(~flat, 2.0)  # non-candidates last
    rank = scores.argsort(dim=1).argsort(dim=1)
    count = torch.round(fraction * flat.sum(dim=1)).unsqueeze(1)
    return ((rank < count) & flat).reshape(hidden_tokens.shape)


def completion_mask(
    batch: int,
    t_obs: int,
    t_pred: int,
    partition: Partition,
    visible_fraction: float = 0.1,
    *,
    generator: GeneratorLike = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Completion: a forecast mask with a random fraction of the future *tokens* revealed.

    Exactly ``round(visible_fraction · t_pred · L)`` future (patch, frame) tokens are made visible in each
    window; the paper's Table 4 masks 90% of the future, i.e. ``visible_fraction = 0.1``.

    Returns:
        (B, t_obs + t_pred, J) bool, True = visible.
    """
    if not 0.0 <= visible_fraction <= 1.0:
        raise ValueError(f"visible_fraction must be in [0, 1], got {visible_fraction}")
    num_joints = _num_joints(partition)
    visible = forecast_mask(batch, t_obs, t_pred, num_joints, device=device)
    future = torch.arange(t_obs + t_pred, device=device) >= t_obs
    candidates = future.view(1, -1, 1).expand(batch, -1, len(partition))
    fraction = torch.full((batch,), visible_fraction, device=device)
    reveal = _reveal_exact(candidates, fraction, _as_generator(generator))
    return visible | tokens_to_joints(reveal, partition)


# --- occlusion ---------------------------------------------------------------------------------------


def joint_dropout(visible: torch.Tensor, p: float, generator: GeneratorLike = None) -> torch.Tensor:
    """Hide each visible entry independently with probability ``p`` (hidden entries stay hidden).

    Args:
        visible: (B, T, J) bool.
        p: dropout probability in [0, 1].

    Returns:
        (B, T, J) bool, a new tensor.
    """
    _check_visible(visible)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"joint dropout probability must be in [0, 1], got {p}")
    drop = _rand(tuple(visible.shape), _as_generator(generator), visible.device) < p
    return visible & ~drop


def limb_bursts(
    visible: torch.Tensor,
    p: float,
    mean_burst_frames: float,
    limb_groups: Sequence[Sequence[int]],
    generator: GeneratorLike = None,
) -> torch.Tensor:
    """Hide whole limbs in bursts: one two-state Markov chain per (window, limb group) along time.

    A hidden limb becomes visible again with probability ``1 / mean_burst_frames`` per frame (geometric
    bursts of that mean length); a visible one is hidden with the rate that makes the stationary hidden
    probability ``p``. The first frame is drawn from the stationary distribution, so every frame is
    hidden with probability ``p``. Joints in no group are left alone; entries already hidden stay hidden.

    Args:
        visible: (B, T, J) bool.
        p: stationary probability that a limb is hidden, in [0, 1).
        mean_burst_frames: mean length of a hidden burst [frames], >= 1.
        limb_groups: joint positions of each limb, e.g. the patches of ``Skeleton.partition("S3")``.

    Returns:
        (B, T, J) bool, a new tensor.
    """
    _check_visible(visible)
    if mean_burst_frames < 1.0:
        raise ValueError(f"mean_burst_frames must be >= 1, got {mean_burst_frames}")
    limit = mean_burst_frames / (mean_burst_frames + 1.0)
    if not 0.0 <= p <= limit:
        raise ValueError(f"burst probability must be in [0, {limit:.3f}] for mean_burst_frames="
                         f"{mean_burst_frames}, got {p}")
    B, T, J = visible.shape
    exit_prob = 1.0 / mean_burst_frames
    enter_prob = p * exit_prob / (1.0 - p) if p < 1.0 else 1.0
    u = _rand((B, T, len(limb_groups)), _as_generator(generator), visible.device)
    states = [u[:, 0] < p]  # (B, G) hidden at frame 0
    for t in range(1, T):
        states.append(torch.where(states[-1], u[:, t] >= exit_prob, u[:, t] < enter_prob))
    hidden_limb = torch.stack(states, dim=1)  # (B, T, G)
    member = torch.zeros(len(limb_groups), J, dtype=torch.bool, device=visible.device)
    for g, joints in enumerate(limb_groups):
        member[g, list(joints)] = True
    hidden = (hidden_limb.unsqueeze(-1) & member).any(dim=2)  # (B, T, J)
    return visible & ~hidden


# --- training ----------------------------------------------------------------------------------------


HINT_PROBABILITY = 0.5  # per target token, in the curriculum's easier windows


def curriculum_probability(step: int, total_steps: int, start: float = 0.85, end: float = 1.0) -> float:
    """Masking probability of the training curriculum at ``step``: linear from ``start`` to ``end``.

    It is the probability that a window gets its task's full mask (every future token hidden when
    forecasting, every transition token when inbetweening); with probability ``1 - p`` the window is an
    easier, partially revealed one, each target token given as a hint with probability
    :data:`HINT_PROBABILITY`. Training thus starts with 15% easier windows and ends on the pure task (see
    :func:`sample_training_mask`). Steps beyond ``total_steps`` keep ``end``.

    Per window rather than per token: revealing 15% of the *tokens* would leave almost no window with its
    whole future hidden (0.85^125 for 25 frames × 5 patches), and a model trained so only interpolates.
    """
    if total_steps <= 0:
        return end
    progress = min(max(step / total_steps, 0.0), 1.0)
    return start + (end - start) * progress


@dataclass(frozen=True)
class TrainingMaskConfig:
    """Tunables of :func:`sample_training_mask` (nestable in a training config).

    Attributes:
        t_obs: observed frames of forecasting, completion and occluded forecasting [frames].
        t_past: past frames of inbetweening [frames].
        transition_min, transition_max: inbetween transition lengths, sampled uniformly and clipped to
            fit the window [frames].
        forecast_weight, inbetween_weight, completion_weight, occluded_forecast_weight: relative
            probabilities of the four tasks (per window).
        completion_visible_fraction: fraction of future tokens revealed for completion.
        joint_dropout_p: per-entry dropout of observed joints in occluded forecasting.
        burst_p, burst_frames: stationary hidden probability and mean burst length [frames] of the
            per-limb occlusion in occluded forecasting.
        curriculum_start, curriculum_end: masking probability at the first and the last step.
    """

    t_obs: int = 10
    t_past: int = 10
    transition_min: int = 5
    transition_max: int = 70
    forecast_weight: float = 1.0
    inbetween_weight: float = 1.0
    completion_weight: float = 1.0
    occluded_forecast_weight: float = 1.0
    completion_visible_fraction: float = 0.1
    joint_dropout_p: float = 0.2
    burst_p: float = 0.1
    burst_frames: float = 5.0
    curriculum_start: float = 0.85
    curriculum_end: float = 1.0

    def __post_init__(self) -> None:
        weights = self.task_weights
        if min(weights) < 0 or sum(weights) <= 0:
            raise ValueError(f"task weights must be >= 0 with a positive sum, got {dict(zip(TASKS, weights))}")
        if not 1 <= self.transition_min <= self.transition_max:
            raise ValueError(f"need 1 <= transition_min <= transition_max, got {self.transition_min}, "
                             f"{self.transition_max}")
        for name in ("completion_visible_fraction", "joint_dropout_p", "curriculum_start", "curriculum_end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")

    @property
    def task_weights(self) -> tuple[float, float, float, float]:
        """Weights in the order of :data:`TASKS`."""
        return (self.forecast_weight, self.inbetween_weight, self.completion_weight,
                self.occluded_forecast_weight)


class TrainingMask(NamedTuple):
    """A batch of training masks: ``visible`` (B, T, J) bool and ``task`` (B,) index into :data:`TASKS`."""

    visible: torch.Tensor
    task: torch.Tensor


def sample_training_mask(
    batch: int,
    window: int,
    partition: Partition,
    step: int,
    total_steps: int,
    config: TrainingMaskConfig | None = None,
    *,
    limb_groups: Sequence[Sequence[int]] | None = None,
    generator: GeneratorLike = None,
    device: torch.device | str | None = None,
) -> TrainingMask:
    """The unified training mask: one task per window, drawn with ``config``'s task weights.

    - forecast: the first ``t_obs`` frames visible;
    - inbetween: ``t_past`` frames plus a keyframe after a transition drawn from
      [transition_min, transition_max] clipped to ``window - t_past - 1``;
    - completion: forecast with ``completion_visible_fraction`` of the future tokens revealed;
    - occluded_forecast: forecast, then joint dropout and per-limb bursts on the observed frames.

    Curriculum (forecast, inbetween, occluded_forecast): a window keeps its task's full mask with
    probability ``curriculum_probability(step, total_steps, curriculum_start, curriculum_end)``; otherwise
    each token the task hides is revealed with probability :data:`HINT_PROBABILITY`. Completion keeps its
    own fraction.

    Args:
        batch: windows B.
        window: frames T per window.
        partition: patches over the J predicted joints (tokens are patch × frame).
        step, total_steps: training progress for the curriculum.
        config: the tunables; default ``TrainingMaskConfig()``.
        limb_groups: joint groups for the bursts; default: the patches of ``partition``.

    Returns:
        TrainingMask(visible (B, T, J) bool, task (B,) long).
    """
    cfg = TrainingMaskConfig() if config is None else config
    if window <= cfg.t_obs:
        raise ValueError(f"window ({window}) must exceed t_obs ({cfg.t_obs})")
    if cfg.inbetween_weight > 0 and window < cfg.t_past + 2:
        raise ValueError(f"inbetweening needs window >= t_past + 2 = {cfg.t_past + 2}, got {window}")
    gen = _as_generator(generator)
    num_patches = len(partition)
    groups = [joints for _, joints in partition] if limb_groups is None else limb_groups
    frame = torch.arange(window, device=device)

    weights = torch.tensor(cfg.task_weights, dtype=torch.float, device=gen.device if gen is not None else device)
    task = torch.multinomial(weights, batch, replacement=True, generator=gen).to(device)  # (B,)

    # Per-frame visibility of each task's base pattern, (B, T).
    forecast_frames = (frame < cfg.t_obs).unsqueeze(0).expand(batch, -1)
    longest = max(window - cfg.t_past - 1, 1)
    lo, hi = min(cfg.transition_min, longest), min(cfg.transition_max, longest)
    transition = (lo + _rand((batch,), gen, device) * (hi - lo + 1)).floor().long().clamp(max=hi)
    inbetween_frames = _inbetween_frames(cfg.t_past, transition, window)
    is_inbetween = (task == TASKS.index("inbetween")).unsqueeze(1)
    base_frames = torch.where(is_inbetween, inbetween_frames, forecast_frames)
    base_tokens = base_frames.unsqueeze(-1).expand(-1, -1, num_patches)  # (B, T, L)

    # Curriculum: reveal each task-hidden token with probability 1 - p; completion: an exact fraction.
    p_mask = curriculum_probability(step, total_steps, cfg.curriculum_start, cfg.curriculum_end)
    easier = _rand((batch, 1, 1), gen, device) >= p_mask  # windows that get hints this step
    hints = easier & (_rand((batch, window, num_patches), gen, device) < HINT_PROBABILITY) & ~base_tokens
    fraction = torch.full((batch,), cfg.completion_visible_fraction, device=device)
    completion = _reveal_exact(~base_tokens, fraction, gen)
    is_completion = (task == TASKS.index("completion")).view(batch, 1, 1)
    tokens = base_tokens | torch.where(is_completion, completion, hints)
    visible = tokens_to_joints(tokens, partition)  # (B, T, J)

    occluded = joint_dropout(visible, cfg.joint_dropout_p, gen)
    occluded = limb_bursts(occluded, cfg.burst_p, cfg.burst_frames, groups, gen)
    is_occluded = (task == TASKS.index("occluded_forecast")).view(batch, 1, 1)
    return TrainingMask(torch.where(is_occluded, occluded, visible), task)
