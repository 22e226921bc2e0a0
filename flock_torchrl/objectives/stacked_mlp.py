"""``N`` same-shaped MLPs stacked over agents, as one autograd node: a ``bmm`` forward, its chain rule written out.

Each ``nn.Linear`` of agent ``n`` reads ``weight[n]`` ``[out, in]`` and ``bias[n]`` ``[out]`` of stacks
``[N, out, in]`` / ``[N, out]``; the ``N`` networks run as one batched matrix product per layer.
:meth:`StackedMLP.__call__` is differentiable (one ``torch.autograd.Function``): autograd differentiates the
loss around it, and the network's own backward is the chain rule of each layer (a ``Linear``'s three products,
the ReLU / Tanh derivative from the layer's output) written into buffers kept from round to round. A
parameter-free layer without a written-out derivative is differentiated by autograd, that layer alone.

Why written out: autograd through the same ``bmm`` products allocates fresh tensors of 0.8-1.5 MB for every
activation and gradient, which the allocator hands back to the OS when they are freed; re-touching them costs
page faults (1,400-2,800 a round). Measured with ``python benchmarks/bench_maddpg_update.py --pieces --rounds 200
--threads 1 --adam fused`` (3 agents, batch 1024, interleaved, 2026-12-22): with autograd instead of this node
the batched round is 1.47x slower with per-agent batches (24.0 vs 16.3 ms; critic gradients 1.34x, actor
gradients 1.77x) and 1.23x with a shared batch. With a :class:`Workspace`, every layer writes into a buffer of the
previous call of the same shape, and activations run in place on their linear layer's output (their derivatives
read the output only).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
from torch import nn

__all__ = ["StackedMLP", "Trace", "Workspace", "linear"]

# MKL's batched gemm is slow for products with a few output columns (1.7x at [1024, 64] @ [64, 2]); such layers
# are computed transposed
_NARROW_OUTPUT = 8
# the activations whose derivative is written out, from (grad, output, scratch), in place on grad; scratch may be
# the output itself (the backward's last read of it). ReLU's is grad * sign(output) (output >= 0): a bool mask
# (masked_fill_, where, mul_ by a comparison) costs 0.3-1 ms at [3, 1024, 64] on CPU, sign 0.03
_IN_PLACE_DERIVATIVES: dict[type[nn.Module], Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]] = {
    nn.ReLU: lambda grad, out, scratch: grad.mul_(torch.sign(out, out=scratch)),
    nn.Tanh: lambda grad, out, scratch: grad.addcmul_(grad, torch.square(out, out=scratch), value=-1.0),
}
# ... and their forward, in place (on a buffer the forward wrote) or into a given buffer
_IN_PLACE: dict[type[nn.Module], Callable[[torch.Tensor], torch.Tensor]] = {nn.ReLU: torch.relu_, nn.Tanh: torch.tanh_}
_INTO: dict[type[nn.Module], Callable[[torch.Tensor, torch.Tensor], torch.Tensor]] = {
    nn.ReLU: lambda x, out: torch.clamp_min(x, 0.0, out=out),
    nn.Tanh: lambda x, out: torch.tanh(x, out=out),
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
    """``N`` copies of one ``nn.Sequential`` of ``Linear`` and parameter-free layers, on stacked parameters.

    Args:
        layers: agent 0's layers; every agent's network has the same layer types and shapes.

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> net = nn.Sequential(nn.Linear(3, 4), nn.ReLU(), nn.Linear(4, 1))
        >>> params = [p.detach().unsqueeze(0).repeat(2, *[1] * p.ndim).requires_grad_() for p in net.parameters()]
        >>> mlp = StackedMLP(list(net))
        >>> y = mlp(torch.randn(2, 5, 3), params, workspace=Workspace(), name="net")
        >>> grads = torch.autograd.grad(y.sum(), params)
        >>> [tuple(g.shape) for g in grads]
        [(2, 4, 3), (2, 4), (2, 1, 4), (2, 1)]
    """

    def __init__(self, layers: Sequence[nn.Module]) -> None:
        self.layers = list(layers)
        if not isinstance(self.layers[0], nn.Linear):
            raise ValueError(f"a StackedMLP starts with a Linear layer, got {self.layers[0]!r}")
        self.first_layer_size = 1 if self.layers[0].bias is None else 2  # parameters of the first (linear) layer

    def __call__(
        self,
        inputs: torch.Tensor | None,
        params: Sequence[torch.Tensor],
        *,
        first_layer_output: torch.Tensor | None = None,
        workspace: Workspace | None = None,
        name: str = "",
    ) -> torch.Tensor:
        """Agent ``n``'s network on ``inputs[n]`` for every ``n``, ``[N, B, in]`` to ``[N, B, out]``, differentiable.

        Gradients reach ``params`` (and ``inputs`` or ``first_layer_output``) where they require them.
        ``first_layer_output`` replaces the first layer's output, computed by the caller from ``inputs`` (which is
        then unused); the first layer's parameters then get no gradient. With a ``workspace``, the result and the
        gradients are its buffers ``name/…``, valid until the next call with the same ``name``.
        """
        skip_first = first_layer_output is not None
        source = first_layer_output if skip_first else inputs
        return _StackedNetwork.apply(self, workspace, name, skip_first, source, *params)

    def forward(
        self,
        inputs: torch.Tensor,
        params: Sequence[torch.Tensor],
        *,
        first_layer_output: torch.Tensor | None = None,
        workspace: Workspace | None = None,
        name: str = "",
    ) -> tuple[torch.Tensor, Trace]:
        """Agent ``n``'s network on ``inputs[n]`` for every ``n``, without a graph: ``[N, B, out]`` and its trace.

        See :meth:`__call__`; activations run in place only on what this forward wrote itself.
        """
        index, out, layers = 0, inputs, self.layers
        if first_layer_output is not None:
            index, out, layers = self.first_layer_size, first_layer_output, layers[1:]
        owned = False  # whether ``out`` is a buffer of this forward, which an activation may overwrite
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
                owned = target is not None and result.data_ptr() == target.data_ptr()
            elif owned and type(layer) in _IN_PLACE:
                result = _IN_PLACE[type(layer)](out)
            elif workspace is not None and type(layer) in _INTO:
                result = _INTO[type(layer)](out, workspace.buffer(f"{name}/{position}", out.shape, out))
                owned = True
            elif type(layer) in _IN_PLACE_DERIVATIVES:
                result, owned = layer(out), False
            else:
                out, result = _recorded(layer, out)
                owned = False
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
        consume: bool = False,
    ) -> tuple[list[torch.Tensor], torch.Tensor | None]:
        """The gradients of ``sum(grad_output * output)`` for the traced forward.

        Args:
            trace: the trace of :meth:`forward`.
            grad_output: the gradient with respect to the forward's output ``[N, B, out]`` (not overwritten).
            param_grads: compute the weight and bias gradients (in parameter order, ``[N, *shape]`` each).
            input_grad: also return the gradient with respect to the trace's input (the forward's ``inputs``, or
                its ``first_layer_output``).
            workspace: where the gradients are written (buffers ``name/…``, valid until the next call with the
                same ``name``).
            name: the buffers' prefix.
            consume: let activation derivatives overwrite the trace's hidden outputs (they are read for the last
                time then): the trace cannot be backpropagated again.

        Returns:
            ``(param gradients, input gradient or None)``.
        """
        grads: list[torch.Tensor] = []
        grad, owned = grad_output, False  # an activation's derivative runs in place on a gradient written here
        last = len(trace.layers) - 1
        for position in range(last, -1, -1):
            layer, x, weights = trace.layers[position], trace.inputs[position], trace.weights[position]
            if weights is None:
                derivative, out = _IN_PLACE_DERIVATIVES.get(type(layer)), trace.outputs[position]
                if derivative is None:
                    (grad,) = torch.autograd.grad(out, x, grad)
                else:
                    # consume: the output is the next layer's input, read already; not the network's output
                    if consume and position < last:
                        scratch = out
                    elif workspace is not None:
                        scratch = workspace.buffer(f"{name}/scratch", out.shape, out)
                    else:
                        scratch = torch.empty_like(out)
                    grad = derivative(grad if owned else grad.clone(), out, scratch)
                owned = True
                continue
            weight, bias = weights

            def target(kind: str, shape: Sequence[int], position: int = position, like: torch.Tensor = grad
                       ) -> torch.Tensor | None:
                return None if workspace is None else workspace.buffer(f"{name}/{kind}{position}", shape, like)

            if param_grads:
                if bias is not None:
                    grads.append(torch.sum(grad, 1, out=target("bias", bias.shape)))
                grads.append(torch.bmm(grad.transpose(1, 2), x, out=target("weight", weight.shape)))
            if input_grad or position > 0:
                grad = torch.bmm(grad, weight, out=target("input", (*grad.shape[:-1], weight.shape[-1])))
                owned = True
        grads.reverse()
        return grads, grad if input_grad else None


class _StackedNetwork(torch.autograd.Function):
    """:meth:`StackedMLP.forward` as one autograd node whose backward is :meth:`StackedMLP.backward`."""

    @staticmethod
    def forward(ctx, mlp: StackedMLP, workspace: Workspace | None, name: str, skip_first: bool,
                source: torch.Tensor, *params: torch.Tensor) -> torch.Tensor:
        out, trace = mlp.forward(source, params, first_layer_output=source if skip_first else None,
                                 workspace=workspace, name=name)
        ctx.mlp, ctx.workspace, ctx.name, ctx.trace = mlp, workspace, name, trace
        ctx.skipped = mlp.first_layer_size if skip_first else 0
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        needs_source, needs_params = ctx.needs_input_grad[4], ctx.needs_input_grad[5:]
        param_grads = any(needs_params)
        trace = ctx.trace
        del ctx.trace  # consumed below: a second backward through this node fails here, not with wrong values
        grads, source_grad = ctx.mlp.backward(
            trace, grad.contiguous(), param_grads=param_grads, input_grad=needs_source,
            workspace=ctx.workspace, name=f"{ctx.name}/grad", consume=True,
        )
        out: list[torch.Tensor | None] = [None] * len(needs_params)
        if param_grads:
            out[ctx.skipped:] = [g if needed else None for g, needed in zip(grads, needs_params[ctx.skipped:],
                                                                             strict=True)]
        return None, None, None, None, source_grad, *out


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
