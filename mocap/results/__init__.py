"""A result folder of the contract: motion.npz, motion.bvh, overlays, timing.json, checkpoints.

Names are imported lazily from their modules, so reading a motion.npz (e.g. in ``mocap eval``)
does not load the video or BVH code.
"""

from __future__ import annotations

import importlib

_WHERE = {
    "write_motion_bvh": "bvh_out",
    "Checkpoint": "checkpoint", "TrackerState": "checkpoint", "config_hash": "checkpoint",
    "flatten_config": "checkpoint", "load_checkpoint": "checkpoint",
    "MOTION_KEYS": "motion_npz", "Motion": "motion_npz", "read_motion_npz": "motion_npz",
    "save_npz_atomic": "motion_npz", "write_motion_npz": "motion_npz",
    "OverlayStyle": "overlays", "draw_overlay": "overlays", "joint_parents": "overlays",
    "write_overlays": "overlays", "write_take_overlays": "overlays",
    "StageTimer": "timing", "timing_dict": "timing", "write_json_atomic": "timing",
    "write_timing": "timing",
    "VideoWriter": "video", "read_frames": "video", "video_info": "video",
}  # fmt: skip

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(f"mocap.results.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'mocap.results' has no attribute '{name}'")
