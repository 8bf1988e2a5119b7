"""The whole automatic initialization of a take: keypoints -> triangulation -> shape -> IK ->
girth from the masks -> silhouette refinement -> init.json (the contract's format).

The paper registers its key frames by hand; here every stage is automatic, and ``mocap init
--preview`` draws the result over every view so a user can check (and hand-edit) it.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from mocap.body import BodyModel, COCO17_NAMES, anny_source
from mocap.errors import InputError
from mocap.init.config import InitConfig
from mocap.init.ik import TORSO, Views, fit_pose, triangulate_keypoints
from mocap.init.keypoints import KeypointDetector
from mocap.init.shape import fit_phenotype
from mocap.init.silhouette import choose_weight, refine_silhouette, strided_masks
from mocap.take import Take

__all__ = ["Observation", "InitResult", "observe", "initialize", "init_document"]


@dataclass
class Observation:
    """What the detector saw at the key frames.

    Attributes:
        frames: timeline frames (F,), the starting frame first.
        views: cameras and keypoints (float64): K (C, 3, 3), R (F, C, 3, 3), t (F, C, 3),
            uv (F, C, 17, 2), conf (F, C, 17).
        masks: (F, C, H, W) float32 person probabilities, or None.
        images: (F, C, H, W, 3) uint8 undistorted frames (for previews).
    """

    frames: list[int]
    views: Views
    masks: Tensor | None
    images: np.ndarray


@dataclass
class InitResult:
    """The initialization: the document written as init.json, the model, poses and a report."""

    document: dict
    model: BodyModel
    poses: Tensor  # (F, 39)
    observation: Observation
    report: dict = field(default_factory=dict)


def shape_frames(take: Take, frames: list[int], count: int) -> list[int]:
    """The key frames plus ``count`` frames spread uniformly over the take (sorted, unique)."""
    n = take.num_frames
    extra = [int((i + 0.5) * n / count) for i in range(count)] if count > 0 else []
    return sorted(set(frames) | set(extra))


def observe(take: Take, frames: list[int], cfg: InitConfig, progress: bool = True, segment: bool = True) -> Observation:
    """Run the keypoint detector on every view of every frame (masks too unless ``segment=False``)."""
    sizes = {(c.width, c.height) for c in take.cameras}
    if len(sizes) != 1:
        raise InputError(f"mocap init needs cameras of one image size, got {sorted(sizes)}")
    kc = cfg.keypoints
    uv, conf, masks, images, Rs, ts = [], [], [], [], [], []
    K = None
    segment = segment and (cfg.silhouette.enabled or cfg.shape.fit_weight)
    with KeypointDetector(kc.model_complexity, segment, kc.min_detection_confidence) as det:
        bar = tqdm(total=len(frames) * len(take.names), desc="keypoints", unit="view", disable=not progress)
        for t in frames:
            imgs = take.frames(t)  # (C, H, W, 3)
            found = [det.detect(im) for im in imgs]
            bar.update(len(found))
            uv.append(np.stack([f[0] for f in found]))
            conf.append(np.stack([f[1] for f in found]))
            if det.segmentation:
                masks.append(np.stack([f[2] for f in found]))
            images.append(imgs)
            K, R, tt = take.cameras.stack(take.camera_frames(t), dtype=torch.float64)
            Rs.append(R)
            ts.append(tt)
        bar.close()
    views = Views(
        K=K, R=torch.stack(Rs), t=torch.stack(ts),
        uv=torch.as_tensor(np.stack(uv), dtype=torch.float64), conf=torch.as_tensor(np.stack(conf), dtype=torch.float64),
    )
    mask_t = torch.as_tensor(np.stack(masks)) if masks else None
    return Observation(list(frames), views, mask_t, np.stack(images))


def _views_as(views: Views, dtype: torch.dtype) -> Views:
    return Views(*(getattr(views, f.name).to(dtype) for f in dataclasses.fields(Views)))


def initialize(
    take: Take, frames: list[int], cfg: InitConfig | None = None, progress: bool = True,
    observation: Observation | None = None, triangles: int = 5000,
) -> InitResult:
    """Pose at every key frame (the starting frame first) and the actor's phenotype.

    Raises InputError naming the frame where the person is not seen well enough.
    """
    cfg = cfg or InitConfig()
    if not frames:
        raise InputError("mocap init needs at least one frame")
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    obs = observation or observe(take, frames, cfg, progress)
    seconds["keypoints"] = time.perf_counter() - t0
    views64 = obs.views
    X, w3 = triangulate_keypoints(views64, cfg.keypoints.min_confidence, cfg.ik.max_reprojection_px)
    missing = [(t, [COCO17_NAMES[k] for k in TORSO if w3[i, k] <= 0]) for i, t in enumerate(obs.frames)]
    missing = [(t, names) for t, names in missing if names]
    if missing:
        t, names = missing[0]
        raise InputError(
            f"frame {t}: {', '.join(names)} not seen in two views (choose other --frames or edit init.json by hand)"
        )
    stages = ["shape", "ik", "weight", "silhouette"]
    bar = tqdm(stages, desc="init", unit="stage", disable=not progress)
    report: dict = {"frames": obs.frames}

    t0 = time.perf_counter()
    bar.set_postfix_str("shape")
    if cfg.shape.fit:
        more = [t for t in shape_frames(take, obs.frames, cfg.shape.frames) if t not in obs.frames]
        Xs, ws = X, w3
        if more:
            extra = observe(take, more, cfg, progress, segment=False)
            Xe, we = triangulate_keypoints(extra.views, cfg.keypoints.min_confidence, cfg.ik.max_reprojection_px)
            Xs, ws = torch.cat([X, Xe]), torch.cat([w3, we])
        phenotype, report["limbs"] = fit_phenotype(Xs, ws, cfg.shape)
    else:
        phenotype = anny_source.check_phenotype({})
    model = BodyModel.create(phenotype, triangles=triangles)
    seconds["shape"] = time.perf_counter() - t0
    bar.update(1)

    t0 = time.perf_counter()
    bar.set_postfix_str("ik")
    dt = model.dtype
    views = _views_as(views64, dt)
    conf = torch.where(views.conf >= cfg.keypoints.min_confidence, views.conf, torch.zeros_like(views.conf))
    views = dataclasses.replace(views, conf=conf)
    X, w3 = X.to(dt), w3.to(dt)
    pose, E = fit_pose(model, X, w3, views, cfg.ik)
    report["ik_energy"] = [round(float(e), 3) for e in E]
    seconds["ik"] = time.perf_counter() - t0
    bar.update(1)

    masks = None if obs.masks is None else strided_masks(obs.masks, cfg.silhouette.stride).to(dt)
    t0 = time.perf_counter()
    bar.set_postfix_str("weight")
    if cfg.shape.fit and cfg.shape.fit_weight and masks is not None:
        best, scores = choose_weight(phenotype, pose, views, masks, cfg.shape.weight_values, cfg.silhouette, triangles)
        report["weight_scores"] = {str(k): round(v, 4) for k, v in scores.items()}
        if best != phenotype["weight"]:
            phenotype = {**phenotype, "weight": best}
            model = BodyModel.create(phenotype, triangles=triangles)
            again = dataclasses.replace(cfg.ik, global_steps=0, steps=max(cfg.ik.steps // 4, 1))
            pose, E = fit_pose(model, X, w3, views, again, init=pose)
    seconds["weight"] = time.perf_counter() - t0
    bar.update(1)

    t0 = time.perf_counter()
    bar.set_postfix_str("silhouette")
    if cfg.silhouette.enabled and masks is not None and cfg.silhouette.steps > 0:
        pose, before, after = refine_silhouette(model, pose, views, masks, X, w3, cfg.ik, cfg.silhouette)
        report["silhouette_error"] = {
            "before": [round(float(v), 4) for v in before.mean(1)],
            "after": [round(float(v), 4) for v in after.mean(1)],
        }
    seconds["silhouette"] = time.perf_counter() - t0
    bar.update(1)
    bar.close()
    report["seconds"] = {k: round(v, 2) for k, v in seconds.items()}
    doc = init_document(model, phenotype, obs.frames, pose, report)
    return InitResult(doc, model, pose, obs, report)


def init_document(model: BodyModel, phenotype: dict[str, float], frames: list[int], poses: Tensor, report: dict) -> dict:
    """The contract's init.json: shape.phenotype and key frames (the starting frame first)."""
    return {
        "shape": {"phenotype": {k: round(float(v), 6) for k, v in phenotype.items()}},
        "keyframes": [
            {"frame": int(t), "pose": {k: round(v, 6) for k, v in model.pose_to_dict(p).items()}}
            for t, p in zip(frames, poses)
        ],
        "source": "mocap init (automatic: MediaPipe keypoints, triangulation, IK, silhouettes)",
        "report": report,
    }
