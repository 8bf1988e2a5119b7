"""Skinning and Jacobian throughput of the body model (``mocap bench body``)."""

from __future__ import annotations

import time

import torch


def _time(fn, repeat: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def run(quick: bool = False, device: str = "cpu") -> dict:
    """Poses per second of batched skinning (B=64) and the time of the analytic Jacobian."""
    from mocap.body import BodyModel

    body = BodyModel.create(device=device)
    B = 64
    g = torch.Generator().manual_seed(0)
    pose = body.clamp(torch.randn(B, 39, generator=g) * 0.3).to(device)
    repeat = 5 if quick else 30
    with torch.no_grad():
        t_skin = _time(lambda: body.vertices(pose), repeat)
        t_jac = _time(lambda: body.jacobian(pose), max(2, repeat // 5))
        t_jac1 = _time(lambda: body.jacobian(pose[:1]), repeat)
        verts, J = body.jacobian(pose[:1])
        delta = torch.randn(B, 39, generator=g).to(device) * 1e-2
        t_lin = _time(lambda: body.linearized(verts[0], J[0], delta), repeat)
    return {
        "name": "body",
        "device": str(device),
        "torch_threads": torch.get_num_threads(),
        "vertices": body.num_vertices,
        "triangles": int(body.faces.shape[0]),
        "batch": B,
        "skinning_ms_per_batch": t_skin * 1e3,
        "skinning_poses_per_s": B / t_skin,
        "jacobian_ms_per_batch": t_jac * 1e3,
        "jacobian_ms_one_pose": t_jac1 * 1e3,
        "linearized_update_ms_per_batch": t_lin * 1e3,
    }
