"""Synchronization: the flash in every video -> per-camera frame offsets (``TAKE/sync.json``),
and putting videos of one take on one constant-rate timeline (:mod:`mocap.sync.timeline`)."""

from mocap.take import take_videos

from .flash import Flash, brightness, detect_flash
from .offsets import DEFAULT_LEAD, SyncResult, flash_offsets, parse_offsets, write_sync

__all__ = ["DEFAULT_LEAD", "Flash", "SyncResult", "brightness", "detect_flash", "flash_offsets", "parse_offsets",
           "take_videos", "write_sync"]
