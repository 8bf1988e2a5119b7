"""Colour models of the paper: per-region K-means, a Gaussian per cluster, and the distance of eq. (3).

A *region* is a background grid triangle or a (camera, mesh triangle) pair. All regions are fitted
at once: pixels arrive flat, ``colours (N, 3)`` with ``region (N,)``, and every step (initialisation,
Lloyd iterations, moments) is a scatter over region * K + cluster, so there is no loop over regions.

Eq. (3): d(c, region) = min(min_k (c - mu_k)^T Sigma_k^-1 (c - mu_k), tau). The quadratic form is
stored expanded as a 10-vector per cluster, w . phi(c) with
phi(c) = [r^2, g^2, b^2, 2rg, 2rb, 2gb, r, g, b, 1], so that evaluating it for a pixel that sees a
region is one gather of ``(K, 10)`` weights and a dot product (phi of the observed colours does
not depend on the pose and is computed once per frame).
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from mocap.errors import ConfigError, InputError

__all__ = [
    "ColourModels",
    "INVALID_DISTANCE",
    "colour_features",
    "fit_colour_models",
    "kmeans_segments",
    "model_distance",
]

# Quadratic-form value of a cluster that does not exist: far above any tau, capped on use.
INVALID_DISTANCE = 1.0e6

# Pixels per chunk when gathering (K, 10) weights per pixel: small enough to stay in cache
# (3 MB), which measured faster than one big gather.
_CHUNK = 1 << 14


class ColourModels(NamedTuple):
    """Gaussian colour models of ``G`` regions with up to ``K`` clusters each.

    means (G, K, 3), covs (G, K, 3, 3) regularized, counts (G, K) long pixels per cluster,
    valid (G, K) bool, weights (G, K, 10) the expanded inverse quadratic form (invalid clusters:
    zeros and INVALID_DISTANCE as constant). ``has_model (G,)`` is ``valid.any(-1)``.
    """

    means: torch.Tensor
    covs: torch.Tensor
    counts: torch.Tensor
    valid: torch.Tensor
    weights: torch.Tensor

    @property
    def n_regions(self) -> int:
        return self.means.shape[0]

    @property
    def has_model(self) -> torch.Tensor:
        return self.valid.any(-1)

    def to(self, device: torch.device | str) -> "ColourModels":
        return ColourModels(*(x.to(device) for x in self))


def colour_features(colours: torch.Tensor) -> torch.Tensor:
    """phi(c) ``(..., 10)`` of colours ``(..., 3)``: the monomials of the expanded quadratic form."""
    if colours.shape[-1] != 3:
        raise InputError(f"colours must have a last dimension of 3, got {tuple(colours.shape)}")
    r, g, b = colours.unbind(-1)
    one = torch.ones_like(r)
    return torch.stack([r * r, g * g, b * b, 2 * r * g, 2 * r * b, 2 * g * b, r, g, b, one], dim=-1)


def _weights(means: torch.Tensor, covs: torch.Tensor, valid: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """(G, K, 10) expanded weights of (c - mu)^T A (c - mu) / scale, A = Sigma^-1 (float64)."""
    a = torch.linalg.inv(covs.double()) / scale
    a = 0.5 * (a + a.transpose(-1, -2))
    mu = means.double()
    am = (a @ mu.unsqueeze(-1)).squeeze(-1)
    const = (mu * am).sum(-1)
    w = torch.stack(
        [a[..., 0, 0], a[..., 1, 1], a[..., 2, 2], a[..., 0, 1], a[..., 0, 2], a[..., 1, 2],
         -2 * am[..., 0], -2 * am[..., 1], -2 * am[..., 2], const],
        dim=-1,
    )
    invalid = torch.zeros_like(w)
    invalid[..., 9] = INVALID_DISTANCE
    return torch.where(valid.unsqueeze(-1), w, invalid).float()


def kmeans_segments(
    colours: torch.Tensor,
    region: torch.Tensor,
    n_regions: int,
    k: int = 5,
    min_pixels_per_cluster: int = 10,
    iters: int = 10,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """K-means of every region's pixels at once.

    colours (N, 3) float, region (N,) long in [0, n_regions). A region with n pixels gets
    ``clamp(n // min_pixels_per_cluster, 1, k)`` clusters (a triangle covering few pixels gets
    fewer). Initial centres: the pixels at evenly spaced luminance quantiles of the region, so the
    result is deterministic. Returns centres (G, K, 3), valid (G, K) bool, assignment (N,) long.
    """
    if k < 1 or min_pixels_per_cluster < 1 or iters < 0:
        raise ConfigError(f"k-means needs k >= 1, min_pixels_per_cluster >= 1, iters >= 0; got {k}, "
                          f"{min_pixels_per_cluster}, {iters}")
    g = n_regions
    n = colours.shape[0]
    counts = torch.bincount(region, minlength=g)[:g]
    kg = (counts // min_pixels_per_cluster).clamp(1, k) * (counts > 0)
    # Sort by (region, luminance): two stable sorts, luminance first.
    lum = colours @ torch.tensor([0.299, 0.587, 0.114], dtype=colours.dtype, device=colours.device)
    o1 = torch.sort(lum, stable=True).indices
    o2 = torch.sort(region[o1], stable=True).indices
    order = o1[o2]
    start = torch.cumsum(counts, 0) - counts
    j = torch.arange(k, device=colours.device).unsqueeze(0)
    valid = j < kg.unsqueeze(1)
    pos = start.unsqueeze(1) + ((j + 0.5) * counts.unsqueeze(1) / kg.clamp_min(1).unsqueeze(1)).long()
    pos = pos.clamp(0, max(n - 1, 0))
    centres = torch.zeros(g, k, 3, dtype=colours.dtype, device=colours.device)
    if n == 0:
        return centres, valid & False, torch.zeros(0, dtype=torch.long, device=colours.device)
    centres = torch.where(valid.unsqueeze(-1), colours[order[pos]], centres)
    assign = torch.zeros(n, dtype=torch.long, device=colours.device)
    absent = (~valid).to(colours.dtype) * 1e9  # (G, K): clusters a region does not have never win
    for it in range(iters + 1):
        # |x - c|^2 = |c|^2 - 2 x.c + const(x): one gather of (N, K, 4) per iteration.
        table = torch.cat([centres, (centres.pow(2).sum(-1) + absent).unsqueeze(-1)], -1)[region]
        d = table[..., 3] - 2.0 * (table[..., :3] * colours.unsqueeze(1)).sum(-1)
        new = d.argmin(1)
        if it > 0 and torch.equal(new, assign):
            break
        assign = new
        if it == iters:
            break
        flat = region * k + assign
        sums = torch.zeros(g * k, 3, dtype=colours.dtype, device=colours.device).index_add_(0, flat, colours)
        cnt = torch.bincount(flat, minlength=g * k)[: g * k].to(colours.dtype)
        moved = (sums / cnt.clamp_min(1).unsqueeze(1)).view(g, k, 3)
        # An emptied cluster keeps its centre (it may win pixels back); moments drop it later.
        centres = torch.where((cnt > 0).view(g, k, 1), moved, centres)
    return centres, valid, assign


def _subsample(region: torch.Tensor, n_regions: int, max_samples: int, seed: int) -> torch.Tensor:
    """Indices keeping at most ``max_samples`` random pixels per region (all of a small one)."""
    n = region.numel()
    gen = torch.Generator().manual_seed(seed)
    perm = torch.randperm(n, generator=gen).to(region.device)
    o = torch.sort(region[perm], stable=True).indices
    order = perm[o]
    counts = torch.bincount(region, minlength=n_regions)[:n_regions]
    start = torch.cumsum(counts, 0) - counts
    rank = torch.arange(n, device=region.device) - start[region[order]]
    return order[rank < max_samples]


def fit_colour_models(
    colours: torch.Tensor,
    region: torch.Tensor,
    n_regions: int,
    k: int = 5,
    cov_eps: float = 1e-3,
    min_pixels_per_cluster: int = 10,
    min_pixels: int = 1,
    iters: int = 10,
    max_samples: int = 1500,
    seed: int = 0,
    scale: float = 1.0,
) -> ColourModels:
    """Fit the Gaussian colour models of ``n_regions`` regions from their pixels.

    colours (N, 3) in [0, 1]; region (N,) long, pixels with region outside [0, n_regions) are
    ignored. Regions with fewer than ``min_pixels`` pixels get no model. Covariances are the
    cluster's (biased) covariance plus ``cov_eps * I``, so a cluster of one pixel is still a valid,
    tight Gaussian. At most ``max_samples`` random pixels per region are used (speed on big
    background triangles; the Gaussians barely change). ``scale`` divides the quadratic form
    (1: eq. 3 as in the paper; a pixel drawn from a cluster's own Gaussian then has a chi-square(3)
    distance, median 2.4, so with tau = 1 wide clusters saturate; 9 puts tau at 3 sigma).
    """
    if colours.ndim != 2 or colours.shape[1] != 3:
        raise InputError(f"colours must have shape (N, 3), got {tuple(colours.shape)}")
    if region.shape != colours.shape[:1]:
        raise InputError(f"region must have shape ({colours.shape[0]},), got {tuple(region.shape)}")
    if n_regions < 1:
        raise InputError(f"n_regions must be >= 1, got {n_regions}")
    if cov_eps <= 0:
        raise ConfigError(f"cov_eps must be > 0, got {cov_eps}")
    if scale <= 0:
        raise ConfigError(f"distance scale must be > 0, got {scale}")
    colours = colours.float()
    region = region.long()
    keep = (region >= 0) & (region < n_regions)
    colours, region = colours[keep], region[keep]
    counts = torch.bincount(region, minlength=n_regions)[:n_regions]
    ok = counts >= max(min_pixels, 1)
    keep = ok[region]
    colours, region = colours[keep], region[keep]
    if max_samples > 0 and region.numel():
        idx = _subsample(region, n_regions, max_samples, seed)
        colours, region = colours[idx], region[idx]
    centres, valid, assign = kmeans_segments(colours, region, n_regions, k, min_pixels_per_cluster, iters)
    g = n_regions
    flat = region * k + assign
    cnt = torch.bincount(flat, minlength=g * k)[: g * k]
    c64 = colours.double()
    s1 = torch.zeros(g * k, 3, dtype=torch.float64, device=colours.device).index_add_(0, flat, c64)
    mean = s1 / cnt.clamp_min(1).unsqueeze(1).double()
    dev = c64 - mean[flat]
    s2 = torch.zeros(g * k, 3, 3, dtype=torch.float64, device=colours.device)
    s2.index_add_(0, flat, dev.unsqueeze(2) * dev.unsqueeze(1))
    cov = s2 / cnt.clamp_min(1).view(-1, 1, 1).double()
    cov = cov + cov_eps * torch.eye(3, dtype=torch.float64, device=colours.device)
    valid = valid & (cnt > 0).view(g, k)
    means = mean.view(g, k, 3)
    covs = cov.view(g, k, 3, 3)
    # Non-existing clusters: a harmless identity so that inversion stays finite.
    eye = torch.eye(3, dtype=torch.float64, device=colours.device).expand_as(covs)
    covs = torch.where(valid.view(g, k, 1, 1), covs, eye)
    means = torch.where(valid.unsqueeze(-1), means, torch.zeros_like(means))
    return ColourModels(means.float(), covs.float(), cnt.view(g, k), valid, _weights(means, covs, valid, scale))


def model_distance(
    features: torch.Tensor,
    region: torch.Tensor,
    weights: torch.Tensor,
    tau: float = 1.0,
) -> torch.Tensor:
    """Eq. (3) for each pixel against the region it sees: min over clusters, capped at ``tau``.

    features (N, 10) = colour_features of the pixels' colours; region (N,) long into the first
    dimension of ``weights (G, K, 10)``; region < 0 (no region, or a region never seen) gives tau.
    Returns (N,). Works in chunks so the gathered (chunk, K, 10) weights stay small.
    """
    if features.shape[:-1] != region.shape or features.shape[-1] != 10:
        raise InputError(f"features (N, 10) and region (N,) disagree: {tuple(features.shape)} vs {tuple(region.shape)}")
    out = torch.full(region.shape, float(tau), dtype=features.dtype, device=features.device)
    g, k = weights.shape[:2]
    flat = weights.reshape(g, k * 10)
    hit = torch.nonzero(region >= 0).squeeze(1)
    for s in range(0, hit.numel(), _CHUNK):
        i = hit[s : s + _CHUNK]
        w = flat.index_select(0, region[i]).view(-1, k, 10)
        d = torch.bmm(w, features[i].unsqueeze(-1)).squeeze(-1).amin(1)
        out[i] = d.clamp(0.0, tau)
    return out
