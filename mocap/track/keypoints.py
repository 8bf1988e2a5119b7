"""Body keypoints in the tracker: per-frame detections, and the re-initialization of lost frames.

:class:`FrameKeypoints` runs the detector (MediaPipe BlazePose, :mod:`mocap.init.keypoints`) on
every view of a frame once and hands the detections to whoever needs them: the keypoint term
beside E_opt (:mod:`mocap.energy.keypoints`, ``keypoints.weight``) and the re-initialization.

When a frame is judged lost, sampling around the drifted pose (even with wider spreads) often
stays in the wrong basin: a leg swapped or lagging a step behind. :class:`KeypointProposer`
proposes the pose that fits the keypoints instead: confidence-weighted triangulation, then the
same Levenberg-Marquardt IK as ``mocap init`` on the tracked actor, started from the drifted
pose. The tracker samples around that proposal and keeps it only where its energy is lower, so a
poor detection costs time, never accuracy.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import Tensor

from mocap.body import BodyModel
from mocap.energy.keypoints import KeypointObservation
from mocap.errors import InputError
from mocap.init.config import IKConfig, KeypointConfig
from mocap.init.ik import TORSO, Views, fit_pose, triangulate_keypoints
from mocap.take import Take

__all__ = ["FrameKeypoints", "KeypointProposer", "keypoints_available"]


def keypoints_available() -> bool:
    """Whether the keypoint detector (MediaPipe, the optional ``keypoints`` extra) imports."""
    from mocap.init.keypoints import _import_pose

    try:
        _import_pose()
    except InputError:
        return False
    return True


class FrameKeypoints:
    """COCO-17 detections of every view of a frame, detected once per frame (the last one kept).

    Args:
        take: the take being tracked (undistorted frames and cameras).
        cfg: detector settings (``mocap init``'s); keypoints below ``min_confidence`` get 0.
    """

    def __init__(self, take: Take, cfg: KeypointConfig | None = None):
        self.take = take
        self.cfg = cfg or KeypointConfig()
        self._detector = None
        self._cache: tuple[int, Views] | None = None

    def views(self, t: int) -> Views:
        """Frame t as :class:`~mocap.init.ik.Views` of one frame (float64): uv (1, C, 17, 2) ..."""
        if self._cache is not None and self._cache[0] == t:
            return self._cache[1]
        from mocap.init.keypoints import KeypointDetector

        if self._detector is None:
            self._detector = KeypointDetector(self.cfg.model_complexity, False, self.cfg.min_detection_confidence)
        found = [self._detector.detect(im) for im in self.take.frames(t)]  # C x (uv, conf, None)
        K, R, tt = self.take.cameras.stack(self.take.camera_frames(t), dtype=torch.float64)
        uv = torch.as_tensor(np.stack([f[0] for f in found]), dtype=torch.float64)
        conf = torch.as_tensor(np.stack([f[1] for f in found]), dtype=torch.float64)
        conf = torch.where(conf >= self.cfg.min_confidence, conf, torch.zeros_like(conf))
        views = Views(K=K, R=R[None], t=tt[None], uv=uv[None], conf=conf[None])
        self._cache = (t, views)
        return views

    def observation(self, t: int, sigma_px: float) -> KeypointObservation:
        """The keypoint term's input at frame t."""
        v = self.views(t)
        return KeypointObservation(v.uv[0], v.conf[0], v.K, v.R[0], v.t[0], sigma_px)

    def close(self) -> None:
        if self._detector is not None:
            self._detector.close()
            self._detector = None


class KeypointProposer:
    """Proposes the pose of one frame from its body keypoints.

    Args:
        keypoints: the detections (shared with the keypoint term).
        model: the tracked actor (its shape is kept).
        ik: inverse-kinematics settings (``mocap init``'s, fewer LM iterations).
        min_views: views that must see the torso for a proposal.
    """

    def __init__(self, keypoints: FrameKeypoints, model: BodyModel, ik: IKConfig | None = None, min_views: int = 2):
        self.keypoints = keypoints
        self.model = model
        self.ikcfg = ik or IKConfig(lm_iterations=20)
        self.min_views = min_views
        self.offsets: Tensor | None = None  # (17, 3) the actor's keypoint offsets, set by the tracker
        self.last_report: dict = {}

    def propose(self, t: int, start: Tensor) -> Tensor | None:
        """The keypoint fit of frame t started from ``start`` (39,), or None when the torso is
        not seen in ``min_views`` views (the report says why)."""
        views = self.keypoints.views(t)
        torso_views = int((views.conf[0][:, TORSO] > 0).all(-1).sum())
        self.last_report = {"frame": t, "torso_views": torso_views}
        if torso_views < min(self.min_views, views.conf.shape[1]):
            self.last_report["skipped"] = "torso not seen"
            return None
        X, w3 = triangulate_keypoints(views, self.keypoints.cfg.min_confidence, self.ikcfg.max_reprojection_px)
        dt = self.model.dtype
        vdt = Views(*(getattr(views, f.name).to(dt) for f in dataclasses.fields(Views)))
        two_views = views.conf.shape[1] >= 2
        pose, E = fit_pose(
            self.model, X.to(dt) if two_views else None, w3.to(dt) if two_views else None, vdt, self.ikcfg,
            init=start.detach().to(dt)[None], offsets=None if self.offsets is None else self.offsets.to(dt),
        )
        self.last_report["ik_energy"] = round(float(E[0]), 3)
        self.last_report["keypoints_3d"] = int((w3 > 0).sum())
        return pose[0]
