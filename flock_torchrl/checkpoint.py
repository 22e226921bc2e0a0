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

from flock_torchrl.files import WriteFailedError, write_atomically

logger = logging.getLogger(__name__)

FORMAT = "flock_torchrl.checkpoint"
VERSION = 2
# Keys whose default changed since a format version, with the value that version's checkpoints were trained with
# when their config lacks the key. Version 1 predates obstacle_order and always had the index layout.
V1_ENV_DEFAULTS = {"obstacle_order": "index"}
# Algorithm keys whose default changed since they were added, with the value every earlier run trained with:
# a config without the key (a checkpoint from before it) gets that value, whatever its format version, so that it
# resumes (and reproduces) as it ran. update_mode: batched became the default in format version 2's lifetime.
ALGORITHM_DEFAULTS_BEFORE = {"update_mode": "sequential"}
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
        >>> payload_digest({"w": torch.from_numpy(np.empty(0))}) == payload_digest({"w": torch.zeros(0, dtype=torch.float64)})
        True
    """
    digest = hashlib.sha256()
    _feed(digest, {key: value for key, value in payload.items() if key != CHECKSUM_KEY})
    return digest.hexdigest()


def _feed(digest: Any, value: Any) -> None:
    if isinstance(value, torch.Tensor):
        flat = value.detach().to("cpu").contiguous().reshape(-1)
        digest.update(f"T{flat.dtype}{tuple(value.shape)};".encode())
        if flat.numel():  # an empty tensor has no bytes (and may carry a stride that view() refuses)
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
    if payload.get("version") not in (1, VERSION):  # before the digest: a newer format is not damage
        raise CheckpointError(f"checkpoint {str(path)!r} has version {payload.get('version')!r}; expected {VERSION}")
    _check_digest(payload, path)
    return migrate(payload)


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
    """A payload brought to the current format; ``payload`` itself is not modified.

    Configs may lack keys whose default has changed since: version 1's env keys (``V1_ENV_DEFAULTS``) and, in any
    version, the algorithm keys of ``ALGORITHM_DEFAULTS_BEFORE`` are filled with the value the run had, so that the
    policy flies in the env it was trained in and a resume continues the same run. Version 1's rank-sampler flag
    ``exact: false`` (which ``rerank_every`` alone now expresses) is dropped.

    Examples:
        >>> migrate({"version": 1, "config": {"env": {"scenario": "static"}}})["config"]["env"]["obstacle_order"]
        'index'
        >>> migrate({"version": 2, "config": {"algorithm": {"name": "maddpg"}}})["config"]["algorithm"]["update_mode"]
        'sequential'
    """
    config = dict(payload.get("config") or {})
    algorithm = config.get("algorithm")
    missing = algorithm is not None and any(key not in algorithm for key in ALGORITHM_DEFAULTS_BEFORE)
    if missing:
        config["algorithm"] = {**ALGORITHM_DEFAULTS_BEFORE, **dict(algorithm)}
    if payload.get("version") != 1:
        return {**payload, "config": config} if missing else payload  # a current payload comes back as it is
    if "env" in config:
        config["env"] = {**V1_ENV_DEFAULTS, **dict(config["env"])}
    sampler = dict((config.get("replay") or {}).get("sampler") or {})
    if sampler.get("exact") is False:  # the rank sampler's old lazy flag: rerank_every alone says it now
        sampler.pop("exact")
        config["replay"] = {**config["replay"], "sampler": sampler}
    return {**payload, "config": config, "version": 2}
