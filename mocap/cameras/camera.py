"""Camera data model: one calibrated video camera (still or moving) and a rig of them.

Intrinsics ``K`` (3, 3) and distortion ``dist`` (5,) = ``[k1, k2, p1, p2, k3]`` are fixed per camera;
the pose ``R, t`` (world to camera, ``x_cam = R x_world + t``) is either one (still camera) or one
per video frame, ``R (N, 3, 3)``, ``t (N, 3)`` (moving camera, frame i = the camera's own video frame
i). Values are stored as float64 tensors; :meth:`CameraSet.stack` hands out batched tensors in the
working dtype.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import NamedTuple, Union

import numpy as np
import torch
from torch import Tensor

from ..errors import CalibrationError, InputError
from . import pinhole
from .validate import as_array, check_intrinsics, check_positive_int, check_positive_number, check_rotations

__all__ = ["Camera", "CameraSet", "StackedCameras", "FrameIndex"]

# one video frame, or any (nested) batch of them
FrameIndex = Union[int, Sequence[int], Tensor, np.ndarray]


@dataclasses.dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera; validated on construction (CalibrationError naming the field).

    name: the camera's name (the video's file stem); width, height: image size in pixels; fps: video
    frame rate; K (3, 3); dist (5,) or None (no distortion); R (3, 3) and t (3,) for a still camera,
    or R (N, 3, 3) and t (N, 3) for a moving one (one pose per video frame).
    """

    name: str
    width: int
    height: int
    fps: float
    K: Tensor
    dist: Tensor | None
    R: Tensor
    t: Tensor

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise CalibrationError(f"camera {self.name!r}: the name must be a non-empty string")
        where = f"camera '{self.name}'"
        set_ = lambda field, value: object.__setattr__(self, field, value)  # noqa: E731 (frozen)
        set_("width", check_positive_int(self.width, where, "width"))
        set_("height", check_positive_int(self.height, where, "height"))
        set_("fps", check_positive_number(self.fps, where, "fps"))
        K = as_array(self.K, (3, 3), where, "K")
        check_intrinsics(K, where)
        dist = np.zeros(5) if self.dist is None else as_array(self.dist, (5,), where, "dist")
        if _ndim(self.R) == 3:  # one pose per video frame
            R = as_array(self.R, (-1, 3, 3), where, "R")
            t = as_array(self.t, (R.shape[0], 3), where, "t")
        else:
            R = as_array(self.R, (3, 3), where, "R")
            t = as_array(self.t, (3,), where, "t")
        R = check_rotations(R, where, "R")
        for field, value in (("K", K), ("dist", dist), ("R", R), ("t", t)):
            set_(field, torch.as_tensor(value, dtype=torch.float64))

    # ---- poses ------------------------------------------------------------------------------
    @property
    def is_moving(self) -> bool:
        """True when the camera has one pose per video frame."""
        return self.R.ndim == 3

    @property
    def num_frames(self) -> int | None:
        """Number of calibrated video frames of a moving camera; None for a still camera."""
        return self.R.shape[0] if self.is_moving else None

    @property
    def has_distortion(self) -> bool:
        return bool(torch.any(self.dist != 0))

    def pose_at(self, frames: FrameIndex = 0) -> tuple[Tensor, Tensor]:
        """World-to-camera pose at video frames.

        frames: int or (F...) integer indices of this camera's own video frames
        -> R (F..., 3, 3), t (F..., 3) float64 (a still camera repeats its one pose).
        Raises InputError for a frame outside a moving camera's calibration.
        """
        idx = _as_index(frames, self.name)
        if not self.is_moving:
            return self.R.expand(*idx.shape, 3, 3).clone(), self.t.expand(*idx.shape, 3).clone()
        n = self.R.shape[0]
        bad = (idx < 0) | (idx >= n)
        if bool(bad.any()):
            raise InputError(
                f"camera '{self.name}': video frame {int(idx[bad].flatten()[0])} is outside its "
                f"calibration (frames 0..{n - 1})"
            )
        return self.R[idx], self.t[idx]

    def center_at(self, frames: FrameIndex = 0) -> Tensor:
        """World position of the optical centre at video frames: (F..., 3)."""
        return pinhole.camera_centers(*self.pose_at(frames))

    def project(self, points: Tensor, frame: int = 0) -> tuple[Tensor, Tensor]:
        """Project world points (..., N, 3) at one video frame -> uv (..., N, 2), depth (..., N).

        Uses this camera's distortion; computes in the dtype of ``points``.
        """
        R, t = self.pose_at(frame)
        d = self.dist.to(points) if self.has_distortion else None
        return pinhole.project(points, self.K.to(points), R.to(points), t.to(points), d)

    # ---- derived cameras --------------------------------------------------------------------
    def replace(self, **changes) -> Camera:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def resized(self, width: int, height: int) -> Camera:
        """The camera whose images are this camera's images resized to ``width x height``.

        Uses the pixel-centre mapping of ``cv2.resize``: ``u' = s (u + 0.5) - 0.5`` per axis, so the
        principal point moves by the half-pixel too; distortion (in normalized coordinates) is kept.
        """
        sx, sy = width / self.width, height / self.height
        K = self.K.clone()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[0, 2] = sx * (K[0, 2] + 0.5) - 0.5
        K[1, 1] *= sy
        K[1, 2] = sy * (K[1, 2] + 0.5) - 0.5
        return self.replace(width=int(width), height=int(height), K=K)

    def scaled(self, factor: float) -> Camera:
        """The camera for images downscaled (or upscaled) by ``factor``, e.g. 0.5 for half size.

        The new size is ``round(width * factor) x round(height * factor)`` (at least 1 pixel); the
        intrinsics follow the exact per-axis ratio of the rounded size (see :meth:`resized`).
        """
        if not factor > 0:
            raise InputError(f"camera '{self.name}': scale factor must be positive, got {factor!r}")
        return self.resized(max(1, round(self.width * factor)), max(1, round(self.height * factor)))

    def undistorted(self, alpha: float | None = None) -> Camera:
        """The pinhole camera (``dist = 0``) of this camera's undistorted images.

        alpha None (default): keep ``K``. The undistorted image then has the same size, focal
        length and principal point; with barrel distortion its corners hold a few blank pixels and
        a thin border of the original view is cut. alpha in [0, 1]: the new ``K`` from
        ``cv2.getOptimalNewCameraMatrix`` (0: only valid pixels, zoomed in; 1: all source pixels).
        A camera without distortion is returned as is.
        """
        if not self.has_distortion:
            return self
        if alpha is None:
            K = self.K
        else:
            import cv2

            size = (self.width, self.height)
            K, _ = cv2.getOptimalNewCameraMatrix(self.K.numpy(), self.dist.numpy(), size, float(alpha), size)
        return self.replace(K=K, dist=torch.zeros(5, dtype=torch.float64))

    def __repr__(self) -> str:
        kind = f"moving, {self.num_frames} frames" if self.is_moving else "still"
        f = self.K[0, 0].item()
        return f"Camera({self.name!r}, {self.width}x{self.height}, {self.fps:g} fps, f={f:.1f}, {kind})"


