"""Linear (DLT) triangulation of points seen by several calibrated cameras."""

from __future__ import annotations

import torch
from torch import Tensor

from .pinhole import pixels_to_normalized, undistort_normalized

__all__ = ["triangulate_dlt"]


def triangulate_dlt(
    uv: Tensor,
    K: Tensor,
    R: Tensor,
    t: Tensor,
    dist: Tensor | None = None,
    weights: Tensor | None = None,
) -> Tensor:
    """World points that best fit their pixel observations in the algebraic (DLT) sense.

    uv (..., C, N, 2) pixels of N points in C >= 2 views; K, R (..., C, 3, 3); t (..., C, 3);
    dist (..., C, 5) or None; weights (..., C, N) or None (e.g. keypoint confidences, 0 = unseen)
    -> (..., N, 3).

    Works in normalized camera coordinates (after undistortion), where the equations are well
    scaled without the usual Hartley normalization.
    """
    xy = undistort_normalized(pixels_to_normalized(uv, K), dist)  # (..., C, N, 2)
    P = torch.cat([R, t.unsqueeze(-1)], dim=-1).unsqueeze(-3)  # (..., C, 1, 3, 4)
    rows_x = xy[..., 0:1] * P[..., 2, :] - P[..., 0, :]  # (..., C, N, 4)
    rows_y = xy[..., 1:2] * P[..., 2, :] - P[..., 1, :]
    if weights is not None:
        rows_x = rows_x * weights.unsqueeze(-1)
        rows_y = rows_y * weights.unsqueeze(-1)
    A = torch.cat([rows_x, rows_y], dim=-3)  # (..., 2C, N, 4)
    A = A.movedim(-3, -2)  # (..., N, 2C, 4)
    X = torch.linalg.svd(A).Vh[..., -1, :]  # null vector of A
    return X[..., :3] / X[..., 3:4]
