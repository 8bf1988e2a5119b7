"""Binary graph-cut segmentation on a pixel grid (PyMaxflow), shared by the baselines.

The energy of a labelling x (x_p = 1: foreground) of an (H, W) image is

    E(x) = sum_p U_p(x_p) + sum_{(p, q) in N} w_pq [x_p != x_q],

with unaries ``U_fg`` / ``U_bg`` (H, W) and a contrast-sensitive Potts pairwise term on the 4- or
8-neighbourhood (Boykov & Jolly 2001; Rother et al., GrabCut 2004; Bray et al., PoseCut 2006):

    w_pq = (kappa + lam * exp(-beta ||I_p - I_q||^2)) / ||p - q||,   beta = 1 / (2 <||I_p - I_q||^2>).

It is minimized exactly by one s-t min cut: node p keeps the terminal edge to the sink with
capacity U_p(fg) and to the source with U_p(bg), so the source side is the foreground and the
maximum flow equals min E (unaries must be >= 0).
"""

from __future__ import annotations

from typing import NamedTuple

import maxflow
import numpy as np

from mocap.errors import InputError

__all__ = ["Pairwise", "contrast_pairwise", "graph_cut", "labelling_energy"]

_OFFSETS = {4: ((0, 1), (1, 0)), 8: ((0, 1), (1, 0), (1, 1), (1, -1))}


class Pairwise(NamedTuple):
    """Pairwise Potts weights of a grid: offsets ((dy, dx), ...) and weights (n_offsets, H, W);
    weights[k, y, x] is the weight of the edge (y, x) -- (y + dy, x + dx) (0 where it leaves the grid)."""

    offsets: tuple[tuple[int, int], ...]
    weights: np.ndarray


def _shifted_diff(image: np.ndarray, dy: int, dx: int) -> tuple[np.ndarray, np.ndarray]:
    """||I_p - I_(p + o)||^2 (H, W) and whether p + o is on the grid (H, W) bool."""
    H, W = image.shape[:2]
    d2 = np.zeros((H, W), np.float64)
    ok = np.zeros((H, W), bool)
    ys = slice(0, H - dy) if dy >= 0 else slice(-dy, H)
    yt = slice(dy, H) if dy >= 0 else slice(0, H + dy)
    xs = slice(0, W - dx) if dx >= 0 else slice(-dx, W)
    xt = slice(dx, W) if dx >= 0 else slice(0, W + dx)
    diff = image[ys, xs] - image[yt, xt]
    d2[ys, xs] = (diff * diff).sum(-1)
    ok[ys, xs] = True
    return d2, ok


def contrast_pairwise(
    image: np.ndarray, lam: float, kappa: float = 0.0, connectivity: int = 8, valid: np.ndarray | None = None
) -> Pairwise:
    """Contrast-sensitive Potts weights of an image.

    Args:
        image: (H, W, 3) float colours (e.g. RGB in [0, 1]).
        lam: weight of the contrast term; kappa: weight of the plain Potts (Ising) term.
        connectivity: 4 or 8; diagonal edges are divided by sqrt(2).
        valid: (H, W) bool pixels that exist (edges touching other pixels get weight 0), or None.
    Returns:
        Pairwise with weights (2 or 4, H, W) float64.
    """
    if connectivity not in _OFFSETS:
        raise InputError(f"graph cut connectivity must be 4 or 8, got {connectivity}")
    image = np.asarray(image, np.float64)
    if image.ndim != 3 or image.shape[-1] != 3:
        raise InputError(f"image must have shape (H, W, 3), got {tuple(image.shape)}")
    offsets = _OFFSETS[connectivity]
    diffs = [_shifted_diff(image, dy, dx) for dy, dx in offsets]
    if valid is not None:
        valid = np.asarray(valid, bool)
        diffs = [(d2, ok & valid & _shift_valid(valid, dy, dx)) for (d2, ok), (dy, dx) in zip(diffs, offsets)]
    total = sum(float(d2[ok].sum()) for d2, ok in diffs)
    count = sum(int(ok.sum()) for _, ok in diffs)
    mean = total / max(count, 1)
    beta = 1.0 / (2.0 * mean) if mean > 0 else 0.0
    weights = np.zeros((len(offsets),) + image.shape[:2], np.float64)
    for k, ((d2, ok), (dy, dx)) in enumerate(zip(diffs, offsets)):
        w = (kappa + lam * np.exp(-beta * d2)) / np.hypot(dy, dx)
        weights[k] = np.where(ok, w, 0.0)
    return Pairwise(tuple(offsets), weights)


def _shift_valid(valid: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """(H, W): valid[p + o] (False where p + o leaves the grid)."""
    H, W = valid.shape
    out = np.zeros_like(valid)
    ys = slice(0, H - dy) if dy >= 0 else slice(-dy, H)
    yt = slice(dy, H) if dy >= 0 else slice(0, H + dy)
    xs = slice(0, W - dx) if dx >= 0 else slice(-dx, W)
    xt = slice(dx, W) if dx >= 0 else slice(0, W + dx)
    out[ys, xs] = valid[yt, xt]
    return out


def graph_cut(unary_fg: np.ndarray, unary_bg: np.ndarray, pairwise: Pairwise) -> tuple[np.ndarray, float]:
    """Exact minimum of E(x) by one min cut.

    Args:
        unary_fg, unary_bg: (H, W) costs >= 0 of labelling each pixel foreground / background.
        pairwise: the grid's Potts weights (:func:`contrast_pairwise`), same (H, W).
    Returns:
        mask (H, W) bool (True: foreground) and the energy E(mask) = the maximum flow.
    """
    ufg = np.ascontiguousarray(unary_fg, np.float64)
    ubg = np.ascontiguousarray(unary_bg, np.float64)
    if ufg.shape != ubg.shape or ufg.ndim != 2 or pairwise.weights.shape[1:] != ufg.shape:
        raise InputError(
            f"graph cut: unaries {ufg.shape} / {ubg.shape} and pairwise {pairwise.weights.shape[1:]} disagree"
        )
    if (ufg < 0).any() or (ubg < 0).any():
        raise InputError("graph cut: unaries must be >= 0")
    g = maxflow.Graph[float](ufg.size, ufg.size * len(pairwise.offsets))
    ids = g.add_grid_nodes(ufg.shape)
    for (dy, dx), w in zip(pairwise.offsets, pairwise.weights):
        structure = np.zeros((3, 3))
        structure[1 + dy, 1 + dx] = 1.0
        g.add_grid_edges(ids, weights=w, structure=structure, symmetric=True)
    g.add_grid_tedges(ids, ubg, ufg)  # source capacity = cost of background, sink = of foreground
    flow = g.maxflow()
    mask = ~g.get_grid_segments(ids)  # get_grid_segments is True on the sink (background) side
    return mask, float(flow)


def labelling_energy(mask: np.ndarray, unary_fg: np.ndarray, unary_bg: np.ndarray, pairwise: Pairwise) -> float:
    """E(x) of a labelling mask (H, W) bool, evaluated directly (the reference of :func:`graph_cut`)."""
    m = np.asarray(mask, bool)
    e = float(np.where(m, unary_fg, unary_bg).sum())
    for (dy, dx), w in zip(pairwise.offsets, pairwise.weights):
        _, ok = _shifted_diff(np.zeros(m.shape + (3,)), dy, dx)
        other = _shift_valid(m, dy, dx)
        e += float((w * (ok & (m != other))).sum())
    return e