class StackedCameras(NamedTuple):
    """Batched camera tensors: K (C, 3, 3); R (F..., C, 3, 3); t (F..., C, 3).

    With one frame per camera F is empty; with T frames per camera R is (T, C, 3, 3), which
    broadcasts against points (T, 1, V, 3) in :func:`~mocap.cameras.pinhole.project`.
    """

    K: Tensor
    R: Tensor
    t: Tensor


class CameraSet:
    """An ordered rig of cameras with unique names, world in metres with ``up`` (default z up)."""

    units = "m"

    def __init__(self, cameras: Iterable[Camera] | Mapping[str, Camera], up: Sequence[float] = (0.0, 0.0, 1.0)):
        cams = list(cameras.values()) if isinstance(cameras, Mapping) else list(cameras)
        self._cameras: dict[str, Camera] = {}
        for cam in cams:
            if not isinstance(cam, Camera):
                raise CalibrationError(f"a camera set holds Camera objects, got {type(cam).__name__}")
            if cam.name in self._cameras:
                raise CalibrationError(f"camera '{cam.name}' appears twice")
            self._cameras[cam.name] = cam
        if not self._cameras:
            raise CalibrationError("a calibration needs at least one camera")
        up_arr = as_array(up, (3,), "calibration", "up")
        norm = float(np.linalg.norm(up_arr))
        if norm == 0:
            raise CalibrationError("calibration: field 'up' must be a non-zero vector")
        self.up: tuple[float, float, float] = tuple(float(v) / norm for v in up_arr)

    # ---- container --------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return list(self._cameras)

    def __len__(self) -> int:
        return len(self._cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self._cameras.values())

    def __contains__(self, name: object) -> bool:
        return name in self._cameras

    def __getitem__(self, key: str | int) -> Camera:
        if isinstance(key, int):
            return list(self._cameras.values())[key]
        try:
            return self._cameras[key]
        except KeyError:
            raise InputError(f"no camera named '{key}' (cameras: {', '.join(self._cameras)})") from None

    def subset(self, names: Sequence[str]) -> CameraSet:
        """The rig of the named cameras, in the given order (InputError for an unknown name)."""
        return CameraSet([self[n] for n in names], up=self.up)

    def map(self, fn) -> CameraSet:
        """The rig of ``fn(camera)`` for every camera."""
        return CameraSet([fn(c) for c in self], up=self.up)

    def scaled(self, factor: float) -> CameraSet:
        """Every camera for images scaled by ``factor`` (see :meth:`Camera.scaled`)."""
        return self.map(lambda c: c.scaled(factor))

    def undistorted(self, alpha: float | None = None) -> CameraSet:
        """Every camera's pinhole camera after undistortion (see :meth:`Camera.undistorted`)."""
        return self.map(lambda c: c.undistorted(alpha))

    # ---- batched tensors --------------------------------------------------------------------
    def stack(
        self,
        frames: FrameIndex | Mapping[str, FrameIndex] = 0,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
    ) -> StackedCameras:
        """K, R, t of all cameras for batched projection.

        frames: the video frame(s) of each camera, as one index for all cameras, a sequence or
        tensor with one entry per camera (each an int or a length-T sequence), or a mapping
        name -> frame(s) (video_frame = t + offset[name] after synchronization).
        -> K (C, 3, 3); R (F..., C, 3, 3); t (F..., C, 3) with F the per-camera frame shape.
        """
        per_cam = self._frames_per_camera(frames)
        Rs, ts = zip(*(cam.pose_at(f) for cam, f in zip(self, per_cam)))
        shapes = {tuple(r.shape) for r in Rs}
        if len(shapes) != 1:
            raise InputError("stack: every camera needs the same number of frames")
        K = torch.stack([c.K for c in self]).to(dtype=dtype, device=device)
        R = torch.stack(Rs, dim=-3).to(dtype=dtype, device=device)
        t = torch.stack(ts, dim=-2).to(dtype=dtype, device=device)
        return StackedCameras(K, R, t)

    def distortion(self, dtype: torch.dtype = torch.float32, device=None) -> Tensor:
        """Distortion coefficients of all cameras: (C, 5)."""
        return torch.stack([c.dist for c in self]).to(dtype=dtype, device=device)

    def image_sizes(self) -> Tensor:
        """(C, 2) long tensor of (width, height)."""
        return torch.tensor([[c.width, c.height] for c in self], dtype=torch.long)

    def _frames_per_camera(self, frames) -> list:
        if isinstance(frames, Mapping):
            missing = [n for n in self.names if n not in frames]
            if missing:
                raise InputError(f"stack: no frame given for camera '{missing[0]}'")
            return [frames[n] for n in self.names]
        if isinstance(frames, (int, np.integer)) or (isinstance(frames, Tensor) and frames.ndim == 0):
            return [frames] * len(self)
        if len(frames) != len(self):
            raise InputError(f"stack: got frames for {len(frames)} cameras, the rig has {len(self)}")
        return list(frames)

    def __repr__(self) -> str:
        return f"CameraSet({', '.join(repr(c) for c in self)})"


def _ndim(value) -> int:
    try:
        return np.asarray(value.detach().cpu() if isinstance(value, Tensor) else value, dtype=np.float64).ndim
    except (TypeError, ValueError):
        return -1  # ragged or not numeric: as_array reports it


def _as_index(frames: FrameIndex, name: str) -> Tensor:
    idx = torch.as_tensor(np.asarray(frames) if isinstance(frames, (list, tuple)) else frames)
    if idx.is_floating_point():
        if bool((idx != idx.round()).any()):
            raise InputError(f"camera '{name}': video frame indices must be integers")
    elif idx.dtype == torch.bool or idx.is_complex():
        raise InputError(f"camera '{name}': video frame indices must be integers")
    return idx.to(torch.long).cpu()
