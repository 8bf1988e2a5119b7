"""Hard rasterizer: smoke -> shapes -> errors -> accuracy against a plain reference -> paths.

The reference is a float64 per-triangle loop (bounding box, barycentric inside test, perspective
-correct depth, z-buffer with ``<``) written here and nowhere else.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import torch
import trimesh

from mocap.errors import InputError
from renderers import (
    Fragments,
    composite,
    project,
    rasterize,
    rasterize_projection,
    set_compile,
)
from renderers.standin import random_poses, standin_body, standin_cameras

RECT = (400, 300)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """One torch thread: on a shared 2-core machine, 2-thread OpenMP regions wait for a
    descheduled worker at every op and small renders run 10-100x slower."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


# ---------------------------------------------------------------- reference (tests only)
def reference_raster(verts, faces, K, R, t, origin, size, stride, cull=True, znear=1e-3):
    """float64 loop over triangles. Returns face (H, W), bary (H, W, 3), depth (H, W) and a mask
    of pixels within 1e-3 grid px of some triangle edge (where ids may legitimately differ)."""
    verts, faces = np.asarray(verts, np.float64), np.asarray(faces)
    K, R, t = (np.asarray(x, np.float64) for x in (K, R, t))
    H, W = math.ceil(size[0] / stride), math.ceil(size[1] / stride)
    xc = verts @ R.T + t
    z = xc[:, 2]
    u = (K[0, 0] * xc[:, 0] + K[0, 1] * xc[:, 1]) / z + K[0, 2]
    v = K[1, 1] * xc[:, 1] / z + K[1, 2]
    gx, gy = (u - origin[0]) / stride, (v - origin[1]) / stride
    face = -np.ones((H, W), np.int64)
    bary = np.zeros((H, W, 3))
    depth = np.full((H, W), np.inf)
    edge = np.zeros((H, W), bool)
    for fi, (a, b, c) in enumerate(faces):
        if min(z[a], z[b], z[c]) <= znear:
            continue
        X, Y, Z = gx[[a, b, c]], gy[[a, b, c]], z[[a, b, c]]
        area = (X[1] - X[0]) * (Y[2] - Y[0]) - (X[2] - X[0]) * (Y[1] - Y[0])
        if area == 0 or (cull and area > 0):
            continue
        j0, j1 = max(math.ceil(X.min()), 0), min(math.floor(X.max()), W - 1)
        i0, i1 = max(math.ceil(Y.min()), 0), min(math.floor(Y.max()), H - 1)
        if j1 < j0 or i1 < i0:
            continue
        jj, ii = np.meshgrid(np.arange(j0, j1 + 1), np.arange(i0, i1 + 1))
        lam = []
        for k in range(3):
            p, q = (k + 1) % 3, (k + 2) % 3
            lam.append(((X[p] - jj) * (Y[q] - ii) - (X[q] - jj) * (Y[p] - ii)) / area)
            L = math.hypot(X[q] - X[p], Y[q] - Y[p])
            near = np.abs(lam[-1]) * abs(area) / max(L, 1e-12) < 1e-3
            edge[ii[near], jj[near]] = True
        lam = np.stack(lam, -1)
        inside = (lam >= 0).all(-1)
        lz = lam / Z
        d = 1.0 / lz.sum(-1)
        m = inside & (d < depth[ii, jj])
        face[ii[m], jj[m]] = fi
        depth[ii[m], jj[m]] = d[m]
        bary[ii[m], jj[m]] = (lz / lz.sum(-1, keepdims=True))[m]
    return face, bary, depth, edge


def compare(fr: Fragments, verts, faces, K, R, t, origin, size, stride, b, c, cull=True):
    f, ba, d, edge = reference_raster(
        verts[b].double().numpy(), faces.numpy(), K[c], R[c], t[c], origin[c].numpy(), size, stride, cull
    )
    F = fr.face_idx[b, c].numpy()
    ok = ~edge
    agree = float((F == f)[ok].mean())
    both = (F == f) & (f >= 0)
    bary_err = np.abs(fr.bary[b, c].double().numpy() - ba)[both]
    depth_err = np.abs(fr.depth[b, c].double().numpy()[both] - d[both]) / d[both]
    return agree, bary_err, depth_err, int((f >= 0).sum())


