"""Image edges and the contour-to-edge correspondence search of the refinement (eq. 9).

For every contour point of the posed model (a mesh point on the projected outline, with the
outward 2D normal of the outline) the matching image edge pixel is searched along the normal
within +-window pixels on a Canny edge map. Among the edge pixels found there the one with the
best score wins:

    score = w_orient |cos(gradient angle - normal angle)|       edge orientation agrees
          + w_colour exp(-|c_in - c_ref|^2 / (2 sigma^2))        colour just inside agrees
          - w_dist |offset| / window                             prefer the nearer edge

``c_in`` is the image colour a few pixels inside the candidate edge (along -normal). ``c_ref`` is
what the body should look like there: a given colour per point (e.g. the appearance model's colour
of the contour vertex) or, by default, the image colour a few pixels inside the model's own outline
in the current frame (simple, and right whenever the outline is roughly on the body). The
orientation test is sign-free (the contrast polarity of body against background is unknown).
Points with no edge of acceptable orientation in the window are rejected.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import cv2
import numpy as np
import torch
from torch import Tensor

from mocap.errors import InputError

__all__ = ["EdgeMap", "image_to_float", "edge_map", "find_edge_correspondences"]


class EdgeMap(NamedTuple):
    """One image's edges: edges (H, W) bool (Canny), angle (H, W) gradient direction in radians
    (atan2(gy, gx) of the smoothed grey image), image (H, W, 3) float in [0, 1]."""

    edges: Tensor
    angle: Tensor
    image: Tensor


def image_to_float(image) -> Tensor:
    """(H, W, 3) float tensor in [0, 1] from a float tensor/array in [0, 1] or a uint8 array/tensor."""
    t = torch.as_tensor(np.asarray(image)) if not isinstance(image, Tensor) else image
    if t.dim() == 2:
        t = t[..., None].expand(*t.shape, 3)
    if t.dim() != 3 or t.shape[-1] != 3:
        raise InputError(f"image must have shape (H, W, 3), got {tuple(t.shape)}")
    if t.dtype == torch.uint8:
        return t.to(torch.float32) / 255.0
    if not t.is_floating_point():
        raise InputError(f"image must be uint8 or float, got {t.dtype}")
    return t.to(torch.float32)


def edge_map(image, low: float = 40.0, high: float = 120.0, blur_sigma: float = 1.0) -> EdgeMap:
    """Canny edges and gradient directions of one image (float in [0, 1] or uint8, (H, W, 3)).

    low, high: Canny hysteresis thresholds on the 0-255 grey scale; blur_sigma: Gaussian blur
    before both (0 for none), which suppresses edges of sensor noise and texture.
    """
    img = image_to_float(image)
    grey = (img.cpu().numpy() @ np.array([0.299, 0.587, 0.114], dtype=np.float32)) * 255.0
    grey = np.clip(grey, 0, 255).astype(np.uint8)
    if blur_sigma > 0:
        grey = cv2.GaussianBlur(grey, (0, 0), blur_sigma)
    edges = cv2.Canny(grey, low, high, L2gradient=True) > 0
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    angle = np.arctan2(gy, gx)
    return EdgeMap(torch.from_numpy(edges), torch.from_numpy(angle), img)


def _gather(grid: Tensor, ix: Tensor, iy: Tensor) -> Tensor:
    """grid (H, W, ...) at integer pixels ix, iy (any shape, in bounds) -> (shape, ...)."""
    H, W = grid.shape[:2]
    flat = grid.reshape(H * W, *grid.shape[2:])
    return flat[(iy * W + ix).reshape(-1)].reshape(*ix.shape, *grid.shape[2:])


def find_edge_correspondences(
    contour_uv: Tensor,
    normals: Tensor,
    edges: Tensor,
    grad_angle: Tensor,
    image: Tensor,
    window: float = 15.0,
    step: float = 0.5,
    max_angle_deg: float = 45.0,
    inner_offset: float = 3.0,
    ref_colour: Tensor | None = None,
    colour_sigma: float = 0.2,
    w_orient: float = 1.0,
    w_colour: float = 1.0,
    w_dist: float = 0.5,
) -> tuple[Tensor, Tensor]:
    """Match contour points to edge pixels along their outline normals (batched over points).

    Args:
        contour_uv: (M, 2) pixel coordinates (x, y) of the contour points.
        normals: (M, 2) unit outward outline normals in the image.
        edges: (H, W) bool edge map; grad_angle: (H, W) gradient direction (radians);
        image: (H, W, 3) float colours for the colour test.
        window: search +-window pixels along the normal, sampled every ``step`` pixels (half a
            pixel so that diagonal normals cannot step over a one-pixel edge).
        max_angle_deg: reject edge pixels whose gradient is further than this from the normal.
        inner_offset: pixels inside (along -normal) where colours are compared.
        ref_colour: (M, 3) expected colour inside the outline, or None (image colour inside the
            model's outline).
        colour_sigma, w_orient, w_colour, w_dist: the score above.
    Returns:
        matched_uv (M, 2) integer pixel coordinates (as floats) of the chosen edge pixels,
        valid (M,) bool; rows with valid False hold the contour point itself.
    """
    if contour_uv.shape != normals.shape or contour_uv.dim() != 2 or contour_uv.shape[-1] != 2:
        raise InputError(
            f"contour_uv and normals must both be (M, 2), got {tuple(contour_uv.shape)} and {tuple(normals.shape)}"
        )
    H, W = edges.shape
    dev = contour_uv.device
    uv = contour_uv.detach().to(torch.float32)
    n = normals.detach().to(torch.float32)
    n = n / torch.linalg.vector_norm(n, dim=-1, keepdim=True).clamp_min(1e-12)
    M = uv.shape[0]
    if M == 0:
        return uv.clone(), torch.zeros(0, dtype=torch.bool, device=dev)
    edges, grad_angle, image = edges.to(dev), grad_angle.to(dev), image.to(dev, torch.float32)

    k = int(math.floor(window / step))
    offsets = torch.arange(-k, k + 1, device=dev, dtype=torch.float32) * step  # (S,)
    p = uv[:, None, :] + offsets[None, :, None] * n[:, None, :]  # (M, S, 2)
    pix = torch.round(p)
    ix, iy = pix[..., 0].long(), pix[..., 1].long()
    inside = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
    ixc, iyc = ix.clamp(0, W - 1), iy.clamp(0, H - 1)

    is_edge = _gather(edges, ixc, iyc) & inside
    normal_angle = torch.atan2(n[:, 1], n[:, 0])[:, None]
    orient = torch.cos(_gather(grad_angle, ixc, iyc) - normal_angle).abs()  # (M, S)
    ok = is_edge & (orient >= math.cos(math.radians(max_angle_deg)))

    def colour_at(q: Tensor) -> Tensor:
        qx = torch.round(q[..., 0]).long().clamp(0, W - 1)
        qy = torch.round(q[..., 1]).long().clamp(0, H - 1)
        return _gather(image, qx, qy)

    c_in = colour_at(pix - inner_offset * n[:, None, :])  # (M, S, 3)
    ref = colour_at(uv - inner_offset * n) if ref_colour is None else ref_colour.to(dev, torch.float32)
    similarity = torch.exp(-((c_in - ref[:, None, :]) ** 2).sum(-1) / (2 * colour_sigma**2))
    score = w_orient * orient + w_colour * similarity - w_dist * offsets.abs()[None, :] / max(window, 1e-9)
    score = torch.where(ok, score, torch.full_like(score, -math.inf))
    best = score.argmax(dim=1)  # (M,)
    valid = ok.any(dim=1)
    matched = pix[torch.arange(M, device=dev), best]
    matched = torch.where(valid[:, None], matched, uv)
    return matched.to(contour_uv.dtype), valid
