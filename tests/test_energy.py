"""Consistency energies: model-view (eq. 6), view-view (eq. 7), E_opt, the soft variant.

The rasterizer is an input of these functions, so most tests use hand-made face-id maps or the
small painter's-order reference rasterizer below (cv2.fillPoly per triangle, far to near), on a
textured sphere seen by three cameras in front of textured backgrounds.
"""

import math

import cv2
import numpy as np
import pytest
import torch
import trimesh

from mocap.appearance import (
    background_distance,
    colour_features,
    fit_background_model,
    fit_colour_models,
    fit_foreground_models,
)
from mocap.body.topology import triangle_neighbourhood
from mocap.energy import (
    EnergyConfig,
    model_view_fast,
    HopTest,
    PoseEnergy,
    build_observation,
    energy_opt,
    foreground_distance,
    grid_shape,
    make_hop_test,
    model_view_energy,
    pixel_ratio,
    project_points,
    register_term,
    soft_model_view_energy,
    soft_model_view_from_verts,
    view_view_energy,
)
from mocap.energy.benchmark import run as bench_run
from mocap.errors import ConfigError, InputError


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """These tensors are small: on shared cores torch's thread pool costs more than it gives."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


# --------------------------------------------------------------------------- test scene


def look_at(centre, target=(0.0, 0.0, 1.0)):
    centre, target = np.asarray(centre, float), np.asarray(target, float)
    z = target - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    return r, -r @ centre


def ref_rasterize(verts, faces, K, R, t, origin, size, stride=1):
    """Painter's-order reference rasterizer with the renderers.rasterize convention.

    Returns (face_idx (B, C, H, W) long, points (B, C, H, W, 3)): the 3D points are exact
    ray-plane intersections with the triangle shown at each pixel.
    """
    b_, c_ = verts.shape[0], K.shape[0]
    h, w = grid_shape(size, stride)
    fnp = faces.numpy()
    face_idx = torch.full((b_, c_, h, w), -1, dtype=torch.long)
    for b in range(b_):
        for c in range(c_):
            xc = verts[b].double() @ R[c].double().T + t[c].double()
            uv = xc @ K[c].double().T
            g = (uv[:, :2] / uv[:, 2:] - origin[c].double()) / stride
            z = xc[:, 2][faces].mean(1).numpy()
            pts = np.round(g.numpy() * 16).astype(np.int32)
            canvas = np.zeros((h, w), np.int32)
            for f in np.argsort(-z, kind="stable"):
                cv2.fillPoly(canvas, [pts[fnp[f]].reshape(-1, 1, 2)], int(f) + 1, shift=4)
            face_idx[b, c] = torch.from_numpy(canvas.astype(np.int64) - 1)
    points = torch.zeros(b_, c_, h, w, 3)
    bi, ci, ii, ji = torch.nonzero(face_idx >= 0, as_tuple=True)
    f = face_idx[bi, ci, ii, ji]
    uv1 = torch.stack([origin[ci, 0] + ji * stride, origin[ci, 1] + ii * stride, torch.ones_like(ji)], 1).double()
    rd = (R[ci].double().transpose(1, 2) @ torch.linalg.inv(K[ci].double()) @ uv1.unsqueeze(-1)).squeeze(-1)
    cc = -(R[ci].double().transpose(1, 2) @ t[ci].double().unsqueeze(-1)).squeeze(-1)
    tri = verts.double()[bi.unsqueeze(1), faces[f]]  # (N, 3, 3)
    n = torch.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], dim=-1)
    s = (n * (tri[:, 0] - cc)).sum(-1) / (n * rd).sum(-1)
    points[bi, ci, ii, ji] = (cc + s.unsqueeze(1) * rd).float()
    return face_idx, points


class Frags:
    """The fields of renderers' Fragments the energies use."""

    def __init__(self, face_idx):
        self.face_idx = face_idx


def ref_rasterize_fn(verts, faces, K, R, t, origin, size, stride=1):
    fi, pts = ref_rasterize(verts, faces, K, R, t, origin, size, stride)
    f = Frags(fi)
    f.points = pts
    return f


def ref_points(fragments, verts, faces):
    return fragments.points


