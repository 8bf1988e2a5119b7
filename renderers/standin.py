"""A stand-in body for tests and benchmarks: 16 ellipsoids arranged like a standing person.

The real body mesh comes from the project's body module; until it is passed in, this gives a
closed ~5000-triangle mesh with the same scale (1.7 m tall, z up, feet at z = 0), a part label
per face and a kinematic tree, so that random per-part rotations move triangles the way a
sampler's particles do. Also the benchmark cameras: 960x540 images, focal 800 px, 3.5 m away.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
import trimesh

# name, centre, radii, parent, pivot (joint) -- metres, world z up, person faces -y
_PARTS = [
    ("pelvis", (0.0, 0.0, 0.95), (0.16, 0.11, 0.10), None, (0.0, 0.0, 0.95)),
    ("abdomen", (0.0, 0.0, 1.12), (0.14, 0.10, 0.10), "pelvis", (0.0, 0.0, 1.02)),
    ("chest", (0.0, 0.0, 1.32), (0.18, 0.12, 0.14), "abdomen", (0.0, 0.0, 1.22)),
    ("head", (0.0, 0.0, 1.60), (0.085, 0.10, 0.115), "chest", (0.0, 0.0, 1.47)),
    ("upperarm_l", (0.25, 0.0, 1.28), (0.05, 0.05, 0.15), "chest", (0.23, 0.0, 1.42)),
    ("forearm_l", (0.27, 0.0, 1.00), (0.04, 0.04, 0.13), "upperarm_l", (0.26, 0.0, 1.13)),
    ("hand_l", (0.28, 0.0, 0.80), (0.025, 0.045, 0.08), "forearm_l", (0.28, 0.0, 0.87)),
    ("upperarm_r", (-0.25, 0.0, 1.28), (0.05, 0.05, 0.15), "chest", (-0.23, 0.0, 1.42)),
    ("forearm_r", (-0.27, 0.0, 1.00), (0.04, 0.04, 0.13), "upperarm_r", (-0.26, 0.0, 1.13)),
    ("hand_r", (-0.28, 0.0, 0.80), (0.025, 0.045, 0.08), "forearm_r", (-0.28, 0.0, 0.87)),
    ("thigh_l", (0.09, 0.0, 0.70), (0.075, 0.075, 0.21), "pelvis", (0.09, 0.0, 0.90)),
    ("shin_l", (0.09, 0.0, 0.30), (0.055, 0.055, 0.20), "thigh_l", (0.09, 0.0, 0.49)),
    ("foot_l", (0.09, -0.06, 0.04), (0.045, 0.11, 0.04), "shin_l", (0.09, 0.0, 0.09)),
    ("thigh_r", (-0.09, 0.0, 0.70), (0.075, 0.075, 0.21), "pelvis", (-0.09, 0.0, 0.90)),
    ("shin_r", (-0.09, 0.0, 0.30), (0.055, 0.055, 0.20), "thigh_r", (-0.09, 0.0, 0.49)),
    ("foot_r", (-0.09, -0.06, 0.04), (0.045, 0.11, 0.04), "shin_r", (-0.09, 0.0, 0.09)),
]

PART_NAMES = tuple(p[0] for p in _PARTS)


class StandInBody(NamedTuple):
    """verts (V, 3) float32, faces (F, 3) long, face_part (F,) long, vert_part (V,) long,
    parents (P,) long (-1 for the root), pivots (P, 3) float32."""

    verts: torch.Tensor
    faces: torch.Tensor
    face_part: torch.Tensor
    vert_part: torch.Tensor
    parents: torch.Tensor
    pivots: torch.Tensor


def standin_body(subdivisions: int = 2) -> StandInBody:
    """The 16-ellipsoid body; ``subdivisions=2`` gives 5120 triangles, 2592 vertices."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    sv = np.asarray(sphere.vertices, dtype=np.float64)
    sf = np.asarray(sphere.faces, dtype=np.int64)
    verts, faces, fpart, vpart = [], [], [], []
    for k, (_, centre, radii, _, _) in enumerate(_PARTS):
        faces.append(sf + len(sv) * k)
        verts.append(sv * np.asarray(radii) + np.asarray(centre))
        fpart.append(np.full(len(sf), k))
        vpart.append(np.full(len(sv), k))
    names = {p[0]: i for i, p in enumerate(_PARTS)}
    parents = [(-1 if p[3] is None else names[p[3]]) for p in _PARTS]
    return StandInBody(
        torch.as_tensor(np.concatenate(verts), dtype=torch.float32),
        torch.as_tensor(np.concatenate(faces), dtype=torch.long),
        torch.as_tensor(np.concatenate(fpart), dtype=torch.long),
        torch.as_tensor(np.concatenate(vpart), dtype=torch.long),
        torch.as_tensor(parents, dtype=torch.long),
        torch.as_tensor([p[4] for p in _PARTS], dtype=torch.float32),
    )