def front_camera(f=200.0, hw=(60, 80)):
    K = torch.tensor([[[f, 0.0, hw[1] / 2.0], [0.0, f, hw[0] / 2.0], [0.0, 0.0, 1.0]]])
    return K, torch.eye(3)[None], torch.zeros(1, 3), torch.zeros(1, 2, dtype=torch.long)


# ---------------------------------------------------------------- smoke
def test_smoke_single_triangle():
    K, R, t, o = front_camera()
    # counter-clockwise seen from the camera (z forward, y down): facing the camera
    verts = torch.tensor([[[-0.1, -0.1, 1.0], [-0.1, 0.1, 1.0], [0.1, 0.0, 1.0]]])
    faces = torch.tensor([[0, 1, 2]])
    fr = rasterize(verts, faces, K, R, t, o, (60, 80))
    assert fr.face_idx.shape == (1, 1, 60, 80)
    assert fr.face_idx[0, 0, 30, 40] == 0  # the principal point is inside
    assert torch.allclose(fr.bary[0, 0, 30, 40].sum(), torch.tensor(1.0))
    assert torch.allclose(fr.depth[0, 0, 30, 40], torch.tensor(1.0))
    assert fr.face_idx[0, 0, 0, 0] == -1 and torch.isinf(fr.depth[0, 0, 0, 0])
    assert (fr.bary[0, 0, 0, 0] == 0).all()


# ---------------------------------------------------------------- shapes
def test_shapes_and_fields():
    body = standin_body()
    v = random_poses(body, 2)
    K, R, t, o = standin_cameras(3)
    fr = rasterize(v, body.faces, K, R, t, o, RECT, stride=3)
    H, W = math.ceil(400 / 3), math.ceil(300 / 3)
    assert fr.face_idx.shape == (2, 3, H, W) and fr.face_idx.dtype == torch.long
    assert fr.bary.shape == (2, 3, H, W, 3) and fr.depth.shape == (2, 3, H, W)
    assert fr.num_verts == v.shape[1] and fr.faces.shape == body.faces.shape
    px = fr.pixel_coords()
    assert px.shape == (3, H, W, 2)
    assert px[1, 2, 5].tolist() == [o[1, 0].item() + 15, o[1, 1].item() + 6]
    assert fr.mask.any() and not fr.mask.all()
    # (V, 3) verts are one pose; per-pose cameras (B, C, ...) broadcast
    fr1 = rasterize(v[0], body.faces, K[None].expand(1, 3, 3, 3), R, t, o, RECT, stride=3)
    assert torch.equal(fr1.face_idx[0], fr.face_idx[0])


def test_per_pose_cameras():
    body = standin_body()
    v = random_poses(body, 2)
    K, R, t, o = standin_cameras(2)
    t2 = torch.stack([t, t + torch.tensor([0.05, 0.0, 0.1])])  # (B, C, 3)
    fr = rasterize(v, body.faces, K, R, t2, o, RECT, 4)
    for b in range(2):
        one = rasterize(v[b : b + 1], body.faces, K, R, t2[b], o, RECT, 4)
        assert torch.equal(one.face_idx[0], fr.face_idx[b])


