"""A differentiable model-view term (eq. 6 through soft coverage), for gradient refinement.

Hard coverage has no useful gradient with respect to the vertices. Here the covered / uncovered
choice of eq. (6) is blended by a soft coverage s in [0, 1] (``renderers.soft_coverage``):

    cost(p) = s(p) psi_f(p) / (psi_f(p) + psi_b(p)) + (1 - s(p)) psi_b(p) / (tau + psi_b(p)),

which equals eq. (6) wherever s is 0 or 1. psi_f comes from the hard rasterization (which triangle
a pixel shows is a discrete choice; the gradient flows through the silhouette, which is what moves
the cost) and is tau outside the hard silhouette, as in eq. (6).
"""

from __future__ import annotations

from typing import Callable

import torch

from mocap.energy.model_view import foreground_distance, model_view_energy
from mocap.energy.observation import FrameObservation
from mocap.errors import InputError

__all__ = ["soft_model_view_energy", "soft_model_view_from_verts"]


def soft_model_view_energy(
    coverage: torch.Tensor, psi_f: torch.Tensor, psi_b: torch.Tensor, valid: torch.Tensor, tau: float = 1.0
) -> torch.Tensor:
    """Soft E_mv (B, C): coverage (B, C, H, W) in [0, 1] (differentiable), psi_f (B, C, H, W) or
    (C, H, W), psi_b and valid (C, H, W). Differentiable in coverage, psi_f and psi_b."""
    if coverage.ndim != 4:
        raise InputError(f"coverage must have shape (B, C, H, W), got {tuple(coverage.shape)}")
    if not coverage.dtype.is_floating_point:
        raise InputError(f"coverage must be floating point, got {coverage.dtype}")
    if psi_f.ndim == 3:
        psi_f = psi_f.unsqueeze(0).expand_as(coverage)
    return model_view_energy(coverage.clamp(0, 1), psi_f, psi_b.to(coverage.dtype), valid, tau)


def soft_model_view_from_verts(
    verts: torch.Tensor,
    faces: torch.Tensor,
    obs: FrameObservation,
    sigma: float = 1.0,
    background: bool = True,
    soft_coverage: Callable | None = None,
    rasterize: Callable | None = None,
) -> torch.Tensor:
    """Soft E_mv (B, C) of verts (B, V, 3), differentiable with respect to verts.

    sigma: the soft-coverage edge width in pixels; background False gives the no-background
    variant (psi_b = tau). soft_coverage / rasterize default to ``renderers.soft_coverage`` /
    ``renderers.rasterize`` (same signatures).
    """
    if soft_coverage is None or rasterize is None:
        import renderers

        soft_coverage = soft_coverage or renderers.soft_coverage
        rasterize = rasterize or renderers.rasterize
    o = obs
    with torch.no_grad():
        frags = rasterize(verts.detach(), faces, o.K, o.R, o.t, o.origin, size=o.size, stride=o.stride)
        psi_f = foreground_distance(frags.face_idx, o.features, o.fg_weights, o.tau)
    cov = soft_coverage(verts, faces, o.K, o.R, o.t, o.origin, size=o.size, stride=o.stride, sigma=sigma)
    psi_b = o.psi_b if background else torch.full_like(o.psi_b, o.tau)
    return soft_model_view_energy(cov, psi_f.to(cov.dtype), psi_b, o.valid, o.tau)
