"""StackedMLP: the written-out forward and backward equal autograd on each agent's own nn.Sequential."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from flock_torchrl.objectives.stacked_mlp import StackedMLP, Workspace

N, B, IN = 3, 17, 5
TOL = {"atol": 1e-5, "rtol": 1e-4}


def make_networks(activation: type[nn.Module], out_features: int) -> list[nn.Sequential]:
    torch.manual_seed(0)
    return [
        nn.Sequential(nn.Linear(IN, 16), activation(), nn.Linear(16, 16), activation(), nn.Linear(16, out_features))
        for _ in range(N)
    ]


def stacked(networks: list[nn.Sequential]) -> list[torch.Tensor]:
    per_agent = [list(net.parameters()) for net in networks]
    return [torch.stack([p.detach() for p in position]) for position in zip(*per_agent)]


@pytest.mark.parametrize("activation", [nn.ReLU, nn.Tanh, nn.ELU, nn.LeakyReLU, nn.SiLU])
@pytest.mark.parametrize("out_features", [1, 2, 12])  # narrow heads run as the transposed product
@pytest.mark.parametrize("with_workspace", [False, True])
def test_forward_and_backward_equal_autograd(activation, out_features, with_workspace) -> None:
    networks = make_networks(activation, out_features)
    inputs = torch.randn(N, B, IN, requires_grad=True)
    grad_output = torch.randn(N, B, out_features)
    expected_out = torch.stack([net(inputs[n]) for n, net in enumerate(networks)])
    (expected_out * grad_output).sum().backward()

    mlp, workspace = StackedMLP(list(networks[0])), Workspace() if with_workspace else None
    for _ in range(2):  # a second call reuses the workspace's buffers
        out, trace = mlp.forward(inputs.detach(), stacked(networks), workspace=workspace, name="net")
        torch.testing.assert_close(out, expected_out.detach(), **TOL)
        grads, input_grad = mlp.backward(trace, grad_output.clone(), input_grad=True, workspace=workspace, name="g")
        torch.testing.assert_close(input_grad, inputs.grad, **TOL)
        for position, grad in enumerate(grads):
            reference = torch.stack([list(net.parameters())[position].grad for net in networks])
            torch.testing.assert_close(grad, reference, **TOL)


def test_backward_from_a_given_first_layer_output() -> None:
    """With ``first_layer_output`` the trace starts after the first layer, and the input gradient is its own."""
    networks = make_networks(nn.ReLU, 1)
    inputs = torch.randn(N, B, IN)
    first = torch.stack([networks[n][0](inputs[n]) for n in range(N)]).detach().requires_grad_()
    expected = torch.stack([networks[n][1:](first[n]) for n in range(N)])
    expected.sum().backward()
    out, trace = StackedMLP(list(networks[0])).forward(
        inputs, stacked(networks), first_layer_output=first.detach().clone(), workspace=Workspace()
    )
    torch.testing.assert_close(out, expected.detach(), **TOL)
    grads, first_grad = StackedMLP(list(networks[0])).backward(
        trace, torch.ones_like(out), param_grads=False, input_grad=True
    )
    assert grads == []
    torch.testing.assert_close(first_grad, first.grad, **TOL)


def test_workspace_buffers_follow_shape_and_dtype() -> None:
    workspace = Workspace()
    a = workspace.buffer("x", (2, 3), torch.zeros(1))
    assert workspace.buffer("x", (2, 3), torch.zeros(1)) is a
    assert workspace.buffer("x", (4, 3), torch.zeros(1)).shape == (4, 3)
    assert workspace.buffer("x", (4, 3), torch.zeros(1, dtype=torch.float64)).dtype == torch.float64
