"""Pairwise distances and graph connectivity, batched over any leading dimensions."""
from __future__ import annotations

import math

import torch

__all__ = ["pairwise_distances", "upper_pairs", "is_connected"]


def pairwise_distances(src: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
    """``out[..., i, j] = ‖dst[..., j, :] - src[..., i, :]‖`` for ``src`` ``[..., N, D]``, ``dst`` ``[..., M, D]``.

    Computed from explicit differences (not :func:`torch.cdist`'s matmul form) so that distances are exact
    enough for threshold counts.
    """
    return torch.linalg.vector_norm(dst.unsqueeze(-3) - src.unsqueeze(-2), dim=-1)


def upper_pairs(n: int, device: torch.device | str | None = None) -> torch.Tensor:
    """``[N, N]`` bool mask of the unordered pairs ``i < j``."""
    return torch.ones(n, n, dtype=torch.bool, device=device).triu(diagonal=1)


def is_connected(adjacency: torch.Tensor) -> torch.Tensor:
    """Whether each undirected graph of ``adjacency`` ``[..., N, N]`` (bool) is connected, ``[...]`` bool.

    Transitive closure by repeated squaring of ``A ∨ I``: after ``k`` squarings it holds the pairs joined by a
    path of at most ``2^k`` edges, so ``⌈log2(N - 1)⌉`` squarings reach every path. A graph of one node is
    connected.

    Examples:
        >>> import torch
        >>> chain = torch.tensor([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=torch.bool)
        >>> bool(is_connected(chain))
        True
        >>> bool(is_connected(torch.zeros(2, 2, dtype=torch.bool)))
        False
    """
    if adjacency.shape[-1] != adjacency.shape[-2]:
        raise ValueError(f"adjacency must be square in its last two dims, got {list(adjacency.shape)}")
    n = adjacency.shape[-1]
    eye = torch.eye(n, dtype=torch.bool, device=adjacency.device)
    reach = (adjacency.bool() | eye).to(torch.float32)
    for _ in range(max(1, math.ceil(math.log2(max(n - 1, 1))))):
        reach = (torch.matmul(reach, reach) > 0).to(torch.float32)
    return reach.bool().flatten(-2).all(-1)
