"""Import a Qualisys calibration (``.qca.txt``, XML) as a rig of still cameras.

What the format holds, per ``<camera serial=NAME>`` (as read from QTM exports such as Pose2Sim's):

* ``<intrinsic>``: ``focalLengthU/V`` and ``centerPointU/V`` in 1/64 pixel of the full sensor
  (``sensorMaxU`` is also in 1/64 pixel); ``focallength`` is in millimetres and unused here.
  ``radialDistortion1..3`` and ``tangentalDistortion1..2`` are, in normalized coordinates, OpenCV's
  ``k1, k2, k3`` and ``p1, p2``.
* ``<fov_video left top right bottom>``: the video window on the sensor (inclusive pixel bounds); the
  principal point is relative to the sensor, so the window's left/top is subtracted and the image
  size is ``right - left + 1`` by ``bottom - top + 1``. A ``video_resolution`` attribute such as
  "540p" (video recorded below sensor resolution) scales the intrinsics by ``res / 1080``.
* ``<transform x y z r11..r33>``: the camera's pose in the world, position in millimetres, with the
  rotation (camera-to-world) given by columns: ``(r11, r12, r13)`` is its first column. Qualisys
  camera axes are OpenCV's rotated by pi about x (y up, looking along -z), so
  ``R = diag(1, -1, -1) Q^T`` and ``t = -R c`` with ``c`` the position in metres.

The world is Qualisys's: z up, here in metres.

Video size mismatch. A QTM file may state the sensor window (e.g. 1088 wide, a multiple of 16) while
the encoded video is a little smaller (1080): the video keeps the sensor's top-left pixels, so the
principal point is kept and only the recorded width/height change (a warning says so). Pass the real
sizes with ``video_sizes={name: (width, height)}``; by default they are read from videos named
``NAME.<ext>`` next to the calibration file when there are such (``find_videos``), which also gives
the fps. A video that is the window scaled by a common factor gets the intrinsics scaled; any other
mismatch is a CalibrationError.
"""

from __future__ import annotations

import os
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import CalibrationError
from .camera import Camera, CameraSet

__all__ = ["import_qualisys", "probe_video"]

_VIDEO_EXTS = (".mp4", ".avi", ".mov", ".mkv", ".MP4", ".AVI", ".MOV", ".MKV")
# the encoder may pad or crop the sensor window by up to one macroblock (16 px)
_MAX_SIZE_SLACK = 16
_FLIP_YZ = np.diag([1.0, -1.0, -1.0])  # Qualisys camera axes -> OpenCV camera axes (pi about x)


