"""What to do with fragments: interpolate attributes, look up textures, shade, find 3D points.

All functions work on the covered pixels only (gathered, then written back), so their cost and
memory follow the covered area, not (B, C, H, W, 3, D). They are differentiable with respect to
the attributes / vertices (the visibility itself is not).
"""

from __future__ import annotations

import torch
import torch.nn.functional as Fn

from mocap.errors import InputError
from renderers.fragments import Fragments


def _check_fragments(fr) -> None:
    if not isinstance(fr, Fragments):
        raise InputError(f"expected Fragments, got {type(fr).__name__}")


def _covered(fr: Fragments):
    """Flat indices (N,) of covered pixels, their batch index (N,), face (N,), bary (N, 3)."""
    flat = fr.face_idx.reshape(-1)
    pix = (flat >= 0).nonzero().squeeze(1)
    per_b = fr.face_idx[0].numel()
    return pix, pix // per_b, flat[pix], fr.bary.reshape(-1, 3)[pix]


def _scatter_out(fr: Fragments, pix, values, fill: float) -> torch.Tensor:
    B, C, H, W = fr.face_idx.shape
    D = values.shape[-1]
    out = values.new_full((B * C * H * W, D), fill)
    out = out.index_put((pix,), values)  # out of place: keeps autograd to ``values``
    return out.view(B, C, H, W, D)


def _batch(a: torch.Tensor, base_dim: int, B: int) -> torch.Tensor:
    """Unbatched (base_dim dims) -> (1, ...); batched must have a batch of 1 or B."""
    if a.dim() == base_dim:
        return a.unsqueeze(0)
    if a.dim() != base_dim + 1 or a.shape[0] not in (1, B):
        raise InputError(f"attributes of shape {tuple(a.shape)} do not match a batch of {B}")
    return a


def _kind(attributes: torch.Tensor, fr: Fragments, kind: str | None) -> str:
    V, F = fr.num_verts, fr.faces.shape[0]
    if kind is not None:
        if kind not in ("vertex", "face", "corner"):
            raise InputError(f"kind must be 'vertex', 'face' or 'corner', got {kind!r}")
        return kind
    a = attributes
    if a.dim() >= 3 and a.shape[-3] == F and a.shape[-2] == 3 and not (a.dim() == 3 and a.shape[1] == V):
        return "corner"
    n = a.shape[-2]
    if n == V and n != F:
        return "vertex"
    if n == F and n != V:
        return "face"
    if n == V == F:
        raise InputError("attributes fit both vertices and faces (V == F): pass kind=")
    raise InputError(
        f"attributes of shape {tuple(a.shape)} fit neither {V} vertices, {F} faces nor (F, 3) corners"
    )


def interpolate(
    fragments: Fragments, attributes: torch.Tensor, kind: str | None = None, background: float = 0.0
) -> torch.Tensor:
    """Attributes at every pixel through the barycentrics: (B, C, H, W, D).

    attributes: per vertex (V, D) / (B, V, D), per face (F, D) / (B, F, D) or per face corner
    (F, 3, D) / (B, F, 3, D); ``kind`` ('vertex', 'face', 'corner') is inferred when the shape
    is unambiguous. Uncovered pixels get ``background``.
    """
    _check_fragments(fragments)
    if not isinstance(attributes, torch.Tensor) or not attributes.is_floating_point():
        raise InputError("attributes must be a floating-point tensor")
    if attributes.dim() < 2:
        raise InputError(f"attributes must be at least (N, D), got {tuple(attributes.shape)}")
    kind = _kind(attributes, fragments, kind)
    B = fragments.face_idx.shape[0]
    faces = fragments.faces.to(attributes.device)
    pix, b, f, w = _covered(fragments)
    w = w.to(attributes.dtype)
    if kind == "vertex":
        if attributes.shape[-2] != fragments.num_verts:
            raise InputError(f"per-vertex attributes need {fragments.num_verts} rows")
        a = _batch(attributes, 2, B)
    elif kind == "face":
        if attributes.shape[-2] != faces.shape[0]:
            raise InputError(f"per-face attributes need {faces.shape[0]} rows")
        a = _batch(attributes, 2, B)
    else:
        if attributes.dim() < 3 or attributes.shape[-3] != faces.shape[0] or attributes.shape[-2] != 3:
            raise InputError(f"per-corner attributes need shape (F, 3, D) with F = {faces.shape[0]}")
        a = _batch(attributes, 3, B)
    bb = b if a.shape[0] > 1 else torch.zeros_like(b)
    if kind == "vertex":
        vals = (a[bb.unsqueeze(1), faces[f]] * w.unsqueeze(-1)).sum(1)
    elif kind == "face":
        vals = a[bb, f]
    else:
        vals = (a[bb, f] * w.unsqueeze(-1)).sum(1)
    return _scatter_out(fragments, pix, vals, background)


