"""Render the unmoved body once and only the moving limb per particle (a sampler stage).

A limb stage of the hierarchical sampler changes only that limb's DoFs, so every particle shares
the rest of the body. Faces none of whose vertices hang on a moved segment do not depend on the
stage's DoFs at all: they are rasterized once (batch 1) and seed the z-buffer of the particles'
rendering of the moving faces (``renderers.rasterize(..., face_subset=, background=)``). The
result equals a full rendering exactly.
"""

from __future__ import annotations

import torch

import renderers
from mocap.body import BodyModel


class PartRasterizer:
    """A ``renderers.rasterize``-compatible callable with a static-part cache for one frame."""

    def __init__(self, model: BodyModel, full_dofs: int = 11):
        self.model = model
        self.full_dofs = full_dofs  # global + spine + neck move everything: render in full
        anc = model.skeleton.ancestor_mask()  # (S, 33)
        self._seg_moved_by = anc.T.contiguous()  # (33, S)
        self._moving_faces: torch.Tensor | None = None
        self._base: torch.Tensor | None = None
        self._static_key = None
        self._static = None

    def set_batch(self, poses: torch.Tensor) -> None:
        """Look at a particle batch (B, 39): which DoFs vary, hence which faces move."""
        moving = (poses != poses[:1]).any(0)
        if not moving.any() or moving[: self.full_dofs].any():
            self._moving_faces = None
            return
        segs = self._seg_moved_by[moving[6:]].any(0)  # (S,) segments moved by the stage
        vmove = (self.model.weights[:, segs] > 0).any(-1)  # (V,)
        self._moving_faces = vmove[self.model.faces].any(-1)  # (F,)
        base = poses[0].clone()
        self._base = base
        self._key = (tuple(moving.nonzero().flatten().tolist()), base[~moving].numpy().tobytes())

    def __call__(self, verts, faces, K, R, t, origin, size, stride=1):
        if self._moving_faces is None:
            return renderers.rasterize(verts, faces, K, R, t, origin, size=size, stride=stride)
        if self._static_key != self._key:
            base_verts = self.model.vertices(self._base[None])
            self._static = renderers.rasterize(
                base_verts, faces, K, R, t, origin, size=size, stride=stride, face_subset=~self._moving_faces
            )
            self._static_key = self._key
        return renderers.rasterize(
            verts, faces, K, R, t, origin, size=size, stride=stride,
            face_subset=self._moving_faces, background=self._static,
        )
