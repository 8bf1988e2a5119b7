"""Silhouette contour: the mesh edges whose projection is the visible outline.

A contour edge of a closed mesh, seen from a camera, separates a front-facing from a
back-facing triangle (for an open mesh, a boundary edge of a front face also counts). It lies
on the projected outline when nothing nearer hides it, which is checked against the z-buffer:
the edge's midpoint must not be behind the visible surface at its pixel (with a relative depth
tolerance), and its pixel must not be covered by a triangle other than the edge's own faces at
a clearly nearer depth. Edges whose outer side (one pixel along the outline normal) is empty
lie on the outer boundary of the silhouette mask (``outer``).

Results are padded per (pose, camera) to the largest count, with a mask; positions and normals
are differentiable with respect to the vertices (the selection is not).
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from mocap.errors import InputError
from renderers.cameras import check_faces, check_verts
from renderers.fragments import Fragments
from renderers.rasterize import project, rasterize


class MeshEdges(NamedTuple):
    """Unique undirected edges of a triangle mesh.

    verts: (E, 2) long vertex ids; faces: (E, 2) long adjacent faces (-1 for a boundary edge);
    opposite: (E, 2) long, the vertex of each adjacent face not on the edge (-1 if none).
    """

    verts: torch.Tensor
    faces: torch.Tensor
    opposite: torch.Tensor


def mesh_edges(faces: torch.Tensor) -> MeshEdges:
    """Edges of a mesh (each shared by at most two faces; non-manifold edges are refused)."""
    faces = torch.as_tensor(faces).long()
    F = faces.shape[0]
    a = faces[:, [0, 1, 2]].reshape(-1)
    b = faces[:, [1, 2, 0]].reshape(-1)
    opp = faces[:, [2, 0, 1]].reshape(-1)
    fid = torch.arange(F, device=faces.device).repeat_interleave(3)
    lo, hi = torch.minimum(a, b), torch.maximum(a, b)
    n = int(faces.max()) + 1 if F else 1
    key = lo * n + hi
    order = torch.argsort(key, stable=True)
    key_s = key[order]
    uniq, inv, counts = torch.unique_consecutive(key_s, return_inverse=True, return_counts=True)
    if counts.numel() and int(counts.max()) > 2:
        raise InputError("mesh has non-manifold edges (shared by more than two faces)")
    E = uniq.numel()
    first = torch.cumsum(counts, 0) - counts
    slot = torch.arange(key_s.numel(), device=faces.device) - first[inv]
    ef = torch.full((E, 2), -1, dtype=torch.long, device=faces.device)
    eo = torch.full((E, 2), -1, dtype=torch.long, device=faces.device)
    ef[inv, slot] = fid[order]
    eo[inv, slot] = opp[order]
    ev = torch.stack([uniq // n, uniq % n], dim=1)
    return MeshEdges(ev, ef, eo)


class Contour(NamedTuple):
    """Outline edges per (pose, camera), padded to M = the largest count.

    edge_idx: (B, C, M, 2) long, the edge's vertex ids (-1 padding).
    mesh_edge: (B, C, M) long, index into :class:`MeshEdges` (-1 padding).
    alpha: (B, C, M) position of the contour point along the edge (0.5: its midpoint).
    uv: (B, C, M, 2) image coordinates (full-res pixels) of the contour point.
    normal: (B, C, M, 2) unit 2D outline normal, pointing out of the silhouette.
    mask: (B, C, M) bool, a real, visible outline edge.
    outer: (B, C, M) bool, on the outer boundary of the silhouette mask.
    p0, p1: (B, C, M, 2) image coordinates of the edge ends.
    depth: (B, C, M) camera depth of the contour point.
    vertex_mask: (B, C, V) bool, vertices on a visible outline edge.
    """

    edge_idx: torch.Tensor
    mesh_edge: torch.Tensor
    alpha: torch.Tensor
    uv: torch.Tensor
    normal: torch.Tensor
    mask: torch.Tensor
    outer: torch.Tensor
    p0: torch.Tensor
    p1: torch.Tensor
    depth: torch.Tensor
    vertex_mask: torch.Tensor


def silhouette_contour(
    verts: torch.Tensor,
    faces: torch.Tensor,
    K: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    origin: torch.Tensor | None = None,
    size: tuple[int, int] | None = None,
    stride: int = 1,
    *,
    image_size: tuple[int, int] | None = None,
    fragments: Fragments | None = None,
    edges: MeshEdges | None = None,
    depth_tol: float = 0.02,
) -> Contour:
    """Visible outline edges of B posed meshes in C cameras.

    Args as :func:`renderers.rasterize.rasterize`; or, instead of ``origin`` / ``size``, the
    whole image ``image_size = (H, W)``. ``fragments`` (the same poses, cameras and rectangle)
    and ``edges`` (:func:`mesh_edges` of ``faces``) are reused when given. ``depth_tol`` is the
    relative depth margin of the visibility test (an outline edge is tangent to the surface,
    so the z-buffer at its pixel holds about its own depth).
    """
    if size is None:
        if image_size is None:
            raise InputError("silhouette_contour needs size (with origin) or image_size")
        size = image_size
    if origin is None:
        C0 = K.shape[-3] if isinstance(K, torch.Tensor) and K.dim() >= 3 else 1
        origin = torch.zeros(C0, 2, dtype=torch.long)
    verts = check_verts(verts)
    B, V, _ = verts.shape
    faces = check_faces(faces, V, verts.device)
    if edges is None:
        edges = mesh_edges(faces)
    proj = project(verts, K, R, t, origin, size, stride)
    C = proj.C
    H, W = proj.grid
    if fragments is None:
        fragments = rasterize(verts.detach(), faces, K, R, t, origin, size, stride)
    elif tuple(fragments.face_idx.shape) != (B, C, H, W):
        raise InputError(
            f"fragments have shape {tuple(fragments.face_idx.shape)}, expected {(B, C, H, W)}"
        )
    xy = proj.grid_xy()  # (B, C, V, 2) grid units, differentiable
    z = proj.depth()  # (B, C, V)
    ev, ef, eo = edges.verts, edges.faces, edges.opposite
    with torch.no_grad():
        # facing per (pose, camera, face) from the signed area in the y-down image
        g = xy.detach()
        c0, c1, c2 = (g[:, :, faces[:, k]] for k in range(3))
        area = (c1[..., 0] - c0[..., 0]) * (c2[..., 1] - c0[..., 1]) - (c2[..., 0] - c0[..., 0]) * (
            c1[..., 1] - c0[..., 1]
        )
        zf = torch.stack([z.detach()[:, :, faces[:, k]] for k in range(3)], -1).min(-1).values
        front = (area < 0) & (zf > 0)
        f0, f1 = ef[:, 0], ef[:, 1]
        fr0 = front[:, :, f0]
        fr1 = torch.where(f1 >= 0, front[:, :, f1.clamp_min(0)], torch.zeros_like(fr0))
        cand = fr0 != fr1  # front/back pair, or a boundary edge of a front face
        # the front face of the pair and its opposite vertex orient the outline normal
        front_face = torch.where(fr0, f0, f1.clamp_min(0))
        opp = torch.where(fr0, eo[:, 0], eo[:, 1].clamp_min(0))
    pa, pb = xy[:, :, ev[:, 0]], xy[:, :, ev[:, 1]]  # (B, C, E, 2)
    po = torch.gather(xy, 2, opp.unsqueeze(-1).expand(B, C, -1, 2))  # opposite corner
    e = pb - pa
    nrm = torch.stack([e[..., 1], -e[..., 0]], dim=-1)
    mid = 0.5 * (pa + pb)
    inward = ((po - mid) * nrm).sum(-1, keepdim=True)
    nrm = torch.where(inward > 0, -nrm, nrm)
    nrm = nrm / nrm.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    zmid = 0.5 * (z[:, :, ev[:, 0]] + z[:, :, ev[:, 1]])
    with torch.no_grad():
        m = mid.detach()
        zm = zmid.detach()
        j = m[..., 0].round().long()
        i = m[..., 1].round().long()
        on_grid = (j >= 0) & (j < W) & (i >= 0) & (i < H) & (zm > 0)
        jc, ic = j.clamp(0, W - 1), i.clamp(0, H - 1)
        flat = (ic * W + jc).view(B, C, -1)
        zbuf = fragments.depth.reshape(B, C, H * W)
        fbuf = fragments.face_idx.reshape(B, C, H * W)
        zpix = torch.gather(zbuf, 2, flat)
        fpix = torch.gather(fbuf, 2, flat)
        own = (fpix == front_face) | (fpix == torch.where(f1 >= 0, f1, -2))
        visible = own | (zpix >= zm * (1.0 - depth_tol))
        mask = cand & on_grid & visible
        # outer side: one grid pixel along the normal
        q = m + nrm.detach() * 1.0
        jo, io = q[..., 0].round().long(), q[..., 1].round().long()
        inside_o = (jo >= 0) & (jo < W) & (io >= 0) & (io < H)
        flat_o = (io.clamp(0, H - 1) * W + jo.clamp(0, W - 1)).view(B, C, -1)
        outer = mask & (~inside_o | (torch.gather(fbuf, 2, flat_o) < 0))
        # pad: visible edges first, in edge order
        order = torch.sort((~mask).to(torch.int8), dim=-1, stable=True).indices
        n = mask.sum(-1)
        Emax = int(n.max()) if n.numel() else 0
        order = order[..., :Emax]
        keep = torch.gather(mask, 2, order)
        vm_src = mask.unsqueeze(-1).expand(B, C, -1, 2).reshape(B, C, -1).to(torch.int32)
        hits = torch.zeros(B, C, V, dtype=torch.int32, device=verts.device)
        hits.scatter_add_(2, ev.reshape(1, 1, -1).expand(B, C, -1), vm_src)
        vmask = hits > 0

    def take(x):
        idx = order.view(*order.shape, *([1] * (x.dim() - 3))).expand(*order.shape, *x.shape[3:])
        return torch.gather(x, 2, idx)

    o = proj.origin.to(xy.dtype).view(1, C, 1, 2)
    s = float(stride)
    img = lambda p: p * s + o  # noqa: E731  grid -> full-image pixels
    mesh_edge = torch.where(keep, order, torch.full_like(order, -1))
    ev_b = take(ev.unsqueeze(0).unsqueeze(0).expand(B, C, -1, 2))
    edge_idx = torch.where(keep.unsqueeze(-1), ev_b, torch.full_like(ev_b, -1))
    p0, p1 = img(take(pa)), img(take(pb))
    return Contour(
        edge_idx=edge_idx,
        mesh_edge=mesh_edge,
        alpha=torch.full(keep.shape, 0.5, dtype=xy.dtype, device=xy.device),
        uv=0.5 * (p0 + p1),
        normal=take(nrm),
        mask=keep,
        outer=take(outer) & keep,
        p0=p0,
        p1=p1,
        depth=take(zmid),
        vertex_mask=vmask,
    )
