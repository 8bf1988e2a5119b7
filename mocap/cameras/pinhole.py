"""Pinhole projection with the OpenCV lens distortion model (k1, k2, p1, p2, k3).

Conventions (the project's contract): ``x_cam = R @ x_world + t``; OpenCV camera axes (x right, y down,
z forward); pixel coordinates as OpenCV, where integer coordinates are pixel centres.

Every function is batched over arbitrary leading dimensions, which broadcast against each other:
points ``(B, 1, V, 3)`` against cameras ``K, R (1, C, 3, 3)``, ``t (1, C, 3)`` give ``(B, C, V, ...)``.
All functions are plain torch and differentiable.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "world_to_camera",
    "camera_centers",
    "apply_intrinsics",
    "pixels_to_normalized",
    "distort_normalized",
    "undistort_normalized",
    "undistort_points",
    "project",
]


def world_to_camera(points: Tensor, R: Tensor, t: Tensor) -> Tensor:
    """Camera coordinates ``R x + t`` of world points.

    points (..., N, 3), R (..., 3, 3), t (..., 3) -> (..., N, 3).
    """
    return points @ R.transpose(-1, -2) + t.unsqueeze(-2)


def camera_centers(R: Tensor, t: Tensor) -> Tensor:
    """World position of the optical centre, ``-R^T t``.

    R (..., 3, 3), t (..., 3) -> (..., 3).
    """
    return -(R.transpose(-1, -2) @ t.unsqueeze(-1)).squeeze(-1)


def apply_intrinsics(xy: Tensor, K: Tensor) -> Tensor:
    """Pixel coordinates of normalized image coordinates (skew included).

    xy (..., N, 2), K (..., 3, 3) -> (..., N, 2).
    """
    return xy @ K[..., :2, :2].transpose(-1, -2) + K[..., :2, 2].unsqueeze(-2)


def pixels_to_normalized(uv: Tensor, K: Tensor) -> Tensor:
    """Inverse of :func:`apply_intrinsics` (K upper triangular).

    uv (..., N, 2), K (..., 3, 3) -> (..., N, 2).
    """
    fx = K[..., 0, 0].unsqueeze(-1)
    fy = K[..., 1, 1].unsqueeze(-1)
    skew = K[..., 0, 1].unsqueeze(-1)
    cx = K[..., 0, 2].unsqueeze(-1)
    cy = K[..., 1, 2].unsqueeze(-1)
    y = (uv[..., 1] - cy) / fy
    x = (uv[..., 0] - cx - skew * y) / fx
    return torch.stack([x, y], dim=-1)


def _coefficients(dist: Tensor) -> tuple[Tensor, ...]:
    # (..., 5) -> five (..., 1) tensors that broadcast against (..., N) coordinates
    return tuple(dist[..., i].unsqueeze(-1) for i in range(5))


def distort_normalized(xy: Tensor, dist: Tensor | None) -> Tensor:
    """Apply OpenCV distortion to normalized coordinates (``x/z``, ``y/z``).

    xy (..., N, 2), dist (..., 5) as ``[k1, k2, p1, p2, k3]`` or None (no distortion) -> (..., N, 2).
    """
    if dist is None:
        return xy
    k1, k2, p1, p2, k3 = _coefficients(dist)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return torch.stack([xd, yd], dim=-1)


def _distort_and_jacobian(x: Tensor, y: Tensor, coeffs: tuple[Tensor, ...]):
    k1, k2, p1, p2, k3 = coeffs
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    j00 = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
    j01 = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    j11 = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
    return xd, yd, j00, j01, j11  # the Jacobian is symmetric: j10 == j01


def undistort_normalized(xy_distorted: Tensor, dist: Tensor | None, iterations: int = 8) -> Tensor:
    """Invert :func:`distort_normalized` by Newton's method (analytic 2x2 Jacobian).

    Starts from the distorted point itself, which is close for real lenses; converges to machine
    precision in a handful of steps wherever the distortion is monotonic (inside the image).

    xy_distorted (..., N, 2), dist (..., 5) or None -> (..., N, 2).
    """
    if dist is None:
        return xy_distorted
    coeffs = _coefficients(dist)
    xt, yt = xy_distorted[..., 0], xy_distorted[..., 1]
    x, y = xt, yt
    for _ in range(iterations):
        xd, yd, j00, j01, j11 = _distort_and_jacobian(x, y, coeffs)
        rx, ry = xd - xt, yd - yt
        det = j00 * j11 - j01 * j01
        # a vanishing determinant only happens far outside any real field of view: stop moving there
        safe = det.abs() > 1e-12
        det = torch.where(safe, det, torch.ones_like(det))
        dx = torch.where(safe, (j11 * rx - j01 * ry) / det, torch.zeros_like(det))
        dy = torch.where(safe, (j00 * ry - j01 * rx) / det, torch.zeros_like(det))
        x, y = x - dx, y - dy
    return torch.stack([x, y], dim=-1)


def undistort_points(
    uv: Tensor, K: Tensor, dist: Tensor | None, new_K: Tensor | None = None, iterations: int = 8
) -> Tensor:
    """Pixel coordinates in the distortion-free camera ``new_K`` (default ``K``) of distorted pixels.

    uv (..., N, 2), K (..., 3, 3), dist (..., 5) or None, new_K (..., 3, 3) -> (..., N, 2).
    """
    xy = undistort_normalized(pixels_to_normalized(uv, K), dist, iterations)
    return apply_intrinsics(xy, K if new_K is None else new_K)


def project(
    points: Tensor, K: Tensor, R: Tensor, t: Tensor, dist: Tensor | None = None, eps: float = 1e-9
) -> tuple[Tensor, Tensor]:
    """Project world points to pixels.

    points (..., N, 3), K (..., 3, 3), R (..., 3, 3), t (..., 3), dist (..., 5) or None
    -> uv (..., N, 2), depth (..., N) (camera z; a point is in front of the camera where depth > 0).

    Points at or behind the camera get their depth clamped to ``eps`` in the division only, so the
    output stays finite; use ``depth > 0`` as the validity mask.
    """
    xc = world_to_camera(points, R, t)
    depth = xc[..., 2]
    xy = xc[..., :2] / depth.clamp(min=eps).unsqueeze(-1)
    xy = distort_normalized(xy, dist)
    return apply_intrinsics(xy, K), depth
