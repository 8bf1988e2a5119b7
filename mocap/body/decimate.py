"""Decimation of the anny mesh to about 5000 triangles, keeping a mapping to the full mesh.

The decimated vertices are snapped to distinct vertices of the full mesh, so the mapping is a
plain index: skinning weights, UVs, phenotype changes and keypoint regressors of the full mesh
carry over exactly.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree


def largest_component(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces of the largest connected component (drops eyes, teeth and tongue). -> (F', 3)."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    comps = trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(faces)))
    keep = max(comps, key=len)
    return faces[np.sort(keep)]


def distinct_nearest(query: np.ndarray, points: np.ndarray, k: int = 16) -> np.ndarray:
    """For each query point a distinct index into ``points``, nearest first (greedy).

    Args:
        query: (Q, 3); points: (N, 3), N >= Q.
    Returns:
        (Q,) int64 indices, all different.
    """
    tree = cKDTree(points)
    dist, idx = tree.query(query, k=min(k, len(points)))
    order = np.argsort(dist[:, 0])  # the best-placed queries choose first
    taken = np.zeros(len(points), dtype=bool)
    out = np.full(len(query), -1, dtype=np.int64)
    for q in order:
        for j in idx[q]:
            if not taken[j]:
                taken[j] = True
                out[q] = j
                break
    missing = np.flatnonzero(out < 0)
    if len(missing):  # rare: all k neighbours taken; search among the free ones
        free = np.flatnonzero(~taken)
        sub = cKDTree(points[free])
        for q in missing:
            _, j = sub.query(query[q], k=min(len(missing) + 1, len(free)))
            for jj in np.atleast_1d(j):
                if not taken[free[jj]]:
                    taken[free[jj]] = True
                    out[q] = free[jj]
                    break
    return out


def decimate(vertices: np.ndarray, faces: np.ndarray, target_faces: int = 5000):
    """Decimate a closed mesh and map the result onto the original vertices.

    Args:
        vertices: (N, 3) full-mesh rest vertices; faces: (F, 3).
        target_faces: wanted number of triangles (quadric decimation lands close to it).
    Returns:
        full_index: (V,) index of the full-mesh vertex each decimated vertex sits on;
        faces: (F', 3) decimated faces indexing the V decimated vertices.
    """
    import fast_simplification

    body_faces = largest_component(vertices, faces)
    if target_faces >= len(body_faces):
        used = np.unique(body_faces)
        remap = np.full(len(vertices), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        return used.astype(np.int64), remap[body_faces]
    reduction = 1.0 - target_faces / len(body_faces)
    v2, f2 = fast_simplification.simplify(
        vertices.astype(np.float64), body_faces.astype(np.int32), target_reduction=reduction
    )
    used = np.unique(body_faces)
    full_index = used[distinct_nearest(v2, vertices[used])]
    f2 = np.asarray(f2, dtype=np.int64)
    # Snapping can flip a sliver; drop degenerate faces (repeated vertex) only.
    ok = (f2[:, 0] != f2[:, 1]) & (f2[:, 1] != f2[:, 2]) & (f2[:, 0] != f2[:, 2])
    return full_index, f2[ok]
