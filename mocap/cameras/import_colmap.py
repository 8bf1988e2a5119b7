"""Import a COLMAP sparse model (``cameras``, ``images``, ``points3D`` as .bin or .txt) as a rig.

Mapping, in the project's conventions:

* intrinsics: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV and FULL_OPENCV (only with
  k4 = k5 = k6 = 0) map to ``K`` and ``dist = [k1, k2, p1, p2, k3]`` (COLMAP's OPENCV model is
  OpenCV's). COLMAP puts pixel centres at +0.5 (the image's corner is 0) where OpenCV puts them at
  integers, so the principal point moves by -0.5 pixel.
* poses: ``image.cam_from_world`` is already world-to-camera with OpenCV axes.
* images -> cameras (``group``): "folder" -- images named ``NAME/<digits>.ext`` are the frames of the
  moving camera NAME, frame index = the number in the file name minus ``first_number``; "image" --
  every image is a still camera named by its file stem; "auto" (default) -- "folder" when every
  image name has a folder, else "image".
  Frames that COLMAP did not register get poses interpolated between their registered
  neighbours (slerp for R, linear for t; held constant before the first and after the last).
* scale: COLMAP's world has an arbitrary scale and orientation; ``scale`` multiplies translations
  (e.g. the metres per model unit) and nothing else is changed. ``fps`` is not in COLMAP files.
"""

from __future__ import annotations

import os
import re
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from .camera import Camera, CameraSet

__all__ = ["import_colmap", "find_colmap_model", "colmap_intrinsics"]

_MODEL_FILES = ("cameras.bin", "cameras.txt")


def find_colmap_model(path: str | os.PathLike) -> Path | None:
    """The folder holding ``cameras.bin``/``.txt`` at or under ``path`` (``sparse/0``, ``0``), or None."""
    path = Path(path)
    for folder in (path, path / "sparse" / "0", path / "0", path / "sparse"):
        if any((folder / f).is_file() for f in _MODEL_FILES):
            return folder
    return None


def colmap_intrinsics(model: str, params) -> tuple[np.ndarray, np.ndarray]:
    """K (3, 3) in OpenCV pixel convention and dist (5,) of a COLMAP camera model and its params."""
    p = [float(v) for v in params]
    zero = 0.0
    try:
        if model == "SIMPLE_PINHOLE":
            (f, cx, cy), dist = p, [zero] * 5
            fx = fy = f
        elif model == "PINHOLE":
            (fx, fy, cx, cy), dist = p, [zero] * 5
        elif model == "SIMPLE_RADIAL":
            f, cx, cy, k = p
            fx = fy = f
            dist = [k, 0, 0, 0, 0]
        elif model == "RADIAL":
            f, cx, cy, k1, k2 = p
            fx = fy = f
            dist = [k1, k2, 0, 0, 0]
        elif model == "OPENCV":
            fx, fy, cx, cy, k1, k2, p1, p2 = p
            dist = [k1, k2, p1, p2, 0]
        elif model == "FULL_OPENCV":
            fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6 = p
            if k4 or k5 or k6:
                raise CalibrationError(
                    "COLMAP camera model FULL_OPENCV with rational terms k4..k6 is not supported"
                )
            dist = [k1, k2, p1, p2, k3]
        else:
            raise CalibrationError(
                f"COLMAP camera model {model} is not supported (use SIMPLE_PINHOLE, PINHOLE, "
                "SIMPLE_RADIAL, RADIAL or OPENCV)"
            )
    except ValueError:
        raise CalibrationError(f"COLMAP camera model {model}: wrong number of parameters ({len(p)})") from None
    K = np.array([[fx, 0.0, cx - 0.5], [0.0, fy, cy - 0.5], [0.0, 0.0, 1.0]])
    return K, np.asarray(dist, dtype=np.float64)


def _pose(image) -> tuple[np.ndarray, np.ndarray]:
    # pycolmap >= 3.12 / 4.x: a method (it composes rig and frame poses); older: a property
    cfw = image.cam_from_world
    if callable(cfw):
        cfw = cfw()
    M = np.asarray(cfw.matrix(), dtype=np.float64)
    return M[:, :3], M[:, 3]


def _has_pose(image) -> bool:
    for attr in ("has_pose", "registered"):
        if hasattr(image, attr):
            v = getattr(image, attr)
            return bool(v() if callable(v) else v)
    return True


