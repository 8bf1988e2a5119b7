"""Appearance models of a take from its key frames (paper section 3.2).

At every key frame the registered mesh is rendered in every camera: its triangle ids give the
foreground models' pixels, and its silhouette (dilated) is the character mask the background
models and warps leave out.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

import renderers
from mocap.appearance import (
    BackgroundModelConfig,
    CameraBackground,
    ForegroundModelConfig,
    ForegroundModels,
    fit_foreground_models,
)
from mocap.appearance.warp import WarpConfig
from mocap.body import BodyModel
from mocap.take import Take


@dataclass
class TakeAppearance:
    """Foreground models (C cameras x F triangles) and per-camera background models."""

    foreground: ForegroundModels
    backgrounds: dict[str, CameraBackground] | None
    key_frames: list[int]


def full_frame_fragments(model: BodyModel, pose: torch.Tensor, take: Take, t: int) -> renderers.Fragments:
    """Rasterize one pose over the whole image of every camera at timeline frame t. -> B=1."""
    cams = take.cameras.stack(take.camera_frames(t))
    H = take.cameras[0].height
    W = take.cameras[0].width
    verts = model.vertices(pose[None])
    origin = torch.zeros(len(take.names), 2, dtype=torch.long)
    return renderers.rasterize(verts, model.faces, cams.K, cams.R, cams.t, origin, (H, W), 1)


def build_appearance(
    model: BodyModel,
    take: Take,
    key_poses: dict[int, torch.Tensor],
    foreground_cfg: ForegroundModelConfig,
    background_cfg: BackgroundModelConfig | None,
    warp_cfg: WarpConfig,
    mask_dilate: int = 5,
) -> TakeAppearance:
    """Fit the models from key frames {t: pose (39,)}; background_cfg None = no background model."""
    frames = sorted(key_poses)
    images, faces_idx = [], []
    bg_keys: dict[str, dict[int, tuple]] = {n: {} for n in take.names}
    kernel = np.ones((2 * mask_dilate + 1, 2 * mask_dilate + 1), np.uint8)
    for t in frames:
        frags = full_frame_fragments(model, key_poses[t], take, t)
        imgs = take.frames(t)
        images.append(torch.from_numpy(imgs).float() / 255.0)
        faces_idx.append(frags.face_idx[0])
        for c, name in enumerate(take.names):
            mask = (frags.face_idx[0, c] >= 0).numpy().astype(np.uint8)
            mask = cv2.dilate(mask, kernel) > 0
            bg_keys[name][t] = (imgs[c], mask)
    fg = fit_foreground_models(torch.stack(images), torch.stack(faces_idx), int(model.faces.shape[0]), foreground_cfg)
    backgrounds = None
    if background_cfg is not None:
        backgrounds = {n: CameraBackground(bg_keys[n], background_cfg, warp_cfg) for n in take.names}
    return TakeAppearance(fg, backgrounds, frames)
