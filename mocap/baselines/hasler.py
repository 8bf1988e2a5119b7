"""Hasler, Rosenhahn, Thormählen, Wand, Gall and Seidel (CVPR 2009), "Markerless motion capture with
unsynchronized moving cameras": silhouette-based tracking that alternates segmentation and pose.

Per frame, starting from the previous frame's pose, ``iterations`` rounds of

1. **segmentation** of every view, seeded by the mesh projected at the current pose estimate:
   a binary graph cut with each camera's actor / background colour mixtures (fitted from the
   registered first frame), a contrast-sensitive Potts term, a soft prior toward the projected
   silhouette (signed distance, as in :mod:`mocap.baselines.posecut`) and a band: pixels farther
   than ``band_px`` from the projected silhouette are background;
2. **silhouette pose fitting**: the pose that best explains the silhouettes, found by the
   project's hierarchical interacting simulated annealing on the silhouette mismatch
   ``|M(Theta) xor S| / |S|`` per camera (every iteration's particles rendered in one batched
   call; no graph cut inside the sampler), optionally followed by the project's contour
   refinement (Plücker point-to-ray ICP against the segmentation's outline, Rosenhahn-style
   contour correspondences) with its L1 + AR prior.

Each round starts its sampling from the previous round's pose with the spreads shrunk by
``spread_decay`` (and, after the first, ``later_iterations`` annealing iterations per stage).
The paper's Fig. 15 comparison reports 1 and 5 rounds (``iterations``).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Literal

import numpy as np
import torch

from mocap.baselines.common import (
    FrameOutput,
    FrameWindow,
    SegmentationConfig,
    fit_colour_gmms,
    frame_window,
    key_masks,
    render_masks,
    run_baseline,
    segment_views,
    shape_unaries,
    signed_distance,
    view_pairwise,
)
from mocap.body import BodyModel
from mocap.body.partition import DEFAULT_PARTITION, resolve_partition
from mocap.config import param
from mocap.errors import ConfigError
from mocap.optimize import ISAConfig, RefineConfig, hierarchical_isa, initial_spreads, refine_pose
from mocap.optimize.regularizer import ar_prediction
from mocap.take import Take
from mocap.track.partial import PartRasterizer
from mocap.track.run import TrackRequest

__all__ = ["HaslerConfig", "silhouette_mismatch", "track"]


@dataclasses.dataclass
class HaslerConfig:
    """The Hasler et al. 2009 baseline: segmentation and silhouette pose fitting, alternated per frame."""

    seed: int = param(0, "seed of every random choice (same seed, same result)", "chosen")
    device: Literal["auto", "cpu"] = param(
        "cpu", "where the tensors live: the CPU ('auto' too), since the graph cuts and the rasterizer's "
        "static-part cache are CPU code", "chosen"
    )
    triangles: int = param(5000, "triangles of the decimated anny mesh", "chosen")
    iterations: int = param(5, "segmentation + pose-fitting rounds per frame (Fig. 15 reports 1 and 5)", "chosen")
    segmentation: SegmentationConfig = param(SegmentationConfig(), "colour models, window and pairwise terms")
    seed_weight: float = param(0.5, "weight of the soft prior toward the projected silhouette", "chosen")
    seed_slope: float = param(0.2, "slope of that prior's sigmoid, per full-resolution pixel", "chosen")
    band_px: float = param(20.0, "pixels farther than this from the projected silhouette are background", "chosen")
    sampler: ISAConfig = param(
        ISAConfig(iterations=4, extra_particles=12, estimate="best", spread_joint=0.06,
                  spread_translation=0.02, spread_global_rotation=0.03),
        "annealing of the silhouette mismatch (the first round's; later rounds run later_iterations)",
    )
    later_iterations: int = param(2, "annealing iterations per stage in the rounds after the first", "chosen")
    partition: dict[str, list[str]] = param(DEFAULT_PARTITION, "sampler stages in order: name -> DoF names or prefixes", "chosen")
    spread_decay: float = param(0.6, "round k samples with the initial spreads times spread_decay^k", "chosen")
    prior_weight: float = param(
        0.02, "Gaussian pull toward the start pose in units of the initial spreads (as the tracker's; 0: none)", "chosen"
    )
    contour_refine: bool = param(True, "refine each round's pose against the segmentation's outline (contour ICP)", "chosen")
    refine: RefineConfig = param(
        RefineConfig(ar_coeffs=(1.6, -0.6, 0.0), outer_iterations=3),
        "contour refinement: the project's eq. (8) solver with the tracker's damped AR(3)",
    )
    prediction: Literal["previous", "ar"] = param(
        "ar", "start pose: the previous frame's (PoseCut's) or the tracker's damped AR(3) extrapolation "
        "(measured: 4.8 vs 5.1 cm mean over the tiny take's first 4 frames with PoseCut)", "chosen"
    )
    checkpoint_every: int = param(5, "frames between checkpoints", "chosen")

    def validate(self) -> None:
        if self.iterations < 1:
            raise ConfigError(f"hasler iterations must be >= 1, got {self.iterations}")
        if self.later_iterations < 1:
            raise ConfigError(f"hasler later_iterations must be >= 1, got {self.later_iterations}")
        if self.seed_weight < 0 or self.seed_slope <= 0 or self.band_px <= 0:
            raise ConfigError("hasler seed_weight must be >= 0, seed_slope and band_px > 0")
        if not 0 < self.spread_decay <= 1:
            raise ConfigError(f"hasler spread_decay must be in (0, 1], got {self.spread_decay}")
        if self.prior_weight < 0 or self.checkpoint_every < 1:
            raise ConfigError("hasler prior_weight must be >= 0 and checkpoint_every >= 1")
        resolve_partition(self.partition)
        self.segmentation.validate()
        self.sampler.validate()
        self.refine.validate()


def silhouette_mismatch(masks: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean over cameras of |M xor S| / (|S| + 1) on the valid pixels.

    masks (B, C, h, w) bool rendered silhouettes; target (C, h, w) bool segmentation; valid
    (C, h, w) bool -> (B,) float64.
    """
    x = (masks ^ target.unsqueeze(0)) & valid.unsqueeze(0)
    area = (target & valid).sum((-1, -2)).double() + 1.0  # (C,)
    return (x.sum((-1, -2)).double() / area).mean(-1)


