"""The fused pieces of the hard rasterizer, as plain tensor functions.

Each function here is shape-static (no data-dependent output size), so that it can be handed
to ``torch.compile`` as one fused loop; the data-dependent steps (``repeat_interleave``,
``nonzero``, ``scatter_reduce``) stay in :mod:`renderers.rasterize`. Run eagerly they are the
portable path (CPU here, GPU unchanged); :func:`kernel` returns the compiled or eager version
according to :func:`set_compile`.

Layout: the corners of every face in every view are one planar table ``G (3, BC, 3, F)`` =
([x, y, z], view, corner, face), made by a single ``index_select`` of the projected vertices.
The per-face pass reads it as dense (BC, F) planes (vectorised); the later passes gather single
triangles from it (consecutive triangles are consecutive faces of a view, so the nine gathers
stream through nine cache lines). Grid coordinates: x = column, y = row of the output grid
(integers are sample positions); z is camera depth.

A triangle is identified by its flat index ``tri = view * F + f`` (< 2**32): view-major, so that
consecutive samples hit the same view's part of the z-buffer (cache locality). It is also the
low half of the z-buffer key; the high half is ``INT32_MAX - bits(1/z)``, so that the smallest
key is the nearest surface (positive floats order like their bit patterns).

Rows are handled in groups of ``ROW_GROUP`` per item: one triangle setup serves four rows,
which at stride 2 (triangles 2-5 rows tall) is most of a triangle.
"""

from __future__ import annotations

import os

import torch

KEY_NONE = torch.iinfo(torch.int64).max  # empty z-buffer entry
LOW_MASK = 0xFFFFFFFF
BACKGROUND_LOW = 0xFFFFFFFF  # low key half that marks a pixel taken from a background
ROW_GROUP = 4  # rows per item; a power of two (shifts, not divisions)
_RG_SHIFT = 2


def _bbox(x0, x1, x2, y0, y1, y2, H: int, W: int):
    """Grid-cell bounding box [jx0, jx1] x [jy0, jy1] (float, inclusive), clipped to the grid."""
    # clamp before ceil/floor so that far-away vertices cannot overflow the int conversions
    jx0 = torch.minimum(torch.minimum(x0, x1), x2).clamp(-1.0, W + 1.0).ceil().clamp_min(0.0)
    jx1 = torch.maximum(torch.maximum(x0, x1), x2).clamp(-2.0, W + 1.0).floor().clamp_max(W - 1.0)
    jy0 = torch.minimum(torch.minimum(y0, y1), y2).clamp(-1.0, H + 1.0).ceil().clamp_min(0.0)
    jy1 = torch.maximum(torch.maximum(y0, y1), y2).clamp(-2.0, H + 1.0).floor().clamp_max(H - 1.0)
    return jx0, jx1, jy0, jy1


def _idiv(a: torch.Tensor, b: int) -> torch.Tensor:
    """floor(a / b) for int64 a in [0, 2**52): float64 division is exact there and vectorises,
    int64 division does not."""
    return torch.floor(a.to(torch.float64) / b).to(torch.int64)


def _tri_corners(G: torch.Tensor, v: torch.Tensor, f: torch.Tensor):
    """The nine corner numbers x0, x1, x2, y0, y1, y2, z0, z1, z2 of triangles (v, f) (N,)."""
    _, BC, _, F = G.shape
    g = G.reshape(-1)
    idx = v * (3 * F) + f
    # nine 1-D gathers: contiguous results keep the arithmetic that follows fast
    return tuple(g[idx + (c * BC * 3 + k) * F] for c in range(3) for k in range(3))


def face_items(G: torch.Tensor, H: int, W: int, cull_backfaces: bool, znear: float) -> torch.Tensor:
    """Row groups each triangle needs, 0 for a culled one: (BC * F,) int64 in ``tri`` order.

    G: (3, BC, 3, F) corner table. Culled: any corner nearer than ``znear`` (behind the camera
    included), zero area, off the grid and -- with ``cull_backfaces`` -- back faces (a
    counter-clockwise triangle facing the camera has negative signed area in the y-down image).
    """
    x0, x1, x2 = G[0, :, 0], G[0, :, 1], G[0, :, 2]
    y0, y1, y2 = G[1, :, 0], G[1, :, 1], G[1, :, 2]
    z0, z1, z2 = G[2, :, 0], G[2, :, 1], G[2, :, 2]
    area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    jx0, jx1, jy0, jy1 = _bbox(x0, x1, x2, y0, y1, y2, H, W)
    zmin = torch.minimum(torch.minimum(z0, z1), z2)
    ok = (zmin > znear) & (jx1 >= jx0) & (jy1 >= jy0)
    ok = ok & ((area < 0) if cull_backfaces else (area != 0))
    items = torch.floor((jy1 - jy0 + ROW_GROUP) * (1.0 / ROW_GROUP))
    return torch.where(ok, items, 0.0).to(torch.int64).reshape(-1)


