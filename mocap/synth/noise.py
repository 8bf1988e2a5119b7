"""Seeded, smooth procedural noise (value noise and its fractal sum) in 1, 2 or 3 dimensions.

Used for cloth folds and weave on the actor (evaluated at rest-pose surface points, so the
pattern sticks to the body), cloud and foliage shadows and light changes. Lattice values come
from a seeded periodic table (period ``PERIOD[D]`` lattice cells per axis), so a field is the
same for the same seed, tiles seamlessly, and costs a few gathers per point.
"""

from __future__ import annotations

import numpy as np
import torch

#: Lattice period per dimension (cells per axis): the table holds PERIOD[D] ** D values.
PERIOD = {1: 4096, 2: 256, 3: 64}


class ValueNoise:
    """Value noise in [-1, 1] with C1 (smoothstep) interpolation between lattice points."""

    def __init__(self, seed: int | np.random.Generator):
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.tables = {D: torch.as_tensor(rng.uniform(-1.0, 1.0, P ** D), dtype=torch.float32)
                       for D, P in PERIOD.items()}

    def _lattice(self, ijk: list[torch.Tensor]) -> torch.Tensor:
        P = PERIOD[len(ijk)]
        flat = torch.remainder(ijk[0], P)
        for c in ijk[1:]:
            flat = flat * P + torch.remainder(c, P)
        return self.tables[len(ijk)][flat]

    def __call__(self, p: torch.Tensor) -> torch.Tensor:
        """p (..., D) with D in 1..3 -> (...) noise at the points (lattice spacing 1)."""
        D = p.shape[-1]
        p = p.float()
        base = torch.floor(p)
        f = p - base
        w = f * f * (3 - 2 * f)
        b = base.long()
        out = torch.zeros(p.shape[:-1], dtype=torch.float32, device=p.device)
        for corner in range(1 << D):
            bits = [(corner >> k) & 1 for k in range(D)]
            weight = torch.ones_like(out)
            for k in range(D):
                weight = weight * (w[..., k] if bits[k] else 1 - w[..., k])
            out = out + weight * self._lattice([b[..., k] + bits[k] for k in range(D)])
        return out


def fbm(noise: ValueNoise, p: torch.Tensor, octaves: int = 4, lacunarity: float = 2.0, gain: float = 0.5) -> torch.Tensor:
    """Fractal sum of ``octaves`` noise layers, normalised to about [-1, 1]. p (..., D) -> (...)."""
    total = torch.zeros(p.shape[:-1], dtype=torch.float32, device=p.device)
    amp, norm = 1.0, 0.0
    q = p.float()
    for o in range(octaves):
        # a fixed offset per octave decorrelates the layers' lattices
        total = total + amp * noise(q + 17.13 * (o + 1))
        norm += amp
        amp *= gain
        q = q * lacunarity
    return total / norm


def bake_2d(noise: ValueNoise, size: int, octaves: int = 4) -> torch.Tensor:
    """One full period of 2-D fbm sampled on a size x size grid: (size, size), tiles seamlessly.

    Texel (i, j) holds fbm at noise coordinates (j, i) * PERIOD[2] / size; sampling the result
    with wrap-around at q / PERIOD[2] gives fbm(q) up to bilinear interpolation.
    """
    P = PERIOD[2]
    g = torch.arange(size, dtype=torch.float32) * (P / size)
    q = torch.stack(torch.meshgrid(g, g, indexing="xy"), -1)  # (size, size, 2) = (x, y)
    return fbm(noise, q, octaves=octaves)
