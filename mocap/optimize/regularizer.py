"""E_reg of the refinement, eq. (10): temporal smoothness of the pose.

    E_reg(chi_t) = w_l1 ||chi_t - chi_(t-1)||_1 + w_ar ||chi_t - chi_hat_t||_2^p

with the 3rd-order autoregressive prediction ``chi_hat_t = a1 chi_(t-1) + a2 chi_(t-2) +
a3 chi_(t-3)``. The coefficients are not given by the paper; the default (3, -3, 1) extrapolates
with constant acceleration. With fewer previous frames the prediction falls back to constant
velocity (2 chi_(t-1) - chi_(t-2)) or constant position (chi_(t-1)); with none there is no E_reg.
p = 2 (squared norm) by default, p = 1 for the plain Euclidean norm.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from mocap.errors import InputError

__all__ = ["ar_prediction", "regularizer_energy"]


def ar_prediction(history: Sequence[Tensor], coeffs: Sequence[float] = (3.0, -3.0, 1.0)) -> Tensor | None:
    """The AR prediction chi_hat_t from previous poses, oldest first (history[-1] = chi_(t-1)).

    history: list of (D,) poses; coeffs: (a1, a2, a3) applied to chi_(t-1), chi_(t-2), chi_(t-3).
    Returns (D,), or None without history.
    """
    if len(history) == 0:
        return None
    if len(coeffs) != 3:
        raise InputError(f"ar_coeffs must have 3 entries, got {len(coeffs)}")
    h = [torch.as_tensor(p).reshape(-1) for p in history[-3:]][::-1]  # newest first
    if len(h) == 1:
        return h[0].clone()
    if len(h) == 2:
        return 2 * h[0] - h[1]
    a1, a2, a3 = (float(c) for c in coeffs)
    return a1 * h[0] + a2 * h[1] + a3 * h[2]


def regularizer_energy(
    pose: Tensor,
    previous: Tensor | None,
    prediction: Tensor | None,
    l1_weight: float = 1.0,
    ar_weight: float = 1.0,
    squared: bool = True,
) -> Tensor:
    """E_reg for poses (..., D) against chi_(t-1) (D,) and chi_hat (D,) -> (...,); 0 without history.

    Differentiable (the L1 term by its subgradient).
    """
    e = pose.new_zeros(pose.shape[:-1])
    if previous is not None:
        e = e + l1_weight * (pose - previous).abs().sum(-1)
    if prediction is not None:
        d2 = ((pose - prediction) ** 2).sum(-1)
        # sqrt'(0) is infinite: keep the plain norm differentiable at the prediction itself
        e = e + ar_weight * (d2 if squared else torch.sqrt(d2 + 1e-18))
    return e
