"""Scoring a result folder against a synthetic take's ground truth (``mocap eval``).

Reads OUT/motion.npz and TAKE/gt/{markers.npz, motion.npz}, keeps the ground-truth frames the
result covers (by ``frame_index``: a result of ``--frames A:B`` is scored on A..B-1 only, and the
markers are tied at its first frame), and writes OUT/metrics.json and OUT/marker_error.png.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from mocap.body.skeleton import COCO17_NAMES
from mocap.errors import InputError
from mocap.evaluate.joints import mpjpe
from mocap.evaluate.markers import marker_error
from mocap.evaluate.plot import plot_marker_error
from mocap.results.motion_npz import Motion, read_motion_npz
from mocap.results.timing import write_json_atomic

#: A frame whose marker error exceeds this is counted as lost (the tracker lost the actor).
LOST_CM = 10.0
#: Root-relative MPJPE subtracts the mid-hip.
HIP_CENTRE = ("left_hip", "right_hip")


def summary(per_frame: np.ndarray) -> dict:
    """{"mean", "median", "max", "min", "std", "per_frame"} of a per-frame error (NaN -> null)."""
    err = np.asarray(per_frame, dtype=np.float64)
    ok = np.isfinite(err)

    def stat(fn) -> float | None:
        return float(fn(err[ok])) if ok.any() else None

    return {
        "mean": stat(np.mean),
        "median": stat(np.median),
        "max": stat(np.max),
        "min": stat(np.min),
        "std": stat(np.std),
        "per_frame": [float(e) if math.isfinite(e) else None for e in err.tolist()],
    }


def read_markers(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """positions (T, M, 3) and frame_index (T,) if the file has one."""
    if not path.is_file():
        raise InputError(f"{path}: no such marker file")
    try:
        with np.load(path, allow_pickle=False) as d:
            if "positions" not in d.files:
                raise InputError(f"{path}: missing key positions")
            pos = d["positions"]
            fidx = d["frame_index"].astype(np.int64).reshape(-1) if "frame_index" in d.files else None
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: not a readable .npz ({str(e).splitlines()[0]})") from None
    if pos.ndim != 3 or pos.shape[-1] != 3 or pos.dtype.kind != "f":
        raise InputError(f"{path}: 'positions' must be (T, M, 3) floats, got {pos.shape} {pos.dtype}")
    if fidx is not None and fidx.shape[0] != pos.shape[0]:
        raise InputError(f"{path}: {fidx.shape[0]} frame_index entries for {pos.shape[0]} frames")
    return pos, fidx


def _rows(result_frames: np.ndarray, gt_frames: np.ndarray, what: str) -> np.ndarray:
    """Row of each result frame in a ground-truth array (InputError naming a missing frame)."""
    where = {int(f): i for i, f in enumerate(gt_frames.tolist())}
    missing = [int(f) for f in result_frames.tolist() if int(f) not in where]
    if missing:
        raise InputError(
            f"{what} has no frame {missing[0]} of the result ({len(missing)} missing; it covers "
            f"{int(gt_frames.min())}..{int(gt_frames.max())})"
        )
    return np.array([where[int(f)] for f in result_frames.tolist()], dtype=np.int64)


def _gt_frames(gt: Motion, markers_fidx: np.ndarray | None, n_markers: int) -> tuple[np.ndarray, np.ndarray]:
    """Timeline frames of the gt motion rows and of the marker rows."""
    T = gt.num_frames
    gt_fidx = gt.frame_index if gt.frame_index is not None else np.arange(T)
    if markers_fidx is not None:
        return gt_fidx, markers_fidx
    if n_markers == T:
        return gt_fidx, gt_fidx
    return gt_fidx, np.arange(n_markers)


def evaluate(
    result_dir: str | os.PathLike, take_dir: str | os.PathLike, lost_cm: float = LOST_CM, plot: bool = True,
    align_cameras: str | os.PathLike | None = None,
) -> dict:
    """Score a result against a take's ground truth and write OUT/metrics.json (+ the plot).

    Returns the metrics dict:
    ``{"frames": T, "first_frame", "last_frame", "markers": M,
    "marker_error_cm": {"mean", "median", "max", "min", "std", "per_frame"},
    "mpjpe_cm": {...} (COCO-17 keypoints, world), "mpjpe_root_relative_cm": {...} (mid-hip
    subtracted), "joint_mpjpe_cm": {..., "joints": names} (joints named alike in both, if the
    ground truth has joints), "lost_threshold_cm", "lost_frames": n, "lost_fraction",
    "lost_frame_list": [timeline frames], "result", "gt"}``.

    ``align_cameras``: the cameras.json the result was tracked with, when its world is not the
    truth's (a run from raw videos): the result is carried into the true world by the similarity
    of those cameras to the take's true ones (:mod:`mocap.evaluate.align`, never fitted to the
    body), reported as ``"alignment"``.
    """
    out, take = Path(result_dir), Path(take_dir)
    if not out.is_dir():
        raise InputError(f"{out}: no such result folder")
    if not (take / "gt").is_dir():
        raise InputError(f"{take}: no gt/ folder (only synthetic takes have ground truth)")
    res = read_motion_npz(out / "motion.npz", required=("frame_index", "vertices", "faces", "keypoints_coco17"))
    gt = read_motion_npz(take / "gt" / "motion.npz", required=("keypoints_coco17",))
    pos, m_fidx = read_markers(take / "gt" / "markers.npz")
    T = res.num_frames
    if T == 0:
        raise InputError(f"{out / 'motion.npz'}: the result has no frames")
    gt_fidx, marker_fidx = _gt_frames(gt, m_fidx, pos.shape[0])
    alignment = None
    if align_cameras is not None:
        from mocap.cameras import read_cameras_json
        from mocap.evaluate.align import camera_similarity

        if not (take / "cameras.json").is_file():
            raise InputError(f"{take}: no cameras.json to align {align_cameras} to")
        sim = camera_similarity(read_cameras_json(align_cameras), read_cameras_json(take / "cameras.json"))
        res.vertices = sim.apply(res.vertices).astype(np.float32)
        res.keypoints_coco17 = sim.apply(res.keypoints_coco17).astype(np.float32)
        if res.joints is not None:
            res.joints = sim.apply(res.joints).astype(np.float32)
        alignment = {"cameras": str(align_cameras), **sim.describe()}

    order = np.argsort(res.frame_index, kind="stable")  # score in time order
    frames = res.frame_index[order]
    markers = pos[_rows(frames, marker_fidx, "gt/markers.npz")]
    gt_rows = _rows(frames, gt_fidx, "gt/motion.npz")

    marker_cm = marker_error(markers, res.vertices[order].astype(np.float64), res.faces)
    kp_cm = mpjpe(gt.keypoints_coco17[gt_rows], res.keypoints_coco17[order])
    kp_rel_cm = mpjpe(
        gt.keypoints_coco17[gt_rows], res.keypoints_coco17[order], COCO17_NAMES, COCO17_NAMES, HIP_CENTRE
    )
    lost = np.isfinite(marker_cm) & (marker_cm > lost_cm)
    metrics = {
        "frames": int(T),
        "first_frame": int(frames[0]),
        "last_frame": int(frames[-1]),
        "frame_index": [int(f) for f in frames.tolist()],
        "markers": int(pos.shape[1]),
        "marker_error_cm": summary(marker_cm),
        "mpjpe_cm": summary(kp_cm),
        "mpjpe_root_relative_cm": summary(kp_rel_cm),
        "lost_threshold_cm": float(lost_cm),
        "lost_frames": int(lost.sum()),
        "lost_fraction": float(lost.mean()),
        "lost_frame_list": [int(f) for f in frames[lost].tolist()],
        "result": str(out),
        "gt": str(take),
    }
    if alignment is not None:
        metrics["alignment"] = alignment
    if gt.joints is not None and gt.joint_names is not None and res.joints is not None and res.joint_names is not None:
        jcm = mpjpe(gt.joints[gt_rows], res.joints[order], gt.joint_names, res.joint_names)
        common = [n for n in gt.joint_names if n in set(res.joint_names)]
        metrics["joint_mpjpe_cm"] = {**summary(jcm), "joints": common}
    write_json_atomic(out / "metrics.json", metrics)
    if plot:
        plot_marker_error(out / "marker_error.png", frames, marker_cm, lost_cm, title=f"Marker error: {out.name}")
    return metrics
