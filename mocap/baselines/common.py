"""What the two baselines share: colour GMMs of the actor and the background, the per-frame
evaluation window, batched silhouette rendering, the distance-transform shape prior, per-view
graph cuts, and the checkpointed frame loop that writes the contract's result folder.

Both baselines track with the project's body (anny on the 39-DoF skeleton), cameras, rasterizer
and interacting simulated annealing; only the image evidence differs from the tracker's.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import torch
from tqdm import tqdm

import renderers
from mocap.appearance.gaussians import fit_colour_models
from mocap.baselines.graphcut import contrast_pairwise, graph_cut
from mocap.body import BodyModel
from mocap.cameras import project
from mocap.config import param, save_config, to_dict
from mocap.energy.window import sample_window
from mocap.errors import ConfigError, InputError
from mocap.take import Take
from mocap.track.run import TrackRequest, key_frame_poses, resolve_device
from mocap.track.window import project_bbox

__all__ = [
    "SegmentationConfig",
    "ColourGMMs",
    "FrameWindow",
    "fit_colour_gmms",
    "frame_window",
    "render_masks",
    "signed_distance",
    "shape_unaries",
    "FrameOutput",
    "run_baseline",
]


@dataclasses.dataclass
class SegmentationConfig:
    """Colour models, evaluation window and graph-cut terms of a baseline's segmentation."""

    colour_components: int = param(5, "Gaussians per colour mixture (foreground and background, per camera)", "chosen")
    colour_samples: int = param(4000, "random pixels per mixture used to fit it", "chosen")
    colour_cap: float = param(12.0, "cap of the colour unary -log p(I | label) after subtracting its per-pixel minimum", "chosen")
    mask_margin_px: int = param(3, "key-frame mask: pixels this close to the silhouette train neither model", "chosen")
    background_extent: float = param(
        1.0, "background model: pixels within the key-frame silhouette's box grown by this fraction of its "
        "size per side (<= 0: the whole image)", "chosen"
    )
    lam: float = param(2.0, "weight of the contrast-sensitive pairwise term (per neighbour pair)", "chosen")
    kappa: float = param(0.2, "weight of the plain Potts (Ising) pairwise term", "chosen")
    connectivity: int = param(8, "grid neighbourhood of the graph cut: 4 or 8", "chosen")
    margin: float = param(0.25, "window: the projected body's box grows by this fraction of its size per side", "chosen")
    min_margin_px: int = param(16, "window: at least this many pixels of margin per side", "chosen")
    min_stride: int = param(1, "window: smallest pixel stride of the segmentation grid", "chosen")
    grid_pixels: int = param(4000, "window: the stride grows until a camera's grid has at most this many pixels", "chosen")

    def validate(self) -> None:
        if self.colour_components < 1 or self.colour_samples < 10:
            raise ConfigError("segmentation colour_components must be >= 1 and colour_samples >= 10")
        if self.connectivity not in (4, 8):
            raise ConfigError(f"segmentation connectivity must be 4 or 8, got {self.connectivity}")
        if self.lam < 0 or self.kappa < 0 or self.colour_cap <= 0:
            raise ConfigError("segmentation lam and kappa must be >= 0 and colour_cap > 0")
        if self.min_stride < 1 or self.grid_pixels < 64:
            raise ConfigError("segmentation min_stride must be >= 1 and grid_pixels >= 64")
        if self.margin < 0 or self.min_margin_px < 0 or self.mask_margin_px < 0:
            raise ConfigError("segmentation margins must be >= 0")


# ----------------------------------------------------------------------------- colour models


