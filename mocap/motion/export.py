"""The tracker's 39-DoF skeleton as a BVH file (``motion.bvh`` of a result): centimetres, Y up.

One BVH joint per joint centre of the skeleton, named like the result's joints
(:data:`mocap.body.skeleton.JOINT_NAMES`), with rest offsets between the rest joint centres of
the actor and three rotation channels (``Zrotation Yrotation Xrotation``) per joint; the root
also has three position channels (absolute, its OFFSET is zero). A joint's rotation is the world rotation of the segment it
carries relative to its parent joint's segment, so BVH forward kinematics reproduces the
model's joints exactly. The BVH frame is the usual one: Y up, the actor facing +Z at rest, x the
actor's left (``x_bvh = M^T x_world``, see :data:`mocap.motion.clip.BVH_TO_WORLD`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from mocap.body import BodyModel, kinematics
from mocap.body.skeleton import JOINT_NAMES, SEGMENT_NAMES
from mocap.errors import InputError
from mocap.motion.bvh import BVH, euler_from_matrix, read_bvh, write_bvh
from mocap.motion.clip import BVH_TO_WORLD

#: BVH joints: (joint name, parent joint, segment whose rotation it carries, End Site joint or None)
HIERARCHY: tuple[tuple[str, str | None, str, str | None], ...] = (
    ("pelvis", None, "pelvis", None),
    ("spine", "pelvis", "torso", None),
    ("neck", "spine", "head", None),
    ("head", "neck", "head", "head_top"),
    ("l_clavicle", "spine", "l_clavicle", None),
    ("l_shoulder", "l_clavicle", "l_upperarm", None),
    ("l_elbow", "l_shoulder", "l_forearm", None),
    ("l_wrist", "l_elbow", "l_hand", "l_hand_end"),
    ("r_clavicle", "spine", "r_clavicle", None),
    ("r_shoulder", "r_clavicle", "r_upperarm", None),
    ("r_elbow", "r_shoulder", "r_forearm", None),
    ("r_wrist", "r_elbow", "r_hand", "r_hand_end"),
    ("l_hip", "pelvis", "l_thigh", None),
    ("l_knee", "l_hip", "l_shin", None),
    ("l_ankle", "l_knee", "l_foot", "l_toe"),
    ("r_hip", "pelvis", "r_thigh", None),
    ("r_knee", "r_hip", "r_shin", None),
    ("r_ankle", "r_knee", "r_foot", "r_toe"),
)
ROT_ORDER = "ZYX"
CM = 100.0


def pose_bvh(model: BodyModel, poses: torch.Tensor, fps: float) -> BVH:
    """The BVH of a 39-DoF motion of an actor. poses (T, 39) -> BVH (cm, Y up)."""
    poses = model.check_pose(poses).double()
    if not fps > 0:
        raise InputError(f"fps must be positive, got {fps}")
    skel = model.skeleton.to(dtype=torch.float64)
    R, t, _, _ = kinematics.segment_transforms(poses, skel)  # (T, S, 3, 3), (T, S, 3)
    R, t = R.numpy(), t.numpy()
    M = BVH_TO_WORLD
    q = skel.joint_points.numpy()  # (J, 3) rest joint points, world
    jidx = {n: k for k, n in enumerate(JOINT_NAMES)}
    sidx = {n: k for k, n in enumerate(SEGMENT_NAMES)}
    names = [h[0] for h in HIERARCHY]
    parents = np.array([names.index(h[1]) if h[1] else -1 for h in HIERARCHY])
    offsets = np.zeros((len(names), 3))
    end_sites = {}
    cols = []
    for j, (name, parent, seg, end) in enumerate(HIERARCHY):
        Rs = R[:, sidx[seg]]
        if parent is None:
            # Root OFFSET 0 and absolute position channels: read the same by every convention.
            root = (Rs @ q[jidx[name]] + t[:, sidx[seg]]) @ M * CM
            cols.append(root)
            local = Rs
        else:
            offsets[j] = (q[jidx[name]] - q[jidx[parent]]) @ M * CM
            Rp = R[:, sidx[HIERARCHY[names.index(parent)][2]]]
            local = np.swapaxes(Rp, -1, -2) @ Rs
        if end:
            end_sites[j] = (q[jidx[end]] - q[jidx[name]]) @ M * CM
        cols.append(euler_from_matrix(M.T @ local @ M, ROT_ORDER))
    channels = [("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")]
    channels += [("Zrotation", "Yrotation", "Xrotation")] * (len(names) - 1)
    return BVH(names, parents, offsets, channels, end_sites, 1.0 / float(fps), np.concatenate(cols, axis=1))


def write_pose_bvh(path: str | os.PathLike, model: BodyModel, poses: torch.Tensor, fps: float) -> Path:
    """Write a 39-DoF motion as ``motion.bvh`` (see :func:`pose_bvh`)."""
    return write_bvh(path, pose_bvh(model, poses, fps), precision=6)


def bvh_world_points(bvh: BVH, scale: float = 1.0 / CM) -> dict[str, np.ndarray]:
    """World positions (T, 3) in metres, z up, of every joint and End Site of a Y-up BVH.

    End Sites are named by :data:`HIERARCHY` for files this module wrote, else ``JOINT/end``.
    """
    G, p = bvh.forward_kinematics()
    out = {n: p[:, j] @ BVH_TO_WORLD.T * scale for j, n in enumerate(bvh.names)}
    end_name = {h[0]: h[3] for h in HIERARCHY if h[3]}
    for j, e in bvh.end_site_positions(G, p).items():
        out[end_name.get(bvh.names[j], f"{bvh.names[j]}/end")] = e @ BVH_TO_WORLD.T * scale
    return out


def read_pose_bvh_joints(path: str | os.PathLike) -> np.ndarray:
    """(T, J, 3) world joints (JOINT_NAMES order) of a ``motion.bvh`` written by this module."""
    pts = bvh_world_points(read_bvh(path))
    missing = [n for n in JOINT_NAMES if n not in pts]
    if missing:
        from mocap.errors import MotionError

        raise MotionError(f"{path}: not a 39-DoF skeleton BVH (missing {', '.join(missing)}; "
                          f"expected joints: {', '.join(JOINT_NAMES)})")
    return np.stack([pts[n] for n in JOINT_NAMES], axis=1)
