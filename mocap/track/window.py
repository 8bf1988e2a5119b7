"""The bounding rectangle of each camera (paper section 4.1): the previous silhouette moved by the
mean optical flow of the character's pixels, grown by a margin.

All cameras share one window size (the rasterizer and the energies stack cameras), so each
camera's window is centred on its own rectangle; pixels of the window outside the rectangle
are masked out of the energy by ``rects``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from mocap.config import param


@dataclass
class WindowConfig:
    """Bounding rectangles and pixel stride of the energy evaluation."""

    margin: float = param(0.2, "rectangle grows by this fraction of its size on each side", "chosen")
    min_margin_px: int = param(12, "at least this many pixels of margin on each side", "chosen")
    stride: int = param(2, "pixel stride of the energy (1 = every pixel, the paper)", "chosen")
    use_flow: bool = param(True, "shift the rectangle by the mean optical flow of the character", "paper")
    flow_points: int = param(150, "projected mesh vertices tracked by pyramidal LK for the mean flow", "chosen")


def project_bbox(uv: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Bounding boxes of projected points. uv (C, V, 2) -> (C, 4) x0, y0, x1, y1."""
    if valid is not None:
        big = torch.tensor(1e9, dtype=uv.dtype)
        lo = torch.where(valid[..., None], uv, big).amin(1)
        hi = torch.where(valid[..., None], uv, -big).amax(1)
    else:
        lo, hi = uv.amin(1), uv.amax(1)
    return torch.cat([lo, hi], -1)


def mean_flow(prev_gray: np.ndarray, gray: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Median LK displacement of ``points`` (N, 2) from prev to current frame -> (2,)."""
    if len(points) == 0:
        return np.zeros(2)
    p0 = points.astype(np.float32).reshape(-1, 1, 2)
    p1, status, _ = cv2.calcOpticalFlowPyrLK(prev_gray, gray, p0, None, winSize=(15, 15), maxLevel=3)
    ok = status.reshape(-1) == 1
    if ok.sum() < 5:
        return np.zeros(2)
    return np.median((p1 - p0).reshape(-1, 2)[ok], axis=0)


def windows(
    boxes: torch.Tensor, image_size: tuple[int, int], cfg: WindowConfig
) -> tuple[torch.Tensor, tuple[int, int], torch.Tensor]:
    """Rectangles with margins, the common window size and each camera's window origin.

    Args:
        boxes: (C, 4) silhouette boxes x0, y0, x1, y1 (already moved by the flow).
        image_size: (H, W) of the images.
    Returns:
        rects (C, 4) int clipped to the image, size (H_w, W_w), origin (C, 2) int.
    """
    H, W = image_size
    w = (boxes[:, 2] - boxes[:, 0]).clamp_min(1)
    h = (boxes[:, 3] - boxes[:, 1]).clamp_min(1)
    mx = torch.maximum(w * cfg.margin, torch.tensor(float(cfg.min_margin_px)))
    my = torch.maximum(h * cfg.margin, torch.tensor(float(cfg.min_margin_px)))
    x0 = (boxes[:, 0] - mx).floor().clamp(0, W - 1)
    y0 = (boxes[:, 1] - my).floor().clamp(0, H - 1)
    x1 = (boxes[:, 2] + mx).ceil().clamp(1, W)
    y1 = (boxes[:, 3] + my).ceil().clamp(1, H)
    rects = torch.stack([x0, y0, x1, y1], -1).long()
    s = cfg.stride
    size_w = int(((rects[:, 2] - rects[:, 0]).max() + s - 1) // s * s)
    size_h = int(((rects[:, 3] - rects[:, 1]).max() + s - 1) // s * s)
    size_w, size_h = max(size_w, s), max(size_h, s)
    cx = (rects[:, 0] + rects[:, 2]) // 2
    cy = (rects[:, 1] + rects[:, 3]) // 2
    origin = torch.stack([cx - size_w // 2, cy - size_h // 2], -1).long()
    return rects, (size_h, size_w), origin
