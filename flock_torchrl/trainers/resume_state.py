"""The pieces of a trainer's exact-resume state: replay buffer, sampler, env, tensordicts, as plain tensors.

Everything here is ``torch.load(weights_only=True)``-safe, so that a checkpoint (:mod:`flock_torchrl.checkpoint`)
holds it, and restores into freshly built objects of the same config without resetting anything.
"""
from __future__ import annotations

import logging
from dataclasses import asdict
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import PrioritizedSampler

from flock_torchrl.checkpoint import CheckpointError

logger = logging.getLogger(__name__)

# --------------------------------------------------------------------------- replay buffer
# Not ``buffer.state_dict()``: its storage is a TensorDict and a TorchRL prioritized sampler's holds C++ segment
# trees, which ``torch.load(weights_only=True)`` refuses; not ``buffer.dumps``: it writes a directory, and a
# checkpoint is one file replaced atomically. So the parts go in as plain tensors and numbers.
def replay_state(buffer: TensorDictReplayBuffer) -> dict[str, Any]:
    """The buffer's filled storage, writer cursor and sampler state, as plain tensors and numbers."""
    size = len(buffer)
    data = buffer.storage.get(torch.arange(size)) if size else None
    return {
        "size": size,
        "data": None if data is None else data.to("cpu").to_dict(),
        "writer": {key: int(value) for key, value in buffer.writer.state_dict().items()},
        "sampler": sampler_state(buffer.sampler, size),
    }


def load_replay_state(buffer: TensorDictReplayBuffer, state: dict[str, Any]) -> None:
    """Refills an empty ``buffer`` from :func:`replay_state` (storage, then sampler and writer)."""
    if state["size"]:
        data = TensorDict(state["data"], batch_size=[state["size"]])
        buffer.extend(data.to(buffer.storage.device))
    load_sampler_state(buffer.sampler, state["sampler"])
    buffer.writer.load_state_dict(state["writer"])


def _is_torchrl_prioritized(sampler: Any) -> bool:
    """TorchRL's own prioritized sampler (our ``RankBasedSampler`` is a virtual subclass with a safe state)."""
    return isinstance(sampler, PrioritizedSampler) and type(sampler).__module__.startswith("torchrl")


def sampler_state(sampler: Any, size: int) -> dict[str, Any]:
    """Weights-only-safe sampler state; a TorchRL prioritized sampler's segment trees are read out as a tensor
    of their first ``size`` leaves (the filled part of the buffer)."""
    if not _is_torchrl_prioritized(sampler):
        return {"kind": type(sampler).__name__, "state": sampler.state_dict()}
    state = sampler.state_dict()
    tree = torch.as_tensor(state["_sum_tree"][np.arange(size)]) if size else torch.zeros(0)
    value, where = state["_max_priority"]
    return {"kind": "torchrl_prioritized", "tree": tree, "beta": float(state["_beta"]),
            "max_priority": None if value is None else float(value),
            "max_index": None if where is None else int(where)}


def load_sampler_state(sampler: Any, state: dict[str, Any]) -> None:
    """Puts :func:`sampler_state` back into a freshly built sampler of the same kind."""
    kind = "torchrl_prioritized" if _is_torchrl_prioritized(sampler) else type(sampler).__name__
    if state["kind"] != kind:
        raise CheckpointError(f"checkpoint holds a {state['kind']} sampler state; this run uses {type(sampler).__name__}")
    if state["kind"] != "torchrl_prioritized":
        sampler.load_state_dict(state["state"])
        return
    full = sampler.state_dict()  # the fresh sampler's own trees and settings, its saved leaves written in
    size = state["tree"].numel()
    if size:
        index, values = np.arange(size), state["tree"].numpy()
        full["_sum_tree"][index] = values
        full["_min_tree"][index] = values
    value, where = state["max_priority"], state["max_index"]
    full["_max_priority"] = (None if value is None else torch.tensor(value),
                             None if where is None else torch.tensor(where))
    full["_beta"] = state["beta"]
    sampler.load_state_dict(full)


# --------------------------------------------------------------------------- env and tensordicts
# FlockingEnv's true state in its own (env-last) layout, restored as saved so that the next step is bit-identical.
def env_state(env: Any) -> dict[str, Any]:
    """The env's :meth:`~flock_torchrl.envs.FlockingEnv.state_dict` (its full state, without resetting)."""
    return env.state_dict()


def load_env_state(env: Any, state: dict[str, Any]) -> None:
    """Puts :func:`env_state` back into ``env`` (same batch size and config), without calling ``reset``."""
    try:
        env.load_state_dict(state)
    except ValueError as error:
        raise CheckpointError(f"checkpoint does not fit this env: {error}") from None


