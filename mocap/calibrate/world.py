"""The world frame of a calibration: up from the ground, metric scale, origin near the actor.

* Up: a RANSAC plane through the reconstructed points whose normal is within ``max_tilt`` of the
  cameras' mean up direction (a phone filming a person is held about upright, so the image's -y
  axis is roughly the world's up; this rules out the walls), refined by least squares on its
  inliers. World z is its normal, pointing to the side of the cameras; the ground is z = 0.
* Scale: ``--scale-distance A,B=M`` (the distance between the centres of camera A and camera B at
  the given video frames, e.g. ``cam1:0,cam2:0=1.2``), or the actor's height (``--actor-height``):
  in each sampled frame where the segmenter saw the whole person, the foot pixel's ray meets the
  ground at P, and the height is where the vertical through P passes closest to the head-top
  pixel's ray (single-view metrology on the known ground plane); the median over frames is
  matched to the given height.
* Origin: the median of the actor's foot points, else the point nearest to all optical axes (the
  operators aim at the actor), dropped onto the ground. Axes: +y is the cameras' mean horizontal
  viewing direction, x = y x z.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import cv2
import numpy as np

from mocap.errors import CalibrationError, InputError

__all__ = ["Similarity", "ground_plane", "parse_scale_distance", "actor_heights", "build_world"]


@dataclass
class Similarity:
    """x_new = s Q x_old + o: Q (3, 3) rotation, s > 0, o (3,)."""

    Q: np.ndarray
    s: float
    o: np.ndarray
    notes: dict = field(default_factory=dict)

    def apply_points(self, X: np.ndarray) -> np.ndarray:
        """X (..., 3) -> (..., 3)."""
        return self.s * X @ self.Q.T + self.o

    def apply_poses(self, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-to-camera R (..., 3, 3), t (..., 3) in the old world -> in the new one."""
        Rn = R @ self.Q.T
        tn = self.s * t - np.einsum("...ij,j->...i", Rn, self.o)
        return Rn, tn


