"""Held-out-view check of a tracked result on real footage (no ground truth).

Project the tracked COCO-17 keypoints and mesh into a calibrated camera (one that was, or was
not, used for tracking) and compare with what MediaPipe finds in that camera's video:

* keypoint error: per frame, the median pixel distance over the keypoints MediaPipe is confident
  about (``conf >= conf_min``), and PCK: the share of those within ``pck_frac`` of the person's
  bounding-box height (the box of MediaPipe's person mask, or of the confident keypoints when
  there is no mask);
* silhouette IoU: the projected tracked mesh (lens distortion applied per vertex, the overlay
  painter) against MediaPipe's person mask thresholded at 0.5.

Pure functions (:func:`keypoint_errors`, :func:`silhouette_iou`) carry the metrics;
:func:`evaluate_view` runs one camera end to end.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import cv2
import numpy as np
import torch

from mocap.cameras import Camera

__all__ = ["bbox_height", "evaluate_view", "keypoint_errors", "project_points", "render_mask",
           "silhouette_iou", "summarize"]


def project_points(cam: Camera, points: np.ndarray, frame: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) -> uv (N, 2) float64 with distortion, in_front (N,) bool."""
    uv, depth = cam.project(torch.as_tensor(np.asarray(points, np.float64)), frame=frame)
    return uv.numpy(), depth.numpy() > 0.01


def bbox_height(mask: np.ndarray | None = None, uv: np.ndarray | None = None, ok: np.ndarray | None = None) -> float:
    """Height in px of the person: rows spanned by ``mask > 0.5``, else of the ``ok`` keypoints; nan if none."""
    if mask is not None:
        rows = np.nonzero((np.asarray(mask) > 0.5).any(1))[0]
        if rows.size:
            return float(rows[-1] - rows[0] + 1)
    if uv is not None:
        ok = np.ones(len(uv), bool) if ok is None else np.asarray(ok, bool)
        if ok.sum() >= 2:
            return float(np.ptp(np.asarray(uv)[ok, 1]))
    return float("nan")


def keypoint_errors(pred_uv: np.ndarray, det_uv: np.ndarray, det_conf: np.ndarray, height: float,
                    conf_min: float = 0.5, pck_frac: float = 0.05, pred_ok: np.ndarray | None = None) -> dict:
    """One frame: predicted uv (K, 2) against detected uv (K, 2) with confidences (K,).

    Returns {"median_px", "mean_px", "pck", "n", "du_px", "dv_px"} (the last two: median signed
    predicted-minus-detected offset per axis) over keypoints with conf >= conf_min (and
    pred_ok); nan values and n = 0 when there are none. PCK threshold = pck_frac * height.
    """
    use = np.asarray(det_conf) >= conf_min
    if pred_ok is not None:
        use &= np.asarray(pred_ok, bool)
    use &= np.isfinite(pred_uv).all(1)
    if not use.any():
        nan = float("nan")
        return {"median_px": nan, "mean_px": nan, "pck": nan, "n": 0, "du_px": nan, "dv_px": nan}
    diff = np.asarray(pred_uv, np.float64)[use] - np.asarray(det_uv, np.float64)[use]
    d = np.linalg.norm(diff, axis=1)
    thr = pck_frac * height
    pck = float((d <= thr).mean()) if np.isfinite(thr) else float("nan")
    du, dv = np.median(diff, axis=0)
    return {"median_px": float(np.median(d)), "mean_px": float(d.mean()), "pck": pck, "n": int(use.sum()),
            "du_px": float(du), "dv_px": float(dv)}


def silhouette_iou(pred: np.ndarray, det: np.ndarray, threshold: float = 0.5) -> float:
    """IoU of two masks (bool, or probabilities thresholded at ``threshold``); nan if both are empty."""
    a = pred if pred.dtype == bool else pred > threshold
    b = det if det.dtype == bool else det > threshold
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else float("nan")


