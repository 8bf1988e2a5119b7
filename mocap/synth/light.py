"""Illumination over time: sun and sky (Lambert), passing clouds, moving foliage shadows, the flash.

All quantities are per timeline frame, from the first pre-roll frame on (``first`` < 0). The
``changing`` mode lets clouds dim the sun by up to 60 % and shifts its colour over a few
seconds; ``shadows`` adds the shadows of a canopy drifting in the wind (a thresholded noise
field projected along the sun direction, moving at about 1 m/s) that darken the ground and the
actor alike -- the strong moving shadows of the paper's Fig. 13. The actor's own cast shadow
comes from a shadow map (see :mod:`mocap.synth.render`). The flash is a few frames of strong
extra white light at a common real time in every video (the sync protocol).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mocap.synth.noise import PERIOD, ValueNoise, bake_2d, fbm
from mocap.synth.textures import Texture

MODES = ("steady", "changing")
#: The flash starts this many frames before timeline frame 0 and lasts len(FLASH) frames.
FLASH_LEAD = 8
FLASH = (4.0, 2.5, 1.0)


@dataclass
class Lighting:
    """Per-frame light; index k is timeline frame ``first + k``.

    sun_dir (n, 3) unit vector towards the sun; sun (n, 3) and sky (n, 3) linear RGB;
    flash (n,) extra white; the canopy shadow field (None without shadows).
    """

    first: int
    fps: float
    sun_dir: np.ndarray
    sun: np.ndarray
    sky: np.ndarray
    flash: np.ndarray
    canopy: Texture | None
    canopy_scale: float
    canopy_wind: np.ndarray
    canopy_height: float
    canopy_strength: float
    notes: list[str]

    def index(self, t: int) -> int:
        return int(t) - self.first


def make_lighting(rng: np.random.Generator, first: int, n: int, fps: float, mode: str = "steady",
                  shadows: bool = False) -> Lighting:
    """Light for timeline frames first .. first + n - 1."""
    from mocap.errors import InputError

    if mode not in MODES:
        raise InputError(f"unknown light mode '{mode}' (modes: {', '.join(MODES)})")
    t = (np.arange(n) + first) / fps
    elev = np.radians(rng.uniform(30, 60))
    azim = rng.uniform(0, 2 * np.pi)
    if mode == "changing":  # the sun also moves a little (a cloud edge, a turn of the path)
        azim = azim + np.radians(8) * np.sin(2 * np.pi * t / rng.uniform(8, 14))
    sun_dir = np.stack([np.cos(elev) * np.cos(azim) * np.ones_like(t), np.cos(elev) * np.sin(azim) * np.ones_like(t),
                        np.sin(elev) * np.ones_like(t)], -1)
    warm = np.array([1.0, 0.93, 0.82])
    cool = np.array([0.90, 0.95, 1.05])
    # a clear day: direct sun about 4 to 6 times the sky's light on the ground
    sun_level = rng.uniform(2.8, 3.6)
    sky_rgb = np.array([0.30, 0.36, 0.46]) * rng.uniform(0.8, 1.1)
    notes = [f"sun elevation {np.degrees(elev):.0f} deg"]
    if mode == "changing":
        clouds = ValueNoise(rng)
        c = torch.as_tensor(t[:, None] / rng.uniform(1.0, 2.0), dtype=torch.float32)
        # clouds pass every few seconds (a slow wave, so that even a short take sees one) with noise
        wave = 0.5 + 0.5 * np.sin(2 * np.pi * t / rng.uniform(3.0, 6.0) + rng.uniform(0, 2 * np.pi))
        cover = np.clip(0.7 * wave + 0.6 * fbm(clouds, c, octaves=2).numpy(), 0, 1)
        dim = 1.0 - 0.6 * cover ** 1.5
        tint = np.clip(fbm(clouds, c * 0.4 + 50.0, octaves=1).numpy() * 0.5 + 0.5, 0, 1)[:, None]
        sun = sun_level * dim[:, None] * (warm * (1 - tint) + cool * tint)
        sky = sky_rgb[None] * (0.8 + 0.4 * (1 - dim))[:, None]
        notes.append(f"changing light: sun from {dim.min():.2f} to {dim.max():.2f} of full")
    else:
        sun = np.repeat((sun_level * warm)[None], n, 0)
        sky = np.repeat(sky_rgb[None], n, 0)
    flash = np.zeros(n)
    for k, level in enumerate(FLASH):
        i = -FLASH_LEAD + k - first
        if 0 <= i < n:
            flash[i] = level
    canopy = None
    wind = np.zeros(2)
    if shadows:
        # one period of the canopy's fbm, baked once: a frame then samples it bilinearly
        canopy = Texture(bake_2d(ValueNoise(rng), 512, octaves=4).numpy(), 1.0)
        a = rng.uniform(0, 2 * np.pi)
        wind = rng.uniform(0.7, 1.4) * np.array([np.cos(a), np.sin(a)])
        notes.append(f"moving canopy shadows, wind {np.linalg.norm(wind):.1f} m/s")
    return Lighting(first, fps, sun_dir, sun, sky, flash, canopy, float(rng.uniform(1.2, 2.2)), wind,
                    float(rng.uniform(4.0, 6.0)), 0.9 if shadows else 0.0, notes)


def canopy_light(light: Lighting, k: int, points: torch.Tensor) -> torch.Tensor:
    """Fraction (P,) of sunlight through the moving canopy at world points (P, 3), frame index k."""
    if light.canopy is None:
        return torch.ones(points.shape[0])
    d = torch.as_tensor(light.sun_dir[k], dtype=torch.float32)
    # where the sun ray through the point crosses the canopy plane
    s = (light.canopy_height - points[:, 2]) / d[2].clamp_min(0.05)
    xy = points[:, :2] + s[:, None] * d[None, :2]
    tt = (k + light.first) / light.fps
    q = (xy - torch.as_tensor(light.canopy_wind * tt, dtype=torch.float32)) / light.canopy_scale
    f = light.canopy._sample_level(0, q / PERIOD[2])[:, 0]
    leaf = ((f + 0.04) / 0.07).clamp(0, 1)  # sharp-edged patches of shade, about half the area
    return 1.0 - light.canopy_strength * leaf


def shade(light: Lighting, k: int, albedo: torch.Tensor, normals: torch.Tensor, points: torch.Tensor,
          sun_visible: torch.Tensor) -> torch.Tensor:
    """Linear radiance (P, 3) of Lambert surfaces lit by sun, sky and flash at frame index k.

    albedo (P, 3), normals (P, 3) unit (facing the viewer), points (P, 3) world,
    sun_visible (P,) in [0, 1] (the cast-shadow test).
    """
    d = torch.as_tensor(light.sun_dir[k], dtype=torch.float32)
    ndl = (normals @ d).clamp_min(0)
    vis = sun_visible * canopy_light(light, k, points)
    sun = torch.as_tensor(light.sun[k], dtype=torch.float32)
    sky = torch.as_tensor(light.sky[k], dtype=torch.float32)
    hemi = 0.55 + 0.45 * normals[:, 2:3]  # more sky from above than from the ground
    irr = sky[None] * hemi + sun[None] * (ndl * vis)[:, None] + float(light.flash[k])
    return albedo * irr
