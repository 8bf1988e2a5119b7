"""A 2D body-keypoint term beside E_opt (ours, not the paper's): detected keypoints pull the skeleton.

E_opt sees a limb only through the pixels it covers. An arm in front of the torso, or hidden
behind it, changes a few dozen pixels whose colours match the shirt either way, so the energy
barely tells an arm swung forward from one folded back (walk, dev tier: the left elbow drifted
by 1.5 rad while E_opt at the wrong pose stayed below E_opt at the true one). A keypoint
detector (MediaPipe BlazePose) looks at the whole person and places the wrist anyway; this term
is the confidence-weighted robust reprojection error of the model's COCO-17 keypoints against
those detections,

    E_kp = sum_{c,k} w_ck rho(|pi_c(X_k) - u_ck|^2 / sigma^2) / sum_{c,k} w_ck,

with rho the pseudo-Huber function (quadratic near 0, linear far away, so a wrong detection costs
little more than a missed one). It is batched over poses and differentiable, so the sampler
scores all particles with it in one call and the refinement takes its gradient.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from mocap.cameras import project
from mocap.errors import InputError

__all__ = ["KeypointObservation", "keypoint_term"]


@dataclass
class KeypointObservation:
    """Detected keypoints of one frame in C views.

    Attributes:
        uv: (C, 17, 2) pixels; conf: (C, 17) confidences (0 = unseen or below the threshold).
        K: (C, 3, 3), R: (C, 3, 3), t: (C, 3) the cameras at this frame.
        sigma: pixels at which a residual starts to count as large.
    """

    uv: Tensor
    conf: Tensor
    K: Tensor
    R: Tensor
    t: Tensor
    sigma: float

    def __post_init__(self) -> None:
        C = self.uv.shape[0]
        if self.uv.shape != (C, 17, 2) or self.conf.shape != (C, 17):
            raise InputError(f"keypoints must be uv (C, 17, 2) and conf (C, 17), got {tuple(self.uv.shape)} and {tuple(self.conf.shape)}")
        if not self.sigma > 0:
            raise InputError(f"keypoint sigma must be positive, got {self.sigma}")

    @property
    def weight(self) -> float:
        return float(self.conf.sum())


def keypoint_term(kp3d: Tensor, obs: KeypointObservation) -> Tensor:
    """E_kp of B poses: model keypoints kp3d (B, 17, 3) world -> (B,).

    Views and keypoints with zero confidence, and points behind a camera, do not count; with no
    confident keypoint at all the term is 0.
    """
    if kp3d.ndim != 3 or kp3d.shape[1:] != (17, 3):
        raise InputError(f"kp3d must have shape (B, 17, 3), got {tuple(kp3d.shape)}")
    dt = kp3d.dtype
    uv, depth = project(kp3d[:, None], obs.K.to(dt)[None], obs.R.to(dt)[None], obs.t.to(dt)[None])  # (B, C, 17, 2)
    r2 = ((uv - obs.uv.to(dt)) ** 2).sum(-1) / obs.sigma**2  # (B, C, 17)
    rho = 2.0 * (torch.sqrt(1.0 + r2) - 1.0)
    w = obs.conf.to(dt)[None] * (depth > 0).to(dt)
    return (w * rho).sum((1, 2)) / w.sum((1, 2)).clamp_min(1e-9)
