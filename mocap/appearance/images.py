"""Image and mask inputs of the appearance stage: checked and converted once, at the boundary.

Colours are RGB in [0, 1], float32 torch tensors ``(H, W, 3)``; masks are bool ``(H, W)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from mocap.config import param
from mocap.errors import InputError

__all__ = ["as_image", "as_mask", "cfg_field", "to_uint8"]


#: The project's config field (doc + paper/chosen source); kept under this name for the stage
#: configs of the appearance and energy packages.
cfg_field = param


def as_image(image: Any, name: str = "image") -> torch.Tensor:
    """``(H, W, 3)`` float32 RGB in [0, 1] from a tensor or array (uint8 is divided by 255)."""
    if isinstance(image, np.ndarray):
        image = torch.from_numpy(np.ascontiguousarray(image))
    if not isinstance(image, torch.Tensor):
        raise InputError(f"{name} must be a tensor or numpy array, got {type(image).__name__}")
    if image.ndim != 3 or image.shape[-1] != 3:
        raise InputError(f"{name} must have shape (H, W, 3), got {tuple(image.shape)}")
    if image.dtype == torch.uint8:
        return image.float() / 255.0
    if not image.dtype.is_floating_point:
        raise InputError(f"{name} must be uint8 or floating point, got {image.dtype}")
    image = image.float()
    if image.numel() and (not torch.isfinite(image).all() or image.min() < -1e-3 or image.max() > 1 + 1e-3):
        raise InputError(f"{name} must hold finite colours in [0, 1]")
    return image.clamp(0.0, 1.0)


def as_mask(mask: Any, shape: tuple[int, int], name: str = "mask") -> torch.Tensor:
    """``(H, W)`` bool mask (None means all False), checked against the image shape."""
    if mask is None:
        return torch.zeros(shape, dtype=torch.bool)
    if isinstance(mask, np.ndarray):
        mask = torch.from_numpy(np.ascontiguousarray(mask))
    if not isinstance(mask, torch.Tensor):
        raise InputError(f"{name} must be a tensor or numpy array, got {type(mask).__name__}")
    if tuple(mask.shape) != tuple(shape):
        raise InputError(f"{name} must have shape {tuple(shape)}, got {tuple(mask.shape)}")
    return mask.bool() if mask.dtype == torch.bool else mask != 0


def to_uint8(image: torch.Tensor) -> np.ndarray:
    """``(H, W, 3)`` uint8 numpy copy of a [0, 1] float image (for OpenCV)."""
    return (image.detach().cpu().clamp(0, 1) * 255.0 + 0.5).to(torch.uint8).numpy()
