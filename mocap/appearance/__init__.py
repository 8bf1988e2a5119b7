"""Appearance models of the paper (section 3.2): background grid models with warping, and
per-triangle foreground models, both as Gaussian colour mixtures with the distance of eq. (3)."""

from mocap.appearance.background import (
    BackgroundModel,
    BackgroundModelConfig,
    background_distance,
    fit_background_model,
    make_grid,
    no_background,
    rasterize_triangles_2d,
)
from mocap.appearance.foreground import ForegroundModelConfig, ForegroundModels, fit_foreground_models
from mocap.appearance.frame import CameraBackground, FrameBackground
from mocap.appearance.gaussians import (
    ColourModels,
    colour_features,
    fit_colour_models,
    kmeans_segments,
    model_distance,
)
from mocap.appearance.images import as_image, as_mask
from mocap.appearance.keyframes import KeyFrameConfig, nearest_key_frame, select_key_frames
from mocap.appearance.plate import background_plate, triangle_affines, warp_image
from mocap.appearance.warp import (
    WarpConfig,
    WarpResult,
    asap_warp,
    locate_in_grid,
    match_background_features,
    warp_background_grid,
)

__all__ = [
    "BackgroundModel",
    "BackgroundModelConfig",
    "CameraBackground",
    "ColourModels",
    "ForegroundModelConfig",
    "ForegroundModels",
    "FrameBackground",
    "KeyFrameConfig",
    "WarpConfig",
    "WarpResult",
    "as_image",
    "as_mask",
    "asap_warp",
    "background_distance",
    "background_plate",
    "colour_features",
    "fit_background_model",
    "fit_colour_models",
    "fit_foreground_models",
    "kmeans_segments",
    "locate_in_grid",
    "make_grid",
    "match_background_features",
    "model_distance",
    "nearest_key_frame",
    "no_background",
    "rasterize_triangles_2d",
    "select_key_frames",
    "triangle_affines",
    "warp_background_grid",
    "warp_image",
]