@dataclasses.dataclass
class ColourGMMs:
    """Foreground and background Gaussian mixtures of C cameras (region 2c: actor, 2c + 1: rest).

    log_pi (2C, K), means (2C, K, 3), prec (2C, K, 3, 3) inverse covariances, log_norm (2C, K)
    ``-0.5 (log det Sigma + 3 log 2 pi)``; clusters a region lacks have log_pi = -inf.
    """

    log_pi: torch.Tensor
    means: torch.Tensor
    prec: torch.Tensor
    log_norm: torch.Tensor

    def neg_log_likelihood(self, colours: torch.Tensor) -> torch.Tensor:
        """-log p(colour | actor) and -log p(colour | background) per camera.

        colours (C, H, W, 3) in [0, 1] -> (2, C, H, W) float64 (index 0: actor, 1: background).
        """
        C = colours.shape[0]
        x = colours.double().reshape(C, -1, 3)  # (C, N, 3)
        out = []
        for label in (0, 1):
            r = torch.arange(C) * 2 + label
            d = x.unsqueeze(2) - self.means[r].unsqueeze(1)  # (C, N, K, 3)
            maha = torch.einsum("cnki,ckij,cnkj->cnk", d, self.prec[r], d)
            logp = self.log_pi[r].unsqueeze(1) + self.log_norm[r].unsqueeze(1) - 0.5 * maha
            out.append(-torch.logsumexp(logp, -1).reshape(colours.shape[:3]))
        return torch.stack(out)

    def unaries(self, colours: torch.Tensor, cap: float) -> tuple[np.ndarray, np.ndarray]:
        """Colour unaries (C, H, W) of the actor and background labels, >= 0, capped at ``cap``
        after subtracting the per-pixel minimum (a pose-independent constant)."""
        nll = self.neg_log_likelihood(colours)
        nll = nll - nll.min(0, keepdim=True).values
        nll = nll.clamp(max=cap)
        return nll[0].numpy(), nll[1].numpy()


def fit_colour_gmms(images: np.ndarray, masks: np.ndarray, cfg: SegmentationConfig, seed: int = 0) -> ColourGMMs:
    """Fit each camera's actor and background mixtures from a registered frame.

    images (C, H, W, 3) uint8; masks (C, H, W) bool (the registered mesh's silhouette). Pixels
    within ``cfg.mask_margin_px`` of the outline are left out of both models.
    """
    C = images.shape[0]
    if masks.shape != images.shape[:3]:
        raise InputError(f"masks {masks.shape} do not match images {images.shape[:3]}")
    k = 2 * cfg.mask_margin_px + 1
    kernel = np.ones((k, k), np.uint8)
    regions = np.full(images.shape[:3], -1, np.int64)
    for c in range(C):
        m = masks[c].astype(np.uint8)
        if m.sum() == 0:
            raise InputError(f"camera {c}: the registered pose is not seen (empty silhouette at the key frame)")
        inner = cv2.erode(m, kernel) > 0 if cfg.mask_margin_px else m > 0
        outer = cv2.dilate(m, kernel) > 0 if cfg.mask_margin_px else m > 0
        if inner.sum() < 10:
            inner = m > 0
        regions[c][inner] = 2 * c
        bg = ~outer
        if cfg.background_extent > 0:
            ys, xs = np.nonzero(m)
            gx = cfg.background_extent * (xs.max() - xs.min() + 1)
            gy = cfg.background_extent * (ys.max() - ys.min() + 1)
            near = np.zeros_like(bg)
            near[max(int(ys.min() - gy), 0):int(ys.max() + gy) + 1, max(int(xs.min() - gx), 0):int(xs.max() + gx) + 1] = True
            bg &= near
        regions[c][bg] = 2 * c + 1
    colours = torch.from_numpy(images.reshape(-1, 3)).float() / 255.0
    models = fit_colour_models(
        colours, torch.from_numpy(regions.reshape(-1)), 2 * C, k=cfg.colour_components,
        cov_eps=1e-3, min_pixels_per_cluster=20, max_samples=cfg.colour_samples, seed=seed,
    )
    counts = models.counts.double() * models.valid
    pi = counts / counts.sum(-1, keepdim=True).clamp_min(1)
    log_pi = torch.where(models.valid, pi.clamp_min(1e-12).log(), torch.full_like(pi, -math.inf))
    covs = models.covs.double()
    prec = torch.linalg.inv(covs)
    log_norm = -0.5 * (torch.logdet(covs) + 3 * math.log(2 * math.pi))
    return ColourGMMs(log_pi, models.means.double(), prec, log_norm)


