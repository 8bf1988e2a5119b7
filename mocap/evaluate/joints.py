"""Mean per-joint position error (MPJPE) between ground-truth and tracked joints."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mocap.errors import InputError


def common_joints(gt_names: Sequence[str], tracked_names: Sequence[str]) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Names present in both lists (in the ground truth's order) and their indices in each."""
    where = {str(n): i for i, n in enumerate(tracked_names)}
    names = [str(n) for n in gt_names if str(n) in where]
    gi = np.array([i for i, n in enumerate(gt_names) if str(n) in where], dtype=np.int64)
    ti = np.array([where[n] for n in names], dtype=np.int64)
    return names, gi, ti


def mpjpe(
    gt: np.ndarray,
    tracked: np.ndarray,
    gt_names: Sequence[str] | None = None,
    tracked_names: Sequence[str] | None = None,
    center: Sequence[str] | None = None,
) -> np.ndarray:
    """Per-frame mean Euclidean joint error in centimetres.

    Args:
        gt: (T, J, 3) ground-truth joints, world metres (NaN = not available).
        tracked: (T, K, 3) tracked joints, world metres.
        gt_names, tracked_names: joint names of each; when given, only joints with the same
            name are compared (e.g. two skeletons with different joint sets). Without names
            both must have the same joints in the same order (e.g. COCO-17 keypoints).
        center: joint names whose mean is subtracted from both before comparing (root-relative
            MPJPE, e.g. ``("left_hip", "right_hip")``); None compares world positions.
    Returns:
        (T,) float64, NaN for a frame without any comparable joint.
    """
    gt = np.asarray(gt, dtype=np.float64)
    tracked = np.asarray(tracked, dtype=np.float64)
    if gt.ndim != 3 or gt.shape[-1] != 3 or tracked.ndim != 3 or tracked.shape[-1] != 3:
        raise InputError(f"joints must have shape (T, J, 3), got {gt.shape} and {tracked.shape}")
    if gt.shape[0] != tracked.shape[0]:
        raise InputError(f"ground truth has {gt.shape[0]} frames but the result has {tracked.shape[0]}")
    if (gt_names is None) != (tracked_names is None):
        raise InputError("mpjpe: give joint names for both or for neither")
    if gt_names is not None:
        if len(gt_names) != gt.shape[1] or len(tracked_names) != tracked.shape[1]:
            raise InputError(
                f"joint names ({len(gt_names)}, {len(tracked_names)}) do not match the joints "
                f"({gt.shape[1]}, {tracked.shape[1]})"
            )
        names, gi, ti = common_joints(gt_names, tracked_names)
        if not names:
            raise InputError("ground truth and result have no joint name in common")
        gt, tracked = gt[:, gi], tracked[:, ti]
    else:
        names = None
        if gt.shape[1] != tracked.shape[1]:
            raise InputError(f"ground truth has {gt.shape[1]} joints but the result has {tracked.shape[1]}")
    if center:
        if names is None:
            raise InputError("mpjpe: centering needs joint names")
        missing = [c for c in center if c not in names]
        if missing:
            raise InputError(f"mpjpe: centre joint '{missing[0]}' is not in both skeletons")
        idx = [names.index(c) for c in center]
        gt = gt - gt[:, idx].mean(1, keepdims=True)
        tracked = tracked - tracked[:, idx].mean(1, keepdims=True)
    d = np.linalg.norm(gt - tracked, axis=-1)  # (T, J)
    ok = np.isfinite(d)
    n = ok.sum(1)
    total = np.where(ok, d, 0.0).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, total / np.maximum(n, 1), np.nan) * 100.0
