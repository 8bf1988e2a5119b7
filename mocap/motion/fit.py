"""Fitting the tracker's 39 DoFs to a true posed body: the ground-truth pose of a synthetic take.

For every frame the pose chi of :class:`~mocap.body.BodyModel` (built with the true phenotype)
minimises ``sum_v |v(chi) - v*|^2 + w_j sum_k |j_k(chi) - j*_k|^2`` over the vertices of the
true mesh (same topology) and the output joints of the true rig, by Levenberg-Marquardt with the
model's analytic Jacobian, projected onto the joint limits (``model.clamp``). Frame 0 starts
from a rigid (Kabsch) alignment of the torso; every later frame from the previous solution.
What the 39-DoF skeleton cannot express (anny's 31 bones: three spine bones, two neck bones,
the hip and shoulder bones, fingers and toes; joint limits) is the residual, reported per frame.
"""

from __future__ import annotations

import contextlib
from typing import NamedTuple

import numpy as np
import torch

from mocap.body import BodyModel, kinematics
from mocap.body.kinematics import skew, so3_left_jacobian
from mocap.body.skeleton import JOINT_NAMES

#: Joints on the pelvis and torso, used for the rigid start of frame 0.
_TORSO = ("pelvis", "spine", "l_hip", "r_hip", "neck", "l_clavicle", "r_clavicle")


class PoseFit(NamedTuple):
    """pose (T, 39); residual_cm (T,) mean vertex distance; joint_residual_cm (T,) mean joint distance."""

    pose: torch.Tensor
    residual_cm: np.ndarray
    joint_residual_cm: np.ndarray


