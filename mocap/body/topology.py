"""Mesh topology helpers: triangle adjacency, triangle-hop geodesic neighbourhoods, normals, areas.

Pure functions on ``verts (..., V, 3)`` float and ``faces (F, 3)`` long tensors. The view-view term
of the paper (eq. 7) asks, for millions of (triangle seen in camera m, triangle seen in camera n)
pairs per iteration, "are these within 5 triangles of each other on the surface?". The answer is
precomputed once per mesh as a sorted table of encoded pairs ``a * F + b`` (plus a CSR view and a
padded ``(F, K)`` table), so that the batched membership test is one ``torch.searchsorted``.

This module imports only torch, numpy and scipy so that it works on its own.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import torch

from mocap.errors import InputError

__all__ = [
    "TriangleNeighbourhood",
    "check_faces",
    "face_adjacency",
    "face_areas",
    "face_normals",
    "geodesic_hops",
    "padded_neighbours",
    "triangle_neighbourhood",
    "within_hops",
]


def check_faces(faces: torch.Tensor, n_vertices: int | None = None) -> torch.Tensor:
    """Validate a ``(F, 3)`` integer face tensor and return it as long."""
    if not isinstance(faces, torch.Tensor):
        raise InputError(f"faces must be a torch.Tensor, got {type(faces).__name__}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"faces must have shape (F, 3), got {tuple(faces.shape)}")
    if faces.dtype.is_floating_point or faces.dtype == torch.bool:
        raise InputError(f"faces must be an integer tensor, got {faces.dtype}")
    faces = faces.long()
    if faces.numel() and int(faces.min()) < 0:
        raise InputError("faces contain a negative vertex index")
    if n_vertices is not None and faces.numel() and int(faces.max()) >= n_vertices:
        raise InputError(f"faces index vertex {int(faces.max())} but there are only {n_vertices} vertices")
    return faces


def _check_verts(verts: torch.Tensor) -> None:
    if not isinstance(verts, torch.Tensor) or verts.ndim < 2 or verts.shape[-1] != 3:
        shape = tuple(verts.shape) if isinstance(verts, torch.Tensor) else type(verts).__name__
        raise InputError(f"verts must have shape (..., V, 3), got {shape}")
    if not verts.dtype.is_floating_point:
        raise InputError(f"verts must be a floating-point tensor, got {verts.dtype}")


def _face_edges(verts: torch.Tensor, faces: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    _check_verts(verts)
    faces = check_faces(faces, verts.shape[-2])
    v0 = verts[..., faces[:, 0], :]
    v1 = verts[..., faces[:, 1], :]
    v2 = verts[..., faces[:, 2], :]
    return v0, v1, v2


def face_normals(verts: torch.Tensor, faces: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Unit normals ``(..., F, 3)`` of the triangles (right-handed: counter-clockwise winding).

    Degenerate triangles get a zero normal rather than NaN.
    """
    v0, v1, v2 = _face_edges(verts, faces)
    n = torch.cross(v1 - v0, v2 - v0, dim=-1)
    return n / n.norm(dim=-1, keepdim=True).clamp_min(eps)


