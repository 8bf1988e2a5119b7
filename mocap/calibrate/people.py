"""Still cameras calibrated from the person: body keypoints as the correspondences.

Structure from motion needs background features seen from two views. Still cameras placed around
a person, as in a lab (pose2sim-single: four views about 90 degrees apart), share few of them: the
SfM of ``mocap calibrate`` finds 0-35 verified matches between such views and cannot join them.
What every view does see is the person. Over a few seconds the 17 COCO keypoints of a moving actor
sweep a volume of space, and a keypoint seen at the same instant by two cameras is one 3D point:
the people-based calibration of Pose2Sim's and EasyMocap's users, done here without a checkerboard.

Model: one pinhole camera per video, the principal point at the image centre, square pixels, no
distortion, one unknown focal length; the cameras are still (one pose each) and synchronized
(``TAKE/sync.json``). Steps:

1. the reference pair (most keypoints seen together): for focal lengths on a grid, the essential
   matrix (RANSAC) and its pose; the focal whose triangulation reprojects best is kept;
2. the other cameras by PnP (RANSAC) on the triangulated keypoints, again over a focal grid;
3. bundle adjustment of every focal length, pose and point (torch, L-BFGS, a pseudo-Huber loss on
   the pixel residuals weighted by the detector's confidence), then again without the residuals
   over 4x their median (left/right swaps of the detector);
4. the world frame: up is the actor's mean direction from the ankles to the hips (the legs: on
   pose2sim-single the trunk leans 21 degrees forward on the treadmill, the legs 6), the ground lies below the
   lowest ankles, the scale makes the actor's nose-to-ankle height :data:`NOSE_ANKLE_FRACTION` of
   the given stature, the origin is under the actor (:func:`mocap.calibrate.world.build_world`).

The global scale and the world's up and origin come from the body, so they are only as good as
the stature given (``--actor-height``) and the actor's posture (upright on average).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import contextlib
import json
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from mocap.errors import CalibrationError, InputError

__all__ = ["PeopleCalibration", "calibrate_from_keypoints", "calibrate_take_people", "triangulate", "people_world",
           "NOSE_ANKLE_FRACTION"]

#: COCO-17 indices used for the world frame
NOSE, L_HIP, R_HIP, L_ANKLE, R_ANKLE = 0, 11, 12, 15, 16
#: nose-to-ankle height over stature, standing (adult anthropometry: nose ~0.92 H, lateral
#: malleolus ~0.04 H)
NOSE_ANKLE_FRACTION = 0.88
#: ankle keypoint height over stature (the ground lies this far below the ankles)
ANKLE_FRACTION = 0.04


@dataclass
class PeopleCalibration:
    """Still cameras in an arbitrary similarity frame (the reference camera at the origin).

    names: camera order; K: {name: (3, 3)} in the keypoints' pixels; R: {name: (3, 3)} and
    t: {name: (3,)} world-to-camera; points: (F, J, 3) the triangulated keypoints (NaN where
    fewer than two cameras saw one); residual_px: {name: median reprojection error of its kept
    observations}; observations: {name: number kept}; report: how it went (focal search, rounds).
    """

    names: list[str]
    K: dict[str, np.ndarray]
    R: dict[str, np.ndarray]
    t: dict[str, np.ndarray]
    points: np.ndarray
    residual_px: dict[str, float]
    observations: dict[str, int]
    report: dict = field(default_factory=dict)


def _intrinsics(f: float, size: tuple[int, int]) -> np.ndarray:
    w, h = size
    return np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])


def triangulate(P: np.ndarray, uv: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted linear (DLT) triangulation of many points at once.

    P: (C, 3, 4) projection matrices; uv: (M, C, 2) pixels; w: (M, C) weights, 0 = not seen.
    -> (M, 3); NaN where fewer than two views have weight.
    """
    M, C = w.shape
    rows = np.concatenate([uv[..., 0:1] * P[None, :, 2] - P[None, :, 0],
                           uv[..., 1:2] * P[None, :, 2] - P[None, :, 1]], axis=1)  # (M, 2C, 4)
    # each row to unit length first (pixels at any depth count alike), then weighted
    scale = np.linalg.norm(rows, axis=-1, keepdims=True)
    A = rows / np.where(scale > 0, scale, 1.0) * np.concatenate([w, w], axis=1)[..., None]
    _, _, Vt = np.linalg.svd(A)
    X = Vt[:, -1]
    out = X[:, :3] / np.where(np.abs(X[:, 3:]) > 1e-12, X[:, 3:], np.nan)
    out[(w > 0).sum(1) < 2] = np.nan
    return out


