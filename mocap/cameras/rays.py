"""Back-projection of pixels to world rays and Plücker lines.

A line through ``o`` with unit direction ``d`` is the 6-vector ``L = (d, m)`` with moment
``m = o x d``; the moment does not depend on which point of the line is used, and the distance of a
point ``p`` to the line is ``|| p x d - m ||``. Silhouette/keypoint energies compare model points to
such rays, so everything here is differentiable (autograd) and batched over leading dimensions.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .pinhole import camera_centers, pixels_to_normalized, undistort_normalized

__all__ = ["pixel_rays", "plucker", "point_line_distance_plucker"]


def pixel_rays(
    uv: Tensor, K: Tensor, R: Tensor, t: Tensor, dist: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """World rays through pixels.

    uv (..., N, 2), K (..., 3, 3), R (..., 3, 3), t (..., 3), dist (..., 5) or None (pinhole)
    -> origin (..., N, 3) (the camera centre, broadcast), direction (..., N, 3) unit, world frame.
    """
    xy = undistort_normalized(pixels_to_normalized(uv, K), dist)
    d_cam = torch.cat([xy, torch.ones_like(xy[..., :1])], dim=-1)
    d_world = d_cam @ R  # row vectors: (R^T d)^T = d^T R
    direction = d_world / torch.linalg.vector_norm(d_world, dim=-1, keepdim=True)
    origin = camera_centers(R, t).unsqueeze(-2).expand_as(direction)
    return origin, direction


def plucker(origin: Tensor, direction: Tensor) -> Tensor:
    """Plücker coordinates ``(d, o x d)`` of lines; ``direction`` is normalized here.

    origin (..., 3), direction (..., 3) (any non-zero length, broadcasting) -> (..., 6).
    """
    d = direction / torch.linalg.vector_norm(direction, dim=-1, keepdim=True)
    o, d = torch.broadcast_tensors(origin, d)
    return torch.cat([d, torch.linalg.cross(o, d, dim=-1)], dim=-1)


def point_line_distance_plucker(points: Tensor, lines: Tensor) -> Tensor:
    """Euclidean distance of points to lines, ``|| p x d - m ||`` (lines with unit ``d``).

    points (..., 3), lines (..., 6), broadcasting: e.g. points (B, V, 1, 3) against lines (R, 6)
    give (B, V, R). Differentiable; at distance 0 the gradient is 0 (vector_norm's subgradient).
    """
    d, m = lines[..., :3], lines[..., 3:]
    p, d = torch.broadcast_tensors(points, d)
    return torch.linalg.vector_norm(torch.linalg.cross(p, d, dim=-1) - m, dim=-1)