# ----------------------------------------------------------------------------- windows and masks


@dataclasses.dataclass
class FrameWindow:
    """The segmentation grid of one frame: C cameras' windows of a common size.

    origin (C, 2) long (x0, y0); size (H_full, W_full); stride; shape (h, w) of the grid;
    colours (C, h, w, 3) float in [0, 1]; inside (C, h, w) bool (on the image);
    K, R (C, 3, 3), t (C, 3) the frame's cameras.
    """

    origin: torch.Tensor
    size: tuple[int, int]
    stride: int
    shape: tuple[int, int]
    colours: torch.Tensor
    inside: torch.Tensor
    K: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor


def frame_window(model: BodyModel, pose: torch.Tensor, take: Take, t: int, cfg: SegmentationConfig) -> FrameWindow:
    """The window of frame t around the projection of ``pose`` (39,) in every camera."""
    cams = take.cameras.stack(take.camera_frames(t))
    verts = model.vertices(pose[None])[0]
    uv, depth = project(verts[None], cams.K, cams.R, cams.t)  # (C, V, 2)
    boxes = project_bbox(uv, depth > 0)  # (C, 4)
    H, W = take.cameras[0].height, take.cameras[0].width
    w = (boxes[:, 2] - boxes[:, 0]).clamp(1, 4 * W)
    h = (boxes[:, 3] - boxes[:, 1]).clamp(1, 4 * H)
    mx = torch.clamp(w * cfg.margin, min=float(cfg.min_margin_px))
    my = torch.clamp(h * cfg.margin, min=float(cfg.min_margin_px))
    x0 = (boxes[:, 0] - mx).clamp(0, W - 1)
    x1 = (boxes[:, 2] + mx).clamp(1, W)
    y0 = (boxes[:, 1] - my).clamp(0, H - 1)
    y1 = (boxes[:, 3] + my).clamp(1, H)
    bw = float((x1 - x0).clamp_min(1).max())
    bh = float((y1 - y0).clamp_min(1).max())
    stride = max(cfg.min_stride, math.ceil(math.sqrt(bw * bh / cfg.grid_pixels)))
    size = (int(math.ceil(bh / stride) * stride), int(math.ceil(bw / stride) * stride))
    cx = ((x0 + x1) / 2).floor()
    cy = ((y0 + y1) / 2).floor()
    origin = torch.stack([cx - size[1] // 2, cy - size[0] // 2], -1).long()
    shape = renderers.grid_shape(size, stride)
    imgs = torch.from_numpy(take.frames(t)).float() / 255.0
    colours, inside = sample_window(imgs, origin, shape, stride)
    return FrameWindow(origin, size, stride, shape, colours, inside, cams.K.float(), cams.R.float(), cams.t.float())


def render_masks(model: BodyModel, poses: torch.Tensor, win: FrameWindow, part=None) -> torch.Tensor:
    """Silhouettes of B poses (B, 39) on the window grid -> (B, C, h, w) bool, in one rasterization.

    part: a :class:`mocap.track.partial.PartRasterizer` (exact; renders the body the batch does not
    move once and only the moving faces per pose), or None for a full rendering of every pose."""
    verts = model.vertices(poses)
    if part is not None:
        part.set_batch(poses)
        frags = part(verts, model.faces, win.K, win.R, win.t, win.origin, win.size, win.stride)
    else:
        frags = renderers.rasterize(verts, model.faces, win.K, win.R, win.t, win.origin, win.size, win.stride)
    return frags.face_idx >= 0


def signed_distance(mask: np.ndarray, stride: int = 1) -> np.ndarray:
    """Signed distance (h, w) float64 in full-resolution pixels to a silhouette's outline:
    > 0 outside, < 0 inside. mask (h, w) bool on a grid of the given stride."""
    m = np.ascontiguousarray(mask, np.uint8)
    h, w = m.shape
    if not m.any():
        return np.full((h, w), float(h + w) * stride)
    outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, 5) if not m.all() else np.zeros((h, w), np.float32)
    inside = cv2.distanceTransform(m, cv2.DIST_L2, 5) if not m.all() else np.full((h, w), float(h + w), np.float32)
    # pixel centres: a pixel next to the outline is half a pixel from it
    return (np.where(m > 0, -(inside.astype(np.float64) - 0.5), outside.astype(np.float64) - 0.5)) * stride


def shape_unaries(dist: np.ndarray, slope: float, offset: float, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """PoseCut's shape prior as unaries (h, w): p(actor | pose) = 1 / (1 + exp(slope (d - offset)))
    with d the signed distance to the projected silhouette; costs ``-weight log p`` of each label."""
    z = slope * (dist - offset)
    # -log sigmoid(-z) = softplus(z), -log sigmoid(z) = softplus(-z)
    return weight * np.logaddexp(0.0, z), weight * np.logaddexp(0.0, -z)


def segment_views(
    ufg: np.ndarray, ubg: np.ndarray, pairwise: list, inside: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Graph cut of each camera's view: ufg/ubg (C, h, w), pairwise [Pairwise] * C, inside (C, h, w).
    Pixels off the image are forced background. -> masks (C, h, w) bool, energies (C,)."""
    masks = np.zeros(ufg.shape, bool)
    energies = np.zeros(ufg.shape[0])
    for c in range(ufg.shape[0]):
        fg = np.where(inside[c], ufg[c], 1e6)
        bg = np.where(inside[c], ubg[c], 0.0)
        masks[c], energies[c] = graph_cut(fg, bg, pairwise[c])
    return masks, energies


def view_pairwise(win: FrameWindow, cfg: SegmentationConfig) -> list:
    """[Pairwise] of each camera's window colours (pose-independent, once per frame)."""
    return [
        contrast_pairwise(win.colours[c].numpy(), cfg.lam, cfg.kappa, cfg.connectivity, win.inside[c].numpy())
        for c in range(win.colours.shape[0])
    ]


# ----------------------------------------------------------------------------- the frame loop


@dataclasses.dataclass
class FrameOutput:
    """One tracked frame: pose (39,), uncertainty (39,), energy, seconds per stage, info."""

    pose: torch.Tensor
    uncertainty: torch.Tensor
    energy: float
    seconds: dict[str, float]
    info: dict[str, Any] = dataclasses.field(default_factory=dict)


#: make_tracker(take, model, key_pose (39,), generator) -> fn(t, history [(39,), ...]) -> FrameOutput
TrackerFactory = Callable[[Take, BodyModel, torch.Tensor, torch.Generator], Callable[[int, list], FrameOutput]]


def run_baseline(req: TrackRequest, cfg: Any, method: str, make_tracker: TrackerFactory) -> dict:
    """Open the take, build the actor, track every frame with ``make_tracker``'s per-frame function
    (checkpointed every ``cfg.checkpoint_every`` frames, resumable), and write the contract's result
    folder (motion.npz, motion.bvh, timing.json, config.yaml, frames.json, overlays).

    ``cfg`` needs ``seed``, ``device``, ``triangles`` and ``checkpoint_every``. Returns
    {"frames", "seconds_per_frame", "lost": [], "recovered": []} like :func:`mocap.track.run.track`.
    """
    from mocap.results import Checkpoint, write_motion_bvh, write_motion_npz, write_take_overlays, write_timing

    if cfg.checkpoint_every < 1:
        raise ConfigError(f"checkpoint_every must be >= 1, got {cfg.checkpoint_every}")
    device = resolve_device("cpu" if cfg.device == "auto" else cfg.device)
    take = Take.open(req.take, cameras=req.cameras, init=req.init)
    try:
        if take.init is None:
            raise InputError(f"{req.take} has no init.json (run `mocap init`, or --init gt on a synthetic take)")
        shape = take.init.get("shape", {}).get("phenotype", {}) if req.shape == "init" else {}
        model = BodyModel.create(shape, triangles=cfg.triangles, device=device)
        first = req.frames[0]
        last = take.num_frames if req.frames[1] is None else min(req.frames[1], take.num_frames)
        if not 0 <= first < last:
            raise InputError(f"--frames {first}:{last} is empty for a take of {take.num_frames} frames")
        req.out.mkdir(parents=True, exist_ok=True)
        save_config(cfg, req.out / "config.yaml")

        key_frame = int(take.init["keyframes"][0]["frame"])
        key_pose = key_frame_poses(take, model, [key_frame], req.init)[key_frame]
        generator = torch.Generator().manual_seed(cfg.seed)
        t_app = time.perf_counter()
        step = make_tracker(take, model, key_pose, generator)
        t_app = time.perf_counter() - t_app

        start_pose = key_pose
        if first != key_frame:
            start_pose = key_frame_poses(take, model, [first], req.init).get(first, key_pose) if req.init == "gt" else key_pose
        ckpt = Checkpoint(
            req.out / "checkpoint.pt",
            to_dict(cfg) | {"method": method, "take": str(req.take), "frames": [first, last]},
        )
        state = ckpt.load() if req.resume else None
        results: list[dict] = []
        if state is not None:
            results = list(state["frames"])
            generator.set_state(state["rng"])
        history = [start_pose] + [torch.as_tensor(r["pose"], dtype=model.dtype) for r in results]
        done = {r["t"] for r in results}
        bar = tqdm(range(first, last), desc=method, unit="frame", disable=not req.progress, initial=len(done))
        try:
            for t in range(first, last):
                if t in done:
                    continue
                if t == first and (t == key_frame or req.init == "gt"):
                    fr = FrameOutput(start_pose.clone(), torch.zeros(39), float("nan"), {})
                else:
                    fr = step(t, history[-4:])
                history.append(fr.pose)
                results.append({
                    "t": t, "pose": fr.pose.tolist(), "uncertainty": fr.uncertainty.tolist(),
                    "energy": fr.energy, "seconds": fr.seconds, "info": fr.info,
                })
                bar.update(1)
                bar.set_postfix(E=f"{fr.energy:.3f}", spf=f"{fr.seconds.get('total', 0):.1f}s")
                if len(results) % cfg.checkpoint_every == 0:
                    ckpt.save({"frames": results, "rng": generator.get_state()})
        finally:
            bar.close()
            if results:
                ckpt.save({"frames": results, "rng": generator.get_state()})

        poses = torch.tensor([r["pose"] for r in results], dtype=model.dtype)
        unc = torch.tensor([r["uncertainty"] for r in results], dtype=model.dtype)
        index = np.array([r["t"] for r in results])
        write_motion_npz(req.out / "motion.npz", model, poses, index, unc, {"phenotype": model.phenotype})
        write_motion_bvh(req.out / "motion.bvh", model, poses, take.cameras[0].fps or 30.0)
        tracked = [r for r in results if r["seconds"]]
        stages: dict[str, float] = {}
        for r in tracked:
            for k, v in r["seconds"].items():
                stages[k] = stages.get(k, 0.0) + v
        n = max(len(tracked), 1)
        stages["appearance"] = t_app
        write_timing(req.out / "timing.json", n, stages, str(device))
        (req.out / "frames.json").write_text(json.dumps({
            "method": method, "energy": [r["energy"] for r in results], "info": [r["info"] for r in results],
        }))
        if req.overlays:
            out = model(poses)
            write_take_overlays(req.out, take, out.vertices, model.faces, out.joints, index)
        return {"frames": len(results), "seconds_per_frame": stages.get("total", 0.0) / n, "lost": [], "recovered": []}
    finally:
        take.close()


def key_masks(model: BodyModel, pose: torch.Tensor, take: Take, t: int) -> np.ndarray:
    """(C, H, W) bool full-image silhouettes of the registered pose at timeline frame t."""
    from mocap.track.appearance import full_frame_fragments

    return (full_frame_fragments(model, pose, take, t).face_idx[0] >= 0).numpy()
