import numpy as np
import pytest
import torch

from unimask import rotations as R


def random_expmaps(n=500, seed=0):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = rng.uniform(0, np.pi, size=(n, 1))
    angle[:20] = rng.uniform(0, 1e-9, size=(20, 1))  # near 0
    angle[20:40] = np.pi - rng.uniform(0, 1e-7, size=(20, 1))  # near π
    return axis * angle


def test_matrices_are_rotations():
    m = R.expmap_to_matrix(random_expmaps())
    assert np.allclose(m @ np.swapaxes(m, -1, -2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(m), 1.0)


@pytest.mark.parametrize("via", ["expmap", "quat", "sixd"])
def test_round_trips_near_zero_and_pi(via):
    m = R.expmap_to_matrix(random_expmaps())
    back = {
        "expmap": lambda: R.expmap_to_matrix(R.matrix_to_expmap(m)),
        "quat": lambda: R.quat_to_matrix(R.matrix_to_quat(m)),
        "sixd": lambda: R.sixd_to_matrix(R.matrix_to_sixd(m)),
    }[via]()
    assert np.abs(back - m).max() < 1e-9


def test_expmap_quat_agree():
    r = random_expmaps()
    assert np.allclose(R.quat_to_matrix(R.expmap_to_quat(r)), R.expmap_to_matrix(r), atol=1e-12)
    r_small = random_expmaps()[:20]
    assert np.allclose(R.quat_to_expmap(R.expmap_to_quat(r_small)), r_small, atol=1e-12)


def test_known_rotation():
    m = R.expmap_to_matrix(np.array([0.0, 0.0, np.pi / 2]))
    assert np.allclose(m @ [1, 0, 0], [0, 1, 0])


@pytest.mark.parametrize("order", ["xyz", "zyx", "yxz", "zxy", "xzy", "yzx"])
def test_euler_round_trip(order):
    m = R.expmap_to_matrix(random_expmaps(200, seed=1))
    assert np.abs(R.euler_to_matrix(R.matrix_to_euler(m, order), order) - m).max() < 1e-9


def test_euler_bad_order():
    with pytest.raises(ValueError, match="permutation"):
        R.euler_to_matrix(np.zeros(3), "xxz")


def test_slerp_endpoints_and_midpoint():
    q0 = R.expmap_to_quat(np.array([0.0, 0.0, 0.0]))
    q1 = R.expmap_to_quat(np.array([0.0, 0.0, 1.0]))
    assert np.allclose(R.slerp(q0, q1, 0.0), q0)
    assert np.allclose(R.slerp(q0, q1, 1.0), q1)
    assert np.allclose(R.quat_to_expmap(R.slerp(q0, q1, 0.5)), [0, 0, 0.5])
    # shortest path: -q1 is the same rotation
    assert np.allclose(R.quat_to_expmap(R.slerp(q0, -q1, 0.5)), [0, 0, 0.5])


def test_torch_versions_match_numpy_and_differentiate():
    r = random_expmaps()
    mt = R.expmap_to_matrix_torch(torch.tensor(r))
    assert np.abs(mt.numpy() - R.expmap_to_matrix(r)).max() < 1e-12
    d = torch.tensor(R.matrix_to_sixd(R.expmap_to_matrix(r)))
    assert np.abs(R.sixd_to_matrix_torch(d).numpy() - R.expmap_to_matrix(r)).max() < 1e-12
    x = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    R.expmap_to_matrix_torch(x).sum().backward()
    assert torch.isfinite(x.grad).all()