def centres(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Camera centres (..., 3) of world-to-camera poses R (..., 3, 3), t (..., 3)."""
    return -np.einsum("...ji,...j->...i", R, t)


def ground_plane(points: np.ndarray, up_prior: np.ndarray, cams: np.ndarray, threshold: float,
                 max_tilt_deg: float = 35.0, iterations: int = 2000, seed: int = 0) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC ground plane -> (unit normal n (3,) towards the cameras, d, inlier mask (P,)), n.x + d = 0.

    points (P, 3); up_prior (3,) unit; cams (C, 3) camera centres; threshold: inlier distance.
    """
    if len(points) < 10:
        raise CalibrationError(f"only {len(points)} reconstructed points: too few to find the ground plane")
    rng = np.random.default_rng(seed)
    cos_tilt = np.cos(np.radians(max_tilt_deg))
    best, best_count = None, 0
    for _ in range(iterations):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        nrm = np.cross(b - a, c - a)
        ln = np.linalg.norm(nrm)
        if ln < 1e-12:
            continue
        nrm /= ln
        if nrm @ up_prior < 0:
            nrm = -nrm
        if nrm @ up_prior < cos_tilt:
            continue
        d = -nrm @ a
        if np.median(cams @ nrm + d) <= 0:  # the cameras must stand above the ground
            continue
        count = int((np.abs(points @ nrm + d) < threshold).sum())
        if count > best_count:
            best, best_count = (nrm, d), count
    if best is None or best_count < 10:
        raise CalibrationError("no ground plane found among the reconstructed points (is the ground in view?)")
    nrm, d = best
    for _ in range(3):  # least squares on the inliers
        inl = np.abs(points @ nrm + d) < threshold
        P = points[inl]
        m = P.mean(0)
        nrm_new = np.linalg.svd(P - m)[2][-1]
        nrm = nrm_new if nrm_new @ nrm > 0 else -nrm_new
        d = -nrm @ m
    inl = np.abs(points @ nrm + d) < threshold
    return nrm, float(d), inl


_SCALE_RE = re.compile(r"^\s*([^:,=\s]+):(\d+)\s*,\s*([^:,=\s]+):(\d+)\s*=\s*([0-9.eE+-]+)\s*$")


def parse_scale_distance(text: str) -> tuple[tuple[str, int], tuple[str, int], float]:
    """'cam1:0,cam2:0=1.2' -> (('cam1', 0), ('cam2', 0), 1.2)."""
    m = _SCALE_RE.match(text or "")
    if not m:
        raise InputError(f"--scale-distance must look like NAME:FRAME,NAME:FRAME=METRES (e.g. cam1:0,cam2:0=1.2), got {text!r}")
    dist = float(m.group(5))
    if not np.isfinite(dist) or dist <= 0:
        raise InputError(f"--scale-distance: the distance must be a positive number of metres, got {m.group(5)}")
    return (m.group(1), int(m.group(2))), (m.group(3), int(m.group(4))), dist


def _ray(K, dist, R, t, uv) -> tuple[np.ndarray, np.ndarray]:
    """Centre (3,) and unit direction (3,) in the world of pixel uv (2,)."""
    xn = cv2.undistortPoints(np.asarray(uv, np.float64).reshape(1, 1, 2), K, dist).reshape(2)
    d = R.T @ np.array([xn[0], xn[1], 1.0])
    return -R.T @ t, d / np.linalg.norm(d)


def actor_heights(observations, K: dict, dist: dict, poses: dict, n: np.ndarray, d0: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Heights (M,) and foot points (M, 3) of the actor, in the model's units, from person observations.

    observations: {(name, frame): PersonObservation}; K, dist: per camera (working pixels);
    poses: {name: {frame: (R, t)}}; ground n.x + d0 = 0.
    """
    hs, feet = [], []
    for (name, f), ob in observations.items():
        if ob.head is None or ob.foot is None or f not in poses.get(name, {}):
            continue
        R, t = poses[name][f]
        C, df = _ray(K[name], dist[name], R, t, ob.foot)
        den = n @ df
        if den >= -1e-6:  # the foot ray must go down to the ground
            continue
        lam = -(n @ C + d0) / den
        P = C + lam * df
        _, dh = _ray(K[name], dist[name], R, t, ob.head)
        # closest points of the vertical P + h n and the head ray C + mu dh
        A = np.stack([n, -dh], axis=1)
        (h, _mu), *_ = np.linalg.lstsq(A, C - P, rcond=None)
        if h > 0:
            hs.append(h)
            feet.append(P)
    return np.asarray(hs), np.asarray(feet).reshape(-1, 3)


def axes_convergence(Cs: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """The point (3,) nearest (least squares) to the lines Cs (M, 3) + mu dirs (M, 3)."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for c, d in zip(Cs, dirs):
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c
    return np.linalg.lstsq(A, b, rcond=None)[0]


def build_world(points: np.ndarray, R_all: np.ndarray, t_all: np.ndarray, *, heights: np.ndarray | None,
                feet: np.ndarray | None, actor_height: float | None, scale_pair: tuple[np.ndarray, np.ndarray, float] | None,
                plane: tuple[np.ndarray, float]) -> Similarity:
    """The similarity from the SfM world to the metric world (see the module docstring).

    points (P, 3); R_all (F, 3, 3), t_all (F, 3): poses of all registered frames; plane (n, d);
    heights (M,), feet (M, 3) from :func:`actor_heights`; scale_pair (centre A (3,), centre B (3,),
    metres) for ``--scale-distance``. Exactly one of actor_height / scale_pair is used (the pair first).
    """
    nrm, d0 = plane
    C = centres(R_all, t_all)
    notes: dict = {}
    if scale_pair is not None:
        a, b, metres = scale_pair
        length = float(np.linalg.norm(a - b))
        if length < 1e-9:
            raise CalibrationError("--scale-distance: the two camera centres coincide in the reconstruction")
        s = metres / length
        notes["scale_from"] = "scale-distance"
    else:
        if heights is None or len(heights) < 3:
            raise CalibrationError(
                f"cannot measure the actor's height ({0 if heights is None else len(heights)} frames with the whole "
                "person seen; needs the segmenter, --mask segmenter); give --scale-distance instead"
            )
        s = float(actor_height) / float(np.median(heights))
        notes.update(scale_from="actor-height", actor_height_m=float(actor_height), height_frames=int(len(heights)),
                     height_spread_pct=float(100 * np.std(heights) / np.median(heights)))
    # origin on the ground under the actor
    if feet is not None and len(feet) >= 3:
        origin = np.median(feet, axis=0)
        notes["origin_from"] = "actor feet"
    else:
        origin = axes_convergence(C, R_all[:, 2, :])
        notes["origin_from"] = "optical axes convergence"
    origin = origin - (nrm @ origin + d0) * nrm
    z = nrm
    view = R_all[:, 2, :].mean(0)
    y = view - (view @ z) * z
    if np.linalg.norm(y) < 1e-6:
        y = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    Q = np.stack([x, y, z])  # rows: new axes in old coordinates
    o = -s * Q @ origin
    return Similarity(Q=Q, s=s, o=o, notes=notes)
