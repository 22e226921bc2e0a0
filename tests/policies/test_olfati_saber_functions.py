"""The σ-norm, bump and action functions of the Olfati-Saber controller against hand-computed values."""
import math

import pytest
import torch

from flock_torchrl.policies.olfati_saber import (
    bump,
    perceived_obstacles,
    phi,
    phi_alpha,
    phi_beta,
    sigma_1,
    sigma_1_vector,
    sigma_grad,
    sigma_norm,
)


def test_sigma_norm_hand_values():
    z = torch.tensor([[3.0, 4.0], [0.0, 0.0]])
    # ‖z‖ = 5: (√(1 + 0.1·25) − 1)/0.1 = (√3.5 − 1)·10
    expected = torch.tensor([(math.sqrt(3.5) - 1.0) * 10.0, 0.0])
    torch.testing.assert_close(sigma_norm(z, eps=0.1), expected)


def test_sigma_grad_is_the_gradient_of_the_sigma_norm():
    z = torch.tensor([[0.3, -1.2]], dtype=torch.float64, requires_grad=True)
    sigma_norm(z, 0.1).sum().backward()
    torch.testing.assert_close(sigma_grad(z.detach(), 0.1), z.grad)
    # and by hand: z / √(1 + ε‖z‖²)
    torch.testing.assert_close(sigma_grad(torch.tensor([[3.0, 4.0]]), 0.1), torch.tensor([[3.0, 4.0]]) / math.sqrt(3.5))


def test_sigma_1_scalar_and_vector():
    torch.testing.assert_close(sigma_1(torch.tensor([0.0, 1.0, -3.0])), torch.tensor([0.0, 1 / math.sqrt(2), -3 / math.sqrt(10)]))
    torch.testing.assert_close(sigma_1_vector(torch.tensor([3.0, 4.0])), torch.tensor([3.0, 4.0]) / math.sqrt(26))


def test_bump_hand_values():
    z = torch.tensor([0.0, 0.1, 0.2, 0.6, 1.0, 1.5])
    # h = 0.2: 1 below h; at 0.6 the ramp is ½(1 + cos(π·0.4/0.8)) = ½
    torch.testing.assert_close(bump(z, 0.2), torch.tensor([1.0, 1.0, 1.0, 0.5, 0.0, 0.0]), atol=1e-6, rtol=0)


def test_bump_rejects_bad_h():
    with pytest.raises(ValueError, match="h must lie"):
        bump(torch.zeros(1), 1.0)


def test_phi_even_sigmoid_and_uneven_offset():
    # a = b = 5: c = 0 and φ(z) = 5 σ_1(z)
    torch.testing.assert_close(phi(torch.tensor([0.0, 1.0])), torch.tensor([0.0, 5 / math.sqrt(2)]))
    # a = 1, b = 4: c = 3/4, φ(0) = ½[5 σ_1(0.75) − 3] = ½[5·0.6 − 3] = 0
    torch.testing.assert_close(phi(torch.tensor([0.0]), a=1.0, b=4.0), torch.tensor([0.0]), atol=1e-6, rtol=0)


def test_phi_alpha_zero_at_spacing_and_beyond_range():
    d_alpha, r_alpha = 0.5, 0.7
    values = phi_alpha(torch.tensor([d_alpha, 0.1, 0.8]), r_alpha, d_alpha)
    assert values[0].abs() < 1e-6  # equilibrium at the desired spacing
    assert values[1] < 0  # repulsion below it
    assert values[2] == 0  # no interaction beyond r_α
    # inside h·r_α the bump is 1: φ_α(0.1) = 5 σ_1(0.1 − 0.5)
    torch.testing.assert_close(values[1], torch.tensor(5 * -0.4 / math.sqrt(1.16)))


def test_phi_beta_repulsive_inside_d_beta_only():
    values = phi_beta(torch.tensor([0.0, 0.1, 0.2]), d_beta=0.18)
    # z = 0: bump 1, σ_1(−0.18) − 1
    torch.testing.assert_close(values[0], torch.tensor(-0.18 / math.sqrt(1 + 0.18**2) - 1.0))
    assert values[1] < 0
    assert values[2] == 0


def test_perceived_obstacles_shares_over_one_hop():
    robots = torch.tensor([[[0.0, 0.0], [0.15, 0.0], [0.5, 0.0]]])
    obstacles = torch.tensor([[[0.4, 0.0], [-0.9, -0.9]]])
    seen = perceived_obstacles(robots, obstacles, rho_c=0.2, rho_p=0.3)
    # obstacle 0: robot 1 (0.25 away) and robot 2 (0.1 away) see it; robot 0 (0.4 away) hears of it from robot 1
    assert seen[0, :, 0].tolist() == [True, True, True]
    assert seen[0, :, 1].tolist() == [False, False, False]
    far = torch.tensor([[[-0.2, 0.0], [0.15, 0.0], [0.5, 0.0]]])  # robot 0 is now 0.35 from robot 1: no link
    assert perceived_obstacles(far, obstacles, 0.2, 0.3)[0, :, 0].tolist() == [False, True, True]
