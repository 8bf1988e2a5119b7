"""Triangulation of COCO-17 keypoints and inverse kinematics of the 39-DoF skeleton.

* :func:`triangulate_keypoints`: confidence-weighted DLT over the views, keeping a point only
  where two views see it and it reprojects within a bound.
* :func:`initial_global`: the 6 global DoFs from the hips and shoulders (the body's left and up).
* :func:`fit_pose`: batched IK (all key frames at once): Adam by autograd through the skinned
  keypoints on robust 3D and 2D residuals plus a Gaussian prior toward the rest pose, projected
  onto the joint limits with the model's ``clamp`` after every step; the 6 global DoFs first,
  then all 39.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch
from torch import Tensor

from mocap.body import BodyModel, COCO17_NAMES
from mocap.body import kinematics
from mocap.cameras import project, triangulate_dlt
from mocap.energy.keypoint_offsets import offset_keypoints
from mocap.errors import InputError
from mocap.init.config import IKConfig

__all__ = ["Views", "triangulate_keypoints", "initial_global", "fit_pose", "model_keypoints", "rotation_log"]

KP = {n: i for i, n in enumerate(COCO17_NAMES)}
TORSO = [KP[n] for n in ("left_shoulder", "right_shoulder", "left_hip", "right_hip")]


@dataclass
class Views:
    """Calibrated 2D observations of F frames in C views.

    Attributes:
        K: (C, 3, 3); R: (F, C, 3, 3); t: (F, C, 3) pinhole cameras (undistorted) per frame.
        uv: (F, C, 17, 2) pixels; conf: (F, C, 17) confidences (0 = unseen).
    """

    K: Tensor
    R: Tensor
    t: Tensor
    uv: Tensor
    conf: Tensor

    def project(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """World points (F, N, 3) -> pixels (F, C, N, 2) and depth (F, C, N)."""
        return project(X[:, None], self.K[None], self.R, self.t)


def triangulate_keypoints(views: Views, min_confidence: float = 0.3, max_reprojection_px: float = 25.0) -> tuple[Tensor, Tensor]:
    """Confidence-weighted DLT of every keypoint.

    Returns:
        X (F, 17, 3) world points and w (F, 17) their confidence: the mean confidence of the
        views used, 0 where fewer than two views see the point, it lies behind a camera or it
        reprojects farther than ``max_reprojection_px`` in a view that sees it.
    """
    conf = torch.where(views.conf >= min_confidence, views.conf, torch.zeros_like(views.conf))
    seen = conf > 0  # (F, C, 17)
    F, C = conf.shape[:2]
    if C < 2:
        zeros = torch.zeros(F, 17, dtype=views.uv.dtype)
        return torch.zeros(F, 17, 3, dtype=views.uv.dtype), zeros
    K = views.K[None].expand(F, C, 3, 3)
    # a tiny weight keeps the system full rank where a view does not see the point
    X = triangulate_dlt(views.uv, K, views.R, views.t, weights=conf.clamp_min(1e-6))
    uv, depth = views.project(X)
    err = (uv - views.uv).norm(dim=-1)  # (F, C, 17)
    ok = (seen.sum(1) >= 2) & torch.isfinite(X).all(-1)
    ok &= ((depth > 0) | ~seen).all(1)
    ok &= ((err <= max_reprojection_px) | ~seen).all(1)
    w = (conf * seen).sum(1) / seen.sum(1).clamp_min(1)
    X = torch.where(ok[..., None], X, torch.zeros_like(X))
    return X, torch.where(ok, w, torch.zeros_like(w))


def model_keypoints(model: BodyModel, pose: Tensor) -> Tensor:
    """COCO-17 keypoints of the posed model without the mesh: pose (B, 39) -> (B, 17, 3)."""
    R, t, _, _ = kinematics.segment_transforms(pose, model.skeleton)
    return model._keypoints(R, t)


def rotation_log(R: Tensor) -> Tensor:
    """Rotation vectors of rotation matrices: (..., 3, 3) -> (..., 3) (angle in [0, pi])."""
    cos = ((R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1.0, 1.0)
    angle = torch.arccos(cos)
    v = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = torch.sin(angle)
    small = s.abs() < 1e-4
    axis = v / (2 * torch.where(small, torch.ones_like(s), s))[..., None]
    # near pi: the axis from the symmetric part, column of (R + I) with the largest norm
    near_pi = small & (cos < 0)
    if near_pi.any():
        B = (R + torch.eye(3, dtype=R.dtype, device=R.device)) / 2
        col = B.norm(dim=-2).argmax(-1)
        a = torch.gather(B, -1, col[..., None, None].expand(*B.shape[:-1], 1))[..., 0]
        a = a / a.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        axis = torch.where(near_pi[..., None], a, axis)
    out = axis * angle[..., None]
    return torch.where((small & (cos > 0))[..., None], v / 2, out)


def initial_global(model: BodyModel, X: Tensor, w: Tensor) -> Tensor:
    """The 6 global DoFs that bring the rest torso onto the observed hips and shoulders.

    The body's left is (left - right) of hips and shoulders, its up is mid-shoulders minus
    mid-hips made orthogonal to the left; at rest (actor facing -y, x its left, z up) these are
    the x and z axes. X (F, 17, 3), w (F, 17) -> (F, 6); frames without the four torso points
    keep the rest orientation and only move the pelvis where the hips are seen.
    """
    rest = model_keypoints(model, model.rest_pose(1))[0].to(X.dtype)  # (17, 3)
    ls, rs, lh, rh = TORSO
    have = (w[:, TORSO] > 0).all(-1)
    left = (X[:, ls] - X[:, rs]) + (X[:, lh] - X[:, rh])
    up = (X[:, ls] + X[:, rs]) / 2 - (X[:, lh] + X[:, rh]) / 2
    left = left / left.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    up = up - (up * left).sum(-1, keepdim=True) * left
    up = up / up.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    third = torch.linalg.cross(up, left)  # +y at rest (the actor's back)
    R_obs = torch.stack([left, third, up], -1)  # columns: images of x, y, z
    rest_left = (rest[ls] - rest[rs]) + (rest[lh] - rest[rh])
    rest_up = (rest[ls] + rest[rs]) / 2 - (rest[lh] + rest[rh]) / 2
    rest_left = rest_left / rest_left.norm()
    rest_up = rest_up - (rest_up @ rest_left) * rest_left
    rest_up = rest_up / rest_up.norm()
    R_rest = torch.stack([rest_left, torch.linalg.cross(rest_up, rest_left), rest_up], -1)
    Rg = R_obs @ R_rest.T  # (F, 3, 3)
    eye = torch.eye(3, dtype=X.dtype).expand_as(Rg)
    Rg = torch.where(have[:, None, None], Rg, eye)
    c = model.skeleton.root_center.to(X.dtype)
    hips_seen = (w[:, [lh, rh]] > 0).all(-1)
    m_rest = (rest[lh] + rest[rh]) / 2
    m_obs = torch.where(hips_seen[:, None], (X[:, lh] + X[:, rh]) / 2, m_rest.expand(X.shape[0], 3))
    # x -> R (x - c) + c + t: put the rest mid-hip on the observed one
    trans = m_obs - c - (Rg @ (m_rest - c)[:, None])[..., 0]
    return torch.cat([trans, rotation_log(Rg)], -1)


def _robust(r2: Tensor) -> Tensor:
    """Pseudo-Huber of squared normalized residuals: ~r2 near 0, ~2|r| far away."""
    return 2.0 * (torch.sqrt(1.0 + r2) - 1.0)


def keypoint_residuals(
    model: BodyModel, pose: Tensor, X: Tensor | None, w3: Tensor | None, views: Views | None, cfg: IKConfig,
    offsets: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Normalized residual blocks of the IK energy for poses (F, 39).

    ``offsets`` (17, 3): the actor's rest-space keypoint offsets
    (:mod:`mocap.energy.keypoint_offsets`), so the fit aims the detector's keypoints, not anny's.

    Returns r (F, N, D) (N residual blocks of D = 3 entries, 2D ones padded with a zero) and
    their weights (F, N); the energy is sum_n w_n rho(|r_n|^2) + |prior|^2, see
    :func:`keypoint_energy`. The prior is returned as blocks too (weight -1 marks it quadratic).
    """
    kp = model_keypoints(model, pose) if offsets is None else offset_keypoints(model, pose, offsets)  # (F, 17, 3)
    F = pose.shape[0]
    blocks, weights = [], []
    if X is not None and w3 is not None:
        blocks.append((kp - X) / cfg.sigma_3d)
        weights.append(w3)
    if views is not None and cfg.weight_2d > 0:
        uv, depth = views.project(kp)  # (F, C, 17, 2)
        r = ((uv - views.uv) / cfg.sigma_2d).reshape(F, -1, 2)
        blocks.append(torch.cat([r, torch.zeros_like(r[..., :1])], -1))
        weights.append((cfg.weight_2d * views.conf * (depth > 0)).reshape(F, -1))
    prior = (pose[:, 6:] / cfg.prior_sigma).reshape(F, 11, 3)
    blocks.append(prior)
    weights.append(torch.full((F, 11), -1.0, dtype=pose.dtype, device=pose.device))
    return torch.cat(blocks, 1), torch.cat(weights, 1)