def _frame_number(stem: str) -> int | None:
    m = re.search(r"(\d+)$", stem)
    return int(m.group(1)) if m else None


def _interpolate_poses(known: dict[int, tuple[np.ndarray, np.ndarray]], n: int):
    from scipy.spatial.transform import Rotation, Slerp

    idx = np.array(sorted(known))
    Rk = np.stack([known[i][0] for i in idx])
    tk = np.stack([known[i][1] for i in idx])
    q = np.clip(np.arange(n), idx[0], idx[-1])
    if len(idx) == 1:
        return np.repeat(Rk, n, axis=0), np.repeat(tk, n, axis=0)
    R = Slerp(idx, Rotation.from_matrix(Rk))(q).as_matrix()
    t = np.stack([np.interp(q, idx, tk[:, j]) for j in range(3)], axis=-1)
    return R, t


def import_colmap(
    path: str | os.PathLike,
    fps: float = 30.0,
    group: str = "auto",
    first_number: int = 0,
    scale: float = 1.0,
) -> CameraSet:
    """Import a COLMAP model folder (or a project folder with ``sparse/0``) as a CameraSet.

    See the module docstring for the mapping of images to cameras and of camera models.
    """
    import pycolmap

    folder = find_colmap_model(path)
    if folder is None:
        raise CalibrationError(f"{path}: no COLMAP model (cameras.bin or cameras.txt) found")
    try:
        rec = pycolmap.Reconstruction()
        rec.read(str(folder))
    except Exception as e:  # pycolmap raises plain RuntimeError/ValueError with long messages
        first = str(e).strip().splitlines()[0] if str(e).strip() else e.__class__.__name__
        raise CalibrationError(f"{folder}: cannot read the COLMAP model ({first})") from None

    images = [img for img in rec.images.values() if _has_pose(img)]
    if not images:
        raise CalibrationError(f"{folder}: the COLMAP model has no registered images")
    if group == "auto":
        group = "folder" if all("/" in img.name.replace("\\", "/") for img in images) else "image"
    if group not in ("folder", "image"):
        raise CalibrationError(f"import_colmap: group must be 'auto', 'folder' or 'image', got {group!r}")

    groups: dict[str, list] = defaultdict(list)
    for img in images:
        p = Path(img.name.replace("\\", "/"))
        groups[str(p.parent) if group == "folder" else p.stem].append(img)

    cameras = []
    for name, imgs in sorted(groups.items()):
        ids = {img.camera_id for img in imgs}
        intr = {(rec.cameras[i].model.name, tuple(rec.cameras[i].params)) for i in ids}
        if len(intr) > 1:
            raise CalibrationError(
                f"{folder}: camera '{name}': its images use {len(intr)} different COLMAP intrinsics; "
                "reconstruct with one camera per folder (ImageReader.single_camera_per_folder)"
            )
        col = rec.cameras[next(iter(ids))]
        K, dist = colmap_intrinsics(col.model.name, col.params)
        common = dict(name=name, width=int(col.width), height=int(col.height), fps=fps, K=K, dist=dist)
        if group == "image":
            if len(imgs) > 1:
                raise CalibrationError(f"{folder}: {len(imgs)} images share the stem '{name}'; use group='folder'")
            R, t = _pose(imgs[0])
            cameras.append(Camera(R=R, t=t * scale, **common))
            continue
        numbers = [_frame_number(Path(img.name).stem) for img in imgs]
        if any(n is None for n in numbers):  # no frame numbers: the sorted order is the frame order
            order = sorted(range(len(imgs)), key=lambda i: imgs[i].name)
            numbers = [order.index(i) + first_number for i in range(len(imgs))]
        known = {}
        for num, img in zip(numbers, imgs):
            frame = num - first_number
            if frame < 0:
                raise CalibrationError(
                    f"{folder}: camera '{name}': image {img.name} comes before frame 0 (first_number={first_number})"
                )
            if frame in known:
                raise CalibrationError(f"{folder}: camera '{name}': two images for video frame {frame}")
            known[frame] = _pose(img)
        n = max(known) + 1
        if len(known) < n:
            warnings.warn(
                f"COLMAP camera '{name}': {n - len(known)} of {n} frames not registered; poses interpolated",
                stacklevel=2,
            )
        R, t = _interpolate_poses(known, n)
        cameras.append(Camera(R=R, t=t * scale, **common))
    return CameraSet(cameras)