def _rodrigues(aa: torch.Tensor) -> torch.Tensor:
    """Axis-angle (..., 3) -> rotation (..., 3, 3)."""
    theta = aa.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    k = aa / theta
    kx, ky, kz = k.unbind(-1)
    z = torch.zeros_like(kx)
    Kx = torch.stack([z, -kz, ky, kz, z, -kx, -ky, kx, z], -1).view(*aa.shape[:-1], 3, 3)
    s = torch.sin(theta)[..., None]
    c = torch.cos(theta)[..., None]
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand_as(Kx)
    return eye + s * Kx + (1 - c) * (Kx @ Kx)


def pose_body(body: StandInBody, rotvecs: torch.Tensor, trans: torch.Tensor | None = None) -> torch.Tensor:
    """Posed vertices (B, V, 3) from per-part local rotations ``rotvecs`` (B, P, 3) about each
    part's joint, composed down the kinematic tree, plus a root translation (B, 3)."""
    B, P, _ = rotvecs.shape
    Rl = _rodrigues(rotvecs.to(body.verts.dtype))
    piv = body.pivots.to(Rl.dtype)
    Rg = [None] * P
    tg = [None] * P
    for p in range(P):  # parents come before children in _PARTS
        # local transform: rotate about the joint, x -> R (x - piv) + piv
        tl = piv[p] - Rl[:, p] @ piv[p]
        q = int(body.parents[p])
        if q < 0:
            Rg[p], tg[p] = Rl[:, p], tl.expand(B, 3)
        else:
            Rg[p] = Rg[q] @ Rl[:, p]
            tg[p] = (Rg[q] @ tl.unsqueeze(-1)).squeeze(-1) + tg[q]
    Rg = torch.stack(Rg, 1)  # (B, P, 3, 3)
    tg = torch.stack(tg, 1)
    vp = body.vert_part
    out = torch.einsum("bvij,vj->bvi", Rg[:, vp], body.verts) + tg[:, vp]
    if trans is not None:
        out = out + trans.unsqueeze(1)
    return out


def random_poses(
    body: StandInBody,
    B: int,
    angle: float = 0.15,
    moving_parts: list[int] | None = None,
    seed: int = 0,
) -> torch.Tensor:
    """(B, V, 3) poses: random rotations (radians, std ``angle``) of ``moving_parts`` (all parts
    if None) and, when all parts move, a small root translation."""
    g = torch.Generator().manual_seed(seed)
    P = len(body.parents)
    rv = torch.zeros(B, P, 3)
    parts = list(range(P)) if moving_parts is None else list(moving_parts)
    rv[:, parts] = torch.randn(B, len(parts), 3, generator=g) * angle
    trans = torch.randn(B, 3, generator=g) * 0.02 if moving_parts is None else None
    return pose_body(body, rv, trans)


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> tuple[torch.Tensor, torch.Tensor]:
    """R (3, 3), t (3,) of an OpenCV camera at ``eye`` looking at ``target`` (``up`` is world up)."""
    eye = torch.as_tensor(eye, dtype=torch.float64)
    f = torch.as_tensor(target, dtype=torch.float64) - eye
    f = f / f.norm()
    r = torch.linalg.cross(f, torch.as_tensor(up, dtype=torch.float64))
    r = r / r.norm()
    d = torch.linalg.cross(f, r)  # image y points down
    R = torch.stack([r, d, f])
    return R.float(), (-R @ eye).float()


def standin_cameras(
    C: int = 2,
    distance: float = 3.5,
    image_size: tuple[int, int] = (540, 960),
    focal: float = 800.0,
    rect: tuple[int, int] = (400, 300),
    centre: tuple[float, float, float] = (0.0, 0.0, 0.85),
    up: int = 2,
):
    """C cameras around the body: K (C, 3, 3), R (C, 3, 3), t (C, 3), origin (C, 2) of the
    ``rect`` = (H, W) rectangle centred on the projected body centre, inside the image.

    Cameras stand ``distance`` from ``centre`` in the plane normal to world axis ``up``, 0.25 m
    above the centre, camera 0 on the -y side (z up) and the others 70 degrees apart."""
    Hi, Wi = image_size
    K = torch.tensor([[focal, 0.0, Wi / 2.0], [0.0, focal, Hi / 2.0], [0.0, 0.0, 1.0]])
    Ks, Rs, ts, origins = [], [], [], []
    a1, a2 = {0: (1, 2), 1: (2, 0), 2: (0, 1)}[up]  # the horizontal axes
    upv = [0.0, 0.0, 0.0]
    upv[up] = 1.0
    for c in range(C):
        az = math.radians(-90.0 + 70.0 * c)  # camera 0 in front (-y), then 70 deg steps
        eye = list(centre)
        eye[a1] += distance * math.cos(az)
        eye[a2] += distance * math.sin(az)
        eye[up] += 0.25
        R, t = look_at(eye, centre, up=upv)
        p = K @ (R @ torch.tensor(centre) + t)
        u, v = float(p[0] / p[2]), float(p[1] / p[2])
        x0 = min(max(int(round(u - rect[1] / 2)), 0), Wi - rect[1])
        y0 = min(max(int(round(v - rect[0] / 2)), 0), Hi - rect[0])
        Ks.append(K)
        Rs.append(R)
        ts.append(t)
        origins.append((x0, y0))
    return (
        torch.stack(Ks),
        torch.stack(Rs),
        torch.stack(ts),
        torch.tensor(origins, dtype=torch.long),
    )
