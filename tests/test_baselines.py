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


def test_lsq_velocity_and_kalman_extrapolate_a_ramp_and_beat_two_frames_under_noise():
    import pytest

    from unimask.baselines import Kalman, LsqVelocity

    t = torch.arange(35, dtype=torch.float64) * 0.02  # 0.5 m/s at 25 Hz
    x = t[None, :, None, None].expand(4, 35, 5, 3).clone()
    visible = forecast_mask(4, 10, 25, 5)
    assert torch.allclose(LsqVelocity()(x, visible), x, atol=1e-9)
    assert torch.allclose(Kalman()(x, visible)[:, 10:], x[:, 10:], atol=0.02)
    noisy = x + 0.005 * torch.randn(x.shape, generator=torch.Generator().manual_seed(0), dtype=x.dtype)
    errors = {p.name: float((p(noisy, visible)[:, 10:] - x[:, 10:]).norm(dim=-1).mean())
              for p in (ConstantVelocity(), LsqVelocity(), Kalman())}
    assert errors["lsq-velocity"] < 0.5 * errors["constant-velocity"]
    assert errors["kalman"] < 0.5 * errors["constant-velocity"]
    with pytest.raises(ValueError, match="window must be an integer >= 2"):
        LsqVelocity(1)
    with pytest.raises(ValueError, match="takes parameters window"):
        make_baseline("lsq-velocity", windw=3)


def test_hidden_readings_are_skipped_not_believed():
    from unimask.baselines import Kalman, LsqVelocity

    t = torch.arange(35, dtype=torch.float64) * 0.02
    x = t[None, :, None, None].expand(1, 35, 2, 3).clone()
    visible = forecast_mask(1, 10, 25, 2)
    visible[0, 6:10, 0] = False  # joint 0 hidden for the last four observed frames
    x[0, 6:10, 0] = 1e6  # whatever a hidden entry holds must not matter
    for predictor in (LsqVelocity(), Kalman()):
        out = predictor(x, visible)
        assert torch.isfinite(out).all()
        # Joint 0 is extrapolated from its own readings through the hole: the ramp continues.
        assert torch.allclose(out[0, 9, 0], t[9].expand(3), atol=0.03)
