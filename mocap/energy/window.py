"""The pixel windows the energies are evaluated on, and the pinhole projection they need.

Each camera c is looked at through a window: ``origin[c] = (x0, y0)`` integer full-image pixels,
a common output grid (H, W) and an integer ``stride``; output pixel (i, j) samples image point
(x0 + j * stride, y0 + i * stride) (OpenCV convention, integers are pixel centres). This is the
rasterizer's convention (``renderers.rasterize``), so face-id maps and the per-pixel observations
built here line up.
"""

from __future__ import annotations

import math

import torch

from mocap.errors import InputError

__all__ = ["grid_shape", "project_points", "rect_mask", "sample_window", "window_coords"]


def grid_shape(size: tuple[int, int], stride: int) -> tuple[int, int]:
    """Output (H, W) of a window of ``size`` full-res pixels sampled every ``stride``."""
    if stride < 1:
        raise InputError(f"stride must be >= 1, got {stride}")
    return math.ceil(size[0] / stride), math.ceil(size[1] / stride)


def window_coords(origin: torch.Tensor, shape: tuple[int, int], stride: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Full-image pixel coordinates of every window pixel: x, y each (C, H, W) long."""
    origin = torch.as_tensor(origin).long().reshape(-1, 2)
    h, w = shape
    xs = origin[:, 0].view(-1, 1, 1) + stride * torch.arange(w).view(1, 1, w)
    ys = origin[:, 1].view(-1, 1, 1) + stride * torch.arange(h).view(1, h, 1)
    return xs.expand(-1, h, w), ys.expand(-1, h, w)


def sample_window(
    maps: torch.Tensor, origin: torch.Tensor, shape: tuple[int, int], stride: int, fill: float = 0.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Values of per-camera full images at the window pixels.

    maps (C, Hi, Wi, ...) (colours (C, Hi, Wi, 3) or distances (C, Hi, Wi)); origin (C, 2).
    Returns values (C, H, W, ...) and inside (C, H, W) bool (window pixels off the image get
    ``fill`` and False).
    """
    c, hi, wi = maps.shape[:3]
    if torch.as_tensor(origin).reshape(-1, 2).shape[0] != c:
        raise InputError(f"origin must have shape ({c}, 2), got {tuple(torch.as_tensor(origin).shape)}")
    xs, ys = window_coords(origin, shape, stride)
    inside = (xs >= 0) & (xs < wi) & (ys >= 0) & (ys < hi)
    cam = torch.arange(c).view(c, 1, 1).expand_as(xs)
    vals = maps[cam, ys.clamp(0, hi - 1), xs.clamp(0, wi - 1)]
    mask = inside.view(*inside.shape, *([1] * (vals.ndim - 3)))
    return torch.where(mask, vals, torch.full_like(vals, fill)), inside


def rect_mask(rects: torch.Tensor, origin: torch.Tensor, shape: tuple[int, int], stride: int) -> torch.Tensor:
    """(C, H, W) bool: window pixels inside each camera's bounding rectangle.

    rects (C, 4) (x0, y0, x1, y1) full-image pixels, end exclusive (the tracker's rectangle).
    """
    rects = torch.as_tensor(rects).reshape(-1, 4)
    xs, ys = window_coords(origin, shape, stride)
    if rects.shape[0] != xs.shape[0]:
        raise InputError(f"rects must have shape ({xs.shape[0]}, 4), got {tuple(rects.shape)}")
    r = rects.view(-1, 4, 1, 1)
    return (xs >= r[:, 0]) & (xs < r[:, 2]) & (ys >= r[:, 1]) & (ys < r[:, 3])


def project_points(points: torch.Tensor, K: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Pinhole projection uv = K (R x + t) / z, batched by broadcasting.

    points (..., 3); K, R (..., 3, 3); t (..., 3) broadcast against the points' leading dims.
    Returns uv (..., 2) and depth z (..., ). Points at z <= 0 get uv = +inf-far (1e9) so that
    callers treat them as off-image.
    """
    xc = (R @ points.unsqueeze(-1)).squeeze(-1) + t
    z = xc[..., 2]
    p = (K @ xc.unsqueeze(-1)).squeeze(-1)
    front = z > 1e-9
    zs = torch.where(front, z, torch.ones_like(z))
    uv = p[..., :2] / zs.unsqueeze(-1)
    uv = torch.where(front.unsqueeze(-1), uv, torch.full_like(uv, 1e9))
    return uv, z
