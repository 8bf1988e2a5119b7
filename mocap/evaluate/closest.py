"""Closest point on a triangle mesh, batched: the face and barycentric of each query's nearest
surface point.

The per-pair test follows the Voronoi-region case split of the closest point on a triangle (the
point is nearest to a corner, an edge or the interior); all (point, face) pairs of a chunk are
evaluated at once and the nearest face is taken per point.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from mocap.errors import InputError


class SurfacePoints(NamedTuple):
    """face (N,) long; bary (N, 3) weights of ``faces[face]``'s corners; distance (N,)."""

    face: torch.Tensor
    bary: torch.Tensor
    distance: torch.Tensor


def _safe_div(num: torch.Tensor, den: torch.Tensor) -> torch.Tensor:
    # Degenerate triangles give 0/0 in regions that are then never selected; keep them finite.
    tiny = torch.finfo(den.dtype).tiny
    den = torch.where(den.abs() < tiny, torch.full_like(den, tiny), den)
    return num / den


def closest_on_triangles(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """Barycentrics of the closest point on triangle (a, b, c) to p, for broadcast batches.

    p, a, b, c: (..., 3) broadcasting together -> bary (..., 3), weights of a, b, c.
    """
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    zero, one = torch.zeros_like(d1), torch.ones_like(d1)

    # Interior (the default), then the regions in reverse order of precedence so that the
    # corner tests, which win ties, are applied last.
    den = va + vb + vc
    v, w = _safe_div(vb, den), _safe_div(vc, den)
    bary = torch.stack([1 - v - w, v, w], -1)

    def put(mask: torch.Tensor, value: torch.Tensor) -> None:
        nonlocal bary
        bary = torch.where(mask[..., None], value, bary)

    e43, e56 = d4 - d3, d5 - d6
    w_bc = _safe_div(e43, e43 + e56)
    put((va <= 0) & (e43 >= 0) & (e56 >= 0), torch.stack([zero, 1 - w_bc, w_bc], -1))
    w_ac = _safe_div(d2, d2 - d6)
    put((vb <= 0) & (d2 >= 0) & (d6 <= 0), torch.stack([1 - w_ac, zero, w_ac], -1))
    put((d6 >= 0) & (d5 <= d6), torch.stack([zero, zero, one], -1))
    v_ab = _safe_div(d1, d1 - d3)
    put((vc <= 0) & (d1 >= 0) & (d3 <= 0), torch.stack([1 - v_ab, v_ab, zero], -1))
    put((d3 >= 0) & (d4 <= d3), torch.stack([zero, one, zero], -1))
    put((d1 <= 0) & (d2 <= 0), torch.stack([one, zero, zero], -1))
    return bary


def closest_points(
    points: torch.Tensor, vertices: torch.Tensor, faces: torch.Tensor, max_pairs: int = 1_000_000
) -> SurfacePoints:
    """Nearest point on the mesh surface of each query point.

    Args:
        points: (N, 3) query points.
        vertices: (V, 3) mesh vertices; faces: (F, 3) long vertex indices.
        max_pairs: (point, face) pairs evaluated at once (memory bound: ~300 bytes a pair in float64).
    Returns:
        :class:`SurfacePoints` with face (N,), bary (N, 3), distance (N,).
    """
    if points.dim() != 2 or points.shape[-1] != 3:
        raise InputError(f"points must have shape (N, 3), got {tuple(points.shape)}")
    if vertices.dim() != 2 or vertices.shape[-1] != 3:
        raise InputError(f"vertices must have shape (V, 3), got {tuple(vertices.shape)}")
    if faces.dim() != 2 or faces.shape[-1] != 3 or faces.shape[0] == 0:
        raise InputError(f"faces must have shape (F, 3) with F > 0, got {tuple(faces.shape)}")
    faces = faces.to(device=vertices.device, dtype=torch.long)
    if int(faces.min()) < 0 or int(faces.max()) >= vertices.shape[0]:
        raise InputError(f"faces index vertices outside 0..{vertices.shape[0] - 1}")
    points = points.to(vertices)
    tri = vertices[faces]  # (F, 3, 3)
    a, b, c = tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]
    step = max(1, max_pairs // faces.shape[0])
    out_face, out_bary, out_dist = [], [], []
    for start in range(0, points.shape[0], step):
        p = points[start : start + step, None]  # (n, 1, 3)
        bary = closest_on_triangles(p, a, b, c)  # (n, F, 3)
        q = (bary[..., None] * tri[None]).sum(-2)  # (n, F, 3)
        d2 = ((q - p) ** 2).sum(-1)
        best = d2.argmin(-1)  # (n,)
        rows = torch.arange(best.shape[0], device=best.device)
        out_face.append(best)
        out_bary.append(bary[rows, best])
        out_dist.append(d2[rows, best].sqrt())
    return SurfacePoints(torch.cat(out_face), torch.cat(out_bary), torch.cat(out_dist))


def surface_points(vertices: torch.Tensor, faces: torch.Tensor, face: torch.Tensor, bary: torch.Tensor) -> torch.Tensor:
    """Points given by face + barycentric on (possibly animated) vertices.

    vertices (..., V, 3); faces (F, 3); face (M,); bary (M, 3) -> (..., M, 3).
    """
    corners = vertices[..., faces.to(vertices.device)[face.to(vertices.device)], :]  # (..., M, 3, 3)
    return (bary.to(vertices)[..., None] * corners).sum(-2)
