"""Model-view consistency, eq. (6) of the paper, for all particles and cameras in one call.

Over the M1 pixels of the bounding rectangle, a pixel the projected mesh covers costs
psi_f / (psi_f + psi_b), an uncovered one psi_b / (psi_f + psi_b) with psi_f = tau. The ratio makes
the cost per pixel lie in [0, 1] whatever the colours: a wrong pose pays where it claims
background-looking pixels or leaves foreground-looking ones, without any segmentation.

psi_f is evaluated only for the triangle each pixel sees (gather of its (K, 10) model weights),
O(B C H W K), never against all triangles.
"""

from __future__ import annotations

import torch

from mocap.appearance.gaussians import model_distance
from mocap.energy.covered import Covered, covered_pixels
from mocap.errors import InputError

__all__ = ["foreground_distance", "model_view_covered", "model_view_energy", "model_view_fast", "pixel_ratio"]


def foreground_distance(
    face_idx: torch.Tensor, features: torch.Tensor, fg_weights: torch.Tensor, tau: float = 1.0
) -> torch.Tensor:
    """psi_f (B, C, H, W): eq. (3) of each pixel's colour against the model of the triangle it sees.

    face_idx (B, C, H, W) long (-1: none); features (C, H, W, 10) colour features of the observed
    pixels; fg_weights (C, F, K, 10). Pixels seeing no triangle, or a triangle the camera has no
    model of (its weights' constant is the invalid one), get tau.
    """
    b, c, h, w = face_idx.shape
    f = fg_weights.shape[1]
    if features.shape != (c, h, w, 10):
        raise InputError(f"features must have shape ({c}, {h}, {w}, 10), got {tuple(features.shape)}")
    if fg_weights.ndim != 4 or fg_weights.shape[0] != c:
        raise InputError(f"fg_weights must have shape ({c}, F, K, 10), got {tuple(fg_weights.shape)}")
    fi = face_idx.long()
    cam = torch.arange(c, device=fi.device).view(1, c, 1, 1)
    region = torch.where((fi >= 0) & (fi < f), cam * f + fi, torch.full_like(fi, -1))
    # Pixel features repeat over particles: index them rather than copying (B, C, H, W, 10).
    hit = torch.nonzero(region.reshape(-1) >= 0).squeeze(1)
    out = torch.full((b * c * h * w,), float(tau), dtype=features.dtype, device=features.device)
    if hit.numel():
        pix = hit % (c * h * w)
        d = model_distance(features.reshape(-1, 10)[pix], region.reshape(-1)[hit], fg_weights.reshape(c * f, *fg_weights.shape[2:]), tau)
        out[hit] = d
    return out.view(b, c, h, w)


def pixel_ratio(covered: torch.Tensor, psi_f: torch.Tensor, psi_b: torch.Tensor, tau: float = 1.0) -> torch.Tensor:
    """Per-pixel cost of eq. (6): psi_f / (psi_f + psi_b) where covered, else psi_b / (tau + psi_b).

    covered (B, C, H, W) bool or a soft coverage in [0, 1] (then the two costs are blended);
    psi_f (B, C, H, W); psi_b (C, H, W). A zero denominator (both distances 0) costs 0.5.
    """
    pb = psi_b.unsqueeze(0)
    den_f = psi_f + pb
    cov_cost = torch.where(den_f > 0, psi_f / den_f.clamp_min(1e-12), torch.full_like(den_f, 0.5))
    unc_cost = pb / (tau + pb)
    if covered.dtype == torch.bool:
        return torch.where(covered, cov_cost, unc_cost)
    return covered * cov_cost + (1 - covered) * unc_cost


def model_view_energy(
    covered: torch.Tensor, psi_f: torch.Tensor, psi_b: torch.Tensor, valid: torch.Tensor, tau: float = 1.0
) -> torch.Tensor:
    """E_mv (B, C), eq. (6): the mean of :func:`pixel_ratio` over each camera's M1 valid pixels.

    covered (B, C, H, W) bool (face_idx >= 0) or soft; psi_f (B, C, H, W); psi_b, valid (C, H, W).
    A camera with no valid pixel contributes 0.
    """
    if psi_f.shape != covered.shape or psi_b.shape != covered.shape[1:] or valid.shape != psi_b.shape:
        raise InputError(
            f"model-view inputs disagree: covered {tuple(covered.shape)}, psi_f {tuple(psi_f.shape)}, "
            f"psi_b {tuple(psi_b.shape)}, valid {tuple(valid.shape)}"
        )
    cost = pixel_ratio(covered, psi_f, psi_b, tau)
    v = valid.unsqueeze(0).to(cost.dtype)
    m1 = valid.flatten(1).sum(1).to(cost.dtype)  # (C,)
    return (cost * v).flatten(2).sum(2) / m1.clamp_min(1)


def model_view_covered(
    cov: Covered, features: torch.Tensor, fg_weights: torch.Tensor, psi_b: torch.Tensor, valid: torch.Tensor,
    tau: float = 1.0,
) -> torch.Tensor:
    """E_mv (B, C) of eq. (6) from the covered entries only (the fast path of the objective).

    Uncovered pixels cost psi_b / (tau + psi_b) whatever the pose, so their sum over the valid
    pixels is computed once per camera; each covered valid pixel then adds the difference of its
    covered and uncovered costs. ``cov`` must list only valid pixels (covered_pixels(face_idx,
    valid)). features (C, H, W, 10), fg_weights (C, F, K, 10), psi_b, valid (C, H, W).
    Equal to :func:`model_view_energy` up to float rounding.
    """
    b_, c_, h, w = cov.shape
    f_ = fg_weights.shape[1]
    flat = cov.cam * (h * w) + cov.pix
    region = torch.where(cov.face < f_, cov.cam * f_ + cov.face, torch.full_like(cov.face, -1))
    psi_f = model_distance(features.reshape(-1, 10)[flat], region, fg_weights.reshape(c_ * f_, *fg_weights.shape[2:]), tau)
    pb = psi_b.reshape(-1)[flat]
    den = psi_f + pb
    cov_cost = torch.where(den > 0, psi_f / den.clamp_min(1e-12), torch.full_like(den, 0.5))
    delta = cov_cost - pb / (tau + pb)
    sums = torch.zeros(b_ * c_, dtype=delta.dtype, device=delta.device).index_add_(0, cov.b * c_ + cov.cam, delta)
    v = valid.to(psi_b.dtype)
    base = (psi_b / (tau + psi_b) * v).flatten(1).sum(1)  # (C,)
    m1 = v.flatten(1).sum(1)
    return (base.unsqueeze(0) + sums.view(b_, c_)) / m1.clamp_min(1)


def model_view_fast(
    face_idx: torch.Tensor, features: torch.Tensor, fg_weights: torch.Tensor, psi_b: torch.Tensor,
    valid: torch.Tensor, tau: float = 1.0,
) -> torch.Tensor:
    """E_mv (B, C) from face_idx (B, C, H, W): :func:`model_view_covered` on its covered pixels."""
    return model_view_covered(covered_pixels(face_idx, valid), features, fg_weights, psi_b, valid, tau)