def _project(K: np.ndarray, R: np.ndarray, t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """X (M, 3) -> pixels (M, 2), depth (M,)."""
    xc = X @ R.T + t
    z = xc[:, 2]
    uv = xc[:, :2] / np.where(np.abs(z) > 1e-9, z, 1e-9)[:, None] * K[0, 0] + K[:2, 2]
    return uv, z


def _pair_from_essential(uv1, uv2, s1, s2, ratios) -> tuple[float, np.ndarray, np.ndarray, float]:
    """Best (focal ratio, R, t, median reprojection px) of two views over a focal grid."""
    best = None
    for r in ratios:
        K1, K2 = _intrinsics(r * max(s1), s1), _intrinsics(r * max(s2), s2)
        n1 = cv2.undistortPoints(uv1.reshape(-1, 1, 2), K1, None).reshape(-1, 2)
        n2 = cv2.undistortPoints(uv2.reshape(-1, 1, 2), K2, None).reshape(-1, 2)
        E, inl = cv2.findEssentialMat(n1, n2, np.eye(3), method=cv2.RANSAC, prob=0.999,
                                      threshold=3.0 / (r * max(s1)))
        if E is None or E.shape != (3, 3):
            continue
        _, R, t, inl2 = cv2.recoverPose(E, n1, n2, np.eye(3), mask=inl)
        P = np.stack([K1 @ np.hstack([np.eye(3), np.zeros((3, 1))]), K2 @ np.hstack([R, t])])
        X = triangulate(P, np.stack([uv1, uv2], 1), np.ones((len(uv1), 2)))
        e1, z1 = _project(K1, np.eye(3), np.zeros(3), X)
        e2, z2 = _project(K2, R, t.ravel(), X)
        err = np.concatenate([np.linalg.norm(e1 - uv1, axis=1), np.linalg.norm(e2 - uv2, axis=1)])
        err = np.where(np.isfinite(err), err, 1e6)
        front = np.concatenate([z1, z2]) > 0
        score = float(np.median(np.where(front, err, 1e6)))
        if best is None or score < best[3]:
            best = (float(r), R, t.ravel(), score)
    if best is None:
        raise CalibrationError("people calibration: no essential matrix between the first two cameras")
    return best


def _pnp(X, uv, size, ratios) -> tuple[float, np.ndarray, np.ndarray, float]:
    """Best (focal ratio, R, t, median px) of one view against 3D points over a focal grid."""
    best = None
    for r in ratios:
        K = _intrinsics(r * max(size), size)
        ok, rvec, tvec, inl = cv2.solvePnPRansac(X.astype(np.float64), uv.astype(np.float64), K, None,
                                                 reprojectionError=8.0, iterationsCount=500,
                                                 flags=cv2.SOLVEPNP_EPNP)
        if not ok:
            continue
        R = cv2.Rodrigues(rvec)[0]
        e, z = _project(K, R, tvec.ravel(), X)
        err = np.where(z > 0, np.linalg.norm(e - uv, axis=1), 1e6)
        score = float(np.median(err))
        if best is None or score < best[3]:
            best = (float(r), R, tvec.ravel(), score)
    if best is None:
        raise CalibrationError("people calibration: PnP failed for a camera")
    return best


def _rodrigues(v: torch.Tensor) -> torch.Tensor:
    """Axis-angle (C, 3) -> rotation matrices (C, 3, 3), smooth at 0."""
    theta2 = (v * v).sum(-1, keepdim=True)
    theta = torch.sqrt(theta2 + 1e-24)
    k = v / theta
    Kx = torch.zeros(v.shape[0], 3, 3, dtype=v.dtype)
    Kx[:, 0, 1], Kx[:, 0, 2] = -k[:, 2], k[:, 1]
    Kx[:, 1, 0], Kx[:, 1, 2] = k[:, 2], -k[:, 0]
    Kx[:, 2, 0], Kx[:, 2, 1] = -k[:, 1], k[:, 0]
    s, c = torch.sin(theta)[..., None], torch.cos(theta)[..., None]
    eye = torch.eye(3, dtype=v.dtype).expand_as(Kx)
    return eye + s * Kx + (1 - c) * Kx @ Kx


@contextlib.contextmanager
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def _bundle_adjust(K, R, t, X, uv, w, sizes, delta_px: float, iterations: int):
    """Refine focals, poses (camera 0 fixed) and points; -> (f (C,), R (C,3,3), t (C,3), X (M,3)).

    uv: (M, C, 2), w: (M, C) weights (0 = not used). The gauge: camera 0 at the origin and the
    distance of camera 1 from it kept at its starting value.
    """
    dt = torch.float64
    C = len(K)
    logf = torch.tensor(np.log([k[0, 0] for k in K]), dtype=dt, requires_grad=True)
    rv0 = np.stack([cv2.Rodrigues(r)[0].ravel() for r in R])
    rv = torch.tensor(rv0[1:], dtype=dt, requires_grad=True)
    tt = torch.tensor(np.stack(t)[1:], dtype=dt, requires_grad=True)
    Xt = torch.tensor(X, dtype=dt, requires_grad=True)
    c = torch.tensor([[(s[0] - 1) / 2.0, (s[1] - 1) / 2.0] for s in sizes], dtype=dt)
    uvt, wt = torch.tensor(uv, dtype=dt), torch.tensor(w, dtype=dt)
    base = float(np.linalg.norm(t[1]))
    opt = torch.optim.LBFGS([logf, rv, tt, Xt], lr=1.0, max_iter=iterations, line_search_fn="strong_wolfe",
                            tolerance_grad=1e-10, tolerance_change=1e-14, history_size=50)

    def poses():
        Rs = torch.cat([torch.eye(3, dtype=dt)[None], _rodrigues(rv)], 0)
        ts = torch.cat([torch.zeros(1, 3, dtype=dt), tt], 0)
        return Rs, ts

    def closure():
        opt.zero_grad()
        Rs, ts = poses()
        xc = torch.einsum("cij,mj->mci", Rs, Xt) + ts[None]  # (M, C, 3)
        z = xc[..., 2].clamp_min(1e-6)
        proj = xc[..., :2] / z[..., None] * torch.exp(logf)[None, :, None] + c[None]
        r2 = ((proj - uvt) ** 2).sum(-1)
        loss = (wt * (torch.sqrt(r2 + delta_px ** 2) - delta_px)).sum() / wt.sum().clamp_min(1.0)
        loss = loss + 10.0 * (tt[0].norm() - base) ** 2
        loss.backward()
        return loss

    with _one_thread():  # tiny tensors: threads only add overhead (and fight a busy machine)
        opt.step(closure)
    with torch.no_grad():
        Rs, ts = poses()
    return (torch.exp(logf).detach().numpy(), Rs.numpy(), ts.numpy(), Xt.detach().numpy())


def _residuals(K, R, t, X, uv, w) -> np.ndarray:
    """(M, C) pixel residuals (inf where unused or behind the camera)."""
    out = np.full(w.shape, np.inf)
    ok = np.isfinite(X).all(1)
    for c in range(len(K)):
        e, z = _project(K[c], R[c], t[c], np.where(ok[:, None], X, 0.0))
        r = np.linalg.norm(e - uv[:, c], axis=1)
        out[:, c] = np.where((w[:, c] > 0) & ok & (z > 0), r, np.inf)
    return out


def _solve(U, W, seen, pair, names, sizes, ratios, iterations):
    """One start: the pair, the other cameras, bundle adjustment. -> (order, K, R, t, X, W kept, report)."""
    a, b = pair
    order = [a, b]
    both = seen[:, a] & seen[:, b]
    r, R2, t2, px = _pair_from_essential(U[both, a], U[both, b], sizes[names[a]], sizes[names[b]], ratios)
    report = {"pair_focal_ratio": r, "pair_median_px": px, "added": {}}
    K = {a: _intrinsics(r * max(sizes[names[a]]), sizes[names[a]]),
         b: _intrinsics(r * max(sizes[names[b]]), sizes[names[b]])}
    Rd = {a: np.eye(3), b: R2}
    td = {a: np.zeros(3), b: t2}

    def points(cams):
        P = np.stack([K[c] @ np.hstack([Rd[c], td[c][:, None]]) for c in cams])
        return triangulate(P, U[:, cams], W[:, cams])

    X = points(order)
    while len(order) < len(names):
        rest = [c for c in range(len(names)) if c not in order]
        ok = np.isfinite(X).all(1)
        c = max(rest, key=lambda c: int((ok & seen[:, c]).sum()))
        use = ok & seen[:, c]
        if use.sum() < 12:
            raise CalibrationError(f"people calibration: camera '{names[c]}' sees too few of the "
                                   f"triangulated keypoints ({int(use.sum())}; need 12)")
        rc, Rc, tc, pxc = _pnp(X[use], U[use, c], sizes[names[c]], ratios)
        K[c], Rd[c], td[c] = _intrinsics(rc * max(sizes[names[c]]), sizes[names[c]]), Rc, tc
        report["added"][names[c]] = {"focal_ratio": rc, "median_px": pxc, "points": int(use.sum())}
        order.append(c)
        X = points(order)

    # bundle adjustment over every camera (the reference first), then again without the outliers
    Ks, Rs, ts = [K[c] for c in order], [Rd[c] for c in order], [td[c] for c in order]
    Uo, Wo = U[:, order], W[:, order].copy()
    so = [sizes[names[c]] for c in order]
    Wo[~np.isfinite(X).all(1)] = 0.0
    X0 = np.where(np.isfinite(X), X, 0.0)
    delta = 0.004 * max(max(s) for s in so)
    rounds = []
    for _round in range(2):
        f, Ra, ta, X0 = _bundle_adjust(Ks, Rs, ts, X0, Uo, Wo, so, delta, iterations)
        Ks = [_intrinsics(fc, s) for fc, s in zip(f, so)]
        Rs, ts = list(Ra), list(ta)
        res = _residuals(Ks, Rs, ts, X0, Uo, Wo)
        med = float(np.median(res[np.isfinite(res)]))
        rounds.append({"median_px": med, "kept": int((Wo > 0).sum())})
        Wo = np.where(res <= max(4.0 * med, 2.0), Wo, 0.0)
        Wo[(Wo > 0).sum(1) < 2] = 0.0
    report["rounds"] = rounds
    return order, Ks, Rs, ts, X0, Wo, report


def calibrate_from_keypoints(uv: dict[str, np.ndarray], conf: dict[str, np.ndarray],
                             sizes: dict[str, tuple[int, int]], min_confidence: float = 0.5,
                             focal_ratios: np.ndarray | None = None, starts: tuple[float, ...] = (0.5, 0.7, 0.9, 1.2, 1.6),
                             iterations: int = 300) -> PeopleCalibration:
    """Still cameras from synchronized body keypoints (see the module docstring).

    uv: {name: (F, J, 2)} pixels of the same F instants in every camera; conf: {name: (F, J)};
    sizes: {name: (width, height)} of the images the keypoints are in. The focal length is weakly
    determined when the actor stays in a small volume (focal against distance), so the solve
    starts from the focal grid ``focal_ratios`` (focal / larger image side) and from each of
    ``starts``, and keeps the solution with the lowest median residual over all observations.
    """
    names = list(uv)
    if len(names) < 2:
        raise CalibrationError("people calibration needs at least two cameras")
    F, J = next(iter(conf.values())).shape
    for n in names:
        if uv[n].shape != (F, J, 2) or conf[n].shape != (F, J):
            raise CalibrationError(f"people calibration: camera '{n}' has keypoints {uv[n].shape}, "
                                   f"expected ({F}, {J}, 2) like the others (same frames in every camera)")
    ratios = np.geomspace(0.4, 3.0, 36) if focal_ratios is None else np.asarray(focal_ratios)
    U = np.stack([uv[n] for n in names], 2).reshape(F * J, len(names), 2).astype(np.float64)
    W = np.stack([conf[n] for n in names], 2).reshape(F * J, len(names)).astype(np.float64)
    W = np.where(W >= min_confidence, W, 0.0)
    seen = W > 0
    co = seen.T.astype(int) @ seen.astype(int)
    np.fill_diagonal(co, 0)
    a, b = np.unravel_index(np.argmax(co), co.shape)
    if co[a, b] < 30:
        raise CalibrationError(f"people calibration: the cameras see too few keypoints together "
                               f"(best pair {names[a]}/{names[b]}: {co[a, b]}; need 30)")
    best, tried = None, []
    for grid in [ratios] + [np.array([r]) for r in starts]:
        try:
            order, Ks, Rs, ts, X0, Wo, rep = _solve(U, W, seen, (a, b), names, sizes, grid, iterations)
        except CalibrationError as e:
            tried.append({"start": grid.tolist() if len(grid) == 1 else "grid", "failed": str(e)})
            continue
        res_all = _residuals(Ks, Rs, ts, X0, U[:, order], W[:, order])
        score = float(np.median(res_all[np.isfinite(res_all)]))
        tried.append({"start": float(grid[0]) if len(grid) == 1 else "grid", "median_px_all": score,
                      "focal_ratios": [float(k[0, 0] / max(sizes[names[c]])) for k, c in zip(Ks, order)]})
        if best is None or score < best[0]:
            best = (score, order, Ks, Rs, ts, X0, Wo, rep)
    if best is None:
        raise CalibrationError(f"people calibration failed from every start: {tried[-1]['failed']}")
    _, order, Ks, Rs, ts, X0, Wo, report = best
    report.update(reference_pair=[names[a], names[b]], pair_points=int(co[a, b]), starts=tried)
    Uo = U[:, order]
    res = _residuals(Ks, Rs, ts, X0, Uo, Wo)
    Xf = np.where(((Wo > 0).sum(1) >= 2)[:, None], X0, np.nan).reshape(F, J, 3)
    back = {c: i for i, c in enumerate(order)}
    return PeopleCalibration(
        names=names,
        K={n: Ks[back[i]] for i, n in enumerate(names)},
        R={n: Rs[back[i]] for i, n in enumerate(names)},
        t={n: ts[back[i]] for i, n in enumerate(names)},
        points=Xf,
        residual_px={n: float(np.median(res[:, back[i]][np.isfinite(res[:, back[i]])]))
                     for i, n in enumerate(names)},
        observations={n: int((Wo[:, back[i]] > 0).sum()) for i, n in enumerate(names)},
        report=report,
    )


def people_world(cal: PeopleCalibration, actor_height: float):
    """The similarity to the metric, z-up world from the actor's body (see the module docstring).

    -> :class:`mocap.calibrate.world.Similarity` (its ``notes`` say what was measured).
    """
    from .world import build_world

    X = cal.points
    ank = X[:, [L_ANKLE, R_ANKLE]]
    hip = X[:, [L_HIP, R_HIP]]
    full = np.isfinite(ank).all((1, 2)) & np.isfinite(hip).all((1, 2))
    if full.sum() < 3:
        raise CalibrationError(f"people calibration: the actor's ankles and hips are triangulated in only "
                               f"{int(full.sum())} frames; need 3 for the up direction")
    axis = (hip[full].mean(1) - ank[full].mean(1))
    up = axis.mean(0)
    up /= np.linalg.norm(up)
    nose_ok = full & np.isfinite(X[:, NOSE]).all(1)
    if nose_ok.sum() < 3:
        raise CalibrationError("people calibration: the nose is triangulated in fewer than 3 frames; cannot "
                               "measure the actor's height")
    low = np.nanmin(ank[nose_ok] @ up, axis=1)  # (M,) lower ankle along up
    nose_h = X[nose_ok, NOSE] @ up - low
    statures = nose_h / NOSE_ANKLE_FRACTION
    stature = float(np.median(statures))
    ground = float(np.percentile(np.nanmin(ank[full] @ up, axis=1), 5)) - ANKLE_FRACTION * stature
    nrm, d0 = up, -ground
    feet = ank[full].mean(1)
    feet = feet - ((feet @ nrm) + d0)[:, None] * nrm
    R_all = np.stack([cal.R[n] for n in cal.names])
    t_all = np.stack([cal.t[n] for n in cal.names])
    sim = build_world(np.zeros((0, 3)), R_all, t_all, heights=statures, feet=feet, actor_height=actor_height,
                      scale_pair=None, plane=(nrm, d0))
    sim.notes.update(up_from="actor ankle-to-hip direction", ground_from="lowest ankles",
                     frames=int(full.sum()), nose_ankle_fraction=NOSE_ANKLE_FRACTION)
    return sim


def _read_frames(path: Path, frames: list[int], width: int) -> tuple[dict[int, np.ndarray], tuple[int, int], float]:
    """RGB frames {index: (h, w, 3) uint8} at working width, the video's (W, H) and fps."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"cannot read video: {path}")
    W, H = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
    scale = min(1.0, width / W) if W > 0 else 1.0
    size = (max(1, round(W * scale)), max(1, round(H * scale)))
    want, out, i = set(frames), {}, 0
    last = max(frames)
    while i <= last:
        ok, bgr = cap.read()
        if not ok:
            break
        if i in want:
            if scale != 1.0:
                bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
            out[i] = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        i += 1
    cap.release()
    if not out:
        raise InputError(f"video has no readable frames: {path}")
    return out, (W, H), fps


def detect_keypoints(videos: dict[str, Path], offsets: dict[str, int], timeline: list[int], width: int,
                     progress: bool = True):
    """MediaPipe COCO-17 keypoints of every video at the timeline frames, at working width.

    -> uv {name: (T, 17, 2)}, conf {name: (T, 17)}, working sizes {name: (w, h)}, video sizes
    {name: (W, H)}, fps {name: float}.
    """
    from tqdm import tqdm

    from mocap.init.keypoints import KeypointDetector

    uv, conf, sizes, full, fps = {}, {}, {}, {}, {}
    with KeypointDetector(segmentation=False) as det:
        for n, p in videos.items():
            frames, full[n], fps[n] = _read_frames(p, [t + offsets[n] for t in timeline], width)
            u = np.zeros((len(timeline), 17, 2), np.float32)
            c = np.zeros((len(timeline), 17), np.float32)
            for k, t in enumerate(tqdm(timeline, desc=f"keypoints {n}", disable=not progress, leave=False)):
                im = frames.get(t + offsets[n])
                if im is not None:
                    u[k], c[k], _ = det.detect(im)
            uv[n], conf[n] = u, c
            sizes[n] = (next(iter(frames.values())).shape[1], next(iter(frames.values())).shape[0])
    return uv, conf, sizes, full, fps


def calibrate_take_people(take: str | Path, out: str | Path | None = None, *, every: int | None = None,
                          max_frames: int = 100, width: int = 540, actor_height: float | None = None,
                          cameras: list[str] | None = None, min_confidence: float = 0.5,
                          progress: bool = True):
    """Calibrate the still cameras of ``take`` from the actor's keypoints; write ``cameras.json``.

    Timeline frame t of camera NAME is video frame ``t + offsets[NAME]`` (``TAKE/sync.json``, else
    0): the keypoints of one timeline frame are one instant. ``every``: use every k-th timeline
    frame (default: ``max_frames`` spread evenly). -> (CameraSet, report dict).
    """
    from mocap.cameras import Camera, CameraSet, write_cameras_json
    from mocap.take import _read_offsets

    from .frames import find_videos
    from .pipeline import REPORT_NAME, CalibrateOptions

    t0 = time.perf_counter()
    take = Path(take)
    out = Path(out) if out is not None else take / "cameras.json"
    if width < 64:
        raise InputError(f"--width must be >= 64 pixels, got {width}")
    if actor_height is not None and not 0.5 <= actor_height <= 2.6:
        raise InputError(f"--actor-height must be in metres (0.5 to 2.6), got {actor_height}")
    videos = find_videos(take)
    if cameras:
        missing = [c for c in cameras if c not in videos]
        if missing:
            raise InputError(f"camera '{missing[0]}' not in take (cameras: {', '.join(videos)})")
        videos = {c: videos[c] for c in cameras}
    offsets = _read_offsets(take, list(videos))
    counts = {}
    for n, p in videos.items():
        cap = cv2.VideoCapture(str(p))
        if not cap.isOpened():
            raise InputError(f"cannot read video: {p}")
        counts[n] = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) - offsets[n]
        cap.release()
    length = min(counts.values())
    if length < 2:
        raise InputError(f"the synchronized videos share only {length} frame(s)")
    timeline = (list(range(0, length, every)) if every else
                sorted({int(round(x)) for x in np.linspace(0, length - 1, min(max_frames, length))}))
    uv, conf, sizes, full, fps = detect_keypoints(videos, offsets, timeline, width, progress)
    t_detect = time.perf_counter() - t0
    cal = calibrate_from_keypoints(uv, conf, sizes, min_confidence=min_confidence)
    height = actor_height if actor_height is not None else CalibrateOptions.DEFAULT_ACTOR_HEIGHT
    sim = people_world(cal, height)
    if actor_height is None:
        sim.notes["actor_height_assumed"] = True
    cams = []
    for n in cal.names:
        Rw, tw = sim.apply_poses(cal.R[n], cal.t[n])
        work = Camera(name=n, width=sizes[n][0], height=sizes[n][1], fps=fps[n], K=cal.K[n], dist=None, R=Rw, t=tw)
        cams.append(work.resized(*full[n]) if full[n] != sizes[n] else work)
    rig = CameraSet(cams, up=(0.0, 0.0, 1.0))
    write_cameras_json(out, rig)
    report = {
        "method": "people: still cameras from the actor's body keypoints (MediaPipe) seen at the same instants; "
                  "focal grid + essential matrix / PnP, then bundle adjustment; up, ground and scale from the body",
        "options": {"every": every, "max_frames": max_frames, "width": width, "actor_height": actor_height,
                    "min_confidence": min_confidence, "cameras": list(videos)},
        "timeline_frames": len(timeline),
        "offsets": offsets,
        "cameras": {n: {"focal_px_working": float(cal.K[n][0, 0]), "working_size": list(sizes[n]),
                        "median_reprojection_px": cal.residual_px[n], "observations": cal.observations[n]}
                    for n in cal.names},
        "solve": cal.report,
        "world": {**sim.notes, "scale_m_per_unit": sim.s,
                  "axes": "z up along the actor (ground at z = 0), +y the cameras' mean horizontal viewing "
                          "direction, origin on the ground under the actor"},
        "seconds": {"keypoints": t_detect, "total": time.perf_counter() - t0},
    }
    (out.parent / REPORT_NAME).write_text(json.dumps(report, indent=1, default=float) + "\n", encoding="utf-8")
    return rig, report
