"""Photographic textures for the scene: real photos shipped with scikit-image, tinted, mixed, mip-mapped.

scikit-image carries a few real photographs in its package (grey 512x512 brick, grass and
gravel; colour scenes such as a motorcycle garage, a rocket, coffee, a cat). A surface texture
is composed from many random crops of them (random scale, rotation, flip, tint), blended with
low-frequency masks, so that a wall or the ground does not repeat -- structure from motion
needs features that are not ambiguous. Colours are linear RGB in [0, 1].

:class:`Texture` keeps a mip pyramid and samples it trilinearly at a level chosen from each
pixel's footprint, so distant surfaces do not shimmer.
"""

from __future__ import annotations

import functools
import os

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from mocap.errors import InputError
from mocap.synth.noise import ValueNoise, fbm

#: Real photographs bundled with scikit-image (no download needed).
GREY_PHOTOS = ("brick", "grass", "gravel", "moon", "camera", "coins")
COLOUR_PHOTOS = ("motorcycle_left", "rocket", "coffee", "chelsea", "astronaut", "hubble_deep_field", "ihc", "retina")


def _photo_dir() -> str:
    import skimage.data

    return os.path.dirname(skimage.data.__file__)


@functools.lru_cache(maxsize=None)
def load_photo(name: str) -> np.ndarray:
    """(H, W, 3) float32 linear RGB of a bundled photograph (grey ones repeated on 3 channels)."""
    d = _photo_dir()
    for ext in (".png", ".jpg"):
        path = os.path.join(d, name + ext)
        if os.path.exists(path):
            img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
            break
    else:
        raise InputError(f"scikit-image has no bundled photo '{name}'")
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    else:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2RGB)
    return srgb_to_linear(img.astype(np.float32) / 255.0)


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(x):
    """Works on numpy arrays and torch tensors (values clipped to [0, 1])."""
    if isinstance(x, torch.Tensor):
        x = x.clamp(0, 1)
        return torch.where(x <= 0.0031308, 12.92 * x, 1.055 * x.clamp_min(1e-12) ** (1 / 2.4) - 0.055)
    x = np.clip(x, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.maximum(x, 1e-12) ** (1 / 2.4) - 0.055)


def _random_crop(rng: np.random.Generator, img: np.ndarray, size: int) -> np.ndarray:
    """A size x size patch: random scale (0.6-1.6), 90-degree rotation and flip of a photo."""
    s = rng.uniform(0.6, 1.6)
    src = max(8, min(int(size / s), min(img.shape[:2])))
    y = int(rng.integers(0, img.shape[0] - src + 1))
    x = int(rng.integers(0, img.shape[1] - src + 1))
    patch = img[y:y + src, x:x + src]
    patch = np.rot90(patch, int(rng.integers(0, 4)))
    if rng.random() < 0.5:
        patch = patch[:, ::-1]
    return cv2.resize(np.ascontiguousarray(patch), (size, size), interpolation=cv2.INTER_AREA)


