"""Image undistortion with cached OpenCV remap tables.

Videos are undistorted once when read (the contract); a video has thousands of frames with one
camera, so the remap tables are computed once per (camera, target camera) and reused.
"""

from __future__ import annotations

from collections import OrderedDict

import cv2
import numpy as np

from ..errors import InputError
from .camera import Camera

__all__ = ["undistortion_maps", "undistort_image"]

_CACHE: OrderedDict[bytes, tuple[np.ndarray, np.ndarray]] = OrderedDict()
_CACHE_SIZE = 16  # a rig has a handful of cameras; bounded so long sessions do not grow


def _key(camera: Camera, target: Camera) -> bytes:
    return b"|".join(
        [
            np.array([camera.width, camera.height, target.width, target.height], np.int64).tobytes(),
            camera.K.numpy().tobytes(),
            camera.dist.numpy().tobytes(),
            target.K.numpy().tobytes(),
        ]
    )


def undistortion_maps(camera: Camera, target: Camera | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The ``cv2.remap`` tables taking ``camera``'s images to ``target``'s (a pinhole camera).

    target: default ``camera.undistorted()`` (same K, dist = 0). Only ``K`` and the size of
    ``target`` are used. Returns fixed-point maps (CV_16SC2), cached.
    """
    target = camera.undistorted() if target is None else target
    key = _key(camera, target)
    maps = _CACHE.get(key)
    if maps is None:
        maps = cv2.initUndistortRectifyMap(
            camera.K.numpy(),
            camera.dist.numpy(),
            None,
            target.K.numpy(),
            (target.width, target.height),
            cv2.CV_16SC2,
        )
        _CACHE[key] = maps
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    else:
        _CACHE.move_to_end(key)
    return maps


def undistort_image(
    image: np.ndarray,
    camera: Camera,
    target: Camera | None = None,
    interpolation: int = cv2.INTER_LINEAR,
) -> np.ndarray:
    """Undistort one image (H, W) or (H, W, ch) of ``camera`` into ``target`` (default: same K).

    Returns the image unchanged (the same array) when there is nothing to do. For masks, pass
    ``interpolation=cv2.INTER_NEAREST``. Raises InputError when the image size is not the camera's.
    """
    if image.ndim < 2 or image.shape[:2] != (camera.height, camera.width):
        raise InputError(
            f"camera '{camera.name}': image of size {image.shape[1] if image.ndim > 1 else '?'}x{image.shape[0]} "
            f"does not match the calibration ({camera.width}x{camera.height})"
        )
    target = camera.undistorted() if target is None else target
    if (
        not camera.has_distortion
        and (target.width, target.height) == (camera.width, camera.height)
        and bool((target.K == camera.K).all())
    ):
        return image
    map1, map2 = undistortion_maps(camera, target)
    return cv2.remap(image, map1, map2, interpolation, borderMode=cv2.BORDER_CONSTANT)