def _setup(x0, x1, x2, y0, y1, y2, z0, z1, z2, H: int, W: int):
    """Screen-space setup of triangles from their corners.

    Returns the bbox (jx0, jx1, jy0, jy1) and, in coordinates relative to the bbox corner, the
    three barycentric planes l_k = a_k x + b_k y + c_k and the inverse-depth plane
    1/z = aw x + bw y + cw (both linear in screen space under perspective).
    """
    jx0, jx1, jy0, jy1 = _bbox(x0, x1, x2, y0, y1, y2, H, W)
    # relative coordinates keep the edge functions small, hence precise in float32
    x0, x1, x2 = x0 - jx0, x1 - jx0, x2 - jx0
    y0, y1, y2 = y0 - jy0, y1 - jy0, y2 - jy0
    ia = 1.0 / ((x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0))
    a0, b0, c0 = (y1 - y2) * ia, (x2 - x1) * ia, (x1 * y2 - x2 * y1) * ia
    a1, b1, c1 = (y2 - y0) * ia, (x0 - x2) * ia, (x2 * y0 - x0 * y2) * ia
    a2, b2, c2 = (y0 - y1) * ia, (x1 - x0) * ia, (x0 * y1 - x1 * y0) * ia
    w0, w1, w2 = 1.0 / z0, 1.0 / z1, 1.0 / z2
    aw = a0 * w0 + a1 * w1 + a2 * w2
    bw = b0 * w0 + b1 * w1 + b2 * w2
    cw = c0 * w0 + c1 * w1 + c2 * w2
    return (jx0, jx1, jy0, jy1), ((a0, b0, c0), (a1, b1, c1), (a2, b2, c2)), (aw, bw, cw)


_TINY = 1e-30  # stands in for a == 0 (horizontal edge): its bound becomes +-huge, by the sign


def item_setup(G: torch.Tensor, itemtri: torch.Tensor, itemstart: torch.Tensor, H: int, W: int, eps: float):
    """Per item (a triangle's group of ROW_GROUP rows): the triangle's row-span setup.

    itemtri (I,) is the ``tri`` of each item, itemstart (BC * F,) each triangle's first item.
    On a row dy (relative to the bbox corner), edge k admits the columns x with
    ``a_k x + b_k dy + c_k >= -eps``: a lower bound x >= q_k(dy) when a_k > 0, an upper bound
    when a_k < 0, q_k linear in dy. As the a_k sum to zero, one edge is alone on its side and two
    share the other, so two lower and two upper bounds (one of them neutral) describe any row:
    the span pass then needs four multiply-adds per row instead of the three edge tests.

    Returns 14 (I,) columns (separate tensors, not a stacked table: one fused loop writes them
    all, where a stack would recompute the setup per column under ``torch.compile``): lower
    bounds (q0, dq) x 2, upper bounds (q0, dq) x 2, inverse-depth plane aw bw cw (1/z = aw x +
    bw y + cw), columns - 1, rows from the item's first row - 1, first row; and (I,) int64,
    the flat pixel index of the item's first row at the bbox's first column.
    """
    F = G.shape[3]
    v = _idiv(itemtri, F)
    f = itemtri - v * F
    first = (torch.arange(itemtri.shape[0], device=itemtri.device) - itemstart[itemtri]) * ROW_GROUP
    (jx0, jx1, jy0, jy1), edges, (aw, bw, cw) = _setup(*_tri_corners(G, v, f), H, W)
    a = torch.stack([e[0] for e in edges], 1)  # (I, 3)
    b = torch.stack([e[1] for e in edges], 1)
    c = torch.stack([e[2] for e in edges], 1)
    a = torch.where(a == 0, torch.full_like(a, _TINY), a)
    q0 = -(c + eps) / a
    dq = -b / a
    lower = a > 0
    n_lower = lower.sum(1, keepdim=True)
    alone = torch.where(n_lower == 1, lower, ~lower)  # the edge alone on its side
    o = alone.to(torch.int8).argmax(1, keepdim=True)
    p, q = (o + 1) % 3, (o + 2) % 3
    take = lambda x, i: x.gather(1, i).squeeze(1)  # noqa: E731
    single_lower = (n_lower == 1).squeeze(1)
    inf = torch.full_like(aw, float("inf"))
    zero = torch.zeros_like(aw)
    qo0, qod, qp0, qpd, qq0, qqd = take(q0, o), take(dq, o), take(q0, p), take(dq, p), take(q0, q), take(dq, q)
    l1 = (torch.where(single_lower, qo0, qp0), torch.where(single_lower, qod, qpd))
    l2 = (torch.where(single_lower, -inf, qq0), torch.where(single_lower, zero, qqd))
    u1 = (torch.where(single_lower, qp0, qo0), torch.where(single_lower, qpd, qod))
    u2 = (torch.where(single_lower, qq0, inf), torch.where(single_lower, qqd, zero))
    firstf = first.to(G.dtype)
    base = v * (H * W) + (jy0.to(torch.int64) + first) * W + jx0.to(torch.int64)
    return (*l1, *l2, *u1, *u2, aw, bw, cw, jx1 - jx0, jy1 - jy0 - firstf, firstf, base)