# ---------------------------------------------------------------- errors
def test_errors():
    body = standin_body()
    v = body.verts[None]
    K, R, t, o = standin_cameras(2)
    f = body.faces
    with pytest.raises(InputError, match="verts"):
        rasterize(v[..., :2], f, K, R, t, o, RECT)
    bad = v.clone()
    bad[0, 3, 1] = float("nan")
    with pytest.raises(InputError, match="NaN"):
        rasterize(bad, f, K, R, t, o, RECT)
    with pytest.raises(InputError, match="faces"):
        rasterize(v, f + 10**6, K, R, t, o, RECT)
    with pytest.raises(InputError, match="faces"):
        rasterize(v, f[:, :2], K, R, t, o, RECT)
    with pytest.raises(InputError, match="K"):
        rasterize(v, f, K[:, :2], R, t, o, RECT)
    with pytest.raises(InputError, match="cameras"):
        rasterize(v, f, K, R[:1], t, o, RECT)
    with pytest.raises(InputError, match="origin"):
        rasterize(v, f, K, R, t, o[:1], RECT)
    with pytest.raises(InputError, match="stride"):
        rasterize(v, f, K, R, t, o, RECT, stride=0)
    with pytest.raises(InputError, match="size"):
        rasterize(v, f, K, R, t, o, (0, 10))
    with pytest.raises(InputError, match="face_subset"):
        rasterize(v, f, K, R, t, o, RECT, face_subset=torch.tensor([0, 10**6]))
    bg = rasterize(v, f, K, R, t, o, RECT, stride=2)
    with pytest.raises(InputError, match="background"):
        rasterize(v, f, K, R, t, o, RECT, stride=1, background=bg)
    with pytest.raises(InputError, match="out"):
        rasterize(v, f, K, R, t, o, RECT, stride=1, out=bg)
    Kbad = K.clone()
    Kbad[0, 2, 0] = 1.0
    with pytest.raises(InputError, match="last row"):
        rasterize(v, f, Kbad, R, t, o, RECT)


# ---------------------------------------------------------------- accuracy
def _triangle_soup(n, seed, dtype):
    g = torch.Generator().manual_seed(seed)
    centres = torch.rand(n, 1, 3, generator=g, dtype=dtype) * torch.tensor([0.5, 0.4, 1.0], dtype=dtype)
    centres = centres + torch.tensor([-0.25, -0.2, 1.0], dtype=dtype)
    offs = (torch.rand(n, 3, 3, generator=g, dtype=dtype) - 0.5) * 0.12
    return (centres + offs).reshape(1, -1, 3), torch.arange(3 * n).view(n, 3)


@pytest.mark.parametrize("stride", [1, 2])
def test_random_triangles_match_reference(stride):
    verts, faces = _triangle_soup(150, seed=stride, dtype=torch.float64)
    K, R, t, o = front_camera(f=150.0, hw=(90, 120))
    size = (90, 120)
    for cull in (True, False):
        fr = rasterize(verts, faces, K, R, t, o, size, stride, cull_backfaces=cull)
        agree, be, de, n = compare(fr, verts, faces, K, R, t, o, size, stride, 0, 0, cull)
        assert n > 100
        assert agree >= 0.995
        assert be.max() < 1e-4 and de.max() < 1e-5


def test_body_matches_reference():
    body = standin_body()
    v = random_poses(body, 2, seed=3)
    K, R, t, o = standin_cameras(2)
    # float64: the rasterizer's own accuracy
    fr = rasterize(v.double(), body.faces, K.double(), R.double(), t.double(), o, RECT, 2)
    for b, c in ((0, 0), (1, 1)):
        agree, be, de, n = compare(fr, v, body.faces, K.double(), R.double(), t.double(), o, RECT, 2, b, c)
        assert n > 3000 and agree >= 0.995
        assert be.max() < 1e-4 and de.max() < 1e-5
    # float32 at stride 1: ids as good; barycentrics limited by float32 vertex positions
    # (~1e-5 px) divided by sliver heights, so bounded at the 99.9th percentile
    fr = rasterize(v, body.faces, K, R, t, o, RECT, 1)
    agree, be, de, n = compare(fr, v, body.faces, K, R, t, o, RECT, 1, 0, 1)
    assert n > 10000 and agree >= 0.995
    assert np.quantile(be, 0.999) < 1e-4 and be.max() < 1e-2
    assert de.max() < 1e-5


