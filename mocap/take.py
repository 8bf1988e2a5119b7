"""A take (the contract's input folder): videos, cameras, sync offsets, initialization.

``Take.open(path)`` checks the folder and answers undistorted RGB frames on the take's single
timeline: timeline frame t of camera NAME is video frame ``t + offsets[NAME]``. Videos are
undistorted once when read (the contract), so everything downstream is pinhole; the cameras
the take hands out are the undistorted ones.

Phone footage: frames are read upright (the display matrix / rotate tag that phones write is
applied, so cameras.json describes the upright frame); ``scale`` reads every video downscaled
(intrinsics follow); a variable-rate video, or cameras at different rates, are refused with one
line (``mocap run --fps`` resamples them onto one timeline, :mod:`mocap.sync.timeline`).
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


def take_videos(take: str | Path) -> dict[str, Path]:
    """{NAME: path} of ``TAKE/videos/NAME.ext``, sorted by name (InputError when there is none)."""
    take = Path(take)
    if not take.is_dir():
        raise InputError(f"take folder not found: {take}")
    vdir = take / "videos"
    videos = sorted(p for p in vdir.glob("*") if p.suffix.lower() in VIDEO_SUFFIXES) if vdir.is_dir() else []
    if not videos:
        raise InputError(f"no videos in {vdir}")
    return {p.stem: p for p in videos}

#: Frame intervals further than this fraction of the median interval from it make a video
#: variable-rate: a dropped or held frame (a phone recording VFR in low light gives 2x steps)
#: breaks ``video_frame = t + offset``; timestamp jitter of a constant-rate phone video (about
#: 1 ms at 30 fps) stays far below it.
VFR_TOLERANCE = 0.25
#: Cameras of one take whose frame rates differ by more than this fraction are refused.
FPS_TOLERANCE = 0.01


@dataclass(frozen=True)
class VideoInfo:
    """What reading a video needs to know, before any frame is decoded.

    width, height: the displayed (upright) size, i.e. after the rotation; rotation: the clockwise
    quarter turn in degrees (0, 90, 180, 270) that the file's display matrix / rotate tag asks
    for; fps: the measured rate (1 / median frame interval; the stated rate when the container
    has no timestamps); num_frames: frames in the container; interval_range: (min, max) frame
    interval in seconds; off_steps: frames whose interval is off the median by more than
    ``VFR_TOLERANCE``.
    """

    path: Path
    width: int
    height: int
    rotation: int
    fps: float
    num_frames: int
    interval_range: tuple[float, float]
    off_steps: int

    @property
    def variable_rate(self) -> bool:
        return self.off_steps > 0

    def check_constant_rate(self) -> None:
        """Raise InputError when the video has a variable frame rate."""
        if self.variable_rate:
            lo, hi = self.interval_range
            raise InputError(
                f"{self.path.name}: variable frame rate (frame intervals {lo * 1e3:.1f} to {hi * 1e3:.1f} ms, "
                f"{self.off_steps} off the {1e3 / self.fps:.1f} ms step); resample it to a constant rate "
                f"(mocap run --fps {round(self.fps)})"
            )


def rotate_frame(image: np.ndarray, rotation: int) -> np.ndarray:
    """The image (H, W, ...) turned clockwise by ``rotation`` degrees (a multiple of 90):
    (H, W, ...) for 0 and 180, (W, H, ...) for 90 and 270. What players and OpenCV's automatic
    orientation show for a file whose metadata asks for that rotation."""
    r = int(rotation) % 360
    if r == 0:
        return image
    if r % 90:
        raise InputError(f"rotation must be a multiple of 90 degrees, got {rotation}")
    return np.ascontiguousarray(np.rot90(image, k=-(r // 90)))


def _rotation_pyav(path: Path) -> int:
    """Clockwise display rotation from PyAV: the first frame's display matrix (CCW degrees, as
    FFmpeg reports it) or an old-style ``rotate`` stream tag (clockwise). 0 when neither."""
    import av

    try:
        with av.open(str(path)) as c:
            if not c.streams.video:
                return 0
            s = c.streams.video[0]
            tag = s.metadata.get("rotate")
            for frame in c.decode(s):
                ccw = int(round(getattr(frame, "rotation", 0) or 0))
                if ccw:
                    return (-ccw) % 360
                break
            return int(tag) % 360 if tag not in (None, "") else 0
    except (av.error.FFmpegError, ValueError):
        return 0


def frame_times(path: Path) -> np.ndarray | None:
    """Presentation times in seconds of the video's frames, sorted: (N,) float64 (packets only,
    nothing decoded), or None when the container holds no timestamps."""
    import av

    try:
        with av.open(str(path)) as c:
            if not c.streams.video:
                return None
            s = c.streams.video[0]
            tb = s.time_base
            pts = [p.pts for p in c.demux(s) if p.pts is not None and p.size > 0]
    except av.error.FFmpegError:
        return None
    if len(pts) < 2 or tb is None:
        return None
    return np.sort(np.asarray(pts, np.float64)) * float(tb)


def probe_video(path: str | Path) -> VideoInfo:
    """A video's upright size, rotation, measured frame rate and timing (InputError if unreadable)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"video not found: {path}")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise InputError(f"cannot read video: {path}")
        cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 0)
        coded = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        stated = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        rotation = int(round(cap.get(cv2.CAP_PROP_ORIENTATION_META) or 0)) % 360
    finally:
        cap.release()
    if n <= 0 or coded[0] <= 0:
        raise InputError(f"video has no readable frames: {path}")
    if rotation == 0:
        rotation = _rotation_pyav(path)
    if rotation % 90:
        raise InputError(f"{path.name}: display rotation of {rotation} degrees (only quarter turns are supported)")
    w, h = coded if rotation in (0, 180) else coded[::-1]
    times = frame_times(path)
    if times is None or len(times) < 3:
        fps = stated
        rng, off = ((1 / fps, 1 / fps) if fps > 0 else (0.0, 0.0)), 0
    else:
        d = np.diff(times)
        med = float(np.median(d))
        if med <= 0:
            raise InputError(f"{path.name}: frames share one timestamp (broken timing)")
        fps = 1.0 / med
        rng = (float(d.min()), float(d.max()))
        off = int((np.abs(d - med) > VFR_TOLERANCE * med).sum())
    if fps <= 0:
        raise InputError(f"{path.name}: no frame rate (no timestamps and none stated)")
    return VideoInfo(path, int(w), int(h), rotation, float(fps), n, rng, off)


