"""Soft (differentiable) silhouette coverage, in the spirit of SoftRas.

Each front-facing triangle f contributes at pixel p a coverage probability
``D_f(p) = sigmoid(d_f(p) / sigma)``, with ``d_f`` the signed distance (full-resolution pixels,
positive inside) from p to the triangle's projected boundary. The pixel's coverage is the
probability that at least one triangle covers it:

    coverage(p) = 1 - prod_f (1 - D_f(p)) = 1 - exp(-sum_f softplus(d_f(p) / sigma)),

computed through the softplus form, which is exact and stable for any distance. Depth enters
through culling: triangles behind the camera and back faces (hidden by the front of a closed
mesh) do not count, so the soft silhouette converges to the hard one as sigma -> 0.

Memory stays bounded: the grid is cut in tiles of ``tile x tile`` pixels and each triangle
only meets the tiles its bounding box, grown by ``cutoff * sigma``, overlaps (beyond that
distance a triangle's term is below ``softplus(-cutoff)`` ~ e^-cutoff and is dropped); the
(triangle, tile) pairs are processed in chunks. It is meant for refinement (a few poses at
~100x75 px), not for the sampler's batches.
"""

from __future__ import annotations

import torch
import torch.nn.functional as Fn

from mocap.errors import InputError
from renderers.cameras import check_faces
from renderers.rasterize import project


def _signed_distance(px, py, ax, ay, bx, by, cx, cy, area_sign, tiny):
    """Signed distance (N, T) of points (px, py) to triangles (N, 1) corners; + inside."""
    best = None
    inside = None
    for (ux, uy), (vx, vy) in (((ax, ay), (bx, by)), ((bx, by), (cx, cy)), ((cx, cy), (ax, ay))):
        ex, ey = vx - ux, vy - uy
        wx, wy = px - ux, py - uy
        t = ((wx * ex + wy * ey) / (ex * ex + ey * ey).clamp_min(tiny)).clamp(0.0, 1.0)
        dx, dy = wx - t * ex, wy - t * ey
        d2 = dx * dx + dy * dy
        best = d2 if best is None else torch.minimum(best, d2)
        side = (ex * wy - ey * wx) * area_sign >= 0  # on the inner side of this edge
        inside = side if inside is None else inside & side
    dist = torch.sqrt(best + tiny)
    return torch.where(inside, dist, -dist)


