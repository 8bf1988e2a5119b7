"""The covered pixels of a batch of rasterized poses, listed once and shared by the terms.

Both terms only do pose-dependent work where the mesh covers a pixel (eq. 6's uncovered cost is
pose independent and summed once per frame), so the batch is turned into a flat list of covered
(particle, camera, pixel, triangle) entries, sorted by camera so that each camera (or camera
pair) is a contiguous slice.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

__all__ = ["Covered", "covered_pixels"]


class Covered(NamedTuple):
    """N covered entries, sorted by camera.

    b, cam, i, j, face: (N,) long each; pix: (N,) long flat pixel index i * W + j within the
    camera's (H, W) grid; start: (C + 1,) long, entries of camera c are start[c]:start[c + 1];
    shape: (B, C, H, W).
    """

    b: torch.Tensor
    cam: torch.Tensor
    i: torch.Tensor
    j: torch.Tensor
    face: torch.Tensor
    pix: torch.Tensor
    start: torch.Tensor
    shape: tuple[int, int, int, int]

    def camera(self, c: int) -> slice:
        return slice(int(self.start[c]), int(self.start[c + 1]))


def covered_pixels(face_idx: torch.Tensor, valid: torch.Tensor | None = None) -> Covered:
    """List the entries of face_idx (B, C, H, W) >= 0 (and inside ``valid`` (C, H, W) if given)."""
    b_, c_, h, w = face_idx.shape
    cov = face_idx >= 0
    if valid is not None:
        cov = cov & valid.unsqueeze(0)
    cam, b, i, j = torch.nonzero(cov.transpose(0, 1), as_tuple=True)
    face = face_idx[b, cam, i, j].long()
    counts = torch.bincount(cam, minlength=c_)
    start = torch.zeros(c_ + 1, dtype=torch.long, device=face_idx.device)
    start[1:] = torch.cumsum(counts, 0)
    return Covered(b, cam, i, j, face, i * w + j, start.cpu(), (b_, c_, h, w))
