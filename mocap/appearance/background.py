"""Background model of the paper (section 3.2): Gaussian colour mixtures on a 2D grid of triangles.

Per camera and key frame, the image is covered by a uniform grid of ``grid x grid`` cells, two
triangles a cell (16 x 16 -> 512 triangles). Each triangle holds K-means clusters (K = 5) of the
pixels it covers, the character's pixels excluded, with a Gaussian per cluster. The model is
attached to the triangles: when the grid is warped to another frame (:mod:`.warp`), every pixel of
that frame takes the distance to the model of the warped triangle covering it (or the nearest one).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import torch
from scipy import ndimage

from mocap.appearance.gaussians import ColourModels, colour_features, fit_colour_models, model_distance
from mocap.appearance.images import as_image, as_mask, cfg_field
from mocap.errors import ConfigError, InputError

__all__ = [
    "BackgroundModel",
    "BackgroundModelConfig",
    "background_distance",
    "fit_background_model",
    "make_grid",
    "no_background",
    "rasterize_triangles_2d",
]


@dataclasses.dataclass
class BackgroundModelConfig:
    """Background grid model (paper section 3.2)."""

    grid: int = cfg_field(16, "grid cells per image side (two triangles a cell); 10 to 20 behave alike", "paper")
    clusters: int = cfg_field(5, "K of the per-triangle K-means", "paper")
    tau: float = cfg_field(1.0, "cap of the colour distance of eq. (3)", "paper")
    cov_eps: float = cfg_field(1e-3, "added to each covariance's diagonal (colours in [0, 1]); std ~0.03", "chosen")
    min_pixels_per_cluster: int = cfg_field(10, "a triangle with n pixels gets min(K, n // this) clusters", "chosen")
    min_pixels: int = cfg_field(3, "triangles with fewer background pixels get no model (distance tau)", "chosen")
    kmeans_iters: int = cfg_field(10, "Lloyd iterations of the K-means", "chosen")
    max_samples: int = cfg_field(1500, "random pixels per triangle used for fitting (speed)", "chosen")
    distance_scale: float = cfg_field(1.0, "divides eq. (3)'s quadratic form; keep equal for background and foreground", "paper")
    mask_dilate: int = cfg_field(3, "pixels the character mask grows by before fitting (its blurred edge)", "chosen")
    seed: int = cfg_field(0, "seed of the pixel subsampling", "chosen")

    def check(self) -> "BackgroundModelConfig":
        if not 2 <= self.grid <= 256:
            raise ConfigError(f"background grid must be in [2, 256], got {self.grid}")
        if self.clusters < 1:
            raise ConfigError(f"background clusters must be >= 1, got {self.clusters}")
        if self.tau <= 0:
            raise ConfigError(f"background tau must be > 0, got {self.tau}")
        if self.mask_dilate < 0:
            raise ConfigError(f"background mask_dilate must be >= 0, got {self.mask_dilate}")
        return self


@dataclasses.dataclass
class BackgroundModel:
    """One camera's background at one key frame.

    verts (Nv, 2) float64 grid vertices in the key frame's pixels; tris (T, 3) long;
    cells (cols, rows); size (H, W) of the key image; models: colour models of the T triangles;
    tau: the cap of eq. (3).
    """

    verts: torch.Tensor
    tris: torch.Tensor
    cells: tuple[int, int]
    size: tuple[int, int]
    models: ColourModels
    tau: float

    @property
    def n_triangles(self) -> int:
        return int(self.tris.shape[0])


def make_grid(height: int, width: int, cells: int | tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Uniform grid over an image: verts (Nv, 2) float64 (x, y), tris (T, 3) long, T = 2 cols rows.

    The grid spans the pixel edges, [-0.5, W - 0.5] x [-0.5, H - 0.5], so every pixel centre is
    inside. Cell (i, j) (column i, row j) has triangles 2 (j cols + i) (upper right) and + 1
    (lower left), both counter-clockwise in image coordinates (y down).
    """
    cols, rows = (cells, cells) if isinstance(cells, int) else cells
    if cols < 1 or rows < 1 or height < 1 or width < 1:
        raise InputError(f"make_grid needs positive sizes, got {height}x{width} with {cols}x{rows} cells")
    xs = torch.linspace(-0.5, width - 0.5, cols + 1, dtype=torch.float64)
    ys = torch.linspace(-0.5, height - 0.5, rows + 1, dtype=torch.float64)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    verts = torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=1)
    j, i = torch.meshgrid(torch.arange(rows), torch.arange(cols), indexing="ij")
    v00 = (j * (cols + 1) + i).reshape(-1)
    v10, v01, v11 = v00 + 1, v00 + cols + 1, v00 + cols + 2
    upper = torch.stack([v00, v10, v11], 1)
    lower = torch.stack([v00, v11, v01], 1)
    tris = torch.stack([upper, lower], 1).reshape(-1, 3)
    return verts, tris


