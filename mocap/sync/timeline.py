"""Putting raw footage on one constant-rate timeline: upright, downscaled, resampled videos.

Phone videos come rotated by metadata, at 1080p or more, sometimes at different or variable
frame rates. ``video_frame = t + offset`` needs one constant rate, and every reader downstream
(OpenCV in :mod:`mocap.take`, PyAV in the result overlays) should see the same upright pixels.
:func:`normalize_video` decodes a video once with PyAV, turns it upright, resizes it
(``cv2.INTER_AREA``) and, on a rate change or a variable-rate input, takes for every output
tick ``k / fps`` the source frame nearest in time (what FFmpeg's ``fps`` filter does), then
writes H.264. :func:`plan_video` says whether a video needs that at all (a constant-rate,
unrotated video at the wanted size and rate is only linked).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mocap.errors import InputError
from mocap.take import FPS_TOLERANCE, VideoInfo, probe_video, rotate_frame


@dataclass(frozen=True)
class VideoPlan:
    """What a source video becomes: size (width, height) upright, fps, and why it is re-encoded
    (empty: used as it is)."""

    source: Path
    info: VideoInfo
    width: int
    height: int
    fps: float
    reasons: tuple[str, ...]

    @property
    def reencode(self) -> bool:
        return bool(self.reasons)


def target_size(width: int, height: int, max_width: int | None) -> tuple[int, int]:
    """(w, h) of a frame downscaled to ``max_width`` wide, aspect kept, both even (H.264 4:2:0);
    the size itself when it is already at most ``max_width`` wide."""
    if max_width is None or width <= max_width:
        return width, height
    if max_width < 16:
        raise InputError(f"--width must be at least 16, got {max_width}")
    w = int(max_width) // 2 * 2
    h = max(2, int(round(height * w / width / 2)) * 2)
    return w, h


def plan_video(path: str | Path, max_width: int | None = None, fps: float | None = None) -> VideoPlan:
    """How to bring one video onto the take's timeline (see the module docstring).

    A variable-rate video without ``fps`` is refused (InputError naming it).
    """
    info = probe_video(path)
    w, h = target_size(info.width, info.height, max_width)
    reasons = []
    if info.rotation:
        reasons.append(f"rotated {info.rotation} deg")
    if (w, h) != (info.width, info.height):
        reasons.append(f"{info.width}x{info.height} -> {w}x{h}")
    out_fps = info.fps
    if fps is not None:
        if not fps > 0:
            raise InputError(f"--fps must be positive, got {fps}")
        if info.variable_rate or abs(fps - info.fps) > FPS_TOLERANCE * fps:
            reasons.append(f"{'variable rate' if info.variable_rate else f'{info.fps:.3g} fps'} -> {fps:g} fps")
        out_fps = float(fps)
    else:
        info.check_constant_rate()
    if (w % 2 or h % 2) and reasons:
        w, h = w // 2 * 2, h // 2 * 2
    return VideoPlan(Path(path), info, int(w), int(h), float(out_fps), tuple(reasons))


def normalize_video(plan: VideoPlan, dst: str | Path, crf: int = 18, progress: bool = True) -> int:
    """Write ``plan.source`` upright at ``plan.width x plan.height`` and ``plan.fps`` to ``dst``
    (H.264). Returns the number of frames written."""
    import av
    from tqdm import tqdm

    from mocap.synth.video import H264Writer

    size = (plan.width, plan.height)
    step = 1.0 / plan.fps
    writer = H264Writer(dst, plan.width, plan.height, plan.fps, crf=crf, preset="fast")
    written = 0
    prev: tuple[float, np.ndarray] | None = None
    t0 = None

    def emit_until(limit: float, image: np.ndarray) -> None:
        nonlocal written
        while t0 + written * step <= limit + 1e-9:
            writer.write(image)
            written += 1

    try:
        with av.open(str(plan.source)) as c, tqdm(total=plan.info.num_frames, desc=f"footage {plan.source.stem}",
                                                  unit="frame", disable=not progress, leave=False) as bar:
            s = c.streams.video[0]
            s.thread_type = "AUTO"
            for i, frame in enumerate(c.decode(s)):
                t = float(frame.time) if frame.time is not None else i / plan.info.fps
                img = rotate_frame(frame.to_ndarray(format="rgb24"), plan.info.rotation)
                if img.shape[1::-1] != size:
                    img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
                if prev is None:
                    t0 = t
                else:
                    # ticks nearer the previous frame than this one take the previous frame
                    emit_until(0.5 * (prev[0] + t), prev[1])
                prev = (t, img)
                bar.update(1)
        if prev is not None:
            # the output lasts as long as the input: the last frame shows for one source interval
            emit_until(prev[0] + 1.0 / plan.info.fps - 0.5 * step - 1e-6, prev[1])
    except av.error.FFmpegError as e:
        writer.close()
        raise InputError(f"{plan.source.name}: cannot decode the video ({e.strerror})") from None
    writer.close()
    if written == 0:
        raise InputError(f"{plan.source.name}: no frames decoded")
    return written
