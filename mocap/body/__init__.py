"""The character model: anny mesh, 39-DoF skeleton, batched skinning and Jacobian."""

from mocap.body.kinematics import lbs, rodrigues, so3_exp, so3_left_jacobian
from mocap.body.model import BodyModel, BodyOutput, merge_weights
from mocap.body.partition import DEFAULT_PARTITION, particle_count, resolve_partition
from mocap.body.skeleton import (
    COCO17_NAMES,
    DOF_NAMES,
    JOINT_NAMES,
    NUM_DOFS,
    SEGMENT_NAMES,
    Skeleton,
    dof_index,
)

__all__ = [
    "BodyModel", "BodyOutput", "merge_weights", "lbs", "rodrigues", "so3_exp",
    "so3_left_jacobian", "DEFAULT_PARTITION", "particle_count", "resolve_partition",
    "COCO17_NAMES", "DOF_NAMES", "JOINT_NAMES", "NUM_DOFS", "SEGMENT_NAMES", "Skeleton",
    "dof_index",
]