def compose(
    rng: np.random.Generator,
    photos: tuple[str, ...],
    size: tuple[int, int],
    tints: list[tuple[float, float, float]],
    patch: int = 256,
    contrast: float = 1.0,
) -> np.ndarray:
    """A non-repeating (H, W, 3) texture from tinted random crops of ``photos``.

    Patches are laid on a jittered grid with soft, noise-shaped overlaps; each gets one of the
    ``tints`` (multiplied into the grey level, with a little random variation) and its own
    brightness, and a low-frequency colour field is multiplied over the whole.
    """
    H, W = size
    acc = np.zeros((H, W, 3), np.float32)
    wsum = np.zeros((H, W, 1), np.float32)
    step = int(patch * 0.7)
    yy, xx = np.mgrid[0:patch, 0:patch].astype(np.float32)
    r = np.sqrt(((yy - patch / 2) / (patch / 2)) ** 2 + ((xx - patch / 2) / (patch / 2)) ** 2)
    bump = np.clip(1.0 - r, 0.0, 1.0) ** 1.5 + 1e-4
    for y0 in range(-patch // 2, H, step):
        for x0 in range(-patch // 2, W, step):
            img = load_photo(photos[int(rng.integers(0, len(photos)))])
            p = _random_crop(rng, img, patch)
            grey = p.mean(-1, keepdims=True)
            m = max(float(grey.mean()), 1e-3)
            grey = np.clip(1.0 + contrast * (grey / m - 1.0), 0.0, 3.0)  # mean 1, the photo's contrast
            tint = np.asarray(tints[int(rng.integers(0, len(tints)))], np.float32)
            tint = tint * rng.uniform(0.94, 1.06, 3).astype(np.float32)
            col = grey * tint * rng.uniform(0.75, 1.25)
            w = bump * rng.uniform(0.5, 1.5)
            jy = int(y0 + rng.integers(-step // 4, step // 4 + 1))
            jx = int(x0 + rng.integers(-step // 4, step // 4 + 1))
            ys, xs = slice(max(jy, 0), min(jy + patch, H)), slice(max(jx, 0), min(jx + patch, W))
            py = slice(ys.start - jy, ys.stop - jy)
            px = slice(xs.start - jx, xs.stop - jx)
            if ys.stop <= ys.start or xs.stop <= xs.start:
                continue
            acc[ys, xs] += col[py, px] * w[py, px, None]
            wsum[ys, xs] += w[py, px, None]
    tex = acc / np.maximum(wsum, 1e-6)
    # low-frequency stains / colour variation across the surface
    noise = ValueNoise(rng)
    h4, w4 = max(2, H // 8), max(2, W // 8)  # a smooth field: computed coarse, then upsampled
    g = torch.stack(torch.meshgrid(torch.arange(h4) / 22.5, torch.arange(w4) / 22.5, indexing="ij"), -1)
    field = cv2.resize(fbm(noise, g, octaves=3).numpy(), (W, H), interpolation=cv2.INTER_LINEAR)[..., None]
    tex = tex * (1.0 + 0.25 * field)
    return np.clip(tex, 0.0, 1.0).astype(np.float32)


def photo_panel(rng: np.random.Generator, name: str, size: tuple[int, int]) -> np.ndarray:
    """A colour photograph resized to ``size`` (H, W), slightly colour-shifted (billboards)."""
    img = load_photo(name)
    out = cv2.resize(img, (size[1], size[0]), interpolation=cv2.INTER_AREA)
    return np.clip(out * rng.uniform(0.85, 1.1, 3).astype(np.float32), 0, 1)


class Texture:
    """A texture with its mip pyramid, sampled with wrap-around at a per-point level.

    Args:
        image: (H, W, 3) linear RGB (or (H, W, C), or (H, W) for a single channel).
        texels_per_metre: how many texels cover one metre of surface (for the level choice).
    """

    def __init__(self, image: np.ndarray, texels_per_metre: float):
        img = torch.as_tensor(np.ascontiguousarray(image), dtype=torch.float32)
        if img.dim() == 2:
            img = img[..., None]
        img = img.permute(2, 0, 1)[None]
        self.levels = [img]
        while min(self.levels[-1].shape[-2:]) > 8 and len(self.levels) < 9:
            self.levels.append(F.avg_pool2d(self.levels[-1], 2))
        # one wrapped texel around every level, so bilinear sampling wraps without seams
        self.padded = [F.pad(level, (1, 1, 1, 1), mode="circular") for level in self.levels]
        self.texels_per_metre = float(texels_per_metre)
        self.shape = tuple(image.shape[:2])

    def _sample_level(self, k: int, uv: torch.Tensor) -> torch.Tensor:
        """uv (P, 2) in texture units (1 = the whole texture, wrapping) -> (P, C) at level k."""
        lv = self.padded[k]
        h, w = lv.shape[-2] - 2, lv.shape[-1] - 2
        u = torch.remainder(uv[:, 0], 1.0) * w + 0.5  # texel coords in the padded image
        v = torch.remainder(uv[:, 1], 1.0) * h + 0.5
        gx = (u + 0.5) / (w + 2) * 2 - 1  # align_corners=False convention
        gy = (v + 0.5) / (h + 2) * 2 - 1
        grid = torch.stack([gx, gy], -1).view(1, 1, -1, 2)
        return F.grid_sample(lv, grid, mode="bilinear", padding_mode="border", align_corners=False)[0, :, 0].T

    def sample(self, uv: torch.Tensor, footprint_m: torch.Tensor) -> torch.Tensor:
        """Trilinear sample. uv (P, 2) texture units; footprint_m (P,) metres per pixel -> (P, C)."""
        lod = torch.log2((footprint_m * self.texels_per_metre).clamp_min(1e-6)).clamp(0, len(self.levels) - 1)
        l0 = lod.floor().long()
        frac = (lod - l0).unsqueeze(-1)
        out = torch.empty(uv.shape[0], self.levels[0].shape[1], dtype=torch.float32)
        for k in torch.bincount(l0, minlength=len(self.levels)).nonzero().squeeze(1).tolist():
            sel = (l0 == k).nonzero().squeeze(1)
            a = self._sample_level(k, uv[sel])
            if k + 1 < len(self.levels):
                b = self._sample_level(k + 1, uv[sel])
                a = a + (b - a) * frac[sel]
            out[sel] = a
        return out
