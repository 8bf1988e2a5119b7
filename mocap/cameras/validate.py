"""Checks on calibration values, each failing with a one-line CalibrationError naming the field.

``where`` is the prefix of the message, e.g. ``"camera 'cam01'"``; the field is named after it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import CalibrationError

__all__ = [
    "ROTATION_TOLERANCE",
    "as_array",
    "check_intrinsics",
    "check_rotations",
    "check_positive_int",
    "check_positive_number",
]

# Max deviation of R R^T from I and of det R from 1. Loose enough for matrices written with ~6
# significant digits, tight enough to reject a scaled or mirrored matrix.
ROTATION_TOLERANCE = 1e-4


def as_array(value: Any, shape: tuple[int, ...], where: str, field: str) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape`` (-1 in ``shape``: any length >= 1)."""
    if isinstance(value, (str, bytes, dict)) or value is None:
        raise CalibrationError(f"{where}: field '{field}' must be an array of numbers, got {type(value).__name__}")
    try:
        if hasattr(value, "detach"):  # torch tensor
            value = value.detach().cpu().numpy()
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: field '{field}' must be an array of numbers") from None
    if arr.ndim != len(shape) or any(s != -1 and a != s for a, s in zip(arr.shape, shape)) or 0 in arr.shape:
        want = "x".join("N" if s == -1 else str(s) for s in shape) or "scalar"
        got = "x".join(str(a) for a in arr.shape) or "scalar"
        raise CalibrationError(f"{where}: field '{field}' must have shape {want}, got {got}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{where}: field '{field}' contains NaN or infinite values")
    return arr


def check_intrinsics(K: np.ndarray, where: str, field: str = "K") -> None:
    """K upper triangular with ``K[2,2] = 1`` and positive focal lengths (hence invertible)."""
    if abs(K[1, 0]) > 1e-9 or abs(K[2, 0]) > 1e-9 or abs(K[2, 1]) > 1e-9 or abs(K[2, 2] - 1) > 1e-9:
        raise CalibrationError(f"{where}: field '{field}' must be upper triangular with last row [0, 0, 1]")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise CalibrationError(
            f"{where}: field '{field}' is singular or has a non-positive focal length "
            f"(fx={K[0, 0]:g}, fy={K[1, 1]:g})"
        )


def check_rotations(R: np.ndarray, where: str, field: str) -> np.ndarray:
    """Check (3,3) or (N,3,3) rotations and return them re-orthonormalized (nearest rotation).

    A moving camera's frame i is named ``frames[i].R`` in the message.
    """
    Rs = R.reshape(-1, 3, 3)
    err = np.abs(Rs @ Rs.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(Rs)
    bad = np.nonzero((err > ROTATION_TOLERANCE) | (np.abs(det - 1) > ROTATION_TOLERANCE))[0]
    if bad.size:
        i = int(bad[0])
        name = field if R.ndim == 2 else f"frames[{i}].{field}"
        raise CalibrationError(
            f"{where}: field '{name}' is not a rotation (|R R^T - I| = {err[i]:.2g}, det = {det[i]:.6g})"
        )
    # project onto SO(3) so that downstream code can rely on R^T = R^-1 exactly
    U, _, Vt = np.linalg.svd(Rs)
    return (U @ Vt).reshape(R.shape)


def check_positive_int(value: Any, where: str, field: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)):
        raise CalibrationError(f"{where}: field '{field}' must be a positive integer, got {value!r}")
    if not math.isfinite(value) or value != int(value) or value <= 0:
        raise CalibrationError(f"{where}: field '{field}' must be a positive integer, got {value!r}")
    return int(value)


def check_positive_number(value: Any, where: str, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise CalibrationError(f"{where}: field '{field}' must be a positive number, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise CalibrationError(f"{where}: field '{field}' must be a positive finite number, got {value!r}")
    return float(value)
