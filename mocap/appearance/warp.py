"""As-similar-as-possible (content-preserving) warp of a key frame's background grid to frame t.

The handheld cameras move, so a key frame's background model is moved onto the current frame
before use: feature matches between the two frames, on the background only (the character's
region masked off in both), drive a warp of the grid's vertices solved as a sparse linear least
squares problem with three terms:

* data: every match's barycentric combination of its source triangle's warped vertices must land
  on the target point;
* similarity (shape preservation): each triangle keeps its shape up to a similarity; the reference
  shape is the grid after a global RANSAC homography pre-warp, so a pure homography (a rotating
  camera, or a planar background) is reproduced exactly;
* a weak prior toward the pre-warp, which holds vertices far from any feature in place.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import cv2
import numpy as np
import scipy.sparse as sp
import torch
from scipy.sparse.linalg import spsolve

from mocap.appearance.background import BackgroundModel
from mocap.appearance.images import as_image, as_mask, cfg_field, to_uint8
from mocap.errors import ConfigError, InputError

__all__ = [
    "WarpConfig",
    "WarpResult",
    "asap_warp",
    "locate_in_grid",
    "match_background_features",
    "warp_background_grid",
]


@dataclasses.dataclass
class WarpConfig:
    """Background warping (paper section 3.2, after Liu et al.'s content-preserving warps)."""

    features: str = cfg_field("sift", "feature detector: 'sift', 'orb' or 'klt' (corners + pyramidal LK)", "chosen")
    max_features: int = cfg_field(3000, "features detected per frame", "chosen")
    ratio: float = cfg_field(0.8, "Lowe ratio test for descriptor matches", "chosen")
    ransac_threshold: float = cfg_field(3.0, "RANSAC reprojection threshold of the homography, pixels", "chosen")
    similarity_weight: float = cfg_field(0.5, "weight of the shape-preservation term per triangle corner", "chosen")
    prior_weight: float = cfg_field(0.05, "weight pulling each vertex toward the homography pre-warp", "chosen")
    min_matches: int = cfg_field(8, "fewer inlier matches: no warp (identity), flagged in the result", "chosen")
    max_planes: int = cfg_field(3, "sequential RANSAC homographies whose inliers are kept (parallax)", "chosen")
    mask_dilate: int = cfg_field(7, "pixels the character masks grow by before feature detection", "chosen")

    def check(self) -> "WarpConfig":
        if self.features not in ("sift", "orb", "klt"):
            raise ConfigError(f"warp features must be 'sift', 'orb' or 'klt', got {self.features!r}")
        if self.similarity_weight < 0 or self.prior_weight <= 0:
            raise ConfigError("warp similarity_weight must be >= 0 and prior_weight > 0")
        if not 0 < self.ratio <= 1:
            raise ConfigError(f"warp ratio must be in (0, 1], got {self.ratio}")
        if self.max_planes < 1:
            raise ConfigError(f"warp max_planes must be >= 1, got {self.max_planes}")
        if self.min_matches < 4:
            raise ConfigError(f"warp min_matches must be >= 4 (a homography), got {self.min_matches}")
        return self


class WarpResult(NamedTuple):
    """verts (Nv, 2) float64 warped grid in frame t; homography (3, 3) float64 key -> t;
    n_matches / n_inliers: feature matches before / after RANSAC; warped: False when too few
    matches left the grid unwarped."""

    verts: torch.Tensor
    homography: torch.Tensor
    n_matches: int
    n_inliers: int
    warped: bool


def _gray(image: torch.Tensor) -> np.ndarray:
    return cv2.cvtColor(to_uint8(image), cv2.COLOR_RGB2GRAY)


def _allowed(mask: torch.Tensor, grow: int) -> np.ndarray:
    """uint8 detection mask: 255 off the (grown) character."""
    m = mask.numpy().astype(np.uint8)
    if grow > 0:
        m = cv2.dilate(m, np.ones((2 * grow + 1, 2 * grow + 1), np.uint8))
    return np.where(m > 0, 0, 255).astype(np.uint8)


def match_background_features(
    src_image, dst_image, src_mask=None, dst_mask=None, config: WarpConfig | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, int]:
    """Background feature correspondences from the key frame (src) to the current frame (dst).

    Images (H, W, 3) in [0, 1]; masks (H, W) bool, True on the character (excluded). Returns the
    RANSAC inliers ``src_pts (M, 2)``, ``dst_pts (M, 2)`` float64 (of up to ``max_planes``
    sequential homographies), the dominant homography (3, 3) and the number of matches before
    RANSAC. Too few matches give empty point sets and the identity.
    """
    cfg = (config or WarpConfig()).check()
    src, dst = as_image(src_image, "src_image"), as_image(dst_image, "dst_image")
    if src.shape != dst.shape:
        raise InputError(f"key and current frames differ in size: {tuple(src.shape)} vs {tuple(dst.shape)}")
    shape = tuple(src.shape[:2])
    ms = _allowed(as_mask(src_mask, shape, "src_mask"), cfg.mask_dilate)
    md = _allowed(as_mask(dst_mask, shape, "dst_mask"), cfg.mask_dilate)
    gs, gd = _gray(src), _gray(dst)
    p_src = np.zeros((0, 2)), np.zeros((0, 2))
    if cfg.features == "klt":
        corners = cv2.goodFeaturesToTrack(gs, cfg.max_features, 0.005, 5, mask=ms)
        if corners is not None:
            nxt, st, _ = cv2.calcOpticalFlowPyrLK(gs, gd, corners, None, winSize=(21, 21), maxLevel=4)
            back, st2, _ = cv2.calcOpticalFlowPyrLK(gd, gs, nxt, None, winSize=(21, 21), maxLevel=4)
            # Forward-backward check, and the target must be on the current frame's background.
            ok = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(back - corners, axis=-1)[:, 0] < 1.0)
            a, b = corners[:, 0].astype(np.float64), nxt[:, 0].astype(np.float64)
            inside = (b[:, 0] >= 0) & (b[:, 1] >= 0) & (b[:, 0] < shape[1]) & (b[:, 1] < shape[0])
            bi = np.clip(np.round(b).astype(int), 0, [shape[1] - 1, shape[0] - 1])
            ok &= inside & (md[bi[:, 1], bi[:, 0]] > 0)
            p_src = a[ok], b[ok]
    else:
        det = cv2.SIFT_create(cfg.max_features) if cfg.features == "sift" else cv2.ORB_create(cfg.max_features)
        ks, ds = det.detectAndCompute(gs, ms)
        kd, dd = det.detectAndCompute(gd, md)
        if ds is not None and dd is not None and len(ks) >= 2 and len(kd) >= 2:
            norm = cv2.NORM_L2 if cfg.features == "sift" else cv2.NORM_HAMMING
            knn = cv2.BFMatcher(norm).knnMatch(ds, dd, k=2)
            good = [m[0] for m in knn if len(m) == 2 and m[0].distance < cfg.ratio * m[1].distance]
            if good:
                a = np.array([ks[m.queryIdx].pt for m in good], np.float64)
                b = np.array([kd[m.trainIdx].pt for m in good], np.float64)
                p_src = a, b
    a, b = p_src
    n_matches = len(a)
    hom = np.eye(3)
    keep = np.zeros(n_matches, dtype=bool)
    # Sequential RANSAC: the dominant plane gives the pre-warp homography; further planes (a wall
    # behind the ground, parallax) add their inliers, so the mesh warp can follow them too.
    for plane in range(cfg.max_planes):
        rest = np.flatnonzero(~keep)
        if len(rest) < cfg.min_matches:
            break
        h, inl = cv2.findHomography(a[rest], b[rest], cv2.RANSAC, cfg.ransac_threshold, maxIters=4000, confidence=0.999)
        if h is None or inl is None or int(inl.sum()) < cfg.min_matches:
            break
        keep[rest[inl[:, 0] > 0]] = True
        if plane == 0:
            hom = h
    if keep.sum() >= cfg.min_matches:
        return torch.from_numpy(a[keep]), torch.from_numpy(b[keep]), torch.from_numpy(hom), n_matches
    empty = torch.zeros((0, 2), dtype=torch.float64)
    return empty, empty.clone(), torch.from_numpy(np.eye(3)), n_matches


