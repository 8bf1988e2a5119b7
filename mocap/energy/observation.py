"""Everything the energies need about one frame that does not depend on the pose.

Built once per frame (cameras x window pixels) and reused for every particle of every annealing
iteration: observed colours and their eq. (3) features, psi_b, the pixels inside the tracker's
bounding rectangles, the cameras, and the foreground models.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import torch

from mocap.appearance.foreground import ForegroundModels
from mocap.appearance.gaussians import colour_features
from mocap.appearance.images import as_image
from mocap.energy.window import grid_shape, rect_mask, sample_window
from mocap.errors import InputError

__all__ = ["FrameObservation", "build_observation"]


@dataclasses.dataclass
class FrameObservation:
    """Pose-independent inputs of the energies for C cameras on an (H, W) window grid.

    colours (C, H, W, 3) observed RGB in [0, 1]; features (C, H, W, 10) = colour_features(colours);
    valid (C, H, W) bool: inside the image and the bounding rectangle (the M1 pixels of eq. 6);
    psi_b (C, H, W) background distances (tau where there is no background model);
    fg_weights (C, F, K, 10) foreground models (eq. 3 weights); K, R (C, 3, 3), t (C, 3) cameras;
    origin (C, 2) long window origins (x0, y0); size (H_full, W_full) full-res window size;
    stride: window sampling step; tau: the distance cap.
    """

    colours: torch.Tensor
    features: torch.Tensor
    valid: torch.Tensor
    psi_b: torch.Tensor
    fg_weights: torch.Tensor
    K: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor
    origin: torch.Tensor
    size: tuple[int, int]
    stride: int
    tau: float = 1.0

    @property
    def n_cameras(self) -> int:
        return int(self.colours.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the window grid."""
        return int(self.colours.shape[1]), int(self.colours.shape[2])

    @property
    def n_faces(self) -> int:
        return int(self.fg_weights.shape[1])

    def check_fragments(self, face_idx: torch.Tensor) -> None:
        """Raise InputError unless face_idx is (B, C, H, W) on this observation's grid."""
        c, (h, w) = self.n_cameras, self.shape
        if face_idx.ndim != 4 or tuple(face_idx.shape[1:]) != (c, h, w):
            raise InputError(f"face_idx must have shape (B, {c}, {h}, {w}), got {tuple(face_idx.shape)}")

    def to(self, device: torch.device | str) -> "FrameObservation":
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.to(device) if isinstance(v, torch.Tensor) else v
        return FrameObservation(**out)


def build_observation(
    images: Sequence | torch.Tensor,
    origin,
    size: tuple[int, int],
    stride: int,
    K: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    foreground: ForegroundModels | torch.Tensor,
    psi_b: Sequence | torch.Tensor | None = None,
    rects=None,
    tau: float = 1.0,
) -> FrameObservation:
    """Sample the frame's images and background distances on the cameras' windows.

    images: C full images (Hi, Wi, 3) in [0, 1] (a list, or a (C, Hi, Wi, 3) tensor);
    origin (C, 2) window origins; size (H_full, W_full) and stride as for the rasterizer;
    K, R (C, 3, 3), t (C, 3); foreground: ForegroundModels (or its (C, F, K, 10) weights);
    psi_b: C full maps (Hi, Wi) of background distances, None for no background model (tau);
    rects (C, 4) (x0, y0, x1, y1) the bounding rectangles, None for the whole window.
    """
    c = len(images)
    origin = torch.as_tensor(origin).long().reshape(-1, 2)
    if origin.shape[0] != c:
        raise InputError(f"origin must have shape ({c}, 2) for {c} images, got {tuple(origin.shape)}")
    for name, x, shp in (("K", K, (c, 3, 3)), ("R", R, (c, 3, 3)), ("t", t, (c, 3))):
        if not isinstance(x, torch.Tensor) or tuple(x.shape) != shp:
            raise InputError(f"{name} must be a tensor of shape {shp}")
    shape = grid_shape(size, stride)
    weights = foreground.weights if isinstance(foreground, ForegroundModels) else foreground
    if weights.ndim != 4 or weights.shape[0] != c or weights.shape[-1] != 10:
        raise InputError(f"foreground weights must have shape ({c}, F, K, 10), got {tuple(weights.shape)}")
    if psi_b is not None and len(psi_b) != c:
        raise InputError(f"psi_b must hold {c} maps, got {len(psi_b)}")
    cols, inside, bgs = [], [], []
    for k in range(c):
        img = as_image(images[k], f"image {k}")
        col, ins = sample_window(img.unsqueeze(0), origin[k : k + 1], shape, stride)
        cols.append(col[0])
        inside.append(ins[0])
        if psi_b is None:
            bgs.append(torch.full(shape, float(tau)))
        else:
            pb = torch.as_tensor(psi_b[k]).float()
            if tuple(pb.shape) != tuple(img.shape[:2]):
                raise InputError(f"psi_b map {k} must have shape {tuple(img.shape[:2])}, got {tuple(pb.shape)}")
            bgs.append(sample_window(pb.unsqueeze(0), origin[k : k + 1], shape, stride, fill=tau)[0][0])
    colours = torch.stack(cols)
    valid = torch.stack(inside)
    if rects is not None:
        valid = valid & rect_mask(rects, origin, shape, stride)
    return FrameObservation(
        colours=colours, features=colour_features(colours), valid=valid, psi_b=torch.stack(bgs).clamp(0, tau),
        fg_weights=weights.float(), K=K.float(), R=R.float(), t=t.float(), origin=origin,
        size=(int(size[0]), int(size[1])), stride=int(stride), tau=float(tau),
    )
