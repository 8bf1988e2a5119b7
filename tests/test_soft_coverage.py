"""Soft coverage: shapes -> errors -> agreement with the hard mask -> gradients (finite differences)."""

from __future__ import annotations

import pytest
import torch
import trimesh

from mocap.errors import InputError
from renderers import rasterize, soft_coverage
from renderers.standin import standin_body, standin_cameras

RECT = (400, 300)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """One torch thread: on a shared 2-core machine, 2-thread OpenMP regions wait for a
    descheduled worker at every op and small renders run 10-100x slower."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def tiny_scene(dtype=torch.float64):
    """An icosahedron 0.1 m across, 1 m in front of a 12x10 px camera, off-centre so that no
    vertex or edge falls exactly on a pixel centre (where the distance is not differentiable)."""
    ico = trimesh.creation.icosphere(subdivisions=0)
    v = torch.tensor(ico.vertices, dtype=dtype) * 0.1 + torch.tensor([0.013, -0.021, 1.0], dtype=dtype)
    f = torch.tensor(ico.faces)
    K = torch.tensor([[[40.0, 0, 6], [0, 40.0, 5], [0, 0, 1]]], dtype=dtype)
    return v, f, K, torch.eye(3, dtype=dtype)[None], torch.zeros(1, 3, dtype=dtype), torch.zeros(1, 2).long()


def test_shape_range_and_errors():
    v, f, K, R, t, o = tiny_scene(torch.float32)
    cov = soft_coverage(v[None].expand(2, -1, -1), f, K, R, t, o, (10, 12), sigma=1.0)
    assert cov.shape == (2, 1, 10, 12) and cov.dtype == torch.float32
    assert float(cov.min()) >= 0.0 and float(cov.max()) <= 1.0
    assert float(cov[0, 0, 5, 6]) > 0.9 and float(cov[0, 0, 0, 0]) < 0.1
    with pytest.raises(InputError, match="sigma"):
        soft_coverage(v[None], f, K, R, t, o, (10, 12), sigma=0.0)
    with pytest.raises(InputError, match="tile"):
        soft_coverage(v[None], f, K, R, t, o, (10, 12), tile=0)
    with pytest.raises(InputError, match="verts"):
        soft_coverage(v[None, :, :2], f, K, R, t, o, (10, 12))


def test_converges_to_hard_mask():
    body = standin_body()
    K, R, t, o = standin_cameras(2)
    v = body.verts[None]
    hard = rasterize(v, body.faces, K, R, t, o, RECT, 4).mask.float()
    soft = soft_coverage(v, body.faces, K, R, t, o, RECT, 4, sigma=0.3)
    assert float(((soft > 0.5).float() == hard).float().mean()) > 0.99
    wide = soft_coverage(v, body.faces, K, R, t, o, RECT, 4, sigma=3.0)
    assert float((wide - hard).abs().mean()) > float((soft - hard).abs().mean())  # blurrier


def test_chunking_and_cutoff_do_not_change_values():
    v, f, K, R, t, o = tiny_scene()
    a = soft_coverage(v[None], f, K, R, t, o, (10, 12), sigma=1.0, cutoff=1e3)
    b = soft_coverage(v[None], f, K, R, t, o, (10, 12), sigma=1.0, cutoff=1e3, tile=3, max_elements=50)
    assert torch.allclose(a, b, atol=1e-12)
    c = soft_coverage(v[None], f, K, R, t, o, (10, 12), sigma=1.0)  # default cutoff 10 sigma
    assert torch.allclose(a, c, atol=1e-3)


def test_gradcheck_float64():
    v, f, K, R, t, o = tiny_scene()

    def fn(x):
        return soft_coverage(x[None], f, K, R, t, o, (10, 12), sigma=1.0, cutoff=1e3)

    assert torch.autograd.gradcheck(fn, (v.clone().requires_grad_(True),), eps=1e-6, atol=1e-6)


def test_gradient_moves_towards_target():
    """A few gradient steps on a translation pull the soft silhouette onto a shifted target."""
    v, f, K, R, t, o = tiny_scene()
    target = soft_coverage((v + torch.tensor([0.02, 0.01, 0.0], dtype=v.dtype))[None], f, K, R, t, o, (10, 12), sigma=1.0)
    shift = torch.zeros(3, dtype=v.dtype, requires_grad=True)
    opt = torch.optim.Adam([shift], lr=0.006)
    first = None
    for _ in range(25):
        cov = soft_coverage((v + shift)[None], f, K, R, t, o, (10, 12), sigma=1.0)
        loss = ((cov - target) ** 2).sum()
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.2 * first
    assert float(shift.detach()[0]) > 0.01
