"""Making a clip as long as a take: looped with a blended seam, mirrored in time, or refused.

``loop`` finds the pair of frames (late i, early j) whose poses match best, repeats the cycle
j..i-1, places every repetition where the previous one would have continued (a rotation about
the vertical and a horizontal shift that carry frame j onto frame i), and spreads the remaining
pose mismatch over a short window after each seam, so joints and root stay continuous.
``mirror`` plays the clip forward, backward, forward...: continuous positions, reversed velocity.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from mocap.errors import MotionError
from mocap.motion.clip import Clip

MODES = ("loop", "mirror", "refuse")


def heading(R: np.ndarray) -> np.ndarray:
    """Yaw (radians) of root rotations (..., 3, 3): the actor's forward is (sin y, -cos y, 0)."""
    f = -R[..., :, 1]  # rotated rest forward (0, -1, 0)
    return np.arctan2(f[..., 0], -f[..., 1])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def find_seam(clip: Clip, min_cycle: int) -> tuple[int, int, float]:
    """Frames (i, j), j < i - min_cycle, whose poses match best, and their mismatch.

    Mismatch: summed squared angles between the joints' local rotations (the root's rotation
    taken without its heading) plus the squared root height difference in decimetres.
    """
    n = clip.num_frames
    R = clip.rotations
    yaw = heading(R[:, 0])
    # root rotation with its heading removed: tilt and roll only
    root_local = np.einsum("tji,tjk->tik", np.stack([_rz(a) for a in yaw]), R[:, 0])
    feats = np.concatenate([root_local.reshape(n, 9), R[:, 1:].reshape(n, -1)], axis=1)
    h = clip.root[:, 2] * 10.0
    best = (n - 1, 0, np.inf)
    late = np.arange(max(min_cycle, n // 2), n)
    early = np.arange(0, max(1, n // 3))
    for i in late:
        js = early[early <= i - min_cycle]
        if len(js) == 0:
            continue
        # ||A - B||_F^2 / 2 ~= summed squared rotation angles for nearby rotations
        d = ((feats[js] - feats[i]) ** 2).sum(1) / 2 + (h[js] - h[i]) ** 2
        k = int(np.argmin(d))
        if d[k] < best[2]:
            best = (int(i), int(js[k]), float(d[k]))
    return best


def extend(clip: Clip, frames: int, mode: str = "loop", blend_s: float = 0.4) -> Clip:
    """A clip of exactly ``frames`` frames: the first frames of the clip, extended if it is short.

    Raises MotionError for mode ``refuse`` (or an unknown mode) when the clip is too short.
    """
    if frames < 1:
        raise MotionError(f"a take needs at least one frame, got {frames}")
    n = clip.num_frames
    if n >= frames:
        return clip.frames(slice(0, frames))
    if mode not in MODES:
        raise MotionError(f"unknown extension mode '{mode}' (modes: {', '.join(MODES)})")
    if mode == "refuse" or n < 4:
        raise MotionError(
            f"{clip.source}: the clip has {n} frames at {clip.fps:g} fps, the take asks for {frames}; "
            "ask for fewer frames or extend it (loop or mirror)"
        )
    if mode == "mirror":
        period = 2 * (n - 1)
        k = np.arange(frames) % period
        idx = np.where(k < n, k, period - k)
        out = clip.frames(idx)
        out.notes.append(f"extended from {n} to {frames} frames by mirroring in time")
        return out
    return _loop(clip, frames, blend_s)


def _loop(clip: Clip, frames: int, blend_s: float) -> Clip:
    n = clip.num_frames
    i, j, err = find_seam(clip, min_cycle=max(2, n // 2))
    cycle = i - j
    W = max(1, min(int(round(blend_s * clip.fps)), cycle - 1))
    rot = [clip.rotations[:i]]
    root = [clip.root[:i]]
    # The aligned copy's frame j must land where frame i would be: heading and floor position.
    prev_R_i, prev_p_i = clip.rotations[i], clip.root[i]
    total = i
    while total < frames:
        dyaw = heading(prev_R_i[0]) - heading(clip.rotations[j, 0])
        Rz = _rz(dyaw)
        seg_rot = clip.rotations[j:i].copy()
        seg_rot[:, 0] = Rz @ seg_rot[:, 0]
        seg_root = (clip.root[j:i] - clip.root[j]) @ Rz.T
        seg_root[:, :2] += prev_p_i[:2]
        seg_root[:, 2] += clip.root[j, 2]
        # Residual mismatch at the seam, faded out over W frames.
        w = 1.0 - _smoothstep((np.arange(cycle) + 1.0) / (W + 1.0))
        E = Rotation.from_matrix(prev_R_i @ np.swapaxes(seg_rot[0], -1, -2)).as_rotvec()  # (J, 3)
        corr = Rotation.from_rotvec((w[:, None, None] * E[None]).reshape(-1, 3)).as_matrix()
        seg_rot = corr.reshape(cycle, -1, 3, 3) @ seg_rot
        seg_root = seg_root + w[:, None] * (prev_p_i - seg_root[0])[None]
        rot.append(seg_rot)
        root.append(seg_root)
        # Where the next copy continues: this copy's own frame i, i.e. frame j moved by the same map.
        nxt_R = clip.rotations[i].copy()
        nxt_R[0] = Rz @ nxt_R[0]
        nxt_p = (clip.root[i] - clip.root[j]) @ Rz.T
        nxt_p[:2] += prev_p_i[:2]
        nxt_p[2] += clip.root[j, 2]
        prev_R_i, prev_p_i = nxt_R, nxt_p
        total += cycle
    out = replace(clip, root=np.concatenate(root)[:frames], rotations=np.concatenate(rot)[:frames],
                  notes=list(clip.notes))
    out.notes.append(
        f"extended from {n} to {frames} frames by looping frames {j}..{i - 1} (seam mismatch {err:.3f})"
    )
    return out
