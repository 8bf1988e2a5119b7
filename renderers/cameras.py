"""Camera inputs of every renderer: checking, broadcasting and pinhole projection.

Convention (shared with the rest of the project): ``x_cam = R @ x_world + t``, OpenCV axes
(x right, y down, z forward), pinhole intrinsics ``K`` (images are undistorted upstream), pixel
coordinates as OpenCV (integer coordinates are pixel centres).

A renderer looks at a *rectangle* of each camera's image: ``origin`` (C, 2) integer (x0, y0) in
full-image pixels, a common ``size = (H_full, W_full)`` in full-resolution pixels and an integer
``stride``. Output pixel (i, j) samples image point (x0 + j * stride, y0 + i * stride); the output
grid is ``(ceil(H_full / stride), ceil(W_full / stride))``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from mocap.errors import InputError


class Cameras(NamedTuple):
    """Checked cameras, broadcast to the pose batch.

    K, R: (B, C, 3, 3); t: (B, C, 3); origin: (C, 2) long; size: (H_full, W_full);
    stride: int; grid: (H, W) of the output.
    """

    K: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor
    origin: torch.Tensor
    size: tuple[int, int]
    stride: int
    grid: tuple[int, int]


def grid_shape(size: tuple[int, int], stride: int) -> tuple[int, int]:
    """Output (H, W) for a rectangle of ``size`` full-res pixels sampled every ``stride``."""
    return (math.ceil(size[0] / stride), math.ceil(size[1] / stride))


def check_verts(verts: torch.Tensor, name: str = "verts") -> torch.Tensor:
    """(B, V, 3) floating, finite; a (V, 3) tensor is taken as B = 1."""
    if not isinstance(verts, torch.Tensor):
        raise InputError(f"{name} must be a torch.Tensor, got {type(verts).__name__}")
    if verts.dim() == 2:
        verts = verts.unsqueeze(0)
    if verts.dim() != 3 or verts.shape[-1] != 3:
        raise InputError(f"{name} must have shape (B, V, 3), got {tuple(verts.shape)}")
    if not verts.is_floating_point():
        raise InputError(f"{name} must be floating point, got {verts.dtype}")
    # a finite sum means every entry is finite (NaN and inf propagate); one cheap reduction
    if not bool(torch.isfinite(verts.sum())) and not bool(torch.isfinite(verts).all()):
        raise InputError(f"{name} contains NaN or inf")
    return verts


def check_faces(faces: torch.Tensor, num_verts: int, device: torch.device) -> torch.Tensor:
    """(F, 3) long with indices in [0, num_verts)."""
    if not isinstance(faces, torch.Tensor):
        faces = torch.as_tensor(faces)
    if faces.dim() != 2 or faces.shape[1] != 3:
        raise InputError(f"faces must have shape (F, 3), got {tuple(faces.shape)}")
    if faces.is_floating_point() or faces.dtype == torch.bool:
        raise InputError(f"faces must be an integer tensor, got {faces.dtype}")
    faces = faces.to(device=device, dtype=torch.long)
    if faces.numel() and (int(faces.min()) < 0 or int(faces.max()) >= num_verts):
        raise InputError(f"faces index vertices outside [0, {num_verts})")
    return faces


def _batch_cam(x: torch.Tensor, name: str, tail: tuple[int, ...], B: int) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        raise InputError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    n = len(tail)
    if x.dim() == n + 1 and tuple(x.shape[1:]) == tail:
        x = x.unsqueeze(0).expand(B, *x.shape)
    elif x.dim() == n + 2 and tuple(x.shape[2:]) == tail:
        if x.shape[0] not in (1, B):
            raise InputError(f"{name} has a pose batch of {x.shape[0]}, expected 1 or {B}")
        x = x.expand(B, *x.shape[1:])
    else:
        want = "x".join(str(s) for s in tail)
        raise InputError(f"{name} must have shape (C, {want}) or (B, C, {want}), got {tuple(x.shape)}")
    if not bool(torch.isfinite(x).all()):
        raise InputError(f"{name} contains NaN or inf")
    return x


def check_cameras(
    K: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    origin: torch.Tensor,
    size: tuple[int, int],
    stride: int,
    B: int,
    dtype: torch.dtype,
    device: torch.device,
) -> Cameras:
    """Check shapes and values of the camera inputs and broadcast them to (B, C, ...)."""
    K = _batch_cam(K, "K", (3, 3), B).to(device=device, dtype=dtype)
    R = _batch_cam(R, "R", (3, 3), B).to(device=device, dtype=dtype)
    t = _batch_cam(t, "t", (3,), B).to(device=device, dtype=dtype)
    C = K.shape[1]
    if R.shape[1] != C or t.shape[1] != C:
        raise InputError(
            f"K, R and t disagree on the number of cameras: {C}, {R.shape[1]}, {t.shape[1]}"
        )
    if bool((K[..., 0, 0] == 0).any()) or bool((K[..., 1, 1] == 0).any()):
        raise InputError("K has a zero focal length")
    last = torch.tensor([0.0, 0.0, 1.0], dtype=dtype, device=device)
    if not bool(torch.allclose(K[..., 2, :], last.expand_as(K[..., 2, :]))):
        raise InputError("K must be a pinhole matrix with last row (0, 0, 1)")
    if not isinstance(origin, torch.Tensor):
        origin = torch.as_tensor(origin)
    if origin.dim() == 1 and origin.shape[0] == 2:
        origin = origin.unsqueeze(0).expand(C, 2)
    if origin.dim() != 2 or tuple(origin.shape) != (C, 2):
        raise InputError(f"origin must have shape (C, 2) = ({C}, 2), got {tuple(origin.shape)}")
    if origin.is_floating_point():
        if not bool(torch.isfinite(origin).all()) or not bool((origin == origin.round()).all()):
            raise InputError("origin must hold integer pixel coordinates")
    origin = origin.to(device=device, dtype=torch.long)
    try:
        size = (int(size[0]), int(size[1]))
    except (TypeError, IndexError, ValueError):
        raise InputError(f"size must be (H_full, W_full), got {size!r}") from None
    if size[0] <= 0 or size[1] <= 0:
        raise InputError(f"size must be positive, got {size}")
    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        raise InputError(f"stride must be a positive int, got {stride!r}")
    return Cameras(K, R, t, origin, size, stride, grid_shape(size, stride))


def pixel_grid(origin: torch.Tensor, size: tuple[int, int], stride: int, dtype=torch.float32):
    """Image coordinates (C, H, W, 2) as (x, y) of every output pixel."""
    H, W = grid_shape(size, stride)
    dev = origin.device
    jj = torch.arange(W, device=dev, dtype=dtype) * stride
    ii = torch.arange(H, device=dev, dtype=dtype) * stride
    o = origin.to(dtype)
    x = o[:, 0].view(-1, 1, 1) + jj.view(1, 1, W)
    y = o[:, 1].view(-1, 1, 1) + ii.view(1, H, 1)
    return torch.stack(torch.broadcast_tensors(x, y), dim=-1)