def joint_jacobian(model: BodyModel, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Output joints and their Jacobian w.r.t. the pose. pose (B, 39) -> (B, J, 3), (B, J, 3, 39).

    A joint is a point carried rigidly by one segment, so it moves like a vertex of weight 1 on
    that segment: w' x (p - q') for every angle above the segment, as in eq. (4).
    """
    skel = model.skeleton
    R, t, pR, pt = kinematics.segment_transforms(pose, skel)
    seg = skel.joint_segment
    p = (R[:, seg] @ skel.joint_points[..., None])[..., 0] + t[:, seg]  # (B, J, 3)
    anc = model._ancestor().to(pose.dtype)[seg]  # (J, 33)
    w = (pR @ skel.axes[..., None])[..., 0]  # (B, 33, 3)
    q = (pR @ skel.points[..., None])[..., 0] + pt  # (B, 33, 3)
    rel = p[:, :, None] - q[:, None]  # (B, J, 33, 3)
    Jj = torch.linalg.cross(w[:, None].expand_as(rel), rel) * anc[None, :, :, None]
    B, J = p.shape[:2]
    out = p.new_zeros(B, J, 3, 39)
    out[..., :3] = torch.eye(3, dtype=p.dtype)
    c_t = skel.root_center + pose[:, None, :3]
    out[..., 3:6] = -skew(p - c_t) @ so3_left_jacobian(pose[:, 3:6])[:, None]
    out[..., 6:] = Jj.permute(0, 1, 3, 2)
    return p, out


class _VertexJacobian:
    """The model's eq. (4) Jacobian for one pose, arranged as per-vertex small products.

    Same formula as :meth:`BodyModel.jacobian`; the blend Y_d = sum_s w_vs [d moves s] T_s v0
    is a batched (V, 33, S) @ (V, S, 3) product here, which is much faster for a single pose.
    """

    def __init__(self, model: BodyModel):
        self.model = model
        anc = model._ancestor().to(model.dtype)  # (S, 33)
        self.coef = (model.weights[:, :, None] * anc[None]).transpose(1, 2).contiguous()  # (V, 33, S)
        self.a = model.weights @ anc  # (V, 33)

    def __call__(self, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """pose (39,) -> vertices (V, 3), Jacobian (V, 3, 39)."""
        m = self.model
        skel = m.skeleton
        R, t, pR, pt = kinematics.segment_transforms(pose[None], skel)
        R, t, pR, pt = R[0], t[0], pR[0], pt[0]
        X = torch.einsum("sij,vj->vsi", R, m.rest) + t[None]  # (V, S, 3)
        verts = (m.weights[:, :, None] * X).sum(1)
        Y = torch.bmm(self.coef, X)  # (V, 33, 3)
        w = (pR @ skel.axes[..., None])[..., 0]  # (33, 3)
        q = (pR @ skel.points[..., None])[..., 0] + pt
        rel = Y - q[None] * self.a[..., None]
        Jj = torch.linalg.cross(w[None].expand_as(rel), rel)  # (V, 33, 3)
        J = verts.new_zeros(verts.shape[0], 3, 39)
        J[..., :3] = torch.eye(3, dtype=verts.dtype)
        c_t = skel.root_center + pose[:3]
        J[..., 3:6] = -skew(verts - c_t) @ so3_left_jacobian(pose[3:6])
        J[..., 6:] = Jj.transpose(1, 2)
        return verts, J


def _kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising |R src + t - dst|^2. (N, 3), (N, 3) -> (3, 3), (3,)."""
    cs, cd = src.mean(0), dst.mean(0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cd - R @ cs


def rigid_start(model: BodyModel, joints: torch.Tensor) -> torch.Tensor:
    """(39,) pose with only the global DoFs set, aligning the rest torso joints to ``joints`` (J, 3)."""
    from scipy.spatial.transform import Rotation

    idx = [JOINT_NAMES.index(n) for n in _TORSO]
    rest = model.skeleton.joint_points[idx].double().numpy()
    R, t = _kabsch(rest, joints[idx].double().numpy())
    c = model.skeleton.root_center.double().numpy()
    pose = torch.zeros(39, dtype=model.dtype)
    # x -> R (x - c) + c + t_g  equals  x -> R x + t  when t_g = t + R c - c
    pose[:3] = torch.as_tensor(t + R @ c - c)
    pose[3:6] = torch.as_tensor(Rotation.from_matrix(R).as_rotvec())
    return pose


@contextlib.contextmanager
def single_thread():
    """Run small per-frame tensor work on one thread (thread hand-offs dominate at this size)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def fit_poses(
    model: BodyModel,
    vertices: torch.Tensor,
    joints: torch.Tensor,
    joint_weight: float = 20.0,
    iterations: int = 12,
    first_iterations: int = 60,
    progress=None,
    start: torch.Tensor | None = None,
) -> PoseFit:
    """Fit the 39 DoFs to every frame of a true body.

    Args:
        model: the BodyModel of the true phenotype (same topology as ``vertices``).
        vertices: (T, V, 3) true vertices; joints: (T, J, 3) true output joints.
        joint_weight: weight of a joint's squared error relative to a vertex's.
        iterations: LM iterations per frame after the first; first_iterations for frame 0.
        progress: optional callable(n) called after each frame (a tqdm update).
        start: (39,) starting pose of frame 0 (e.g. :func:`root_start` from the true pelvis);
            default: a rigid alignment of the torso joints.
    """
    with single_thread():
        return _fit(model, vertices, joints, joint_weight, iterations, first_iterations, progress, start)


def root_start(model: BodyModel, pelvis_R: torch.Tensor, pelvis_p: torch.Tensor) -> torch.Tensor:
    """(39,) pose with the global DoFs of a known pelvis rotation (3, 3) and pelvis centre (3,).

    With the true rig's pelvis this starts the fit in the right basin even when the torso is
    bent far (a rigid fit of torso points tilts the pelvis then, and the fit stays there).
    """
    from scipy.spatial.transform import Rotation

    c = model.skeleton.root_center.double()
    pose = torch.zeros(39, dtype=model.dtype)
    pose[:3] = (pelvis_p.double() - c).to(model.dtype)  # x -> R (x - c) + c + t maps c to c + t
    pose[3:6] = torch.as_tensor(Rotation.from_matrix(pelvis_R.double().numpy()).as_rotvec(), dtype=model.dtype)
    return pose


def _fit(model, vertices, joints, joint_weight, iterations, first_iterations, progress, start=None) -> PoseFit:
    dt = torch.float64
    model64 = model.to(dtype=dt)
    V = vertices.to(dt)
    Jt = joints.to(dt)
    T = V.shape[0]
    poses = torch.zeros(T, 39, dtype=dt)
    res = np.zeros(T)
    jres = np.zeros(T)
    pose = (rigid_start(model64, Jt[0]) if start is None else start).to(dt)
    sw = float(np.sqrt(joint_weight))
    lower, upper = model64.skeleton.lower, model64.skeleton.upper
    vjac = _VertexJacobian(model64)
    for f in range(T):
        lam = 1e-3
        n_it = first_iterations if f == 0 else iterations
        cost = None
        for _ in range(n_it):
            v, Jv = vjac(pose)
            p, Jp = joint_jacobian(model64, pose[None])
            r = torch.cat([(v - V[f]).reshape(-1), sw * (p[0] - Jt[f]).reshape(-1)])
            A = torch.cat([Jv.reshape(-1, 39), sw * Jp[0].reshape(-1, 39)])
            if cost is None:
                cost = float(r @ r)
            # Angles held at a limit and pushed outward are frozen for this step.
            g = A.T @ r
            at_lo = (pose <= lower + 1e-9) & (g > 0)
            at_hi = (pose >= upper - 1e-9) & (g < 0)
            free = ~(at_lo | at_hi)
            H = A.T @ A
            improved = False
            for _ in range(8):
                Hd = H + lam * torch.diag(torch.diag(H).clamp_min(1e-9))
                delta = torch.zeros(39, dtype=dt)
                delta[free] = -torch.linalg.solve(Hd[free][:, free], g[free])
                cand = model64.clamp(pose + delta)
                oc = model64(cand[None])
                vc, pc = oc.vertices[0], oc.joints[0]
                rc = torch.cat([(vc - V[f]).reshape(-1), sw * (pc - Jt[f]).reshape(-1)])
                c_new = float(rc @ rc)
                if c_new < cost:
                    gain = cost - c_new
                    pose, cost, lam = cand, c_new, max(lam / 3, 1e-7)
                    improved = True
                    break
                lam *= 4
            if not improved or float(delta.abs().max()) < 1e-6 or gain < 1e-9 * cost:
                break
        poses[f] = pose
        out = model64(pose[None])
        res[f] = float((out.vertices[0] - V[f]).norm(dim=-1).mean()) * 100
        jres[f] = float((out.joints[0] - Jt[f]).norm(dim=-1).mean()) * 100
        if progress is not None:
            progress(1)
    return PoseFit(poses.to(model.dtype), res, jres)