def texture(h, w, seed):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w] / max(h, w)
    img = np.stack([0.5 + 0.3 * np.sin(5 * xx), 0.5 + 0.3 * np.cos(6 * yy), 0.4 + 0.2 * np.sin(3 * (xx + yy))], -1)
    img = img.astype(np.float32)
    for _ in range(h * w // 120):
        c = rng.random(3).tolist()
        x, y, r = int(rng.integers(0, w)), int(rng.integers(0, h)), int(rng.integers(2, 9))
        cv2.circle(img, (x, y), r, c, -1)
    return np.clip(img, 0, 1)


def rot(axis, deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return torch.from_numpy(cv2.Rodrigues(axis * math.radians(deg))[0]).float()


PALETTE = torch.tensor([[0.9, 0.2, 0.2], [0.2, 0.8, 0.2], [0.2, 0.3, 0.9], [0.9, 0.9, 0.2], [0.9, 0.3, 0.9], [0.2, 0.9, 0.9]])


class Scene:
    """A 1280-triangle sphere painted like a die (6 coloured patches), three cameras, textured
    backgrounds; foreground models from two key poses, a background model per camera."""

    def __init__(self, stride=1):
        m = trimesh.creation.icosphere(subdivisions=3, radius=0.4)
        self.centre = torch.tensor([0.0, 0.0, 1.0])
        self.base = torch.from_numpy(np.array(m.vertices)).float() + self.centre
        self.faces = torch.from_numpy(np.array(m.faces)).long()
        cen = torch.from_numpy(np.array(m.triangles_center)).float()
        k = cen.abs().argmax(1)
        sign = (cen.gather(1, k.unsqueeze(1)).squeeze(1) > 0).long()
        self.face_colour = PALETTE[2 * k + sign]
        self.size_img = (150, 150)
        kk, rr, tt = [], [], []
        for az in (-40.0, 0.0, 45.0):
            a = math.radians(az)
            r, t = look_at((3 * math.sin(a), -3 * math.cos(a), 1.3))
            kk.append([[220.0, 0, 75], [0, 220.0, 75], [0, 0, 1]])
            rr.append(r)
            tt.append(t)
        self.K = torch.tensor(kk).float()
        self.R = torch.from_numpy(np.array(rr)).float()
        self.t = torch.from_numpy(np.array(tt)).float()
        self.backgrounds = [torch.from_numpy(texture(*self.size_img, seed=10 + c)) for c in range(3)]
        # Key frames: two poses 25 degrees either side of the test pose.
        full_origin = torch.zeros(3, 2, dtype=torch.long)
        self.true_pose = (rot([0, 0, 1], 5), torch.zeros(3))
        key_poses = [(rot([0, 0, 1], -20), torch.zeros(3)), (rot([0, 0, 1], 30), torch.zeros(3))]
        kf_images, kf_faces = [], []
        for pose in key_poses:
            fi, _ = ref_rasterize(self.pose_verts(*pose), self.faces, self.K, self.R, self.t, full_origin, self.size_img)
            kf_faces.append(fi[0])
            kf_images.append(self.image(fi[0], seed=1))
        self.fg = fit_foreground_models(torch.stack(kf_images), torch.stack(kf_faces), self.faces.shape[0])
        # The current frame, and psi_b from a background model of the first key frame.
        fi, _ = ref_rasterize(self.pose_verts(*self.true_pose), self.faces, self.K, self.R, self.t, full_origin, self.size_img)
        self.true_cover = fi[0] >= 0
        self.images = self.image(fi[0], seed=2)
        self.psi_b = []
        for c in range(3):
            bgm = fit_background_model(kf_images[0][c], kf_faces[0][c] >= 0)
            self.psi_b.append(background_distance(bgm, self.images[c]))
        # Windows: the sphere's bounding rectangle in each camera plus a margin.
        self.stride = stride
        rects, origins = [], []
        for c in range(3):
            ys, xs = torch.nonzero(self.true_cover[c], as_tuple=True)
            rects.append([int(xs.min()) - 12, int(ys.min()) - 12, int(xs.max()) + 13, int(ys.max()) + 13])
        rects = torch.tensor(rects)
        self.size = (int((rects[:, 3] - rects[:, 1]).max()), int((rects[:, 2] - rects[:, 0]).max()))
        self.origin = rects[:, :2].clone()
        self.rects = rects
        self.obs = self.observation()

    def pose_verts(self, r, t):
        return ((self.base - self.centre) @ r.T + self.centre + t).unsqueeze(0)

    def image(self, face_idx, seed):
        g = torch.Generator().manual_seed(seed)
        out = []
        for c in range(face_idx.shape[0]):
            fi = face_idx[c]
            img = torch.where((fi >= 0).unsqueeze(-1), self.face_colour[fi.clamp_min(0)], self.backgrounds[c])
            out.append((img + 0.01 * torch.randn(img.shape, generator=g)).clamp(0, 1))
        return torch.stack(out)

    def observation(self, cams=slice(None), psi_b=True):
        sel = list(range(3))[cams]
        fg = self.fg.weights[sel]
        return build_observation(
            [self.images[c] for c in sel], self.origin[sel], self.size, self.stride, self.K[sel], self.R[sel],
            self.t[sel], fg, [self.psi_b[c] for c in sel] if psi_b else None, rects=self.rects[sel],
        )

    def rasterize(self, verts, obs=None):
        o = obs or self.obs
        return ref_rasterize(verts, self.faces, o.K, o.R, o.t, o.origin, o.size, o.stride)


@pytest.fixture(scope="module")
def scene():
    return Scene()


def perturbations(n, seed=0):
    g = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        axis = g.normal(size=3)
        out.append((rot(axis, float(g.uniform(10, 30))), torch.from_numpy(g.uniform(-0.03, 0.03, 3)).float()))
    return out


# --------------------------------------------------------------------------- smoke and shapes


def test_shapes(scene):
    verts = torch.cat([scene.pose_verts(*scene.true_pose)] * 2)
    fi, pts = scene.rasterize(verts)
    o = scene.obs
    h, w = grid_shape(scene.size, scene.stride)
    assert fi.shape == (2, 3, h, w) and o.colours.shape == (3, h, w, 3) and o.valid.shape == (3, h, w)
    psi_f = foreground_distance(fi, o.features, o.fg_weights)
    assert psi_f.shape == (2, 3, h, w)
    assert model_view_energy(fi >= 0, psi_f, o.psi_b, o.valid).shape == (2, 3)
    hop = make_hop_test(scene.faces, EnergyConfig())
    vv = view_view_energy(pts, fi, o.colours, o.valid, o.K, o.R, o.t, o.origin, o.stride, hop)
    assert vv.shape == (2, 3, 3) and vv.diagonal(dim1=1, dim2=2).eq(0).all()
    terms = energy_opt(fi, pts, o, EnergyConfig(), hop)
    assert terms.total.shape == (2,) and terms.model_view.shape == (2, 3) and terms.view_view.shape == (2, 3, 3)


# --------------------------------------------------------------------------- errors


def test_errors(scene):
    o = scene.obs
    h, w = o.shape
    fi = torch.full((1, 3, h, w), -1)
    with pytest.raises(InputError, match="face_idx"):
        energy_opt(fi[:, :2], None, o)
    with pytest.raises(ConfigError, match="unknown model_view"):
        energy_opt(fi, None, o, EnergyConfig(model_view="nope"))
    with pytest.raises(ConfigError, match="background"):
        EnergyConfig(background="maybe").check()
    with pytest.raises(ConfigError, match="unknown extra"):
        EnergyConfig(extra_terms={"nope": 1.0}).check()
    with pytest.raises(InputError, match="3D points"):
        energy_opt(fi, None, o, EnergyConfig(), make_hop_test(scene.faces, EnergyConfig()))
    with pytest.raises(InputError, match="neighbourhood"):
        energy_opt(fi, torch.zeros(1, 3, h, w, 3), o, EnergyConfig())
    with pytest.raises(InputError, match="max_hops"):
        HopTest(triangle_neighbourhood(scene.faces, 2), hops=5)
    with pytest.raises(InputError, match="features"):
        foreground_distance(fi, o.features[:, :-1], o.fg_weights)
    with pytest.raises(InputError, match="origin"):
        build_observation([scene.images[0]], torch.zeros(2, 2), scene.size, 1, o.K[:1], o.R[:1], o.t[:1], o.fg_weights[:1])
    with pytest.raises(InputError, match="K must"):
        build_observation([scene.images[0]], torch.zeros(1, 2), scene.size, 1, o.K, o.R[:1], o.t[:1], o.fg_weights[:1])
    with pytest.raises(InputError, match="faces has"):
        PoseEnergy(scene.faces[:10], o, rasterize=ref_rasterize_fn, points_under_pixels=ref_points)


# --------------------------------------------------------------------------- accuracy: the terms


def test_foreground_distance_matches_reference_loop():
    g = torch.Generator().manual_seed(0)
    c, h, w, nf = 2, 9, 11, 30
    x = torch.rand(2000, 3, generator=g)
    region = torch.randint(0, c * nf - 5, (2000,), generator=g)  # the last 5 triangles of camera 1: no model
    m = fit_colour_models(x, region, c * nf, k=5, min_pixels_per_cluster=8)
    weights = m.weights.view(c, nf, 5, 10)
    colours = torch.rand(c, h, w, 3, generator=g)
    # A disk of triangle ids per camera, -1 around it.
    yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    disk = (yy - 4) ** 2 + (xx - 5) ** 2 <= 16
    fi = torch.randint(0, nf, (3, c, h, w), generator=g).masked_fill(~disk, -1)
    got = foreground_distance(fi, colour_features(colours), weights, tau=1.0)
    inv = torch.linalg.inv(m.covs.double()).view(c, nf, 5, 3, 3)
    mu = m.means.double().view(c, nf, 5, 3)
    ok = m.valid.view(c, nf, 5)
    for b in range(3):
        for cc in range(c):
            for i in range(h):
                for j in range(w):
                    f = int(fi[b, cc, i, j])
                    ref = 1.0
                    if f >= 0:
                        for k in range(5):
                            if ok[cc, f, k]:
                                d = colours[cc, i, j].double() - mu[cc, f, k]
                                ref = min(ref, float(d @ inv[cc, f, k] @ d))
                    assert abs(float(got[b, cc, i, j]) - ref) < 2e-3


def test_model_view_by_hand():
    # One camera, 2 x 3 pixels: covered ones cost psi_f / (psi_f + psi_b), others psi_b / (tau + psi_b).
    covered = torch.tensor([[[[True, True, False], [False, True, False]]]])
    psi_f = torch.tensor([[[[0.2, 1.0, 1.0], [1.0, 0.0, 1.0]]]])
    psi_b = torch.tensor([[[0.6, 0.25, 0.5], [0.0, 0.0, 1.0]]])
    valid = torch.tensor([[[True, True, True], [True, True, False]]])
    per_pixel = [0.2 / 0.8, 1.0 / 1.25, 0.5 / 1.5, 0.0, 0.5]  # (1, 1) is 0 / 0: 0.5; (1, 2) not valid
    e = model_view_energy(covered, psi_f, psi_b, valid)
    assert torch.allclose(e, torch.tensor([[sum(per_pixel) / 5]]))
    assert pixel_ratio(covered, psi_f, psi_b).le(1).all()


def test_fast_model_view_equals_dense(scene):
    """The objective's covered-pixels-only form of eq. (6) equals the per-pixel form."""
    o = scene.obs
    verts = torch.cat([scene.pose_verts(*p) for p in [scene.true_pose] + perturbations(3, seed=7)])
    fi, _ = scene.rasterize(verts)
    fi[1, 0, :5] = 1279  # pixels outside a camera's rectangle are ignored by both
    dense = model_view_energy(fi >= 0, foreground_distance(fi, o.features, o.fg_weights), o.psi_b, o.valid)
    fast = model_view_fast(fi, o.features, o.fg_weights, o.psi_b, o.valid)
    assert torch.allclose(dense, fast, atol=1e-5)
    assert dense.min() >= 0 and dense.max() <= 1


def reference_view_view(points, face_idx, colours, valid, K, R, t, origin, stride, nbhd, hops, tau):
    """Eq. (7) as a plain loop over particles, camera pairs and covered pixels."""
    b_, c_, h, w = face_idx.shape
    out = torch.zeros(b_, c_, c_)
    from mocap.body.topology import geodesic_hops

    for b in range(b_):
        for m in range(c_):
            cov = [(i, j) for i in range(h) for j in range(w) if face_idx[b, m, i, j] >= 0 and valid[m, i, j]]
            for n in range(c_):
                if n == m:
                    continue
                if not cov:
                    out[b, m, n] = tau
                    continue
                total = 0.0
                for i, j in cov:
                    p = points[b, m, i, j].double()
                    xc = R[n].double() @ p + t[n].double()
                    uv = K[n].double() @ xc
                    u, v = float(uv[0] / uv[2]), float(uv[1] / uv[2])
                    jj = math.floor((u - float(origin[n, 0])) / stride + 0.5)
                    ii = math.floor((v - float(origin[n, 1])) / stride + 0.5)
                    cost = tau
                    if xc[2] > 0 and 0 <= ii < h and 0 <= jj < w and valid[n, ii, jj]:
                        fa, fb = int(face_idx[b, m, i, j]), int(face_idx[b, n, ii, jj])
                        hop = int(geodesic_hops(nbhd, torch.tensor(fa), torch.tensor(fb))) if fb >= 0 else -1
                        if 0 <= hop <= hops:
                            cost = min(float((colours[m, i, j] - colours[n, ii, jj]).norm()), tau)
                    total += cost
                out[b, m, n] = total / len(cov)
    return out


def test_view_view_matches_reference_loop():
    s = Scene(stride=3)  # a coarse grid keeps the loop reference quick
    verts = torch.cat([s.pose_verts(*s.true_pose), s.pose_verts(rot([1, 0, 0], 25), torch.tensor([0.02, 0, 0]))])
    fi, pts = s.rasterize(verts)
    o = s.obs
    nb = triangle_neighbourhood(s.faces, 5)
    got = view_view_energy(pts, fi, o.colours, o.valid, o.K, o.R, o.t, o.origin, o.stride, HopTest(nb, 5))
    ref = reference_view_view(pts, fi, o.colours, o.valid, o.K, o.R, o.t, o.origin, o.stride, nb, 5, 1.0)
    assert torch.allclose(got, ref, atol=1e-4)
    # The sparse (binary search) membership gives the same as the dense table.
    sparse = HopTest(nb, 5)
    sparse.table = None
    got2 = view_view_energy(pts, fi, o.colours, o.valid, o.K, o.R, o.t, o.origin, o.stride, sparse)
    assert torch.allclose(got, got2)


def test_view_view_rewards_consistent_views_and_needs_the_same_surface(scene):
    o = scene.obs
    true = scene.pose_verts(*scene.true_pose)
    fi, pts = scene.rasterize(true)
    hop = HopTest(triangle_neighbourhood(scene.faces, 5), 5)
    e_true = view_view_energy(pts, fi, o.colours, o.valid, o.K, o.R, o.t, o.origin, o.stride, hop)
    # Cameras 40-85 degrees apart: points the other camera cannot see cost tau, so the pair
    # terms stay well above 0 even at the truth.
    off = e_true.masked_select(~torch.eye(3, dtype=torch.bool))
    assert off.max() < 0.6
    # Points shifted 8 cm sideways land on other surface or background: expensive.
    shifted = view_view_energy(pts + torch.tensor([0.08, 0.0, 0.0]), fi, o.colours, o.valid, o.K, o.R, o.t,
                               o.origin, o.stride, hop)
    assert shifted.sum() > 1.5 * e_true.sum()
    # With 0 hops only the very same triangle counts: fewer matches, higher cost.
    e0 = view_view_energy(pts, fi, o.colours, o.valid, o.K, o.R, o.t, o.origin, o.stride,
                          HopTest(triangle_neighbourhood(scene.faces, 0), 0))
    assert e0.sum() > e_true.sum()
    # A camera that sees nothing gets tau for its pairs.
    empty = fi.clone()
    empty[:, 1] = -1
    e_empty = view_view_energy(pts, empty, o.colours, o.valid, o.K, o.R, o.t, o.origin, o.stride, hop)
    assert e_empty[0, 1, 0] == 1.0 and e_empty[0, 1, 2] == 1.0


def test_batched_equals_loop_over_particles(scene):
    poses = [scene.true_pose] + perturbations(5, seed=3)
    verts = torch.cat([scene.pose_verts(*p) for p in poses])
    fi, pts = scene.rasterize(verts)
    cfg = EnergyConfig()
    hop = make_hop_test(scene.faces, cfg)
    batched = energy_opt(fi, pts, scene.obs, cfg, hop)
    for b in range(len(poses)):
        one = energy_opt(fi[b : b + 1], pts[b : b + 1], scene.obs, cfg, hop)
        assert torch.allclose(one.total, batched.total[b : b + 1], atol=1e-6)
        assert torch.allclose(one.model_view, batched.model_view[b : b + 1], atol=1e-6)
        assert torch.allclose(one.view_view, batched.view_view[b : b + 1], atol=1e-6)
    # E_opt is the documented combination of its terms.
    expect = batched.model_view.sum(1) + 0.3 * batched.view_view.sum((1, 2))
    assert torch.allclose(batched.total, expect)


def test_true_pose_beats_perturbations(scene):
    poses = [scene.true_pose] + perturbations(40, seed=1)
    verts = torch.cat([scene.pose_verts(*p) for p in poses])
    fi, pts = scene.rasterize(verts)
    hop = make_hop_test(scene.faces, EnergyConfig())
    for cfg in (EnergyConfig(), EnergyConfig(background="none"), EnergyConfig(use_view_view=False),
                EnergyConfig(use_model_view=False)):
        e = energy_opt(fi, pts, scene.obs, cfg, hop).total
        beaten = (e[1:] > e[0]).float().mean()
        assert beaten >= 0.95, (cfg, beaten)


def test_background_term_penalizes_claiming_background(scene):
    """A pose that also covers background pixels (a sphere 10 % too big, shifted) costs more with
    the background model than without it, relative to the true pose."""
    o = scene.obs
    true = scene.pose_verts(*scene.true_pose)
    big = (true - scene.centre) * 1.1 + scene.centre + torch.tensor([0.04, 0.0, 0.0])
    fi, pts = scene.rasterize(torch.cat([true, big]))
    e_bg = energy_opt(fi, pts, o, EnergyConfig(use_view_view=False)).total
    e_none = energy_opt(fi, pts, o, EnergyConfig(use_view_view=False, background="none")).total
    assert e_bg[1] > e_bg[0]
    assert (e_bg[1] - e_bg[0]) / e_bg[0] > (e_none[1] - e_none[0]) / e_none[0]


def test_no_background_is_foreground_only(scene):
    o = scene.obs
    fi, _ = scene.rasterize(scene.pose_verts(*scene.true_pose))
    e = energy_opt(fi, None, o, EnergyConfig(use_view_view=False, background="none")).model_view
    psi_f = foreground_distance(fi, o.features, o.fg_weights)
    per_pixel = torch.where(fi >= 0, psi_f / (psi_f + 1.0), torch.full_like(psi_f, 0.5))
    expect = (per_pixel * o.valid).flatten(2).sum(2) / o.valid.flatten(1).sum(1)
    assert torch.allclose(e, expect, atol=1e-6)
    # The same as an observation built without a background model.
    o2 = scene.observation(psi_b=False)
    e2 = energy_opt(fi, None, o2, EnergyConfig(use_view_view=False)).model_view
    assert torch.allclose(e, e2, atol=1e-6)


def test_terms_switch_weigh_and_extend(scene):
    o = scene.obs
    fi, pts = scene.rasterize(scene.pose_verts(*scene.true_pose))
    hop = make_hop_test(scene.faces, EnergyConfig())
    full = energy_opt(fi, pts, o, EnergyConfig(), hop)
    mv = energy_opt(fi, pts, o, EnergyConfig(use_view_view=False), hop)
    assert mv.view_view is None and torch.allclose(mv.total, full.model_view.sum(1))
    vv = energy_opt(fi, pts, o, EnergyConfig(use_model_view=False, lambda_vv=2.0), hop)
    assert vv.model_view is None and torch.allclose(vv.total, 2.0 * full.view_view.sum((1, 2)))
    register_term("extra", "covered_fraction", lambda ctx: (ctx.face_idx >= 0).float().mean((1, 2, 3)))
    ex = energy_opt(fi, pts, o, EnergyConfig(extra_terms={"covered_fraction": 0.5}), hop)
    assert torch.allclose(ex.total, full.total + 0.5 * ex.extras["covered_fraction"])
    loose = energy_opt(fi, pts, o, EnergyConfig(use_model_view=False, view_view="colour_only"))
    assert loose.total <= vv.total / 2.0 + 1e-6  # without the geodesic test nothing gets worse


def test_pose_energy_with_a_given_rasterizer(scene):
    poses = [scene.true_pose] + perturbations(3, seed=4)
    verts = torch.cat([scene.pose_verts(*p) for p in poses])
    pe = PoseEnergy(scene.faces, scene.obs, rasterize=ref_rasterize_fn, points_under_pixels=ref_points)
    got = pe(verts)
    fi, pts = scene.rasterize(verts)
    ref = energy_opt(fi, pts, scene.obs, EnergyConfig(), make_hop_test(scene.faces, EnergyConfig()))
    assert torch.allclose(got.total, ref.total)
    assert pe.timings["poses"] == 4 and pe.timings["raster"] > 0 and pe.timings["energy"] > 0


# --------------------------------------------------------------------------- the soft term


def test_soft_equals_hard_at_binary_coverage_and_gradchecks(scene):
    o = scene.observation(cams=slice(0, 2))
    fi, _ = scene.rasterize(scene.pose_verts(*scene.true_pose), o)
    psi_f = foreground_distance(fi, o.features, o.fg_weights)
    hard = model_view_energy(fi >= 0, psi_f, o.psi_b, o.valid)
    soft = soft_model_view_energy((fi >= 0).double(), psi_f.double(), o.psi_b.double(), o.valid)
    assert torch.allclose(hard.double(), soft, atol=1e-6)
    g = torch.Generator().manual_seed(0)
    cov = torch.rand(1, 2, 6, 7, dtype=torch.float64, generator=g).mul(0.9).add(0.05).requires_grad_()
    pf = torch.rand(1, 2, 6, 7, dtype=torch.float64, generator=g).requires_grad_()
    pb = torch.rand(2, 6, 7, dtype=torch.float64, generator=g).add(0.05).requires_grad_()
    valid = torch.rand(2, 6, 7, generator=g) > 0.2
    assert torch.autograd.gradcheck(lambda a, b, c: soft_model_view_energy(a, b, c, valid), (cov, pf, pb))


def disk_soft_coverage(radius):
    """A differentiable soft coverage of a sphere (centre = mean vertex): a sigmoid of the
    distance to the projected centre, with the renderers.soft_coverage signature."""

    def fn(verts, faces, K, R, t, origin, size, stride, sigma):
        from mocap.energy import window_coords

        centre = verts.mean(1)  # (B, 3)
        uv, z = project_points(centre.unsqueeze(1), K.unsqueeze(0), R.unsqueeze(0), t.unsqueeze(0))  # (B, C, 2)
        h, w = grid_shape(size, stride)
        xs, ys = window_coords(origin, (h, w), stride)
        r = radius * K[:, 0, 0].view(1, -1) / z  # (B, C) pixels
        d = ((xs.unsqueeze(0) - uv[..., 0, None, None]) ** 2 + (ys.unsqueeze(0) - uv[..., 1, None, None]) ** 2).sqrt()
        return torch.sigmoid((r[..., None, None] - d) / sigma)

    return fn


def test_soft_term_gradient_pulls_toward_the_true_position(scene):
    o = scene.observation(cams=slice(0, 2))
    true = scene.pose_verts(*scene.true_pose)
    soft_cov = disk_soft_coverage(0.4)
    raster = lambda *a, **k: Frags(ref_rasterize(*a, **k)[0])  # noqa: E731
    shift = torch.tensor([0.07, 0.0, -0.05], requires_grad=True)
    opt = torch.optim.Adam([shift], lr=0.01)
    first = None
    for _ in range(25):
        opt.zero_grad()
        e = soft_model_view_from_verts(true + shift, scene.faces, o, sigma=1.0, soft_coverage=soft_cov,
                                       rasterize=raster).sum()
        first = float(e.detach()) if first is None else first
        e.backward()
        opt.step()
    assert float(e.detach()) < first
    assert shift.detach().norm() < 0.5 * math.hypot(0.07, 0.05)


# --------------------------------------------------------------------------- benchmark


def test_benchmark_quick_reports_rates(tmp_path):
    res = bench_run(quick=True, out=tmp_path / "energy.json")
    assert res["particles"] == 54 and res["cameras"] == 2
    assert res["energy_evals_per_s"] > 0 and res["non_raster_ms_per_call"] > 0
    assert (tmp_path / "energy.json").exists()


# --------------------------------------------------------------------------- with the real rasterizer


def _renderers():
    renderers = pytest.importorskip("renderers")
    if not all(callable(getattr(renderers, n, None)) for n in ("rasterize", "points_under_pixels")):
        pytest.skip("renderers.rasterize / points_under_pixels have not landed yet")
    return renderers


def test_with_the_real_rasterizer(scene):
    renderers = _renderers()
    poses = [scene.true_pose] + perturbations(40, seed=1)
    verts = torch.cat([scene.pose_verts(*p) for p in poses])
    pe = PoseEnergy(scene.faces, scene.obs)
    real = pe(verts)
    assert (real.total[1:] > real.total[0]).float().mean() >= 0.95
    fi, pts = scene.rasterize(verts)
    ref = energy_opt(fi, pts, scene.obs, EnergyConfig(), make_hop_test(scene.faces, EnergyConfig()))
    # Edge pixels differ between a z-buffer and painter's order; the eq. (6) terms barely.
    assert (real.model_view - ref.model_view).abs().max() < 0.02
    assert (real.view_view - ref.view_view).abs().max() < 0.1
    if hasattr(renderers, "soft_coverage"):
        o = scene.observation(cams=slice(0, 2))
        v = scene.pose_verts(*scene.true_pose).requires_grad_()
        e = soft_model_view_from_verts(v, scene.faces, o, sigma=1.0).sum()
        e.backward()
        assert torch.isfinite(v.grad).all() and v.grad.abs().sum() > 0


# --------------------------------------------------------------------------- the body (paper's claims)

BODY_HW = (280, 320)
PALETTE_BODY = {"shirt": (0.75, 0.15, 0.15), "trousers": (0.15, 0.2, 0.45), "skin": (0.9, 0.7, 0.55), "shoes": (0.1, 0.1, 0.1)}
CLOTHES = {"pelvis": "trousers", "torso": "shirt", "head": "skin", "l_clavicle": "shirt", "l_upperarm": "shirt",
           "l_forearm": "shirt", "l_hand": "skin", "r_clavicle": "shirt", "r_upperarm": "shirt", "r_forearm": "shirt",
           "r_hand": "skin", "l_thigh": "trousers", "l_shin": "trousers", "l_foot": "shoes", "r_thigh": "trousers",
           "r_shin": "trousers", "r_foot": "shoes"}
#: Joint angles in degrees. Long sleeves in the shirt's colour: the arm/torso ambiguity of Fig. 1.
TRUE_POSE = dict(l_shoulder_abd=-25, r_shoulder_abd=-25, l_elbow_flex=20, r_elbow_flex=20, l_knee_flex=10,
                 r_knee_flex=10, l_hip_flex=5)
KEY_POSES = [dict(l_shoulder_abd=-15, r_shoulder_abd=-35, l_elbow_flex=30, r_elbow_flex=10, l_knee_flex=5,
                  r_knee_flex=20, r_hip_flex=10),
             dict(l_shoulder_abd=-35, r_shoulder_abd=-15, l_elbow_flex=10, r_elbow_flex=35, l_knee_flex=15,
                  r_knee_flex=5, l_hip_flex=15)]
#: The paper's Fig. 1 failure poses, as changes of the true pose.
FIG1 = {
    "arm_in_front_of_torso": dict(r_shoulder_abd=-60, r_shoulder_flex=40),
    "forearm_bent_on_the_shirt": dict(r_elbow_flex=120),
    "leg_over_background_of_its_colour": dict(l_hip_abd=25),
}
#: Limbs and the swing / hinge DoFs a perturbation turns (twist about the bone is left out: it
#: barely changes what a camera sees of a limb).
LIMBS = {"l_upperarm": ("l_shoulder_flex", "l_shoulder_abd"), "r_upperarm": ("r_shoulder_flex", "r_shoulder_abd"),
         "l_forearm": ("l_elbow_flex",), "r_forearm": ("r_elbow_flex",),
         "l_thigh": ("l_hip_flex", "l_hip_abd"), "r_thigh": ("r_hip_flex", "r_hip_abd"),
         "l_shin": ("l_knee_flex",), "r_shin": ("r_knee_flex",)}


class BodyScene:
    """The body in shirt, trousers and shoes, two cameras 70 degrees apart, textured backgrounds
    with a trouser-coloured patch where the left leg of a Fig. 1 pose lands; foreground models
    from two key poses, background models from the first key frame."""

    def __init__(self, body, renderers):
        from mocap.body import SEGMENT_NAMES, dof_index

        self.body, self.raster, self.points_fn = body, renderers.rasterize, renderers.points_under_pixels
        self.dof_index = dof_index
        self.faces = body.faces
        segf = body.segment_of_vertex[body.faces].mode(1).values
        g = torch.Generator().manual_seed(0)
        base = torch.tensor([PALETTE_BODY[CLOTHES[SEGMENT_NAMES[s]]] for s in segf.tolist()])
        self.face_colour = (base + 0.04 * torch.randn(base.shape, generator=g)).clamp(0, 1)
        self.K = torch.tensor([[[420.0, 0, 160], [0, 420.0, 140], [0, 0, 1]]] * 2)
        rs, ts = [], []
        for az in (-30.0, 40.0):
            a = math.radians(az)
            r, t = look_at((3.5 * math.sin(a), -3.5 * math.cos(a), 1.1), target=(0, 0, 0.9))
            rs.append(r)
            ts.append(t)
        self.R = torch.from_numpy(np.array(rs)).float()
        self.t = torch.from_numpy(np.array(ts)).float()
        h, w = BODY_HW
        legf = torch.isin(segf, torch.tensor([SEGMENT_NAMES.index(n) for n in ("l_thigh", "l_shin")]))
        fi_fail = self.render(self.verts(FIG1["leg_over_background_of_its_colour"]))[0]
        fi_true = self.render(self.verts())[0]
        self.backgrounds = []
        for c in range(2):
            tex = torch.from_numpy(texture(h, w, seed=20 + c))
            patch = (fi_fail[c] >= 0) & legf[fi_fail[c].clamp_min(0)] & (fi_true[c] < 0)
            patch = torch.from_numpy(cv2.dilate(patch.numpy().astype(np.uint8), np.ones((7, 7), np.uint8)) > 0)
            tex[patch] = torch.tensor(PALETTE_BODY["trousers"]) + 0.04 * torch.randn(int(patch.sum()), 3, generator=g)
            self.backgrounds.append(tex.clamp(0, 1))
        kf_fi = torch.stack([self.render(self.verts(base=k))[0] for k in KEY_POSES])
        kf_img = torch.stack([self.image(f, seed=i) for i, f in enumerate(kf_fi)])
        fg = fit_foreground_models(kf_img, kf_fi, self.faces.shape[0])
        psi_b = []
        self.images = self.image(fi_true, seed=5)
        for c in range(2):
            bgm = fit_background_model(kf_img[0, c], kf_fi[0, c] >= 0)
            psi_b.append(background_distance(bgm, self.images[c]))
        # The tracker's rectangle: the silhouette's bounding box and a margin.
        rects = []
        for c in range(2):
            ys, xs = torch.nonzero(fi_true[c] >= 0, as_tuple=True)
            rects.append([int(xs.min()) - 15, int(ys.min()) - 15, int(xs.max()) + 16, int(ys.max()) + 16])
        rects = torch.tensor(rects)
        size = (int((rects[:, 3] - rects[:, 1]).max()), int((rects[:, 2] - rects[:, 0]).max()))
        self.obs = build_observation(list(self.images), rects[:, :2], size, 1, self.K, self.R, self.t, fg, psi_b,
                                     rects=rects)

    def pose(self, change=None, base=None):
        p = self.body.rest_pose(1)
        angles = dict(TRUE_POSE if base is None else base)
        angles.update(change or {})
        for k, v in angles.items():
            p[0, self.dof_index(k)] = math.radians(v)
        return p

    def verts(self, change=None, base=None):
        return self.body.vertices(self.pose(change, base))

    def render(self, verts):
        return self.raster(verts, self.faces, self.K, self.R, self.t, torch.zeros(2, 2, dtype=torch.long),
                           size=BODY_HW).face_idx

    def image(self, fi, seed):
        g = torch.Generator().manual_seed(seed)
        out = []
        for c in range(2):
            img = torch.where((fi[c] >= 0).unsqueeze(-1), self.face_colour[fi[c].clamp_min(0)], self.backgrounds[c])
            out.append((img + 0.01 * torch.randn(img.shape, generator=g)).clamp(0, 1))
        return torch.stack(out)

    def energies(self, verts, configs):
        o = self.obs
        frags = self.raster(verts, self.faces, o.K, o.R, o.t, o.origin, size=o.size, stride=o.stride)
        pts = self.points_fn(frags, verts, self.faces)
        hop = make_hop_test(self.faces, EnergyConfig())
        return [energy_opt(frags.face_idx, pts, o, cfg, hop) for cfg in configs]


@pytest.fixture(scope="module")
def body_scene(body):
    return BodyScene(body, _renderers())


def test_true_body_pose_beats_200_one_limb_perturbations(body_scene):
    s = body_scene
    rng = np.random.default_rng(0)
    poses = [s.pose()]
    for _ in range(200):
        dofs = LIMBS[list(LIMBS)[rng.integers(len(LIMBS))]]
        d = rng.normal(size=len(dofs))
        d *= rng.uniform(5, 20) / np.linalg.norm(d)
        poses.append(s.pose(dict((k, TRUE_POSE.get(k, 0.0) + float(x)) for k, x in zip(dofs, d))))
    verts = s.body.vertices(torch.cat(poses))
    (e,) = s.energies(verts, [EnergyConfig()])
    assert (e.total[1:] > e.total[0]).float().mean() >= 0.95


def test_fig1_failure_poses_need_the_background_term(body_scene):
    s = body_scene
    for name, change in FIG1.items():
        verts = torch.cat([s.verts(), s.verts(change)])
        full, mv_bg, mv_none = s.energies(verts, [EnergyConfig(), EnergyConfig(use_view_view=False),
                                                  EnergyConfig(use_view_view=False, background="none")])
        assert full.total[1] > full.total[0], name
        pen_bg = float(mv_bg.total[1] - mv_bg.total[0])
        pen_none = float(mv_none.total[1] - mv_none.total[0])
        assert pen_bg > 0, name
        # Less penalized without the background model, in absolute and in relative terms.
        assert pen_none < 0.9 * pen_bg, (name, pen_bg, pen_none)
        assert pen_none / float(mv_none.total[0]) < 0.6 * pen_bg / float(mv_bg.total[0]), name
