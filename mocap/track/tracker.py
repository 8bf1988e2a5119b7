"""The per-frame tracker (paper section 4): predict, window, sample, refine, judge.

For frame t: start from the AR(3) prediction of the previous poses; take each camera's bounding
rectangle from the previous silhouette moved by the mean optical flow; build the frame's
observation (colours, psi_b from the warped background model, foreground models); optimize
E_opt by hierarchical ISA, every iteration's particles scored in one batched call; refine by
gradients (contour data term + L1/AR(3) prior); judge the frame and re-initialize it when lost.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch

from mocap.body import BodyModel
from mocap.body.partition import resolve_partition
from mocap.cameras import project
from mocap.energy import PoseEnergy, build_observation, soft_model_view_from_verts
from mocap.energy.keypoints import keypoint_term
from mocap.energy.contact import ANKLES, contact_anchors, contact_term
from mocap.energy.keypoint_offsets import offset_keypoints
from mocap.init.ik import model_keypoints
from mocap.optimize import hierarchical_isa, initial_spreads, refine_pose
from mocap.optimize.regularizer import ar_prediction
from mocap.take import Take
from mocap.track.appearance import TakeAppearance
from mocap.track.config import TrackConfig
from mocap.track.partial import PartRasterizer
from mocap.track.window import mean_flow, project_bbox, windows


@dataclass
class FrameResult:
    """What the tracker keeps of one frame."""

    t: int
    pose: torch.Tensor  # (39,)
    uncertainty: torch.Tensor  # (39,) particle spread of the last ISA iteration
    energy: float
    lost: bool
    recovered: bool
    seconds: dict[str, float] = field(default_factory=dict)
    confidence: float = 1.0  # reference energy level / this frame's energy, at most 1
    reinit: str = ""  # lost frames: which candidate was kept ("tracked", "wide", "keypoints")
    contact_feet: int = 0  # feet pinned by the foot-contact term at this frame
    refined: bool = False  # the gradient refinement's pose was kept (see TrackConfig.refine_keep_ratio)


class Tracker:
    """Tracks a take frame by frame with fixed appearance models."""

    def __init__(self, take: Take, model: BodyModel, appearance: TakeAppearance, cfg: TrackConfig, generator: torch.Generator):
        self.take = take
        self.model = model
        self.appearance = appearance
        self.cfg = cfg
        self.generator = generator
        self.stages = resolve_partition(cfg.sampler.partition)
        self.spreads = initial_spreads(cfg.sampler.isa, model.dtype)
        self._prev_gray: dict[str, np.ndarray] = {}
        self._energy_history: list[float] = []
        self.keypoints = self._make_keypoints()
        self.kp_offsets: torch.Tensor | None = None  # (17, 3) rest-space, from calibrate_keypoints
        self.stand_height: float | None = None  # ankle z when standing (key frames), for foot contact
        self._ankles: list[torch.Tensor] = []  # (2, 3) per finished frame, for the contact anchors
        self.proposer = None
        if self.keypoints is not None and self.cfg.loss.enabled and self.cfg.loss.keypoints != "never":
            from mocap.track.keypoints import KeypointProposer

            self.proposer = KeypointProposer(self.keypoints, self.model)

    def _make_keypoints(self):
        """The per-frame keypoint detections, when the keypoint term or the re-initialization uses
        them (None: neither does, or re-initialization 'auto' without MediaPipe)."""
        from mocap.errors import InputError
        from mocap.init.config import KeypointConfig
        from mocap.init.keypoints import INSTALL_HINT
        from mocap.track.keypoints import FrameKeypoints, keypoints_available

        kc = self.cfg.keypoints
        term = kc.weight > 0
        mode = self.cfg.loss.keypoints if self.cfg.loss.enabled else "never"
        if not term and mode == "never":
            return None
        if not keypoints_available():
            if term or mode == "always":
                what, off = ("keypoints.weight > 0", "keypoints.weight=0") if term else ("loss.keypoints=always", "loss.keypoints=auto")
                raise InputError(f"{what} needs MediaPipe: {INSTALL_HINT}, or set {off}")
            return None
        return FrameKeypoints(self.take, KeypointConfig(kc.model_complexity, kc.min_confidence))

    def calibrate_keypoints(self, key_poses: dict[int, torch.Tensor]) -> torch.Tensor | None:
        """Fit the actor's keypoint offsets (mocap.energy.keypoint_offsets) at the key frames, where
        the pose is known; the keypoint term uses them from then on. Returns (17, 3) metres or None."""
        kc = self.cfg.keypoints
        if self.keypoints is None or kc.weight <= 0 or not kc.offsets or not key_poses:
            return None
        from mocap.energy.keypoint_offsets import fit_keypoint_offsets

        frames = sorted(key_poses)
        sigma = kc.sigma * self.take.cameras[0].height
        obs = [self.keypoints.observation(t, sigma) for t in frames]
        poses = torch.stack([key_poses[t].to(self.model.dtype) for t in frames])
        self.kp_offsets = fit_keypoint_offsets(self.model, poses, obs, prior=kc.offset_prior)
        if self.proposer is not None:  # re-initialization aims the same keypoints as the term
            self.proposer.offsets = self.kp_offsets
        return self.kp_offsets

    def set_stand_height(self, key_poses: dict[int, torch.Tensor]) -> float | None:
        """The standing ankle height: the lower ankle at the key frames (the capture guide asks for
        the actor standing on the ground there)."""
        if not key_poses:
            return None
        from mocap.energy.contact import ANKLES

        poses = torch.stack([p.to(self.model.dtype) for p in key_poses.values()])
        self.stand_height = float(model_keypoints(self.model, poses)[:, list(ANKLES), 2].min())
        return self.stand_height

    def observe_pose(self, pose: torch.Tensor) -> None:
        """Record a finished frame's pose (39,) (tracked, registered, or replayed on resume)."""
        from mocap.energy.contact import ANKLES

        with torch.no_grad():
            self._ankles.append(model_keypoints(self.model, pose.to(self.model.dtype)[None])[0, list(ANKLES)])

    def close(self) -> None:
        """Release the keypoint detector."""
        if self.keypoints is not None:
            self.keypoints.close()

    # ------------------------------------------------------------------ per-frame inputs
    def _gray(self, name: str, t: int) -> np.ndarray:
        return cv2.cvtColor(self.take.frame(name, t), cv2.COLOR_RGB2GRAY)

    def frame_windows(self, t: int, prev_pose: torch.Tensor, prev_t: int | None):
        """Bounding rectangles of frame t from the pose at prev_t (or t) and the mean flow."""
        cams_prev = self.take.cameras.stack(self.take.camera_frames(prev_t if prev_t is not None else t))
        verts = self.model.vertices(prev_pose[None])[0]
        uv, depth = project(verts[None], cams_prev.K, cams_prev.R, cams_prev.t)  # (C, V, 2)
        boxes = project_bbox(uv, depth > 0)
        wcfg = self.cfg.window
        if wcfg.use_flow and prev_t is not None and prev_t != t:
            idx = torch.linspace(0, verts.shape[0] - 1, wcfg.flow_points).long()
            for c, name in enumerate(self.take.names):
                g0 = self._gray(name, prev_t)
                g1 = self._gray(name, t)
                pts = uv[c, idx].numpy()
                H, W = g0.shape
                inside = (pts[:, 0] >= 0) & (pts[:, 0] < W) & (pts[:, 1] >= 0) & (pts[:, 1] < H)
                d = mean_flow(g0, g1, pts[inside])
                boxes[c] += torch.tensor([d[0], d[1], d[0], d[1]], dtype=boxes.dtype)
        cam0 = self.take.cameras[0]
        return windows(boxes, (cam0.height, cam0.width), wcfg)

    def observation(self, t: int, rects, size, origin, prev_pose: torch.Tensor):
        cams = self.take.cameras.stack(self.take.camera_frames(t))
        imgs = self.take.frames(t)
        images = [torch.from_numpy(im).float() / 255.0 for im in imgs]
        psi_b = None
        if self.appearance.backgrounds is not None:
            psi_b = []
            # where the character may be now (left out of the warp's features): the window
            for c, name in enumerate(self.take.names):
                mask = np.zeros(imgs[c].shape[:2], bool)
                x0, y0, x1, y1 = [int(v) for v in rects[c]]
                mask[y0:y1, x0:x1] = True
                fb = self.appearance.backgrounds[name].for_frame(t, images[c], mask, roi=(x0, y0, x1, y1))
                psi_b.append(fb.psi_b)
        return build_observation(
            images, origin, size, self.cfg.window.stride, cams.K.float(), cams.R.float(), cams.t.float(),
            self.appearance.foreground, psi_b, rects=rects, tau=self.cfg.energy.tau,
        ), cams, imgs

    # ------------------------------------------------------------------ one frame
    def predict(self, history: list[torch.Tensor]) -> torch.Tensor:
        if self.cfg.prediction == "previous" or len(history) < 2:
            return history[-1].clone()
        return self.model.clamp(ar_prediction(history, tuple(self.cfg.refine.ar_coeffs)))

    def track_frame(self, t: int, history: list[torch.Tensor], prev_t: int | None) -> FrameResult:
        """Optimize frame t given the poses of the previous frames (oldest first)."""
        secs: dict[str, float] = {}
        t0 = time.perf_counter()
        start = self.predict(history)
        rects, size, origin = self.frame_windows(t, history[-1], prev_t)
        obs, cams, imgs = self.observation(t, rects, size, origin, history[-1])
        part = PartRasterizer(self.model) if self.cfg.sampler.render_static_once else None
        energy = PoseEnergy(self.model.faces, obs, self.cfg.energy, rasterize=part)
        secs["observation"] = time.perf_counter() - t0

        prior_w = self.cfg.sampler.prior_weight
        spreads = self.spreads
        kp_w = self.cfg.keypoints.weight
        kp_obs = None
        if kp_w > 0:
            kp_obs = self.keypoints.observation(t, self.cfg.keypoints.sigma * self.take.cameras[0].height)
        secs["keypoints"] = time.perf_counter() - t0 - secs["observation"]

        def kp_energy(poses: torch.Tensor) -> torch.Tensor:  # (B, 39) -> (B,)
            return kp_w * keypoint_term(offset_keypoints(self.model, poses, self.kp_offsets), kp_obs)

        cc = self.cfg.contact
        contact = None
        if cc.weight > 0 and self.stand_height is not None and len(self._ankles) >= 2:
            anchors, active = contact_anchors(torch.stack(self._ankles), self.stand_height, cc.height_margin, cc.max_speed)
            if active.any():
                contact = (anchors, active)

        def contact_energy(poses: torch.Tensor) -> torch.Tensor:  # (B, 39) -> (B,)
            ankles = model_keypoints(self.model, poses)[:, list(ANKLES)]
            return cc.weight * contact_term(ankles, contact[0], contact[1], cc.scale)

        def appearance_of(poses: torch.Tensor) -> torch.Tensor:  # (B, 39) -> (B,) E_opt alone
            if part is not None:
                part.set_batch(poses)
            return energy(self.model.vertices(poses)).total

        def data_of(poses: torch.Tensor) -> torch.Tensor:  # (B, 39) -> (B,) every term but the prior
            e = appearance_of(poses)
            if kp_obs is not None:
                e = e + kp_energy(poses).to(e.dtype)
            if contact is not None:
                e = e + contact_energy(poses).to(e.dtype)
            return e

        def energy_around(centre: torch.Tensor):
            def energy_of(poses: torch.Tensor) -> torch.Tensor:  # (B, 39) -> (B,)
                e = data_of(poses)
                if prior_w > 0:  # keeps DoFs the images barely constrain from random-walking
                    e = e + prior_w * (((poses - centre) / spreads) ** 2).mean(-1)
                return e

            return energy_of

        energy_of = energy_around(start)

        pose, spread = start, torch.zeros(39, dtype=start.dtype)
        t1 = time.perf_counter()
        if self.cfg.sampler.enabled:
            pose, spread, _ = self._sample(energy_of, start, 1.0)
        secs["sampling"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        was_refined = False
        if self.cfg.use_refine:
            extra = None
            w_soft = self.cfg.refine_soft_model_view
            if w_soft > 0 or kp_obs is not None or contact is not None:
                faces, sigma = self.model.faces, self.cfg.refine_soft_sigma

                def extra(p: torch.Tensor) -> torch.Tensor:  # (1, 39) -> (): soft eq. (6) and/or E_kp
                    e = p.new_zeros(())
                    if w_soft > 0:  # mean over cameras
                        e = e + w_soft * soft_model_view_from_verts(self.model.vertices(p), faces, obs, sigma).mean()
                    if kp_obs is not None:
                        e = e + kp_energy(p).sum()
                    if contact is not None:
                        e = e + contact_energy(p).sum()
                    return e

            res = refine_pose(self.model, pose, cams, imgs, history, self.cfg.refine, extra_energy=extra)
            refined = res.pose
            # keep the refinement only when it does not break the appearance energy badly
            ratio = self.cfg.refine_keep_ratio
            keep = ratio is None or not self.cfg.sampler.enabled
            if not keep:
                e_s, e_r = energy_of(torch.stack([pose, refined])).tolist()
                keep = e_r <= e_s * ratio
            if keep:
                pose, was_refined = refined, True
        secs["refinement"] = time.perf_counter() - t2
        e = float(energy_of(pose[None])[0])
        # the loss signal: E_opt alone by default, since the keypoint term grows with detection
        # noise, not with tracking error, and judged most later frames lost (see LossConfig.signal)
        by_appearance = self.cfg.loss.signal == "appearance"
        sig = float(appearance_of(pose[None])[0]) if by_appearance else e
        lost = recovered = False
        kept = ""
        level = self.energy_level()
        if self.cfg.loss.enabled and self.cfg.sampler.enabled and level is not None:
            if sig > self.cfg.loss.energy_ratio * level:
                lost = True
                t3 = time.perf_counter()
                # candidates, each sampled with the prior around its own proposal but compared by
                # the data terms alone: with each candidate's own prior, a proposal paid no prior
                # at all and won (walk, frame 61: a keypoint fit 34 cm off replaced a 3 cm track)
                best = ("tracked", pose, spread, float(data_of(pose[None])[0]))
                kp_then = model_keypoints(self.model, start[None])[0]  # (17, 3) of the prediction

                def plausible(cand: torch.Tensor) -> bool:
                    # a body does not jump between frames: the keypoints on average stay near the
                    # prediction's (walk, frame 61: a fit to a bad detection, turned about the pelvis,
                    # moved them by 27 cm on average, the pelvis by 1.9 cm, and still scored lower;
                    # the kept recoveries of that run moved them by 4-6 cm)
                    kp = model_keypoints(self.model, cand[None])[0]
                    return float((kp - kp_then).norm(dim=-1).mean()) <= self.cfg.loss.max_jump

                proposal = self.proposer.propose(t, pose) if self.proposer is not None else None
                if proposal is not None:
                    cand, cspread, _ = self._sample(energy_around(proposal), proposal, 1.0)
                    ec = float(data_of(cand[None])[0])
                    if ec < best[3] and plausible(cand):
                        best = ("keypoints", cand, cspread, ec)
                if proposal is None or self.cfg.loss.wide_with_keypoints:
                    cand, cspread, _ = self._sample(energy_of, history[-1], self.cfg.loss.reinit_spread)
                    ec = float(data_of(cand[None])[0])
                    if ec < best[3] and plausible(cand):
                        best = ("wide", cand, cspread, ec)
                kept, pose, spread, _ = best
                e = float(energy_of(pose[None])[0])
                sig = float(appearance_of(pose[None])[0]) if by_appearance else e
                recovered = sig <= self.cfg.loss.energy_ratio * level
                secs["reinit"] = time.perf_counter() - t3
        self._energy_history.append(sig)
        secs["raster"] = energy.timings["raster"]
        secs["energy"] = energy.timings["energy"]
        secs["total"] = time.perf_counter() - t0
        conf = 1.0 if level is None else float(min(1.0, level / max(sig, 1e-12)))
        feet = 0 if contact is None else int(contact[1].sum())
        if kept and kept != "tracked":
            was_refined = False  # a re-initialization candidate replaced the refined pose
        return FrameResult(t, pose.detach(), spread.detach(), e, lost, recovered, secs, conf, kept, feet, was_refined)

    def energy_level(self) -> float | None:
        """The reference energy a frame is judged against (None before 3 tracked frames)."""
        hist = [x for x in self._energy_history if np.isfinite(x)]
        if len(hist) < 3:
            return None
        n = self.cfg.loss.history
        return float(np.median(hist[:n] if self.cfg.loss.reference == "anchored" else hist[-n:]))

    def _sample(self, energy_of, start: torch.Tensor, scale: float):
        lower = self.model.skeleton.lower
        upper = self.model.skeleton.upper
        return hierarchical_isa(
            energy_of, start, self.stages, self.cfg.sampler.isa, self.generator,
            self.spreads * scale, lower=lower, upper=upper,
        )