def check_common_rate(infos: dict[str, VideoInfo]) -> float:
    """The one frame rate of a set of constant-rate videos {name: info}; InputError naming the
    problem when one is variable-rate or when their rates differ."""
    for info in infos.values():
        info.check_constant_rate()
    rates = {n: i.fps for n, i in infos.items()}
    lo, hi = min(rates.values()), max(rates.values())
    if hi - lo > FPS_TOLERANCE * hi:
        listed = ", ".join(f"{n} {r:.3g} fps" for n, r in rates.items())
        raise InputError(f"cameras run at different frame rates ({listed}); resample them to one (mocap run --fps {round(lo)})")
    return float(np.median(list(rates.values())))


class VideoReader:
    """Random access to the frames of one video, upright and optionally resized; sequential
    reads kept cheap.

    Frames are RGB uint8 (H, W, 3) as displayed: the file's rotation metadata (a phone's display
    matrix or rotate tag) is applied. OpenCV's automatic orientation does it where the backend
    supports it; otherwise the reader turns the frames itself. ``size=(width, height)`` resizes
    every frame (``cv2.INTER_AREA``, for downscaling; the camera that goes with it is
    ``Camera.resized(width, height)``). ``backend_orientation=False`` always turns the frames
    here (what happens on a backend without automatic orientation). A small LRU cache holds
    recently read frames.
    """

    def __init__(self, path: Path, cache: int = 8, size: tuple[int, int] | None = None,
                 backend_orientation: bool = True):
        self.path = Path(path)
        self.info = probe_video(self.path)
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise InputError(f"cannot read video: {self.path}")
        self.rotation = self.info.rotation
        # rotate ourselves unless OpenCV's backend does it (asking for it and reading it back)
        auto = (backend_orientation and bool(self._cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 1))
                and bool(self._cap.get(cv2.CAP_PROP_ORIENTATION_AUTO)))
        meta = int(round(self._cap.get(cv2.CAP_PROP_ORIENTATION_META) or 0)) % 360
        self._turn = 0 if (auto and meta == self.rotation) else self.rotation
        if self._turn:
            self._cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 0)
        self.num_frames = self.info.num_frames
        self.fps = self.info.fps
        self.source_size = (self.info.width, self.info.height)
        self._next = 0
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cache_size = cache
        self.width, self.height = self.source_size
        if size is not None:
            self.set_size(*size)

    def set_size(self, width: int, height: int) -> None:
        """Hand out frames resized to ``width x height`` from now on (the cache is emptied)."""
        w, h = int(width), int(height)
        if w <= 0 or h <= 0:
            raise InputError(f"{self.path.name}: bad frame size {w}x{h}")
        self.width, self.height = w, h
        self._cache.clear()

    def __len__(self) -> int:
        return self.num_frames

    def read(self, index: int) -> np.ndarray:
        """Frame ``index`` as RGB uint8 (H, W, 3), upright and at the reader's size."""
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
        rgb = cv2.cvtColor(rotate_frame(bgr, self._turn), cv2.COLOR_BGR2RGB)
        if rgb.shape[1::-1] != self.source_size:
            raise InputError(
                f"{self.path.name}: frame {index} is {rgb.shape[1]}x{rgb.shape[0]}, "
                f"expected {self.source_size[0]}x{self.source_size[1]} (a size change inside the video)"
            )
        if (self.width, self.height) != self.source_size:
            rgb = cv2.resize(rgb, (self.width, self.height), interpolation=cv2.INTER_AREA)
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
    def open(path: str | Path, cameras: list[str] | None = None, init: str = "auto",
             scale: float = 1.0) -> "Take":
        """Open and validate a take.

        Args:
            cameras: subset of camera names to use (default all videos).
            init: ``"auto"`` (init.json if present), ``"gt"`` (gt/init.json), or ``"none"``.
            scale: read every video downscaled by this factor (0.5: 1920x1080 -> 960x540, the
                paper's working size); the cameras' intrinsics follow (``Camera.scaled``).

        Videos are read upright (rotation metadata applied); a variable-rate video or videos of
        different frame rates are refused (InputError).
        """
        if not (isinstance(scale, (int, float)) and 0 < scale <= 1):
            raise InputError(f"scale must be in (0, 1], got {scale!r}")
        path = Path(path)
        by_name = take_videos(path)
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
                turned = " (the video's rotation metadata is applied)" if rd.rotation else ""
                raise InputError(
                    f"camera '{n}': cameras.json says {cam.width}x{cam.height}, video is {rd.width}x{rd.height}{turned}"
                )
            if cam.is_moving and cam.num_frames < rd.num_frames:
                raise InputError(
                    f"camera '{n}': cameras.json has {cam.num_frames} frames, video has {rd.num_frames}"
                )
        check_common_rate({n: readers[n].info for n in names})
        if scale != 1:
            raw = raw.scaled(scale)
            for n in names:
                readers[n].set_size(raw[n].width, raw[n].height)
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
