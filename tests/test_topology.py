"""Mesh topology helpers: adjacency, triangle-hop neighbourhoods, normals, areas."""

from collections import deque

import numpy as np
import pytest
import torch
import trimesh

from mocap.body.topology import (
    face_adjacency,
    face_areas,
    face_normals,
    geodesic_hops,
    padded_neighbours,
    triangle_neighbourhood,
    within_hops,
)
from mocap.errors import InputError


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=3)  # 1280 triangles
    return torch.from_numpy(np.asarray(m.vertices)).float(), torch.from_numpy(np.asarray(m.faces)).long(), m



@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """These tensors are small: on shared cores torch's thread pool costs more than it gives."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

def _bfs(adj_pairs, n, src, max_hops):
    nb = [[] for _ in range(n)]
    for a, b in adj_pairs:
        nb[a].append(b)
        nb[b].append(a)
    dist = {src: 0}
    q = deque([src])
    while q:
        u = q.popleft()
        if dist[u] == max_hops:
            continue
        for v in nb[u]:
            if v not in dist:
                dist[v] = dist[u] + 1
                q.append(v)
    return dist


# --- smoke / shape


def test_shapes(sphere):
    v, f, _ = sphere
    assert face_normals(v, f).shape == (f.shape[0], 3)
    assert face_areas(v.expand(4, -1, -1), f).shape == (4, f.shape[0])
    nb = triangle_neighbourhood(f, 5)
    assert nb.indptr.shape == (f.shape[0] + 1,)
    assert nb.keys.shape == nb.indices.shape == nb.hops.shape
    assert torch.all(nb.keys[1:] > nb.keys[:-1])  # sorted, unique
    table = padded_neighbours(nb)
    assert table.shape[0] == f.shape[0]


# --- errors


def test_errors(sphere):
    v, f, _ = sphere
    with pytest.raises(InputError, match="faces"):
        face_adjacency(f[:, :2])
    with pytest.raises(InputError, match="integer"):
        face_adjacency(f.float())
    with pytest.raises(InputError, match="verts"):
        face_normals(v[:, :2], f)
    with pytest.raises(InputError, match="only"):
        face_areas(v[:10], f)
    with pytest.raises(InputError, match="mode"):
        face_adjacency(f, mode="bogus")
    nb = triangle_neighbourhood(f, 3)
    with pytest.raises(InputError, match="max_hops"):
        within_hops(nb, torch.tensor([0]), torch.tensor([1]), hops=4)


# --- accuracy


def test_normals_and_areas_match_trimesh(sphere):
    v, f, m = sphere
    assert torch.allclose(face_normals(v, f), torch.from_numpy(np.array(m.face_normals)).float(), atol=1e-5)
    assert torch.allclose(face_areas(v, f), torch.from_numpy(np.array(m.area_faces)).float(), atol=1e-6)


def test_edge_adjacency_matches_trimesh(sphere):
    _, f, m = sphere
    ours = {tuple(p) for p in face_adjacency(f).tolist()}
    ref = {tuple(sorted(p)) for p in np.asarray(m.face_adjacency).tolist()}
    assert ours == ref
    assert len(ours) == 3 * f.shape[0] // 2  # closed manifold: every edge shared by two triangles


def test_vertex_adjacency_contains_edge_adjacency(sphere):
    _, f, _ = sphere
    e = {tuple(p) for p in face_adjacency(f, "edge").tolist()}
    v = {tuple(p) for p in face_adjacency(f, "vertex").tolist()}
    assert e < v


@pytest.mark.parametrize("mode", ["edge", "vertex"])
def test_hops_match_breadth_first_search(sphere, mode):
    _, f, _ = sphere
    n = f.shape[0]
    adj = face_adjacency(f, mode).tolist()
    nb = triangle_neighbourhood(f, 5, mode)
    table = padded_neighbours(nb)
    for src in (0, 17, 555, n - 1):
        dist = _bfs(adj, n, src, 5)
        got = set(table[src][table[src] >= 0].tolist())
        assert got == set(dist)
        b = torch.tensor(sorted(dist))
        h = geodesic_hops(nb, torch.full_like(b, src), b)
        assert h.tolist() == [dist[k] for k in sorted(dist)]
    # Batched membership against the BFS truth on random pairs, with a smaller hop limit too.
    g = torch.Generator().manual_seed(0)
    a = torch.randint(0, n, (400,), generator=g)
    b = torch.cat([torch.randint(0, n, (200,), generator=g), table[a[200:], 1].clamp_min(0)])
    for hops in (5, 2):
        got = within_hops(nb, a, b, hops)
        ref = [b_ in _bfs(adj, n, a_, hops) for a_, b_ in zip(a.tolist(), b.tolist())]
        assert got.tolist() == ref


def test_invalid_ids_are_never_neighbours(sphere):
    _, f, _ = sphere
    nb = triangle_neighbourhood(f, 2)
    a = torch.tensor([-1, 0, 0, f.shape[0]])
    b = torch.tensor([0, -1, 0, 0])
    assert within_hops(nb, a, b).tolist() == [False, False, True, False]
    assert geodesic_hops(nb, a, b).tolist() == [-1, -1, 0, -1]


def test_hop_rings_grow_like_a_triangulated_surface(sphere):
    _, f, _ = sphere
    nb = triangle_neighbourhood(f, 5)
    per_ring = torch.bincount(nb.hops.long()) / f.shape[0]
    # An icosphere is close to the regular lattice: rings of 3, 6, 9, 12, 15 triangles.
    assert torch.allclose(per_ring, torch.tensor([1.0, 3, 6, 9, 12, 15]), atol=0.6)
