"""The networks' default sizes: the one place they are written (the module builders' signatures and the Hydra
schema of ``conf/model/`` both read them)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class NetworkSize:
    """An MLP (an actor, a critic, or a set network's head).

    "Three fully connected layers of 64 units" (paper §V.A) is read as in openai/maddpg: two hidden layers of 64
    and a linear output layer.
    """

    depth: int = 2  # hidden layers
    num_cells: int = 64  # units per hidden layer
    activation: str = "relu"  # one of flock_torchrl.build.ACTIVATIONS


@dataclass(frozen=True)
class SetEncoderSize:
    """The per-element encoder and pooling of the set networks (``model=deepsets``)."""

    # (ours) one hidden layer: how near a neighbour is, a radial function of its offset, takes one; a single linear
    # layer + ReLU per element (depth 0, 1.3x faster rounds) sees only half-planes
    depth: int = 1
    num_cells: int = 64  # (ours) the encoding size of one element, as wide as the heads
    pooling: str = "mean_max"  # (ours) the mean keeps the flock's average, the max the nearest threat
