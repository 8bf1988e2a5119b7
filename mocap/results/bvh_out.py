"""``OUT/motion.bvh``: the tracked 39-DoF motion as a BVH file (centimetres, Y up).

One BVH joint per rigid segment of the skeleton, at the joint where the segment starts; end
sites at the segment ends of the leaves. Each segment's world rotation R_s (from the body
model) gives its local rotation R_parent^T R_s, so BVH forward kinematics reproduces the model's
joint positions exactly. World (z up, metres) maps to BVH (Y up, cm) by the inverse of
:data:`mocap.motion.clip.BVH_TO_WORLD`, applied to offsets and positions and by conjugation to
rotations. Written with the generic writer of :mod:`mocap.motion.bvh`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from mocap.body.skeleton import JOINTS, SEGMENT_END, SEGMENTS
from mocap.errors import InputError
from mocap.motion.bvh import BVH, euler_from_matrix, write_bvh
from mocap.motion.clip import BVH_TO_WORLD

WORLD_TO_BVH = BVH_TO_WORLD.T
CM = 100.0
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
JOINT_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")  # L = Rz @ Ry @ Rx


@torch.no_grad()
def skeleton_bvh(model, poses, fps: float, chunk: int = 256) -> BVH:
    """The BVH of poses (T, 39) of a :class:`~mocap.body.BodyModel` at ``fps``."""
    pose = torch.as_tensor(poses, dtype=model.dtype, device=model.device)
    if pose.dim() != 2 or pose.shape[0] == 0:
        raise InputError(f"poses must have shape (T, 39) with T > 0, got {tuple(pose.shape)}")
    if not fps > 0:
        raise InputError(f"BVH frame rate must be positive, got {fps}")
    Rs = []
    ts = []
    for s in range(0, pose.shape[0], chunk):
        out = model(pose[s : s + chunk])
        Rs.append(out.segment_R.double().cpu())
        ts.append(out.segment_t.double().cpu())
    R = torch.cat(Rs).numpy()  # (T, S, 3, 3)
    t = torch.cat(ts).numpy()  # (T, S, 3)

    point = {j[2]: model.skeleton.joint_points[i].double().cpu().numpy() for i, j in enumerate(JOINTS)}
    seg_index = {s[0]: i for i, s in enumerate(SEGMENTS)}
    names = [s[0] for s in SEGMENTS]
    parents = np.array([seg_index[s[1]] if s[1] is not None else -1 for s in SEGMENTS])
    start = np.stack([point[s[3]] for s in SEGMENTS])  # (S, 3) rest joint centres
    offsets = np.where((parents >= 0)[:, None], start - start[np.maximum(parents, 0)], start)
    has_child = set(parents[parents >= 0].tolist())
    end_sites = {
        i: CM * WORLD_TO_BVH @ (point[SEGMENT_END[n]] - start[i])
        for i, n in enumerate(names)
        if i not in has_child
    }

    # Local rotations in BVH axes: M (R_p^T R_s) M^T, the root's M R_0 M^T.
    R_parent = np.where((parents >= 0)[None, :, None, None], R[:, np.maximum(parents, 0)], np.eye(3))
    local = WORLD_TO_BVH @ (np.swapaxes(R_parent, -1, -2) @ R) @ WORLD_TO_BVH.T
    angles = euler_from_matrix(local, "ZYX")  # (T, S, 3) degrees in channel order
    root_pos = (R[:, 0] @ start[0][:, None])[..., 0] + t[:, 0]  # (T, 3) world
    root_pos = CM * root_pos @ WORLD_TO_BVH.T
    values = np.concatenate([root_pos, angles.reshape(angles.shape[0], -1)], axis=1)
    return BVH(
        names=names,
        parents=parents,
        offsets=CM * offsets @ WORLD_TO_BVH.T,
        channels=[ROOT_CHANNELS] + [JOINT_CHANNELS] * (len(names) - 1),
        end_sites=end_sites,
        frame_time=1.0 / float(fps),
        values=values,
    )


def write_motion_bvh(path: str | os.PathLike, model, poses, fps: float) -> Path:
    """Write OUT/motion.bvh for tracked poses (T, 39) (atomically)."""
    return write_bvh(path, skeleton_bvh(model, poses, fps))
