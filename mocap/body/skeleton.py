"""The paper's 39-DoF skeleton: 6 global DoFs plus 33 revolute joint angles, as data.

The 33 joint angles are split as follows (the paper does not list its split):

==============  ====  ==========================================================
joint           DoFs  axes (rest pose, actor facing -y, x = actor's left, z up)
==============  ====  ==========================================================
spine           3     flexion (x), lateral bend (y), twist (z)
neck            2     flexion (x), turn (z)
clavicle L/R    2     elevation, protraction
shoulder L/R    3     flexion, abduction, twist about the upper arm
elbow L/R       1     flexion, normal of the upper-arm/forearm plane (anny rests bent ~43 deg: extension to -0.8)
wrist L/R       2     flexion (parallel to the elbow), deviation
hip L/R         3     flexion, abduction, twist about the thigh
knee L/R        1     flexion (x)
ankle L/R       2     flexion (x), inversion about the foot
==============  ====  ==========================================================

3 + 2 + 2 * (2 + 3 + 1 + 2) + 2 * (3 + 1 + 2) = 33. Every axis of the right side is the mirror
of the left one, signed so that equal angles give mirror-symmetric poses. Positive flexion bends
a joint the way it bends anatomically.

Each joint angle is a revolute twist xi_j = (-w_j x q_j, w_j) with unit axis w_j through the
joint centre q_j, both taken at the rest pose in world coordinates, so that with all angles zero
the model is in its rest pose (eq. 2: T_i = exp(theta_0 xi_0) prod_j exp(theta_j xi_j)).

The global 6 DoFs (``root_tx, root_ty, root_tz, root_rx, root_ry, root_rz``) are a translation
and a rotation vector about the rest pelvis centre c: x -> exp([r]) (x - c) + c + t. This is the
exponential coordinate of the global twist taken in a frame at c, which keeps rotation and
translation decoupled for the sampler.

Segments are the rigid parts the skinning weights refer to; every anny ``cmu_mb`` bone is merged
onto one segment (its kept ancestor), see :data:`SEGMENT_BONES`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

INF = math.inf

#: Rigid segments, parent first, with the joint at their proximal end ("root" for the pelvis).
#: (segment, parent segment, joint name, anny cmu_mb bone whose head is the joint centre)
SEGMENTS: tuple[tuple[str, str | None, str, str], ...] = (
    ("pelvis", None, "root", "Hips"),
    ("torso", "pelvis", "spine", "LowerBack"),
    ("head", "torso", "neck", "Neck"),
    ("l_clavicle", "torso", "l_clavicle", "LeftShoulder"),
    ("l_upperarm", "l_clavicle", "l_shoulder", "LeftArm"),
    ("l_forearm", "l_upperarm", "l_elbow", "LeftForeArm"),
    ("l_hand", "l_forearm", "l_wrist", "LeftHand"),
    ("r_clavicle", "torso", "r_clavicle", "RightShoulder"),
    ("r_upperarm", "r_clavicle", "r_shoulder", "RightArm"),
    ("r_forearm", "r_upperarm", "r_elbow", "RightForeArm"),
    ("r_hand", "r_forearm", "r_wrist", "RightHand"),
    ("l_thigh", "pelvis", "l_hip", "LeftUpLeg"),
    ("l_shin", "l_thigh", "l_knee", "LeftLeg"),
    ("l_foot", "l_shin", "l_ankle", "LeftFoot"),
    ("r_thigh", "pelvis", "r_hip", "RightUpLeg"),
    ("r_shin", "r_thigh", "r_knee", "RightLeg"),
    ("r_foot", "r_shin", "r_ankle", "RightFoot"),
)

#: anny cmu_mb bones merged onto each segment (their skinning weights are summed there).
SEGMENT_BONES: dict[str, tuple[str, ...]] = {
    "pelvis": ("Hips", "LHipJoint", "RHipJoint"),
    "torso": ("LowerBack", "Spine", "Spine1"),
    "head": ("Neck", "Neck1", "Head"),
    "l_clavicle": ("LeftShoulder",),
    "l_upperarm": ("LeftArm",),
    "l_forearm": ("LeftForeArm",),
    "l_hand": ("LeftHand", "LThumb", "LeftFingerBase", "LeftHandFinger1"),
    "r_clavicle": ("RightShoulder",),
    "r_upperarm": ("RightArm",),
    "r_forearm": ("RightForeArm",),
    "r_hand": ("RightHand", "RThumb", "RightFingerBase", "RightHandFinger1"),
    "l_thigh": ("LeftUpLeg",),
    "l_shin": ("LeftLeg",),
    "l_foot": ("LeftFoot", "LeftToeBase"),
    "r_thigh": ("RightUpLeg",),
    "r_shin": ("RightLeg",),
    "r_foot": ("RightFoot", "RightToeBase"),
}

#: Joint angles: (name, segment it moves, axis rule, lower limit, upper limit) in radians.
#: Axis rules (left side; the right side mirrors them):
#:   "x", "y", "z", "-x", "-y", "-z"  world axes of the rest pose
#:   "along"      the segment's own direction (joint centre -> child joint / end)
#:   "hinge"      normal of the plane of the parent segment and this segment (elbow)
#:   "parent_hinge"  the parent's hinge axis (wrist flexion parallel to the elbow)
#:   "cross_hinge"   along x parent_hinge (wrist deviation)
JOINT_DOFS: tuple[tuple[str, str, str, float, float], ...] = (
    ("spine_flex", "torso", "x", -0.6, 1.3),
    ("spine_bend", "torso", "y", -0.7, 0.7),
    ("spine_twist", "torso", "z", -0.9, 0.9),
    ("neck_flex", "head", "x", -0.8, 1.0),
    ("neck_turn", "head", "z", -1.4, 1.4),
    ("l_clavicle_elev", "l_clavicle", "-y", -0.35, 0.7),
    ("l_clavicle_prot", "l_clavicle", "-z", -0.5, 0.5),
    ("l_shoulder_flex", "l_upperarm", "-x", -1.3, 3.1),
    ("l_shoulder_abd", "l_upperarm", "-y", -1.0, 2.6),
    ("l_shoulder_twist", "l_upperarm", "along", -1.7, 1.7),
    ("l_elbow_flex", "l_forearm", "hinge", -0.8, 2.6),
    ("l_wrist_flex", "l_hand", "parent_hinge", -1.2, 1.2),
    ("l_wrist_dev", "l_hand", "cross_hinge", -0.6, 0.6),
    ("r_clavicle_elev", "r_clavicle", "-y", -0.35, 0.7),
    ("r_clavicle_prot", "r_clavicle", "-z", -0.5, 0.5),
    ("r_shoulder_flex", "r_upperarm", "-x", -1.3, 3.1),
    ("r_shoulder_abd", "r_upperarm", "-y", -1.0, 2.6),
    ("r_shoulder_twist", "r_upperarm", "along", -1.7, 1.7),
    ("r_elbow_flex", "r_forearm", "hinge", -0.8, 2.6),
    ("r_wrist_flex", "r_hand", "parent_hinge", -1.2, 1.2),
    ("r_wrist_dev", "r_hand", "cross_hinge", -0.6, 0.6),
    ("l_hip_flex", "l_thigh", "-x", -0.7, 2.4),
    ("l_hip_abd", "l_thigh", "-y", -0.6, 1.3),
    ("l_hip_twist", "l_thigh", "along", -1.0, 1.0),
    ("l_knee_flex", "l_shin", "x", -0.15, 2.7),
    ("l_ankle_flex", "l_foot", "x", -0.9, 0.9),
    ("l_ankle_inv", "l_foot", "along", -0.6, 0.6),
    ("r_hip_flex", "r_thigh", "-x", -0.7, 2.4),
    ("r_hip_abd", "r_thigh", "-y", -0.6, 1.3),
    ("r_hip_twist", "r_thigh", "along", -1.0, 1.0),
    ("r_knee_flex", "r_shin", "x", -0.15, 2.7),
    ("r_ankle_flex", "r_foot", "x", -0.9, 0.9),
    ("r_ankle_inv", "r_foot", "along", -0.6, 0.6),
)

GLOBAL_DOFS: tuple[str, ...] = ("root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz")

#: All 39 DoF names in pose-vector order.
DOF_NAMES: tuple[str, ...] = GLOBAL_DOFS + tuple(d[0] for d in JOINT_DOFS)
NUM_DOFS = len(DOF_NAMES)
assert NUM_DOFS == 39 and len(JOINT_DOFS) == 33

#: Distal point of each segment, used for its "along" axis: the child joint's bone, or an end.
#: Values are anny bone names; ":tail" means that bone's tail.
SEGMENT_END: dict[str, str] = {
    "torso": "Neck",
    "head": "Head:tail",
    "l_clavicle": "LeftArm",
    "l_upperarm": "LeftForeArm",
    "l_forearm": "LeftHand",
    "l_hand": "LeftHandFinger1:tail",
    "r_clavicle": "RightArm",
    "r_upperarm": "RightForeArm",
    "r_forearm": "RightHand",
    "r_hand": "RightHandFinger1:tail",
    "l_thigh": "LeftLeg",
    "l_shin": "LeftFoot",
    "l_foot": "LeftToeBase:tail",
    "r_thigh": "RightLeg",
    "r_shin": "RightFoot",
    "r_foot": "RightToeBase:tail",
}

#: Output joints of a result (``joints`` in motion.npz): (name, segment carrying it, anny point).
JOINTS: tuple[tuple[str, str, str], ...] = (
    ("pelvis", "pelvis", "Hips"),
    ("spine", "pelvis", "LowerBack"),
    ("neck", "torso", "Neck"),
    ("head", "head", "Head"),
    ("head_top", "head", "Head:tail"),
    ("l_clavicle", "torso", "LeftShoulder"),
    ("l_shoulder", "l_clavicle", "LeftArm"),
    ("l_elbow", "l_upperarm", "LeftForeArm"),
    ("l_wrist", "l_forearm", "LeftHand"),
    ("l_hand_end", "l_hand", "LeftHandFinger1:tail"),
    ("r_clavicle", "torso", "RightShoulder"),
    ("r_shoulder", "r_clavicle", "RightArm"),
    ("r_elbow", "r_upperarm", "RightForeArm"),
    ("r_wrist", "r_forearm", "RightHand"),
    ("r_hand_end", "r_hand", "RightHandFinger1:tail"),
    ("l_hip", "pelvis", "LeftUpLeg"),
    ("l_knee", "l_thigh", "LeftLeg"),
    ("l_ankle", "l_shin", "LeftFoot"),
    ("l_toe", "l_foot", "LeftToeBase:tail"),
    ("r_hip", "pelvis", "RightUpLeg"),
    ("r_knee", "r_thigh", "RightLeg"),
    ("r_ankle", "r_shin", "RightFoot"),
    ("r_toe", "r_foot", "RightToeBase:tail"),
)
JOINT_NAMES: tuple[str, ...] = tuple(j[0] for j in JOINTS)

COCO17_NAMES: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
)  # fmt: skip

SEGMENT_NAMES: tuple[str, ...] = tuple(s[0] for s in SEGMENTS)


def dof_index(name: str) -> int:
    """Index of a DoF name in the pose vector; raises KeyError naming it if unknown."""
    try:
        return DOF_NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown DoF name '{name}'") from None


def _mirror_axis(axis: torch.Tensor) -> torch.Tensor:
    """Axis of the right side from the left side's: -P a with P the x-reflection."""
    return torch.stack([axis[..., 0], -axis[..., 1], -axis[..., 2]], dim=-1)


