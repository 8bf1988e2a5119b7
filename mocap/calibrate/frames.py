"""Reading the take's videos for calibration: which frames to sample, at what size.

Every video is read once, sequentially, at the working width (default 480 px; never upscaled).
Frames are kept in memory as grey uint8 (H, W) for the tracking step (the videos of a take are
short; 300 frames at 480x270 is 39 MB); the sampled frames are also kept in colour for feature
extraction and the person segmenter.

Flash frames (the synchronization flash of a take, or any exposure jump) would put a whole frame
of changed appearance into the feature matching; a frame whose mean grey level is more than
``flash_threshold`` grey levels from its video's median is never sampled (it is still registered
later, by tracking from its neighbours, or interpolated).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from mocap.errors import InputError
from mocap.take import take_videos as find_videos


__all__ = ["VideoFrames", "find_videos", "read_video", "sample_indices"]


@dataclass
class VideoFrames:
    """One video, read for calibration.

    name: the camera name (video stem); width, height: the video's own size; fps;
    scale: working size / video size; grey: (N, h, w) uint8 of every frame at the working size;
    colour: {frame: (h, w, 3) uint8 RGB} of the sampled frames; sampled: sorted frame indices;
    flash: frame indices excluded from sampling (brightness jumps).
    """

    name: str
    path: Path
    width: int
    height: int
    fps: float
    scale: float
    grey: np.ndarray
    colour: dict[int, np.ndarray] = field(default_factory=dict)
    sampled: list[int] = field(default_factory=list)
    flash: list[int] = field(default_factory=list)

    @property
    def num_frames(self) -> int:
        return int(self.grey.shape[0])

    @property
    def work_size(self) -> tuple[int, int]:
        """(w, h) of the working images."""
        return int(self.grey.shape[2]), int(self.grey.shape[1])


def sample_indices(n: int, every: int | None, max_frames: int, excluded: set[int] = frozenset()) -> list[int]:
    """Frames to sample out of ``n``: every ``every``-th frame, or (every None) evenly spaced so that
    at most ``max_frames`` are taken; an excluded frame is replaced by its nearest free neighbour."""
    if n <= 0:
        return []
    if every is None:
        every = max(1, int(np.ceil((n - 1) / max(1, max_frames - 1)))) if max_frames > 1 else n
    wanted = list(range(0, n, every))
    if wanted[-1] != n - 1 and (n - 1 - wanted[-1]) * 2 >= every:
        wanted.append(n - 1)  # the last frame too, when the tail is long
    out: list[int] = []
    for w in wanted:
        for d in range(0, every):
            cand = [c for c in (w + d, w - d) if 0 <= c < n and c not in excluded and c not in out]
            if cand:
                out.append(cand[0])
                break
    return sorted(set(out))


def read_video(name: str, path: Path, width: int, every: int | None, max_frames: int,
               flash_threshold: float = 25.0, progress: bool = True) -> VideoFrames:
    """Read a video at working width ``width`` (no upscaling) and choose its sampled frames."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"cannot read video: {path}")
    W = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
    H = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
    n_hint = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    if W <= 0 or H <= 0:
        raise InputError(f"video has no readable frames: {path}")
    scale = min(1.0, width / W)
    w, h = max(1, round(W * scale)), max(1, round(H * scale))
    frames = []
    bar = tqdm(total=n_hint or None, desc=f"read {name}", unit="frame", disable=not progress, leave=False)
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        if scale != 1.0:
            bgr = cv2.resize(bgr, (w, h), interpolation=cv2.INTER_AREA)
        frames.append(bgr)
        bar.update(1)
    bar.close()
    cap.release()
    if not frames:
        raise InputError(f"video has no readable frames: {path}")
    grey = np.stack([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames])
    means = grey.reshape(len(grey), -1).mean(1)
    flash = [int(i) for i in np.nonzero(np.abs(means - np.median(means)) > flash_threshold)[0]]
    sampled = sample_indices(len(frames), every, max_frames, set(flash))
    if len(sampled) < 2:
        raise InputError(f"video {path.name}: only {len(sampled)} usable frame(s) to calibrate from")
    colour = {i: cv2.cvtColor(frames[i], cv2.COLOR_BGR2RGB) for i in sampled}
    return VideoFrames(name=name, path=Path(path), width=W, height=H, fps=fps, scale=scale, grey=grey,
                       colour=colour, sampled=sampled, flash=flash)
