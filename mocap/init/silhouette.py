"""Silhouette terms of the initialization: soft coverage of the posed mesh against person masks.

:func:`silhouette_error` is the squared coverage difference over a view, normalized by the
mask's area (0 = identical silhouettes, 1 = as much wrong as the person's area), computed on a
strided pixel grid; :func:`refine_silhouette` takes a few Adam steps of the key-frame poses on it
with the keypoint energy kept (so a blobby mask cannot pull a limb off its keypoints);
:func:`choose_weight` picks anny's 'weight' (girth) among a few values by the same error.
"""

from __future__ import annotations

import torch
from torch import Tensor

from mocap.body import BodyModel
from mocap.init.config import IKConfig, SilhouetteConfig
from mocap.init.ik import Views, keypoint_energy
from renderers import soft_coverage

__all__ = ["strided_masks", "silhouette_error", "refine_silhouette", "choose_weight"]


def strided_masks(masks: Tensor, stride: int) -> Tensor:
    """(F, C, H, W) -> (F, C, ceil(H / s), ceil(W / s)): the pixels the coverage grid samples."""
    return masks[..., ::stride, ::stride]


def silhouette_error(model: BodyModel, pose: Tensor, views: Views, masks: Tensor, cfg: SilhouetteConfig) -> Tensor:
    """Normalized silhouette mismatch per frame and view (F, C), differentiable in ``pose``
    (0 for a view without any keypoint confidence).

    pose (F, 39); masks (F, C, H', W') already strided (:func:`strided_masks`), in [0, 1].
    """
    F, C = masks.shape[:2]
    verts = model.vertices(pose)  # (F, V, 3)
    H, W = masks.shape[-2] * cfg.stride, masks.shape[-1] * cfg.stride
    origin = torch.zeros(C, 2, dtype=torch.long)
    K = views.K[None].expand(F, C, 3, 3).to(verts.dtype)
    cov = soft_coverage(
        verts, model.faces, K, views.R.to(verts.dtype), views.t.to(verts.dtype), origin, (H, W),
        stride=cfg.stride, sigma=cfg.sigma,
    )  # (F, C, H', W')
    cov = cov[..., : masks.shape[-2], : masks.shape[-1]]
    area = masks.sum((-1, -2)).clamp_min(1.0)
    used = (views.conf.sum(-1) > 0).to(cov.dtype)  # views dropped for their keypoints: mask unused too
    return used * ((cov - masks) ** 2).sum((-1, -2)) / area


def refine_silhouette(
    model: BodyModel,
    pose: Tensor,
    views: Views,
    masks: Tensor,
    X: Tensor | None,
    w3: Tensor | None,
    ik_cfg: IKConfig,
    cfg: SilhouetteConfig,
) -> tuple[Tensor, Tensor, Tensor]:
    """A few Adam steps on keypoint energy + silhouette error, clamped to the joint limits.

    pose (F, 39), masks (F, C, H', W') strided -> refined pose (F, 39), and the silhouette
    error (F, C) before and after.
    """
    masks = masks.to(model.dtype)
    X = None if X is None else X.to(model.dtype)
    w3 = None if w3 is None else w3.to(model.dtype)
    with torch.no_grad():
        before = silhouette_error(model, pose, views, masks, cfg)
    var = pose.detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([var], lr=cfg.lr)
    scale = 20.0 * cfg.weight  # a 5 % mismatch of the area weighs like one keypoint at one sigma
    for _ in range(cfg.steps):
        E = keypoint_energy(model, var, X, w3, views, ik_cfg).sum()
        E = E + scale * silhouette_error(model, var, views, masks, cfg).sum()
        opt.zero_grad()
        E.backward()
        opt.step()
        with torch.no_grad():
            var.copy_(model.clamp(var))
    pose = var.detach()
    with torch.no_grad():
        after = silhouette_error(model, pose, views, masks, cfg)
    return pose, before, after


@torch.no_grad()
def choose_weight(
    phenotype: dict[str, float], pose: Tensor, views: Views, masks: Tensor, values: list[float], cfg: SilhouetteConfig,
    triangles: int,
) -> tuple[float, dict[float, float]]:
    """anny 'weight' among ``values`` whose silhouettes best match the masks (F, C, H', W').

    Returns the best value and the mean silhouette error of each candidate.
    """
    scores: dict[float, float] = {}
    for v in values:
        model = BodyModel.create({**phenotype, "weight": float(v)}, triangles=triangles)
        scores[float(v)] = float(silhouette_error(model, pose.to(model.dtype), views, masks.to(model.dtype), cfg).mean())
    return min(scores, key=scores.get), scores
