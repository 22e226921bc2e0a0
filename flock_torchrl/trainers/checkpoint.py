"""Checkpoints: written atomically, read with ``torch.load(weights_only=True)``, checked before use.

Every checkpoint carries a SHA-256 digest of its payload (:func:`payload_digest`: every tensor's dtype, shape and
bytes and every other value, in key order); :func:`load_checkpoint` recomputes it and refuses a file whose payload
no longer matches (bit rot, a truncated copy, an edited file), naming the file. Checkpoints written before digests
existed load with a warning that their integrity cannot be checked.
"""
from __future__ import annotations

import hashlib
import logging
import pickle
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import PrioritizedSampler

from flock_torchrl.files import WriteFailedError, write_atomically

logger = logging.getLogger(__name__)

FORMAT = "flock_torchrl.checkpoint"
VERSION = 2
# Keys whose default changed since a format version, with the value that version's checkpoints were trained with
# when their config lacks the key. Version 1 predates obstacle_order and always had the index layout.
V1_ENV_DEFAULTS = {"obstacle_order": "index"}
CHECKSUM_KEY = "checksum"  # {"algorithm": "sha256", "digest": hex} of everything else in the payload


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, corrupt, foreign or incompatible with the requested run."""


def save_checkpoint(payload: dict[str, Any], path: str | Path) -> Path:
    """Writes ``payload`` to ``path`` atomically, with its digest: a crash mid-write leaves the previous file intact.

    The payload goes to ``.<name>.tmp`` next to ``path``, is flushed to disk, then renamed over ``path``. A
    failed write (read-only directory, full disk) removes the temporary file, keeps the previous ``path`` and
    raises :class:`CheckpointError` naming the path and the reason (for a full disk, the space needed and free).

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     path = save_checkpoint({"counters": {"episodes": 3}}, Path(d) / "last.pt")
        ...     load_checkpoint(path)["counters"]
        {'episodes': 3}
    """
    body = {"format": FORMAT, "version": VERSION, **{k: v for k, v in payload.items() if k != CHECKSUM_KEY}}
    body[CHECKSUM_KEY] = {"algorithm": "sha256", "digest": payload_digest(body)}
    try:
        return write_atomically(path, lambda handle: torch.save(body, handle), size_hint=_payload_bytes(body),
                                what="checkpoint")
    except WriteFailedError as error:
        raise CheckpointError(str(error)) from None


def payload_digest(payload: Mapping[str, Any]) -> str:
    """The SHA-256 hex digest of a checkpoint payload, its ``checksum`` entry left out.

    Tensors count by dtype, shape and bytes (on any device), containers by their keys in order, other values by
    type and ``repr``: the digest of a payload and of its ``torch.load`` round trip agree.

    Examples:
        >>> a = payload_digest({"w": torch.ones(2), "n": 1})
        >>> a == payload_digest({"n": 1, "w": torch.ones(2)}), a == payload_digest({"w": torch.ones(2), "n": 2})
        (True, False)
    """
    digest = hashlib.sha256()
    _feed(digest, {key: value for key, value in payload.items() if key != CHECKSUM_KEY})
    return digest.hexdigest()


def _feed(digest: Any, value: Any) -> None:
    if isinstance(value, torch.Tensor):
        flat = value.detach().to("cpu").contiguous().reshape(-1)
        digest.update(f"T{flat.dtype}{tuple(value.shape)};".encode())
        digest.update(flat.view(torch.uint8).numpy())
    elif isinstance(value, np.ndarray):
        digest.update(f"A{value.dtype}{value.shape};".encode())
        digest.update(np.ascontiguousarray(value).view(np.uint8))
    elif isinstance(value, Mapping):
        items = sorted(value.items(), key=lambda item: (type(item[0]).__name__, str(item[0])))
        digest.update(f"D{len(items)};".encode())
        for key, item in items:
            digest.update(f"{type(key).__name__}:{key!r};".encode())
            _feed(digest, item)
    elif isinstance(value, (list, tuple)):
        digest.update(f"L{len(value)};".encode())
        for item in value:
            _feed(digest, item)
    else:
        digest.update(f"{type(value).__name__}:{value!r};".encode())


def _payload_bytes(value: Any) -> int:
    """The bytes of a payload's tensors: about the size of its file, named when the disk is full."""
    if isinstance(value, torch.Tensor):
        return value.numel() * value.element_size()
    if isinstance(value, Mapping):
        return sum(_payload_bytes(item) for item in value.values())
    if isinstance(value, (list, tuple)):
        return sum(_payload_bytes(item) for item in value)
    return 0


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Reads a checkpoint written by :func:`save_checkpoint`; raises :class:`CheckpointError` with the reason."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError, OSError) as error:
        reason = (str(error).strip().splitlines() or [type(error).__name__])[0][:200]  # torch's are paragraphs
        if "Weights only load failed" in reason:  # torch's advice (weights_only=False) would run the file's code
            reason = "its index holds what a weights-only load refuses (damaged, or not written by flock_torchrl)"
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupt or not a torch file: {reason}") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{str(path)!r} is not a flock_torchrl checkpoint (no '{FORMAT}' format tag)")
    _check_digest(payload, path)
    payload = migrate(payload)
    if payload.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {str(path)!r} has version {payload.get('version')!r}; expected {VERSION}")
    return payload


def _check_digest(payload: dict[str, Any], path: Path) -> None:
    recorded = payload.get(CHECKSUM_KEY)
    if recorded is None:
        logger.warning("checkpoint %s carries no checksum (written before checksums existed): its integrity "
                       "cannot be checked", path)
        return
    if not isinstance(recorded, Mapping) or recorded.get("algorithm") != "sha256":
        raise CheckpointError(f"checkpoint {str(path)!r} has an unreadable checksum entry {recorded!r}")
    if payload_digest(payload) != recorded.get("digest"):
        raise CheckpointError(f"checkpoint {str(path)!r} is damaged: its contents do not match the checksum it "
                              "was written with (bit rot, a truncated copy or an edit); use another copy")


def migrate(payload: dict[str, Any]) -> dict[str, Any]:
    """A format-version-1 payload brought to the current version; other versions are returned as they are.

    Version 1 configs may lack keys whose default has changed since (``V1_ENV_DEFAULTS``): they are filled with
    the value that version ran with, so that the policy flies in the env it was trained in, and the rank sampler's
    ``exact: false`` (a flag that ``rerank_every`` alone now expresses) is dropped. ``payload`` itself is not
    modified.

    Examples:
        >>> migrate({"version": 1, "config": {"env": {"scenario": "static"}}})["config"]["env"]["obstacle_order"]
        'index'
    """
    if payload.get("version") != 1:
        return payload
    config = dict(payload.get("config") or {})
    if "env" in config:
        config["env"] = {**V1_ENV_DEFAULTS, **dict(config["env"])}
    sampler = dict((config.get("replay") or {}).get("sampler") or {})
    if sampler.get("exact") is False:  # the rank sampler's old lazy flag: rerank_every alone says it now
        sampler.pop("exact")
        config["replay"] = {**config["replay"], "sampler": sampler}
    return {**payload, "config": config, "version": 2}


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
