"""Annealing schedules of the interacting simulated annealing: the inverse temperature beta_k.

The particle weights of iteration k are ``w_i ∝ exp(-beta_k E_i)``. Two schedules:

* adaptive (Gall et al., "Interacting and annealing particle filters", JMIV 2007): beta_k is the
  value for which the normalized effective sample size ``ESS / N = (sum w)^2 / (N sum w^2)`` of
  the weights equals a target fraction, so every iteration keeps about that fraction of the set
  whatever the scale of the energy;
* polynomial: ``beta_k = beta0 * (k + 1)^b``, a fixed schedule in units of 1 / energy.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["normalized_weights", "effective_fraction", "adaptive_beta", "polynomial_beta"]


def normalized_weights(energies: Tensor, beta: float) -> Tensor:
    """Weights ``exp(-beta E)`` normalized to sum 1, computed stably. (N,) -> (N,)."""
    logw = -beta * (energies - energies.min())
    return torch.softmax(logw, dim=-1)


def effective_fraction(energies: Tensor, beta: Tensor | float) -> Tensor:
    """Normalized effective sample size ``ESS / N`` of ``exp(-beta E)``.

    energies (N,), beta scalar or (K,) -> () or (K,), in [1/N, 1].
    """
    beta = torch.as_tensor(beta, dtype=energies.dtype, device=energies.device)
    logw = -beta[..., None] * (energies - energies.min())
    w = torch.softmax(logw, dim=-1)
    return 1.0 / (energies.shape[-1] * (w * w).sum(-1))


def adaptive_beta(
    energies: Tensor, target: float, beta_min: float = 0.0, steps: int = 48
) -> float:
    """The beta >= beta_min whose weights have ``ESS / N == target`` (bisection in log beta).

    ESS/N falls from 1 (beta = 0) towards (number of minima)/N (beta -> inf), monotonically for
    the softmax family, so a bisection on log beta over a bracket scaled by the energy spread finds
    it. Returns beta_min when even beta_min is already below the target (the set has collapsed),
    and the top of the bracket when the target cannot be reached (ties at the minimum).

    energies: (N,) finite; target in (0, 1).
    """
    e = energies.detach().to(torch.float64)
    spread = float(e.max() - e.min())
    if not spread > 0 or not math.isfinite(spread):
        return float(beta_min)  # all equal: any beta gives the same weights
    if beta_min > 0 and float(effective_fraction(e, beta_min)) <= target:
        return float(beta_min)
    # ESS/N is ~1 for beta << 1/spread and ~1/N for beta >> 1/spread (up to ties)
    lo = math.log(max(beta_min, 1e-6 / spread))
    hi = math.log(1e6 / spread)
    if float(effective_fraction(e, math.exp(hi))) > target:
        return math.exp(hi)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if float(effective_fraction(e, math.exp(mid))) > target:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


def polynomial_beta(k: int, beta0: float, exponent: float) -> float:
    """``beta0 * (k + 1)^exponent`` for iteration k = 0, 1, ..."""
    return float(beta0) * float(k + 1) ** float(exponent)
