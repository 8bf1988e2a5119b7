"""A foot-contact term (ours, not the paper's): a planted foot does not slide.

With two cameras a few degrees apart, depth is barely observed: on the dev karate take the body
slid up to 15 cm along the viewing direction while both feet stayed on the floor, at a lower
E_opt and keypoint energy than the true pose (both terms are nearly blind to it). A foot that
stands on the ground does not move horizontally, and pinning it ties the body's depth to where
the foot was put down, which the images saw when it got there.

Measured: on that karate take, weight 0.01 left the error where it was (frames 45-64 at 5-15 cm
with and without it), so the slide is not the feet's: it is off by default (``contact.weight``).

A foot is *in contact* at a frame when its ankle is no higher than at the standing key frame plus
a margin and it moved less than ``max_speed`` since the frame before. The anchor of a foot in
contact is its horizontal position at the first frame of its current contact run, so a slow
slide cannot creep in frame by frame. The term is

    E_contact = sum_j a_j rho(|xy_j(chi) - anchor_j|^2 / s^2) / max(1, sum_j a_j),

rho the pseudo-Huber function, a_j = 1 for the feet in contact at the previous frame. Both the
anchors (a pure function of the tracked pose history, so a resumed run gets the same ones) and
the term are batched torch code.
"""

from __future__ import annotations

import torch
from torch import Tensor

from mocap.errors import InputError

__all__ = ["ANKLES", "contact_anchors", "contact_term"]

#: COCO-17 indices of the left and right ankle.
ANKLES = (15, 16)


def contact_anchors(ankles: Tensor, stand_height: float, height_margin: float, max_speed: float) -> tuple[Tensor, Tensor]:
    """Anchors of the feet in contact at the last frame of a history.

    Args:
        ankles: (T, 2, 3) world ankle positions of the tracked frames, oldest first (z up).
        stand_height: ankle height (z) when standing, from the key frame.
        height_margin: metres above ``stand_height`` still counted as on the ground.
        max_speed: metres per frame a foot in contact may move (tracking noise).
    Returns:
        anchors (2, 2) horizontal positions, active (2,) bool (False: foot in the air, or T < 2).
    """
    if ankles.ndim != 3 or ankles.shape[1:] != (2, 3):
        raise InputError(f"ankles must have shape (T, 2, 3), got {tuple(ankles.shape)}")
    T = ankles.shape[0]
    anchors = ankles[-1, :, :2].clone() if T else ankles.new_zeros(2, 2)
    if T < 2:
        return anchors, torch.zeros(2, dtype=torch.bool)
    low = ankles[..., 2] <= stand_height + height_margin  # (T, 2)
    step = (ankles[1:, :, :2] - ankles[:-1, :, :2]).norm(dim=-1)  # (T-1, 2)
    slow = torch.cat([torch.zeros(1, 2, dtype=torch.bool), step <= max_speed])  # frame 0: unknown
    contact = low & slow  # (T, 2)
    # the start of the run of contact frames that ends at the last frame: the last frame not in
    # contact, plus one (vectorized over the two feet)
    idx = torch.arange(T)[:, None].expand(T, 2)
    last_off = torch.where(~contact, idx, torch.full_like(idx, -1)).max(0).values  # (2,)
    start = (last_off + 1).clamp(max=T - 1)
    anchors = ankles[start, torch.arange(2), :2]
    return anchors, contact[-1]


def contact_term(ankles: Tensor, anchors: Tensor, active: Tensor, scale: float) -> Tensor:
    """E_contact of B poses: ankles (B, 2, 3), anchors (2, 2), active (2,) bool -> (B,)."""
    if ankles.ndim != 3 or ankles.shape[1:] != (2, 3):
        raise InputError(f"ankles must have shape (B, 2, 3), got {tuple(ankles.shape)}")
    if not scale > 0:
        raise InputError(f"contact scale must be positive, got {scale}")
    r2 = ((ankles[..., :2] - anchors.to(ankles.dtype)) ** 2).sum(-1) / scale**2  # (B, 2)
    rho = 2.0 * (torch.sqrt(1.0 + r2) - 1.0)
    a = active.to(ankles.dtype)
    return (rho * a).sum(-1) / a.sum().clamp_min(1.0)
