"""Register every video frame, not only the sampled ones.

The sampled frames carry their structure-from-motion poses ("sfm"). Every other frame is
registered from the reconstruction's 3D points: the 2D observations of the neighbouring sampled
frames are tracked into it frame by frame with pyramidal Lucas-Kanade (forward from the sampled
frame before, backward from the one after, each step checked forward-backward), and its pose is
solved by RANSAC PnP with the video's estimated intrinsics and refined by Levenberg-Marquardt
("pnp"). A frame with too few tracked points, or whose PnP pose jumps away from the interpolation
of its neighbours, gets the interpolated pose (slerp for R, linear for t; "interpolated"). The
per-frame status is reported next to ``cameras.json``.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial.transform import Rotation, Slerp
from tqdm import tqdm

from .frames import VideoFrames
from .sfm import SfmResult

__all__ = ["register_video", "interpolate_poses"]

_LK = dict(winSize=(21, 21), maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))


def interpolate_poses(known: dict[int, tuple[np.ndarray, np.ndarray]], frames: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Poses at ``frames`` (F,) from known {frame: (R (3, 3), t (3,))}: R (F, 3, 3), t (F, 3).

    Interpolates the camera centre linearly and R by slerp; held constant outside the known range.
    """
    idx = np.array(sorted(known))
    Rk = np.stack([known[i][0] for i in idx])
    Ck = np.stack([-known[i][0].T @ known[i][1] for i in idx])
    q = np.clip(np.asarray(frames, dtype=np.float64), idx[0], idx[-1])
    if len(idx) == 1:
        R = np.repeat(Rk, len(q), axis=0)
        C = np.repeat(Ck, len(q), axis=0)
    else:
        R = Slerp(idx, Rotation.from_matrix(Rk))(q).as_matrix()
        C = np.stack([np.interp(q, idx, Ck[:, j]) for j in range(3)], axis=-1)
    t = -np.einsum("fij,fj->fi", R, C)
    return R, t


def _track(grey: np.ndarray, start: int, stop: int, uv: np.ndarray, ids: np.ndarray, fb_max: float = 1.0
           ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Track points uv (n, 2) of frame ``start`` through the frames towards ``stop`` (exclusive).

    -> {frame: (uv (m, 2), ids (m,))} of the points still tracked at each frame.
    """
    out = {}
    step = 1 if stop > start else -1
    pts = uv.astype(np.float32).reshape(-1, 1, 2)
    cur_ids = ids
    prev = start
    for f in range(start + step, stop, step):
        if len(pts) < 6:
            break
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(grey[prev], grey[f], pts, None, **_LK)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(grey[f], grey[prev], nxt, None, **_LK)
        ok = (st.ravel() == 1) & (st2.ravel() == 1) & (np.linalg.norm((back - pts).reshape(-1, 2), axis=1) < fb_max)
        h, w = grey.shape[1:]
        p = nxt.reshape(-1, 2)
        ok &= (p[:, 0] >= 0) & (p[:, 0] <= w - 1) & (p[:, 1] >= 0) & (p[:, 1] <= h - 1)
        pts, cur_ids = nxt[ok], cur_ids[ok]
        out[f] = (pts.reshape(-1, 2).astype(np.float64), cur_ids)
        prev = f
    return out


def _rot_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra @ Rb.T) - 1) / 2, -1, 1))))


def register_video(video: VideoFrames, sfm: SfmResult, min_points: int = 12, max_px: float = 2.0,
                   max_jump_deg: float = 5.0, progress: bool = True
                   ) -> tuple[np.ndarray, np.ndarray, list[str], list[int]]:
    """Poses of every frame of ``video``: R (N, 3, 3), t (N, 3) (SfM world), status (N,) of
    "sfm" / "pnp" / "interpolated", and the PnP inlier count per frame (0 when not PnP)."""
    name, n = video.name, video.num_frames
    known = sfm.poses[name]
    keys = sorted(known)
    K, dist = sfm.K[name], sfm.dist[name]
    R_int, t_int = interpolate_poses(known, np.arange(n))
    R, t = R_int.copy(), t_int.copy()
    status = ["interpolated"] * n
    inliers = [0] * n
    for k in keys:
        R[k], t[k] = known[k]
        status[k] = "sfm"
    # 2D observations tracked into the frames between (and beyond) the registered sampled frames
    tracked: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    bounds = [-1] + keys + [n]
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a <= 1:
            continue
        for start, stop in ((a, b), (b, a)):
            if start in (-1, n) or (name, start) not in sfm.obs:
                continue
            uv, ids = sfm.obs[(name, start)]
            for f, pair in _track(video.grey, start, stop, uv, ids).items():
                tracked.setdefault(f, []).append(pair)
    ids_all, xyz_all = sfm.point_array()
    lookup = {int(i): j for j, i in enumerate(ids_all)}
    todo = [f for f in range(n) if status[f] != "sfm"]
    for f in tqdm(todo, desc=f"register {name}", unit="frame", disable=not progress, leave=False):
        if f not in tracked:
            continue
        uv = np.concatenate([p[0] for p in tracked[f]])
        ids = np.concatenate([p[1] for p in tracked[f]])
        _, first = np.unique(ids, return_index=True)  # one 2D point per 3D point (forward pass first)
        uv, ids = uv[first], ids[first]
        if len(ids) < min_points:
            continue
        obj = xyz_all[[lookup[int(i)] for i in ids]]
        rvec0 = cv2.Rodrigues(R_int[f])[0]
        tvec0 = t_int[f].reshape(3, 1).copy()
        ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, uv, K, dist, rvec0.copy(), tvec0.copy(), useExtrinsicGuess=True,
                                                 iterationsCount=200, reprojectionError=max_px, confidence=0.999,
                                                 flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok or inl is None or len(inl) < min_points:
            continue
        inl = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], uv[inl], K, dist, rvec, tvec)
        Rf = cv2.Rodrigues(rvec)[0]
        if _rot_deg(Rf, R_int[f]) > max_jump_deg:
            continue
        R[f], t[f] = Rf, tvec.ravel()
        status[f] = "pnp"
        inliers[f] = int(len(inl))
    return R, t, status, inliers