@dataclass(frozen=True)
class Skeleton:
    """Resolved kinematic data of the 39-DoF skeleton for one actor shape.

    Attributes:
        axes: (33, 3) unit rotation axes of the joint angles, world frame at rest.
        points: (33, 3) a point on each axis (the joint centre), world frame at rest.
        dof_parent: (33,) index (into the 33 joint angles) of the angle applied just before
            this one along the kinematic chain, -1 where only the global transform precedes.
        segment_dof: (S,) index of the last joint angle acting on each segment, -1 for pelvis.
        segment_parent: (S,) parent segment index, -1 for the pelvis.
        root_center: (3,) rest pelvis centre c about which the global rotation acts.
        lower, upper: (39,) joint limits (global DoFs unbounded).
        joint_points: (J, 3) rest positions of the output joints; joint_segment: (J,) carriers.
    """

    axes: torch.Tensor
    points: torch.Tensor
    dof_parent: torch.Tensor
    segment_dof: torch.Tensor
    segment_parent: torch.Tensor
    root_center: torch.Tensor
    lower: torch.Tensor
    upper: torch.Tensor
    joint_points: torch.Tensor
    joint_segment: torch.Tensor

    @property
    def dof_names(self) -> tuple[str, ...]:
        return DOF_NAMES

    @property
    def num_segments(self) -> int:
        return len(SEGMENTS)

    def ancestor_mask(self) -> torch.Tensor:
        """(S, 33) bool: does joint angle d move segment s?"""
        S, D = len(SEGMENTS), len(JOINT_DOFS)
        mask = torch.zeros(S, D, dtype=torch.bool)
        for s in range(S):
            d = int(self.segment_dof[s])
            while d >= 0:
                mask[s, d] = True
                d = int(self.dof_parent[d])
        return mask

    def to(self, device=None, dtype=None) -> "Skeleton":
        def conv(x: torch.Tensor) -> torch.Tensor:
            return x.to(device=device, dtype=dtype) if x.is_floating_point() else x.to(device)

        return Skeleton(**{k: conv(v) for k, v in self.__dict__.items()})


