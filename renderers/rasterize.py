"""Batched hard rasterization with a z-buffer: B poses x C cameras in one call.

Pipeline (all B*C views at once, no per-view Python loop; kernels in :mod:`renderers.kernels`):

1. project every vertex into every view (float64 arithmetic, one batched matmul), planes
   ``(3, B*C, V)`` of grid column, grid row, depth;
2. gather every face's corners in every view with one ``index_select`` -> ``(3, B*C, 3, F)``;
   per (view, face), dense: cull (near plane / behind the camera, back face, off the grid,
   zero area) and count the groups of 4 grid rows its bounding box spans;
3. per (triangle, row group) "item": the triangle's setup, reduced to two lower and two
   upper column bounds linear in the row; per (item, row): the covered column span -- the
   samples enumerated are the covered ones, not the bounding box, so the work follows the
   covered area at every stride;
4. per covered sample: a 64-bit key ``(INT32_MAX - bits(1/z)) << 32 | triangle``, reduced per
   pixel with ``scatter_reduce(amin)`` -- one z-buffer pass, ties to the lower triangle;
5. only for the samples that won their pixel: perspective-correct barycentrics and depth,
   scattered into the outputs.

Memory is bounded by the covered samples, never (B, F, H, W): beyond ``max_samples`` samples
the items are processed in chunks. A ``background`` rendering (e.g. the static part of the
body, rendered once) can seed the z-buffer, so that only the moving part is rasterized per
pose; ``face_subset`` then also limits the projection to that part's vertices. Triangles that
cross the near plane are dropped, not clipped: tessellate geometry that reaches behind a camera.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import torch

from mocap.errors import InputError
from renderers import kernels as K_
from renderers.cameras import (
    check_cameras,
    check_faces,
    check_verts,
    grid_shape,
)
from renderers.fragments import Fragments

DEFAULT_MAX_SAMPLES = 1 << 23  # covered samples per chunk: ~200 MB of temporaries at most


class Projection(NamedTuple):
    """Vertices of B poses projected into C cameras' output grids.

    points: (3, B * C, V) planes of grid column, grid row and camera depth; view b * C + c.
    """

    points: torch.Tensor
    B: int
    C: int
    origin: torch.Tensor
    size: tuple[int, int]
    stride: int

    @property
    def grid(self) -> tuple[int, int]:
        return grid_shape(self.size, self.stride)

    def grid_xy(self) -> torch.Tensor:
        """(B, C, V, 2) output-grid coordinates (column, row)."""
        return self.points[:2].permute(1, 2, 0).reshape(self.B, self.C, -1, 2)

    def depth(self) -> torch.Tensor:
        """(B, C, V) camera depth."""
        return self.points[2].reshape(self.B, self.C, -1)

    def image_xy(self) -> torch.Tensor:
        """(B, C, V, 2) full-image pixel coordinates."""
        o = self.origin.to(self.points.dtype).view(1, self.C, 1, 2)
        return self.grid_xy() * self.stride + o


def project(verts, K, R, t, origin, size, stride: int = 1) -> Projection:
    """Project (B, V, 3) world vertices into C cameras' grids (see :mod:`renderers.cameras`).

    The arithmetic runs in float64 (it is cheap: B * C * V points) and is stored in the
    vertices' dtype, so float32 grid coordinates carry only their own rounding. Points at
    z = 0 get inf/nan coordinates; the rasterizer culls them by depth.
    """
    verts = check_verts(verts)
    B, V, _ = verts.shape
    cams = check_cameras(K, R, t, origin, size, stride, B, verts.dtype, verts.device)
    C = cams.K.shape[1]
    f64 = torch.float64
    Kd, Rd, td = cams.K.to(f64), cams.R.to(f64), cams.t.to(f64)
    # grid coordinates are a projective map of the world point: fold K, the rectangle origin and
    # the stride into one 3x4 matrix per view, h = M x + m, grid = h[:2] / h[2], depth = h[2]
    o = cams.origin.to(f64)
    A = torch.zeros(C, 3, 3, dtype=f64, device=verts.device)
    A[:, 0, 0] = 1.0 / stride
    A[:, 1, 1] = 1.0 / stride
    A[:, 0, 2] = -o[:, 0] / stride
    A[:, 1, 2] = -o[:, 1] / stride
    A[:, 2, 2] = 1.0
    M = A @ Kd @ Rd  # (B, C, 3, 3)
    m = (A @ Kd @ td.unsqueeze(-1)).squeeze(-1)  # (B, C, 3)
    Mt = M.reshape(B, C * 3, 3).transpose(1, 2)
    h = torch.baddbmm(m.reshape(B, 1, C * 3), verts.to(f64), Mt)  # (B, V, C * 3)
    h = h.view(B, V, C, 3).permute(3, 0, 2, 1)  # (3, B, C, V)
    z = h[2]
    iz = 1.0 / z
    pts = torch.stack([h[0] * iz, h[1] * iz, z], dim=0).to(verts.dtype)
    return Projection(pts.reshape(3, B * C, V), B, C, cams.origin, cams.size, stride)


def _subset(faces: torch.Tensor, face_subset) -> tuple[torch.Tensor, torch.Tensor]:
    F = faces.shape[0]
    if face_subset is None:
        return faces, torch.arange(F, device=faces.device)
    s = torch.as_tensor(face_subset, device=faces.device)
    if s.dtype == torch.bool:
        if s.shape != (F,):
            raise InputError(f"a boolean face_subset must have shape ({F},), got {tuple(s.shape)}")
        s = s.nonzero().squeeze(1)
    elif s.is_floating_point() or s.dim() != 1:
        raise InputError("face_subset must be a 1-D tensor of face indices or an (F,) mask")
    s = s.long()
    if s.numel() and (int(s.min()) < 0 or int(s.max()) >= F):
        raise InputError(f"face_subset indexes faces outside [0, {F})")
    return faces[s], s


_WORKSPACE: dict[tuple, torch.Tensor] = {}


def _workspace(name: str, n: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """A reused internal buffer of >= n elements (one per thread): a fresh 100 MB z-buffer per
    call costs more in page faults than the z-buffer pass itself. Never returned to callers."""
    k = (name, dtype, str(device), threading.get_ident())
    buf = _WORKSPACE.get(k)
    if buf is None or buf.numel() < n:
        _WORKSPACE.pop(k, None)
        buf = torch.empty(n, dtype=dtype, device=device)
        _WORKSPACE[k] = buf
    return buf[:n]


def _background_keys(bg: Fragments) -> torch.Tensor:
    """z-buffer keys (B_bg, C, H, W) of a background's depth, marked as background."""
    d = bg.depth.to(torch.float32)
    w = torch.where(torch.isfinite(d) & (d > 0), 1.0 / d, torch.zeros_like(d)).clamp_min(1e-30)
    hi = (2147483647 - w.view(torch.int32)).to(torch.int64)
    return torch.where(torch.isfinite(d), (hi << 32) | K_.BACKGROUND_LOW, K_.KEY_NONE)


