"""Resampling and the interacting selection kernel of ISA.

Selection (Gall et al. 2007, the "interacting" step): particle i keeps its position with
probability ``w_i / max_j w_j``; otherwise it is replaced by a particle drawn from the weighted set.
The best particle is always kept, well-weighted ones mostly, poor ones are mostly replaced, which
loses less diversity than resampling the whole set.
"""

from __future__ import annotations

import torch
from torch import Tensor

from mocap.errors import ConfigError

__all__ = ["multinomial_indices", "systematic_indices", "resample_indices", "select"]


def multinomial_indices(weights: Tensor, count: int, generator: torch.Generator) -> Tensor:
    """``count`` independent draws from the categorical ``weights`` (N,) -> (count,) long."""
    return torch.multinomial(weights, count, replacement=True, generator=generator)


def systematic_indices(weights: Tensor, count: int, generator: torch.Generator) -> Tensor:
    """Systematic resampling: one uniform offset, ``count`` evenly spaced positions on the CDF.

    Lower variance than multinomial draws: particle i is drawn floor(count w_i) or one more times.
    weights (N,) summing to 1 -> (count,) long.
    """
    u0 = torch.rand((), generator=generator, dtype=weights.dtype, device=weights.device)
    positions = (u0 + torch.arange(count, dtype=weights.dtype, device=weights.device)) / count
    cdf = torch.cumsum(weights, 0)
    idx = torch.searchsorted(cdf, positions, right=True)
    return idx.clamp_(max=weights.shape[0] - 1)  # guards positions beyond a cdf that rounds < 1


def resample_indices(weights: Tensor, count: int, method: str, generator: torch.Generator) -> Tensor:
    """Dispatch on ``method``: ``"multinomial"`` or ``"systematic"``."""
    if method == "multinomial":
        return multinomial_indices(weights, count, generator)
    if method == "systematic":
        return systematic_indices(weights, count, generator)
    raise ConfigError(f"unknown resampling method {method!r} (use 'multinomial' or 'systematic')")


def select(weights: Tensor, method: str, generator: torch.Generator) -> Tensor:
    """The selection kernel: index of the particle each slot holds after selection.

    weights (N,) normalized -> (N,) long; slot i keeps i with probability w_i / max w, else takes
    a resampled index.
    """
    n = weights.shape[0]
    keep_prob = weights / weights.max()
    keep = torch.rand(n, generator=generator, dtype=weights.dtype, device=weights.device) < keep_prob
    drawn = resample_indices(weights, n, method, generator)
    return torch.where(keep, torch.arange(n, device=weights.device), drawn)