def tensordict_state(td: TensorDictBase) -> dict[str, Any]:
    """A TensorDict as nested plain dicts that keep every level's batch size (``weights_only``-safe).

    Examples:
        >>> td = TensorDict({"agents": TensorDict({"obs": torch.zeros(2, 3, 4)}, [2, 3])}, [2])
        >>> tensordict_from_state(tensordict_state(td))["agents"].batch_size
        torch.Size([2, 3])
    """
    entries = {key: tensordict_state(value) if is_tensor_collection(value) else value for key, value in td.items()}
    return {"batch_size": list(td.batch_size), "entries": entries}


def tensordict_from_state(state: dict[str, Any], device: str | torch.device | None = None) -> TensorDict:
    """Rebuilds the TensorDict of :func:`tensordict_state`."""
    entries = {
        key: tensordict_from_state(value, device) if isinstance(value, dict) else value
        for key, value in state["entries"].items()
    }
    return TensorDict(entries, batch_size=state["batch_size"], device=device)


# --------------------------------------------------------------------------- the trainer
def trainer_state(trainer: Any, with_buffer: bool) -> dict[str, Any]:
    """Everything :class:`~flock_torchrl.trainers.MADDPGTrainer`'s loop reads next, as a checkpoint payload.

    Besides the learned state (networks, optimizers, noise, ``beta``), the training env's full state and
    generator, the observation the loop acts on next, the torch RNG, the per-episode running sums, the
    update-round statistics not yet logged, the last evaluation and the controller reference of the quality bar.
    """
    rng = {"torch": torch.get_rng_state(), "env": trainer.env.rng.get_state()}
    if torch.device(trainer.cfg.device).type == "cuda":
        rng["cuda"] = torch.cuda.get_rng_state_all()
    return {
        "config": OmegaConf.to_container(trainer.cfg, resolve=True),
        "counters": asdict(trainer.counters),
        "loss": trainer.loss.state_dict(),
        "optimizers": trainer.optimizers.state_dict(),
        "noise": trainer.noise.state_dict(),
        "beta": float(trainer.buffer.sampler.beta) if trainer.prioritized else None,
        "rng": rng,
        "replay": replay_state(trainer.buffer) if with_buffer else None,
        "loop": {
            "env": env_state(trainer.env),
            "observation": tensordict_state(trainer.observation),
            "episode_sums": dict(trainer.episode_sums),
            "round_stats": list(trainer.round_stats),
            "last_eval": dict(trainer.last_eval),
            "reference": trainer.best_rule.reference,
        },
    }


def restore_trainer(trainer: Any, payload: dict[str, Any]) -> None:
    """Puts :func:`trainer_state` back into a freshly built trainer of the same config; never resets the env."""
    trainer.counters = type(trainer.counters)(**payload["counters"])
    trainer.counters.best_eval_score = tuple(trainer.counters.best_eval_score)
    trainer.loss.load_state_dict(payload["loss"])
    trainer.optimizers.load_state_dict(payload["optimizers"])
    trainer.noise.load_state_dict(payload["noise"])
    torch.set_rng_state(payload["rng"]["torch"].cpu())
    if "cuda" in payload["rng"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([state.cpu() for state in payload["rng"]["cuda"]])
    if payload["replay"] is not None:
        load_replay_state(trainer.buffer, payload["replay"])
    if trainer.beta_scheduler is not None:  # replayed through its public step(): a resume may re-target its length
        for _ in range(trainer.counters.update_rounds):
            trainer.beta_scheduler.step()
    if payload["beta"] is not None:
        trainer.buffer.sampler.beta = payload["beta"]
    loop = payload.get("loop")
    if loop is None:  # written before the loop state was saved: the episodes in flight restart
        logger.warning("checkpoint holds no env state; the episodes in flight are redrawn (inexact resume)")
        trainer.env.rng.set_state(payload["rng"]["env"].cpu())
        trainer.observation = trainer.env.reset()
        return
    load_env_state(trainer.env, loop["env"])
    trainer.observation = tensordict_from_state(loop["observation"], device=trainer.env.device)
    trainer.episode_sums = {key: value.to(trainer.env.device) for key, value in loop["episode_sums"].items()}
    trainer.round_stats = [stats.to(trainer.env.device) for stats in loop["round_stats"]]
    trainer.last_eval = dict(loop["last_eval"])
    trainer.best_rule.reference = None if loop["reference"] is None else dict(loop["reference"])
