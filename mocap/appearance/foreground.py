"""Foreground model of the paper (section 3.2): colour Gaussians per mesh triangle and camera.

For every camera, each mesh triangle gathers the pixels it covers in all key frames together
(given the registered pose there, as face-id maps from the rasterizer), and gets the same K-means +
Gaussian model as the background triangles. Triangles never seen by a camera have no model: a
pixel that sees them costs tau.
"""

from __future__ import annotations

import dataclasses

import torch
import torch.nn.functional as F

from mocap.appearance.gaussians import ColourModels, fit_colour_models
from mocap.appearance.images import cfg_field
from mocap.errors import ConfigError, InputError

__all__ = ["ForegroundModelConfig", "ForegroundModels", "fit_foreground_models"]


@dataclasses.dataclass
class ForegroundModelConfig:
    """Per-triangle foreground colour models (paper section 3.2)."""

    clusters: int = cfg_field(5, "K of the per-triangle K-means", "paper")
    tau: float = cfg_field(1.0, "cap of the colour distance of eq. (3); also the cost of unseen triangles", "paper")
    cov_eps: float = cfg_field(1e-3, "added to each covariance's diagonal (colours in [0, 1])", "chosen")
    min_pixels_per_cluster: int = cfg_field(5, "a triangle with n pixels gets min(K, n // this) clusters", "chosen")
    min_pixels: int = cfg_field(2, "triangles seen in fewer pixels get no model", "chosen")
    kmeans_iters: int = cfg_field(10, "Lloyd iterations of the K-means", "chosen")
    max_samples: int = cfg_field(1500, "random pixels per (camera, triangle) used for fitting", "chosen")
    distance_scale: float = cfg_field(1.0, "divides eq. (3)'s quadratic form; keep equal for background and foreground", "paper")
    boundary_margin: int = cfg_field(1, "silhouette pixels dropped (mixed with the background), in pixels", "chosen")
    seed: int = cfg_field(0, "seed of the pixel subsampling", "chosen")

    def check(self) -> "ForegroundModelConfig":
        if self.clusters < 1 or self.tau <= 0 or self.cov_eps <= 0 or self.boundary_margin < 0:
            raise ConfigError("foreground config needs clusters >= 1, tau > 0, cov_eps > 0, boundary_margin >= 0")
        return self


@dataclasses.dataclass
class ForegroundModels:
    """Foreground models of C cameras x F mesh triangles.

    models: ColourModels of C * F regions, region c * F + f; weights viewed as (C, F, K, 10) by
    :attr:`weights`; tau: the cap of eq. (3).
    """

    models: ColourModels
    n_cameras: int
    n_faces: int
    tau: float

    @property
    def weights(self) -> torch.Tensor:
        """(C, F, K, 10) expanded quadratic forms (eq. 3) of every (camera, triangle)."""
        return self.models.weights.view(self.n_cameras, self.n_faces, *self.models.weights.shape[1:])

    @property
    def has_model(self) -> torch.Tensor:
        """(C, F) bool: the triangle was seen by the camera in some key frame."""
        return self.models.has_model.view(self.n_cameras, self.n_faces)


def _interior(face_idx: torch.Tensor, margin: int) -> torch.Tensor:
    """(..., H, W) bool: covered pixels at least ``margin`` pixels inside the silhouette."""
    cov = face_idx >= 0
    if margin == 0:
        return cov
    shape = cov.shape
    x = (~cov).float().reshape(-1, 1, *shape[-2:])
    grown = F.max_pool2d(x, 2 * margin + 1, stride=1, padding=margin) > 0
    return cov & ~grown.reshape(shape)


def fit_foreground_models(
    images: torch.Tensor,
    face_idx: torch.Tensor,
    n_faces: int,
    config: ForegroundModelConfig | None = None,
) -> ForegroundModels:
    """Fit the foreground models from the key frames.

    images (Kf, C, H, W, 3) RGB in [0, 1] (key frames x cameras; a window of each image is fine
    as long as face_idx samples the same pixels); face_idx (Kf, C, H, W) long, the triangle the
    registered mesh shows at each pixel (-1: none). Returns C x n_faces models.
    """
    cfg = (config or ForegroundModelConfig()).check()
    if images.ndim != 5 or images.shape[-1] != 3:
        raise InputError(f"images must have shape (Kf, C, H, W, 3), got {tuple(images.shape)}")
    if tuple(face_idx.shape) != tuple(images.shape[:4]):
        raise InputError(f"face_idx must have shape {tuple(images.shape[:4])}, got {tuple(face_idx.shape)}")
    if face_idx.dtype.is_floating_point:
        raise InputError(f"face_idx must be an integer tensor, got {face_idx.dtype}")
    if n_faces < 1:
        raise InputError(f"n_faces must be >= 1, got {n_faces}")
    if face_idx.numel() and int(face_idx.max()) >= n_faces:
        raise InputError(f"face_idx holds triangle {int(face_idx.max())} but the mesh has {n_faces}")
    c = images.shape[1]
    fi = face_idx.long()
    use = _interior(fi, cfg.boundary_margin)
    cam = torch.arange(c, device=fi.device).view(1, c, 1, 1).expand_as(fi)
    full = cam * n_faces + fi
    region = torch.where(use, full, torch.full_like(fi, -1))
    # A triangle seen only along the silhouette keeps its edge pixels rather than losing its model.
    counts = torch.bincount(region[use], minlength=c * n_faces)
    edge = (fi >= 0) & ~use
    rescue = edge & (counts[full.clamp_min(0)] < max(cfg.min_pixels, 1))
    region = torch.where(rescue, full, region)
    models = fit_colour_models(
        images.reshape(-1, 3).float(), region.reshape(-1), c * n_faces, k=cfg.clusters, cov_eps=cfg.cov_eps,
        min_pixels_per_cluster=cfg.min_pixels_per_cluster, min_pixels=cfg.min_pixels,
        iters=cfg.kmeans_iters, max_samples=cfg.max_samples, seed=cfg.seed, scale=cfg.distance_scale,
    )
    return ForegroundModels(models, c, n_faces, cfg.tau)
