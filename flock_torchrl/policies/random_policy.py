"""A uniform random policy over a bounded action spec, seeded by its own generator."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, Composite, TensorSpec

__all__ = ["RandomPolicy"]

NestedKey = str | tuple[str, ...]


def _leaf_action(action_spec: TensorSpec, action_key: NestedKey | None) -> tuple[NestedKey, Bounded]:
    """Resolves a composite spec (or a bare leaf) to ``(key, bounded leaf spec)``."""
    if isinstance(action_spec, Composite):
        keys = list(action_spec.keys(include_nested=True, leaves_only=True))
        if action_key is None:
            if len(keys) != 1:
                raise ValueError(f"action_spec has {len(keys)} leaves {keys}; pass action_key to choose one")
            action_key = keys[0]
        leaf = action_spec[action_key]
    else:
        leaf = action_spec
        action_key = ("agents", "action") if action_key is None else action_key
    if not isinstance(leaf, Bounded):
        raise TypeError(f"RandomPolicy needs a Bounded action spec, got {type(leaf).__name__}")
    return action_key, leaf


class RandomPolicy(TensorDictModuleBase):
    """Draws actions uniformly in the bounds of a :class:`~torchrl.data.Bounded` action spec.

    Unlike :class:`torchrl.envs.utils.RandomPolicy` it takes its own :class:`torch.Generator`, so that an
    evaluation is reproducible without touching torch's global RNG.

    Args:
        action_spec: the env's ``action_spec`` / ``full_action_spec`` (a :class:`~torchrl.data.Composite`
            with one leaf, e.g. ``("agents", "action")``) or a bare :class:`~torchrl.data.Bounded` spec.
        generator: the random source (a CPU generator; samples are moved to the spec's device).
            ``None`` uses torch's global RNG.
        action_key: which leaf to fill; needed only if the composite has several leaves, or with a bare
            leaf spec (default ``("agents", "action")``).

    Examples:
        >>> import torch
        >>> from flock_torchrl.envs import FlockingEnv
        >>> from flock_torchrl.policies import RandomPolicy
        >>> env = FlockingEnv(num_envs=2, scenario="free", seed=0)
        >>> policy = RandomPolicy(env.full_action_spec, generator=torch.Generator().manual_seed(0))
        >>> td = env.rollout(5, policy)
        >>> bool(td["agents", "action"].abs().max() <= env.config.max_force)
        True
    """

    def __init__(
        self,
        action_spec: TensorSpec,
        generator: torch.Generator | None = None,
        action_key: NestedKey | None = None,
    ) -> None:
        super().__init__()
        if generator is not None and not isinstance(generator, torch.Generator):
            raise TypeError(f"generator must be a torch.Generator or None, got {type(generator).__name__}")
        self.action_key, self.spec = _leaf_action(action_spec, action_key)
        self.generator = generator
        self.in_keys = []
        self.out_keys = [self.action_key]

    def sample(self, batch_size: torch.Size | tuple[int, ...] = ()) -> torch.Tensor:
        """One action tensor uniform in ``[low, high]``, shaped for a tensordict of ``batch_size``.

        The spec's leading dims broadcast against ``batch_size`` (a spec built for 1 env serves a batch of
        64), and the remaining dims are the action's own: shape ``batch_size + spec.shape[len(batch_size):]``.
        """
        low, high = self.spec.space.low, self.spec.space.high
        batch = tuple(batch_size)
        wanted = batch + tuple(self.spec.shape[len(batch):])
        try:
            shape = torch.broadcast_shapes(tuple(self.spec.shape), wanted)
        except RuntimeError:
            raise ValueError(
                f"tensordict batch size {list(batch)} does not fit the action spec shape {list(self.spec.shape)}"
            ) from None
        device = self.generator.device if self.generator is not None else torch.device("cpu")
        u = torch.rand(shape, generator=self.generator, device=device, dtype=low.dtype).to(low.device)
        return low + (high - low) * u

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.action_key, self.sample(tensordict.batch_size))
        return tensordict