def sample_texture(
    fragments: Fragments,
    uv: torch.Tensor,
    texture: torch.Tensor,
    mode: str = "bilinear",
    background: float = 0.0,
) -> torch.Tensor:
    """Texture colour at every pixel: (B, C, H, W, D).

    uv: per vertex (V, 2) or per corner (F, 3, 2) (or with a batch), u to the right, v up
    (OpenGL / trimesh convention), [0, 1] spanning the texture. texture: (Ht, Wt, D) image.
    """
    if not isinstance(texture, torch.Tensor) or texture.dim() != 3 or not texture.is_floating_point():
        raise InputError("texture must be a floating-point (Ht, Wt, D) tensor")
    if not isinstance(uv, torch.Tensor) or uv.shape[-1] != 2:
        raise InputError(f"uv must end in 2, got {tuple(getattr(uv, 'shape', ()))}")
    kind = "corner" if uv.dim() >= 3 and uv.shape[-2] == 3 and uv.shape[-3] == fragments.faces.shape[0] else "vertex"
    if uv.dim() == 3 and uv.shape[1] == fragments.num_verts:
        kind = "vertex"
    st = interpolate(fragments, uv.to(texture.dtype), kind=kind)  # (B, C, H, W, 2)
    B, C, H, W, _ = st.shape
    # grid_sample: x = -1 left edge, +1 right edge; y = -1 top. v up -> flip.
    grid = torch.stack([st[..., 0] * 2 - 1, 1 - st[..., 1] * 2], dim=-1).view(1, B * C * H, W, 2)
    tex = texture.permute(2, 0, 1).unsqueeze(0)
    col = Fn.grid_sample(tex, grid, mode=mode, padding_mode="border", align_corners=False)
    col = col[0].permute(1, 2, 0).reshape(B, C, H, W, -1)
    return torch.where(fragments.mask.unsqueeze(-1), col, torch.full_like(col, background))


def vertex_normals(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Area-weighted unit vertex normals (B, V, 3) of (B, V, 3) or (V, 3) vertices."""
    if verts.dim() == 2:
        verts = verts.unsqueeze(0)
    faces = faces.to(verts.device).long()
    v0, v1, v2 = (verts[:, faces[:, k]] for k in range(3))
    fn = torch.linalg.cross(v1 - v0, v2 - v0)  # length = 2 * area: area weighting for free
    n = torch.zeros_like(verts)
    for k in range(3):
        n = n.index_add(1, faces[:, k], fn)
    return Fn.normalize(n, dim=-1, eps=1e-12)


def shade_lambert(
    fragments: Fragments,
    verts: torch.Tensor,
    albedo: torch.Tensor | None = None,
    light_dir=(0.0, -0.6, 0.8),
    ambient: float = 0.35,
    diffuse: float = 0.65,
    normals: torch.Tensor | None = None,
) -> torch.Tensor:
    """Lambert shading with one directional light plus ambient: (B, C, H, W, 3) in [0, 1].

    verts: (B, V, 3) / (V, 3) world vertices (for the normals, unless ``normals`` (B, V, 3)
    are given). albedo: per-vertex / per-face / per-corner colours (see :func:`interpolate`),
    default grey 0.8. light_dir: world direction *towards* the light, (3,) or (B, C, 3) (e.g.
    each camera's backward axis for a headlight). Uncovered pixels are 0.
    """
    _check_fragments(fragments)
    faces = fragments.faces
    if normals is None:
        normals = vertex_normals(verts, faces)
    n = Fn.normalize(interpolate(fragments, normals, kind="vertex"), dim=-1, eps=1e-12)
    L = torch.as_tensor(light_dir, dtype=n.dtype, device=n.device)
    if L.shape[-1] != 3 or L.dim() not in (1, 3):
        raise InputError(f"light_dir must be (3,) or (B, C, 3), got {tuple(L.shape)}")
    L = Fn.normalize(L, dim=-1)
    L = L.view(1, 1, 1, 1, 3) if L.dim() == 1 else L[:, :, None, None, :]
    shade = ambient + diffuse * (n * L).sum(-1, keepdim=True).clamp_min(0.0)
    if albedo is None:
        col = torch.full_like(n, 0.8)
    else:
        col = interpolate(fragments, albedo.to(n.dtype))
        if col.shape[-1] == 1:
            col = col.expand(*col.shape[:-1], 3)
    out = (col * shade).clamp(0.0, 1.0)
    return out * fragments.mask.unsqueeze(-1)


def points_under_pixels(
    fragments: Fragments, verts: torch.Tensor, faces: torch.Tensor | None = None
) -> torch.Tensor:
    """World point (B, C, H, W, 3) of the surface seen at each pixel (0 where none; use
    ``fragments.mask``). Differentiable with respect to ``verts`` (B, V, 3) / (V, 3)."""
    _check_fragments(fragments)
    if faces is not None:
        faces = torch.as_tensor(faces)
        if faces.shape != fragments.faces.shape or not torch.equal(faces.cpu(), fragments.faces.cpu()):
            raise InputError("faces differ from the faces the fragments were rendered with")
    if not isinstance(verts, torch.Tensor) or verts.shape[-1] != 3 or verts.dim() not in (2, 3):
        raise InputError(f"verts must be (B, V, 3) or (V, 3), got {tuple(getattr(verts, 'shape', ()))}")
    if verts.shape[-2] != fragments.num_verts:
        raise InputError(f"verts have {verts.shape[-2]} vertices, fragments {fragments.num_verts}")
    return interpolate(fragments, verts, kind="vertex")
