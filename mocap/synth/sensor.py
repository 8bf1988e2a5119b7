"""From rendered radiance to a phone's video frame: optics, lens distortion, exposure, noise, gamma.

Per camera, in this order: a slight optical blur (and the average of the supersamples); the lens
distortion of the camera's calibration, applied by ``cv2.remap`` from the larger undistorted
canvas; vignetting; auto-exposure that adapts with a time constant (so a flash overexposes and
a change of light shows before the camera catches up); a white balance of its own; shot and read
noise (seeded per camera and frame); the sRGB curve; 8 bits. The actor mask takes the same
geometric path with nearest sampling.
"""

from __future__ import annotations

import cv2
import numpy as np

from mocap.synth.camera_paths import Intrinsics
from mocap.synth.textures import linear_to_srgb


def canvas_for(intr: Intrinsics, margin: int = 4) -> tuple[np.ndarray, tuple[int, int]]:
    """Undistorted rectangle (origin (2,) int, size (H, W)) covering every distorted pixel."""
    W, H = intr.width, intr.height
    u = np.concatenate([np.arange(W), np.arange(W), np.zeros(H), np.full(H, W - 1)])
    v = np.concatenate([np.zeros(W), np.full(W, H - 1), np.arange(H), np.arange(H)])
    und = undistorted_pixels(intr, u, v)
    x0 = int(np.floor(min(und[:, 0].min(), 0))) - margin
    y0 = int(np.floor(min(und[:, 1].min(), 0))) - margin
    x1 = int(np.ceil(max(und[:, 0].max(), W - 1))) + margin
    y1 = int(np.ceil(max(und[:, 1].max(), H - 1))) + margin
    return np.array([x0, y0]), (y1 - y0 + 1, x1 - x0 + 1)


def undistorted_pixels(intr: Intrinsics, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Pinhole pixel positions (n, 2) of distorted pixels (n,), (n,) of this camera.

    OpenCV's iterative inverse of its own distortion model (to 1e-10 in normalised units).
    """
    pts = np.stack([np.asarray(u, np.float64), np.asarray(v, np.float64)], -1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
    und = cv2.undistortPoints(pts, intr.K, intr.dist, None, None, intr.K, crit)
    return und.reshape(-1, 2)


_LUT_N = 8191  # linear [0, 1] in 8192 steps -> sRGB 8 bits (fine enough below 1/255 of a code)
_SRGB_LUT = np.round(linear_to_srgb(np.arange(_LUT_N + 1) / _LUT_N) * 255.0).astype(np.uint8)


class Sensor:
    """One phone camera's image pipeline (stateful: auto-exposure)."""

    def __init__(self, rng: np.random.Generator, intr: Intrinsics, origin: np.ndarray, size: tuple[int, int],
                 fps: float, supersample: int = 1, noise: float = 1.0, seed: int = 0, index: int = 0):
        self.intr = intr
        self.ss = int(supersample)
        W, H = intr.width, intr.height
        uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        und = undistorted_pixels(intr, uu.ravel(), vv.ravel()).reshape(H, W, 2)
        # canvas pixel (in supersampled units) of every output pixel
        s = self.ss
        self.map_x = ((und[..., 0] - origin[0]) * s + (s - 1) / 2).astype(np.float32)
        self.map_y = ((und[..., 1] - origin[1]) * s + (s - 1) / 2).astype(np.float32)
        r2 = ((uu - intr.K[0, 2]) / intr.K[0, 0]) ** 2 + ((vv - intr.K[1, 2]) / intr.K[1, 1]) ** 2
        self.vignette = (1.0 / (1.0 + 0.35 * r2) ** 2).astype(np.float32)[..., None]
        self.white = rng.uniform(0.94, 1.06, 3).astype(np.float32)
        self.white /= self.white.mean()
        self.blur_sigma = rng.uniform(0.45, 0.7)
        self.noise = float(noise)
        self.read = rng.uniform(0.002, 0.004)
        self.shot = rng.uniform(0.0006, 0.0012)
        self.tau = rng.uniform(0.5, 0.9)  # auto-exposure time constant, s
        self.target = rng.uniform(0.16, 0.2)
        self.fps = fps
        self.log_gain: float | None = None
        self.seed = int(seed)
        self.index = int(index)

    def develop(self, radiance: np.ndarray, mask: np.ndarray, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Canvas radiance (Hc, Wc, 3) float32 and actor mask (Hc, Wc) bool of video frame ``frame``
        -> RGB uint8 (H, W, 3) and mask uint8 (H, W) in {0, 255}."""
        img = np.ascontiguousarray(radiance, dtype=np.float32)
        sigma = self.blur_sigma * self.ss
        img = cv2.GaussianBlur(img, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REPLICATE)
        img = cv2.remap(img, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        m = cv2.remap(mask.astype(np.uint8) * 255, self.map_x, self.map_y, cv2.INTER_NEAREST,
                      borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        img = img * self.vignette
        lum = float(np.median(img @ np.array([0.2126, 0.7152, 0.0722], np.float32)))
        want = np.log(self.target / max(lum, 1e-6))
        if self.log_gain is None:
            self.log_gain = want
        else:  # exposure follows the scene with a lag
            a = 1.0 - np.exp(-1.0 / (self.fps * self.tau))
            self.log_gain += a * (want - self.log_gain)
        img = img * (np.exp(self.log_gain) * self.white)
        if self.noise > 0:
            rng = np.random.default_rng([self.seed, self.index, int(frame)])
            sd = np.sqrt(self.read ** 2 + self.shot * np.clip(img, 0, None)) * self.noise
            img = img + sd * rng.standard_normal(img.shape, dtype=np.float32)
        return _SRGB_LUT[np.clip(img * _LUT_N, 0, _LUT_N).astype(np.int32)], m
