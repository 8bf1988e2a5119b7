"""Mutation of the ISA particle set: correlated Gaussian steps that shrink with the set.

The covariance of the step is ``c * Cov(particles) + diag(floor^2)``: proportional to the sample
covariance (Gall et al. 2007), so the search narrows as the set concentrates and follows the
correlations of the energy's valley, plus a floor that keeps it from collapsing to a point before
the last iteration. Moves are then brought back inside the joint limits.
"""

from __future__ import annotations

import torch
from torch import Tensor

from mocap.errors import ConfigError

__all__ = ["mutation_covariance", "gaussian_step", "apply_limits"]


def mutation_covariance(particles: Tensor, factor: float, floor: Tensor) -> Tensor:
    """``factor * Cov(particles) + diag(floor^2)``. particles (N, n), floor (n,) -> (n, n) float64."""
    x = particles.detach().to(torch.float64)
    xc = x - x.mean(0, keepdim=True)
    cov = xc.T @ xc / max(x.shape[0] - 1, 1)
    return factor * cov + torch.diag(floor.to(torch.float64) ** 2)


def gaussian_step(cov: Tensor, count: int, generator: torch.Generator, dtype: torch.dtype) -> Tensor:
    """``count`` draws of N(0, cov). cov (n, n) symmetric PSD -> (count, n).

    DoFs with zero variance (a zero row, e.g. a DoF with no spread) get exactly zero steps.
    """
    n = cov.shape[0]
    active = torch.diagonal(cov) > 0
    # jitter relative to the diagonal keeps the Cholesky of a rank-deficient covariance defined
    jitter = 1e-10 * torch.diagonal(cov).clamp_min(0).max().clamp_min(1e-30)
    safe = torch.where(active[:, None] & active[None, :], cov, torch.zeros_like(cov))
    safe = safe + torch.diag(torch.where(active, jitter, torch.ones_like(jitter)))
    L, info = torch.linalg.cholesky_ex(safe)
    if int(info) != 0:  # not PSD by rounding: fall back to the per-DoF variances
        L = torch.diag(torch.diagonal(safe).clamp_min(0).sqrt())
    z = torch.randn(count, n, generator=generator, dtype=torch.float64, device=cov.device)
    step = (z @ L.T) * active
    return step.to(dtype)


def apply_limits(x: Tensor, lower: Tensor, upper: Tensor, mode: str) -> Tensor:
    """Bring particles inside ``[lower, upper]`` per DoF (infinite bounds are no bound).

    ``"clamp"`` puts outside values on the bound; ``"reflect"`` mirrors them back inside (folding
    repeatedly for steps longer than the interval), which keeps the density from piling up on it.
    x (..., n), lower/upper (n,) -> (..., n).
    """
    if mode == "clamp":
        return torch.maximum(torch.minimum(x, upper), lower)
    if mode != "reflect":
        raise ConfigError(f"unknown limit mode {mode!r} (use 'clamp' or 'reflect')")
    finite = torch.isfinite(lower) & torch.isfinite(upper)
    lo = torch.where(finite, lower, torch.zeros_like(lower))
    width = torch.where(finite, upper - lower, torch.ones_like(upper))
    z = torch.remainder(x - lo, 2 * width)  # triangle wave of period 2 * width
    folded = lo + torch.where(z > width, 2 * width - z, z)
    # one-sided bounds reflect once about the finite side
    folded_lo = torch.where(x < lower, 2 * lower - x, x)
    folded_hi = torch.where(x > upper, 2 * upper - x, x)
    one_sided = torch.where(torch.isfinite(lower), folded_lo, folded_hi)
    out = torch.where(finite, folded, torch.where(torch.isfinite(lower) | torch.isfinite(upper), one_sided, x))
    return torch.maximum(torch.minimum(out, upper), lower)  # rounding at the bounds
