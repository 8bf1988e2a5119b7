"""Product-of-exponentials kinematics, linear blend skinning and the analytic vertex Jacobian.

Small pure functions over any number of poses ``B`` (eqs. 1, 2 and 4 of Wang et al.). Rigid
transforms are carried as a rotation ``(..., 3, 3)`` and a translation ``(..., 3)``.
"""

from __future__ import annotations

import torch

from mocap.body.skeleton import Skeleton


def skew(v: torch.Tensor) -> torch.Tensor:
    """Cross-product matrix. (..., 3) -> (..., 3, 3), so that skew(a) @ b = a x b."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).unflatten(-1, (3, 3))


def rodrigues(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotation by ``angle`` about the unit ``axis``.

    Args:
        axis: (..., 3) unit vectors.
        angle: (...) radians, broadcast against axis' leading dims.
    Returns:
        (..., 3, 3) rotation matrices.
    """
    K = skew(axis)
    s = torch.sin(angle)[..., None, None]
    c = torch.cos(angle)[..., None, None]
    eye = torch.eye(3, dtype=K.dtype, device=K.device)
    return eye + s * K + (1 - c) * (K @ K)


def so3_exp(rotvec: torch.Tensor) -> torch.Tensor:
    """Rotation matrix of a rotation vector. (..., 3) -> (..., 3, 3), smooth at zero."""
    theta2 = (rotvec * rotvec).sum(-1)
    theta = torch.sqrt(theta2.clamp_min(1e-24))
    small = theta2 < 1e-8
    # Taylor expansions near zero keep the map (and its gradient) finite.
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp_min(1e-24))
    K = skew(rotvec)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def so3_left_jacobian(rotvec: torch.Tensor) -> torch.Tensor:
    """Left Jacobian J_l of SO(3): exp(r + d) ~= exp(J_l(r) d) exp(r). (..., 3) -> (..., 3, 3)."""
    theta2 = (rotvec * rotvec).sum(-1)
    theta = torch.sqrt(theta2.clamp_min(1e-24))
    small = theta2 < 1e-8
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp_min(1e-24))
    c = torch.where(
        small, 1.0 / 6 - theta2 / 120, (theta - torch.sin(theta)) / (theta2 * theta).clamp_min(1e-30)
    )
    K = skew(rotvec)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device)
    return eye + b[..., None, None] * K + c[..., None, None] * (K @ K)


def compose(Ra: torch.Tensor, ta: torch.Tensor, Rb: torch.Tensor, tb: torch.Tensor):
    """(Ra, ta) o (Rb, tb): x -> Ra (Rb x + tb) + ta."""
    return Ra @ Rb, (Ra @ tb[..., None])[..., 0] + ta


def global_transform(root: torch.Tensor, center: torch.Tensor):
    """The 6 global DoFs as a rigid transform x -> exp([r]) (x - c) + c + t.

    Args:
        root: (B, 6) = (tx, ty, tz, rx, ry, rz).
        center: (3,) rest pelvis centre c.
    Returns:
        R (B, 3, 3), t (B, 3).
    """
    R = so3_exp(root[:, 3:])
    t = root[:, :3] + center - (R @ center)
    return R, t


def joint_transforms(angles: torch.Tensor, skel: Skeleton):
    """Cumulative transforms of the 33 revolute twists along their chains (eq. 2).

    G_d = G_parent(d) o exp(theta_d xi_d), with exp(theta xi) the rotation by theta about the
    axis w through q: x -> R (x - q) + q. The global transform is not included.

    Args:
        angles: (B, 33) joint angles.
    Returns:
        R (B, 33, 3, 3), t (B, 33, 3): G_d for every joint angle d.
    """
    B, D = angles.shape
    Rl = rodrigues(skel.axes[None].expand(B, D, 3), angles)  # (B, D, 3, 3)
    tl = skel.points - (Rl @ skel.points[..., None])[..., 0]  # (B, D, 3)
    # DoFs are listed parent first, so one pass along them composes every chain; the loop
    # runs over the 33 angles (batched over poses), never over poses or vertices.
    Rs, ts = [], []
    for d in range(D):
        p = int(skel.dof_parent[d])
        if p < 0:
            Rs.append(Rl[:, d])
            ts.append(tl[:, d])
        else:
            R, t = compose(Rs[p], ts[p], Rl[:, d], tl[:, d])
            Rs.append(R)
            ts.append(t)
    return torch.stack(Rs, 1), torch.stack(ts, 1)


def segment_transforms(pose: torch.Tensor, skel: Skeleton):
    """World transform of every segment: T_s = exp(theta_0 xi_0) o G_(last angle of s).

    Args:
        pose: (B, 39).
    Returns:
        R (B, S, 3, 3), t (B, S, 3); also the per-angle (R, t) before each angle is applied
        (B, 33, 3, 3), (B, 33, 3), i.e. T_0 o G_parent(d), used by the Jacobian.
    """
    R0, t0 = global_transform(pose[:, :6], skel.root_center)
    Gr, Gt = joint_transforms(pose[:, 6:], skel)
    Wr, Wt = compose(R0[:, None], t0[:, None], Gr, Gt)  # (B, 33, ...) world per angle
    D = Gr.shape[1]
    # Index D (one past the angles) stands for "global only".
    allR = torch.cat([Wr, R0[:, None]], 1)
    allt = torch.cat([Wt, t0[:, None]], 1)
    seg = torch.where(skel.segment_dof < 0, D, skel.segment_dof)
    par = torch.where(skel.dof_parent < 0, D, skel.dof_parent)
    return allR[:, seg], allt[:, seg], allR[:, par], allt[:, par]


