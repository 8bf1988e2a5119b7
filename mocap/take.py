"""A take (the contract's input folder): videos, cameras, sync offsets, initialization.

``Take.open(path)`` checks the folder and answers undistorted RGB frames on the take's single
timeline: timeline frame t of camera NAME is video frame ``t + offsets[NAME]``. Videos are
undistorted once when read (the contract), so everything downstream is pinhole; the cameras
the take hands out are the undistorted ones.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from mocap.cameras import Camera, CameraSet, read_cameras_json, undistort_image
from mocap.errors import InputError

VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm")


class VideoReader:
    """Random access to the frames of one video, sequential reads kept cheap.

    Frames are RGB uint8 (H, W, 3). A small LRU cache holds recently read frames.
    """

    def __init__(self, path: Path, cache: int = 8):
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"video not found: {self.path}")
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise InputError(f"cannot read video: {self.path}")
        self.num_frames = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.fps = float(self._cap.get(cv2.CAP_PROP_FPS)) or 0.0
        self.width = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        self.height = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if self.num_frames <= 0 or self.width <= 0:
            raise InputError(f"video has no readable frames: {self.path}")
        self._next = 0
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cache_size = cache

    def __len__(self) -> int:
        return self.num_frames

    def read(self, index: int) -> np.ndarray:
        """Frame ``index`` as RGB uint8 (H, W, 3)."""
        if index in self._cache:
            self._cache.move_to_end(index)
            return self._cache[index]
        if not 0 <= index < self.num_frames:
            raise InputError(f"{self.path.name}: frame {index} outside 0..{self.num_frames - 1}")
        if index != self._next:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, bgr = self._cap.read()
        if not ok:
            raise InputError(f"{self.path.name}: cannot decode frame {index}")
        self._next = index + 1
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        self._cache[index] = rgb
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return rgb

    def close(self) -> None:
        self._cap.release()


@dataclass
class Take:
    """An opened take folder.

    Attributes:
        path: the folder; names: camera names (video stems) in order.
        cameras: the undistorted (pinhole) cameras; raw_cameras: as in cameras.json.
        offsets: timeline -> video frame offsets; num_frames: timeline length.
        init: the parsed init.json (or gt/init.json with ``init="gt"``), or None.
    """

    path: Path
    names: list[str]
    cameras: CameraSet
    raw_cameras: CameraSet
    offsets: dict[str, int]
    num_frames: int
    init: dict | None
    readers: dict[str, VideoReader] = field(repr=False, default_factory=dict)

    @staticmethod
    def open(path: str | Path, cameras: list[str] | None = None, init: str = "auto") -> "Take":
        """Open and validate a take.

        Args:
            cameras: subset of camera names to use (default all videos).
            init: ``"auto"`` (init.json if present), ``"gt"`` (gt/init.json), or ``"none"``.
        """
        path = Path(path)
        if not path.is_dir():
            raise InputError(f"take folder not found: {path}")
        vdir = path / "videos"
        videos = sorted(p for p in vdir.glob("*") if p.suffix.lower() in VIDEO_SUFFIXES) if vdir.is_dir() else []
        if not videos:
            raise InputError(f"no videos in {vdir}")
        by_name = {p.stem: p for p in videos}
        names = list(by_name)
        if cameras:
            missing = [c for c in cameras if c not in by_name]
            if missing:
                raise InputError(f"camera '{missing[0]}' not in take (cameras: {', '.join(names)})")
            names = list(cameras)
        cam_file = path / "cameras.json"
        if not cam_file.is_file():
            raise InputError(f"no cameras.json in {path} (run `mocap calibrate` first)")
        raw = read_cameras_json(cam_file)
        missing = [n for n in names if n not in raw]
        if missing:
            raise InputError(f"cameras.json has no camera '{missing[0]}'")
        raw = raw.subset(names)
        readers = {n: VideoReader(by_name[n]) for n in names}
        for n in names:
            cam, rd = raw[n], readers[n]
            if (cam.width, cam.height) != (rd.width, rd.height):
                raise InputError(
                    f"camera '{n}': cameras.json says {cam.width}x{cam.height}, video is {rd.width}x{rd.height}"
                )
            if cam.is_moving and cam.num_frames < rd.num_frames:
                raise InputError(
                    f"camera '{n}': cameras.json has {cam.num_frames} frames, video has {rd.num_frames}"
                )
        offsets = _read_offsets(path, names)
        lengths = {n: readers[n].num_frames - offsets[n] for n in names}
        if min(lengths.values()) <= 0:
            bad = min(lengths, key=lengths.get)
            raise InputError(f"camera '{bad}': offset {offsets[bad]} leaves no frames")
        init_data = _read_init(path, init)
        return Take(
            path=path,
            names=names,
            cameras=raw.undistorted(),
            raw_cameras=raw,
            offsets=offsets,
            num_frames=min(lengths.values()),
            init=init_data,
            readers=readers,
        )

    def video_frame(self, name: str, t: int) -> int:
        """Video frame index of timeline frame t for camera ``name``."""
        return int(t) + self.offsets[name]

    def frame(self, name: str, t: int) -> np.ndarray:
        """Undistorted RGB uint8 (H, W, 3) of camera ``name`` at timeline frame t."""
        if not 0 <= t < self.num_frames:
            raise InputError(f"timeline frame {t} outside 0..{self.num_frames - 1}")
        img = self.readers[name].read(self.video_frame(name, t))
        raw: Camera = self.raw_cameras[name]
        return undistort_image(img, raw, self.cameras[name]) if raw.has_distortion else img

    def frames(self, t: int) -> np.ndarray:
        """All cameras at timeline frame t: (C, H, W, 3) uint8 (cameras must share a size)."""
        return np.stack([self.frame(n, t) for n in self.names])

    def camera_frames(self, t: int) -> dict[str, int]:
        """{name: video frame} for timeline frame t (what CameraSet.stack takes)."""
        return {n: self.video_frame(n, t) for n in self.names}

    def close(self) -> None:
        for r in self.readers.values():
            r.close()


def _read_offsets(path: Path, names: list[str]) -> dict[str, int]:
    sync = path / "sync.json"
    if not sync.is_file():
        return {n: 0 for n in names}
    try:
        data = json.loads(sync.read_text())
        offsets = data["offsets"]
    except (json.JSONDecodeError, KeyError, TypeError):
        raise InputError(f"{sync}: expected {{\"offsets\": {{NAME: int}}}}") from None
    out = {}
    for n in names:
        if n not in offsets:
            raise InputError(f"{sync}: no offset for camera '{n}'")
        v = offsets[n]
        if not isinstance(v, int) or v < 0:
            raise InputError(f"{sync}: offset of '{n}' must be an integer >= 0, got {v!r}")
        out[n] = v
    return out


def _read_init(path: Path, mode: str) -> dict | None:
    if mode == "none":
        return None
    file = path / ("gt/init.json" if mode == "gt" else "init.json")
    if not file.is_file():
        if mode == "gt":
            raise InputError(f"no {file} (only synthetic takes have gt/init.json)")
        return None
    try:
        data = json.loads(file.read_text())
    except json.JSONDecodeError as e:
        raise InputError(f"{file}: not valid JSON ({e.msg} at line {e.lineno})") from None
    if not isinstance(data, dict) or not data.get("keyframes"):
        raise InputError(f"{file}: needs a non-empty 'keyframes' list")
    for k in data["keyframes"]:
        if not isinstance(k, dict) or "frame" not in k or "pose" not in k:
            raise InputError(f"{file}: every keyframe needs 'frame' and 'pose'")
    return data
