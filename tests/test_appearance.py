"""Appearance models: K-means + Gaussians + eq. (3), background grid models, ASAP warping, plates,
foreground models, key frames. Synthetic images with known geometry, no body model needed."""

import cv2
import numpy as np
import pytest
import torch

from mocap.appearance import (
    BackgroundModelConfig,
    CameraBackground,
    ForegroundModelConfig,
    KeyFrameConfig,
    WarpConfig,
    asap_warp,
    background_distance,
    background_plate,
    colour_features,
    fit_background_model,
    fit_colour_models,
    fit_foreground_models,
    kmeans_segments,
    locate_in_grid,
    make_grid,
    match_background_features,
    model_distance,
    nearest_key_frame,
    no_background,
    rasterize_triangles_2d,
    select_key_frames,
    warp_background_grid,
)
from mocap.appearance.warp import _apply_h
from mocap.errors import ConfigError, InputError

H, W = 180, 240


def texture(h, w, seed=0):
    """A busy, smoothly shaded texture: many small discs and boxes (features for the matcher)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w] / max(h, w)
    img = np.stack([0.5 + 0.3 * np.sin(3 * xx), 0.5 + 0.3 * np.cos(4 * yy), 0.5 + 0.2 * np.sin(2 * (xx + yy))], -1)
    img = img.astype(np.float32)
    for _ in range(h * w // 150):
        c = rng.random(3).tolist()
        x, y, r = int(rng.integers(0, w)), int(rng.integers(0, h)), int(rng.integers(2, 12))
        if rng.random() < 0.5:
            cv2.circle(img, (x, y), r, c, -1)
        else:
            cv2.rectangle(img, (x, y), (x + 2 * r, y + r), c, -1)
    return np.clip(img + 0.01 * rng.standard_normal(img.shape), 0, 1).astype(np.float32)


def ellipse_mask(cx, cy, ax=25, ay=50, shape=(H, W)):
    m = np.zeros(shape, np.uint8)
    cv2.ellipse(m, (cx, cy), (ax, ay), 0, 0, 360, 1, -1)
    return m > 0


def reference_distance(colours, means, covs, valid, tau):
    """Plain loop version of eq. (3) for checking the vectorized one."""
    out = []
    for c, mu, cov, ok in zip(colours, means, covs, valid):
        best = tau
        for k in range(mu.shape[0]):
            if ok[k]:
                d = (c - mu[k]).double()
                best = min(best, float(d @ torch.linalg.inv(cov[k].double()) @ d))
        out.append(best)
    return torch.tensor(out)


@pytest.fixture(scope="module")
def moving_take():
    """A key frame and a current frame of a handheld camera (a homography apart), each with a
    red ellipse "character" at a different place, and the current frame's true background."""
    world = texture(360, 480, seed=1)
    t0 = np.array([[1, 0, -110], [0, 1, -90], [0, 0, 1.0]])

    def hom(angle, s, tx, ty, px):
        c, si = np.cos(angle) * s, np.sin(angle) * s
        return np.array([[c, -si, tx], [si, c, ty], [px, 0, 1.0]]) @ t0

    hk, ht = hom(0, 1, 0, 0, 0), hom(0.05, 1.06, -10, 7, 2e-4)
    key_bg = cv2.warpPerspective(world, hk, (W, H))
    cur_bg = cv2.warpPerspective(world, ht, (W, H))
    mk, mt = ellipse_mask(110, 90), ellipse_mask(135, 100)
    key, cur = key_bg.copy(), cur_bg.copy()
    key[mk] = (0.9, 0.1, 0.1)
    cur[mt] = (0.9, 0.1, 0.1)
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))  # noqa: E731
    return dict(key=t(key), cur=t(cur), cur_bg=t(cur_bg), mk=t(mk), mt=t(mt), h=ht @ np.linalg.inv(hk))



