"""Per-actor offsets between the model's COCO-17 keypoints and where the detector puts them.

anny's COCO regressor and MediaPipe BlazePose do not agree on where a hip or a knee is: on our
synthetic takes the detected hips, knees and ankles sit 7-11 cm from the regressed ones at the
true pose. Left in, that bias pulls every frame's pose toward a distorted skeleton, and with
cameras a few degrees apart the pull slides the body along the weakly observed depth axis
(karate, dev tier: the keypoint term raised the marker error from 2.3 to 5.2 cm).

At the key frames the pose is known (that is what the appearance models are built from), so the
bias can be measured there: one rest-space offset d_k per keypoint, carried by the keypoint's own
blend of segment transforms,

    X_k'(chi) = X_k(chi) + sum_s c_ks R_s(chi) d_k,

fitted by minimizing the keypoint term over the key frames plus a ridge ||d_k||^2 / prior^2.
The ridge keeps what the cameras cannot see (the depth of an offset, with views close together)
at zero instead of fitting detector noise.
"""

from __future__ import annotations

import torch
from torch import Tensor

from mocap.body import BodyModel
from mocap.body import kinematics
from mocap.energy.keypoints import KeypointObservation, keypoint_term
from mocap.errors import InputError

__all__ = ["offset_keypoints", "fit_keypoint_offsets"]


def offset_keypoints(model: BodyModel, pose: Tensor, offsets: Tensor | None = None) -> Tensor:
    """COCO-17 keypoints of B poses with rest-space offsets: pose (B, 39), offsets (17, 3) -> (B, 17, 3).

    ``offsets=None`` (or all zeros) gives the model's own keypoints.
    """
    R, t, _, _ = kinematics.segment_transforms(pose, model.skeleton)
    kp = model._keypoints(R, t)
    if offsets is None:
        return kp
    if offsets.shape != (17, 3):
        raise InputError(f"keypoint offsets must have shape (17, 3), got {tuple(offsets.shape)}")
    # the offset moves with the same blend of segment rotations as the keypoint itself
    return kp + torch.einsum("bsij,ks,kj->bki", R, model.kp_const.to(R.dtype), offsets.to(R.dtype))


def fit_keypoint_offsets(
    model: BodyModel,
    poses: Tensor,
    observations: list[KeypointObservation],
    prior: float = 0.05,
    iterations: int = 60,
) -> Tensor:
    """Rest-space keypoint offsets (17, 3) in metres that best explain the detections of F frames.

    Args:
        model: the actor.
        poses: (F, 39) the known poses of those frames (key frames).
        observations: F detections, one per pose.
        prior: metres; the ridge's scale (an offset of this size costs as much as one keypoint
            residual of sigma in one view).
        iterations: L-BFGS iterations (the problem has 51 unknowns).
    """
    if poses.ndim != 2 or poses.shape[0] != len(observations) or not observations:
        raise InputError(f"need one keypoint observation per pose, got {tuple(poses.shape)} poses and {len(observations)}")
    if not prior > 0:
        raise InputError(f"keypoint offset prior must be positive, got {prior}")
    dt = torch.float64
    with torch.no_grad():
        R, t, _, _ = kinematics.segment_transforms(model.check_pose(poses.detach().to(model.dtype)), model.skeleton)
        kp0 = model._keypoints(R, t)
    R, kp0 = R.to(dt), kp0.to(dt)  # (F, S, 3, 3), (F, 17, 3)
    c = model.kp_const.to(dt)  # (17, S)
    d = torch.zeros(17, 3, dtype=dt, requires_grad=True)
    # each frame's term is a mean over its confident keypoints; weigh frames by their evidence
    weights = [o.weight for o in observations]
    total = sum(weights)
    if total <= 0:
        return torch.zeros(17, 3, dtype=model.dtype)
    opt = torch.optim.LBFGS([d], lr=1.0, max_iter=iterations, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        X = kp0 + torch.einsum("fsij,ks,kj->fki", R, c, d)
        e = sum((w / total) * keypoint_term(X[i : i + 1], o)[0] for i, (o, w) in enumerate(zip(observations, weights)) if w > 0)
        # keypoint_term is a mean of ~2 rho per residual: scale the ridge to one residual of sigma
        n_res = max(1.0, float(sum((o.conf > 0).sum() for o in observations)) / len(observations))
        loss = e + (d**2).sum(-1).sum() / prior**2 * (2.0 * (2**0.5 - 1.0)) / n_res
        loss.backward()
        return loss

    opt.step(closure)
    return d.detach().to(model.dtype)
