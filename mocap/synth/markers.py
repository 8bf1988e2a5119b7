"""Virtual markers on the true actor's skin, placed like a Vicon full-body (Plug-in Gait) set.

Each marker is defined anatomically at rest -- a point on (or near) an anny bone and a direction
-- and placed where the ray from that point leaves the surface of the true actor's 5000-triangle
mesh. It is then a fixed (face, barycentric) point of that mesh, so it moves with the skin in
every frame. 39 Plug-in Gait markers plus the medial knee and ankle markers: 43.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from mocap.errors import InputError

# (name, bone, fraction along head->tail, extra offset (m), direction) for the left side and the
# midline; "L" names are mirrored to "R" (x -> -x). Rest pose: actor faces -y, x is its left.
_MARKERS: tuple[tuple[str, str, float, tuple, tuple], ...] = (
    ("LFHD", "Head", 0.55, (0.0, 0.0, 0.0), (0.55, -1.0, 0.35)),
    ("LBHD", "Head", 0.55, (0.0, 0.0, 0.0), (0.55, 1.0, 0.2)),
    ("C7", "Neck", 0.0, (0.0, 0.0, 0.0), (0.0, 1.0, 0.3)),
    ("T10", "Spine", 0.3, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    ("CLAV", "Neck", 0.0, (0.0, 0.0, -0.01), (0.0, -1.0, 0.1)),
    ("STRN", "Spine1", 0.1, (0.0, 0.0, 0.0), (0.0, -1.0, 0.0)),
    ("RBAK", "Spine1", 0.2, (-0.08, 0.0, 0.0), (0.0, 1.0, 0.0)),
    ("LSHO", "LeftArm", 0.0, (0.0, 0.0, 0.0), (0.15, 0.0, 1.0)),
    ("LUPA", "LeftArm", 0.55, (0.0, 0.0, 0.0), (0.6, 1.0, 0.0)),
    ("LELB", "LeftForeArm", 0.0, (0.0, 0.0, 0.0), (0.4, 1.0, 0.0)),
    ("LFRM", "LeftForeArm", 0.55, (0.0, 0.0, 0.0), (0.6, 1.0, 0.0)),
    ("LWRA", "LeftHand", 0.0, (0.0, 0.0, 0.0), (0.2, -1.0, 0.0)),
    ("LWRB", "LeftHand", 0.0, (0.0, 0.0, 0.0), (-0.2, 1.0, 0.0)),
    ("LFIN", "LeftFingerBase", 0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    ("LASI", "LeftUpLeg", 0.0, (-0.01, 0.0, 0.09), (0.2, -1.0, 0.0)),
    ("LPSI", "LeftUpLeg", 0.0, (-0.05, 0.0, 0.11), (0.0, 1.0, 0.0)),
    ("LTHI", "LeftUpLeg", 0.55, (0.0, 0.0, 0.0), (1.0, -0.3, 0.0)),
    ("LKNE", "LeftLeg", 0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    ("LKNM", "LeftLeg", 0.0, (0.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),
    ("LTIB", "LeftLeg", 0.55, (0.0, 0.0, 0.0), (1.0, -0.3, 0.0)),
    ("LANK", "LeftFoot", 0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    ("LMED", "LeftFoot", 0.0, (0.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),
    ("LHEE", "LeftFoot", 0.0, (0.0, 0.02, -0.035), (0.0, 1.0, 0.0)),
    ("LTOE", "LeftToeBase", 0.0, (0.0, 0.0, 0.0), (0.0, -0.2, 1.0)),
)
_MIDLINE = {"C7", "T10", "CLAV", "STRN", "RBAK"}


class MarkerSet(NamedTuple):
    """names (M,), face (M,) long into the 5000-triangle faces, bary (M, 3)."""

    names: list[str]
    face: torch.Tensor
    bary: torch.Tensor

    def positions(self, vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
        """(T, V, 3) vertices -> (T, M, 3) marker positions."""
        tri = vertices[:, faces[self.face]]  # (T, M, 3, 3)
        return (tri * self.bary.to(vertices.dtype)[None, :, :, None]).sum(2)


def _definitions() -> list[tuple[str, str, float, np.ndarray, np.ndarray]]:
    out = []
    for name, bone, frac, off, d in _MARKERS:
        off, d = np.asarray(off, float), np.asarray(d, float)
        out.append((name, bone, frac, off, d / np.linalg.norm(d)))
        if name.startswith("L") and name not in _MIDLINE:
            mirror = np.array([-1.0, 1.0, 1.0])
            out.append(("R" + name[1:], bone.replace("Left", "Right"), frac, off * mirror, d * mirror))
    return out


def ray_mesh(origin: np.ndarray, direction: np.ndarray, tri: np.ndarray) -> tuple[int, np.ndarray] | None:
    """Nearest hit (face, barycentric (3,)) of a ray with triangles (F, 3, 3), Moller-Trumbore."""
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    p = np.cross(direction, e2)
    det = (e1 * p).sum(1)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - tri[:, 0]
    u = (s * p).sum(1) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = (e2 * q).sum(1) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
    if not hit.any():
        return None
    f = int(np.where(hit, t, np.inf).argmin())
    return f, np.array([1 - u[f] - v[f], u[f], v[f]])


def place_markers(rest: np.ndarray, faces: np.ndarray, bone_names: list[str], heads: np.ndarray,
                  tails: np.ndarray) -> MarkerSet:
    """Place the marker set on a rest mesh (V, 3) / (F, 3) with the rig's rest bones (31, 3)."""
    b = {n: k for k, n in enumerate(bone_names)}
    tri = rest[faces]
    names, fs, bs = [], [], []
    for name, bone, frac, off, d in _definitions():
        o = heads[b[bone]] + frac * (tails[b[bone]] - heads[b[bone]]) + off
        hit = ray_mesh(o, d, tri)
        if hit is None:
            raise InputError(f"marker {name} found no surface from bone {bone}")
        names.append(name)
        fs.append(hit[0])
        bs.append(hit[1])
    return MarkerSet(names, torch.as_tensor(np.asarray(fs), dtype=torch.long),
                     torch.as_tensor(np.asarray(bs), dtype=torch.float64))
