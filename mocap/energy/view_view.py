"""View-view consistency, eq. (7) of the paper, for all particles and ordered camera pairs at once.

For every pixel covered in camera m, the 3D mesh point under it is projected into camera n. If the
triangle camera n sees there is within ``hops`` triangles (triangle-hop geodesic) of the first one,
the two cameras look at the same surface and the cost is their RGB distance capped at tau;
otherwise (occluded, off the mesh, out of the window) the cost is tau. The sum is normalized by the
M2 covered pixels of camera m. Unlike eq. (6) this needs no appearance model, so it survives
illumination changes between the key frames and the current frame.
"""

from __future__ import annotations

from typing import Callable

import torch

from mocap.body.topology import TriangleNeighbourhood, within_hops
from mocap.energy.covered import Covered, covered_pixels
from mocap.errors import InputError

__all__ = ["HopTest", "view_view_energy"]

# Largest F for a dense (F, F) bool membership table (F = 8192: 64 MB); beyond it, binary search.
_DENSE_MAX_FACES = 8192


class HopTest:
    """Batched "is b within ``hops`` triangles of a?" for one mesh, the fastest way that fits.

    For body meshes (F ~ 5000) a dense (F, F) bool table (25 MB) turns each query into a gather;
    larger meshes use the sorted pair table of :func:`mocap.body.topology.within_hops`.
    ``hops=None`` accepts every pair of valid triangles (the "no geodesic test" variant).
    """

    def __init__(self, neighbourhood: TriangleNeighbourhood | None, hops: int | None = 5, n_faces: int | None = None):
        self.neighbourhood = neighbourhood
        self.hops = hops
        self.table: torch.Tensor | None = None
        if hops is None:
            if n_faces is None and neighbourhood is None:
                raise InputError("HopTest without a geodesic test still needs n_faces")
            self.n_faces = n_faces if n_faces is not None else neighbourhood.n_faces
            return
        if neighbourhood is None:
            raise InputError("the view-view geodesic test needs a TriangleNeighbourhood")
        if hops > neighbourhood.max_hops:
            raise InputError(f"hops={hops} exceeds the neighbourhood's max_hops={neighbourhood.max_hops}")
        self.n_faces = neighbourhood.n_faces
        if self.n_faces <= _DENSE_MAX_FACES:
            f = self.n_faces
            keep = neighbourhood.hops.long() <= hops
            table = torch.zeros(f * f, dtype=torch.bool)
            table[neighbourhood.keys[keep]] = True
            self.table = table

    def __call__(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """a, b broadcastable long triangle ids (-1 or out of range: False) -> bool."""
        f = self.n_faces
        ok = (a >= 0) & (a < f) & (b >= 0) & (b < f)
        if self.hops is None:
            return ok
        if self.table is not None:
            if self.table.device != a.device:
                self.table = self.table.to(a.device)  # once: the table then lives where the queries do
            key = a.clamp(0, f - 1) * f + b.clamp(0, f - 1)
            return ok & self.table[key]
        return within_hops(self.neighbourhood, a, b, self.hops)


def view_view_energy(
    points: torch.Tensor,
    face_idx: torch.Tensor,
    colours: torch.Tensor,
    valid: torch.Tensor,
    K: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    origin: torch.Tensor,
    stride: int,
    same_surface: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    tau: float = 1.0,
    covered: Covered | None = None,
) -> torch.Tensor:
    """E_vv (B, C, C), eq. (7): entry [b, m, n] is the term of ordered pair (m, n); diagonal 0.

    points (B, C, H, W, 3) world points under each pixel (renderers.points_under_pixels);
    face_idx (B, C, H, W) long; colours (C, H, W, 3) observed; valid (C, H, W) bool (pixels outside
    the rectangle or image neither count in M2 nor match); K, R (C, 3, 3), t (C, 3);
    origin (C, 2) window origins; stride: window step; same_surface(a, b) -> bool, e.g. a
    :class:`HopTest`; covered: the batch's :func:`covered_pixels` (face_idx, valid) if already
    listed. The colour of camera n is taken at the nearest window pixel to the projection.
    A camera m that covers no pixel (M2 = 0) gets tau for its pairs: a pose invisible to a camera
    must not look consistent. Loops over the C (C - 1) camera pairs only; each pair is one
    batched pass over camera m's covered pixels of all particles.
    """
    bsz, c, h, w = face_idx.shape
    if points.shape != (bsz, c, h, w, 3):
        raise InputError(f"points must have shape {(bsz, c, h, w, 3)}, got {tuple(points.shape)}")
    if colours.shape != (c, h, w, 3) or valid.shape != (c, h, w):
        raise InputError(f"colours/valid must be ({c}, {h}, {w}, 3)/({c}, {h}, {w}), got "
                         f"{tuple(colours.shape)}/{tuple(valid.shape)}")
    dev = face_idx.device
    out = torch.zeros(bsz, c, c, dtype=colours.dtype, device=dev)
    if c < 2:
        return out
    cov = covered if covered is not None else covered_pixels(face_idx, valid)
    # P = K [R | t] per camera, and the window origin: projection is one small GEMM per pair.
    proj = K @ torch.cat([R, t.unsqueeze(-1)], -1)  # (C, 3, 4)
    org = origin.to(dev).to(points.dtype)
    fi_flat = face_idx.reshape(-1)
    valid_flat = valid.reshape(c, -1)
    col_flat = colours.reshape(c, -1, 3)
    pts_flat = points.reshape(-1, 3)
    hw = h * w
    m2 = torch.zeros(bsz, c, dtype=colours.dtype, device=dev)
    for m in range(c):
        sl = cov.camera(m)
        bm, pm, fm = cov.b[sl], cov.pix[sl], cov.face[sl]
        if bm.numel() == 0:
            continue
        m2[:, m] = torch.bincount(bm, minlength=bsz).to(colours.dtype)
        p = pts_flat[(bm * c + m) * hw + pm]  # (Nm, 3)
        c_m = col_flat[m][pm]
        for n in range(c):
            if n == m:
                continue
            uvw = p @ proj[n, :, :3].T + proj[n, :, 3]
            z = uvw[:, 2]
            front = z > 1e-9
            zs = torch.where(front, z, torch.ones_like(z))
            jj = torch.floor((uvw[:, 0] / zs - org[n, 0]) / stride + 0.5)
            ii = torch.floor((uvw[:, 1] / zs - org[n, 1]) / stride + 0.5)
            inside = front & (jj >= 0) & (jj < w) & (ii >= 0) & (ii < h)
            pn = ii.clamp(0, h - 1).long() * w + jj.clamp(0, w - 1).long()
            f_n = fi_flat[(bm * c + n) * hw + pn]
            ok = inside & valid_flat[n][pn] & same_surface(fm, f_n)
            dist = (c_m - col_flat[n][pn]).norm(dim=-1).clamp_max(tau)
            cost = torch.where(ok, dist, torch.full_like(dist, tau))
            out[:, m, n] = torch.zeros(bsz, dtype=cost.dtype, device=dev).index_add_(0, bm, cost)
    out = torch.where(m2.unsqueeze(-1) > 0, out / m2.unsqueeze(-1).clamp_min(1), torch.full_like(out, tau))
    eye = torch.eye(c, dtype=torch.bool, device=dev)
    return out.masked_fill(eye, 0.0)
