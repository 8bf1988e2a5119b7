"""The shooting method (Fu 1998): cyclic coordinate descent for an L1-regularized quadratic.

Solves, over x with ``lower <= x <= upper``,

    minimize  0.5 x^T Q x - q^T x + sum_j l1_j |x_j - c_j|

(Q symmetric PSD). With the others fixed, coordinate j's problem is a 1-D quadratic plus an
absolute value, whose minimizer is a soft-thresholding; clamping it to [lower_j, upper_j] gives
the 1-D constrained minimizer (the 1-D problem is convex), so every update decreases the objective
and the sweeps converge to the global minimizer. Warm-started from ``x0``: in the Gauss-Newton loop
of the refinement the previous solution is already close, and a few sweeps suffice.

The loop over coordinates is inherent to the method; it runs on float64 numpy scalars because
the problems are small (39 DoFs) and per-element torch calls cost microseconds each.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = ["soft_threshold", "shooting", "lasso_objective"]


def soft_threshold(z: Tensor, tau: Tensor | float) -> Tensor:
    """``sign(z) * max(|z| - tau, 0)``, the proximal map of ``tau |.|``; elementwise, broadcasting."""
    tau = torch.as_tensor(tau, dtype=z.dtype, device=z.device)
    return torch.sign(z) * torch.clamp(z.abs() - tau, min=0)


def lasso_objective(Q: Tensor, q: Tensor, l1: Tensor, center: Tensor, x: Tensor) -> Tensor:
    """``0.5 x^T Q x - q^T x + sum_j l1_j |x_j - c_j|`` for x (n,) -> ()."""
    return 0.5 * x @ Q @ x - q @ x + (l1 * (x - center).abs()).sum()


def shooting(
    Q: Tensor,
    q: Tensor,
    l1: Tensor | float,
    center: Tensor,
    x0: Tensor,
    lower: Tensor | None = None,
    upper: Tensor | None = None,
    sweeps: int = 100,
    tol: float = 1e-10,
) -> tuple[Tensor, int]:
    """Cyclic coordinate descent with soft-thresholding and box clamping.

    Args:
        Q: (n, n) symmetric PSD; q: (n,); l1: scalar or (n,) >= 0 weights of |x_j - c_j|;
        center: (n,) c; x0: (n,) warm start; lower, upper: (n,) bounds (default none);
        sweeps: at most this many passes over all coordinates; tol: stop when no coordinate
            moved more than this in a pass.
    Returns:
        x (n,) in the dtype of ``x0``, and the number of sweeps run.
    """
    n = x0.shape[0]
    Qn = Q.detach().cpu().to(torch.float64).numpy()
    qn = q.detach().cpu().to(torch.float64).numpy()
    cn = center.detach().cpu().to(torch.float64).numpy()
    l1n = np.broadcast_to(torch.as_tensor(l1, dtype=torch.float64).cpu().numpy(), (n,)).copy()
    lo = np.full(n, -np.inf) if lower is None else lower.detach().cpu().to(torch.float64).numpy()
    hi = np.full(n, np.inf) if upper is None else upper.detach().cpu().to(torch.float64).numpy()
    x = np.clip(x0.detach().cpu().to(torch.float64).numpy(), lo, hi)
    diag = np.diag(Qn).copy()
    grad_lin = Qn @ x  # Q x, kept up to date after every coordinate move
    done = 0
    for done in range(1, sweeps + 1):
        moved = 0.0
        for j in range(n):
            a = diag[j]
            if a <= 1e-300:
                continue  # flat coordinate (no curvature): leave it where it is
            # the 1-D problem: 0.5 a x_j^2 - g x_j + l1_j |x_j - c_j| with g from the other coords
            g = qn[j] - (grad_lin[j] - a * x[j])
            z = g / a - cn[j]
            y = np.sign(z) * max(abs(z) - l1n[j] / a, 0.0)
            new = min(max(cn[j] + y, lo[j]), hi[j])
            step = new - x[j]
            if step != 0.0:
                grad_lin += Qn[:, j] * step
                x[j] = new
                moved = max(moved, abs(step))
        if moved <= tol:
            break
    return torch.as_tensor(x, dtype=x0.dtype, device=x0.device), done