def _energy_from_residuals(r: Tensor, w: Tensor) -> Tensor:
    s = (r**2).sum(-1)
    return torch.where(w < 0, s, w.clamp_min(0) * _robust(s)).sum(-1)


def keypoint_energy(
    model: BodyModel, pose: Tensor, X: Tensor | None, w3: Tensor | None, views: Views | None, cfg: IKConfig,
    offsets: Tensor | None = None,
) -> Tensor:
    """Per-frame IK energy (F,) of poses (F, 39): robust 3D + 2D keypoint terms + prior."""
    return _energy_from_residuals(*keypoint_residuals(model, pose, X, w3, views, cfg, offsets))


def _lm(model, pose, X, w3, views, cfg: IKConfig, active: slice, iterations: int, offsets: Tensor | None = None) -> Tensor:
    """Levenberg-Marquardt on the active DoFs (IRLS for the robust terms), batched over frames;
    each step is projected onto the joint limits and kept only where it lowers the energy."""
    F = pose.shape[0]
    mask = torch.zeros(39, dtype=torch.bool)
    mask[active] = True

    def rep(x: Tensor | None, n: int) -> Tensor | None:
        return None if x is None else x.repeat_interleave(n, 0)

    n_act = int(mask.sum())
    act_idx = mask.nonzero()[:, 0]
    X_rep, w_rep = rep(X, n_act + 1), rep(w3, n_act + 1)
    views_rep = None if views is None else Views(
        views.K, rep(views.R, n_act + 1), rep(views.t, n_act + 1), rep(views.uv, n_act + 1), rep(views.conf, n_act + 1)
    )
    h = 1e-3  # forward differences, one batched forward for all active DoFs of all frames

    def jacobian(p: Tensor) -> Tensor:
        """(F, 39) -> (F, M, 39), zero columns for frozen DoFs."""
        probe = p[:, None].repeat(1, n_act + 1, 1)  # (F, 1 + A, 39)
        probe[:, 1:, act_idx] += h * torch.eye(n_act, dtype=p.dtype)
        r_all, _ = keypoint_residuals(model, probe.reshape(-1, 39), X_rep, w_rep, views_rep, cfg, offsets)
        r_all = r_all.reshape(F, n_act + 1, -1)
        Ja = ((r_all[:, 1:] - r_all[:, :1]) / h).transpose(1, 2)  # (F, M, A)
        J = torch.zeros(F, Ja.shape[1], 39, dtype=p.dtype)
        J[..., act_idx] = Ja
        return J

    lam = torch.full((F,), 1e-2, dtype=pose.dtype)
    r, w = keypoint_residuals(model, pose, X, w3, views, cfg, offsets)
    E = _energy_from_residuals(r, w)
    eye = torch.eye(39, dtype=pose.dtype)
    for _ in range(iterations):
        J = jacobian(pose)  # (F, M, 39)
        s = (r**2).sum(-1)
        irls = torch.where(w < 0, torch.ones_like(s), w.clamp_min(0) / torch.sqrt(1.0 + s))  # (F, N)
        sw = irls.sqrt().repeat_interleave(3, dim=1)  # (F, M)
        Jw = J * sw[..., None]
        rw = r.reshape(F, -1) * sw
        A = Jw.transpose(1, 2) @ Jw  # (F, 39, 39)
        g = (Jw.transpose(1, 2) @ rw[..., None])[..., 0]
        A = A * (mask[:, None] & mask[None, :]) + eye * (~mask).to(pose.dtype)  # frozen DoFs: 0 step
        g = g * mask
        while True:
            D = A + lam[:, None, None] * (torch.diagonal(A, dim1=1, dim2=2).clamp_min(1e-6)[..., None] * eye)
            step = -torch.linalg.solve(D, g[..., None])[..., 0]
            cand = model.clamp(pose + step)
            rc, wc = keypoint_residuals(model, cand, X, w3, views, cfg, offsets)
            Ec = _energy_from_residuals(rc, wc)
            better = Ec < E
            if better.any() or (lam > 1e6).all():
                break
            lam = lam * 10
        pose = torch.where(better[:, None], cand, pose)
        r = torch.where(better[:, None, None], rc, r)
        converged = (E - torch.where(better, Ec, E) <= 1e-5 * E).all()
        E = torch.where(better, Ec, E)
        if converged and better.all():
            break
        lam = torch.where(better, (lam / 3).clamp_min(1e-6), lam * 10)
        if (lam > 1e6).all():
            break
    return pose


