import math

import pytest
import torch

from unimask.masks import (
    HINT_PROBABILITY,
    TASKS,
    TrainingMaskConfig,
    completion_mask,
    curriculum_probability,
    forecast_mask,
    inbetween_mask,
    joint_dropout,
    limb_bursts,
    sample_training_mask,
    tokens_to_joints,
)
from unimask.skeleton import h36m_skeleton

SKELETON = h36m_skeleton(22)
PARTITION = SKELETON.partition("S3")
J = SKELETON.num_predicted


def _patches_whole(visible: torch.Tensor, partition) -> bool:
    """Every patch is entirely visible or entirely hidden in every frame."""
    return all(
        bool((visible[..., list(joints)].all(-1) | ~visible[..., list(joints)].any(-1)).all())
        for _, joints in partition
    )


def test_forecast_mask():
    visible = forecast_mask(3, 10, 25, J)
    assert visible.shape == (3, 35, J) and visible.dtype == torch.bool
    assert visible[:, :10].all() and not visible[:, 10:].any()


def test_inbetween_mask_default_and_longer_window():
    visible = inbetween_mask(2, 10, 5, J)
    assert visible.shape == (2, 16, J)
    assert visible[:, :10].all() and not visible[:, 10:15].any() and visible[:, 15].all()
    longer = inbetween_mask(2, 10, 5, J, window=20)
    assert torch.equal(longer[:, :16], visible) and not longer[:, 16:].any()
    with pytest.raises(ValueError, match="window"):
        inbetween_mask(1, 10, 30, J, window=35)


def test_completion_mask_fraction_and_whole_patches():
    batch, t_obs, t_pred = 64, 10, 25
    visible = completion_mask(batch, t_obs, t_pred, PARTITION, 0.1, generator=0)
    assert visible.shape == (batch, t_obs + t_pred, J)
    assert visible[:, :t_obs].all()
    assert _patches_whole(visible, PARTITION)
    future_tokens = torch.stack([visible[:, t_obs:, list(j)].all(-1) for _, j in PARTITION], -1)  # (B, T, L)
    per_window = future_tokens.flatten(1).float().mean(1)
    expected = round(0.1 * t_pred * len(PARTITION)) / (t_pred * len(PARTITION))
    assert torch.allclose(per_window, torch.full_like(per_window, expected))
    # Revealed tokens are spread over patches and frames, not always the same ones.
    assert future_tokens.float().mean(0).max() < 0.5
    assert torch.equal(visible, completion_mask(batch, t_obs, t_pred, PARTITION, 0.1, generator=0))


def test_joint_dropout_rate():
    visible = forecast_mask(256, 10, 5, J)
    dropped = joint_dropout(visible, 0.2, generator=torch.Generator().manual_seed(1))
    assert not dropped[:, 10:].any()  # hidden stays hidden
    rate = 1.0 - dropped[:, :10].float().mean().item()
    assert abs(rate - 0.2) < 0.01
    assert torch.equal(joint_dropout(visible, 0.0, 5), visible)
    with pytest.raises(ValueError):
        joint_dropout(visible, 1.5)


def _burst_lengths(hidden: torch.Tensor) -> torch.Tensor:
    """Lengths of runs of True along dim 1 of a (B, T) tensor, runs touching either end excluded."""
    lengths = []
    for row in hidden.tolist():
        run, started_inside = 0, False
        for t, h in enumerate(row):
            if h:
                if run == 0:
                    started_inside = t > 0
                run += 1
            else:
                if run and started_inside:
                    lengths.append(run)
                run = 0
    return torch.tensor(lengths, dtype=torch.float)


def test_limb_bursts_rate_whole_limbs_and_burst_length():
    groups = [joints for _, joints in PARTITION]
    visible = torch.ones(64, 1000, J, dtype=torch.bool)
    out = limb_bursts(visible, 0.2, 8.0, groups, generator=torch.Generator().manual_seed(2))
    assert abs((1.0 - out.float().mean().item()) - 0.2) < 0.02
    assert abs((1.0 - out[:, 0].float().mean().item()) - 0.2) < 0.05  # stationary from the first frame
    assert _patches_whole(out, PARTITION)
    hidden_arm = ~out[:, :, groups[1][0]]
    assert abs(_burst_lengths(hidden_arm).mean().item() - 8.0) < 0.6
    # Already-hidden entries stay hidden; out-of-range probabilities are refused.
    partial = forecast_mask(2, 10, 5, J)
    assert not limb_bursts(partial, 0.3, 4.0, groups, generator=0)[:, 10:].any()
    with pytest.raises(ValueError, match="burst probability"):
        limb_bursts(visible, 0.9, 2.0, groups)


def test_curriculum_schedule():
    assert curriculum_probability(0, 100) == pytest.approx(0.85)
    assert curriculum_probability(100, 100) == pytest.approx(1.0)
    assert curriculum_probability(500, 100) == pytest.approx(1.0)
    values = [curriculum_probability(s, 100) for s in range(0, 101, 5)]
    assert all(a <= b for a, b in zip(values, values[1:]))
    assert curriculum_probability(50, 100) == pytest.approx(0.925)
    assert curriculum_probability(3, 0, start=0.5, end=0.7) == pytest.approx(0.7)


