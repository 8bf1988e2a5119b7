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

from mocap.body import BodyModel, anny_source, kinematics
from mocap.errors import InputError
from mocap.init.config import InitConfig
from mocap.init.ik import TORSO, Views, fit_pose, initial_global, model_keypoints, torch_threads, triangulate_keypoints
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
    with torch_threads(cfg.threads):
        return _initialize(take, frames, cfg, progress, observation, triangles)


def _initialize(take, frames, cfg: InitConfig, progress, observation, triangles) -> InitResult:
    if not frames:
        raise InputError("mocap init needs at least one frame")
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    obs = observation or observe(take, frames, cfg, progress)
    seconds["keypoints"] = time.perf_counter() - t0
    views64 = obs.views
    X, w3 = triangulate_keypoints(views64, cfg.keypoints.min_confidence, cfg.ik.max_reprojection_px)
    substitutes = _substitutes(take, obs, w3, cfg)
    stages = ["shape", "ik", "weight", "silhouette"]
    bar = tqdm(stages, desc="init", unit="stage", disable=not progress)
    report: dict = {"frames": obs.frames}
    if substitutes:
        report["substitutes"] = {str(obs.frames[i]): (sub[0].frames[0] if sub else "one view") for i, sub in substitutes.items()}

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
        if report["limbs"]["relative_rms"] > cfg.shape.max_relative_rms:
            # the views disagree too much for lengths (a detector failing in one view): template
            phenotype = anny_source.check_phenotype({})
            report["limbs"]["kept_template"] = True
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
    init = model.rest_pose(len(obs.frames))
    good = [i for i in range(len(obs.frames)) if i not in substitutes]
    if good:
        init[good, :6] = initial_global(model, X[good], w3[good]).to(dt)
    for i, sub in substitutes.items():
        # a key frame whose torso two views do not agree on: start from the nearest frame that
        # triangulates (or from one view), drop the views that disagree with that pose, fit the
        # rest in 2D
        at_i = Views(views.K, views.R[i : i + 1], views.t[i : i + 1], views.uv[i : i + 1], views.conf[i : i + 1])
        if sub is None:
            near = _monocular_start(model, at_i, cfg, obs.frames[i])
        else:
            o, Xs, ws = sub
            vs = _views_as(o.views, dt)
            vs = dataclasses.replace(vs, conf=torch.where(vs.conf >= cfg.keypoints.min_confidence, vs.conf, torch.zeros_like(vs.conf)))
            near, _ = fit_pose(model, Xs.to(dt), ws.to(dt), vs, cfg.ik)
        init[i] = near[0]
        uv, _ = at_i.project(model_keypoints(model, near))  # (1, C, 17, 2): the near pose seen at frame i
        err = (uv[0] - views.uv[i]).norm(dim=-1)  # (C, 17)
        seen = views.conf[i] > 0
        med = torch.stack([e[m].median() if m.any() else e.new_tensor(float("inf")) for e, m in zip(err, seen)])
        keep = med <= cfg.ik.gate_px
        conf[i] = conf[i] * keep[:, None]
        w3[i] = 0.0
        report.setdefault("dropped_views", {})[str(obs.frames[i])] = [take.names[c] for c in range(len(keep)) if not keep[c]]
    views = dataclasses.replace(views, conf=conf)
    pose, E = fit_pose(model, X, w3, views, cfg.ik, init=init)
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
            again = dataclasses.replace(cfg.ik, global_steps=0, steps=max(cfg.ik.steps // 4, 1), lm_iterations=max(cfg.ik.lm_iterations // 4, 1))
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


def _substitutes(take: Take, obs: Observation, w3: Tensor, cfg: InitConfig) -> dict[int, tuple]:
    """For each key frame whose hips and shoulders are not triangulated, the nearest frame
    (within ``ik.search_frames``) where they are: {index: (Observation, X (1, 17, 3), w (1, 17))},
    or None where there is none."""
    out = {}
    for i, t in enumerate(obs.frames):
        if (w3[i, TORSO] > 0).all():
            continue
        for d in range(1, cfg.ik.search_frames + 1):
            for s in (t + d, t - d):
                if not 0 <= s < take.num_frames or i in out:
                    continue
                o = observe(take, [s], cfg, progress=False, segment=False)
                Xs, ws = triangulate_keypoints(o.views, cfg.keypoints.min_confidence, cfg.ik.max_reprojection_px)
                if (ws[0, TORSO] > 0).all():
                    out[i] = (o, Xs, ws)
            if i in out:
                break
        if i not in out:
            out[i] = None  # no two views agree near it: a one-view start (see _monocular_start)
    return out


def _monocular_start(model: BodyModel, views: Views, cfg: InitConfig, frame: int) -> Tensor:
    """A start pose (1, 39) for one frame from one view alone.

    The pelvis goes along that view's ray through the mid-hip pixel at the depth where the rest
    torso (mid-hip to mid-shoulder) has the seen pixel length; the heading, which one view does
    not fix, is the best of 8 yaws about the up axis after IK on that view's keypoints; of the
    views that see the torso, the one whose keypoints the body fits best is used.
    views: one frame (R (1, C, 3, 3) ...).
    """
    conf = views.conf[0]  # (C, 17)
    ok = (conf[:, TORSO] > 0).all(-1)
    if not ok.any():
        raise InputError(f"frame {frame}: hips and shoulders not found in any view (choose other --frames or edit init.json by hand)")
    best = None
    for c in ok.nonzero()[:, 0].tolist():  # each view that sees the torso; the body fits the right one better
        pose, E = _one_view_fit(model, views, cfg, c)
        if best is None or E < best[1]:
            best = (pose, E)
    return best[0]


def _one_view_fit(model: BodyModel, views: Views, cfg: InitConfig, c: int) -> tuple[Tensor, float]:
    """The best of 8 headings fitted to view c's keypoints alone: pose (1, 39) and its energy
    per unit of keypoint confidence."""
    ls, rs, lh, rh = TORSO
    uv = views.uv[0, c]
    px = ((uv[ls] + uv[rs]) / 2 - (uv[lh] + uv[rh]) / 2).norm()
    rest = model_keypoints(model, model.rest_pose(1))[0]
    torso_m = ((rest[ls] + rest[rs]) / 2 - (rest[lh] + rest[rh]) / 2).norm()
    K, R, t = views.K[c], views.R[0, c], views.t[0, c]
    depth = K[0, 0] * torso_m / px.clamp_min(1.0)
    mid = (uv[lh] + uv[rh]) / 2
    ray_cam = torch.stack([(mid[0] - K[0, 2]) / K[0, 0], (mid[1] - K[1, 2]) / K[1, 1], torch.ones_like(mid[0])])
    P = R.T @ (ray_cam * depth - t)  # world point at that depth
    yaws = torch.arange(8, dtype=model.dtype) * (torch.pi / 4)
    starts = model.rest_pose(8)
    starts[:, 5] = yaws  # rotation about world z (up)
    Rg = kinematics.so3_exp(starts[:, 3:6])
    cen = model.skeleton.root_center
    m_rest = (rest[lh] + rest[rh]) / 2
    starts[:, :3] = P - cen - (Rg @ (m_rest - cen))
    one = torch.zeros_like(views.conf)
    one[0, c] = views.conf[0, c]
    rep = Views(views.K, views.R.expand(8, -1, -1, -1), views.t.expand(8, -1, -1), views.uv.expand(8, -1, -1, -1), one.expand(8, -1, -1))
    poses, E = fit_pose(model, None, None, rep, cfg.ik, init=starts)
    k = int(E.argmin())
    return poses[k][None], float(E[k]) / float(views.conf[0, c].sum().clamp_min(1e-6))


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
