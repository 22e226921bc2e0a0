"""One multilayer perceptron per agent, with independent (or optionally shared) parameters."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F
from torchrl.modules import MLP

__all__ = ["PerAgentMLP"]


class PerAgentMLP(nn.Module):
    """A bank of ``n_agents`` TorchRL :class:`~torchrl.modules.MLP` networks, one per agent.

    The interface follows :class:`torchrl.modules.MultiAgentMLP` (inputs ``[..., n_agents, n_agent_inputs]``,
    outputs ``[..., n_agents, n_agent_outputs]``, ``centralized`` and ``share_params`` switches), but every agent
    owns a separate :class:`~torch.nn.Module` instead of a slice of one stacked parameter tensor. MADDPG steps
    each agent with its own optimizer (Algorithm 1): with stacked parameters, Adam would also move the other
    agents' slices through their non-zero moments even where their gradient is zero. Separate tensors make
    ``agent_parameters(i)`` a clean parameter group, and also let a loss evaluate one agent's network alone
    (``agent_forward``) instead of all of them.

    Args:
        n_agent_inputs: number of input features per agent.
        n_agent_outputs: number of output features per agent.
        n_agents: number of agents.

    Keyword Args:
        centralized: if ``True``, every agent's network reads the inputs of all agents, flattened to
            ``[..., n_agents * n_agent_inputs]`` (a MADDPG critic); otherwise agent ``i`` reads only
            ``inputs[..., i, :]`` (a decentralized actor).
        share_params: if ``True``, one network serves all agents.
        depth: number of hidden layers. ``depth=2`` with ``num_cells=64`` is the "three fully connected
            layers of 64 units" of the paper (two hidden layers and a linear output, as in openai/maddpg).
        num_cells: width of every hidden layer.
        activation_class: activation between layers.
        activation_kwargs: keyword arguments of ``activation_class``.
        agent_id: if ``True``, a one-hot agent index is appended to each agent's network input, so that a
            shared centralized network can still tell the agents apart. Defaults to
            ``centralized and share_params``.
        device: device of the parameters.

    Examples:
        >>> import torch
        >>> from flock_torchrl.modules import PerAgentMLP
        >>> actor_mlp = PerAgentMLP(8, 2, 3, centralized=False)
        >>> actor_mlp(torch.randn(16, 3, 8)).shape
        torch.Size([16, 3, 2])
        >>> critic_mlp = PerAgentMLP(10, 1, 3, centralized=True)
        >>> critic_mlp(torch.randn(16, 3, 10)).shape
        torch.Size([16, 3, 1])
        >>> len(critic_mlp.agent_parameters(0))  # weights and biases of agent 0's three layers
        6
    """

    def __init__(
        self,
        n_agent_inputs: int,
        n_agent_outputs: int,
        n_agents: int,
        *,
        centralized: bool,
        share_params: bool = False,
        depth: int = 2,
        num_cells: int = 64,
        activation_class: type[nn.Module] = nn.ReLU,
        activation_kwargs: dict | None = None,
        agent_id: bool | None = None,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        for name, value in (
            ("n_agent_inputs", n_agent_inputs),
            ("n_agent_outputs", n_agent_outputs),
            ("n_agents", n_agents),
            ("num_cells", num_cells),
        ):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if not isinstance(depth, int) or depth < 0:
            raise ValueError(f"depth must be a non-negative int, got {depth!r}")
        self.n_agent_inputs = n_agent_inputs
        self.n_agent_outputs = n_agent_outputs
        self.n_agents = n_agents
        self.centralized = centralized
        self.share_params = share_params
        self.agent_id = (centralized and share_params) if agent_id is None else agent_id
        in_features = n_agent_inputs * (n_agents if centralized else 1)
        in_features += n_agents if self.agent_id else 0
        self.in_features = in_features
        self.agent_networks = nn.ModuleList(
            MLP(
                in_features=in_features,
                out_features=n_agent_outputs,
                depth=depth,
                num_cells=num_cells,
                activation_class=activation_class,
                activation_kwargs=activation_kwargs,
                device=device,
            )
            for _ in range(1 if share_params else n_agents)
        )
        self._plain = all(_is_plain_layer(layer) for layer in self.agent_networks[0])
        if self.agent_id:
            self.register_buffer("_agent_eye", torch.eye(n_agents, device=device), persistent=False)

    def network(self, agent: int) -> nn.Module:
        """The network that computes agent ``agent``'s output (the same object for all agents if shared)."""
        self._check_agent(agent)
        return self.agent_networks[0 if self.share_params else agent]

    def agent_parameters(self, agent: int) -> list[nn.Parameter]:
        """The parameters of agent ``agent``'s network, in ``network(agent).parameters()`` order."""
        return list(self.network(agent).parameters())

    def agent_input(self, inputs: torch.Tensor, agent: int) -> torch.Tensor:
        """Selects what agent ``agent``'s network reads from ``inputs`` of shape ``[..., n_agents, n_agent_inputs]``.

        Returns ``inputs[..., agent, :]`` (decentralized) or ``inputs.flatten(-2)`` (centralized).
        """
        self._check_inputs(inputs)
        if self.centralized:
            return inputs.flatten(-2)
        return inputs[..., agent, :]

    def agent_forward(
        self,
        agent_input: torch.Tensor,
        agent: int,
        params: Sequence[torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Evaluates agent ``agent``'s network alone.

        Args:
            agent_input: the network input of this agent (see :meth:`agent_input`), ``[..., in]``.
            agent: agent index.
            params: optional replacement for ``network(agent).parameters()`` (same order), e.g. target or
                detached parameters. The module's own parameters are left untouched.

        Returns:
            The agent's output, ``[..., n_agent_outputs]``.
        """
        if self.agent_id:
            agent_input = torch.cat(
                [agent_input, self._agent_eye[agent].expand(*agent_input.shape[:-1], self.n_agents)], -1
            )
        net = self.network(agent)
        if params is None:
            return net(agent_input)
        if self._plain:
            return _plain_functional_forward(net, agent_input, params)
        names = [name for name, _ in net.named_parameters()]
        return torch.func.functional_call(net, dict(zip(names, params, strict=True)), (agent_input,))

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """Maps ``[..., n_agents, n_agent_inputs]`` to ``[..., n_agents, n_agent_outputs]``."""
        self._check_inputs(inputs)
        if self.share_params and not self.centralized:
            # one batched call serves every agent
            if self.agent_id:
                eye = self._agent_eye.expand(*inputs.shape[:-2], self.n_agents, self.n_agents)
                inputs = torch.cat([inputs, eye], -1)
            return self.agent_networks[0](inputs)
        return torch.stack(
            [self.agent_forward(self.agent_input(inputs, agent), agent) for agent in range(self.n_agents)],
            dim=-2,
        )

    def _check_agent(self, agent: int) -> None:
        if not 0 <= agent < self.n_agents:
            raise ValueError(f"agent must be in [0, {self.n_agents}), got {agent!r}")

    def _check_inputs(self, inputs: torch.Tensor) -> None:
        if inputs.ndim < 2 or inputs.shape[-2:] != (self.n_agents, self.n_agent_inputs):
            raise ValueError(
                f"expected inputs of shape [..., {self.n_agents}, {self.n_agent_inputs}], got {tuple(inputs.shape)}"
            )


def _is_plain_layer(layer: nn.Module) -> bool:
    """Whether ``_plain_functional_forward`` can evaluate ``layer``: a Linear, or a layer without parameters."""
    if isinstance(layer, nn.Linear):
        return True
    return next(layer.parameters(), None) is None and next(layer.buffers(), None) is None


def _plain_functional_forward(
    net: nn.Sequential, inputs: torch.Tensor, params: Sequence[torch.Tensor]
) -> torch.Tensor:
    """Runs a Sequential of Linear and parameter-free layers with ``params`` in place of its own parameters.

    A cheaper equivalent of :func:`torch.func.functional_call` for the hot path of the MADDPG loss (target
    and detached evaluations happen several times per update round).
    """
    index = 0
    out = inputs
    for layer in net:
        if isinstance(layer, nn.Linear):
            weight = params[index]
            bias = params[index + 1] if layer.bias is not None else None
            index += 1 if layer.bias is None else 2
            out = F.linear(out, weight, bias)
        else:
            out = layer(out)
    return out