@contextlib.contextmanager
def torch_threads(count: int = 1):
    """Run small-tensor work on ``count`` threads (0: leave torch's setting). IK ops are on
    ~40 x 39 poses; on the shared 2-core machine two threads made each op ~15x slower (45 s ->
    2.9 s for the same fit), and the phenotype search 12.5 s -> 1.4 s."""
    n = torch.get_num_threads()
    if count > 0:
        torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(n)


one_thread = torch_threads


def fit_pose(
    model: BodyModel,
    X: Tensor | None,
    w3: Tensor | None,
    views: Views | None = None,
    cfg: IKConfig | None = None,
    init: Tensor | None = None,
    offsets: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Inverse kinematics of F frames at once.

    Args:
        X: (F, 17, 3) target keypoints (world) and w3 (F, 17) their weights (0 = unknown), or None.
        views: 2D observations (reprojection term), or None.
        init: (F, 39) starting poses; default: rest joints with :func:`initial_global`.
        offsets: (17, 3) the actor's rest-space keypoint offsets, or None (anny's keypoints).
    Returns:
        pose (F, 39) within the joint limits and its energy (F,).
    """
    cfg = cfg or IKConfig()
    if X is None and views is None:
        raise InputError("inverse kinematics needs 3D or 2D keypoints")
    dtype = model.dtype
    if X is not None:
        X, w3 = X.to(dtype), w3.to(dtype)
        F = X.shape[0]
    else:
        F = views.uv.shape[0]
    if init is None:
        if X is None or not (w3[:, TORSO] > 0).all():
            raise InputError("no starting pose: the hips and shoulders are not triangulated in every frame")
        init = model.rest_pose(F)
        init[:, :6] = initial_global(model, X, w3).to(dtype)
    with one_thread():
        return _fit(model, X, w3, views, cfg, init, offsets)


def _fit(model, X, w3, views, cfg: IKConfig, init: Tensor, offsets: Tensor | None = None) -> tuple[Tensor, Tensor]:
    pose = model.clamp(init.detach().clone().to(model.dtype))
    if cfg.solver == "lm":
        with torch.no_grad():
            if cfg.global_steps > 0:
                pose = _lm(model, pose, X, w3, views, cfg, slice(0, 6), max(1, cfg.global_steps // 10), offsets)
            pose = _lm(model, pose, X, w3, views, cfg, slice(0, 39), cfg.lm_iterations, offsets)
            E = keypoint_energy(model, pose, X, w3, views, cfg, offsets)
        return pose, E
    stages = [(cfg.global_steps, slice(0, 6)), (cfg.steps, slice(0, 39))]
    for steps, sl in stages:
        if steps <= 0:
            continue
        var = pose[:, sl].clone().requires_grad_(True)
        opt = torch.optim.Adam([var], lr=cfg.lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps, eta_min=cfg.lr * 0.05)
        for _ in range(steps):
            full = torch.cat([pose[:, : sl.start], var, pose[:, sl.stop :]], 1)
            E = keypoint_energy(model, full, X, w3, views, cfg, offsets).sum()
            opt.zero_grad()
            E.backward()
            opt.step()
            sched.step()
            with torch.no_grad():
                full = model.clamp(torch.cat([pose[:, : sl.start], var, pose[:, sl.stop :]], 1))
                var.copy_(full[:, sl])
        pose = torch.cat([pose[:, : sl.start], var.detach(), pose[:, sl.stop :]], 1)
    with torch.no_grad():
        E = keypoint_energy(model, pose, X, w3, views, cfg, offsets)
    return pose.detach(), E
