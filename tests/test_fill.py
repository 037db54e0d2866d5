import pytest
import torch

from unimask.fill import fill_missing, reference_motion


def _reference_fill(x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
    """Loop-based statement of the contract, for comparison."""
    out = torch.zeros_like(x)
    B, T, J, _ = x.shape
    for b in range(B):
        for j in range(J):
            seen = [t for t in range(T) if visible[b, t, j]]
            for t in range(T):
                if not seen:
                    continue
                before = [s for s in seen if s <= t]
                after = [s for s in seen if s >= t]
                if before and after:
                    lo, hi = before[-1], after[0]
                    w = 0.0 if hi == lo else (t - lo) / (hi - lo)
                    out[b, t, j] = x[b, lo, j] + w * (x[b, hi, j] - x[b, lo, j])
                else:
                    out[b, t, j] = x[b, (before or after)[-1 if before else 0], j]
    return out


def test_linear_ramp_is_interpolated_exactly():
    T = 20
    t = torch.arange(T, dtype=torch.float64).view(1, T, 1, 1)
    slope = torch.tensor([0.5, -2.0, 3.0], dtype=torch.float64)
    x = (1.0 + slope * t).expand(2, T, 4, 3).clone()
    visible = torch.zeros(2, T, 4, dtype=torch.bool)
    visible[:, [0, 3, 11, 19]] = True
    visible[1, :, 2] = False
    visible[1, [0, 19], 2] = True  # one long gap
    torch.testing.assert_close(fill_missing(x, visible), x, rtol=0, atol=1e-12)


def test_repeat_last_and_first_visible_and_never_visible():
    x = torch.randn(1, 10, 3, 2)
    visible = torch.zeros(1, 10, 3, dtype=torch.bool)
    visible[0, :4, 0] = True  # seen at the start only → last value held
    visible[0, 6:, 1] = True  # seen at the end only → first value held backwards
    out = fill_missing(x, visible)
    assert torch.equal(out[0, 4:, 0], x[0, 3, 0].expand(6, 2))
    assert torch.equal(out[0, :6, 1], x[0, 6, 1].expand(6, 2))
    assert torch.equal(out[0, :, 2], torch.zeros(10, 2))  # never visible → 0


def test_visible_entries_unchanged_and_matches_loop_reference():
    g = torch.Generator().manual_seed(3)
    x = torch.randn(3, 12, 5, 3, generator=g, dtype=torch.float64)
    visible = torch.rand(3, 12, 5, generator=g) < 0.4
    out = fill_missing(x, visible)
    assert torch.equal(out[visible], x[visible])
    torch.testing.assert_close(out, _reference_fill(x, visible), rtol=0, atol=1e-12)


def test_hidden_values_cannot_influence_output():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 15, 6, 3, generator=g)
    visible = torch.rand(2, 15, 6, generator=g) < 0.5
    visible[0, :, 0] = False  # one joint never visible
    corrupted = x.clone()
    noise = 1e6 * torch.randn(x.shape, generator=g)
    corrupted[~visible] = noise[~visible]
    corrupted[0, 3, 0] = float("nan")
    corrupted[1][~visible[1]] = float("inf")
    assert torch.equal(fill_missing(corrupted, visible), fill_missing(x, visible))


def test_reference_is_fill_and_shapes_are_checked():
    x = torch.randn(1, 5, 2, 3)
    visible = torch.ones(1, 5, 2, dtype=torch.bool)
    x_fill = fill_missing(x, visible)
    assert reference_motion(x_fill, visible) is x_fill
    with pytest.raises(ValueError, match="visible must be"):
        fill_missing(x, visible[:, :4])
    with pytest.raises(TypeError, match="bool"):
        fill_missing(x, visible.float())
    with pytest.raises(ValueError, match="x must be"):
        fill_missing(x[0], visible)