@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """These tensors are small: on shared cores torch's thread pool costs more than it gives."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

# --------------------------------------------------------------------------- smoke and shapes


def test_grid_shapes_and_coverage():
    verts, tris = make_grid(H, W, 16)
    assert verts.shape == (17 * 17, 2) and tris.shape == (512, 3)
    ids = rasterize_triangles_2d(verts, tris, (H, W), fill_nearest=False)
    assert ids.shape == (H, W) and (ids >= 0).all()
    assert set(ids.unique().tolist()) == set(range(512))
    # The analytic grid lookup agrees with the rasterized triangles away from their edges.
    ys, xs = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    pts = torch.stack([xs.reshape(-1), ys.reshape(-1)], 1).double()
    tri, bw = locate_in_grid(pts, (16, 16), (H, W))
    interior = bw.min(1).values > 0.05
    assert torch.equal(tri[interior], ids.reshape(-1)[interior])
    rebuilt = (bw.unsqueeze(-1) * verts[tris[tri]]).sum(1)
    assert torch.allclose(rebuilt, pts, atol=1e-9)


def test_model_shapes():
    img = torch.rand(60, 80, 3)
    m = fit_background_model(img, None, BackgroundModelConfig(grid=4))
    assert m.n_triangles == 32
    assert m.models.means.shape == (32, 5, 3) and m.models.covs.shape == (32, 5, 3, 3)
    assert m.models.weights.shape == (32, 5, 10)
    assert background_distance(m, img).shape == (60, 80)
    assert no_background((5, 7)).shape == (5, 7) and no_background((5, 7)).eq(1).all()


# --------------------------------------------------------------------------- errors


def test_errors():
    img = torch.rand(30, 40, 3)
    with pytest.raises(InputError, match="shape"):
        fit_background_model(torch.rand(30, 40))
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        fit_background_model(img * 3)
    with pytest.raises(InputError, match="character_mask"):
        fit_background_model(img, torch.zeros(10, 10, dtype=torch.bool))
    with pytest.raises(ConfigError, match="grid"):
        fit_background_model(img, None, BackgroundModelConfig(grid=1))
    with pytest.raises(ConfigError, match="features"):
        WarpConfig(features="surf").check()
    with pytest.raises(InputError, match="differ in size"):
        match_background_features(img, torch.rand(31, 40, 3))
    with pytest.raises(InputError, match="face_idx"):
        fit_foreground_models(torch.rand(1, 2, 5, 5, 3), torch.zeros(1, 2, 5, 4, dtype=torch.long), 10)
    with pytest.raises(InputError, match="mesh has"):
        fit_foreground_models(torch.rand(1, 1, 5, 5, 3), torch.full((1, 1, 5, 5), 12), 10)
    with pytest.raises(InputError, match="region"):
        fit_colour_models(torch.rand(10, 3), torch.zeros(9, dtype=torch.long), 2)
    with pytest.raises(ConfigError, match="key frame count"):
        select_key_frames(100, KeyFrameConfig(count=6))
    with pytest.raises(ConfigError, match="outside"):
        select_key_frames(10, KeyFrameConfig(frames=[3, 12]))
    with pytest.raises(InputError, match="no key frames"):
        nearest_key_frame(3, [])


# --------------------------------------------------------------------------- accuracy: colour models


def test_kmeans_separates_clusters_and_recovers_gaussians():
    g = torch.Generator().manual_seed(0)
    centres = torch.tensor([[0.1, 0.2, 0.8], [0.8, 0.1, 0.1], [0.5, 0.9, 0.4]])
    std = torch.tensor([0.02, 0.04, 0.03])
    x = torch.cat([c + s * torch.randn(400, 3, generator=g) for c, s in zip(centres, std)])
    region = torch.zeros(len(x), dtype=torch.long)
    m = fit_colour_models(x, region, 1, k=3, cov_eps=1e-6, max_samples=0)
    found = m.means[0][m.valid[0]]
    assert found.shape == (3, 3)
    order = torch.cdist(centres, found).argmin(1)
    assert torch.allclose(found[order], centres, atol=0.01)
    var = torch.diagonal(m.covs[0][order], dim1=-2, dim2=-1)
    assert torch.allclose(var.sqrt(), std.view(3, 1).expand(3, 3), rtol=0.15)


def test_few_pixels_get_fewer_clusters_and_empty_regions_none():
    x = torch.rand(23, 3)
    region = torch.tensor([0] * 20 + [1] * 3)
    centres, valid, assign = kmeans_segments(x, region, 3, k=5, min_pixels_per_cluster=8)
    assert valid.sum(1).tolist() == [2, 1, 0]
    assert assign[20:].eq(0).all()
    m = fit_colour_models(x, region, 3, k=5, min_pixels_per_cluster=8, min_pixels=1)
    assert m.has_model.tolist() == [True, True, False]


def test_model_distance_matches_reference_loop():
    g = torch.Generator().manual_seed(1)
    x = torch.rand(600, 3, generator=g)
    region = torch.randint(0, 12, (600,), generator=g)
    m = fit_colour_models(x, region, 12, k=5, min_pixels_per_cluster=6)
    q = torch.rand(300, 3, generator=g)
    qr = torch.randint(-1, 12, (300,), generator=g)
    got = model_distance(colour_features(q), qr, m.weights, tau=1.0)
    ref = torch.tensor([1.0 if r < 0 else float(reference_distance(q[i : i + 1], m.means[r : r + 1], m.covs[r : r + 1],
                                                                     m.valid[r : r + 1], 1.0)[0])
                        for i, r in enumerate(qr.tolist())])
    assert torch.allclose(got, ref.float(), atol=2e-3)
    assert got.max() <= 1.0 and got.min() >= 0.0
    # A region's own pixels are closer to its model than other regions' pixels; a scale of 9
    # divides the uncapped distances by 9.
    own = model_distance(colour_features(x), region, m.weights, tau=1e9)
    other = model_distance(colour_features(x), (region + 1) % 12, m.weights, tau=1e9)
    assert own.median() < other.median()
    m9 = fit_colour_models(x, region, 12, k=5, min_pixels_per_cluster=6, scale=9.0)
    own9 = model_distance(colour_features(x), region, m9.weights, tau=1e9)
    assert torch.allclose(own9 * 9, own, rtol=1e-3, atol=1e-3)


# --------------------------------------------------------------------------- accuracy: background


def test_background_distance_low_on_background_high_on_alien_colour():
    img = torch.from_numpy(texture(H, W, seed=3))
    mask = torch.from_numpy(ellipse_mask(120, 90))
    char = img.clone()
    char[mask] = torch.tensor([0.95, 0.05, 0.9])  # a magenta character
    for grid in (10, 16, 20):
        m = fit_background_model(char, mask, BackgroundModelConfig(grid=grid))
        d_bg = background_distance(m, img)
        d_char = background_distance(m, char)
        assert d_bg[~mask].median() < 0.6
        # Magenta is nowhere in the background: the triangles under the character were fitted
        # without its pixels.
        assert (d_char[mask] == 1.0).float().mean() > 0.95


def test_warp_follows_a_moving_camera(moving_take):
    d = moving_take
    model = fit_background_model(d["key"], d["mk"])
    res = warp_background_grid(model, d["key"], d["cur"], d["mk"], d["mt"])
    assert res.warped and res.n_inliers >= 50
    true_v = torch.from_numpy(_apply_h(d["h"], model.verts.numpy()))
    err_v = (res.verts - true_v).norm(dim=1)
    assert err_v.median() < 0.5  # pixels
    bg = ~d["mt"]
    psi_warp = background_distance(model, d["cur_bg"], res.verts)
    psi_none = background_distance(model, d["cur_bg"])
    psi_true = background_distance(model, d["cur_bg"], true_v)
    assert psi_warp[bg].median() < 0.8 * psi_none[bg].median()
    assert abs(float(psi_warp[bg].median() - psi_true[bg].median())) < 0.02
    plate, hole = background_plate(d["key"], d["mk"], model.verts, res.verts, model.tris)
    err = (plate - d["cur_bg"]).abs().mean(-1)
    err_none = (d["key"] - d["cur_bg"]).abs().mean(-1)
    seen = ~hole
    assert err[seen].median() < 0.01 and err[seen].median() < 0.1 * err_none[seen].median()
    assert err[hole].median() < err_none[hole].median()  # inpainted holes: plausible, not exact


@pytest.mark.parametrize("features", ["orb", "klt"])
def test_other_feature_types_warp_too(moving_take, features):
    d = moving_take
    model = fit_background_model(d["key"], d["mk"], BackgroundModelConfig(grid=10))
    res = warp_background_grid(model, d["key"], d["cur"], d["mk"], d["mt"], WarpConfig(features=features))
    true_v = torch.from_numpy(_apply_h(d["h"], model.verts.numpy()))
    assert res.warped and (res.verts - true_v).norm(dim=1).median() < 1.0


def test_asap_beats_a_global_homography_on_parallax():
    """Two background planes moving differently (a continuous, piecewise-affine motion): the mesh
    warp follows both, the global homography pre-warp cannot."""
    world = texture(H, W + 60, seed=4)
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    key = np.ascontiguousarray(world[:, 30 : 30 + W])
    # Current frame: left half shifted by (6, 3) px, right half also stretched by 1.2 in x.
    half = W / 2 + 6
    src_x = np.where(xs < half, xs - 6, W / 2 + (xs - half) / 1.2) + 30
    cur = cv2.remap(world, src_x.astype(np.float32), ys - 3, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    key_t, cur_t = torch.from_numpy(key), torch.from_numpy(cur)
    verts, tris = make_grid(H, W, 16)
    src, dst, hom, _ = match_background_features(key_t, cur_t)
    mesh = asap_warp(verts, tris, (16, 16), (H, W), src, dst, hom)
    pre = torch.from_numpy(_apply_h(hom.numpy(), verts.numpy()))
    inner = (ys > 10) & (ys < H - 10) & (xs > 10) & (xs < W - 10)
    errs = {}
    for name, v in (("mesh", mesh), ("homography", pre)):
        plate, hole = background_plate(key_t, None, verts, v, tris)
        e = (plate - cur_t).abs().mean(-1).numpy()[inner & ~hole.numpy()]
        errs[name] = (float(np.median(e)), float(e.mean()))
    assert errs["mesh"][0] < 0.01 and errs["mesh"][0] < errs["homography"][0]
    assert errs["mesh"][1] < 0.6 * errs["homography"][1]


def test_too_few_matches_leave_the_grid_unwarped():
    flat = torch.full((H, W, 3), 0.5)
    model = fit_background_model(flat)
    res = warp_background_grid(model, flat, flat)
    assert not res.warped and torch.equal(res.verts, model.verts)


def test_camera_background_uses_the_nearest_key_frame(moving_take):
    d = moving_take
    cb = CameraBackground({0: (d["key"], d["mk"]), 40: (d["cur"], d["mt"])}, BackgroundModelConfig(grid=10))
    same = cb.for_frame(0, d["key"], d["mk"])
    assert same.key == 0 and same.warp is None
    near = cb.for_frame(15, d["cur"], d["mt"])
    assert near.key == 0 and near.warp.warped
    far = cb.for_frame(30, d["cur"], d["mt"], roi=(10, 20, 200, 150))
    assert far.key == 40 and far.warp is not None
    assert far.psi_b[:20].eq(1).all() and far.psi_b[20:150, 10:200].lt(1).any()
    plate, hole = cb.plate(near)
    err = (plate - d["cur_bg"]).abs().mean(-1)
    assert err[~hole].median() < 0.01
    assert cb.none().eq(cb.config.tau).all()


# --------------------------------------------------------------------------- accuracy: foreground


def _tile_faces(kf, c, h, w, n_faces, seed=0):
    """A face-id map: a rectangle of 4x4-pixel tiles, each one triangle id; -1 around it."""
    g = torch.Generator().manual_seed(seed)
    fi = torch.full((kf, c, h, w), -1, dtype=torch.long)
    ty, tx = (h - 8) // 4, (w - 8) // 4
    ids = torch.randperm(n_faces, generator=g)[: ty * tx].view(ty, tx)
    tile = ids.repeat_interleave(4, 0).repeat_interleave(4, 1)
    fi[..., 4 : 4 + 4 * ty, 4 : 4 + 4 * tx] = tile
    return fi, ids


def test_foreground_models_per_triangle_and_camera():
    kf, c, h, w, nf = 2, 2, 40, 48, 200
    fi, ids = _tile_faces(kf, c, h, w, nf)
    g = torch.Generator().manual_seed(5)
    colour_of = torch.rand(c, nf, 3, generator=g)  # each camera sees each triangle in its own colour
    cam = torch.arange(c).view(1, c, 1, 1).expand_as(fi)
    images = torch.where((fi >= 0).unsqueeze(-1), colour_of[cam, fi.clamp_min(0)], torch.zeros(3))
    images = (images + 0.01 * torch.randn(images.shape, generator=g)).clamp(0, 1)
    fg = fit_foreground_models(images, fi, nf, ForegroundModelConfig(boundary_margin=1))
    assert fg.weights.shape == (c, nf, 5, 10)
    seen = torch.zeros(nf, dtype=torch.bool)
    seen[ids.reshape(-1)] = True
    # Every seen triangle has a model in both cameras (edge tiles are rescued), unseen ones none.
    assert torch.equal(fg.has_model, seen.expand(c, nf))
    f = ids.reshape(-1)
    for cc in range(c):
        own = model_distance(colour_features(colour_of[cc, f]), f, fg.weights[cc], 1.0)
        other = model_distance(colour_features(colour_of[1 - cc, f]), f, fg.weights[cc], 1.0)
        assert own.max() < 0.5 and own.median() < 0.1
        assert other.median() == 1.0


def test_key_frames():
    assert select_key_frames(100, KeyFrameConfig(count=1)) == [50]
    assert select_key_frames(100, KeyFrameConfig(count=4)) == [12, 37, 62, 87]
    assert select_key_frames(3, KeyFrameConfig(count=5)) == [0, 1, 2]
    assert select_key_frames(100, KeyFrameConfig(frames=[70, 5, 5])) == [5, 70]
    assert nearest_key_frame(30, [5, 70]) == 5 and nearest_key_frame(50, [5, 70]) == 70
    assert nearest_key_frame(10, [0, 20]) == 0  # tie: the earlier


# --------------------------------------------------------------------------- on a synthetic handheld take


def _take_frame(take, path, name, t):
    """Undistorted frame (H, W, 3) in [0, 1] and the actor's true mask (H, W) of timeline frame t."""
    from mocap.cameras import undistort_image

    img = torch.from_numpy(take.frame(name, t)).float() / 255.0
    m = cv2.imread(str(path / "gt" / "masks" / name / f"{take.video_frame(name, t):06d}.png"), cv2.IMREAD_GRAYSCALE)
    raw = take.raw_cameras[name]
    if raw.has_distortion:
        m = undistort_image(m, raw, take.cameras[name], interpolation=cv2.INTER_NEAREST)
    return img, torch.from_numpy(m > 0)


def test_warp_on_a_synthetic_handheld_take(tiny_take):
    """Key frame t = 0 warped to t = 5 of phone cameras with shake: the plate matches the current
    frame's background (everything but the actor) better than the unwarped key frame does, and
    so does psi_b."""
    from mocap.take import Take

    take = Take.open(tiny_take)
    for name in take.names:
        key, mk = _take_frame(take, tiny_take, name, 0)
        cur, mt = _take_frame(take, tiny_take, name, 5)
        model = fit_background_model(key, mk)
        res = warp_background_grid(model, key, cur, mk, mt)
        assert res.warped and res.n_inliers >= 50
        plate, hole = background_plate(key, mk, model.verts, res.verts, model.tris)
        bg = ~torch.from_numpy(cv2.dilate(mt.numpy().astype(np.uint8), np.ones((7, 7), np.uint8)) > 0)
        err = (plate - cur).abs().mean(-1)[bg & ~hole].median()
        err_none = (key - cur).abs().mean(-1)[bg & ~hole].median()
        assert err < 0.6 * err_none, (name, float(err), float(err_none))
        psi = background_distance(model, cur, res.verts)[bg].median()
        psi_none = background_distance(model, cur)[bg].median()
        assert psi < psi_none, name