def test_watertight_grid():
    """A plane tessellated on pixel centres: edges run through sample points; no holes."""
    n = 24
    ys, xs = torch.meshgrid(torch.arange(n + 1.0), torch.arange(n + 1.0), indexing="ij")
    # plane at z = 2, focal 100, centre 30: vertex (xs, ys) lands on pixel (18 + xs, 18 + ys)
    verts = torch.stack([(xs - n / 2) / 50.0, (ys - n / 2) / 50.0, torch.full_like(xs, 2.0)], -1)
    verts = verts.reshape(1, -1, 3)
    idx = torch.arange((n + 1) ** 2).view(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    # both diagonals, alternating, so that vertices of different valence meet
    flip = ((torch.arange(n)[:, None] + torch.arange(n)[None]) % 2).bool()
    t1 = torch.where(flip[..., None], torch.stack([a, c, b], -1), torch.stack([a, c, d], -1))
    t2 = torch.where(flip[..., None], torch.stack([b, c, d], -1), torch.stack([a, d, b], -1))
    faces = torch.cat([t1.reshape(-1, 3), t2.reshape(-1, 3)])
    K = torch.tensor([[[100.0, 0.0, 30.0], [0.0, 100.0, 30.0], [0.0, 0.0, 1.0]]])
    fr = rasterize(verts, faces, K, torch.eye(3)[None], torch.zeros(1, 3), torch.zeros(1, 2).long(), (60, 60))
    lo, hi = 30 - n // 2, 30 + n // 2
    inner = fr.face_idx[0, 0, lo : hi + 1, lo : hi + 1]
    assert (inner >= 0).all(), "holes between adjacent triangles"
    assert (fr.face_idx[0, 0, : lo - 1] < 0).all() and (fr.face_idx[0, 0, :, hi + 2 :] < 0).all()


def test_backfaces_and_behind_camera():
    K, R, t, o = front_camera()
    front = torch.tensor([[-0.1, -0.1, 1.0], [-0.1, 0.1, 1.0], [0.1, 0.0, 1.0]])
    back = front[[0, 2, 1]]
    behind = front * torch.tensor([1.0, 1.0, -1.0])
    straddle = front.clone()
    straddle[0, 2] = -0.5
    for tri, seen, seen_nocull in ((front, True, True), (back, False, True), (behind, False, False), (straddle, False, False)):
        fr = rasterize(tri[None], torch.tensor([[0, 1, 2]]), K, R, t, o, (60, 80))
        assert bool(fr.mask.any()) == seen
        fr = rasterize(tri[None], torch.tensor([[0, 1, 2]]), K, R, t, o, (60, 80), cull_backfaces=False)
        assert bool(fr.mask.any()) == seen_nocull
    # a closed sphere: culling changes nothing visible
    s = trimesh.creation.icosphere(2)
    v = torch.tensor(s.vertices, dtype=torch.float32)[None] * 0.1 + torch.tensor([0.0, 0.0, 1.0])
    f = torch.tensor(s.faces)
    a = rasterize(v, f, K, R, t, o, (60, 80))
    b = rasterize(v, f, K, R, t, o, (60, 80), cull_backfaces=False)
    assert torch.equal(a.face_idx, b.face_idx)


def test_stride_and_origin_semantics():
    K, R, t, _ = front_camera()
    tri = torch.tensor([[[-0.1, -0.1, 1.0], [-0.1, 0.1, 1.0], [0.1, 0.0, 1.0]]])
    f = torch.tensor([[0, 1, 2]])
    full = rasterize(tri, f, K, R, t, torch.zeros(1, 2).long(), (60, 80))
    o = torch.tensor([[7, 3]])
    sub = rasterize(tri, f, K, R, t, o, (50, 70), stride=3)
    # output (i, j) samples image point (x0 + 3 j, y0 + 3 i)
    expect = full.face_idx[0, 0, 3:53:3, 7:77:3]
    assert sub.face_idx.shape[-2:] == (17, 24)
    assert torch.equal(sub.face_idx[0, 0], expect)
    assert torch.allclose(sub.depth[0, 0], full.depth[0, 0, 3:53:3, 7:77:3])


# ---------------------------------------------------------------- paths
def _split_case():
    body = standin_body()
    moving = [4, 5, 6]  # left arm
    v = random_poses(body, 3, moving_parts=moving, seed=5)
    mf = torch.isin(body.face_part, torch.tensor(moving))
    return body, v, mf, standin_cameras(2)


def test_background_and_composite_equal_full_render():
    body, v, mf, (K, R, t, o) = _split_case()
    full = rasterize(v, body.faces, K, R, t, o, RECT, 2)
    static = rasterize(v[:1], body.faces, K, R, t, o, RECT, 2, face_subset=~mf)
    on_bg = rasterize(v, body.faces, K, R, t, o, RECT, 2, face_subset=mf, background=static)
    moving = rasterize(v, body.faces, K, R, t, o, RECT, 2, face_subset=mf.nonzero().squeeze(1))
    comp = composite(static, moving)
    for fr in (on_bg, comp):
        assert torch.equal(fr.face_idx, full.face_idx)
        assert torch.allclose(fr.depth, full.depth)
        assert torch.allclose(fr.bary, full.bary, atol=1e-5)
    assert set(torch.unique(moving.face_idx).tolist()) <= set((mf.nonzero().squeeze(1)).tolist()) | {-1}


def test_out_reuse_chunks_and_projection_reuse():
    body, v, _, (K, R, t, o) = _split_case()
    ref = rasterize(v, body.faces, K, R, t, o, RECT, 2)
    buf = rasterize(v + 0.3, body.faces, K, R, t, o, RECT, 2)
    ptr = buf.face_idx.data_ptr()
    again = rasterize(v, body.faces, K, R, t, o, RECT, 2, out=buf)
    assert again.face_idx.data_ptr() == ptr and torch.equal(again.face_idx, ref.face_idx)
    assert torch.equal(again.bary, ref.bary)
    chunked = rasterize(v, body.faces, K, R, t, o, RECT, 2, max_samples=4096)
    assert torch.equal(chunked.face_idx, ref.face_idx) and torch.equal(chunked.depth, ref.depth)
    proj = project(v, K, R, t, o, RECT, 2)
    assert proj.grid_xy().shape == (3, 2, v.shape[1], 2)
    assert torch.equal(rasterize_projection(proj, body.faces).face_idx, ref.face_idx)


def test_loop_equals_batch():
    body, v, _, (K, R, t, o) = _split_case()
    batch = rasterize(v, body.faces, K, R, t, o, RECT, 2)
    for b in range(v.shape[0]):
        one = rasterize(v[b : b + 1], body.faces, K, R, t, o, RECT, 2)
        assert torch.equal(one.face_idx[0], batch.face_idx[b])


@pytest.mark.skipif(
    os.environ.get("MOCAP_TEST_COMPILE") != "1",
    reason="torch.compile takes ~40 s cold; set MOCAP_TEST_COMPILE=1",
)
def test_compiled_kernels_match_eager():
    body, v, mf, (K, R, t, o) = _split_case()
    ref = rasterize(v, body.faces, K, R, t, o, RECT, 2)
    try:
        set_compile(True)
        got = rasterize(v, body.faces, K, R, t, o, RECT, 2)
        static = rasterize(v[:1], body.faces, K, R, t, o, RECT, 2, face_subset=~mf)
        on_bg = rasterize(v, body.faces, K, R, t, o, RECT, 2, face_subset=mf, background=static)
    finally:
        set_compile(False)
    assert torch.equal(got.face_idx, ref.face_idx)
    assert torch.allclose(got.bary, ref.bary, atol=1e-6)
    assert torch.equal(on_bg.face_idx, ref.face_idx)


def test_benchmark_quick_smoke(monkeypatch):
    from renderers import benchmark

    monkeypatch.setattr(benchmark, "RECT", (120, 90))  # a smaller rectangle: a smoke run
    s = trimesh.creation.icosphere(2)
    v = np.asarray(s.vertices) * np.array([0.25, 0.15, 0.85]) + np.array([0.0, 0.0, 0.85])
    res = benchmark.run(quick=True, mesh=(v, np.asarray(s.faces)), B=3)
    e = res["cpu_eager"]
    for k in ("batched_stride1", "batched_stride2", "loop_stride2", "moving_on_static_stride2"):
        assert e[k]["ms"] > 0
    assert e["loop_ratio_stride2"] > 0 and e["moving_faces"] > 0
    assert res["soft_coverage_cpu"]["forward_backward"]["ms"] > 0
    assert res["machine"]["torch_threads"] >= 1
