"""Mesh-sequence export of a tracked motion through trimesh (one PLY/OBJ per frame, or a GLB)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from mocap.errors import InputError

FORMATS = ("ply", "obj", "glb")


def export_mesh_sequence(out_dir: str | Path, vertices, faces, fmt: str = "ply", frame_index=None) -> list[Path]:
    """Write one mesh file per frame.

    Args:
        vertices: (T, V, 3) world metres (numpy or tensor); faces: (F, 3).
        fmt: 'ply', 'obj' or 'glb'.
        frame_index: (T,) timeline frame of each mesh, used in the file names (default 0..T-1).
    Returns:
        The written paths, ``out_dir/frame_%06d.<fmt>``.
    """
    if fmt not in FORMATS:
        raise InputError(f"unknown mesh format '{fmt}' (known: {', '.join(FORMATS)})")
    verts = np.asarray(vertices, dtype=np.float32)
    faces = np.asarray(faces, dtype=np.int64)
    if verts.ndim != 3 or verts.shape[-1] != 3:
        raise InputError(f"vertices must have shape (T, V, 3), got {verts.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.max() >= verts.shape[1]:
        raise InputError("faces must have shape (F, 3) and index the vertices")
    index = np.arange(len(verts)) if frame_index is None else np.asarray(frame_index)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for t, v in zip(index, verts):
        p = out / f"frame_{int(t):06d}.{fmt}"
        trimesh.Trimesh(v, faces, process=False).export(p)
        paths.append(p)
    return paths
