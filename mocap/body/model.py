"""The character: anny's mesh, decimated, skinned onto the 39-DoF skeleton.

``BodyModel.create(phenotype)`` gives the actor for a shape; ``model(pose)`` poses it for any
batch of poses. Everything derived from anny that does not depend on the phenotype (the
decimation) is cached on disk, keyed by the target triangle count.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch

from mocap.body import anny_source, kinematics
from mocap.body.decimate import decimate
from mocap.body.skeleton import (
    COCO17_NAMES,
    DOF_NAMES,
    JOINT_NAMES,
    NUM_DOFS,
    SEGMENT_BONES,
    SEGMENT_NAMES,
    Skeleton,
    build_skeleton,
    dof_index,
)
from mocap.errors import InputError

DEFAULT_TRIANGLES = 5000


class BodyOutput(NamedTuple):
    """Posed body for B poses."""

    vertices: torch.Tensor  # (B, V, 3)
    joints: torch.Tensor  # (B, J, 3)
    keypoints: torch.Tensor  # (B, 17, 3) COCO-17 order
    segment_R: torch.Tensor  # (B, S, 3, 3)
    segment_t: torch.Tensor  # (B, S, 3)


def _decimation(target: int) -> tuple[np.ndarray, np.ndarray]:
    """(full_index (V,), faces (F, 3)) for ``target`` triangles, cached on disk."""
    path = os.path.join(anny_source.cache_dir(), f"anny_{anny_source.RIG}_decimated_{target}.npz")
    if os.path.exists(path):
        d = np.load(path)
        return d["full_index"], d["faces"]
    rest = anny_source.full_rest()
    full_index, faces = decimate(rest["vertices"].numpy(), rest["faces"].numpy(), target)
    tmp = path + ".tmp.npz"
    np.savez(tmp, full_index=full_index, faces=faces)
    os.replace(tmp, path)
    return full_index, faces


def merge_weights(weights: torch.Tensor, bone_names: list[str]) -> torch.Tensor:
    """Sum anny bone weights onto our segments. (N, 31) -> (N, S), rows still sum to 1."""
    col = {b: i for i, b in enumerate(bone_names)}
    M = torch.zeros(len(bone_names), len(SEGMENT_NAMES), dtype=weights.dtype)
    for s, seg in enumerate(SEGMENT_NAMES):
        for b in SEGMENT_BONES[seg]:
            M[col[b], s] = 1.0
    missing = [b for b, i in col.items() if M[i].sum() == 0]
    if missing:
        raise InputError(f"anny bones not merged onto any segment: {', '.join(missing)}")
    return weights @ M


@dataclass
class BodyModel:
    """A skinned actor of one shape.

    Attributes:
        rest: (V, 3) rest vertices (world, metres, z up, facing -y, pelvis near the origin).
        faces: (F, 3) triangles.
        weights: (V, S) skinning weights over the segments, rows summing to 1.
        skeleton: the resolved 39-DoF skeleton.
        uv: (V, 2) texture coordinates; segment_of_vertex: (V,) dominant segment.
        full_index: (V,) the full anny mesh vertex each vertex sits on.
        kp_lin: (17, S, 3), kp_const: (17, S): COCO-17 regressor folded through LBS,
            keypoint = sum_s R_s kp_lin[s] + kp_const[s] t_s (exact for the full mesh).
        phenotype: the anny phenotype used.
    """

    rest: torch.Tensor
    faces: torch.Tensor
    weights: torch.Tensor
    skeleton: Skeleton
    uv: torch.Tensor
    segment_of_vertex: torch.Tensor
    full_index: torch.Tensor
    kp_lin: torch.Tensor
    kp_const: torch.Tensor
    phenotype: dict[str, float] = field(default_factory=dict)

    # ------------------------------------------------------------------ construction
    @staticmethod
    def create(
        phenotype: dict[str, float] | None = None,
        triangles: int = DEFAULT_TRIANGLES,
        dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
    ) -> "BodyModel":
        """Build the actor for an anny phenotype (missing names take 0.5)."""
        phenotype = anny_source.check_phenotype(phenotype)
        full = anny_source.full_rest(phenotype)
        full_index, faces = _decimation(int(triangles))
        idx = torch.as_tensor(full_index)
        seg_w_full = merge_weights(full["weights"], full["bone_names"])
        points = {n: full["heads"][i] for i, n in enumerate(full["bone_names"])}
        points.update({f"{n}:tail": full["tails"][i] for i, n in enumerate(full["bone_names"])})
        skel = build_skeleton(points)
        reg, labels = anny_source.coco_regressor()
        reg = reg[[labels.index(n) for n in COCO17_NAMES]]  # (17, N)
        # Fold the regressor through LBS: sum_v r_v sum_s w_vs (R_s v + t_s).
        kp_lin = torch.einsum("kv,vs,vi->ksi", reg, seg_w_full, full["vertices"])
        kp_const = reg @ seg_w_full
        weights = seg_w_full[idx]
        weights = weights / weights.sum(-1, keepdim=True)
        model = BodyModel(
            rest=full["vertices"][idx],
            faces=torch.as_tensor(faces, dtype=torch.long),
            weights=weights,
            skeleton=skel,
            uv=anny_source.full_uv()[idx],
            segment_of_vertex=weights.argmax(-1),
            full_index=idx,
            kp_lin=kp_lin,
            kp_const=kp_const,
            phenotype=phenotype,
        )
        return model.to(device=device, dtype=dtype)

    def to(self, device=None, dtype=None) -> "BodyModel":
        def conv(x):
            if isinstance(x, torch.Tensor):
                return x.to(device=device, dtype=dtype) if x.is_floating_point() else x.to(device)
            return x

        kw = {k: conv(v) for k, v in self.__dict__.items() if k != "skeleton"}
        return BodyModel(skeleton=self.skeleton.to(device, dtype), **kw)

    # ------------------------------------------------------------------ pose vectors
    @property
    def dof_names(self) -> tuple[str, ...]:
        return DOF_NAMES

    @property
    def joint_names(self) -> tuple[str, ...]:
        return JOINT_NAMES

    @property
    def num_vertices(self) -> int:
        return int(self.rest.shape[0])

    @property
    def dtype(self) -> torch.dtype:
        return self.rest.dtype

    @property
    def device(self) -> torch.device:
        return self.rest.device

    def rest_pose(self, batch: int = 1) -> torch.Tensor:
        """(B, 39) zeros: the rest pose (A-pose, pelvis at rest)."""
        return torch.zeros(batch, NUM_DOFS, dtype=self.dtype, device=self.device)

    def pose_from_dict(self, values: dict[str, float]) -> torch.Tensor:
        """(39,) pose from {dof_name: value}; unknown names raise InputError naming them."""
        pose = torch.zeros(NUM_DOFS, dtype=self.dtype, device=self.device)
        for k, v in values.items():
            try:
                pose[dof_index(k)] = float(v)
            except KeyError:
                raise InputError(f"unknown DoF name '{k}' in pose") from None
        return pose

    def pose_to_dict(self, pose: torch.Tensor) -> dict[str, float]:
        return {n: float(v) for n, v in zip(DOF_NAMES, pose.reshape(-1).tolist())}

    def clamp(self, pose: torch.Tensor) -> torch.Tensor:
        """Clamp to the joint limits. (..., 39) -> (..., 39)."""
        return torch.maximum(torch.minimum(pose, self.skeleton.upper), self.skeleton.lower)

    def check_pose(self, pose: torch.Tensor) -> torch.Tensor:
        """Validate a pose batch: shape (B, 39) (a (39,) vector is promoted) and finite."""
        if not isinstance(pose, torch.Tensor):
            raise InputError(f"pose must be a tensor, got {type(pose).__name__}")
        if pose.dim() == 1:
            pose = pose[None]
        if pose.dim() != 2 or pose.shape[-1] != NUM_DOFS:
            raise InputError(f"pose must have shape (B, {NUM_DOFS}), got {tuple(pose.shape)}")
        if not torch.isfinite(pose).all():
            raise InputError("pose contains NaN or inf")
        return pose.to(dtype=self.dtype, device=self.device)

    # ------------------------------------------------------------------ posing
    def forward(self, pose: torch.Tensor) -> BodyOutput:
        """Pose the actor: eqs. (1) and (2) for B poses. pose (B, 39) -> BodyOutput."""
        pose = self.check_pose(pose)
        R, t, _, _ = kinematics.segment_transforms(pose, self.skeleton)
        verts = kinematics.lbs(self.rest, self.weights, R, t)
        return BodyOutput(verts, self._joints(R, t), self._keypoints(R, t), R, t)

    __call__ = forward

    def vertices(self, pose: torch.Tensor) -> torch.Tensor:
        """(B, 39) -> (B, V, 3) posed vertices only (the sampler's hot path)."""
        pose = self.check_pose(pose)
        R, t, _, _ = kinematics.segment_transforms(pose, self.skeleton)
        return kinematics.lbs(self.rest, self.weights, R, t)

    def _joints(self, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        s = self.skeleton.joint_segment
        p = self.skeleton.joint_points
        return (R[:, s] @ p[..., None])[..., 0] + t[:, s]

    def _keypoints(self, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return torch.einsum("bsij,ksj->bki", R, self.kp_lin) + self.kp_const @ t

    def jacobian(self, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Posed vertices and their analytic Jacobian, eq. (4).

        Returns:
            verts (B, V, 3) and J (B, V, 3, 39).
        """
        pose = self.check_pose(pose)
        R, t, pR, pt = kinematics.segment_transforms(pose, self.skeleton)
        verts = kinematics.lbs(self.rest, self.weights, R, t)
        anc = self._ancestor().to(self.dtype)
        J = kinematics.vertex_jacobian(
            verts, pose, self.weights, R, t, pR, pt, self.rest, self.skeleton, anc
        )
        return verts, J

    def _ancestor(self) -> torch.Tensor:
        cached = getattr(self, "_ancestor_cache", None)
        if cached is None:
            cached = self.skeleton.ancestor_mask().to(self.device)
            object.__setattr__(self, "_ancestor_cache", cached)
        return cached

    @staticmethod
    def linearized(verts: torch.Tensor, J: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
        """v(chi + d) ~= v(chi) + J d for the sampler.

        Args:
            verts: (V, 3) or (B, V, 3); J: (V, 3, 39) or (B, V, 3, 39); delta: (B, 39).
        Returns:
            (B, V, 3).
        """
        if J.dim() == 3:
            return verts + torch.einsum("vid,bd->bvi", J, delta)
        return verts + torch.einsum("bvid,bd->bvi", J, delta)
