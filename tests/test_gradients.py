"""Derivatives checked by finite differences: the differentiable rotation conversions and forward
kinematics the training losses backpropagate through, and the Jacobian the arm's IK solves with."""

import mink
import mujoco
import numpy as np
import pytest
import torch

from sim.assets import PANDA, load_scene_spec
from unimask.rotations import expmap_to_matrix_torch, sixd_to_matrix_torch
from unimask.skeleton import fk_torch, h36m_skeleton


def _double(shape, seed, scale=1.0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return (scale * torch.randn(*shape, generator=gen, dtype=torch.float64)).requires_grad_()


@pytest.mark.parametrize("scale", [1.0, 1e-5], ids=["generic", "near-zero"])
def test_rodrigues_gradient_matches_finite_differences(scale):
    """Both branches: the closed form and the Taylor expansion used below the small-angle threshold."""
    assert torch.autograd.gradcheck(expmap_to_matrix_torch, (_double((4, 3), 0, scale),))


def test_sixd_to_matrix_gradient_matches_finite_differences():
    assert torch.autograd.gradcheck(sixd_to_matrix_torch, (_double((4, 6), 1),))


def test_forward_kinematics_gradient_matches_finite_differences():
    skeleton = h36m_skeleton(32)
    rotations = expmap_to_matrix_torch(0.5 * torch.randn(2, skeleton.num_joints, 3, dtype=torch.float64,
                                                         generator=torch.Generator().manual_seed(2)))
    local = rotations.detach().requires_grad_()
    root = _double((2, 3), 3)
    assert torch.autograd.gradcheck(lambda r, p: fk_torch(skeleton, r, p), (local, root))


def _orientation_log(rotation: np.ndarray) -> np.ndarray:
    """The rotation vector of a rotation matrix (its axis times its angle)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, rotation.reshape(-1))
    vec = np.empty(3)
    mujoco.mju_quat2Vel(vec, quat, 1.0)
    return vec


def test_the_arm_ik_jacobian_matches_finite_differences_of_the_simulated_model():
    """mink's frame Jacobian on the handover scene's model (the IK solves on the simulated model) against
    central differences of the grasp site's pose: linear and angular, in the site's frame."""
    model = load_scene_spec(PANDA).compile()
    arm = [model.joint(f"joint{i}").id for i in range(1, 8)]
    rng = np.random.default_rng(4)
    q = model.qpos0.copy()
    for j in arm:
        low, high = model.jnt_range[j]
        q[model.jnt_qposadr[j]] = rng.uniform(low + 0.2, high - 0.2)
    configuration = mink.Configuration(model, q)
    site = PANDA.ee_site
    jacobian = configuration.get_frame_jacobian(site, "site")  # (6, nv): linear, then angular

    def site_pose(qpos):
        data = mujoco.MjData(model)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        return data.site(site).xpos.copy(), data.site(site).xmat.reshape(3, 3).copy()

    position, rotation = site_pose(q)
    eps = 1e-6
    for j in arm:
        dof = model.jnt_dofadr[j]
        step = np.zeros(model.nv)
        step[dof] = eps
        plus, minus = q.copy(), q.copy()
        mujoco.mj_integratePos(model, plus, step, 1.0)
        mujoco.mj_integratePos(model, minus, step, -1.0)
        (p_plus, r_plus), (p_minus, r_minus) = site_pose(plus), site_pose(minus)
        linear = rotation.T @ (p_plus - p_minus) / (2 * eps)
        angular = (_orientation_log(rotation.T @ r_plus) - _orientation_log(rotation.T @ r_minus)) / (2 * eps)
        np.testing.assert_allclose(jacobian[:3, dof], linear, atol=1e-6)
        np.testing.assert_allclose(jacobian[3:, dof], angular, atol=1e-6)
    assert np.abs(jacobian[:, [model.jnt_dofadr[j] for j in arm]]).max() > 0.1  # not a vacuous zero
