"""``OUT/checkpoint.pt``: the tracker's state every k frames, so ``--resume`` loses no frame.

The file is written to a temporary name and renamed into place (``os.replace`` is atomic), so a
crash or Ctrl-C during a save leaves the previous checkpoint intact. It records a hash of the
resolved config and the config itself: resuming with another config would mix two runs, so
:func:`load_checkpoint` refuses and says in one line which settings differ.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mocap.errors import ConfigError, InputError

FORMAT = 1


def flatten_config(config: Any) -> dict[str, Any]:
    """A config (dataclass, dict or None) as {dotted.key: JSON-able value}."""
    if config is None:
        return {}
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        from mocap.config import to_dict

        config = to_dict(config)
    if not isinstance(config, dict):
        raise ConfigError(f"a config must be a dataclass or a dict, got {type(config).__name__}")
    out: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict) and value:
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            # Round-trip through JSON so tuples/lists and numbers compare as they were saved.
            out[prefix] = json.loads(json.dumps(value, default=str))

    for k, v in config.items():
        walk(str(k), v)
    return out


def config_hash(config: Any) -> str:
    """16 hex digits identifying a resolved config (key order does not matter).

    Flattening is idempotent, so a config and its :func:`flatten_config` hash the same.
    """
    text = json.dumps(flatten_config(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def config_differences(saved: dict[str, Any], current: dict[str, Any], limit: int = 3) -> str:
    """One line naming the first differing settings: ``key: saved -> current``."""
    keys = sorted(set(saved) | set(current))
    diffs = [k for k in keys if saved.get(k, "<unset>") != current.get(k, "<unset>")]
    parts = [f"{k}: {saved.get(k, '<unset>')!r} -> {current.get(k, '<unset>')!r}" for k in diffs[:limit]]
    more = f" (+{len(diffs) - limit} more)" if len(diffs) > limit else ""
    return "; ".join(parts) + more


def _plain(value: Any, where: str) -> Any:
    """Only types torch.load(weights_only=True) reads back: numpy becomes tensors / numbers."""
    if isinstance(value, torch.Tensor):
        return value.detach().cpu()
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(v, where) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v, where) for k, v in value.items()}
    raise InputError(f"checkpoint: {where} holds a {type(value).__name__}, which cannot be saved")


@dataclass
class TrackerState:
    """What the tracker needs to continue after the last finished frame.

    frame_index: timeline frames finished, in order; poses: (n, 39) their poses;
    info: one dict per finished frame (energies, seconds...); rng_state: the sampler's
    ``torch.Generator.get_state()`` after the last finished frame; extra: anything else
    (tensors, numbers, strings, lists and dicts of them, e.g. the particle set).
    """

    frame_index: list[int] = field(default_factory=list)
    poses: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 39))
    info: list[dict] = field(default_factory=list)
    rng_state: torch.Tensor | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def frames_done(self) -> int:
        return len(self.frame_index)


class Checkpoint:
    """Saves the tracker's state to ``path`` every ``every`` finished frames.

    The state is a :class:`TrackerState`, or any plain mapping (tensors, numbers, strings,
    lists and dicts of them), which :meth:`load` gives back as a dict.

    Example::

        ckpt = Checkpoint(out / "checkpoint.pt", cfg, every=10)
        state = ckpt.load() if resume else None   # None when there is none yet
        ...
        ckpt.maybe_save(state)                    # after each finished frame
        ckpt.save(state)                          # at the end (or on Ctrl-C)
    """

    def __init__(self, path: str | os.PathLike, config: Any = None, every: int = 10) -> None:
        if int(every) < 1:
            raise ConfigError(f"checkpoint interval must be at least 1 frame, got {every}")
        self.path = Path(path)
        self.config = flatten_config(config)
        self.hash = config_hash(config)
        self.every = int(every)
        self._saved_at = -1

    def due(self, frames_done: int) -> bool:
        """Whether ``frames_done`` reaches the next multiple of ``every`` not saved yet."""
        n = int(frames_done)
        return n > 0 and n != self._saved_at and n % self.every == 0

    def maybe_save(self, state: TrackerState | Mapping, frames_done: int | None = None) -> bool:
        """Save if :meth:`due`; returns whether it saved.

        frames_done: finished frames (default ``state.frames_done``; needed for a mapping).
        """
        if frames_done is None:
            if not isinstance(state, TrackerState):
                raise InputError("checkpoint: give frames_done when the state is a mapping")
            frames_done = state.frames_done
        if self.due(frames_done):
            self.save(state)
            self._saved_at = int(frames_done)
            return True
        return False

    def save(self, state: TrackerState | Mapping) -> Path:
        """Write the state atomically (temporary file, fsync, rename)."""
        payload: dict[str, Any] = {"format": FORMAT, "config_hash": self.hash, "config": self.config}
        if isinstance(state, TrackerState):
            if state.poses.shape[0] != state.frames_done:
                raise InputError(
                    f"checkpoint: {state.poses.shape[0]} poses for {state.frames_done} finished frames"
                )
            payload["kind"] = "tracker_state"
            payload["state"] = {
                "frame_index": [int(f) for f in state.frame_index],
                "poses": state.poses.detach().cpu(),
                "info": _plain(list(state.info), "info"),
                "rng_state": None if state.rng_state is None else state.rng_state.detach().cpu(),
                "extra": _plain(dict(state.extra), "extra"),
            }
            self._saved_at = state.frames_done
        elif isinstance(state, Mapping):
            payload["kind"] = "dict"
            payload["state"] = _plain(dict(state), "the state")
        else:
            raise InputError(f"checkpoint: cannot save a {type(state).__name__}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        return self.path

    def load(self) -> TrackerState | dict | None:
        """The saved state, or None when there is no checkpoint (see :func:`load_checkpoint`)."""
        if not self.path.exists():
            return None
        state = load_checkpoint(self.path, self.config)
        if isinstance(state, TrackerState):
            self._saved_at = state.frames_done
        return state

    def remove(self) -> None:
        """Delete the checkpoint (after the result is written)."""
        self.path.unlink(missing_ok=True)


def load_checkpoint(path: str | os.PathLike, config: Any = None) -> TrackerState | dict:
    """Read a checkpoint made with the same config (a TrackerState, or the dict that was saved).

    Raises:
        InputError: no file, or not a checkpoint.
        ConfigError: made with another config; the message names the first differences.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no checkpoint to resume from")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises various types for a truncated or foreign file
        raise InputError(f"{path}: not a readable checkpoint ({type(e).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise InputError(f"{path}: not a checkpoint of this version")
    current = flatten_config(config)
    if payload["config_hash"] != config_hash(current):
        raise ConfigError(
            f"{path} was made with another config ({config_differences(payload['config'], current)}); "
            "resume with the same config or start afresh"
        )
    state = payload["state"]
    if payload.get("kind") == "dict":
        return state
    return TrackerState(
        frame_index=list(state["frame_index"]),
        poses=state["poses"],
        info=list(state["info"]),
        rng_state=state["rng_state"],
        extra=state["extra"],
    )
