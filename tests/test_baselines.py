import torch

from unimask.baselines import ConstantVelocity, Interpolation, ZeroVelocity, make_baseline
from unimask.masks import forecast_mask, inbetween_mask


def ramp(batch=2, frames=8, joints=3):
    t = torch.arange(frames, dtype=torch.float64)
    return t[None, :, None, None].expand(batch, frames, joints, 3).clone()


def test_zero_velocity_repeats_last_observed_pose():
    x = ramp()
    out = ZeroVelocity()(x, forecast_mask(2, 4, 4, 3))
    assert torch.equal(out[:, 4:], x[:, 3:4].expand(-1, 4, -1, -1))
    assert torch.equal(out[:, :4], x[:, :4])


def test_constant_velocity_extrapolates_a_ramp_exactly():
    x = ramp()
    out = ConstantVelocity()(x, forecast_mask(2, 4, 4, 3))
    assert torch.allclose(out, x)


def test_occlusion_holes_are_filled_before_extrapolating():
    x = ramp()
    visible = forecast_mask(2, 4, 4, 3)
    visible[:, 3, 0] = False  # the last observed frame of joint 0 is occluded
    out = ZeroVelocity()(x, visible)
    assert torch.equal(out[:, 4:, 0], x[:, 2:3, 0].expand(-1, 4, -1))  # last visible value repeated
    assert torch.equal(out[:, 4:, 1], x[:, 3:4, 1].expand(-1, 4, -1))


def test_interpolation_inbetweens_linearly():
    x = ramp(frames=10)
    out = Interpolation()(x, inbetween_mask(2, 4, 5, 3))
    assert torch.allclose(out, x)
    assert make_baseline("interpolation").uses_future and not make_baseline("zero-velocity").uses_future
