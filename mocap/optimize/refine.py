"""Gradient-based pose refinement, eq. (8) of the paper: E = E_data + lambda_reg E_reg.

E_data (eq. 9): the posed model's contour points (mesh points on its projected outline, see
:mod:`~mocap.optimize.contour`) are matched to image edges along their outline normals
(:func:`~mocap.optimize.edges.find_edge_correspondences`); each matched pixel gives a camera ray
L = (d, m) in Plücker coordinates, and

    E_data = sum over matches of || s (v(chi) x d - m) ||^2

is the squared distance of the contour point to its ray (times ``distance_scale`` s, i.e. in
centimetres by default, and averaged over the matches by default so that lambda_reg keeps its
meaning whatever the number of contour points). E_reg (eq. 10) is in
:mod:`~mocap.optimize.regularizer`.

Correspondences are found again at every outer iteration (an ICP-like loop). Per outer iteration
the solver is either

* ``"shooting"`` (the paper): E_data is linearized around the current pose (Gauss-Newton, the
  analytic Jacobian of the skinned vertices), which turns E into an L1-regularized quadratic
  solved by coordinate descent with soft-thresholding (:mod:`~mocap.optimize.shooting`), warm-
  started from the current pose, joint limits kept per coordinate; the step is halved until the
  true E (fixed correspondences) decreases; or
* ``"adam"`` / ``"lbfgs"``: a torch optimizer on the full objective by autograd through the
  skinning (L1 by its subgradient), projected onto the joint limits after each step.

An extra differentiable term ``extra_energy(pose (1, 39)) -> ()`` (e.g. the soft model-view term)
can be added to the objective; the shooting solver models it to second order (autograd Hessian,
projected to PSD).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, Callable, Literal, NamedTuple

import torch
from torch import Tensor

from mocap.cameras import pixel_rays, plucker
from mocap.config import param
from mocap.errors import ConfigError, InputError
from mocap.optimize.contour import ContourPoints, contour_points, contour_points_3d
from mocap.optimize.edges import EdgeMap, edge_map, find_edge_correspondences
from mocap.optimize.regularizer import ar_prediction, regularizer_energy
from mocap.optimize.shooting import shooting

__all__ = [
    "RefineConfig",
    "RefineResult",
    "Correspondences",
    "find_correspondences",
    "data_energy",
    "data_linearization",
    "refine_objective",
    "refine_pose",
]

ExtraEnergy = Callable[[Tensor], Tensor]


@dataclasses.dataclass
class RefineConfig:
    """Gradient refinement of the pose (paper section 4.3, eqs. 8-10)."""

    lambda_reg: float = param(3.0, "lambda_reg of eq. (8), the weight of E_reg", "paper")
    l1_weight: float = param(1.0, "weight of ||chi - chi_(t-1)||_1 inside E_reg", "chosen")
    ar_weight: float = param(1.0, "weight of the distance to the AR prediction inside E_reg", "chosen")
    ar_coeffs: tuple[float, float, float] = param(
        (3.0, -3.0, 1.0), "AR(3) coefficients of chi_(t-1), chi_(t-2), chi_(t-3) (3,-3,1: constant acceleration)", "chosen"
    )
    l2_squared: bool = param(True, "squared (true) or plain Euclidean norm to the AR prediction", "chosen")
    solver: Literal["shooting", "adam", "lbfgs"] = param(
        "shooting", "'shooting': Gauss-Newton + L1 coordinate descent (paper); 'adam' / 'lbfgs': autograd", "paper"
    )
    outer_iterations: int = param(5, "correspondence search + solve rounds", "chosen")
    sweeps: int = param(100, "shooting: coordinate-descent passes per round at most", "chosen")
    tol: float = param(1e-7, "stop when no DoF moves more than this (radians / metres)", "chosen")
    damping: float = param(1e-3, "shooting: Levenberg-Marquardt damping, fraction of diag(J^T J)", "chosen")
    max_halvings: int = param(8, "shooting: step halvings until E decreases, then the round fails", "chosen")
    torch_steps: int = param(30, "adam / lbfgs: optimizer steps per round", "chosen")
    adam_lr: float = param(0.005, "adam: learning rate (radians / metres per step)", "chosen")
    lbfgs_lr: float = param(1.0, "lbfgs: learning rate (strong Wolfe line search)", "chosen")
    distance_scale: float = param(100.0, "E_data: point-ray distances are multiplied by this (100: centimetres)", "chosen")
    data_reduction: Literal["mean", "sum"] = param("mean", "E_data: mean or sum over the matches", "chosen")
    min_matches: int = param(10, "below this many matches the pose is left as it is", "chosen")
    window: float = param(15.0, "edge search: +-pixels along the outline normal", "chosen")
    search_step: float = param(0.5, "edge search: sample spacing along the normal (pixels)", "chosen")
    max_angle_deg: float = param(45.0, "edge search: largest angle between image gradient and normal", "chosen")
    inner_offset: float = param(3.0, "edge search: pixels inside the outline where colours are compared", "chosen")
    colour_sigma: float = param(0.2, "edge search: colour difference scale (RGB in [0, 1])", "chosen")
    w_orient: float = param(1.0, "edge search: weight of the orientation agreement", "chosen")
    w_colour: float = param(1.0, "edge search: weight of the colour agreement", "chosen")
    w_dist: float = param(0.5, "edge search: penalty on the offset (fraction of the window)", "chosen")
    canny_low: float = param(40.0, "Canny lower hysteresis threshold (grey 0-255)", "chosen")
    canny_high: float = param(120.0, "Canny upper hysteresis threshold (grey 0-255)", "chosen")
    blur_sigma: float = param(1.0, "Gaussian blur before Canny and the gradient (pixels)", "chosen")
    use_extra_energy: bool = param(True, "add the caller's extra_energy term when one is given", "chosen")
    extra_weight: float = param(1.0, "weight of the extra term", "chosen")
    extra_hessian: bool = param(True, "shooting: model the extra term by its autograd Hessian (else its gradient only)", "chosen")

    def validate(self) -> None:
        if self.solver not in ("shooting", "adam", "lbfgs"):
            raise ConfigError(f"refine solver must be 'shooting', 'adam' or 'lbfgs', got {self.solver!r}")
        if self.data_reduction not in ("mean", "sum"):
            raise ConfigError(f"refine data_reduction must be 'mean' or 'sum', got {self.data_reduction!r}")
        if len(self.ar_coeffs) != 3:
            raise ConfigError(f"refine ar_coeffs must have 3 entries, got {len(self.ar_coeffs)}")
        if self.lambda_reg < 0 or self.l1_weight < 0 or self.ar_weight < 0:
            raise ConfigError("refine lambda_reg, l1_weight and ar_weight must be >= 0")
        if self.window <= 0 or self.search_step <= 0:
            raise ConfigError("refine window and search_step must be > 0")
        if self.outer_iterations < 1:
            raise ConfigError(f"refine outer_iterations must be >= 1, got {self.outer_iterations}")


class Correspondences(NamedTuple):
    """M contour-point-to-ray matches over all cameras.

    vidx (M, 2), alpha (M,): the mesh points; lines (M, 6): Plücker rays (d, m) of the matched
    pixels; camera (M,) long; uv_model (M, 2): the contour points' pixels; uv_image (M, 2): the
    matched edge pixels.
    """

    vidx: Tensor
    alpha: Tensor
    lines: Tensor
    camera: Tensor
    uv_model: Tensor
    uv_image: Tensor

    @property
    def count(self) -> int:
        return int(self.vidx.shape[0])


class RefineResult(NamedTuple):
    """pose (39,): the pose of lowest E, each candidate (start, after every round) judged with
    the correspondences found at it; energy_before: E of the start pose; energy_after: E of
    ``pose``; n_matches: matches at ``pose``; energies: E after every round at that round's
    correspondences; rounds: solver rounds run."""

    pose: Tensor
    energy_before: float
    energy_after: float
    n_matches: int
    energies: list[float]
    rounds: int


# ----------------------------------------------------------------------------- correspondences


def _edge_maps(frames, cfg: RefineConfig) -> list[EdgeMap]:
    if isinstance(frames, EdgeMap):
        frames = [frames]
    if isinstance(frames, Tensor) and frames.dim() == 3:
        frames = [frames]
    out = []
    for f in frames:
        out.append(f if isinstance(f, EdgeMap) else edge_map(f, cfg.canny_low, cfg.canny_high, cfg.blur_sigma))
    return out


def find_correspondences(
    verts: Tensor,
    contour: ContourPoints,
    cams,
    maps: Sequence[EdgeMap],
    cfg: RefineConfig,
    dist: Tensor | None = None,
    vertex_colours: Tensor | None = None,
) -> Correspondences:
    """Match the contour points of every camera to edges and turn the matches into rays.

    verts (V, 3) posed; contour: ContourPoints of C cameras; cams: K (C, 3, 3), R (C, 3, 3),
    t (C, 3); maps: C edge maps; dist: (C, 5) or None; vertex_colours: (V, 3) expected colours
    (the colour reference of the search) or None (image colour inside the model outline).
    """
    C = contour.uv.shape[0]
    if len(maps) != C or cams.K.shape[0] != C:
        raise InputError(f"refine: {C} cameras of contour points, {len(maps)} images, {cams.K.shape[0]} cameras")
    parts: list[tuple[Tensor, ...]] = []
    for c in range(C):  # a handful of cameras; everything per point is batched
        m = contour.mask[c]
        vidx, alpha = contour.vidx[c][m], contour.alpha[c][m]
        uv, normal = contour.uv[c][m], contour.normal[c][m]
        ref = None
        if vertex_colours is not None:
            ref = contour_points_3d(vertex_colours.to(uv.dtype), vidx, alpha)
        em = maps[c]
        matched, valid = find_edge_correspondences(
            uv, normal, em.edges, em.angle, em.image,
            window=cfg.window, step=cfg.search_step, max_angle_deg=cfg.max_angle_deg,
            inner_offset=cfg.inner_offset, ref_colour=ref, colour_sigma=cfg.colour_sigma,
            w_orient=cfg.w_orient, w_colour=cfg.w_colour, w_dist=cfg.w_dist,
        )  # fmt: skip
        matched = matched[valid].to(verts.dtype)
        d = None if dist is None else dist[c].to(verts.dtype)
        origin, direction = pixel_rays(matched, cams.K[c].to(verts.dtype), cams.R[c].to(verts.dtype), cams.t[c].to(verts.dtype), d)
        lines = plucker(origin, direction)
        cam = torch.full((matched.shape[0],), c, dtype=torch.long, device=verts.device)
        parts.append((vidx[valid], alpha[valid].to(verts.dtype), lines, cam, uv[valid].to(verts.dtype), matched))
    fields = [torch.cat([p[i] for p in parts]) for i in range(6)]
    return Correspondences(*fields)


# ----------------------------------------------------------------------------- energies


def _data_weight(n: int, cfg: RefineConfig) -> float:
    return 1.0 / max(n, 1) if cfg.data_reduction == "mean" else 1.0


def _residuals(verts: Tensor, corr: Correspondences, scale: float) -> Tensor:
    """s (P x d - m) per match: verts (..., V, 3) -> (..., M, 3)."""
    P = contour_points_3d(verts, corr.vidx, corr.alpha)
    d, m = corr.lines[:, :3], corr.lines[:, 3:]
    return scale * (torch.linalg.cross(P, d.expand_as(P), dim=-1) - m)


def data_energy(verts: Tensor, corr: Correspondences, cfg: RefineConfig) -> Tensor:
    """E_data (eq. 9) of posed vertices (..., V, 3) for fixed correspondences -> (...)."""
    r = _residuals(verts, corr, cfg.distance_scale)
    return _data_weight(corr.count, cfg) * (r * r).sum((-1, -2))


def refine_objective(
    model,
    pose: Tensor,
    corr: Correspondences,
    previous: Tensor | None,
    prediction: Tensor | None,
    cfg: RefineConfig,
    extra_energy: ExtraEnergy | None = None,
) -> Tensor:
    """E = E_data + lambda_reg E_reg (+ extra) of one pose (39,) -> (), differentiable."""
    verts = model.vertices(pose[None])[0]
    e = data_energy(verts, corr, cfg)
    e = e + cfg.lambda_reg * regularizer_energy(pose, previous, prediction, cfg.l1_weight, cfg.ar_weight, cfg.l2_squared)
    if extra_energy is not None:
        e = e + cfg.extra_weight * extra_energy(pose[None]).reshape(())
    return e


# ----------------------------------------------------------------------------- solvers


def _psd(H: Tensor) -> Tensor:
    H = 0.5 * (H + H.T)
    evals, evecs = torch.linalg.eigh(H)
    return (evecs * evals.clamp_min(0)) @ evecs.T


def data_linearization(model, pose: Tensor, corr: Correspondences, cfg: RefineConfig) -> tuple[Tensor, Tensor]:
    """Gauss-Newton linearization of the E_data residuals at a pose (39,).

    Returns r0 (3M,) and A (3M, 39) with ``r(pose + d) ~= r0 + A d``, from the analytic Jacobian
    of the skinned vertices (``model.jacobian``); E_data = w ||r||^2 with w = 1/M (mean) or 1.
    """
    with torch.no_grad():
        verts, Jv = model.jacobian(pose[None])
        verts, Jv = verts[0], Jv[0]  # (V, 3), (V, 3, D)
        a = corr.alpha.to(Jv.dtype)[:, None, None]
        JP = (1 - a) * Jv[corr.vidx[:, 0]] + a * Jv[corr.vidx[:, 1]]  # (M, 3, D)
        d = corr.lines[:, :3].to(Jv.dtype)
        # d/dchi of (P x d) = (dP/dchi) x d, column by column
        JR = torch.linalg.cross(JP.transpose(1, 2), d[:, None, :].expand(-1, JP.shape[2], -1), dim=-1)
        A = cfg.distance_scale * JR.transpose(1, 2).reshape(-1, JR.shape[1])
        r0 = _residuals(verts, corr, cfg.distance_scale).reshape(-1)
    return r0, A


def _shooting_round(model, x: Tensor, corr, previous, prediction, cfg, extra, lower, upper, e_now: float):
    """One Gauss-Newton + shooting step from x; returns (new x, its E) (x itself if none helps)."""
    dt = torch.float64
    r0, A = data_linearization(model, x, corr, cfg)
    r0, A = r0.to(dt), A.to(dt)
    D = x.shape[0]
    xd = x.detach().to(dt)
    w = _data_weight(corr.count, cfg)
    AtA = A.T @ A
    Q = 2 * w * AtA
    q = 2 * w * (AtA @ xd - A.T @ r0)
    # Levenberg-Marquardt: a trust region scaled like the data curvature keeps the linearization honest
    mu = cfg.damping * (torch.diagonal(Q) + 1e-9 * (torch.diagonal(Q).max() + 1.0))
    Q = Q + 2 * torch.diag(mu)
    q = q + 2 * mu * xd
    lam = cfg.lambda_reg
    if prediction is not None and cfg.ar_weight > 0:
        h = prediction.detach().to(dt)
        if cfg.l2_squared:
            rho = lam * cfg.ar_weight
        else:  # majorize ||z|| by (||z||^2 + ||z0||^2) / (2 ||z0||) at the current pose
            rho = lam * cfg.ar_weight / (2 * max(float(torch.linalg.vector_norm(xd - h)), 1e-6))
        Q = Q + 2 * rho * torch.eye(D, dtype=dt)
        q = q + 2 * rho * h
    if extra is not None:
        xe = x.detach().clone().requires_grad_(True)
        f = lambda p: cfg.extra_weight * extra(p[None]).reshape(())  # noqa: E731
        g = torch.autograd.grad(f(xe), xe)[0].to(dt)
        q = q - g
        if cfg.extra_hessian:  # second-order model of the term (PSD part), else gradient only
            H = _psd(torch.autograd.functional.hessian(f, x.detach()).to(dt))
            Q = Q + H
            q = q + H @ xd
    if previous is not None and cfg.l1_weight > 0:
        l1, center = lam * cfg.l1_weight, previous.detach().to(dt)
    else:
        l1, center = 0.0, xd
    x_new, _ = shooting(Q, q, l1, center, xd, lower.to(dt), upper.to(dt), sweeps=cfg.sweeps, tol=cfg.tol * 1e-2)
    step = x_new.to(x.dtype) - x.detach()
    for _ in range(cfg.max_halvings + 1):
        cand = x.detach() + step
        with torch.no_grad():
            e = float(refine_objective(model, cand, corr, previous, prediction, cfg, extra))
        if e < e_now:
            return cand, e
        step = 0.5 * step
    return x.detach(), e_now


def _torch_round(model, x: Tensor, corr, previous, prediction, cfg, extra, lower, upper, e_now: float):
    """cfg.torch_steps steps of Adam or LBFGS on E with fixed correspondences, projected to limits."""
    var = x.detach().clone().requires_grad_(True)

    def objective() -> Tensor:
        return refine_objective(model, var, corr, previous, prediction, cfg, extra)

    if cfg.solver == "adam":
        opt = torch.optim.Adam([var], lr=cfg.adam_lr)
        for _ in range(cfg.torch_steps):
            opt.zero_grad()
            objective().backward()
            opt.step()
            with torch.no_grad():
                var.copy_(torch.maximum(torch.minimum(var, upper), lower))
    else:
        opt = torch.optim.LBFGS([var], lr=cfg.lbfgs_lr, max_iter=cfg.torch_steps, line_search_fn="strong_wolfe")

        def closure() -> Tensor:
            opt.zero_grad()
            e = objective()
            e.backward()
            return e

        opt.step(closure)
        with torch.no_grad():
            var.copy_(torch.maximum(torch.minimum(var, upper), lower))
    with torch.no_grad():
        e = float(objective())
    if e < e_now:
        return var.detach(), e
    return x.detach(), e_now


# ----------------------------------------------------------------------------- entry point


def refine_pose(
    model,
    pose: Tensor,
    cams,
    frames,
    history: Sequence[Tensor] = (),
    cfg: RefineConfig | None = None,
    extra_energy: ExtraEnergy | None = None,
    silhouette_fn: Callable[..., Any] | None = None,
    dist: Tensor | None = None,
    vertex_colours: Tensor | None = None,
) -> RefineResult:
    """Refine one frame's pose against the image edges of all cameras, eq. (8).

    Args:
        model: the BodyModel; pose: (39,) start (e.g. the ISA estimate).
        cams: K (C, 3, 3), R (C, 3, 3), t (C, 3) of this frame (e.g. ``CameraSet.stack(frame)``).
        frames: the C images, (C, H, W, 3) float in [0, 1], a list of uint8/float (H, W, 3)
            arrays, or a list of precomputed :class:`EdgeMap`.
        history: previous poses (D,), oldest first (chi_(t-1) last); may be empty.
        cfg: the refinement config; extra_energy: optional ``fn(pose (1, 39)) -> ()`` added to E.
        silhouette_fn: contour extraction (default ``renderers.silhouette_contour``), see
            :func:`~mocap.optimize.contour.contour_points`.
        dist: (C, 5) lens distortion or None; vertex_colours: (V, 3) colour reference of the
            edge search or None.
    Returns:
        RefineResult.
    """
    cfg = cfg or RefineConfig()
    cfg.validate()
    x = model.check_pose(pose)[0].detach().clone()
    lower = model.skeleton.lower.to(x)
    upper = model.skeleton.upper.to(x)
    x = torch.maximum(torch.minimum(x, upper), lower)
    maps = _edge_maps(frames, cfg)
    size = tuple(maps[0].edges.shape)
    hist = [torch.as_tensor(h, dtype=x.dtype, device=x.device).reshape(-1) for h in history]
    previous = hist[-1] if hist else None
    prediction = ar_prediction(hist, cfg.ar_coeffs) if cfg.ar_weight > 0 else None
    extra = extra_energy if (cfg.use_extra_energy and extra_energy is not None) else None
    round_fn = _shooting_round if cfg.solver == "shooting" else _torch_round

    def correspond(p: Tensor) -> Correspondences:
        with torch.no_grad():
            verts = model.vertices(p[None])[0]
        contour = contour_points(model, verts, None, cams, size, silhouette_fn=silhouette_fn)
        return find_correspondences(verts, contour, cams, maps, cfg, dist, vertex_colours)

    def energy(p: Tensor, corr: Correspondences) -> float:
        with torch.no_grad():
            return float(refine_objective(model, p, corr, previous, prediction, cfg, extra))

    corr = correspond(x)
    if corr.count < cfg.min_matches:
        e = energy(x, corr) if corr.count else math.nan
        return RefineResult(x, e, e, corr.count, [], 0)
    e_before = energy(x, corr)
    # The energy of a pose is only comparable to another's when each uses the correspondences
    # found at that pose; the rounds can raise it (new matches), so the best such pose is kept.
    best = (e_before, x, corr.count)
    energies: list[float] = []
    moved = math.inf
    for rounds in range(1, cfg.outer_iterations + 1):
        if rounds > 1:
            corr = correspond(x)
            if corr.count < cfg.min_matches:
                break
            e_now = energy(x, corr)
            if e_now < best[0]:
                best = (e_now, x, corr.count)
            if moved <= cfg.tol:
                break
        else:
            e_now = e_before
        x_new, e_new = round_fn(model, x, corr, previous, prediction, cfg, extra, lower, upper, e_now)
        moved = float((x_new - x).abs().max())
        x = x_new
        energies.append(e_new)
    else:
        corr = correspond(x)
        if corr.count >= cfg.min_matches:
            e_final = energy(x, corr)
            if e_final < best[0]:
                best = (e_final, x, corr.count)
    e_after, x_best, n_best = best
    return RefineResult(x_best, e_before, e_after, n_best, energies, len(energies))
