"""Motion: BVH files, clips on the CMU MotionBuilder skeleton, resampling and extension, driving
the true anny actor, fitting the tracker's 39 DoFs to it, and writing 39-DoF motions as BVH."""

from pathlib import Path

from mocap.motion.bvh import BVH, format_bvh, parse_bvh, read_bvh, write_bvh
from mocap.motion.clip import BVH_TO_WORLD, CMU_UNIT, Clip, clip_from_bvh, load_clip
from mocap.motion.extend import extend
from mocap.motion.export import pose_bvh, read_pose_bvh_joints, write_pose_bvh
from mocap.motion.names import CMU_JOINTS, canonical_names
from mocap.motion.resample import resample

#: The built-in walk (an excerpt of CMU 02_02, see data/README.md).
DEFAULT_MOTION = Path(__file__).resolve().parent / "data" / "default_walk.bvh"

__all__ = [
    "BVH", "BVH_TO_WORLD", "CMU_JOINTS", "CMU_UNIT", "Clip", "DEFAULT_MOTION", "canonical_names",
    "clip_from_bvh", "extend", "format_bvh", "load_clip", "parse_bvh", "pose_bvh", "read_bvh",
    "read_pose_bvh_joints", "resample", "write_bvh", "write_pose_bvh",
]
