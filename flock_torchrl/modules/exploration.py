"""Additive Gaussian exploration noise with an exactly linear annealing schedule."""

from __future__ import annotations

import torch
from tensordict.utils import NestedKey
from torchrl.data import TensorSpec
from torchrl.modules import AdditiveGaussianModule

__all__ = ["AnnealedGaussianNoise"]


class AnnealedGaussianNoise(AdditiveGaussianModule):
    """TorchRL's :class:`~torchrl.modules.AdditiveGaussianModule` with an exact, O(1) linear schedule.

    ``sigma = sigma_init + (sigma_end - sigma_init) * min(steps / annealing_num_steps, 1)``, where ``steps`` is
    the number of frames passed to :meth:`step` so far (kept in the ``step_count`` buffer, so that
    ``state_dict`` / ``load_state_dict`` resume the schedule). Noise ``sigma * N(mean, std)`` is added only
    under the ``RANDOM`` (or unset) exploration type, and the result is projected (clamped) onto the action
    spec, as in the parent class.

    Why not the parent's ``step``: it subtracts ``(sigma_init - sigma_end) / annealing_num_steps`` in float32
    once per frame, in a Python loop. Over the ~3.6 M frames of a paper run the decrement (2.5e-7) is a few
    ulps of sigma, so rounding biases the schedule (sigma 0.571 instead of 0.55 halfway), and a call with
    ``frames=1024`` runs 1024 tensor ops.

    Args:
        spec: the action spec (a bounded leaf spec, or a ``Composite`` holding it under ``action_key``).
        sigma_init: initial noise scale.
        sigma_end: final noise scale (``<= sigma_init``).
        annealing_num_steps: frames over which sigma goes from ``sigma_init`` to ``sigma_end``.
        mean: mean of the unit noise. std: standard deviation of the unit noise.

    Keyword Args:
        action_key: where the action is read and written.
        device: device of the buffers.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from flock_torchrl.modules import AnnealedGaussianNoise
        >>> noise = AnnealedGaussianNoise(Bounded(-1.0, 1.0, shape=(3, 2)), sigma_init=1.0, sigma_end=0.1,
        ...                               annealing_num_steps=100, action_key=("agents", "action"))
        >>> noise.step(50)
        >>> round(float(noise.sigma), 4)
        0.55
        >>> td = noise(TensorDict({("agents", "action"): torch.zeros(4, 3, 2)}, [4]))
        >>> bool(td["agents", "action"].abs().max() <= 1)
        True
    """

    def __init__(
        self,
        spec: TensorSpec | None = None,
        sigma_init: float = 1.0,
        sigma_end: float = 0.1,
        annealing_num_steps: int = 1000,
        mean: float = 0.0,
        std: float = 1.0,
        *,
        action_key: NestedKey = ("agents", "action"),
        device: torch.device | str | None = None,
    ) -> None:
        if not isinstance(annealing_num_steps, int) or annealing_num_steps < 1:
            raise ValueError(f"annealing_num_steps must be a positive int, got {annealing_num_steps!r}")
        if sigma_end < 0 or sigma_init < 0:
            raise ValueError(f"sigma_init and sigma_end must be non-negative, got {sigma_init!r}, {sigma_end!r}")
        if sigma_end > sigma_init:
            raise ValueError(f"sigma_end ({sigma_end!r}) must not exceed sigma_init ({sigma_init!r})")
        super().__init__(
            spec,
            sigma_init=float(sigma_init),
            sigma_end=float(sigma_end),
            annealing_num_steps=annealing_num_steps,
            mean=mean,
            std=std,
            action_key=action_key,
            device=device,
        )
        self.register_buffer("step_count", torch.zeros((), dtype=torch.int64, device=device))

    def step(self, frames: int = 1) -> None:
        """Advances the schedule by ``frames`` environment frames."""
        if not isinstance(frames, int) or frames < 0:
            raise ValueError(f"frames must be a non-negative int, got {frames!r}")
        self.step_count.add_(frames)
        self._update_sigma()

    def _update_sigma(self) -> None:
        progress = min(int(self.step_count) / self.annealing_num_steps, 1.0)
        sigma = self.sigma_init + (self.sigma_end - self.sigma_init) * progress
        self.sigma.copy_(sigma)
