"""``OUT/motion.npz``: the tracked motion of a result (the project contract's keys).

Keys: pose (T, 39) float32; dof_names (39,); frame_index (T,) int; joints (T, J, 3) and
joint_names (J,); keypoints_coco17 (T, 17, 3); vertices (T, V, 3) float32 (float16 allowed) and
faces (F, 3); shape (a JSON string, as in init.json); uncertainty (T, 39). All positions are
world metres. Strings are stored as unicode arrays so the file loads without pickle.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mocap.errors import InputError

#: The keys every result's motion.npz holds.
MOTION_KEYS: tuple[str, ...] = (
    "pose", "dof_names", "frame_index", "joints", "joint_names", "keypoints_coco17",
    "vertices", "faces", "shape", "uncertainty",
)  # fmt: skip


@dataclass
class Motion:
    """A motion.npz in memory; fields a file lacks (when not required) are None.

    pose (T, 39); dof_names list; frame_index (T,) int64; joints (T, J, 3); joint_names list;
    keypoints_coco17 (T, 17, 3); vertices (T, V, 3); faces (F, 3) int64; shape dict;
    uncertainty (T, 39); extra: any other arrays the file holds.
    """

    pose: np.ndarray | None = None
    dof_names: list[str] | None = None
    frame_index: np.ndarray | None = None
    joints: np.ndarray | None = None
    joint_names: list[str] | None = None
    keypoints_coco17: np.ndarray | None = None
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None
    shape: dict | None = None
    uncertainty: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        for a in (self.frame_index, self.pose, self.vertices, self.keypoints_coco17, self.joints):
            if a is not None:
                return int(a.shape[0])
        return 0


def _numpy(x: Any, dtype=None) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=dtype)


def save_npz_atomic(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> Path:
    """np.savez into a temporary file renamed into place (a crash leaves the old file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:  # a file object: savez would append ".npz" to a name
        np.savez(f, **arrays)
    os.replace(tmp, path)
    return path


@torch.no_grad()
def write_motion_npz(
    path: str | os.PathLike,
    model,
    poses,
    frame_index,
    uncertainty=None,
    shape: dict | None = None,
    extra: dict[str, Any] | None = None,
    vertices_dtype=np.float32,
    chunk: int = 64,
) -> Path:
    """Pose the body model for every frame and write the contract's motion.npz.

    Args:
        path: the file (usually OUT/motion.npz); written atomically.
        model: a :class:`~mocap.body.BodyModel` of the actor's shape.
        poses: (T, 39) tracked poses.
        frame_index: (T,) timeline frame of each pose.
        uncertainty: (T, 39) per-DoF spread (e.g. the particles' std); zeros when None.
        shape: the actor shape as in init.json; default ``{"phenotype": model.phenotype}``.
        extra: more arrays to store (names must not clash with the contract's keys).
        vertices_dtype: np.float32 (default, accurate) or np.float16 (half the file).
        chunk: frames posed at once (bounds memory).
    """
    pose = _numpy(poses, np.float32)
    T = pose.shape[0] if pose.ndim == 2 else -1
    if pose.ndim != 2 or pose.shape[1] != len(model.dof_names):
        raise InputError(f"poses must have shape (T, {len(model.dof_names)}), got {pose.shape}")
    fidx = _numpy(frame_index)
    if fidx.shape != (T,) or not np.issubdtype(fidx.dtype, np.integer):
        raise InputError(f"frame_index must be ({T},) integers, got {fidx.shape} {fidx.dtype}")
    unc = np.zeros_like(pose) if uncertainty is None else _numpy(uncertainty, np.float32)
    if unc.shape != pose.shape:
        raise InputError(f"uncertainty must have shape {pose.shape}, got {unc.shape}")
    if np.dtype(vertices_dtype) not in (np.dtype(np.float16), np.dtype(np.float32)):
        raise InputError(f"vertices_dtype must be float16 or float32, got {np.dtype(vertices_dtype)}")
    extra = dict(extra or {})
    clash = sorted(set(extra) & set(MOTION_KEYS))
    if clash:
        raise InputError(f"extra arrays clash with motion.npz keys: {', '.join(clash)}")
    shape = {"phenotype": dict(model.phenotype)} if shape is None else shape

    V, J = model.num_vertices, len(model.joint_names)
    verts = np.empty((T, V, 3), dtype=vertices_dtype)
    joints = np.empty((T, J, 3), dtype=np.float32)
    kps = np.empty((T, 17, 3), dtype=np.float32)
    for s in range(0, T, chunk):
        out = model(torch.as_tensor(pose[s : s + chunk], dtype=model.dtype, device=model.device))
        verts[s : s + chunk] = out.vertices.cpu().numpy()
        joints[s : s + chunk] = out.joints.cpu().numpy()
        kps[s : s + chunk] = out.keypoints.cpu().numpy()

    arrays = {
        "pose": pose,
        "dof_names": np.array(model.dof_names, dtype=str),
        "frame_index": fidx.astype(np.int64),
        "joints": joints,
        "joint_names": np.array(model.joint_names, dtype=str),
        "keypoints_coco17": kps,
        "vertices": verts,
        "faces": _numpy(model.faces, np.int32),
        "shape": np.array(json.dumps(shape, sort_keys=True)),
        "uncertainty": unc,
    }
    arrays.update({k: _numpy(v) for k, v in extra.items()})
    return save_npz_atomic(path, arrays)


def read_motion_npz(path: str | os.PathLike, required: tuple[str, ...] | None = MOTION_KEYS) -> Motion:
    """Read and validate a motion.npz.

    Args:
        path: the file.
        required: keys that must be present (InputError naming the missing ones); None or
            () accepts any subset (e.g. a ground-truth motion).
    Raises:
        InputError for a missing or unreadable file, missing keys or inconsistent shapes.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such motion file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: not a readable .npz ({str(e).splitlines()[0]})") from None
    missing = [k for k in (required or ()) if k not in arrays]
    if missing:
        raise InputError(f"{path}: missing keys {', '.join(missing)}")

    m = Motion(extra={k: v for k, v in arrays.items() if k not in MOTION_KEYS})
    for k in ("pose", "uncertainty", "joints", "keypoints_coco17", "vertices"):
        if k in arrays:
            setattr(m, k, arrays[k])
    for k in ("dof_names", "joint_names"):
        if k in arrays:
            setattr(m, k, [str(n) for n in arrays[k].reshape(-1)])
    if "frame_index" in arrays:
        m.frame_index = arrays["frame_index"].astype(np.int64).reshape(-1)
    if "faces" in arrays:
        m.faces = arrays["faces"].astype(np.int64)
    if "shape" in arrays:
        try:
            m.shape = json.loads(str(arrays["shape"]))
        except json.JSONDecodeError:
            raise InputError(f"{path}: key 'shape' is not a JSON string") from None
    _validate(m, path)
    return m


def _validate(m: Motion, path: Path) -> None:
    T = m.num_frames

    def bad(msg: str):
        raise InputError(f"{path}: {msg}")

    def frames_of(name: str, arr: np.ndarray | None, tail: tuple[int | None, ...]) -> None:
        if arr is None:
            return
        if arr.ndim != 1 + len(tail) or arr.shape[0] != T or any(
            w is not None and s != w for s, w in zip(arr.shape[1:], tail)
        ):
            want = ", ".join([str(T)] + ["_" if w is None else str(w) for w in tail])
            bad(f"'{name}' has shape {arr.shape}, expected ({want})")
        if arr.dtype.kind != "f":
            bad(f"'{name}' must be floating point, got {arr.dtype}")

    D = len(m.dof_names) if m.dof_names is not None else None
    J = len(m.joint_names) if m.joint_names is not None else None
    V = m.vertices.shape[1] if m.vertices is not None and m.vertices.ndim == 3 else None
    frames_of("pose", m.pose, (D,))
    frames_of("uncertainty", m.uncertainty, (m.pose.shape[1] if m.pose is not None else D,))
    frames_of("joints", m.joints, (J, 3))
    frames_of("keypoints_coco17", m.keypoints_coco17, (17, 3))
    frames_of("vertices", m.vertices, (None, 3))
    if m.frame_index is not None and len(np.unique(m.frame_index)) != T:
        bad("'frame_index' repeats a frame")
    if m.faces is not None:
        if m.faces.ndim != 2 or m.faces.shape[1] != 3:
            bad(f"'faces' has shape {m.faces.shape}, expected (F, 3)")
        if V is not None and m.faces.size and (m.faces.min() < 0 or m.faces.max() >= V):
            bad(f"'faces' index vertices outside 0..{V - 1}")
    if m.shape is not None and not isinstance(m.shape, dict):
        bad("'shape' must be a JSON object")
