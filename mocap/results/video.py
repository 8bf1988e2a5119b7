"""Video frames in and out for result overlays: PyAV decoding and H.264 (libx264) encoding."""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from mocap.errors import InputError

#: H.264 encoders tried in order (libx264 is in PyAV's bundled FFmpeg); mpeg4 is the last resort.
H264_ENCODERS = ("libx264", "h264")


def _open(path: Path):
    if not path.is_file():
        raise InputError(f"{path}: no such video")
    try:
        return av.open(str(path))
    except av.error.FFmpegError as e:
        raise InputError(f"{path}: not a readable video ({e.strerror or type(e).__name__})") from None


def video_info(path: str | os.PathLike) -> tuple[int, int, float, int]:
    """(width, height, fps, frame count as the container states it, 0 if unknown)."""
    path = Path(path)
    with _open(path) as c:
        if not c.streams.video:
            raise InputError(f"{path}: has no video stream")
        s = c.streams.video[0]
        fps = float(s.average_rate or s.guessed_rate or 0.0)
        return s.codec_context.width, s.codec_context.height, fps, int(s.frames or 0)


def read_frames(path: str | os.PathLike, wanted: set[int] | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """Decode a video in order, yielding (video frame index, BGR uint8 (H, W, 3)).

    wanted: only these frame indices are converted and yielded; decoding stops after the last.
    """
    path = Path(path)
    last = max(wanted) if wanted else None
    with _open(path) as c:
        if not c.streams.video:
            raise InputError(f"{path}: has no video stream")
        stream = c.streams.video[0]
        stream.thread_type = "AUTO"
        i = -1
        try:
            for i, frame in enumerate(c.decode(stream)):
                if wanted is None or i in wanted:
                    yield i, frame.to_ndarray(format="bgr24")
                if last is not None and i >= last:
                    return
        except av.error.FFmpegError as e:
            raise InputError(f"{path}: decoding failed at frame {i + 1} ({e.strerror})") from None


def pick_h264_encoder() -> str:
    """The first available H.264 encoder, else ``mpeg4`` (with a warning)."""
    for name in H264_ENCODERS:
        try:
            av.codec.Codec(name, "w")
            return name
        except (av.error.FFmpegError, ValueError):
            continue
    warnings.warn("no H.264 encoder in this PyAV build; overlays are written as MPEG-4 part 2")
    return "mpeg4"


class VideoWriter:
    """Writes BGR frames to an .mp4 (H.264, yuv420p), atomically on :meth:`close`.

    Odd frame sizes are padded by one replicated row/column (yuv420p needs even sizes).
    """

    def __init__(self, path: str | os.PathLike, fps: float, crf: int = 20, preset: str = "veryfast") -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(self.path.name + ".tmp")
        self._fps = Fraction(fps if fps > 0 else 30.0).limit_denominator(1001)
        self._codec = pick_h264_encoder()
        self._options = {"crf": str(crf), "preset": preset} if self._codec == "libx264" else {}
        self._container = None
        self._stream = None
        self.frames = 0

    def _start(self, w: int, h: int) -> None:
        self._container = av.open(str(self._tmp), mode="w", format="mp4")
        s = self._container.add_stream(self._codec, rate=self._fps)
        s.width, s.height = w + w % 2, h + h % 2
        s.pix_fmt = "yuv420p"
        s.options = self._options
        self._stream = s

    def write(self, bgr: np.ndarray) -> None:
        """Append one BGR uint8 (H, W, 3) frame (every frame must have the same size)."""
        h, w = bgr.shape[:2]
        if self._stream is None:
            self._start(w, h)
        if (w + w % 2, h + h % 2) != (self._stream.width, self._stream.height):
            raise InputError(f"{self.path}: frame size {w}x{h} differs from the first frame's")
        if w % 2 or h % 2:
            bgr = np.pad(bgr, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(bgr), format="bgr24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> Path:
        """Flush the encoder and move the file into place."""
        if self._container is None:
            raise InputError(f"{self.path}: no frames to write")
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        self._container.close()
        self._container = None
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop a partial file (after an error)."""
        if self._container is not None:
            try:
                self._container.close()
            except av.error.FFmpegError:
                pass
            self._container = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
