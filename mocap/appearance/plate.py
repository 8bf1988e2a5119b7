"""Background plate of the current frame (the paper's Fig. 5): the key frame warped piecewise
affinely by the grid warp, with the character's region (and anything the key frame does not
show) inpainted. For overlays and for checking the warp against the true background."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from mocap.appearance.background import rasterize_triangles_2d
from mocap.appearance.images import as_image, as_mask, to_uint8
from mocap.errors import InputError

__all__ = ["background_plate", "triangle_affines", "warp_image"]


def triangle_affines(src_verts: torch.Tensor, dst_verts: torch.Tensor, tris: torch.Tensor) -> torch.Tensor:
    """Per-triangle affine maps (T, 2, 3) float64 taking dst positions to src positions."""
    s = src_verts.double()[tris]  # (T, 3, 2)
    d = dst_verts.double()[tris]
    dh = torch.cat([d, torch.ones_like(d[..., :1])], -1)  # (T, 3, 3) rows [x y 1]
    # dh @ A^T = s  ->  A^T = dh^-1 s; degenerate (folded flat) triangles get a least-squares map.
    at = torch.linalg.lstsq(dh, s).solution
    return at.transpose(-1, -2)


def warp_image(
    image: torch.Tensor,
    src_verts: torch.Tensor,
    dst_verts: torch.Tensor,
    tris: torch.Tensor,
    size: tuple[int, int] | None = None,
    interpolation: int = cv2.INTER_LINEAR,
) -> tuple[np.ndarray, np.ndarray, torch.Tensor]:
    """Warp an image (H, W, C) numpy by the piecewise affine map src grid -> dst grid.

    Returns the warped image (h, w, C), an "inside the source image" mask (h, w) bool, and the
    dst triangle map (h, w) long (pixels outside the dst grid extrapolate their nearest triangle).
    """
    h, w = size if size is not None else image.shape[:2]
    tri_map = rasterize_triangles_2d(dst_verts, tris, (h, w), fill_nearest=True)
    if (tri_map < 0).any():
        raise InputError("the warped grid covers no pixel of the frame")
    aff = triangle_affines(src_verts, dst_verts, tris)[tri_map]  # (h, w, 2, 3)
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij")
    pix = torch.stack([xs, ys, torch.ones_like(xs)], -1)
    src = (aff @ pix.unsqueeze(-1)).squeeze(-1)  # (h, w, 2)
    mx = src[..., 0].float().numpy()
    my = src[..., 1].float().numpy()
    sh, sw = image.shape[:2]
    inside = (mx >= -0.5) & (my >= -0.5) & (mx <= sw - 0.5) & (my <= sh - 0.5)
    out = cv2.remap(image, mx, my, interpolation, borderMode=cv2.BORDER_REPLICATE)
    return out, inside, tri_map


def background_plate(
    key_image,
    key_mask,
    src_verts: torch.Tensor,
    dst_verts: torch.Tensor,
    tris: torch.Tensor,
    inpaint_radius: int = 5,
    mask_dilate: int = 3,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The current frame's background as seen from the key frame.

    key_image (H, W, 3) in [0, 1]; key_mask (H, W) bool, the character in the key frame;
    src_verts / dst_verts (Nv, 2): the key frame's grid and its warp onto the current frame.
    Returns the plate (H, W, 3) float32 in [0, 1] and the filled-in holes (H, W) bool (the warped
    character region and what the key frame does not see), which cv2.inpaint (Telea) fills.
    """
    img = as_image(key_image, "key_image")
    h, w = img.shape[:2]
    mask = as_mask(key_mask, (h, w), "key_mask").numpy().astype(np.uint8)
    if mask_dilate > 0:
        mask = cv2.dilate(mask, np.ones((2 * mask_dilate + 1,) * 2, np.uint8))
    warped, inside, tri_map = warp_image(to_uint8(img), src_verts, dst_verts, tris, (h, w))
    wmask, _, _ = warp_image(mask * 255, src_verts, dst_verts, tris, (h, w), cv2.INTER_NEAREST)
    hole = (wmask > 0) | ~inside
    if hole.any():
        warped = cv2.inpaint(warped, hole.astype(np.uint8), inpaint_radius, cv2.INPAINT_TELEA)
    return torch.from_numpy(warped).float() / 255.0, torch.from_numpy(hole)