def locate_in_grid(
    points: torch.Tensor, cells: tuple[int, int], size: tuple[int, int]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Triangle (M,) long and barycentric weights (M, 3) of points (M, 2) in the uniform grid of
    :func:`~mocap.appearance.background.make_grid` (points outside are clamped to the border cell)."""
    cols, rows = cells
    h, w = size
    p = points.double()
    gx = (p[:, 0] + 0.5) / w * cols
    gy = (p[:, 1] + 0.5) / h * rows
    i = gx.floor().clamp(0, cols - 1)
    j = gy.floor().clamp(0, rows - 1)
    fx, fy = gx - i, gy - j
    upper = fx >= fy
    tri = 2 * (j.long() * cols + i.long()) + (~upper).long()
    # Upper (v00, v10, v11): p = v00 + fx (v10 - v00) + fy (v11 - v10);  lower (v00, v11, v01).
    w_up = torch.stack([1 - fx, fx - fy, fy], 1)
    w_lo = torch.stack([1 - fy, fx, fy - fx], 1)
    return tri, torch.where(upper.unsqueeze(1), w_up, w_lo)


def _apply_h(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    q = np.c_[pts, np.ones(len(pts))] @ h.T
    return q[:, :2] / q[:, 2:3]


def asap_warp(
    verts: torch.Tensor,
    tris: torch.Tensor,
    cells: tuple[int, int],
    size: tuple[int, int],
    src_pts: torch.Tensor,
    dst_pts: torch.Tensor,
    homography: torch.Tensor | None = None,
    config: WarpConfig | None = None,
) -> torch.Tensor:
    """Warped grid vertices (Nv, 2) float64 from matches ``src_pts -> dst_pts`` (M, 2).

    ``verts``/``tris``/``cells``/``size``: the uniform grid of the key frame. ``homography``
    (3, 3) key -> current gives the pre-warp and the reference shapes (identity if None).
    Unknowns are the 2 Nv vertex coordinates, ordered [x_0 .. x_(Nv-1), y_0 .. y_(Nv-1)].
    """
    cfg = (config or WarpConfig()).check()
    v = verts.double().numpy()
    nv = len(v)
    t = tris.numpy()
    hmat = np.eye(3) if homography is None else homography.double().numpy()
    pre = _apply_h(hmat, v)
    if not np.isfinite(pre).all():
        raise InputError("homography pre-warp sends grid vertices to infinity")
    rows, cols, vals, rhs = [], [], [], []
    r = 0

    def add(rr, cc, vv, bb):
        nonlocal r
        rows.append(rr + r)
        cols.append(cc)
        vals.append(vv)
        rhs.append(bb)
        r += len(bb)

    # Data term: sum_k w_k V'_(tri k) = q, for x and y separately.
    m = len(src_pts)
    if m:
        tri, bw = locate_in_grid(src_pts, cells, size)
        corner = t[tri.numpy()]  # (M, 3)
        bw = bw.numpy()
        q = dst_pts.double().numpy()
        rr = np.repeat(np.arange(m), 3)
        add(rr, corner.reshape(-1), bw.reshape(-1), q[:, 0])
        add(rr, corner.reshape(-1) + nv, bw.reshape(-1), q[:, 1])
    # Similarity term: V1 = V2 + u (V3 - V2) + v R90 (V3 - V2), (u, v) from the pre-warped shape,
    # for each of the three corners of every triangle. R90 (dx, dy) = (dy, -dx).
    s = np.sqrt(cfg.similarity_weight)
    if s > 0:
        for rot in range(3):
            i1, i2, i3 = t[:, rot], t[:, (rot + 1) % 3], t[:, (rot + 2) % 3]
            d = pre[i3] - pre[i2]
            wv = pre[i1] - pre[i2]
            dd = (d * d).sum(1)
            u = (wv * d).sum(1) / dd
            vv = (wv[:, 0] * d[:, 1] - wv[:, 1] * d[:, 0]) / dd
            n = len(t)
            rr = np.repeat(np.arange(n), 5)
            # residual_x = x1 - x2 - u (x3 - x2) - v (y3 - y2)
            cx = np.stack([i1, i2, i3, i3 + nv, i2 + nv], 1).reshape(-1)
            kx = np.stack([np.ones(n), u - 1, -u, -vv, vv], 1).reshape(-1) * s
            add(rr, cx, kx, np.zeros(n))
            # residual_y = y1 - y2 - u (y3 - y2) + v (x3 - x2)
            cy = np.stack([i1 + nv, i2 + nv, i3 + nv, i3, i2], 1).reshape(-1)
            ky = np.stack([np.ones(n), u - 1, -u, vv, -vv], 1).reshape(-1) * s
            add(rr, cy, ky, np.zeros(n))
    # Prior toward the pre-warp: regularizes vertices no match constrains.
    p = np.sqrt(cfg.prior_weight)
    idx = np.arange(2 * nv)
    add(idx, idx, np.full(2 * nv, p), p * np.r_[pre[:, 0], pre[:, 1]])
    a = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, 2 * nv))
    b = np.concatenate(rhs)
    x = spsolve((a.T @ a).tocsc(), a.T @ b)
    if not np.isfinite(x).all():
        raise InputError("background warp least squares produced non-finite vertices")
    return torch.from_numpy(np.stack([x[:nv], x[nv:]], 1))


def warp_background_grid(
    model: BackgroundModel,
    key_image,
    frame_image,
    key_mask=None,
    frame_mask=None,
    config: WarpConfig | None = None,
) -> WarpResult:
    """Warp a key frame's background grid onto the current frame.

    key_image / frame_image (H, W, 3) in [0, 1]; key_mask: the character in the key frame (its
    registered silhouette); frame_mask: where the character may be in the current frame (e.g. the
    tracker's predicted rectangle). Both masks exclude features. Too few matches: identity grid,
    ``warped=False``.
    """
    cfg = (config or WarpConfig()).check()
    img = as_image(key_image, "key_image")
    if tuple(img.shape[:2]) != tuple(model.size):
        raise InputError(f"key_image is {tuple(img.shape[:2])} but the background model was fitted on {model.size}")
    src, dst, hom, n_matches = match_background_features(img, frame_image, key_mask, frame_mask, cfg)
    if len(src) < cfg.min_matches:
        return WarpResult(model.verts.clone(), torch.eye(3, dtype=torch.float64), n_matches, len(src), False)
    verts = asap_warp(model.verts, model.tris, model.cells, model.size, src, dst, hom, cfg)
    return WarpResult(verts, hom, n_matches, len(src), True)
