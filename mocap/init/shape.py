"""The actor's anny phenotype from the keypoints (limb lengths) and the masks (girth).

Limb lengths between COCO-17 keypoints barely change with the pose, so they are measured once
(the median over the key frames of the triangulated keypoints, left and right averaged) and
matched by the rest keypoints of anny's full mesh for a phenotype (one anny evaluation,
~0.1 s): a bounded coordinate search (golden section per value, a few sweeps) on the relative
length residuals plus a weak pull toward anny's average (0.5). 'weight' hardly changes lengths;
it is chosen among a few values by the overlap of the rendered silhouettes with the masks.
"""

from __future__ import annotations

import functools
import math

import torch
from torch import Tensor

from mocap.body import COCO17_NAMES, anny_source
from mocap.errors import InputError
from mocap.init.config import ShapeConfig

__all__ = ["BONES", "bone_lengths", "rest_keypoints", "observed_lengths", "fit_phenotype", "stature"]

KP = {n: i for i, n in enumerate(COCO17_NAMES)}

#: Limbs measured, each as (left pair, right pair) of COCO keypoint names (or one pair).
BONES: tuple[tuple[tuple[str, str], ...], ...] = (
    (("left_shoulder", "left_elbow"), ("right_shoulder", "right_elbow")),  # upper arm
    (("left_elbow", "left_wrist"), ("right_elbow", "right_wrist")),  # forearm
    (("left_hip", "left_knee"), ("right_hip", "right_knee")),  # thigh
    (("left_knee", "left_ankle"), ("right_knee", "right_ankle")),  # shin
    (("left_shoulder", "left_hip"), ("right_shoulder", "right_hip")),  # trunk side
    (("left_shoulder", "right_shoulder"),),  # shoulder width
    (("left_hip", "right_hip"),),  # hip width
)
BONE_NAMES = ("upper_arm", "forearm", "thigh", "shin", "trunk", "shoulders", "hips")
_PAIRS = [p for bone in BONES for p in bone]
_PAIR_A = torch.tensor([KP[a] for a, _ in _PAIRS])
_PAIR_B = torch.tensor([KP[b] for _, b in _PAIRS])
_PAIR_BONE = torch.tensor([i for i, bone in enumerate(BONES) for _ in bone])


def bone_lengths(kp: Tensor, w: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Limb lengths of keypoints (..., 17, 3) (left/right averaged where both are seen).

    Returns lengths (..., len(BONES)) and a validity mask (...,  len(BONES)).
    """
    d = (kp[..., _PAIR_A, :] - kp[..., _PAIR_B, :]).norm(dim=-1)  # (..., P)
    ok = torch.ones_like(d, dtype=torch.bool) if w is None else (w[..., _PAIR_A] > 0) & (w[..., _PAIR_B] > 0)
    nb = len(BONES)
    shape = d.shape[:-1] + (nb,)
    num = torch.zeros(shape, dtype=d.dtype).index_add_(-1, _PAIR_BONE, d * ok)
    den = torch.zeros(shape, dtype=d.dtype).index_add_(-1, _PAIR_BONE, ok.to(d.dtype))
    return num / den.clamp_min(1), den > 0


def observed_lengths(X: Tensor, w: Tensor) -> tuple[Tensor, Tensor]:
    """Median limb lengths over frames: X (F, 17, 3), w (F, 17) -> (nb,), valid (nb,)."""
    L, ok = bone_lengths(X, w)  # (F, nb)
    out = torch.zeros(L.shape[-1], dtype=L.dtype)
    for b in range(L.shape[-1]):  # 8 limbs
        vals = L[ok[:, b], b]
        if vals.numel():
            out[b] = vals.median()
    return out, ok.any(0)


@functools.lru_cache(maxsize=256)
def _rest_keypoints_cached(key: tuple[tuple[str, float], ...]) -> Tensor:
    reg, labels = anny_source.coco_regressor()
    reg = reg[[labels.index(n) for n in COCO17_NAMES]]
    return reg @ anny_source.full_rest(dict(key))["vertices"]


def rest_keypoints(phenotype: dict[str, float]) -> Tensor:
    """COCO-17 keypoints (17, 3) of anny's full rest mesh for a phenotype (float64)."""
    ph = anny_source.check_phenotype(phenotype)
    return _rest_keypoints_cached(tuple(sorted((k, round(float(v), 6)) for k, v in ph.items())))


def stature(phenotype: dict[str, float]) -> float:
    """Standing height (metres) of the rest mesh: top of the head above the floor."""
    return float(anny_source.full_rest(phenotype)["vertices"][:, 2].max())


def length_residual(phenotype: dict[str, float], target: Tensor, valid: Tensor) -> float:
    """Mean squared relative limb-length error of a phenotype against measured lengths."""
    L, _ = bone_lengths(rest_keypoints(phenotype))
    rel = (L - target) / target.clamp_min(1e-3)
    return float((rel[valid] ** 2).mean())


def fit_phenotype(X: Tensor, w: Tensor, cfg: ShapeConfig | None = None, start: dict | None = None) -> tuple[dict[str, float], dict]:
    """Phenotype whose rest limb lengths match the triangulated keypoints.

    Args:
        X: (F, 17, 3) triangulated keypoints of the key frames, w (F, 17) their weights.
    Returns:
        the phenotype (all anny names) and a report (lengths measured and fitted, residual).
    """
    cfg = cfg or ShapeConfig()
    unknown = [n for n in cfg.names if n not in anny_source.PHENOTYPE_NAMES]
    if unknown:
        raise InputError(f"shape.names: unknown phenotype '{unknown[0]}' (known: {', '.join(anny_source.PHENOTYPE_NAMES)})")
    target, valid = observed_lengths(X.double(), w)
    if int(valid.sum()) < 3:
        raise InputError("too few limbs triangulated to fit the actor shape (need 3; is the actor seen by two cameras?)")
    ph = anny_source.check_phenotype(start)

    def cost(p: dict[str, float]) -> float:
        prior = sum((p[n] - 0.5) ** 2 for n in cfg.names)
        return length_residual(p, target, valid) + cfg.prior_weight * prior

    golden = (math.sqrt(5) - 1) / 2
    for sweep in range(cfg.iterations):
        for name in cfg.names:
            lo, hi = 0.0, 1.0
            if sweep > 0:  # later sweeps search near the current value
                lo, hi = max(0.0, ph[name] - 0.15 / sweep), min(1.0, ph[name] + 0.15 / sweep)
            a, b = hi - golden * (hi - lo), lo + golden * (hi - lo)
            fa, fb = cost({**ph, name: a}), cost({**ph, name: b})
            for _ in range(cfg.search_steps):  # the interval shrinks by 0.618 per step
                if fa < fb:
                    hi, b, fb = b, a, fa
                    a = hi - golden * (hi - lo)
                    fa = cost({**ph, name: a})
                else:
                    lo, a, fa = a, b, fb
                    b = lo + golden * (hi - lo)
                    fb = cost({**ph, name: b})
            best = (a + b) / 2
            if cost({**ph, name: best}) < cost(ph):
                ph[name] = best
    fitted, _ = bone_lengths(rest_keypoints(ph))
    report = {
        "limbs": list(BONE_NAMES),
        "measured_m": [round(float(v), 4) if ok else None for v, ok in zip(target, valid)],
        "fitted_m": [round(float(v), 4) for v in fitted],
        "relative_rms": math.sqrt(length_residual(ph, target, valid)),
    }
    return ph, report
