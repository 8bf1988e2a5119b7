"""``OUT/motion.bvh``: the tracked 39-DoF motion as a BVH file (centimetres, Y up).

The result folder's entry point; the conversion itself is :mod:`mocap.motion.export` (one BVH
joint per joint centre, named like the result's joints, exact forward kinematics).
"""

from __future__ import annotations

import os
from pathlib import Path


def write_motion_bvh(path: str | os.PathLike, model, poses, fps: float) -> Path:
    """Write OUT/motion.bvh for tracked poses (T, 39) of ``model`` at ``fps`` (atomically)."""
    from mocap.motion.export import write_pose_bvh

    return write_pose_bvh(path, model, poses, fps)