def rasterize_triangles_2d(
    verts: torch.Tensor, tris: torch.Tensor, size: tuple[int, int], fill_nearest: bool = True
) -> torch.Tensor:
    """Triangle id per pixel ``(H, W)`` long of a 2D triangle mesh (pixel centres at integers).

    A pixel belongs to a triangle when its centre is inside or on an edge; later triangles
    overwrite earlier ones (shared edges, a folded warp). With ``fill_nearest`` pixels no triangle
    covers take the id of the nearest covered pixel (-1 if the mesh covers nothing); otherwise
    they stay -1.
    """
    h, w = size
    ids = np.zeros((h, w), np.int64)
    pts = verts.detach().cpu().double().numpy()
    tv = tris.cpu().numpy()
    # Exact pixel-centre test per triangle over its bounding box (cv2.fillPoly is up to a pixel
    # generous on edges). Hundreds of triangles, once per frame: a loop over triangles is fine.
    for idx, tri in enumerate(tv):
        a, b, c = pts[tri]
        x0 = max(int(np.ceil(min(a[0], b[0], c[0]) - 1e-9)), 0)
        x1 = min(int(np.floor(max(a[0], b[0], c[0]) + 1e-9)), w - 1)
        y0 = max(int(np.ceil(min(a[1], b[1], c[1]) - 1e-9)), 0)
        y1 = min(int(np.floor(max(a[1], b[1], c[1]) + 1e-9)), h - 1)
        if x1 < x0 or y1 < y0:
            continue
        den = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1])
        if abs(den) < 1e-12:
            continue  # degenerate (a folded warp): covers no area
        px = np.arange(x0, x1 + 1, dtype=np.float64)[None, :] - c[0]
        py = np.arange(y0, y1 + 1, dtype=np.float64)[:, None] - c[1]
        l0 = ((b[1] - c[1]) * px + (c[0] - b[0]) * py) / den
        l1 = ((c[1] - a[1]) * px + (a[0] - c[0]) * py) / den
        inside = (l0 >= -1e-9) & (l1 >= -1e-9) & (1.0 - l0 - l1 >= -1e-9)
        ids[y0 : y1 + 1, x0 : x1 + 1][inside] = idx + 1
    ids = ids.astype(np.int64) - 1
    if fill_nearest:
        holes = ids < 0
        if holes.all():
            return torch.from_numpy(ids)
        if holes.any():
            _, (iy, ix) = ndimage.distance_transform_edt(holes, return_indices=True)
            ids = ids[iy, ix]
    return torch.from_numpy(ids)


def fit_background_model(
    image, character_mask=None, config: BackgroundModelConfig | None = None
) -> BackgroundModel:
    """Fit the grid background model of one key image.

    image (H, W, 3) RGB in [0, 1] (or uint8); character_mask (H, W) bool, True on the character's
    pixels (excluded, after growing by ``mask_dilate``), None when the frame has no character.
    """
    cfg = (config or BackgroundModelConfig()).check()
    img = as_image(image)
    h, w = img.shape[:2]
    mask = as_mask(character_mask, (h, w), "character_mask")
    if cfg.mask_dilate > 0 and mask.any():
        k = 2 * cfg.mask_dilate + 1
        mask = torch.from_numpy(cv2.dilate(mask.numpy().astype(np.uint8), np.ones((k, k), np.uint8)) > 0)
    verts, tris = make_grid(h, w, cfg.grid)
    ids = rasterize_triangles_2d(verts, tris, (h, w), fill_nearest=True)
    region = torch.where(mask, torch.full_like(ids, -1), ids).reshape(-1)
    models = fit_colour_models(
        img.reshape(-1, 3), region, tris.shape[0], k=cfg.clusters, cov_eps=cfg.cov_eps,
        min_pixels_per_cluster=cfg.min_pixels_per_cluster, min_pixels=cfg.min_pixels,
        iters=cfg.kmeans_iters, max_samples=cfg.max_samples, seed=cfg.seed, scale=cfg.distance_scale,
    )
    return BackgroundModel(verts, tris, (cfg.grid, cfg.grid), (h, w), models, cfg.tau)


def background_distance(
    model: BackgroundModel,
    image,
    verts: torch.Tensor | None = None,
    triangle_map: torch.Tensor | None = None,
    roi: tuple[int, int, int, int] | None = None,
) -> torch.Tensor:
    """psi_b ``(H, W)`` of an image against a background model (eq. 3 per pixel).

    ``verts (Nv, 2)``: the model's grid warped into this image (default: the key frame's own grid);
    ``triangle_map (H, W)`` long may be given instead when already rasterized. Pixels take the
    warped triangle covering them, or the nearest one where none does. ``roi = (x0, y0, x1, y1)``
    (end exclusive) limits the evaluation to a rectangle (the tracker's); outside it psi_b = tau.
    """
    img = as_image(image)
    h, w = img.shape[:2]
    if triangle_map is None:
        v = model.verts if verts is None else verts
        if v.shape != model.verts.shape:
            raise InputError(f"warped verts must have shape {tuple(model.verts.shape)}, got {tuple(v.shape)}")
        triangle_map = rasterize_triangles_2d(v, model.tris, (h, w), fill_nearest=True)
    elif tuple(triangle_map.shape) != (h, w):
        raise InputError(f"triangle_map must have shape {(h, w)}, got {tuple(triangle_map.shape)}")
    out = torch.full((h, w), float(model.tau))
    x0, y0, x1, y1 = (0, 0, w, h) if roi is None else (int(v) for v in roi)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return out
    tri = triangle_map[y0:y1, x0:x1].reshape(-1).long()
    # Triangles without a model count as "no region": distance tau.
    tri = torch.where((tri >= 0) & model.models.has_model[tri.clamp_min(0)], tri, torch.full_like(tri, -1))
    feats = colour_features(img[y0:y1, x0:x1].reshape(-1, 3))
    out[y0:y1, x0:x1] = model_distance(feats, tri, model.models.weights, model.tau).view(y1 - y0, x1 - x0)
    return out


def no_background(size: tuple[int, int], tau: float = 1.0) -> torch.Tensor:
    """psi_b of the paper's no-background baseline (Fig. 11): tau everywhere, ``(H, W)``."""
    return torch.full(tuple(size), float(tau))
