"""PoseCut (Bray, Kohli and Torr, ECCV 2006): simultaneous segmentation and pose by graph cuts.

Per frame and camera the labelling x of the pixels (actor / background) has the energy

    Psi(x, Theta) = sum_i [ phi(I_i | x_i) + phi(x_i | Theta) ] + sum_(i,j) psi(x_i, x_j | I)

* phi(I_i | x_i) = -log p(I_i | x_i): colour likelihoods of each camera's actor and background
  Gaussian mixtures, fitted once from the registered first frame's mesh silhouette;
* phi(x_i | Theta) = -log p(x_i | Theta): the pose-conditioned shape prior,
  p(actor | Theta) = 1 / (1 + exp(mu (d(i, Theta) - d_r))) with d the signed distance transform of
  the silhouette of the body posed at Theta (the project's anny mesh, not the paper's stick man);
* psi: the contrast-sensitive Potts term (kappa + lam exp(-beta ||I_i - I_j||^2)) [x_i != x_j].

The energy of a pose is the min-cut energy F(Theta) = min_x Psi(x, Theta), summed over cameras
(one exact graph cut per camera per pose, PyMaxflow). The paper minimizes F over the pose with
Powell's method from the previous frame's pose, reusing the flow between neighbouring poses
(dynamic graph cuts); here F is minimized by the project's hierarchical interacting simulated
annealing from the previous frame's pose, every iteration's particles rendered in one batched
rasterization and then cut per (particle, camera). The number of graph cuts per frame is fixed
by the config, ``sum over stages of iterations * (2 n + P) * C``, checked against
``max_cuts_per_frame`` and recorded in ``frames.json``.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Literal

import numpy as np
import torch

from mocap.baselines.common import (
    FrameOutput,
    SegmentationConfig,
    fit_colour_gmms,
    frame_window,
    key_masks,
    render_masks,
    run_baseline,
    shape_unaries,
    signed_distance,
    view_pairwise,
)
from mocap.baselines.graphcut import graph_cut
from mocap.body import BodyModel
from mocap.body.partition import DEFAULT_PARTITION, resolve_partition
from mocap.config import param
from mocap.errors import ConfigError
from mocap.optimize import ISAConfig, hierarchical_isa, initial_spreads
from mocap.optimize.regularizer import ar_prediction
from mocap.take import Take
from mocap.track.partial import PartRasterizer
from mocap.track.run import TrackRequest

__all__ = ["PoseCutConfig", "PoseCutEnergy", "cuts_per_frame", "track"]


@dataclasses.dataclass
class PoseCutConfig:
    """The PoseCut baseline: graph-cut segmentation with a pose-conditioned shape prior, per frame."""

    seed: int = param(0, "seed of every random choice (same seed, same result)", "chosen")
    device: Literal["auto", "cpu"] = param(
        "cpu", "where the tensors live: the CPU ('auto' too), since the graph cuts and the rasterizer's "
        "static-part cache are CPU code", "chosen"
    )
    triangles: int = param(5000, "triangles of the decimated anny mesh", "chosen")
    segmentation: SegmentationConfig = param(SegmentationConfig(), "colour models, window and pairwise terms")
    shape_weight: float = param(1.0, "weight of the shape prior -log p(x_i | Theta)", "chosen")
    shape_slope: float = param(0.4, "mu of the shape prior's sigmoid, per full-resolution pixel", "chosen")
    shape_offset: float = param(0.0, "d_r of the shape prior: distance (pixels) where p(actor) = 1/2", "chosen")
    sampler: ISAConfig = param(
        ISAConfig(iterations=4, extra_particles=12, estimate="best", spread_joint=0.06,
                  spread_translation=0.02, spread_global_rotation=0.03),
        "annealing of F(Theta): few iterations and particles, since every particle costs C graph cuts",
    )
    partition: dict[str, list[str]] = param(DEFAULT_PARTITION, "sampler stages in order: name -> DoF names or prefixes", "chosen")
    prior_weight: float = param(
        0.02, "Gaussian pull toward the start pose in units of the initial spreads (as the tracker's; 0: none)", "chosen"
    )
    prediction: Literal["previous", "ar"] = param(
        "ar", "start pose: the previous frame's (PoseCut's) or the tracker's damped AR(3) extrapolation "
        "(measured: 4.8 vs 5.1 cm mean over the tiny take's first 4 frames with PoseCut)", "chosen"
    )
    max_cuts_per_frame: int = param(4000, "refuse configs that need more graph cuts per frame than this", "chosen")
    checkpoint_every: int = param(5, "frames between checkpoints", "chosen")

    def validate(self) -> None:
        if self.shape_weight < 0 or self.shape_slope <= 0:
            raise ConfigError("posecut shape_weight must be >= 0 and shape_slope > 0")
        if self.prior_weight < 0:
            raise ConfigError(f"posecut prior_weight must be >= 0, got {self.prior_weight}")
        if self.max_cuts_per_frame < 1 or self.checkpoint_every < 1:
            raise ConfigError("posecut max_cuts_per_frame and checkpoint_every must be >= 1")
        resolve_partition(self.partition)
        self.segmentation.validate()
        self.sampler.validate()


def cuts_per_frame(cfg: PoseCutConfig, cameras: int) -> int:
    """Graph cuts one frame costs: sum over stages of iterations * (2 n + P) * cameras, plus one
    cut per camera for the energy of the final pose."""
    stages = resolve_partition(cfg.partition)
    per_pose = sum(cfg.sampler.iterations * (2 * len(d) + cfg.sampler.extra_particles) for d in stages.values())
    return (per_pose + 1) * cameras


class PoseCutEnergy:
    """F(Theta) of one frame: the min-cut energies of all cameras given the pose's shape prior.

    Built once per frame (colour unaries and pairwise weights do not depend on the pose); calling
    it on poses (B, 39) renders the B silhouettes in one rasterization and runs B * C graph cuts.
    Returns (B,) float64: the summed cut energies divided by the grid pixels of all cameras.
    """

    def __init__(self, model: BodyModel, gmms, take: Take, t: int, around: torch.Tensor, cfg: PoseCutConfig):
        self.model = model
        self.cfg = cfg
        self.win = frame_window(model, around, take, t, cfg.segmentation)
        self.ufg, self.ubg = gmms.unaries(self.win.colours, cfg.segmentation.colour_cap)  # (C, h, w)
        self.inside = self.win.inside.numpy()
        self.pairwise = view_pairwise(self.win, cfg.segmentation)
        self.part = PartRasterizer(model)
        self.cuts = 0
        self.seconds = {"raster": 0.0, "cuts": 0.0}

    def segment(self, pose: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """The min-cut labellings (C, h, w) bool and energies (C,) of one pose (39,)."""
        masks = render_masks(self.model, pose[None], self.win)[0].numpy()
        out = [self._cut(masks[c], c) for c in range(masks.shape[0])]
        return np.stack([m for m, _ in out]), np.array([e for _, e in out])

    def _cut(self, mask: np.ndarray, c: int) -> tuple[np.ndarray, float]:
        cfg = self.cfg
        d = signed_distance(mask, self.win.stride)
        sfg, sbg = shape_unaries(d, cfg.shape_slope, cfg.shape_offset, cfg.shape_weight)
        ins = self.inside[c]
        fg = np.where(ins, self.ufg[c] + sfg, 1e6)  # off the image: background, at no cost
        bg = np.where(ins, self.ubg[c] + sbg, 0.0)
        self.cuts += 1
        return graph_cut(fg, bg, self.pairwise[c])

    def __call__(self, poses: torch.Tensor) -> torch.Tensor:
        t0 = time.perf_counter()
        masks = render_masks(self.model, poses, self.win, self.part).numpy()  # (B, C, h, w)
        t1 = time.perf_counter()
        B, C = masks.shape[:2]
        e = np.zeros(B)
        for b in range(B):
            for c in range(C):
                e[b] += self._cut(masks[b, c], c)[1]
        self.seconds["raster"] += t1 - t0
        self.seconds["cuts"] += time.perf_counter() - t1
        h, w = self.win.shape
        return torch.from_numpy(e / (C * h * w))


class _PoseCutTracker:
    def __init__(self, take: Take, model: BodyModel, key_pose: torch.Tensor, generator: torch.Generator, cfg: PoseCutConfig):
        self.take, self.model, self.cfg, self.generator = take, model, cfg, generator
        key = int(take.init["keyframes"][0]["frame"])
        self.gmms = fit_colour_gmms(take.frames(key), key_masks(model, key_pose, take, key), cfg.segmentation, cfg.seed)
        self.stages = resolve_partition(cfg.partition)
        self.spreads = initial_spreads(cfg.sampler, model.dtype)
        self.cuts_bound = cuts_per_frame(cfg, len(take.names))
        if self.cuts_bound > cfg.max_cuts_per_frame:
            raise ConfigError(
                f"posecut: this config needs {self.cuts_bound} graph cuts per frame, above max_cuts_per_frame="
                f"{cfg.max_cuts_per_frame} (fewer sampler iterations or extra_particles)"
            )

    def __call__(self, t: int, history: list[torch.Tensor]) -> FrameOutput:
        t0 = time.perf_counter()
        prev = history[-1]
        start = prev.clone() if self.cfg.prediction == "previous" or len(history) < 2 else \
            self.model.clamp(ar_prediction(history, (1.6, -0.6, 0.0)))
        energy = PoseCutEnergy(self.model, self.gmms, self.take, t, prev, self.cfg)
        secs = {"segmentation_setup": time.perf_counter() - t0}
        w = self.cfg.prior_weight

        def energy_of(poses: torch.Tensor) -> torch.Tensor:
            e = energy(poses)
            if w > 0:
                e = e + w * (((poses - start) / self.spreads) ** 2).mean(-1).double()
            return e

        t1 = time.perf_counter()
        pose, spread, _ = hierarchical_isa(
            energy_of, start, self.stages, self.cfg.sampler, self.generator, self.spreads,
            lower=self.model.skeleton.lower, upper=self.model.skeleton.upper,
        )
        secs["sampling"] = time.perf_counter() - t1
        e = float(energy_of(pose[None])[0])
        secs.update(energy.seconds)
        secs["total"] = time.perf_counter() - t0
        return FrameOutput(pose.detach(), spread.detach(), e, secs, {"graph_cuts": energy.cuts, "stride": energy.win.stride})


def track(req: TrackRequest, cfg: PoseCutConfig) -> dict:
    """Track a take with PoseCut; writes the contract's result folder (see :func:`run_baseline`)."""
    cfg.validate()
    return run_baseline(req, cfg, "posecut", lambda take, model, key_pose, gen: _PoseCutTracker(take, model, key_pose, gen, cfg))
