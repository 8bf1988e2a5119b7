"""What a hard rasterization returns, and depth compositing of two of them."""

from __future__ import annotations

from typing import NamedTuple

import torch

from mocap.errors import InputError
from renderers.cameras import pixel_grid


class Fragments(NamedTuple):
    """Per-pixel visibility of B poses seen by C cameras on an (H, W) grid.

    face_idx: (B, C, H, W) long, the visible face (global id), -1 where none.
    bary: (B, C, H, W, 3) perspective-correct barycentrics of the visible point on that face
        (weights of ``faces[face_idx]``'s corners; 0 where none).
    depth: (B, C, H, W) camera z of the visible point, +inf where none.
    faces: (F, 3) long, the face table ``face_idx`` indexes (vertex ids).
    num_verts: V of the mesh the faces index.
    origin: (C, 2) long, size: (H_full, W_full), stride: int -- the sampled rectangle; output
        pixel (i, j) is image point (x0 + j * stride, y0 + i * stride).
    """

    face_idx: torch.Tensor
    bary: torch.Tensor
    depth: torch.Tensor
    faces: torch.Tensor
    num_verts: int
    origin: torch.Tensor
    size: tuple[int, int]
    stride: int

    @property
    def mask(self) -> torch.Tensor:
        """(B, C, H, W) bool, where the mesh covers the pixel."""
        return self.face_idx >= 0

    def pixel_coords(self) -> torch.Tensor:
        """(C, H, W, 2) image coordinates (x, y) of every output pixel."""
        return pixel_grid(self.origin, self.size, self.stride, dtype=self.depth.dtype)


def _same_grid(a: Fragments, b: Fragments) -> None:
    if a.face_idx.shape[1:] != b.face_idx.shape[1:]:
        raise InputError(
            f"fragments have different grids: {tuple(a.face_idx.shape)} vs {tuple(b.face_idx.shape)}"
        )
    if a.stride != b.stride or tuple(a.size) != tuple(b.size) or not torch.equal(
        a.origin.cpu(), b.origin.cpu()
    ):
        raise InputError("fragments sample different rectangles (origin, size or stride)")
    if a.num_verts != b.num_verts:
        raise InputError(f"fragments come from meshes with {a.num_verts} and {b.num_verts} vertices")


def _same_faces(a: torch.Tensor, b: torch.Tensor) -> None:
    if a is not b and (a.shape != b.shape or not torch.equal(a, b)):
        raise InputError("fragments index different face tables")


def composite(a: Fragments, b: Fragments) -> Fragments:
    """Per pixel, the nearer of two renderings of the same rectangle (ties go to ``a``).

    Typical use: ``a`` = the static part of the body rendered once (B = 1), ``b`` = the moving
    part rendered per particle (B poses); a batch of 1 broadcasts. Face ids stay global, so
    both must index the same face table (render parts with ``rasterize(..., face_subset=)``).
    ``rasterize(..., background=a)`` does the same inside the z-buffer and is faster.
    """
    _same_grid(a, b)
    Ba, Bb = a.face_idx.shape[0], b.face_idx.shape[0]
    if Ba != Bb and 1 not in (Ba, Bb):
        raise InputError(f"cannot composite pose batches of {Ba} and {Bb}")
    take_b = b.depth < a.depth
    face_idx = torch.where(take_b, b.face_idx, a.face_idx)
    bary = torch.where(take_b.unsqueeze(-1), b.bary, a.bary)
    depth = torch.where(take_b, b.depth, a.depth)
    _same_faces(a.faces, b.faces)
    return Fragments(face_idx, bary, depth, a.faces, a.num_verts, a.origin, a.size, a.stride)