def soft_coverage(
    verts: torch.Tensor,
    faces: torch.Tensor,
    K: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    origin: torch.Tensor,
    size: tuple[int, int],
    stride: int = 1,
    sigma: float = 1.0,
    *,
    cull_backfaces: bool = True,
    cutoff: float = 10.0,
    tile: int = 8,
    znear: float = 1e-3,
    max_elements: int = 1 << 21,
) -> torch.Tensor:
    """Per-pixel coverage probability (B, C, H, W) in [0, 1], differentiable w.r.t. ``verts``.

    Args as :func:`renderers.rasterize.rasterize`; ``sigma`` is the sigmoid width in
    full-resolution pixels, ``cutoff`` the distance (in sigmas) beyond which a triangle is
    ignored, ``tile`` the pixel-tile side and ``max_elements`` the (pair x pixel) elements per
    chunk (memory bound; autograd keeps a few floats per element).
    """
    if not (isinstance(sigma, (int, float)) and sigma > 0):
        raise InputError(f"sigma must be a positive number, got {sigma!r}")
    if not (isinstance(tile, int) and tile >= 1):
        raise InputError(f"tile must be a positive int, got {tile!r}")
    if not cutoff > 0:
        raise InputError(f"cutoff must be positive, got {cutoff!r}")
    proj = project(verts, K, R, t, origin, size, stride)
    pts = proj.points  # (3, BC, V), differentiable
    _, BC, V = pts.shape
    faces = check_faces(faces, V, pts.device)
    F = faces.shape[0]
    H, W = proj.grid
    B, C = proj.B, proj.C
    dt, dev = pts.dtype, pts.device
    s = float(stride)
    # corners in full-resolution pixels relative to the rectangle origin: (BC, F, 3) each
    gx = pts[0][:, faces] * s
    gy = pts[1][:, faces] * s
    gz = pts[2][:, faces]
    total = torch.zeros(BC * H * W + 1, dtype=dt, device=dev)  # + 1: sink for off-grid pixels
    with torch.no_grad():
        area = (gx[..., 1] - gx[..., 0]) * (gy[..., 2] - gy[..., 0]) - (gx[..., 2] - gx[..., 0]) * (
            gy[..., 1] - gy[..., 0]
        )
        keep = (gz.min(-1).values > znear) & ((area < 0) if cull_backfaces else (area != 0))
        m = cutoff * sigma
        nty, ntx = -(-H // tile), -(-W // tile)
        span = tile * s  # a tile's extent in full-res pixels
        tx0 = torch.floor((gx.min(-1).values - m) / span).clamp(0, ntx - 1)
        tx1 = torch.floor((gx.max(-1).values + m) / span).clamp(-1, ntx - 1)
        ty0 = torch.floor((gy.min(-1).values - m) / span).clamp(0, nty - 1)
        ty1 = torch.floor((gy.max(-1).values + m) / span).clamp(-1, nty - 1)
        keep &= (tx1 >= tx0) & (ty1 >= ty0)
        tri = keep.reshape(-1).nonzero().squeeze(1)  # flat view * F + f
        ntx_t = (tx1 - tx0 + 1).reshape(-1)[tri].long()
        nty_t = (ty1 - ty0 + 1).reshape(-1)[tri].long()
        npairs = ntx_t * nty_t
        pair_tri = torch.repeat_interleave(npairs)
        local = torch.arange(pair_tri.numel(), device=dev) - (torch.cumsum(npairs, 0) - npairs)[pair_tri]
        ly = torch.div(local, ntx_t[pair_tri], rounding_mode="floor")
        lx = local - ly * ntx_t[pair_tri]
        flat_t = tri[pair_tri]
        tile_x = tx0.reshape(-1)[flat_t].long() + lx
        tile_y = ty0.reshape(-1)[flat_t].long() + ly
        off = torch.arange(tile, device=dev)
        oy, ox = torch.meshgrid(off, off, indexing="ij")
        ox, oy = ox.reshape(1, -1), oy.reshape(1, -1)
    if pair_tri.numel() == 0:
        return torch.zeros(B, C, H, W, dtype=dt, device=dev)
    view = torch.div(flat_t, F, rounding_mode="floor")
    f_idx = flat_t - view * F
    sign = torch.where(area.reshape(-1)[flat_t] < 0, -1.0, 1.0).to(dt).unsqueeze(1)
    chunk = max(1, max_elements // (tile * tile))
    tiny = 1e-12 if dt == torch.float64 else 1e-8
    for c0 in range(0, pair_tri.numel(), chunk):
        sl = slice(c0, c0 + chunk)
        v, f = view[sl], f_idx[sl]
        with torch.no_grad():
            jx = tile_x[sl].unsqueeze(1) * tile + ox  # (n, T*T) grid columns
            iy = tile_y[sl].unsqueeze(1) * tile + oy
            on = (jx < W) & (iy < H)
            dest = torch.where(on, v.unsqueeze(1) * (H * W) + iy * W + jx, BC * H * W)
        px, py = jx.to(dt) * s, iy.to(dt) * s
        ax, bx, cx = (gx[v, f, k].unsqueeze(1) for k in range(3))
        ay, by, cy = (gy[v, f, k].unsqueeze(1) for k in range(3))
        d = _signed_distance(px, py, ax, ay, bx, by, cx, cy, sign[sl], tiny)
        total = total.index_add(0, dest.reshape(-1), Fn.softplus(d / sigma).reshape(-1))
    cov = -torch.expm1(-total[:-1])  # 1 - exp(-sum), precise near 0
    return cov.view(B, C, H, W)