def face_areas(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Triangle areas ``(..., F)``."""
    v0, v1, v2 = _face_edges(verts, faces)
    return 0.5 * torch.cross(v1 - v0, v2 - v0, dim=-1).norm(dim=-1)


def face_adjacency(faces: torch.Tensor, mode: str = "edge") -> torch.Tensor:
    """Pairs of adjacent triangles ``(E, 2)`` long, each unordered pair once with ``a < b``.

    ``mode="edge"``: triangles sharing an edge (the usual dual graph; hops across it are the
    "triangles away" of the paper). ``mode="vertex"``: triangles sharing at least one vertex.
    """
    faces = check_faces(faces)
    f = faces.shape[0]
    if f == 0:
        return torch.zeros((0, 2), dtype=torch.long)
    fnp = faces.cpu().numpy()
    if mode == "edge":
        # Every triangle contributes its 3 undirected edges; triangles with the same edge key pair up.
        e = np.concatenate([fnp[:, [0, 1]], fnp[:, [1, 2]], fnp[:, [2, 0]]], axis=0)
        e.sort(axis=1)
        owner = np.tile(np.arange(f), 3)
        key = e[:, 0].astype(np.int64) * (int(fnp.max()) + 1) + e[:, 1]
        order = np.argsort(key, kind="stable")
        key, owner = key[order], owner[order]
        # Group equal keys: all pairs within a group (non-manifold edges have >2 owners).
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        counts = np.diff(np.r_[starts, key.size])
        pairs = []
        for c in np.unique(counts[counts > 1]):
            g = starts[counts == c]
            for i in range(c):
                for j in range(i + 1, c):
                    pairs.append(np.stack([owner[g + i], owner[g + j]], axis=1))
        if not pairs:
            return torch.zeros((0, 2), dtype=torch.long)
        p = np.concatenate(pairs, axis=0)
    elif mode == "vertex":
        nv = int(fnp.max()) + 1
        inc = sp.csr_matrix(
            (np.ones(3 * f, dtype=np.int32), (np.repeat(np.arange(f), 3), fnp.reshape(-1))), shape=(f, nv)
        )
        a = (inc @ inc.T).tocoo()
        keep = a.row < a.col
        p = np.stack([a.row[keep], a.col[keep]], axis=1)
    else:
        raise InputError(f"face_adjacency mode must be 'edge' or 'vertex', got {mode!r}")
    p.sort(axis=1)
    p = np.unique(p[p[:, 0] != p[:, 1]], axis=0)
    return torch.from_numpy(p.astype(np.int64))


class TriangleNeighbourhood(NamedTuple):
    """All ordered triangle pairs ``(a, b)`` within ``max_hops`` hops on the dual graph, ``a`` included.

    indptr (F + 1,) long, indices (nnz,) long: CSR rows, neighbours of ``a`` in
    ``indices[indptr[a]:indptr[a + 1]]`` sorted by index.
    hops (nnz,) uint8: hop distance of each stored pair (0 for ``a`` itself).
    keys (nnz,) long: ``a * n_faces + b``, sorted (the CSR order), for the batched membership test.
    """

    indptr: torch.Tensor
    indices: torch.Tensor
    hops: torch.Tensor
    keys: torch.Tensor
    n_faces: int
    max_hops: int


def triangle_neighbourhood(faces: torch.Tensor, max_hops: int = 5, mode: str = "edge") -> TriangleNeighbourhood:
    """Triangle-hop geodesic neighbourhoods up to ``max_hops`` (breadth-first, all triangles at once).

    Uses sparse boolean matrix products: reach_k = reach_(k-1) + reach_(k-1) @ A, where A is the
    adjacency of :func:`face_adjacency`. Costs about F * (number within max_hops) memory, which is
    roughly 5000 * 50 pairs for a body mesh at 5 edge hops.
    """
    faces = check_faces(faces)
    if not isinstance(max_hops, int) or max_hops < 0 or max_hops > 255:
        raise InputError(f"max_hops must be an integer in [0, 255], got {max_hops!r}")
    f = faces.shape[0]
    if f == 0:
        raise InputError("faces is empty: no triangles to build a neighbourhood for")
    adj = face_adjacency(faces, mode).numpy()
    a = sp.csr_matrix(
        (np.ones(2 * len(adj), dtype=np.int32), (np.r_[adj[:, 0], adj[:, 1]], np.r_[adj[:, 1], adj[:, 0]])),
        shape=(f, f),
    )
    # Hop distance stored as (hop + 1) so that the sparse zeros mean "not reached yet".
    dist = sp.identity(f, dtype=np.int16, format="csr")
    frontier = sp.identity(f, dtype=np.int32, format="csr")
    for k in range(1, max_hops + 1):
        if frontier.nnz == 0:
            break
        step = frontier @ a
        step.data[:] = 1
        reached = dist.copy()
        reached.data[:] = 1
        new = step - step.multiply(reached)  # reached by this hop and not before
        new.eliminate_zeros()
        new = new.astype(np.int32)
        if new.nnz == 0:
            break
        dist = dist + (k + 1) * new.astype(np.int16)
        frontier = new
    dist = dist.tocsr()
    dist.sort_indices()
    indptr = torch.from_numpy(dist.indptr.astype(np.int64))
    indices = torch.from_numpy(dist.indices.astype(np.int64))
    hops = torch.from_numpy((dist.data - 1).astype(np.uint8))
    rows = torch.repeat_interleave(torch.arange(f, dtype=torch.long), indptr[1:] - indptr[:-1])
    keys = rows * f + indices
    return TriangleNeighbourhood(indptr, indices, hops, keys, f, max_hops)


def _lookup(nbhd: TriangleNeighbourhood, a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Position in ``keys`` and found-flag for each pair; invalid ids (<0 or >=F) are not found."""
    if a.shape != b.shape:
        a, b = torch.broadcast_tensors(a, b)
    f = nbhd.n_faces
    ok = (a >= 0) & (a < f) & (b >= 0) & (b < f)
    q = torch.where(ok, a.long() * f + b.long(), torch.zeros_like(a, dtype=torch.long))
    keys = nbhd.keys.to(q.device)
    pos = torch.searchsorted(keys, q.reshape(-1)).reshape(q.shape).clamp_max(max(keys.numel() - 1, 0))
    found = ok & (keys[pos] == q)
    return pos, found


def within_hops(nbhd: TriangleNeighbourhood, a: torch.Tensor, b: torch.Tensor, hops: int | None = None) -> torch.Tensor:
    """Batched test "is triangle ``b`` within ``hops`` triangle hops of triangle ``a``?", any shape.

    ``a``, ``b``: broadcastable long tensors of triangle ids; ids outside ``[0, F)`` (for example -1,
    "no triangle") give False. ``hops`` defaults to the table's ``max_hops`` and may not exceed it.
    Cost: one binary search per pair, no per-pair memory beyond the result.
    """
    if hops is None:
        hops = nbhd.max_hops
    if hops > nbhd.max_hops:
        raise InputError(f"hops={hops} exceeds the neighbourhood table's max_hops={nbhd.max_hops}")
    pos, found = _lookup(nbhd, a, b)
    if hops < nbhd.max_hops:
        found = found & (nbhd.hops.to(pos.device)[pos].long() <= hops)
    return found


def geodesic_hops(nbhd: TriangleNeighbourhood, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Triangle-hop distance between ``a`` and ``b`` (broadcast), -1 when beyond ``max_hops`` or invalid."""
    pos, found = _lookup(nbhd, a, b)
    h = nbhd.hops.to(pos.device)[pos].long()
    return torch.where(found, h, torch.full_like(h, -1))


def padded_neighbours(nbhd: TriangleNeighbourhood) -> torch.Tensor:
    """The neighbourhood as a ``(F, K)`` long table padded with -1 (K = largest neighbourhood)."""
    counts = nbhd.indptr[1:] - nbhd.indptr[:-1]
    k = int(counts.max()) if counts.numel() else 0
    table = torch.full((nbhd.n_faces, k), -1, dtype=torch.long)
    rows = torch.repeat_interleave(torch.arange(nbhd.n_faces), counts)
    cols = torch.arange(nbhd.indices.numel()) - nbhd.indptr[rows]
    table[rows, cols] = nbhd.indices
    return table