def probe_video(path: str | os.PathLike) -> tuple[int, int, float]:
    """(width, height, fps) of a video file, as OpenCV decodes it."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise CalibrationError(f"{path}: cannot open the video")
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
    finally:
        cap.release()
    return w, h, fps


def _attr(elem: ET.Element, key: str, where: str) -> float:
    value = elem.get(key)
    if value is None:
        raise CalibrationError(f"{where}: missing attribute '{elem.tag}.{key}'")
    try:
        v = float(value)
    except ValueError:
        raise CalibrationError(f"{where}: attribute '{elem.tag}.{key}' is not a number ({value!r})") from None
    if not np.isfinite(v):
        raise CalibrationError(f"{where}: attribute '{elem.tag}.{key}' is not finite")
    return v


def _child(elem: ET.Element, tag: str, where: str) -> ET.Element:
    child = elem.find(tag)
    if child is None:
        raise CalibrationError(f"{where}: missing element <{tag}>")
    return child


def _camera_from_xml(cam: ET.Element, source: str, fps: float) -> Camera:
    name = cam.get("serial") or cam.get("id")
    if not name:
        raise CalibrationError(f"{source}: a <camera> without a 'serial' attribute")
    where = f"{source}: camera '{name}'"
    fov = _child(cam, "fov_video", where)
    intr = _child(cam, "intrinsic", where)
    tr = _child(cam, "transform", where)
    left, top = _attr(fov, "left", where), _attr(fov, "top", where)
    width = _attr(fov, "right", where) - left + 1
    height = _attr(fov, "bottom", where) - top + 1
    s = 1.0
    res = cam.get("video_resolution")
    if res not in (None, "", "N/A"):
        try:
            s = float(res.rstrip("pP")) / 1080.0
        except ValueError:
            raise CalibrationError(f"{where}: attribute 'video_resolution' is not like '1080p' ({res!r})") from None
    fx = _attr(intr, "focalLengthU", where) / 64.0
    fy = _attr(intr, "focalLengthV", where) / 64.0
    cx = _attr(intr, "centerPointU", where) / 64.0 - left
    cy = _attr(intr, "centerPointV", where) / 64.0 - top
    skew = float(intr.get("skew", 0.0)) / 64.0
    K = np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    K[:2] *= s
    dist = np.array(
        [
            _attr(intr, "radialDistortion1", where),
            _attr(intr, "radialDistortion2", where),
            _attr(intr, "tangentalDistortion1", where),
            _attr(intr, "tangentalDistortion2", where),
            float(intr.get("radialDistortion3", 0.0)),
        ]
    )
    # transform: camera-to-world rotation by columns, position in mm
    r = {f"r{i}{j}": _attr(tr, f"r{i}{j}", where) for i in (1, 2, 3) for j in (1, 2, 3)}
    Q = np.array([[r[f"r{j}{i}"] for j in (1, 2, 3)] for i in (1, 2, 3)])  # Q[:, 0] = (r11, r12, r13)
    centre = np.array([_attr(tr, k, where) for k in "xyz"]) / 1000.0
    R = _FLIP_YZ @ Q.T
    t = -R @ centre
    try:
        return Camera(
            name=name, width=round(width * s), height=round(height * s), fps=fps, K=K, dist=dist, R=R, t=t
        )
    except CalibrationError as e:
        raise CalibrationError(f"{source}: {e}") from None


def _fit_video_size(cam: Camera, size: tuple[int, int], source: str) -> Camera:
    w, h = int(size[0]), int(size[1])
    if (w, h) == (cam.width, cam.height):
        return cam
    if abs(w - cam.width) <= _MAX_SIZE_SLACK and abs(h - cam.height) <= _MAX_SIZE_SLACK:
        warnings.warn(
            f"{source}: camera '{cam.name}': video is {w}x{h}, calibration window {cam.width}x{cam.height}; "
            "keeping the principal point (video = top-left of the window)",
            stacklevel=3,
        )
        return cam.replace(width=w, height=h)
    sx, sy = w / cam.width, h / cam.height
    if abs(sx - sy) < 0.01:
        return cam.resized(w, h)
    raise CalibrationError(
        f"{source}: camera '{cam.name}': video size {w}x{h} does not fit the calibration window "
        f"{cam.width}x{cam.height}"
    )


def import_qualisys(
    path: str | os.PathLike,
    video_sizes: Mapping[str, tuple[int, int]] | None = None,
    fps: float | Mapping[str, float] | None = None,
    find_videos: bool = True,
    include_inactive: bool = False,
) -> CameraSet:
    """Import a Qualisys ``.qca.txt`` calibration as still cameras named by their serial.

    video_sizes: real (width, height) per camera name, see the module docstring; fps: one rate or
    one per camera (default: from the found videos, else 30); find_videos: read sizes and fps of
    ``NAME.<ext>`` videos next to the file; include_inactive: also keep cameras with active="0".
    """
    path = Path(path)
    source = str(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise CalibrationError(f"{path}: calibration file not found") from None
    except (ET.ParseError, OSError) as e:
        raise CalibrationError(f"{path}: not a readable Qualisys XML file ({e})") from None
    elems = [
        c for c in root.iter("camera") if include_inactive or c.get("active", "1").strip() not in ("0", "false")
    ]
    if not elems:
        raise CalibrationError(f"{path}: no active <camera> in the Qualisys calibration")

    probed: dict[str, tuple[int, int, float]] = {}
    if find_videos:
        for c in elems:
            name = c.get("serial") or ""
            for ext in _VIDEO_EXTS:
                video = path.parent / f"{name}{ext}"
                if name and video.is_file():
                    probed[name] = probe_video(video)
                    break

    cameras = []
    for c in elems:
        name = c.get("serial") or ""
        if isinstance(fps, Mapping):
            rate = fps.get(name)
        else:
            rate = fps
        if rate is None:
            rate = probed[name][2] if name in probed and probed[name][2] > 0 else 30.0
        cam = _camera_from_xml(c, source, rate)
        size = (video_sizes or {}).get(name) or (probed[name][:2] if name in probed else None)
        if size is not None:
            cam = _fit_video_size(cam, size, source)
        cameras.append(cam)
    return CameraSet(cameras)
