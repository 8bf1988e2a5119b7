"""psi_b of the current frame for one camera: nearest key frame, warp its grid, evaluate (section 3.2).

psi_b does not depend on the pose, so the tracker calls this once per frame and camera. With the
background switched off (the paper's Fig. 11 baseline) psi_b = tau everywhere.
"""

from __future__ import annotations

import dataclasses

import torch

from mocap.appearance.background import (
    BackgroundModel,
    BackgroundModelConfig,
    background_distance,
    fit_background_model,
    no_background,
    rasterize_triangles_2d,
)
from mocap.appearance.images import as_image, as_mask
from mocap.appearance.keyframes import nearest_key_frame
from mocap.appearance.plate import background_plate
from mocap.appearance.warp import WarpConfig, WarpResult, warp_background_grid
from mocap.errors import InputError

__all__ = ["CameraBackground", "FrameBackground"]


@dataclasses.dataclass
class FrameBackground:
    """The background of one camera at frame t.

    psi_b (H, W) eq. (3) distances; key: the key frame used; warp: the grid warp (None when the
    key frame is t itself); triangle_map (H, W) long, the warped triangle of each pixel.
    """

    psi_b: torch.Tensor
    key: int
    warp: WarpResult | None
    triangle_map: torch.Tensor


class CameraBackground:
    """Background models of one camera at its key frames, and their use at any frame.

    key_frames: {frame index: (image (H, W, 3), character mask (H, W) bool)}.
    """

    def __init__(
        self,
        key_frames: dict[int, tuple],
        config: BackgroundModelConfig | None = None,
        warp_config: WarpConfig | None = None,
    ) -> None:
        if not key_frames:
            raise InputError("CameraBackground needs at least one key frame")
        self.config = (config or BackgroundModelConfig()).check()
        self.warp_config = (warp_config or WarpConfig()).check()
        self.images: dict[int, torch.Tensor] = {}
        self.masks: dict[int, torch.Tensor] = {}
        self.models: dict[int, BackgroundModel] = {}
        for t, (image, mask) in sorted(key_frames.items()):
            img = as_image(image, f"key frame {t}")
            self.images[t] = img
            self.masks[t] = as_mask(mask, tuple(img.shape[:2]), f"key frame {t} mask")
            self.models[t] = fit_background_model(img, self.masks[t], self.config)

    @property
    def key_frames(self) -> list[int]:
        return sorted(self.models)

    def for_frame(self, t: int, image, character_mask=None, roi=None) -> FrameBackground:
        """psi_b of frame ``t``'s image (H, W, 3); character_mask: where the character may be now
        (excluded from the feature matching); roi (x0, y0, x1, y1): evaluate only there."""
        key = nearest_key_frame(t, self.key_frames)
        model = self.models[key]
        img = as_image(image, f"frame {t}")
        if tuple(img.shape[:2]) != tuple(model.size):
            raise InputError(f"frame {t} is {tuple(img.shape[:2])} but key frame {key} is {model.size}")
        warp = None
        verts = model.verts
        if key != t:
            warp = warp_background_grid(model, self.images[key], img, self.masks[key], character_mask, self.warp_config)
            verts = warp.verts
        tri_map = rasterize_triangles_2d(verts, model.tris, model.size, fill_nearest=True)
        psi_b = background_distance(model, img, triangle_map=tri_map, roi=roi)
        return FrameBackground(psi_b, key, warp, tri_map)

    def plate(self, frame: FrameBackground) -> tuple[torch.Tensor, torch.Tensor]:
        """The background plate (H, W, 3) and its inpainted holes (H, W) for a frame's warp."""
        model = self.models[frame.key]
        verts = model.verts if frame.warp is None else frame.warp.verts
        return background_plate(self.images[frame.key], self.masks[frame.key], model.verts, verts, model.tris)

    def none(self, size: tuple[int, int] | None = None) -> torch.Tensor:
        """psi_b = tau of the no-background baseline, (H, W)."""
        return no_background(size or next(iter(self.models.values())).size, self.config.tau)