def render_mask(cam: Camera, vertices: np.ndarray, faces: np.ndarray, frame: int = 0) -> np.ndarray:
    """(H, W) bool silhouette of the mesh in ``cam`` (the overlay painter, distortion per vertex)."""
    from mocap.results.overlays import face_ids_painter, face_shading, mesh_orientation

    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    R, t = cam.pose_at(frame)
    xc = v @ R.numpy().T + t.numpy()
    front, _ = face_shading(xc, f, mesh_orientation(v, f))
    # both windings: the silhouette is the union of all faces in front of the camera
    uv, depth = cam.project(torch.from_numpy(v), frame=frame)
    ok_faces = (depth.numpy()[f] > 0.01).all(1)
    ids = face_ids_painter(uv.numpy(), depth.numpy(), f, ok_faces | front, (cam.height, cam.width))
    return ids >= 0


def summarize(per_frame: Sequence[dict], keys: Sequence[str] = ("median_px", "pck", "iou", "du_px", "dv_px")) -> dict:
    """Mean (over frames with a value) of each key."""
    out = {}
    for k in keys:
        vals = np.array([r[k] for r in per_frame if k in r], np.float64)
        vals = vals[np.isfinite(vals)]
        out[f"mean_{k}"] = float(vals.mean()) if vals.size else float("nan")
    out["frames"] = len(per_frame)
    return out


def evaluate_view(cam: Camera, video: str | os.PathLike, keypoints: np.ndarray, frame_index: Sequence[int],
                  vertices: np.ndarray | None = None, faces: np.ndarray | None = None, *, offset: int = 0,
                  width: int | None = None, conf_min: float = 0.5, pck_frac: float = 0.05,
                  detector=None, keep: Sequence[int] = ()) -> dict:
    """One camera: per-frame keypoint error, PCK and silhouette IoU of a tracked result.

    cam: the raw (distorted) calibration of ``video`` at the video's size; keypoints (T, 17, 3)
    world metres; frame_index (T,) timeline frames (video frame = t + offset); vertices (T, V, 3)
    and faces for the IoU; width: evaluate on frames downscaled to this width (cam follows).
    keep: rows whose RGB frame, detections and mask are returned under "kept" (for figures).
    """
    from mocap.init.keypoints import KeypointDetector
    from mocap.results.video import read_frames, video_info

    w, h, _, _ = video_info(video)
    if (w, h) != (cam.width, cam.height):
        cam = cam.resized(w, h)
    if width and width < w:
        cam = cam.resized(int(width), int(round(h * width / w)))
    own = detector is None
    det = KeypointDetector(segmentation=True) if own else detector
    wanted = {int(t) + offset: row for row, t in enumerate(frame_index)}
    rows, kept = [], {}
    try:
        for vf, bgr in read_frames(video, set(wanted)):
            row = wanted[vf]
            if (bgr.shape[1], bgr.shape[0]) != (cam.width, cam.height):
                bgr = cv2.resize(bgr, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
            rgb = np.ascontiguousarray(bgr[..., ::-1])
            duv, dconf, dmask = det.detect(rgb)
            puv, pok = project_points(cam, keypoints[row], vf)
            hgt = bbox_height(dmask, duv, dconf >= conf_min)
            r = {"frame": int(frame_index[row]), **keypoint_errors(puv, duv, dconf, hgt, conf_min, pck_frac, pok),
                 "bbox_h_px": hgt}
            if vertices is not None and faces is not None and dmask is not None:
                pm = render_mask(cam, vertices[row], faces, vf)
                r["iou"] = silhouette_iou(pm, dmask)
            rows.append(r)
            if row in keep:
                kept[row] = {"bgr": bgr, "det_uv": duv, "det_conf": dconf, "mask": dmask, "pred_uv": puv}
    finally:
        if own:
            det.close()
    return {"camera": cam.name, "size": [cam.width, cam.height], "per_frame": rows,
            **summarize(rows), "kept": kept, "cam": cam}
