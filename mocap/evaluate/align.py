"""Carrying a result tracked in our own reconstructed world into the ground truth's world.

A run from raw videos calibrates its cameras by structure from motion: its world (up from the
ground plane, scale from the actor's height, origin near the actor) is the truth's only up to a
similarity. Scoring it needs that similarity, and it must not come from the tracked body (that
would hide tracking errors), so it is fitted to the *cameras* alone, over every video frame both
calibrations have:

* rotation Q: the best rotation-only alignment of the orientations, Q = proj_SO(3)(sum_i
  R_true,i^T R_est,i) (camera centres of handheld operators lie near a plane, so a centres-only
  fit is weak about the in-plane axes);
* scale s and offset o: least squares of s Q c_est,i + o = c_true,i over the camera centres.

The calibration's own errors stay in the score, as they do in the paper's 4.23 cm (estimated
cameras too).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocap.cameras import CameraSet
from mocap.errors import InputError

__all__ = ["Similarity", "camera_similarity"]


@dataclass
class Similarity:
    """x_true = s Q x_est + o."""

    Q: np.ndarray  # (3, 3)
    s: float
    o: np.ndarray  # (3,)
    frames: int = 0

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Points (..., 3) -> (..., 3) in the true world."""
        return self.s * np.asarray(x, np.float64) @ self.Q.T + self.o

    def describe(self) -> dict:
        angle = float(np.degrees(np.arccos(np.clip((np.trace(self.Q) - 1) / 2, -1.0, 1.0))))
        return {"scale": self.s, "rotation_deg": angle, "translation_m": self.o.tolist(), "camera_frames": self.frames}


def camera_similarity(est: CameraSet, truth: CameraSet) -> Similarity:
    """The similarity taking ``est``'s world to ``truth``'s, from the cameras both name.

    Raises InputError when no camera is shared or the centres do not move apart (scale unknown).
    """
    Re, Ce, Rt, Ct = [], [], [], []
    for cam in est:
        if cam.name not in truth:
            continue
        tc = truth[cam.name]
        f = np.arange(min(cam.num_frames or 1, tc.num_frames or 1))
        R1, t1 = (x.numpy().astype(np.float64) for x in cam.pose_at(f))
        R2, t2 = (x.numpy().astype(np.float64) for x in tc.pose_at(f))
        Re.append(R1)
        Rt.append(R2)
        Ce.append(-np.einsum("fji,fj->fi", R1, t1))
        Ct.append(-np.einsum("fji,fj->fi", R2, t2))
    if not Re:
        raise InputError(f"no camera of {list(est.names)} is in the ground truth's {list(truth.names)}")
    Re, Rt, Ce, Ct = (np.concatenate(x) for x in (Re, Rt, Ce, Ct))
    # R_est = R_true Q  (a world point x_true = Q x_est): Q = proj(sum R_true^T R_est)
    U, _, Vt = np.linalg.svd(np.einsum("fji,fjk->ik", Rt, Re))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    Q = U @ D @ Vt
    a = Ce @ Q.T
    am, cm = a.mean(0), Ct.mean(0)
    den = float(((a - am) ** 2).sum())
    if not den > 1e-12:
        raise InputError("the estimated camera centres do not move apart: the scale of the world is unknown")
    s = float(((a - am) * (Ct - cm)).sum() / den)
    return Similarity(Q, s, cm - s * am, len(Re))
