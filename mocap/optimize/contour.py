"""Contour points of the posed model: mesh points on the projected silhouette outline.

The refinement's data term (eq. 9) pulls these points onto the rays of their matching image
edges. A contour point is a point on a mesh edge, ``(1 - alpha) v[i] + alpha v[j]`` (a vertex when
``i == j`` or ``alpha == 0``), so the 3D point stays a differentiable function of the pose through
the skinned vertices. Per camera they come as padded tensors with a mask.

:func:`contour_points` gets them from ``renderers.silhouette_contour`` (or any function of the
same signature passed as ``silhouette_fn``) and converts its output with :func:`as_contour_points`.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import torch
from torch import Tensor

from mocap.errors import InputError

__all__ = ["ContourPoints", "contour_points", "as_contour_points", "contour_from_vertices", "contour_points_3d"]


class ContourPoints(NamedTuple):
    """Contour points of one posed mesh in C cameras, padded to M per camera.

    vidx: (C, M, 2) long, the mesh edge (i, j) each point lies on; alpha: (C, M) position along
    it; uv: (C, M, 2) pixel coordinates; normal: (C, M, 2) unit outward outline normal;
    mask: (C, M) bool, which entries are real.
    """

    vidx: Tensor
    alpha: Tensor
    uv: Tensor
    normal: Tensor
    mask: Tensor


def contour_from_vertices(vertex_idx: Tensor, uv: Tensor, normal: Tensor, mask: Tensor) -> ContourPoints:
    """ContourPoints whose points are mesh vertices: vertex_idx (C, M) -> vidx (C, M, 2), alpha 0."""
    vi = vertex_idx.long()
    return ContourPoints(torch.stack([vi, vi], dim=-1), torch.zeros(vi.shape, dtype=uv.dtype, device=uv.device), uv, normal, mask.bool())


def contour_points_3d(verts: Tensor, vidx: Tensor, alpha: Tensor) -> Tensor:
    """The 3D contour points: verts (..., V, 3), vidx (M, 2), alpha (M,) -> (..., M, 3)."""
    a = alpha.to(verts.dtype)[:, None]
    return (1 - a) * verts[..., vidx[:, 0], :] + a * verts[..., vidx[:, 1], :]


def _field(out: Any, names: tuple[str, ...], required: bool = True):
    for n in names:
        value = getattr(out, n, None)
        if value is None and isinstance(out, dict):
            value = out.get(n)
        if value is not None:
            return value
    if required:
        raise InputError(f"silhouette contour output has none of the fields {', '.join(names)}")
    return None


def as_contour_points(out: Any) -> ContourPoints:
    """Convert a silhouette-contour result to :class:`ContourPoints`.

    Accepts ContourPoints itself, or an object/dict with per-camera padded tensors (a leading
    batch dimension of 1 is dropped): vertex ids ``vertex_idx`` (C, M), or edges ``edge_idx``
    (C, M, 2) with ``alpha`` (C, M); ``uv`` (C, M, 2); ``normal``/``normals`` (C, M, 2);
    ``mask``/``valid`` (C, M).
    """
    if isinstance(out, ContourPoints):
        return out
    uv = _field(out, ("uv", "points_2d", "xy"))
    normal = _field(out, ("normal", "normals"))
    mask = _field(out, ("mask", "valid"))
    edge = _field(out, ("edge_idx", "edges", "edge_vertices"), required=False)
    if edge is not None:
        alpha = _field(out, ("alpha", "edge_t", "t"))
    else:
        vert = _field(out, ("vertex_idx", "vert_idx", "verts_idx", "vertices"))
    if uv.dim() == 4:  # (B=1, C, M, 2)
        if uv.shape[0] != 1:
            raise InputError(f"contour points: expected one pose, got a batch of {uv.shape[0]}")
        uv, normal, mask = uv[0], normal[0], mask[0]
        if edge is not None:
            edge, alpha = edge[0], alpha[0]
        else:
            vert = vert[0]
    if edge is not None:
        return ContourPoints(edge.long(), alpha.to(uv.dtype), uv, normal, mask.bool())
    return contour_from_vertices(vert, uv, normal, mask)


def contour_points(
    model,
    verts: Tensor,
    faces: Tensor | None,
    cams,
    image_size: tuple[int, int],
    silhouette_fn: Callable[..., Any] | None = None,
    **kwargs: Any,
) -> ContourPoints:
    """Contour points of posed vertices in every camera.

    Args:
        model: the BodyModel (its faces are used when ``faces`` is None).
        verts: (V, 3) or (1, V, 3) posed vertices; faces: (F, 3) or None.
        cams: K (C, 3, 3), R (C, 3, 3), t (C, 3) (e.g. StackedCameras).
        image_size: (H, W) of the images.
        silhouette_fn: ``fn(verts (1, V, 3), faces, K, R, t, image_size=(H, W), **kwargs)``;
            default ``renderers.silhouette_contour``.
    Returns:
        ContourPoints of C cameras.
    """
    if faces is None:
        faces = model.faces
    if verts.dim() == 2:
        verts = verts[None]
    if silhouette_fn is None:
        try:
            from renderers import silhouette_contour as silhouette_fn  # type: ignore[no-redef]
        except ImportError:
            raise InputError("renderers.silhouette_contour is not available: pass a contour function") from None
    out = silhouette_fn(verts, faces, cams.K, cams.R, cams.t, image_size=tuple(image_size), **kwargs)
    return as_contour_points(out)