def test_training_mask_end_of_curriculum_has_pure_task_patterns():
    cfg = TrainingMaskConfig()
    batch, window = 400, 35
    out = sample_training_mask(batch, window, PARTITION, step=10, total_steps=10, config=cfg, generator=4)
    visible, task = out
    assert visible.shape == (batch, window, J) and task.shape == (batch,)
    assert set(task.tolist()) == set(range(len(TASKS)))
    forecast = visible[task == TASKS.index("forecast")]
    assert torch.equal(forecast, forecast_mask(len(forecast), cfg.t_obs, window - cfg.t_obs, J))
    inbetween = visible[task == TASKS.index("inbetween")]
    assert inbetween[:, : cfg.t_past].all()
    frames_seen = inbetween.all(-1)  # (N, T) whole-frame visibility
    assert torch.equal(frames_seen, inbetween.any(-1))
    keyframe = frames_seen[:, cfg.t_past:].float().argmax(1) + cfg.t_past
    transition = keyframe - cfg.t_past
    assert (frames_seen[:, cfg.t_past:].sum(1) == 1).all()
    assert transition.min() >= cfg.transition_min and transition.max() <= window - cfg.t_past - 1
    completion = visible[task == TASKS.index("completion")]
    assert completion[:, : cfg.t_obs].all() and _patches_whole(completion, PARTITION)
    revealed = completion[:, cfg.t_obs:].float().mean().item()
    assert abs(revealed - cfg.completion_visible_fraction) < 0.02
    occluded = visible[task == TASKS.index("occluded_forecast")]
    assert not occluded[:, cfg.t_obs:].any()
    assert 0.15 < 1.0 - occluded[:, : cfg.t_obs].float().mean().item() < 0.45


def test_training_mask_curriculum_reveals_future_early_and_is_seeded():
    cfg = TrainingMaskConfig(inbetween_weight=0, completion_weight=0, occluded_forecast_weight=0)
    visible, task = sample_training_mask(512, 35, PARTITION, step=0, total_steps=100, config=cfg, generator=7)
    assert (task == 0).all()
    assert visible[:, : cfg.t_obs].all() and _patches_whole(visible, PARTITION)
    future = visible[:, cfg.t_obs:]
    hinted = future.flatten(1).any(1)
    # the curriculum works per window: 15% of windows get hints (about half their targets), the rest none
    assert abs(hinted.float().mean().item() - 0.15) < 0.05
    assert abs(future[hinted].float().mean().item() - HINT_PROBABILITY) < 0.05
    late = sample_training_mask(512, 35, PARTITION, step=100, total_steps=100, config=cfg, generator=7)
    assert not late.visible[:, cfg.t_obs:].any()
    again = sample_training_mask(512, 35, PARTITION, step=0, total_steps=100, config=cfg, generator=7)
    assert torch.equal(visible, again.visible)


def test_tokens_to_joints_and_config_errors():
    tokens = torch.zeros(1, 2, len(PARTITION), dtype=torch.bool)
    tokens[0, 1, 2] = True
    joints = tokens_to_joints(tokens, PARTITION)
    assert joints[0, 1, list(PARTITION[2][1])].all() and joints.sum() == len(PARTITION[2][1])
    with pytest.raises(ValueError, match="task weights"):
        TrainingMaskConfig(forecast_weight=0, inbetween_weight=0, completion_weight=0, occluded_forecast_weight=0)
    with pytest.raises(ValueError, match="window"):
        sample_training_mask(2, 10, PARTITION, 0, 1)


def test_reading_errors_corrupt_a_copy_reproducibly():
    from unimask.readings import ReadingErrors, corrupt_readings

    clean = torch.zeros(256, 35, 22, 3)
    errors = ReadingErrors(noise_m=0.02, noise_correlation_frames=2.5, outlier_p=0.05, outlier_m=0.15)
    first = corrupt_readings(clean, errors, torch.Generator().manual_seed(3))
    again = corrupt_readings(clean, errors, torch.Generator().manual_seed(3))
    assert torch.equal(first, again) and torch.equal(clean, torch.zeros_like(clean))  # the target stays clean
    distance = first.norm(dim=-1)
    assert abs((distance > 0.12).float().mean().item() - 0.05) < 0.01  # the outliers (noise stays below)
    inliers = first[distance <= 0.12]
    assert 0.008 < inliers.std().item() < 0.014  # σ uniform in [0, 20 mm]: RMS 20 / sqrt(3) = 11.5 mm
    noise = corrupt_readings(clean, ReadingErrors(noise_m=0.02, noise_correlation_frames=2.5),
                             torch.Generator().manual_seed(4))[..., 0]
    lag1 = (noise[:, 1:] * noise[:, :-1]).mean() / noise.pow(2).mean()
    assert abs(lag1.item() - math.exp(-1 / 2.5)) < 0.03  # correlated over frames as asked
    assert corrupt_readings(clean, ReadingErrors()) is clean  # off by default
    with pytest.raises(ValueError, match="outlier_p"):
        ReadingErrors(outlier_p=2.0)