def row_spans(cols: tuple[torch.Tensor, ...], base: torch.Tensor, W: int):
    """Covered column span of each row of each item, from the :func:`item_setup` columns.

    A sample is covered when all three barycentrics are >= -eps: the small overlap closes
    cracks between neighbours that round differently, the z-buffer settles it.

    Returns, per (item, row) slot flattened (I * ROW_GROUP,): sample count (int64, 0 past the
    triangle), flat pixel index of the first sample (int64) and 1/z there.
    """
    g = torch.arange(ROW_GROUP, device=base.device, dtype=cols[0].dtype)
    col = [x.unsqueeze(1) for x in cols]
    dy = col[13] + g  # (I, ROW_GROUP) rows relative to the bbox
    lo = torch.maximum(torch.addcmul(col[0], col[1], dy), torch.addcmul(col[2], col[3], dy))
    hi = torch.minimum(torch.addcmul(col[4], col[5], dy), torch.addcmul(col[6], col[7], dy))
    lo = lo.clamp(0.0, W + 1.0).ceil()
    hi = torch.minimum(hi, col[11]).clamp_min(-2.0).floor()
    n = hi - lo + 1.0
    n = torch.where((g <= col[12]) & (n > 0), n, 0.0)  # also 0 for a nan from a sliver's bounds
    wlo = torch.addcmul(torch.addcmul(col[10], col[8], lo), col[9], dy)
    gi = torch.arange(ROW_GROUP, device=base.device)
    pix0 = base.unsqueeze(1) + gi * W + lo.to(torch.int64)
    return n.to(torch.int64).reshape(-1), pix0.reshape(-1), wlo.reshape(-1)


def span_keys(
    candslot: torch.Tensor,
    candstart: torch.Tensor,
    base: torch.Tensor,
    wlo: torch.Tensor,
    dw: torch.Tensor,
    itemtri: torch.Tensor,
):
    # dw (I,): the step of 1/z per column of each item (its table's aw)
    """Flat pixel index and z-buffer key of every covered sample (N,).

    candslot (N,) is each sample's (item, row) slot, candstart (I * ROW_GROUP,) each slot's
    first sample.
    """
    k = torch.arange(candslot.shape[0], device=candslot.device) - candstart[candslot]
    item = candslot >> _RG_SHIFT
    pix = base[candslot] + k
    w = wlo[candslot] + dw[item] * k.to(wlo.dtype)
    w = w.to(torch.float32).clamp_min(1e-30)
    hi = (2147483647 - w.view(torch.int32)).to(torch.int64)
    return pix, (hi << 32) | itemtri[item]


def resolve(
    pix: torch.Tensor,
    key: torch.Tensor,
    G: torch.Tensor,
    face_ids: torch.Tensor,
    H: int,
    W: int,
):
    """Face id, the three perspective-correct barycentrics and the camera depth (each (N,)) of
    winning samples."""
    F = G.shape[3]
    tri = key & LOW_MASK
    v = _idiv(tri, F)
    f = tri - v * F
    q = pix - v * (H * W)
    i = _idiv(q, W)
    j = q - i * W
    x0, x1, x2, y0, y1, y2, z0, z1, z2 = _tri_corners(G, v, f)
    jf = j.to(G.dtype)
    iff = i.to(G.dtype)
    # corners relative to the sample: the edge functions are then the corner cross products
    x0, x1, x2 = x0 - jf, x1 - jf, x2 - jf
    y0, y1, y2 = y0 - iff, y1 - iff, y2 - iff
    e0 = x1 * y2 - x2 * y1
    e1 = x2 * y0 - x0 * y2
    e2 = x0 * y1 - x1 * y0
    t0, t1, t2 = e0 / z0, e1 / z1, e2 / z2
    r = 1.0 / (t0 + t1 + t2)
    # five outputs of one length: one fused loop, nothing recomputed
    return face_ids[f], t0 * r, t1 * r, t2 * r, (e0 + e1 + e2) * r


_EAGER = {
    "face_items": face_items,
    "item_setup": item_setup,
    "row_spans": row_spans,
    "span_keys": span_keys,
    "resolve": resolve,
}
_COMPILED: dict[str, object] = {}
_MODE = {"compile": os.environ.get("MOCAP_RENDER_COMPILE", "0") not in ("0", "", "false", "no")}


def set_compile(enabled: bool) -> None:
    """Use ``torch.compile``d kernels (True) or the eager ones (False) from now on."""
    _MODE["compile"] = bool(enabled)


def compile_enabled() -> bool:
    return _MODE["compile"]


def kernel(name: str):
    """The kernel ``name``, compiled once per process when compilation is enabled."""
    if not _MODE["compile"]:
        return _EAGER[name]
    fn = _COMPILED.get(name)
    if fn is None:
        fn = torch.compile(_EAGER[name], dynamic=True)
        _COMPILED[name] = fn
    return fn
