"""The paper's marker error (Wang et al. 2017, sec. 7): markers tied to the tracked surface.

At the first frame each ground-truth marker is tied to its nearest point on the tracked mesh
(face + barycentric); the tie is kept for the whole take, so a tracked mesh that slides along
the body is penalised, not forgiven. The error of a frame is the mean Euclidean distance between
the markers and their tied points, in centimetres.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from mocap.errors import InputError
from mocap.evaluate.closest import closest_points, surface_points


class MarkerTie(NamedTuple):
    """face (M,) long, bary (M, 3); frame (M,) long: the frame each marker was tied at."""

    face: torch.Tensor
    bary: torch.Tensor
    frame: torch.Tensor


def as_array3(x, name: str, ndim: int) -> torch.Tensor:
    """x as a tensor of ``ndim`` dimensions whose last is 3 (InputError naming ``name``)."""
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x))
    if t.dim() != ndim or t.shape[-1] != 3:
        want = ", ".join(["_"] * (ndim - 1) + ["3"])
        raise InputError(f"{name} must have shape ({want}), got {tuple(t.shape)}")
    return t


def tie_markers(gt_markers: torch.Tensor, tracked_vertices: torch.Tensor, faces: torch.Tensor) -> MarkerTie:
    """Tie every marker to its nearest tracked-surface point at its first valid frame.

    gt_markers (T, M, 3) (NaN where a marker is not seen); tracked_vertices (T, V, 3);
    faces (F, 3). A marker valid at frame 0 is tied there (the paper's case); one that appears
    later is tied at its first valid frame. A marker never seen keeps face -1.
    """
    valid = torch.isfinite(gt_markers).all(-1)  # (T, M)
    M = gt_markers.shape[1]
    seen = valid.any(0)
    first = torch.where(seen, valid.to(torch.int8).argmax(0), torch.full((M,), -1))
    face = torch.full((M,), -1, dtype=torch.long)
    bary = torch.zeros(M, 3, dtype=tracked_vertices.dtype)
    for f in torch.unique(first[seen]).tolist():  # usually only frame 0
        sel = (first == f).nonzero().flatten()
        sp = closest_points(gt_markers[f, sel], tracked_vertices[f], faces)
        face[sel], bary[sel] = sp.face, sp.bary
    return MarkerTie(face, bary, first)


def marker_distances(
    gt_markers: torch.Tensor, tracked_vertices: torch.Tensor, faces: torch.Tensor, tie: MarkerTie | None = None
) -> torch.Tensor:
    """(T, M) distance in metres of each marker to its tied point; NaN where not seen."""
    if tie is None:
        tie = tie_markers(gt_markers, tracked_vertices, faces)
    ok = tie.face >= 0
    pts = surface_points(tracked_vertices, faces, tie.face.clamp_min(0), tie.bary)  # (T, M, 3)
    d = (pts - gt_markers).norm(dim=-1)
    return torch.where(ok[None] & torch.isfinite(d), d, torch.full_like(d, float("nan")))


def marker_error(gt_markers, tracked_vertices, faces, tie: MarkerTie | None = None) -> np.ndarray:
    """Per-frame marker error in centimetres.

    Args:
        gt_markers: (T, M, 3) ground-truth marker positions, world metres (NaN = not seen).
        tracked_vertices: (T, V, 3) tracked mesh vertices, world metres (float16 is upcast).
        faces: (F, 3) triangles of the tracked mesh.
        tie: a precomputed :class:`MarkerTie` (default: tie at the first frame).
    Returns:
        (T,) float64 mean distance over the markers seen in each frame (NaN if none).
    """
    gt = as_array3(gt_markers, "gt_markers", 3).to(torch.float64)
    verts = as_array3(tracked_vertices, "tracked_vertices", 3).to(torch.float64)
    faces = as_array3(faces, "faces", 2).to(torch.long)
    if gt.shape[0] != verts.shape[0]:
        raise InputError(f"markers have {gt.shape[0]} frames but the tracked mesh has {verts.shape[0]}")
    if gt.shape[0] == 0 or gt.shape[1] == 0:
        raise InputError(f"no markers to score (markers shape {tuple(gt.shape)})")
    d = marker_distances(gt, verts, faces, tie)
    return (torch.nanmean(d, dim=1) * 100.0).numpy()
