"""Handheld cameras following the actor: phone intrinsics, smooth follow paths and hand shake.

Each operator walks a path around the (smoothed) actor at 2 to 6 m, at an azimuth offset from
its neighbour by the configured separation (5 to 30 degrees, the paper's cases), and points the
phone at the actor's middle. On top: slow drifts of azimuth and distance (operators reposition),
a walking bob when they move, and hand shake -- translation jitter and small rotations at
several frequencies (0.3 to 12 Hz). Everything is a function of continuous time, so that motion
blur can sample within the shutter interval.

Intrinsics are those of a phone's main camera in 16:9 video: 63 to 72 degrees horizontal field
of view, the principal point a little off centre, mild barrel distortion (OpenCV k1, k2, p1, p2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from mocap.errors import InputError

#: Half the vertical extent (m) kept in view around the actor's middle (0.95 m high).
BODY_HALF_EXTENT = 1.0


@dataclass
class Intrinsics:
    """width, height (pixels), K (3, 3), dist (5,) = k1, k2, p1, p2, k3."""

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray


def phone_intrinsics(rng: np.random.Generator, width: int, height: int) -> Intrinsics:
    """Plausible phone main-camera intrinsics for a ``width x height`` video."""
    hfov = np.radians(rng.uniform(63.0, 72.0))
    fx = width / 2 / np.tan(hfov / 2)
    fy = fx * (1 + rng.uniform(-0.002, 0.002))
    cx = width / 2 - 0.5 + rng.uniform(-0.012, 0.012) * width
    cy = height / 2 - 0.5 + rng.uniform(-0.012, 0.012) * height
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    dist = np.array([rng.uniform(-0.08, -0.02), rng.uniform(-0.01, 0.03),
                     rng.uniform(-4e-4, 4e-4), rng.uniform(-4e-4, 4e-4), 0.0])
    return Intrinsics(int(width), int(height), K, dist)


def fit_distance(intr: Intrinsics) -> float:
    """Distance at which the actor's whole height stays in view with a margin for shake."""
    half_vfov = np.arctan(intr.height / 2 / intr.K[1, 1])
    return float(BODY_HALF_EXTENT / np.tan(0.88 * half_vfov))


class Sinusoids:
    """A smooth random signal: sum_k a_k sin(2 pi f_k t + phi_k) per dimension."""

    def __init__(self, rng: np.random.Generator, freqs, amps, dims: int = 1):
        self.f = np.asarray(freqs, float)[:, None] * rng.uniform(0.8, 1.25, (len(freqs), dims))
        self.a = np.asarray(amps, float)[:, None] * np.ones((1, dims))
        self.ph = rng.uniform(0, 2 * np.pi, (len(freqs), dims))

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """t (n,) seconds -> (n, dims)."""
        t = np.asarray(t, float)[:, None, None]
        return (self.a * np.sin(2 * np.pi * self.f * t + self.ph)).sum(1)


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World-to-camera rotations (n, 3, 3), OpenCV axes, z up in the world (no roll)."""
    f = target - eye
    f = f / np.linalg.norm(f, axis=-1, keepdims=True)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x, axis=-1, keepdims=True).clip(1e-9)
    y = np.cross(f, x)
    return np.stack([x, y, f], axis=-2)


class HandheldPath:
    """One operator's camera path around an actor track, evaluated at any time."""

    def __init__(self, rng: np.random.Generator, track_t: np.ndarray, centre: np.ndarray, target: np.ndarray,
                 azimuth: float, common_drift: Sinusoids, distance: float, min_distance: float):
        self.track_t = track_t
        self.centre = centre  # (n, 3) smoothed actor path the operator walks around
        self.target = target  # (n, 3) what the phone points at
        self.azimuth = azimuth
        self.common_drift = common_drift
        self.own_drift = Sinusoids(rng, [0.05, 0.13], [np.radians(2.0), np.radians(1.0)])
        self.dist_drift = Sinusoids(rng, [0.04, 0.11], [0.06, 0.03])
        self.distance = distance
        self.min_distance = min_distance
        self.height = rng.uniform(1.3, 1.7)
        self.bob = Sinusoids(rng, [1.9], [0.012])
        self.jitter = Sinusoids(rng, [0.4, 1.3, 4.5, 9.0], [0.012, 0.006, 0.0015, 0.0005], dims=3)
        self.shake = Sinusoids(rng, [0.3, 1.1, 3.7, 7.5, 11.0],
                               np.radians([0.8, 0.4, 0.15, 0.06, 0.03]), dims=3)
        self.aim = Sinusoids(rng, [0.15, 0.5], [0.05, 0.03], dims=3)  # framing error (m at the actor)

    def _interp(self, arr: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, self.track_t, arr[:, k]) for k in range(arr.shape[1])], -1)

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-to-camera R (n, 3, 3), t (n, 3) at times t (n,) seconds of the timeline."""
        t = np.asarray(t, float)
        c = self._interp(self.centre, t)
        az = self.azimuth + self.common_drift(t)[:, 0] + self.own_drift(t)[:, 0]
        r = np.maximum(self.distance * (1 + self.dist_drift(t)[:, 0]), self.min_distance)
        speed = np.linalg.norm(np.gradient(self.centre[:, :2], self.track_t, axis=0), axis=1)
        moving = np.clip(np.interp(t, self.track_t, speed) / 1.0, 0, 1)
        eye = c + np.stack([r * np.cos(az), r * np.sin(az), np.zeros_like(r)], -1)
        eye[:, 2] = self.height + moving * self.bob(t)[:, 0]
        eye = eye + self.jitter(t)
        R = look_at(eye, self._interp(self.target, t) + self.aim(t))
        R = Rotation.from_rotvec(self.shake(t)).as_matrix() @ R  # small rotations in camera axes
        return R, -(R @ eye[..., None])[..., 0]


def make_paths(rng: np.random.Generator, pelvis: np.ndarray, first: int, fps: float, n_cams: int,
               separation_deg: float, distance: float, min_distance: float) -> list[HandheldPath]:
    """Paths of ``n_cams`` operators around a pelvis track (n, 3) of timeline frames first...

    Neighbouring cameras are ``separation_deg`` apart in azimuth around the actor.
    """
    if n_cams not in (1, 2, 3):
        raise InputError(f"--cameras must be 1, 2 or 3, got {n_cams}")
    if not 5.0 <= separation_deg <= 30.0:
        raise InputError(f"camera separation must be within 5 to 30 degrees, got {separation_deg}")
    if not 2.0 <= distance <= 6.0:
        raise InputError(f"camera distance must be within 2 to 6 m, got {distance}")
    n = pelvis.shape[0]
    track_t = (np.arange(n) + first) / fps
    centre = gaussian_filter1d(pelvis, sigma=0.5 * fps, axis=0, mode="nearest")
    centre[:, 2] = 0.0
    target = gaussian_filter1d(pelvis, sigma=0.2 * fps, axis=0, mode="nearest")
    # aim at the body's middle; follow jumps only partly, as an operator would
    target[:, 2] = 0.95 + 0.5 * (target[:, 2] - np.median(pelvis[:, 2]))
    azimuth = rng.uniform(0, 2 * np.pi)
    drift = Sinusoids(rng, [0.03, 0.07], [np.radians(10.0), np.radians(4.0)])
    sep = np.radians(separation_deg)
    return [HandheldPath(rng, track_t, centre, target, azimuth + (i - (n_cams - 1) / 2) * sep, drift,
                         distance, min_distance) for i in range(n_cams)]
