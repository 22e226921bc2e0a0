"""StackedMLP: the written-out forward and backward, and the autograd node over them, equal autograd on each agent's
own nn.Sequential."""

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


@pytest.mark.parametrize("activation", [nn.ReLU, nn.Tanh, nn.ELU])
@pytest.mark.parametrize("skip_first", [False, True])
def test_the_autograd_node_equals_autograd(activation, skip_first) -> None:
    """``mlp(...)`` is differentiable: autograd around it (here a weighted sum) reaches parameters and input."""
    networks = make_networks(activation, 2)
    inputs = torch.randn(N, B, IN)
    weights = torch.randn(N, B, 2)
    params = [p.requires_grad_() for p in stacked(networks)]
    mlp, workspace = StackedMLP(list(networks[0])), Workspace()
    if skip_first:
        first = torch.stack([networks[n][0](inputs[n]) for n in range(N)]).detach().requires_grad_()
        expected = torch.stack([networks[n][1:](first[n]) for n in range(N)])
        leaf = first
    else:
        leaf = inputs.clone().requires_grad_()
        expected = torch.stack([net(leaf[n]) for n, net in enumerate(networks)])
    expected_grads = torch.autograd.grad((expected * weights).sum(),
                                         [leaf, *[p for net in networks for p in net.parameters()]], allow_unused=True)
    for _ in range(2):  # the second call reuses the workspace's buffers
        if skip_first:
            out = mlp(None, params, first_layer_output=leaf, workspace=workspace, name="net")
        else:
            out = mlp(leaf, params, workspace=workspace, name="net")
        torch.testing.assert_close(out, expected.detach(), **TOL)
        leaf_grad, *grads = torch.autograd.grad((out * weights).sum(), [leaf, *params], allow_unused=True)
        torch.testing.assert_close(leaf_grad, expected_grads[0], **TOL)
        per_agent = [list(net.parameters()) for net in networks]
        for position, grad in enumerate(grads):
            if skip_first and position < 2:  # the first layer is the caller's
                assert grad is None
                continue
            reference = torch.stack([expected_grads[1 + n * len(per_agent[0]) + position] for n in range(N)])
            torch.testing.assert_close(grad, reference, **TOL)


def test_the_node_is_backpropagated_once() -> None:
    """Its backward overwrites the hidden outputs it read last: a second backward fails instead of being wrong."""
    networks = make_networks(nn.ReLU, 1)
    params = [p.requires_grad_() for p in stacked(networks)]
    out = StackedMLP(list(networks[0]))(torch.randn(N, B, IN), params, workspace=Workspace(), name="net")
    out.sum().backward(retain_graph=True)
    with pytest.raises(AttributeError):
        out.sum().backward()
