"""``N`` same-shaped MLPs stacked over agents: a ``bmm`` forward and its backward written out, without autograd.

Each ``nn.Linear`` of agent ``n`` reads ``weight[n]`` ``[out, in]`` and ``bias[n]`` ``[out]`` of stacks
``[N, out, in]`` / ``[N, out]``; the ``N`` networks run as one batched matrix product per layer. The backward is
the chain rule of each layer, evaluated with the same ATen kernels that autograd uses for it (``bmm``,
``threshold_backward``, ``tanh_backward``...), so the gradients equal autograd's up to float rounding while no
graph is recorded: on small layers the graph's bookkeeping costs about as much as the arithmetic. A
parameter-free layer without a written-out derivative falls back to autograd for that layer alone.

With a :class:`Workspace`, every layer writes into a buffer kept from the previous call of the same shape, and
activations run in place on their linear layer's output (their derivatives read the output only). Fresh
megabyte-sized tensors cost page faults on every call (the allocator hands such blocks back to the OS when
they are freed): at batch 1024 that was a third of the batched update's time.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
from torch import nn

__all__ = ["StackedMLP", "Trace", "Workspace", "linear"]

# d(layer)/d(input) applied to a gradient, from (grad, input, output, layer); the ATen kernels of autograd's formulas
_DERIVATIVES: dict[type[nn.Module], Callable[[torch.Tensor, torch.Tensor, torch.Tensor, nn.Module], torch.Tensor]] = {
    nn.ReLU: lambda grad, _, out, __: torch.ops.aten.threshold_backward(grad, out, 0),
    nn.Tanh: lambda grad, _, out, __: torch.ops.aten.tanh_backward(grad, out),
    nn.LeakyReLU: lambda grad, x, _, layer: torch.ops.aten.leaky_relu_backward(grad, x, layer.negative_slope, False),
    nn.ELU: lambda grad, _, out, layer: torch.ops.aten.elu_backward(grad, layer.alpha, 1.0, 1.0, True, out),
    nn.Identity: lambda grad, _, __, ___: grad,
}
# MKL's batched gemm is slow for products with a few output columns (1.7x at [1024, 64] @ [64, 2]); such layers
# are computed transposed
_NARROW_OUTPUT = 8
# the layers whose derivative reads their output alone, and that may therefore overwrite their input
_IN_PLACE: dict[type[nn.Module], Callable[[torch.Tensor], torch.Tensor]] = {
    nn.ReLU: torch.relu_, nn.Tanh: torch.tanh_,
}


class Workspace:
    """Named buffers reused from call to call while their shape, dtype and device stay the same.

    Examples:
        >>> import torch
        >>> workspace = Workspace()
        >>> a = workspace.buffer("h", (2, 3), torch.zeros(1))
        >>> workspace.buffer("h", (2, 3), torch.zeros(1)) is a
        True
    """

    def __init__(self) -> None:
        self._buffers: dict[str, torch.Tensor] = {}

    def buffer(self, name: str, shape: Sequence[int], like: torch.Tensor) -> torch.Tensor:
        """The buffer ``name`` of ``shape`` with ``like``'s dtype and device (uninitialized when new)."""
        found = self._buffers.get(name)
        if found is None or found.shape != tuple(shape) or found.dtype != like.dtype or found.device != like.device:
            found = self._buffers[name] = torch.empty(shape, dtype=like.dtype, device=like.device)
        return found


class Trace(NamedTuple):
    """What the backward of one forward reads: each evaluated layer with its input and output.

    Attributes:
        layers: the evaluated layers, in order.
        inputs: each layer's input ``[N, B, in]``.
        outputs: each layer's output ``[N, B, out]``.
        weights: for each layer, its ``(weight, bias)`` stacks (a ``Linear``) or ``None``.
    """

    layers: list[nn.Module]
    inputs: list[torch.Tensor]
    outputs: list[torch.Tensor]
    weights: list[tuple[torch.Tensor, torch.Tensor | None] | None]


