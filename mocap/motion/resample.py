"""Resampling a clip to another frame rate: slerp for joint rotations, linear for the root path."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from mocap.errors import MotionError
from mocap.motion.clip import Clip


def resample_times(clip: Clip, fps: float) -> np.ndarray:
    """Clip times (seconds) of the frames at ``fps`` that lie within the clip."""
    if not fps > 0:
        raise MotionError(f"frame rate must be positive, got {fps}")
    n = int(np.floor(clip.duration * fps + 1e-6)) + 1
    return np.arange(n) / fps


def sample(clip: Clip, times: np.ndarray) -> Clip:
    """The clip at arbitrary times (seconds from its first frame, clamped to its span).

    Returns a clip whose fps is that of ``times`` when they are evenly spaced (else the clip's).
    """
    times = np.clip(np.asarray(times, dtype=np.float64), 0.0, clip.duration)
    src = np.arange(clip.num_frames) / clip.fps
    if clip.num_frames == 1:
        idx = np.zeros(len(times), dtype=np.int64)
        return replace(clip.frames(idx))
    root = np.stack([np.interp(times, src, clip.root[:, k]) for k in range(3)], axis=-1)
    J = clip.rotations.shape[1]
    rot = np.empty((len(times), J, 3, 3))
    for j in range(J):
        rot[:, j] = Slerp(src, Rotation.from_matrix(clip.rotations[:, j]))(times).as_matrix()
    fps = clip.fps
    if len(times) > 1:
        step = np.diff(times)
        if np.allclose(step, step[0]) and step[0] > 0:
            fps = 1.0 / float(step[0])
    return replace(clip, root=root, rotations=rot, fps=fps, notes=list(clip.notes))


def resample(clip: Clip, fps: float) -> Clip:
    """The clip at another frame rate, covering the same span (exact at common instants)."""
    if abs(fps - clip.fps) < 1e-9:
        return clip
    out = sample(clip, resample_times(clip, fps))
    out.fps = float(fps)
    out.notes.append(f"resampled from {clip.fps:g} to {fps:g} fps")
    return out
