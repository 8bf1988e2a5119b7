"""Finding the sync flash in a video: a short jump of global brightness.

The capture protocol fires a flash (a photo flash, a torch, a screen) that every camera sees at
one real time. In the mean brightness of the frames that is a pulse: a rise far above the
frame-to-frame noise, back down within a fraction of a second. A step that stays up (auto
exposure, the camera turning to a brighter view) is not a flash.

:func:`brightness` decodes a video once (luma only); :func:`detect_flash` works on the curve.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocap.errors import InputError

#: pixel formats whose first plane is 8-bit luma, read without any conversion
_LUMA_FORMATS = ("yuv420p", "yuvj420p", "yuv422p", "yuvj422p", "yuv444p", "yuvj444p", "nv12", "nv21", "gray")


def brightness(path: str | Path, max_seconds: float | None = None, progress: bool = False) -> tuple[np.ndarray, float]:
    """Mean luma of every frame: (N,) float64 in 0..255, and the stream's frame rate.

    max_seconds: decode only the first so many seconds (None: the whole video).
    """
    import av
    from tqdm import tqdm

    path = Path(path)
    if not path.is_file():
        raise InputError(f"video not found: {path}")
    values: list[float] = []
    try:
        with av.open(str(path)) as c:
            if not c.streams.video:
                raise InputError(f"{path.name}: has no video stream")
            s = c.streams.video[0]
            s.thread_type = "AUTO"
            fps = float(s.average_rate or s.guessed_rate or 0.0)
            limit = int(np.ceil(max_seconds * fps)) if max_seconds and fps > 0 else None
            total = min(x for x in (limit, s.frames or None) if x) if (limit or s.frames) else None
            with tqdm(total=total, desc=f"flash {path.stem}", unit="frame", disable=not progress, leave=False) as bar:
                for frame in c.decode(s):
                    if frame.format.name in _LUMA_FORMATS:
                        plane = frame.planes[0]
                        y = np.frombuffer(plane, np.uint8).reshape(frame.height, plane.line_size)[:, : frame.width]
                    else:
                        y = frame.to_ndarray(format="gray")
                    values.append(float(y.mean()))
                    bar.update(1)
                    if limit is not None and len(values) >= limit:
                        break
    except av.error.FFmpegError as e:
        raise InputError(f"{path.name}: cannot decode the video ({e.strerror})") from None
    if not values:
        raise InputError(f"{path.name}: no frames decoded")
    return np.asarray(values), fps


@dataclass(frozen=True)
class Flash:
    """A flash found in one video.

    frame: the first lit video frame; frames: how many frames it stays above half its height;
    rise: grey levels (0..255) of the peak over the level before it; snr: the rise over the
    frame-to-frame noise (robust sigma of the brightness steps); runner_up: the snr of the next
    best pulse elsewhere in the video (0 when none); confidence: ``1 - runner_up / snr`` in [0, 1].
    """

    frame: int
    frames: int
    rise: float
    snr: float
    runner_up: float
    confidence: float


def _pulse(b: np.ndarray, i: int, max_len: int, base_len: int = 5) -> tuple[int, int, float] | None:
    """(onset, length, rise) when a pulse rises at step i (b[i] - b[i-1]) and falls back within
    max_len frames; None when the rise stays up (a step, not a flash)."""
    base = float(np.median(b[max(0, i - base_len):i]))
    seg = b[i: i + max_len + 1]
    peak = float(seg.max())
    rise = peak - base
    if rise <= 0:
        return None
    half = base + 0.5 * rise
    lit = seg >= half
    off = np.flatnonzero(~lit)
    if off.size == 0:
        return None  # still lit after max_len frames (or at the end): not a pulse
    length = int(off[0])
    onset = i
    if i - 1 >= 0 and b[i - 1] >= half:  # a partly lit frame (rolling shutter) past half height
        onset, length = i - 1, length + 1
    return onset, length, rise


def detect_flash(b: np.ndarray, fps: float, min_snr: float = 8.0, min_rise: float = 4.0,
                 max_duration: float = 0.5, name: str = "video") -> Flash:
    """The sync flash in a brightness curve b (N,) of a video at ``fps``.

    A candidate is every rise of the curve; it is a flash when it exceeds ``min_rise`` grey levels
    and ``min_snr`` times the noise of the steps, and the brightness falls back below half the
    rise within ``max_duration`` seconds. The strongest flash wins. InputError (one line) when
    no candidate qualifies.
    """
    b = np.asarray(b, np.float64)
    if b.ndim != 1 or b.size < 3:
        raise InputError(f"{name}: too few frames ({b.size}) to look for a flash")
    d = np.diff(b)  # d[k] = b[k + 1] - b[k]
    noise = max(1.4826 * float(np.median(np.abs(d - np.median(d)))), 0.25)
    max_len = max(1, int(round(max_duration * fps)))
    order = np.argsort(-d)
    found: list[tuple[int, int, float, float]] = []  # onset, length, rise, snr
    for k in order:
        if d[k] <= 0 or d[k] / noise < min(min_snr, 3.0):
            break
        i = int(k) + 1
        if any(abs(i - f[0]) <= f[1] + 1 for f in found):
            continue  # a step of a pulse already found
        p = _pulse(b, i, max_len)
        if p is None:
            continue
        found.append((p[0], p[1], p[2], p[2] / noise))
        if len(found) >= 8:
            break
    flashes = sorted((f for f in found if f[2] >= min_rise and f[3] >= min_snr), key=lambda f: -f[3])
    if not flashes:
        best = max((f[3] for f in found), default=float(d.max() / noise) if d.size else 0.0)
        raise InputError(
            f"{name}: no flash found (the strongest brightness pulse is {best:.1f} sigma, needs {min_snr:g}); "
            "give the offsets by hand with --offsets NAME=FRAMES,..."
        )
    onset, length, rise, snr = flashes[0]
    others = [f[3] for f in found if f[0] != onset]
    runner = max(others, default=0.0)
    return Flash(int(onset), int(length), float(rise), float(snr), float(runner), float(np.clip(1 - runner / snr, 0, 1)))
