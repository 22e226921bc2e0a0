"""Builders: the one place where a composed config becomes objects (config -> builders -> objects)."""
from __future__ import annotations

from typing import Any

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn
from torchrl.data import TensorDictReplayBuffer, TensorSpec
from torchrl.data.replay_buffers.scheduler import LinearScheduler

from flock_torchrl.config.validate import SET_MODELS, model_name
from flock_torchrl.envs import FlockingConfig, FlockingEnv
from flock_torchrl.modules import AnnealedGaussianNoise, make_maddpg_actor, make_maddpg_critic
from flock_torchrl.modules.local_critic import make_local_critic
from flock_torchrl.modules.set_networks import make_set_actor, make_set_critic
from flock_torchrl.objectives import BatchedMADDPGUpdate, JointSharedUpdate, MADDPGLoss, MADDPGOptimizers
from flock_torchrl.replay import GatherTensorStorage

ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}

# Keys a transition keeps in the replay buffer: what the loss reads, nothing of the true state or info.
TRANSITION_KEYS = [
    ("agents", "observation"),
    ("agents", "action"),
    ("next", "agents", "observation"),
    ("next", "agents", "reward"),
    ("next", "terminated"),
    ("next", "truncated"),
    ("next", "done"),
]


def flocking_config(env_cfg: DictConfig) -> FlockingConfig:
    """The simulator's config from the ``env`` group (``num_envs`` is the batch size, not a simulator field).

    Keys the group lacks (a checkpoint's config older than the key) take ``FlockingConfig``'s defaults; those
    whose default changed since are filled by :func:`flock_torchrl.checkpoint.migrate` on load.

    Examples:
        >>> flocking_config(OmegaConf.create({"scenario": "free", "num_envs": 8})).num_obstacles
        0
    """
    values: dict[str, Any] = OmegaConf.to_container(env_cfg, resolve=True)  # type: ignore[assignment]
    values.pop("num_envs", None)
    return FlockingConfig.from_dict(values, prefix="env.")


def make_env(env_cfg: DictConfig, *, num_envs: int, seed: int, device: str) -> FlockingEnv:
    return FlockingEnv(num_envs=num_envs, seed=seed, device=device, config=flocking_config(env_cfg))