class StackedMLP:
    """Forward and explicit backward of ``N`` copies of one ``nn.Sequential`` of ``Linear`` and parameter-free layers.

    Args:
        layers: agent 0's layers; every agent's network has the same layer types and shapes.

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> net = nn.Sequential(nn.Linear(3, 4), nn.ReLU(), nn.Linear(4, 1))
        >>> params = [p.detach().unsqueeze(0).repeat(2, *[1] * p.ndim) for p in net.parameters()]
        >>> mlp = StackedMLP(list(net))
        >>> x = torch.randn(2, 5, 3)
        >>> y, trace = mlp.forward(x, params)
        >>> grads, _ = mlp.backward(trace, torch.ones_like(y))
        >>> [tuple(g.shape) for g in grads]
        [(2, 4, 3), (2, 4), (2, 1, 4), (2, 1)]
    """

    def __init__(self, layers: Sequence[nn.Module]) -> None:
        self.layers = list(layers)
        self.first_layer_size = 1 if self.layers[0].bias is None else 2  # parameters of the first (linear) layer

    def forward(
        self,
        inputs: torch.Tensor,
        params: Sequence[torch.Tensor],
        *,
        first_layer_output: torch.Tensor | None = None,
        workspace: Workspace | None = None,
        name: str = "",
    ) -> tuple[torch.Tensor, Trace]:
        """Agent ``n``'s network on ``inputs[n]`` for every ``n``: ``[N, B, in]`` to ``[N, B, out]``, and its trace.

        ``first_layer_output`` replaces the first (linear) layer's output, computed by the caller from ``inputs``;
        the trace then starts after that layer (an in-place activation then overwrites it). With a ``workspace``
        the outputs are its buffers ``name/…``, valid until the next call with the same ``name``.
        """
        index, out, layers = 0, inputs, self.layers
        if first_layer_output is not None:
            index, out, layers = self.first_layer_size, first_layer_output, layers[1:]
        trace = Trace([], [], [], [])
        for position, layer in enumerate(layers):
            weights = None
            if isinstance(layer, nn.Linear):
                weights = (params[index], params[index + 1] if layer.bias is not None else None)
                index += 1 if layer.bias is None else 2
                target = None
                if workspace is not None:
                    target = workspace.buffer(f"{name}/{position}", (*out.shape[:-1], layer.out_features), out)
                result = linear(out, *weights, out=target)
            elif workspace is not None and type(layer) in _IN_PLACE:
                result = _IN_PLACE[type(layer)](out)
            elif type(layer) in _DERIVATIVES:
                result = layer(out)
            else:
                out, result = _recorded(layer, out)
            trace.layers.append(layer)
            trace.inputs.append(out)
            trace.outputs.append(result)
            trace.weights.append(weights)
            out = result.detach()
        return out, trace

    def backward(
        self,
        trace: Trace,
        grad_output: torch.Tensor,
        *,
        param_grads: bool = True,
        input_grad: bool = False,
        workspace: Workspace | None = None,
        name: str = "",
    ) -> tuple[list[torch.Tensor], torch.Tensor | None]:
        """The gradients of ``sum(grad_output * output)`` for the traced forward.

        Args:
            trace: the trace of :meth:`forward`.
            grad_output: the gradient with respect to the forward's output ``[N, B, out]``.
            param_grads: compute the weight and bias gradients (in parameter order, ``[N, *shape]`` each).
            input_grad: also return the gradient with respect to the trace's input (the forward's ``inputs``, or
                its ``first_layer_output``).
            workspace: where the gradients are written (buffers ``name/…``, valid until the next call with the
                same ``name``); ``grad_output`` may be overwritten.
            name: the buffers' prefix.

        Returns:
            ``(param gradients, input gradient or None)``.
        """
        grads: list[torch.Tensor] = []
        grad = grad_output
        last = len(trace.layers) - 1
        for position in range(last, -1, -1):
            layer, x, weights = trace.layers[position], trace.inputs[position], trace.weights[position]
            needs_input = input_grad or position > 0
            if weights is None:
                grad = _activation_backward(layer, grad, x, trace.outputs[position], in_place=workspace is not None)
                continue
            weight, bias = weights

            def target(kind: str, shape: Sequence[int], position: int = position) -> torch.Tensor | None:
                return None if workspace is None else workspace.buffer(f"{name}/{kind}{position}", shape, grad)

            if param_grads:
                if bias is not None:
                    grads.append(torch.sum(grad, 1, out=target("bias", bias.shape)))
                grads.append(torch.bmm(grad.transpose(1, 2), x, out=target("weight", weight.shape)))
            if needs_input:
                grad = torch.bmm(grad, weight, out=target("input", (*grad.shape[:-1], weight.shape[-1])))
        grads.reverse()
        return grads, grad if input_grad else None


def linear(
    inputs: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, *, out: torch.Tensor | None = None
) -> torch.Tensor:
    """``inputs[n] @ weight[n].T + bias[n]`` for every agent ``n``: ``[N, B, in]`` to ``[N, B, out]``.

    A narrow layer (an action or a value head) is computed as ``(weight[n] @ inputs[n].T).T``, and its result is
    then a transposed view (``out`` is ignored).
    """
    if weight.shape[1] <= _NARROW_OUTPUT:
        if bias is None:
            return torch.bmm(weight, inputs.transpose(1, 2)).transpose(1, 2)
        return torch.baddbmm(bias.unsqueeze(2), weight, inputs.transpose(1, 2)).transpose(1, 2)
    if bias is None:
        return torch.bmm(inputs, weight.transpose(1, 2), out=out)
    return torch.baddbmm(bias.unsqueeze(1), inputs, weight.transpose(1, 2), out=out)


def _recorded(layer: nn.Module, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(leaf, layer(leaf))`` with a one-layer graph from a leaf copy of ``inputs``, for a layer whose derivative
    is not written out."""
    leaf = inputs.detach().requires_grad_()
    with torch.enable_grad():
        return leaf, layer(leaf)


def _activation_backward(
    layer: nn.Module, grad: torch.Tensor, x: torch.Tensor, out: torch.Tensor, *, in_place: bool
) -> torch.Tensor:
    if in_place and type(layer) is nn.ReLU:
        return torch.ops.aten.threshold_backward.grad_input(grad, out, 0, grad_input=grad)
    if in_place and type(layer) is nn.Tanh:
        return torch.ops.aten.tanh_backward.grad_input(grad, out, grad_input=grad)
    derivative = _DERIVATIVES.get(type(layer))
    if derivative is None:
        (result,) = torch.autograd.grad(out, x, grad)
        return result
    return derivative(grad, x, out, layer)