def _outputs(out, B, C, H, W, dt, dev):
    """Flat output buffers: fresh, or the caller's ``out`` fragments recycled."""
    P = B * C * H * W
    if out is None:
        return (
            torch.empty((P,), dtype=torch.int64, device=dev),
            torch.empty((P * 3,), dtype=dt, device=dev),
            torch.empty((P,), dtype=dt, device=dev),
        )
    if not isinstance(out, Fragments):
        raise InputError(f"out must be Fragments, got {type(out).__name__}")
    want = (B, C, H, W)
    ok = (
        tuple(out.face_idx.shape) == want
        and tuple(out.bary.shape) == want + (3,)
        and tuple(out.depth.shape) == want
        and out.face_idx.dtype == torch.int64
        and out.bary.dtype == dt
        and out.depth.dtype == dt
        and all(x.is_contiguous() and x.device == dev for x in (out.face_idx, out.bary, out.depth))
    )
    if not ok:
        raise InputError(f"out does not match this rendering: need contiguous {want} buffers of {dt}")
    return out.face_idx.view(-1), out.bary.view(-1), out.depth.view(-1)


def _check_background(bg, B, C, H, W, origin, size, stride, faces, num_verts):
    if not isinstance(bg, Fragments):
        raise InputError(f"background must be Fragments, got {type(bg).__name__}")
    if bg.face_idx.shape[0] not in (1, B) or tuple(bg.face_idx.shape[1:]) != (C, H, W):
        raise InputError(
            f"background has shape {tuple(bg.face_idx.shape)}, expected (1 or {B}, {C}, {H}, {W})"
        )
    if bg.stride != stride or tuple(bg.size) != tuple(size) or not torch.equal(
        bg.origin.cpu(), origin.cpu()
    ):
        raise InputError("background samples a different rectangle (origin, size or stride)")
    if bg.num_verts != num_verts or bg.faces.shape != faces.shape:
        raise InputError("background was rendered from a different mesh")