def build_skeleton(point_of: dict[str, torch.Tensor]) -> Skeleton:
    """Resolve axes, joint centres and chains from named rest points.

    Args:
        point_of: anny bone name -> (3,) rest head position, plus ``"NAME:tail"`` -> tail.
    """
    seg_index = {s[0]: i for i, s in enumerate(SEGMENTS)}
    world = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
    # Right-side axes are computed on the mirrored geometry and mirrored back, so that
    # equal angles on both sides give mirror-symmetric poses.
    mirrored_points = {k: torch.stack([-v[0], v[1], v[2]]) for k, v in point_of.items()}

    def axis_for(rule: str, seg: str, pts: dict[str, torch.Tensor]) -> torch.Tensor:
        def direction(s: str) -> torch.Tensor:
            d = pts[SEGMENT_END[s]] - pts[SEGMENTS[seg_index[s]][3]]
            return d / d.norm().clamp_min(1e-9)

        dtype = pts["Hips"].dtype
        if rule.lstrip("-") in world:
            a = torch.tensor(world[rule.lstrip("-")], dtype=dtype)
            return -a if rule.startswith("-") else a
        if rule == "along":
            return direction(seg)
        parent = SEGMENTS[seg_index[seg]][1]
        if rule == "hinge":
            return _hinge(direction(parent), direction(seg), dtype)
        grand = SEGMENTS[seg_index[parent]][1]
        hinge = _hinge(direction(grand), direction(parent), dtype)
        if rule == "parent_hinge":
            return hinge
        if rule == "cross_hinge":
            a = torch.linalg.cross(direction(seg), hinge)
            return a / a.norm().clamp_min(1e-9)
        raise ValueError(f"unknown axis rule {rule!r}")

    def resolved_axis(rule: str, seg: str) -> torch.Tensor:
        if seg.startswith("r_"):
            return _mirror_axis(axis_for(rule, seg, mirrored_points))
        return axis_for(rule, seg, point_of)

    seg_joint_point = {s[0]: point_of[s[3]] for s in SEGMENTS}
    axes, points, parents = [], [], []
    last_dof_of_seg: dict[str, int] = {}
    for d, (name, seg, rule, lo, hi) in enumerate(JOINT_DOFS):
        axes.append(resolved_axis(rule, seg))
        points.append(seg_joint_point[seg])
        if seg in last_dof_of_seg:  # a further angle of the same joint
            parents.append(last_dof_of_seg[seg])
        else:
            p = SEGMENTS[seg_index[seg]][1]
            while p is not None and p not in last_dof_of_seg:
                p = SEGMENTS[seg_index[p]][1]
            parents.append(last_dof_of_seg[p] if p is not None else -1)
        last_dof_of_seg[seg] = d

    segment_dof = []
    for seg, parent, _, _ in SEGMENTS:
        s = seg
        while s is not None and s not in last_dof_of_seg:
            s = SEGMENTS[seg_index[s]][1]
        segment_dof.append(last_dof_of_seg[s] if s is not None else -1)

    lower = torch.tensor([-INF] * 6 + [d[3] for d in JOINT_DOFS])
    upper = torch.tensor([INF] * 6 + [d[4] for d in JOINT_DOFS])
    dtype = points[0].dtype
    return Skeleton(
        axes=torch.stack(axes),
        points=torch.stack(points),
        dof_parent=torch.tensor(parents, dtype=torch.long),
        segment_dof=torch.tensor(segment_dof, dtype=torch.long),
        segment_parent=torch.tensor(
            [seg_index[p] if p is not None else -1 for _, p, _, _ in SEGMENTS], dtype=torch.long
        ),
        root_center=point_of["Hips"].clone(),
        lower=lower.to(dtype),
        upper=upper.to(dtype),
        joint_points=torch.stack([point_of[j[2]] for j in JOINTS]),
        joint_segment=torch.tensor([seg_index[j[1]] for j in JOINTS], dtype=torch.long),
    )


def _hinge(parent_dir: torch.Tensor, child_dir: torch.Tensor, dtype) -> torch.Tensor:
    """Flexion axis n = parent x child (rotating the child about +n closes the joint).

    Falls back to -x (a forward bend for a limb hanging down) when the two are near parallel.
    """
    n = torch.linalg.cross(parent_dir, child_dir)
    if n.norm() < 0.15:
        return torch.tensor([-1.0, 0.0, 0.0], dtype=dtype)
    return n / n.norm()
