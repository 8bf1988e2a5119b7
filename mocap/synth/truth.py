"""Ground truth of a synthetic take: the true actor, its 39-DoF fit, markers, shape and masks.

Files (see the project contract): ``gt/motion.npz`` with the result keys (pose, dof_names,
frame_index, joints, joint_names, keypoints_coco17, vertices, faces, shape, uncertainty) plus
``fit_residual_cm`` and ``fit_joint_residual_cm`` per frame; ``gt/markers.npz`` (positions and
how each marker sits on the 5000-triangle mesh); ``gt/init.json`` (the true phenotype and the
frame-0 pose). Masks are written by the take while rendering.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch

from mocap.body.skeleton import COCO17_NAMES, DOF_NAMES, JOINT_NAMES
from mocap.synth.markers import MarkerSet


def _save_npz(path: Path, **arrays) -> None:
    """np.savez with a fixed member order and no compression (byte-identical for equal data)."""
    tmp = path.with_name(path.stem + ".partial.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def write_truth(gt: Path, phenotype: dict[str, float], pose: torch.Tensor, fit_res: np.ndarray,
                fit_joint_res: np.ndarray, joints: torch.Tensor, keypoints: torch.Tensor,
                vertices: torch.Tensor, faces: torch.Tensor, markers: MarkerSet) -> dict:
    """Write gt/motion.npz, gt/markers.npz and gt/init.json; returns a summary."""
    gt.mkdir(parents=True, exist_ok=True)
    T = int(pose.shape[0])
    shape = {"phenotype": {k: float(v) for k, v in phenotype.items()}}
    _save_npz(
        gt / "motion.npz",
        pose=pose.float().numpy(),
        dof_names=np.asarray(DOF_NAMES),
        frame_index=np.arange(T, dtype=np.int64),
        joints=joints.float().numpy(),
        joint_names=np.asarray(JOINT_NAMES),
        keypoints_coco17=keypoints.float().numpy(),
        keypoint_names=np.asarray(COCO17_NAMES),
        vertices=vertices.float().numpy(),
        faces=faces.long().numpy(),
        shape=np.asarray(json.dumps(shape, sort_keys=True)),
        uncertainty=np.zeros((T, len(DOF_NAMES)), np.float32),
        fit_residual_cm=fit_res.astype(np.float32),
        fit_joint_residual_cm=fit_joint_res.astype(np.float32),
    )
    positions = markers.positions(vertices.double(), faces.long()).float().numpy()
    _save_npz(
        gt / "markers.npz",
        positions=positions,
        names=np.asarray(markers.names),
        face=markers.face.numpy(),
        bary=markers.bary.float().numpy(),
        faces=faces.long().numpy(),
    )
    init = {
        "shape": shape,
        "keyframes": [{"frame": 0, "pose": {n: float(v) for n, v in zip(DOF_NAMES, pose[0].tolist())}}],
    }
    (gt / "init.json").write_text(json.dumps(init, indent=2) + "\n", encoding="utf-8")
    return {"frames": T, "markers": len(markers.names), "fit_residual_cm_mean": float(fit_res.mean()),
            "fit_residual_cm_max": float(fit_res.max()), "fit_joint_residual_cm_mean": float(fit_joint_res.mean())}
