"""Attributes through fragments (interpolate, texture, Lambert, 3D points) and the contour."""

from __future__ import annotations

import math

import pytest
import torch
import trimesh

from mocap.errors import InputError
from renderers import (
    interpolate,
    mesh_edges,
    points_under_pixels,
    rasterize,
    sample_texture,
    shade_lambert,
    silhouette_contour,
    vertex_normals,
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


def sphere_scene(radius=0.2, centre=(0.03, -0.02, 1.5), sub=3):
    s = trimesh.creation.icosphere(sub)
    v = torch.tensor(s.vertices, dtype=torch.float32) * radius + torch.tensor(centre)
    K = torch.tensor([[[300.0, 0.0, 64.0], [0.0, 300.0, 48.0], [0.0, 0.0, 1.0]]])
    return v[None], torch.tensor(s.faces), K, torch.eye(3)[None], torch.zeros(1, 3), torch.zeros(1, 2).long()


@pytest.fixture(scope="module")
def body_frags():
    body = standin_body()
    v = random_poses(body, 2, seed=1)
    K, R, t, o = standin_cameras(2)
    return body, v, (K, R, t, o), rasterize(v, body.faces, K, R, t, o, RECT, 2)


def test_interpolate_kinds(body_frags):
    body, v, _, fr = body_frags
    m = fr.mask
    const = interpolate(fr, torch.full((v.shape[1], 2), 3.0))
    assert const.shape == fr.face_idx.shape + (2,)
    assert torch.allclose(const[m], torch.tensor(3.0)) and (const[~m] == 0).all()
    ids = interpolate(fr, torch.arange(body.faces.shape[0]).float()[:, None], kind="face")
    assert torch.equal(ids[..., 0][m].long(), fr.face_idx[m])
    # per-corner: one-hot corners give back the barycentrics
    corner = torch.eye(3).expand(body.faces.shape[0], 3, 3)
    assert torch.allclose(interpolate(fr, corner)[m], fr.bary[m], atol=1e-6)
    # batched per-vertex attributes
    pts = interpolate(fr, v)
    assert torch.allclose(pts, points_under_pixels(fr, v))
    with pytest.raises(InputError):
        interpolate(fr, torch.zeros(7, 2))
    with pytest.raises(InputError, match="kind"):
        interpolate(fr, v, kind="edge")


def test_points_under_pixels_reproject(body_frags):
    body, v, (K, R, t, o), fr = body_frags
    X = points_under_pixels(fr, v, body.faces)
    m = fr.mask
    xc = torch.einsum("cij,bchwj->bchwi", R, X) + t[None, :, None, None]
    u = K[None, :, None, None, 0, 0] * xc[..., 0] / xc[..., 2] + K[None, :, None, None, 0, 2]
    w = K[None, :, None, None, 1, 1] * xc[..., 1] / xc[..., 2] + K[None, :, None, None, 1, 2]
    px = fr.pixel_coords()[None].expand_as(torch.stack([u, w], -1))
    err = (torch.stack([u, w], -1) - px).norm(dim=-1)[m]
    assert float(err.max()) < 2e-3  # the ray through the pixel centre hits X
    assert torch.allclose(xc[..., 2][m], fr.depth[m], rtol=1e-5)
    assert (X[~m] == 0).all()
    vg = v.clone().requires_grad_(True)
    points_under_pixels(fr, vg).sum().backward()
    assert vg.grad.abs().sum() > 0


def test_sample_texture():
    v, f, K, R, t, o = sphere_scene()
    fr = rasterize(v, f, K, R, t, o, (96, 128))
    # u from the world x, v constant: a horizontal ramp texture gives back u
    uv = torch.stack([(v[0, :, 0] + 0.5).clamp(0, 1), torch.full_like(v[0, :, 0], 0.25)], -1)
    Ht, Wt = 8, 256
    ramp = torch.linspace(0, 1, Wt).view(1, Wt, 1).expand(Ht, Wt, 3).contiguous()
    tex = sample_texture(fr, uv, ramp)
    expect = interpolate(fr, uv[:, :1])
    m = fr.mask[0, 0]
    # bilinear lookup of a linear ramp is linear: texel centres at (k + 0.5) / Wt
    want = ((expect[0, 0, ..., 0] * Wt - 0.5) / (Wt - 1)).clamp(0, 1)
    assert torch.allclose(tex[0, 0, ..., 0][m], want[m], atol=1e-4)
    assert (tex[0, 0][~m] == 0).all()


def test_shade_lambert_and_normals():
    v, f, K, R, t, o = sphere_scene()
    n = vertex_normals(v, f)
    radial = torch.nn.functional.normalize(v - torch.tensor([0.03, -0.02, 1.5]), dim=-1)
    assert float((n * radial).sum(-1).min()) > 0.99
    fr = rasterize(v, f, K, R, t, o, (96, 128))
    img = shade_lambert(fr, v, light_dir=(0.0, 0.0, -1.0), ambient=0.2, diffuse=0.8)  # headlight
    assert img.shape == (1, 1, 96, 128, 3)
    assert float(img.min()) >= 0 and float(img.max()) <= 1
    m = fr.mask[0, 0]
    centre = img[0, 0, 46, 64, 0]
    rim = img[0, 0][m][:, 0].min()
    assert abs(float(centre) - 0.8) < 0.02  # grey albedo 0.8 x (ambient + diffuse), facing the light
    assert float(rim) < 0.4 and (img[0, 0][~m] == 0).all()
    red = shade_lambert(fr, v, albedo=torch.tensor([[1.0, 0.0, 0.0]]).expand(v.shape[1], 3))
    assert (red[..., 1:] == 0).all() and float(red[..., 0].max()) > 0.5


# ---------------------------------------------------------------- contour
def test_mesh_edges():
    s = trimesh.creation.icosphere(2)
    e = mesh_edges(torch.tensor(s.faces))
    assert e.verts.shape == (len(s.faces) * 3 // 2, 2)
    assert (e.faces >= 0).all()  # closed: two faces per edge
    strip = mesh_edges(torch.tensor([[0, 1, 2], [2, 1, 3]]))
    assert strip.verts.shape[0] == 5 and int((strip.faces[:, 1] < 0).sum()) == 4
    with pytest.raises(InputError, match="non-manifold"):
        mesh_edges(torch.tensor([[0, 1, 2], [1, 0, 3], [0, 1, 4]]))


def test_sphere_contour():
    v, f, K, R, t, o = sphere_scene()
    c = silhouette_contour(v, f, K, R, t, o, (96, 128))
    m = c.mask[0, 0]
    assert int(m.sum()) > 30
    # the projected outline of a sphere is a circle around the projected centre
    cx = 300 * 0.03 / 1.5 + 64
    cy = 300 * -0.02 / 1.5 + 48
    rad = 300 * 0.2 / math.sqrt(1.5**2 - 0.2**2)
    d = (c.uv[0, 0][m] - torch.tensor([cx, cy])).norm(dim=-1)
    assert float((d - rad).abs().max()) < 1.5
    radial = torch.nn.functional.normalize(c.uv[0, 0][m] - torch.tensor([cx, cy]), dim=-1)
    assert float((radial * c.normal[0, 0][m]).sum(-1).min()) > 0.8  # normals point outwards
    assert c.outer[0, 0][m].float().mean() > 0.9
    assert c.vertex_mask[0, 0].sum() > 0
    # same result through the whole-image form used by the refinement
    c2 = silhouette_contour(v, f, K, R, t, image_size=(96, 128))
    assert torch.equal(c2.mesh_edge, c.mesh_edge)


def test_occluded_contour_is_masked():
    back, f, K, R, t, o = sphere_scene(radius=0.2, centre=(0.0, 0.0, 2.0))
    front, _, _, _, _, _ = sphere_scene(radius=0.14, centre=(0.0, 0.0, 1.0))  # 42 px: hides its 30 px
    verts = torch.cat([back, front], 1)
    faces = torch.cat([f, f + back.shape[1]])
    c = silhouette_contour(verts, faces, K, R, t, o, (96, 128))
    m = c.mask[0, 0]
    assert int(m.sum()) > 30
    assert (c.edge_idx[0, 0][m] >= back.shape[1]).all()  # only the front sphere's outline


def test_body_contour_compatible_with_refinement(body_frags):
    body, v, (K, R, t, o), fr = body_frags
    c = silhouette_contour(v, body.faces, K, R, t, o, RECT, 2, fragments=fr)
    assert c.mask.shape[:2] == (2, 2) and c.uv.shape[-1] == 2
    assert (c.mask.sum(-1) > 100).all() and (c.outer.sum(-1) > 50).all()
    from mocap.optimize.contour import as_contour_points

    one = silhouette_contour(v[:1], body.faces, K, R, t, image_size=(540, 960))
    cp = as_contour_points(one)
    assert cp.uv.shape[0] == 2 and cp.mask.any()
    vg = v[:1].clone().requires_grad_(True)
    cc = silhouette_contour(vg, body.faces, K, R, t, o, RECT, 2)
    (cc.uv * cc.mask.unsqueeze(-1)).sum().backward()
    assert vg.grad.abs().sum() > 0