def rasterize_projection(
    proj: Projection,
    faces: torch.Tensor,
    cull_backfaces: bool = True,
    *,
    face_subset=None,
    background: Fragments | None = None,
    znear: float = 1e-3,
    eps: float = 1e-5,
    max_samples: int = DEFAULT_MAX_SAMPLES,
    out: Fragments | None = None,
) -> Fragments:
    """:func:`rasterize` from an existing :class:`Projection` (reuse it across calls)."""
    V = proj.points.shape[2]
    faces = check_faces(faces, V, proj.points.device)
    fsel, fids = _subset(faces, face_subset)
    return _rasterize(
        proj, faces, V, fsel, fids, cull_backfaces, background, znear, eps, max_samples, out
    )


CHUNK_PIXELS = 3 << 19  # ~1.5 M output pixels per pass: temporaries stay cache-sized


def _rasterize(proj, faces, V, fsel, fids, cull_backfaces, background, znear, eps, max_samples, out):
    """Core: ``fsel`` (Fs, 3) index ``proj``'s vertices, ``fids`` (Fs,) are their global ids in
    ``faces`` (F, 3) of a V-vertex mesh.

    Poses are processed in chunks of ~CHUNK_PIXELS output pixels: on a CPU the whole batch's
    temporaries (hundreds of MB at stride 1) would miss every cache; a chunk's fit. A Python
    step per chunk is cheap next to the work in it (measured: -28% at stride 1, -9% at 2)."""
    pts = proj.points
    B, C = proj.B, proj.C
    BC = B * C
    H, W = proj.grid
    HW = H * W
    if BC * max(faces.shape[0], 1) >= 2**32 - 1:
        raise InputError(f"too many views x faces for one call: {BC} x {faces.shape[0]}")
    if background is not None:
        _check_background(background, B, C, H, W, proj.origin, proj.size, proj.stride, faces, V)
        if out is not None and out.face_idx.data_ptr() == background.face_idx.data_ptr():
            raise InputError("out must not share buffers with background")
    dev, dt = pts.device, pts.dtype
    face_idx, bary, depth = _outputs(out, B, C, H, W, dt, dev)
    bg_keys = None
    if background is not None:
        Bb = background.face_idx.shape[0]
        bg = (
            background.face_idx.reshape(Bb, -1),
            background.bary.reshape(Bb, -1),
            background.depth.reshape(Bb, -1),
        )
        bg_keys = _background_keys(background).reshape(Bb, C * HW)
    step = B if dev.type != "cpu" else max(1, CHUNK_PIXELS // max(C * HW, 1))
    for b0 in range(0, B, step):
        b1 = min(B, b0 + step)
        n = (b1 - b0) * C * HW
        sl = slice(b0 * C * HW, b0 * C * HW + n)
        fo, bo, do = face_idx[sl], bary[3 * sl.start : 3 * sl.stop], depth[sl]
        zbuf = _workspace("zbuf", n, torch.int64, dev)
        # initialise the chunk's outputs here, not all at once: they are then hot in cache
        if bg_keys is None:
            zbuf.fill_(K_.KEY_NONE)
            fo.fill_(-1)
            bo.zero_()
            do.fill_(float("inf"))
        else:
            pick = (lambda x: x) if bg_keys.shape[0] == 1 else (lambda x: x[b0:b1])  # noqa: E731
            zbuf.view(b1 - b0, -1).copy_(pick(bg_keys))
            fo.view(b1 - b0, -1).copy_(pick(bg[0]))
            bo.view(b1 - b0, -1).copy_(pick(bg[1]))
            do.view(b1 - b0, -1).copy_(pick(bg[2]))
        _raster_views(
            pts[:, b0 * C : b1 * C], fsel, fids, H, W, cull_backfaces, znear, eps, max_samples,
            zbuf, fo, bo, do,
        )  # fmt: skip
    return Fragments(
        face_idx.view(B, C, H, W),
        bary.view(B, C, H, W, 3),
        depth.view(B, C, H, W),
        faces,
        V,
        proj.origin,
        proj.size,
        proj.stride,
    )


def _raster_views(pts, fsel, fids, H, W, cull_backfaces, znear, eps, max_samples, zbuf, face_o, bary_o, depth_o):
    """Rasterize the views ``pts`` (3, n, Vp) into a seeded z-buffer (n * H * W,) and write the
    winners into the flat outputs (n * H * W,), (n * H * W * 3,), (n * H * W,)."""
    n, Vp = pts.shape[1], pts.shape[2]
    Fs = fsel.shape[0]
    if Fs == 0:
        return
    # corners of every face in every view, (3, n, 3, Fs): one gather
    G = pts.reshape(3 * n, Vp).index_select(1, fsel.t().reshape(-1)).view(3, n, 3, Fs)
    items = K_.kernel("face_items")(G, H, W, bool(cull_backfaces), float(znear))
    itemtri = torch.repeat_interleave(items)
    if itemtri.numel() == 0:
        return
    itemstart = torch.cumsum(items, 0) - items
    *cols, ibase = K_.kernel("item_setup")(G, itemtri, itemstart, H, W, float(eps))
    count, base, wlo = K_.kernel("row_spans")(tuple(cols), ibase, W)
    won = _zbuffer(zbuf, count, base, wlo, cols[8], itemtri, max_samples)
    if won is None or won[0].numel() == 0:
        return
    pix = won[0]
    f, b0, b1, b2, d = K_.kernel("resolve")(pix, won[1], G, fids, H, W)
    face_o.scatter_(0, pix, f)
    depth_o.scatter_(0, pix, d.to(depth_o.dtype))
    b3 = bary_o.view(-1, 3)
    for k, bk in enumerate((b0, b1, b2)):
        b3[:, k].scatter_(0, pix, bk.to(bary_o.dtype))


def _zbuffer(zbuf, count, base, wlo, dw, itemtri, max_samples):
    """Scatter all covered samples into ``zbuf``; return the winning (pixel, key) pairs."""
    total = int(count.sum())
    if total == 0:
        return None
    if total <= max_samples:
        slot = torch.repeat_interleave(count, output_size=total)
        start = torch.cumsum(count, 0) - count
        pix, key = K_.kernel("span_keys")(slot, start, base, wlo, dw, itemtri)
        zbuf.scatter_reduce_(0, pix, key, "amin")
        sel = (zbuf[pix] == key).nonzero().squeeze(1)  # one winner per covered pixel
        return pix[sel], key[sel]
    # bounded memory: whole items in chunks of <= max_samples samples, winners read off the
    # z-buffer afterwards
    RG = K_.ROW_GROUP
    per_item = count.view(-1, RG).sum(1)
    ends = torch.cumsum(per_item, 0)
    I = per_item.shape[0]
    i0 = 0
    while i0 < I:
        done = int(ends[i0 - 1]) if i0 > 0 else 0
        i1 = max(int(torch.searchsorted(ends, done + max_samples, right=True)), i0 + 1)
        c = count[i0 * RG : i1 * RG]
        n = int(ends[i1 - 1]) - done
        if n:
            slot = torch.repeat_interleave(c, output_size=n)
            start = torch.cumsum(c, 0) - c
            pix, key = K_.kernel("span_keys")(
                slot, start, base[i0 * RG : i1 * RG], wlo[i0 * RG : i1 * RG], dw[i0:i1], itemtri[i0:i1]
            )
            zbuf.scatter_reduce_(0, pix, key, "amin")
        i0 = i1
    hit = (zbuf != K_.KEY_NONE) & ((zbuf & K_.LOW_MASK) != K_.BACKGROUND_LOW)
    pix = hit.nonzero().squeeze(1)
    return pix, zbuf[pix]


def rasterize(
    verts: torch.Tensor,
    faces: torch.Tensor,
    K: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    origin: torch.Tensor,
    size: tuple[int, int],
    stride: int = 1,
    cull_backfaces: bool = True,
    *,
    face_subset=None,
    background: Fragments | None = None,
    znear: float = 1e-3,
    eps: float = 1e-5,
    max_samples: int = DEFAULT_MAX_SAMPLES,
    out: Fragments | None = None,
) -> Fragments:
    """Visible face, barycentrics and depth per pixel for B poses x C cameras.

    Args:
        verts: (B, V, 3) posed world vertices ((V, 3) is B = 1).
        faces: (F, 3) long, counter-clockwise seen from outside (trimesh convention).
        K, R, t: (C, 3, 3) / (C, 3, 3) / (C, 3), or with a leading pose batch B;
            ``x_cam = R x + t``, OpenCV pinhole.
        origin: (C, 2) integer (x0, y0) of each camera's rectangle, full-image pixels.
        size: (H_full, W_full) of the rectangle, common to all cameras.
        stride: output pixel (i, j) samples image point (x0 + j * stride, y0 + i * stride).
        cull_backfaces: drop triangles turning their back to the camera.
        face_subset: draw only these faces (indices or (F,) mask); ids stay global.
        background: Fragments of the same rectangle (batch 1 or B) seeding the z-buffer: the
            result is the depth composite of the background and this rendering.
        znear: triangles with a corner nearer than this (or behind the camera) are dropped.
        eps: barycentric tolerance of the coverage test (closes cracks between neighbours).
        max_samples: covered samples processed at once (memory bound).
        out: Fragments of an earlier call with the same shapes whose buffers may be overwritten
            (saves the allocation and page faults of ~100 MB per call in a sampler loop).

    Returns:
        :class:`Fragments` with face_idx (B, C, H, W), bary (B, C, H, W, 3), depth (B, C, H, W),
        H, W = ceil(size / stride).
    """
    verts = check_verts(verts)
    V = verts.shape[1]
    faces = check_faces(faces, V, verts.device)
    fsel, fids = _subset(faces, face_subset)
    if face_subset is not None and fsel.shape[0] < faces.shape[0]:
        # a part of the mesh: project only the vertices it uses
        used, local = torch.unique(fsel, return_inverse=True)
        verts, fsel = verts[:, used], local.view(-1, 3)
    proj = project(verts, K, R, t, origin, size, stride)
    return _rasterize(
        proj, faces, V, fsel, fids, cull_backfaces, background, znear, eps, max_samples, out
    )
