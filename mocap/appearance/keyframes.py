"""Key frames: where the appearance models are built (paper section 3.2), 1 to 5 per take."""

from __future__ import annotations

import dataclasses

from mocap.appearance.images import cfg_field
from mocap.errors import ConfigError, InputError

__all__ = ["KeyFrameConfig", "nearest_key_frame", "select_key_frames"]

MAX_KEY_FRAMES = 5


@dataclasses.dataclass
class KeyFrameConfig:
    """Choice of the key frames."""

    count: int = cfg_field(3, "key frames spread uniformly over the take (1 to 5)", "chosen")
    frames: list[int] = cfg_field([], "explicit key frame indices; overrides count when not empty", "chosen")


def select_key_frames(n_frames: int, config: KeyFrameConfig | None = None) -> list[int]:
    """Sorted key frame indices in [0, n_frames): the listed ones, or ``count`` uniform ones
    (the centres of ``count`` equal parts of the take)."""
    cfg = config or KeyFrameConfig()
    if n_frames < 1:
        raise InputError(f"a take needs at least one frame to choose key frames from, got {n_frames}")
    if cfg.frames:
        frames = sorted(set(int(f) for f in cfg.frames))
        if len(frames) > MAX_KEY_FRAMES:
            raise ConfigError(f"at most {MAX_KEY_FRAMES} key frames, got {len(frames)}")
        bad = [f for f in frames if not 0 <= f < n_frames]
        if bad:
            raise ConfigError(f"key frame {bad[0]} is outside the take's {n_frames} frames")
        return frames
    if not 1 <= cfg.count <= MAX_KEY_FRAMES:
        raise ConfigError(f"key frame count must be in [1, {MAX_KEY_FRAMES}], got {cfg.count}")
    count = min(cfg.count, n_frames)
    return sorted(set(int((i + 0.5) * n_frames / count) for i in range(count)))


def nearest_key_frame(t: int, key_frames: list[int]) -> int:
    """arg min over key frames gamma of |gamma - t| (the earlier one on a tie)."""
    if not key_frames:
        raise InputError("no key frames to choose from")
    return min(sorted(key_frames), key=lambda g: abs(g - t))
