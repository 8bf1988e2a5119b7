"""H.264 video files through PyAV (its wheel ships FFmpeg with libx264; OpenCV's may not).

Fixed encoder settings (CRF, preset, one x264 thread) and no time stamps in the container. The
encoder runs in a child process fed raw frames through a pipe: x264's floating-point decisions
proved sensitive to the floating-point state that numerical libraries leave in the process (the
same frames encoded after a torch matrix product gave different bytes), so a clean process is
what makes the same frames give byte-identical files. It also encodes while the next frames
render. The RGB -> YUV 4:2:0 conversion is ours (integer BT.601, limited range, as FFmpeg's
default): FFmpeg's swscale gave different YUV planes for the same RGB frames depending on
whether the process's stdout was a file or a pipe.
"""

from __future__ import annotations

import os
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np

CODEC = "libx264"


class H264Writer:
    """Writes RGB uint8 frames (H, W, 3) to an .mp4 file as H.264 (yuv420p)."""

    def __init__(self, path: str | os.PathLike, width: int, height: int, fps: float, crf: int = 23,
                 preset: str = "medium"):
        from mocap.errors import InputError

        if width % 2 or height % 2:
            raise InputError(f"H.264 (yuv420p) needs an even frame size, got {width}x{height}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(self.path.stem + ".partial.mp4")
        self.shape = (int(height), int(width), 3)
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        rate = Fraction(fps).limit_denominator(1001)
        cmd = [sys.executable, "-m", "mocap.synth.video", str(self._tmp), str(width), str(height),
               f"{rate.numerator}/{rate.denominator}", str(int(crf)), preset]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        if rgb.shape != self.shape or rgb.dtype != np.uint8:
            from mocap.errors import InputError

            raise InputError(f"{self.path.name}: frame must be uint8 {self.shape}, got {rgb.dtype} {rgb.shape}")
        try:
            self.proc.stdin.write(np.ascontiguousarray(rgb).tobytes())
        except BrokenPipeError:
            self._fail()
        self.frames += 1

    def _fail(self) -> None:
        from mocap.errors import InputError

        err = self.proc.stderr.read().decode(errors="replace").strip().splitlines()
        raise InputError(f"{self.path.name}: the H.264 encoder failed ({err[-1] if err else 'no message'})")

    def close(self) -> Path:
        try:
            self.proc.stdin.close()
        except BrokenPipeError:
            pass
        if self.proc.wait() != 0:
            self._fail()
        os.replace(self._tmp, self.path)
        return self.path


def rgb_to_yuv420p(rgb: np.ndarray) -> np.ndarray:
    """RGB uint8 (H, W, 3), H and W even -> planar YUV 4:2:0 uint8 (H * 3 // 2, W): the Y plane,
    then U and V (H/2, W/2) each, row-packed as FFmpeg's ``yuv420p`` ndarray layout.

    Integer BT.601 limited range: Y = 16 + (66 R + 129 G + 25 B + 128) >> 8; chroma from the mean
    colour of each 2x2 block.
    """
    H, W, _ = rgb.shape
    x = rgb.astype(np.int32)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    y = ((66 * r + 129 * g + 25 * b + 128) >> 8) + 16
    m = x.reshape(H // 2, 2, W // 2, 2, 3).sum((1, 3))  # 4 x the block mean, kept exact
    r, g, b = m[..., 0], m[..., 1], m[..., 2]
    u = ((-38 * r - 74 * g + 112 * b + 512) >> 10) + 128
    v = ((112 * r - 94 * g - 18 * b + 512) >> 10) + 128
    out = np.empty((H * 3 // 2, W), np.uint8)
    out[:H] = np.clip(y, 0, 255)
    out[H:].reshape(-1)[: H * W // 4] = np.clip(u, 0, 255).reshape(-1)
    out[H:].reshape(-1)[H * W // 4 :] = np.clip(v, 0, 255).reshape(-1)
    return out


def _encode(path: str, width: int, height: int, rate: str, crf: int, preset: str) -> None:
    """The child process: raw RGB frames on stdin -> H.264 mp4."""
    import av

    container = av.open(path, mode="w", format="mp4")
    num, den = (int(x) for x in rate.split("/"))
    stream = container.add_stream(CODEC, rate=Fraction(num, den))
    stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
    stream.options = {"crf": str(crf), "preset": preset, "threads": "1"}
    stream.codec_context.thread_count = 1
    size = width * height * 3
    src = sys.stdin.buffer
    n = 0
    while True:
        buf = src.read(size)
        if not buf:
            break
        if len(buf) != size:
            raise SystemExit(f"truncated frame {n}")
        rgb = np.frombuffer(buf, np.uint8).reshape(height, width, 3)
        frame = av.VideoFrame.from_ndarray(rgb_to_yuv420p(rgb), format="yuv420p")
        frame.pts = n
        for packet in stream.encode(frame):
            container.mux(packet)
        n += 1
    for packet in stream.encode():
        container.mux(packet)
    container.close()


def read_frames(path: str | os.PathLike) -> np.ndarray:
    """All frames of a video as RGB uint8 (T, H, W, 3) (for tests and checks)."""
    import av

    with av.open(str(path)) as c:
        return np.stack([f.to_ndarray(format="rgb24") for f in c.decode(video=0)])


def codec_name(path: str | os.PathLike) -> str:
    """The codec of a video's first stream, as FFmpeg names it ("h264")."""
    import av

    with av.open(str(path)) as c:
        return c.streams.video[0].codec_context.name


if __name__ == "__main__":
    a = sys.argv[1:]
    _encode(a[0], int(a[1]), int(a[2]), a[3], int(a[4]), a[5])