def blend_transforms(weights: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Per-vertex blended affine maps sum_s w_vs T_s as a (B, V, 12) matmul.

    Args:
        weights: (V, S) skinning weights, rows summing to 1.
        R: (B, S, 3, 3), t: (B, S, 3).
    Returns:
        (B, V, 12): the 3x3 linear part (row-major) then the translation.
    """
    A = torch.cat([R.flatten(-2), t], -1)  # (B, S, 12)
    return weights @ A  # broadcasts (V, S) @ (B, S, 12) -> (B, V, 12)


def lbs(rest: torch.Tensor, weights: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Linear blend skinning, eq. (1): v = sum_s w_s T_s v0.

    Args:
        rest: (V, 3) rest vertices; weights: (V, S); R: (B, S, 3, 3); t: (B, S, 3).
    Returns:
        (B, V, 3) posed vertices.
    """
    M = blend_transforms(weights, R, t)
    lin = M[..., :9].unflatten(-1, (3, 3))
    return (lin @ rest[..., None])[..., 0] + M[..., 9:]


def sparse_blend_index(weights: torch.Tensor, ancestor: torch.Tensor):
    """Non-zero structure of w_vs * m_sd, cached per (weights, ancestor) pair.

    Returns:
        pv, ps, pw: (N1,) vertex, segment and weight of each non-zero skinning weight;
        tk, td: (N2,) for every (pair, angle) with the angle moving the pair's segment.
    """
    key = (weights.data_ptr(), ancestor.data_ptr(), tuple(weights.shape))
    hit = _SPARSE_CACHE.get(key)
    if hit is not None:
        return hit
    pv, ps = torch.nonzero(weights > 0, as_tuple=True)
    pw = weights[pv, ps]
    tk, td = torch.nonzero(ancestor[ps] > 0, as_tuple=True)
    out = (pv, ps, pw, tk, td)
    _SPARSE_CACHE.clear()  # one model at a time is the common case; keep memory bounded
    _SPARSE_CACHE[key] = out
    return out


_SPARSE_CACHE: dict = {}


def vertex_jacobian(
    verts: torch.Tensor,
    pose: torch.Tensor,
    weights: torch.Tensor,
    seg_R: torch.Tensor,
    seg_t: torch.Tensor,
    pre_R: torch.Tensor,
    pre_t: torch.Tensor,
    rest: torch.Tensor,
    skel: Skeleton,
    ancestor: torch.Tensor,
) -> torch.Tensor:
    """Analytic Jacobian dv/dpose of the skinned vertices, eq. (4), from the twist structure.

    For a joint angle d with world axis w' = R_pre w_d through q' = T_pre(q_d) (its twist moved
    to the current pose by the adjoint of the transform before it), a point rigidly carried by a
    segment below d moves with w' x (x - q'). Blending: dv/dtheta_d = w' x (Y_d - q' a_d) with
    Y_d = sum_s w_s [d moves s] T_s v0 and a_d = sum_s w_s [d moves s]. Global translation has
    Jacobian I; the global rotation vector r has -[v - c - t]_x J_l(r).

    Args:
        verts: (B, V, 3) posed vertices; pose: (B, 39); weights: (V, S); seg_R/seg_t: segment
        transforms (B, S, 3, 3)/(B, S, 3); pre_R/pre_t: transform before each angle
        (B, 33, 3, 3)/(B, 33, 3); rest: (V, 3); ancestor: (S, 33) float mask.
    Returns:
        (B, V, 3, 39).
    """
    B, V, _ = verts.shape
    D = ancestor.shape[1]
    # Y (B, 33, V, 3) = sum_s (w_vs * m_sd) (R_s v0 + t_s), over the few (vertex, segment,
    # angle) triples that are non-zero (a vertex hangs on 1-4 segments, each under <= 11 angles).
    pv, ps, pw, tk, td = sparse_blend_index(weights, ancestor)
    x = (seg_R[:, ps] @ rest[pv][..., None])[..., 0] + seg_t[:, ps]  # (B, N1, 3)
    Y = verts.new_zeros(B, D * V, 3)
    Y.index_add_(1, td * V + pv[tk], pw[tk, None] * x[:, tk])
    Y = Y.view(B, D, V, 3)
    a = weights @ ancestor  # (V, 33)
    w = (pre_R @ skel.axes[..., None])[..., 0]  # (B, 33, 3)
    q = (pre_R @ skel.points[..., None])[..., 0] + pre_t  # (B, 33, 3)
    rel = Y - q[:, :, None] * a.T[None, :, :, None]  # (B, 33, V, 3)
    J_joint = torch.linalg.cross(w[:, :, None].expand_as(rel), rel)  # (B, 33, V, 3)
    J = verts.new_zeros(B, V, 3, 39)
    J[..., :3] = torch.eye(3, dtype=verts.dtype, device=verts.device)
    c_t = skel.root_center + pose[:, None, :3]  # (B, 1, 3)
    Jl = so3_left_jacobian(pose[:, 3:6])  # (B, 3, 3)
    J[..., 3:6] = -skew(verts - c_t) @ Jl[:, None]
    J[..., 6:] = J_joint.permute(0, 2, 3, 1)
    return J
