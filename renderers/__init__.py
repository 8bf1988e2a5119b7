"""Batched rendering of posed meshes for analysis-by-synthesis: the hot path of the project.

B poses x C cameras in one call, pure torch (CPU here, GPU unchanged), each camera looking at
a pixel rectangle of its image (``origin`` (C, 2), common ``size`` (H_full, W_full), ``stride``).

- :func:`rasterize` -> :class:`Fragments` (face_idx, bary, depth, (B, C, H, W)): hard z-buffer.
  ``face_subset=`` renders a part; ``background=`` seeds the z-buffer with a rendering of the
  static part (render it once, then only the moving part per particle); :func:`composite`
  does the same after the fact; ``out=`` recycles buffers in a loop.
- :func:`soft_coverage` -> (B, C, H, W) differentiable silhouette for refinement.
- :func:`interpolate`, :func:`sample_texture`, :func:`shade_lambert`,
  :func:`points_under_pixels`: per-pixel attributes through the barycentrics.
- :func:`silhouette_contour`: the mesh edges on the visible outline.
- :func:`set_compile`: fuse the rasterizer's kernels with ``torch.compile`` (opt-in; also the
  environment variable ``MOCAP_RENDER_COMPILE=1``).
"""

from renderers.cameras import grid_shape, pixel_grid
from renderers.contour import Contour, MeshEdges, mesh_edges, silhouette_contour
from renderers.fragments import Fragments, composite
from renderers.kernels import compile_enabled, set_compile
from renderers.rasterize import Projection, project, rasterize, rasterize_projection
from renderers.shading import (
    interpolate,
    points_under_pixels,
    sample_texture,
    shade_lambert,
    vertex_normals,
)
from renderers.soft import soft_coverage

__all__ = [
    "Contour",
    "Fragments",
    "MeshEdges",
    "Projection",
    "compile_enabled",
    "composite",
    "grid_shape",
    "interpolate",
    "mesh_edges",
    "pixel_grid",
    "points_under_pixels",
    "project",
    "rasterize",
    "rasterize_projection",
    "sample_texture",
    "set_compile",
    "shade_lambert",
    "silhouette_contour",
    "soft_coverage",
    "vertex_normals",
]