def _full_image(masks: np.ndarray, win: FrameWindow, image_hw: tuple[int, int]) -> np.ndarray:
    """Window-grid masks (C, h, w) placed on full images -> (C, H, W, 3) uint8 (255: actor)."""
    H, W = image_hw
    C = masks.shape[0]
    out = np.zeros((C, H, W, 3), np.uint8)
    s = win.stride
    for c in range(C):
        big = np.kron(masks[c].astype(np.uint8), np.ones((s, s), np.uint8)) * 255  # (h s, w s)
        x0, y0 = int(win.origin[c, 0]), int(win.origin[c, 1])
        xa, ya = max(x0, 0), max(y0, 0)
        xb, yb = min(x0 + big.shape[1], W), min(y0 + big.shape[0], H)
        if xb > xa and yb > ya:
            out[c, ya:yb, xa:xb] = big[ya - y0 : yb - y0, xa - x0 : xb - x0, None]
    return out


class _HaslerTracker:
    def __init__(self, take: Take, model: BodyModel, key_pose: torch.Tensor, generator: torch.Generator, cfg: HaslerConfig):
        self.take, self.model, self.cfg, self.generator = take, model, cfg, generator
        key = int(take.init["keyframes"][0]["frame"])
        self.gmms = fit_colour_gmms(take.frames(key), key_masks(model, key_pose, take, key), cfg.segmentation, cfg.seed)
        self.stages = resolve_partition(cfg.partition)
        self.spreads = initial_spreads(cfg.sampler, model.dtype)
        self.image_hw = (take.cameras[0].height, take.cameras[0].width)

    def segment(self, win: FrameWindow, pose: torch.Tensor, ucol, pairwise) -> tuple[np.ndarray, int]:
        """Segmentation (C, h, w) bool of the window seeded by ``pose`` (39,), and the cuts run."""
        cfg = self.cfg
        proj = render_masks(self.model, pose[None], win)[0].numpy()
        ufg = np.empty_like(ucol[0])
        ubg = np.empty_like(ucol[1])
        for c in range(proj.shape[0]):
            d = signed_distance(proj[c], win.stride)
            sfg, sbg = shape_unaries(d, cfg.seed_slope, 0.0, cfg.seed_weight)
            ufg[c] = np.where(d > cfg.band_px, 1e6, ucol[0][c] + sfg)
            ubg[c] = ucol[1][c] + sbg
        masks, _ = segment_views(ufg, ubg, pairwise, win.inside.numpy())
        return masks, proj.shape[0]

    def __call__(self, t: int, history: list[torch.Tensor]) -> FrameOutput:
        cfg = self.cfg
        secs = {"segmentation": 0.0, "sampling": 0.0, "refinement": 0.0}
        t0 = time.perf_counter()
        prev = history[-1]
        start = prev.clone() if cfg.prediction == "previous" or len(history) < 2 else \
            self.model.clamp(ar_prediction(history, (1.6, -0.6, 0.0)))
        win = frame_window(self.model, prev, self.take, t, cfg.segmentation)
        ucol = self.gmms.unaries(win.colours, cfg.segmentation.colour_cap)
        pairwise = view_pairwise(win, cfg.segmentation)
        valid = win.inside
        part = PartRasterizer(self.model)
        cams = self.take.cameras.stack(self.take.camera_frames(t))
        pose, spread = start, torch.zeros(39, dtype=start.dtype)
        cuts = 0
        energy = float("nan")
        for k in range(cfg.iterations):
            t1 = time.perf_counter()
            seg, n = self.segment(win, pose, ucol, pairwise)
            cuts += n
            target = torch.from_numpy(seg)
            secs["segmentation"] += time.perf_counter() - t1

            def energy_of(poses: torch.Tensor, target=target) -> torch.Tensor:
                e = silhouette_mismatch(render_masks(self.model, poses, win, part), target, valid)
                if cfg.prior_weight > 0:
                    e = e + cfg.prior_weight * (((poses - start) / self.spreads) ** 2).mean(-1).double()
                return e

            t2 = time.perf_counter()
            isa = cfg.sampler if k == 0 else dataclasses.replace(cfg.sampler, iterations=cfg.later_iterations)
            pose, spread, _ = hierarchical_isa(
                energy_of, pose, self.stages, isa, self.generator, self.spreads * cfg.spread_decay**k,
                lower=self.model.skeleton.lower, upper=self.model.skeleton.upper,
            )
            secs["sampling"] += time.perf_counter() - t2
            energy = float(energy_of(pose[None])[0])
            if cfg.contour_refine:
                t3 = time.perf_counter()
                frames = _full_image(seg, win, self.image_hw)
                refined = refine_pose(self.model, pose, cams, list(frames), history, cfg.refine).pose
                e_r = float(energy_of(refined[None])[0])
                if e_r <= energy:  # keep the refinement only where it explains the silhouettes better
                    pose, energy = refined.detach(), e_r
                secs["refinement"] += time.perf_counter() - t3
        secs["total"] = time.perf_counter() - t0
        return FrameOutput(pose.detach(), spread.detach(), energy, secs, {"graph_cuts": cuts, "stride": win.stride})


def track(req: TrackRequest, cfg: HaslerConfig) -> dict:
    """Track a take with the Hasler et al. baseline; writes the contract's result folder."""
    cfg.validate()
    return run_baseline(req, cfg, "hasler", lambda take, model, key_pose, gen: _HaslerTracker(take, model, key_pose, gen, cfg))