def _activation(name: str) -> type[nn.Module]:
    if name not in ACTIVATIONS:
        raise ValueError(f"model activation {name!r} is not one of {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]


def make_loss(cfg: DictConfig, env: FlockingEnv) -> MADDPGLoss:
    """Actors, centralized critics and the MADDPG loss (with target networks) for ``env``'s specs.

    ``model.name`` picks the networks: ``mlp`` (per-robot MLPs, shared with ``algorithm.parameter_sharing``) or
    ``deepsets`` (one set actor and one pooled critic for every robot, whatever their number) or ``local`` (the set
    actor on the local observation and a critic over each robot's nearest robots: a cost per robot that does not
    grow with N).
    """
    action_spec = env.full_action_spec["agents", "action"]
    action_spec = action_spec[0] if action_spec.ndim > 2 else action_spec
    n_agents = action_spec.shape[-2]
    if model_name(cfg) in SET_MODELS:
        actor, critic = _set_networks(cfg, env, action_spec)
    else:
        actor, critic = _mlp_networks(cfg, env, action_spec)
    return MADDPGLoss(actor, critic, gamma=cfg.algorithm.gamma, actor_regularization=cfg.algorithm.actor_regularization,
                      n_agents=n_agents)


def _mlp_networks(cfg: DictConfig, env: FlockingEnv, action_spec: TensorSpec) -> tuple[nn.Module, nn.Module]:
    """The paper's networks: an MLP per robot over its flat observation, and a centralized critic MLP per robot."""
    obs_dim = env.observation_spec["agents", "observation"].shape[-1]
    n_agents, action_dim = action_spec.shape[-2:]
    sharing = cfg.algorithm.parameter_sharing
    actor = make_maddpg_actor(
        action_spec, obs_dim, share_params=sharing,
        depth=cfg.model.actor.depth, num_cells=cfg.model.actor.num_cells,
        activation_class=_activation(cfg.model.actor.activation), device=env.device,
    )
    critic = make_maddpg_critic(
        n_agents, obs_dim, action_dim, share_params=sharing,
        depth=cfg.model.critic.depth, num_cells=cfg.model.critic.num_cells,
        activation_class=_activation(cfg.model.critic.activation), device=env.device,
    )
    return actor, critic


def _set_networks(cfg: DictConfig, env: FlockingEnv, action_spec: TensorSpec) -> tuple[nn.Module, nn.Module]:
    """One permutation-invariant actor and one pooled critic for all robots; neighbours within ``env.rho_c``."""
    encoder = cfg.model.set_encoder

    def widths(network: DictConfig) -> dict[str, Any]:
        return {"encoder_depth": encoder.depth, "encoder_cells": encoder.num_cells, "pooling": encoder.pooling,
                "head_depth": network.depth, "head_cells": network.num_cells,
                "activation_class": _activation(network.activation), "device": env.device}

    rho_c, slots = env.config.rho_c, env.config.observed_neighbours
    actor = make_set_actor(action_spec, rho_c=rho_c, neighbour_slots=slots, **widths(cfg.model.actor))
    if model_name(cfg) == "local":
        critic = make_local_critic(action_spec.shape[-1], rho_c=rho_c, neighbours=cfg.model.critic_neighbours,
                                   neighbour_slots=slots, **widths(cfg.model.critic))
    else:
        critic = make_set_critic(action_spec.shape[-1], rho_c=rho_c, **widths(cfg.model.critic))
    return actor, critic


def make_optimizers(cfg: DictConfig, loss: MADDPGLoss) -> MADDPGOptimizers:
    return MADDPGOptimizers(
        loss, actor_lr=cfg.algorithm.actor_lr, critic_lr=cfg.algorithm.critic_lr,
        max_grad_norm=cfg.algorithm.max_grad_norm, fused=cfg.algorithm.fused_adam,
    )


def make_batched_update(cfg: DictConfig, loss: MADDPGLoss, optimizers: MADDPGOptimizers
                        ) -> BatchedMADDPGUpdate | JointSharedUpdate | None:
    """The one-pass update of all agents: ``algorithm.update_mode=batched`` (the per-robot networks stacked) or
    ``joint`` (one step of the shared set networks on every robot's rows); ``None`` for the sequential loop."""
    if cfg.algorithm.update_mode == "sequential":
        return None
    if cfg.algorithm.update_mode == "joint":
        return JointSharedUpdate(loss, optimizers)
    return BatchedMADDPGUpdate(loss, optimizers)


def make_noise(cfg: DictConfig, env: FlockingEnv) -> AnnealedGaussianNoise:
    total_transitions = cfg.train.episodes * cfg.env.max_steps
    noise = cfg.algorithm.noise
    spec = env.full_action_spec["agents", "action"]
    return AnnealedGaussianNoise(
        spec[0] if spec.ndim > 2 else spec,
        sigma_init=noise.sigma_init, sigma_end=noise.sigma_end,
        annealing_num_steps=max(1, int(noise.anneal_fraction * total_transitions)),
        action_key=("agents", "action"), device=env.device,
    )


def make_replay(cfg: DictConfig, device: str) -> TensorDictReplayBuffer:
    """The centralized buffer of joint transitions; its sampler is ``hydra.utils.instantiate(replay.sampler)``."""
    sampler = hydra.utils.instantiate(cfg.replay.sampler)
    storage = GatherTensorStorage(cfg.replay.capacity, device=device)
    return TensorDictReplayBuffer(
        storage=storage, sampler=sampler, batch_size=cfg.algorithm.batch_size, priority_key="td_error"
    )


def total_update_rounds(cfg: DictConfig) -> int:
    transitions = cfg.train.episodes * cfg.env.max_steps
    return max(1, (transitions - cfg.algorithm.learning_starts) // cfg.algorithm.update_every)


def lr_scale(cfg: DictConfig, update_rounds: int) -> float:
    """Linear decay of the learning rates from 1 to ``algorithm.lr_final_fraction`` over the run's update rounds."""
    # Not torch's LinearLR: a resume may add train.episodes, and LinearLR fixes its total_iters when it is built.
    progress = min(1.0, update_rounds / total_update_rounds(cfg))
    return 1.0 - (1.0 - cfg.algorithm.lr_final_fraction) * progress


def make_beta_scheduler(cfg: DictConfig, buffer: TensorDictReplayBuffer) -> LinearScheduler | None:
    """Anneals the sampler's ``beta`` linearly to ``replay.beta_final`` over the update rounds of the run."""
    if not cfg.replay.prioritized or cfg.replay.beta_final is None:
        return None
    return LinearScheduler(buffer, param_name="beta", final_value=cfg.replay.beta_final,
                           num_steps=total_update_rounds(cfg))


def set_threads(num_threads: int | None) -> None:
    if num_threads is not None:
        if num_threads < 1:
            raise ValueError(f"config key num_threads={num_threads!r} must be >= 1 or null")
        torch.set_num_threads(num_threads)


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    if torch.cuda.is_available():
        torch.cuda.manual_seed_all(seed)
